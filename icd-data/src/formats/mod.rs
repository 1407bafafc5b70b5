//! File formats: strict readers (each error names file, line and problem) and atomic writers.
//!
//! Readers are hand-written line parsers rather than polars: polars' CSV reader silently shifts
//! columns on a double space and cannot name the offending line (measured, see
//! `../shared/reference/rust-notes.md` §3), and a 20-line tokenizer is as fast.
//! Writers go through [`write_atomic`], so a crash or an error never leaves a partial file.

pub mod features;
pub mod tum;
pub mod uzh;

use crate::error::{DataError, Result};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes `contents` to `path` atomically: the bytes go to a temporary file in the same
/// directory, which is flushed and then renamed over `path`. Readers never see a partial file.
pub fn write_atomic(path: &Path, contents: &[u8]) -> Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    let tmp = temp_path(path);
    let result = (|| {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(contents)?;
        f.sync_all()?;
        fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = fs::remove_file(&tmp);
        DataError::io(path, e)
    })
}

/// `dir/.name.PID.tmp`: hidden, unique per process, and on the same file system as the target.
fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// Header line every simulated file starts with, so the data is labelled wherever it goes.
pub const SIMULATED_BANNER: &str =
    "# SIMULATED DATA written by the icd-data simulator (not a real recording); see sim.json";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_whole_file_and_leaves_no_temp() {
        let dir = std::env::temp_dir().join(format!("icd-atomic-{}", std::process::id()));
        let path = dir.join("a.txt");
        write_atomic(&path, b"first").unwrap();
        write_atomic(&path, b"second").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"second");
        let leftovers: Vec<_> = fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
            .collect();
        assert!(leftovers.is_empty());
        fs::remove_dir_all(&dir).unwrap();
    }
}
