//! The committed split files of the real data (`icd-data/splits/`) against the real data in
//! `../shared/data`: each parses, applies to its dataset with the durations its header states,
//! and cuts windows for every role (the ansfl split with its ground-truth alignment, which must
//! name every loaded flight). Skips with a message when the data directory is absent.

use icd_data::dataset::{Dataset, load_dataset, load_sequence, shared_data_dir};
use icd_data::mounting::GroundTruthAlignment;
use icd_data::split::{DatasetSplit, SplitSpec};
use icd_data::windows::{WindowConfig, build_windows};
use std::path::{Path, PathBuf};

fn splits_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/splits"))
}

fn data(sub: &str) -> Option<PathBuf> {
    let d = shared_data_dir()?.join(sub);
    if d.is_dir() {
        Some(d)
    } else {
        eprintln!("skipped: {} is absent", d.display());
        None
    }
}

/// Applies a split file and checks its train / validation / test seconds (±0.1 s, the headers'
/// rounding).
fn check_durations(ds: &Dataset, file: &str, want: [f64; 3]) -> DatasetSplit {
    let spec = SplitSpec::from_toml_file(&splits_dir().join(file)).unwrap();
    let split = spec.apply(ds).unwrap();
    let d = split.durations();
    let got = [d.train_s, d.validation_s, d.test_s];
    for k in 0..3 {
        assert!(
            (got[k] - want[k]).abs() < 0.1,
            "{file}: train/validation/test {got:?} vs {want:?}"
        );
    }
    assert!(d.excluded_s < 1e-6, "{file}: {} s excluded", d.excluded_s);
    split
}

fn check_windows(ds: &Dataset, split: &DatasetSplit, cfg: &WindowConfig, file: &str) {
    let set = build_windows(ds, split, cfg).unwrap();
    assert!(
        !set.train.is_empty() && !set.validation.is_empty() && !set.test.is_empty(),
        "{file}: {} / {} / {} windows",
        set.train.len(),
        set.validation.len(),
        set.test.len()
    );
}

#[test]
fn euroc_split_files_load_both_directions() {
    let Some(dir) = data("euroc") else { return };
    let ds = load_dataset(&dir).unwrap();
    // Headers: MH_01 → V1_01 trains on MH_01 up to 145.5 s, validates on the rest (36.4 s),
    // tests on V1_01 (143.6 s); the reverse likewise with V1_01 cut at 114.8 s.
    let a = check_durations(&ds, "euroc-mh01-to-v101.toml", [145.5, 36.4, 143.6]);
    assert_eq!(a.get("V1_01_easy").unwrap().ranges.len(), 1);
    check_windows(&ds, &a, &WindowConfig::default(), "euroc-mh01-to-v101.toml");
    let b = check_durations(&ds, "euroc-v101-to-mh01.toml", [114.8, 28.8, 181.9]);
    check_windows(&ds, &b, &WindowConfig::default(), "euroc-v101-to-mh01.toml");
}

/// ansfl-quadrotor without horizontal_path_13, which the strict reader rejects (a repeated IMU
/// timestamp) until the repair flag of issue 13 exists.
fn ansfl_without_13(dir: &Path) -> Dataset {
    let mut names: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir() && !p.ends_with("horizontal_path_13"))
        .collect();
    names.sort();
    Dataset {
        root: dir.to_path_buf(),
        sequences: names.iter().map(|p| load_sequence(p).unwrap()).collect(),
    }
}

#[test]
fn ansfl_split_and_alignment_files_load() {
    let Some(dir) = data("ansfl-quadrotor") else {
        return;
    };
    let ds = ansfl_without_13(&dir);
    assert_eq!(ds.sequences.len(), 30);
    // Header: test = horizontal_path_1…5 (186.0 s), validation = 6, 7, 8 (103.5 s), train =
    // the other 22 flights (692.9 s).
    let split = check_durations(&ds, "ansfl-quadrotor.toml", [692.9, 103.5, 186.0]);
    for i in 1..=5 {
        let s = split.get(&format!("horizontal_path_{i}")).unwrap();
        assert!(
            s.ranges
                .iter()
                .all(|r| r.role == icd_data::split::Role::Test)
        );
    }
    let align =
        GroundTruthAlignment::from_toml_file(&splits_dir().join("ansfl-quadrotor.alignment.toml"))
            .unwrap();
    // 1.75° from identity, as the header says.
    assert!((align.rotation().angle().to_degrees() - 1.75).abs() < 0.01);
    for s in &ds.sequences {
        align.offset_s(&s.name).unwrap();
    }
    let cfg = WindowConfig {
        gt_alignment: Some(align),
        ..WindowConfig::default()
    };
    check_windows(&ds, &split, &cfg, "ansfl-quadrotor.toml");
}
