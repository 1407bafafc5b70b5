//! Content fingerprints of a sequence's files, so that trained weights can say which data
//! they were trained on and a later evaluation can tell whether it reads the same data: for a
//! simulated sequence its `sim.json` (every simulator setting and the seed, which determine
//! every file the simulator writes), otherwise its text files (IMU, ground truth, lists,
//! calibration; images are skipped: their lists are hashed).
//!
//! Hashing only (64-bit FNV-1a, stable across platforms and Rust versions); must not load or
//! interpret the data.

use crate::error::{DataError, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// 64-bit FNV-1a of `bytes`, continuing from `state` (start with [`FNV_OFFSET`]).
pub fn fnv1a64(state: u64, bytes: &[u8]) -> u64 {
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    bytes
        .iter()
        .fold(state, |h, &b| (h ^ u64::from(b)).wrapping_mul(PRIME))
}

/// The FNV-1a offset basis: the state before any byte.
pub const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// What a fingerprint was computed from.
pub const SIM_SETTINGS: &str = "sim.json";

/// The fingerprint of one sequence directory: `"sim.json:<hex>"` for a simulated sequence,
/// `"files:<hex>"` over its text files otherwise (relative path and content of each, in path
/// order).
pub fn sequence_fingerprint(dir: &Path) -> Result<String> {
    let io = |p: &Path, e: std::io::Error| DataError::Io {
        path: p.to_path_buf(),
        source: e,
    };
    let sim = dir.join(SIM_SETTINGS);
    if sim.is_file() {
        let bytes = std::fs::read(&sim).map_err(|e| io(&sim, e))?;
        return Ok(format!(
            "{SIM_SETTINGS}:{:016x}",
            fnv1a64(FNV_OFFSET, &bytes)
        ));
    }
    let mut files = Vec::new();
    text_files(dir, dir, &mut files).map_err(|e| io(dir, e))?;
    files.sort();
    let mut h = FNV_OFFSET;
    for rel in &files {
        let p = dir.join(rel);
        let bytes = std::fs::read(&p).map_err(|e| io(&p, e))?;
        h = fnv1a64(h, rel.to_string_lossy().as_bytes());
        h = fnv1a64(h, &(bytes.len() as u64).to_le_bytes());
        h = fnv1a64(h, &bytes);
    }
    Ok(format!("files:{h:016x}"))
}

/// The text files under `dir` (relative to `root`), recursively.
fn text_files(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for e in std::fs::read_dir(dir)? {
        let p = e?.path();
        if p.is_dir() {
            text_files(root, &p, out)?;
        } else if p
            .extension()
            .and_then(|x| x.to_str())
            .is_some_and(|x| matches!(x, "txt" | "csv" | "yaml" | "json"))
            && let Ok(rel) = p.strip_prefix(root)
        {
            out.push(rel.to_path_buf());
        }
    }
    Ok(())
}

/// The fingerprints of `sequences` (name → sequence directory), by name.
pub fn fingerprints<'a>(
    sequences: impl IntoIterator<Item = (&'a str, &'a Path)>,
) -> Result<BTreeMap<String, String>> {
    sequences
        .into_iter()
        .map(|(name, dir)| Ok((name.to_string(), sequence_fingerprint(dir)?)))
        .collect()
}

/// The sequences whose fingerprint in `trained` differs from `evaluated` (both name →
/// fingerprint); sequences only in one of them are not compared.
pub fn differing(
    trained: &BTreeMap<String, String>,
    evaluated: &BTreeMap<String, String>,
) -> Vec<String> {
    evaluated
        .iter()
        .filter(|(name, f)| trained.get(*name).is_some_and(|t| t != *f))
        .map(|(name, _)| name.clone())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a_matches_the_published_test_vectors() {
        // FNV-1a 64 of "" and "a" and "foobar" (Fowler–Noll–Vo reference values).
        assert_eq!(fnv1a64(FNV_OFFSET, b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a64(FNV_OFFSET, b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a64(FNV_OFFSET, b"foobar"), 0x85944171f73967e8);
    }

    #[test]
    fn a_sequence_is_fingerprinted_by_its_settings_or_its_text_files() {
        let dir = std::env::temp_dir().join(format!("icd-fp-{}", std::process::id()));
        let (a, b) = (dir.join("a"), dir.join("b"));
        std::fs::create_dir_all(a.join("mav0")).unwrap();
        std::fs::create_dir_all(&b).unwrap();
        std::fs::write(a.join("mav0/data.csv"), "1,2,3\n").unwrap();
        std::fs::write(a.join("img.png"), [0u8, 1, 2]).unwrap();
        let fa = sequence_fingerprint(&a).unwrap();
        assert!(fa.starts_with("files:"), "{fa}");
        // Images do not count; a text file's content does.
        std::fs::write(a.join("img.png"), [9u8]).unwrap();
        assert_eq!(sequence_fingerprint(&a).unwrap(), fa);
        std::fs::write(a.join("mav0/data.csv"), "1,2,4\n").unwrap();
        assert_ne!(sequence_fingerprint(&a).unwrap(), fa);
        // A simulated sequence: its settings alone.
        std::fs::write(b.join("sim.json"), "{\"seed\": 1}").unwrap();
        std::fs::write(b.join("imu.txt"), "x").unwrap();
        let fb = sequence_fingerprint(&b).unwrap();
        assert_eq!(
            fb,
            format!("sim.json:{:016x}", fnv1a64(FNV_OFFSET, b"{\"seed\": 1}"))
        );
        std::fs::write(b.join("imu.txt"), "y").unwrap();
        assert_eq!(sequence_fingerprint(&b).unwrap(), fb);
        let trained = fingerprints([("a", a.as_path()), ("b", b.as_path())]).unwrap();
        std::fs::write(b.join("sim.json"), "{\"seed\": 2}").unwrap();
        let mut evaluated = fingerprints([("b", b.as_path())]).unwrap();
        evaluated.insert("c".into(), "files:0".into());
        assert_eq!(differing(&trained, &evaluated), ["b"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
