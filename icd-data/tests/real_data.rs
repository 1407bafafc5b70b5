//! The real files in `shared/data` (see its README): every published ground-truth file must
//! load, the EuRoC IMU log must load at 200 Hz, its spreadsheet-damaged copy must be rejected
//! naming its first bad line, and the paper split must come out at the paper's durations.
//! Each test skips with a message when the shared data is absent.

use icd_data::dataset::{
    ReadOptions, load_dataset, load_sequence, read_groundtruth, shared_data_dir,
};
use icd_data::formats::{ProblemKind, euroc, uzh};
use icd_data::split::{Role, SequenceSpan, SplitSpec};
use std::path::PathBuf;

fn data(sub: &str) -> Option<PathBuf> {
    match shared_data_dir() {
        Some(d) => Some(d.join(sub)),
        None => {
            eprintln!("SKIPPED: shared data not found (set ICD_SHARED_DATA)");
            None
        }
    }
}

/// (name, samples, seconds) from shared/data/README.md.
const UZH_GT: [(&str, usize, f64); 16] = [
    ("indoor_forward_3", 24750, 49.498),
    ("indoor_forward_5", 9650, 19.298),
    ("indoor_forward_6", 15100, 30.198),
    ("indoor_forward_7", 33350, 66.698),
    ("indoor_forward_9", 14400, 28.798),
    ("indoor_forward_10", 14950, 29.898),
    ("indoor_45_2", 24700, 49.398),
    ("indoor_45_4", 21600, 43.198),
    ("indoor_45_9", 10700, 21.398),
    ("indoor_45_12", 20150, 40.298),
    ("indoor_45_13", 18700, 37.398),
    ("indoor_45_14", 18500, 36.998),
    ("outdoor_forward_1", 21300, 42.598),
    ("outdoor_forward_3", 42850, 85.698),
    ("outdoor_forward_5", 8800, 17.598),
    ("outdoor_45_1", 10000, 19.998),
];

#[test]
fn all_sixteen_v3_groundtruth_files_load_with_the_published_counts() {
    let Some(root) = data("uzh-fpv-gt") else {
        return;
    };
    for (name, n, secs) in UZH_GT {
        let p = read_groundtruth(&root.join(name).join("groundtruth.txt")).unwrap();
        assert_eq!(p.len(), n, "{name}");
        let dur = p.last().unwrap().t_s - p[0].t_s;
        assert!((dur - secs).abs() < 1e-3, "{name}: {dur}");
    }
}

#[test]
fn the_six_davis_files_in_their_original_formats_load() {
    let Some(root) = data("uzh-fpv-gt-davis") else {
        return;
    };
    // (name, data lines = wc -l − header, first timestamp as printed in the file)
    let expect = [
        ("indoor_45_4", 21600, 1545306120.3335),
        ("indoor_45_9", 10700, 1545308265.71693),
        ("indoor_forward_10", 14950, 1540823082.20282),
        ("indoor_forward_3", 24750, 1540820265.5717),
        ("indoor_forward_5", 9650, 1540821125.78499),
        ("indoor_forward_9", 14400, 1540822844.4948),
    ];
    for (name, n, t0) in expect {
        let r = uzh::read_groundtruth_with(
            &root.join(name).join("groundtruth.txt"),
            &ReadOptions::default(),
        )
        .unwrap();
        assert_eq!(r.data.len(), n, "{name}");
        assert_eq!(r.data[0].t_s, t0, "{name}");
        assert!(
            (r.stats.rate_hz - 500.0).abs() < 0.5,
            "{name}: {}",
            r.stats.rate_hz
        );
        assert_eq!(r.stats.gaps, 0, "{name}");
        assert!(r.problems.is_empty(), "{name}: {:?}", r.problems);
    }
    // indoor_forward_9 also has images.txt: 2931 frames over 77.6 s (~38 Hz).
    let img = uzh::read_images(&root.join("indoor_forward_9/images.txt")).unwrap();
    assert_eq!(img.data.len(), 2931);
    assert_eq!(img.data[2].image_name, "img/image_0_2.png");
    assert!(
        (img.stats.duration_s - 77.568).abs() < 1e-2,
        "{}",
        img.stats.duration_s
    );
}

#[test]
fn euroc_imu_loads_at_200_hz() {
    let Some(root) = data("euroc/MH_01_easy") else {
        return;
    };
    let r = euroc::read_imu_with(&root.join("imu0.csv"), &ReadOptions::default()).unwrap();
    assert_eq!(r.data.len(), 36820);
    assert!(r.problems.is_empty(), "a clean real log: {:?}", r.problems);
    // Times are f64 seconds: at Unix-epoch magnitude (1.4e9 s) they resolve 0.24 µs, so the
    // median step is 5 ms ± 0.24 µs; the mean of the regular steps is 5 ms to ~1e-9 relative.
    assert!(
        (r.stats.rate_hz - 200.0).abs() < 1e-4,
        "{}",
        r.stats.rate_hz
    );
    assert!((r.stats.median_period_s - 0.005).abs() < 3e-7);
    // First row: 1403636579758560000,-0.0991347015,0.1473057889,0.0272271363,8.1476917083,…
    let s = r.data[0];
    assert!((s.t_s - 1_403_636_579.758_56).abs() < 3e-7);
    assert_eq!(s.gyro_rad_s.x, -0.0991347015);
    assert_eq!(s.acc_m_s2.x, 8.1476917083);
}

#[test]
fn excel_damaged_euroc_is_rejected_at_line_2_and_cleanable() {
    let Some(root) = data("euroc/MH_01_easy") else {
        return;
    };
    let path = root.join("imu0.excel-damaged.csv");
    let e = euroc::read_imu(&path).unwrap_err().to_string();
    assert!(e.contains("imu0.excel-damaged.csv:2:"), "{e}");
    assert!(
        e.contains("1.40363657975856E+018") && e.contains("spreadsheet"),
        "{e}"
    );

    let r = euroc::read_imu_with(
        &path,
        &ReadOptions {
            clean_spreadsheet_damage: true,
            ..ReadOptions::default()
        },
    )
    .unwrap();
    let clean = euroc::read_imu(&root.join("imu0.csv")).unwrap();
    assert_eq!(r.data.len(), clean.len());
    // The converted copy was made from these digits, so the repaired times must match it.
    for (a, b) in r.data.iter().zip(&clean) {
        assert_eq!(a.t_s, b.t_s);
        assert_eq!(a.acc_m_s2, b.acc_m_s2);
    }
    let skipped = r
        .problems
        .iter()
        .filter(|p| p.kind == ProblemKind::SkippedLine)
        .count();
    assert_eq!(skipped, 7, "the README lists 7 junk lines");
}

#[test]
fn euroc_mh01_loads_as_a_sequence_and_splits_by_test_sequence() {
    let Some(root) = data("euroc/MH_01_easy") else {
        return;
    };
    let seq = load_sequence(&root).unwrap();
    assert_eq!(seq.name, "MH_01_easy");
    assert_eq!(seq.groundtruth.len(), 36382);
    let ds = load_dataset(&root).unwrap();
    assert_eq!(ds.sequences.len(), 1);
    let split = SplitSpec::with_test_sequences(["MH_01_easy"])
        .apply(&ds)
        .unwrap();
    let (a, b) = seq.overlap_s().unwrap();
    let s = &split.sequences[0];
    assert_eq!(s.ranges.len(), 2);
    assert_eq!(
        (s.ranges[0].role, s.ranges[1].role),
        (Role::Test, Role::Train)
    );
    assert!((s.ranges[0].end_s - (a + 2.0 * (b - a) / 3.0)).abs() < 1e-9);
    let d = split.durations();
    assert!((d.total_s - (b - a)).abs() < 1e-9 && (d.test_s - 2.0 * d.train_s).abs() < 1e-6);
    // GT 1403636580.83856 … 1403636762.74356 inside IMU 1403636579.75856 … 1403636763.85356.
    assert!((b - a - 181.905).abs() < 1e-3, "{}", b - a);
}

#[test]
fn paper_split_on_the_real_groundtruth_spans() {
    let Some(root) = data("uzh-fpv-gt") else {
        return;
    };
    let spans: Vec<SequenceSpan> = UZH_GT
        .iter()
        .map(|(name, _, _)| {
            let p = read_groundtruth(&root.join(name).join("groundtruth.txt")).unwrap();
            SequenceSpan {
                name: name.to_string(),
                start_s: p[0].t_s,
                end_s: p.last().unwrap().t_s,
            }
        })
        .collect();
    let split = SplitSpec::paper().apply_spans(&spans).unwrap();
    let d = split.durations();
    // The paper: 618.97 s in all, 546.64 s train, 72.33 s test.
    assert!((d.total_s - 618.97).abs() < 0.05, "{d:?}");
    assert!((d.train_s - 546.64).abs() < 0.05, "{d:?}");
    assert!((d.test_s - 72.33).abs() < 0.05, "{d:?}");
    // Hand arithmetic: 2/3 × (49.498 + 30.198 + 28.798) = 72.3293.
    assert!((d.test_s - 72.3293).abs() < 1e-3, "{d:?}");
    assert_eq!(d.validation_s, 0.0);
    let f3 = split.get("indoor_forward_3").unwrap();
    assert_eq!(f3.ranges.len(), 2);
    assert!((f3.ranges[0].duration_s() - 2.0 * 49.498 / 3.0).abs() < 1e-6);
}

#[test]
fn paper_split_through_a_dataset_of_real_groundtruth() {
    // Sequences with the real ground truth and an IMU covering the same times (two samples
    // suffice: the split reads only Sequence::overlap_s).
    let Some(root) = data("uzh-fpv-gt") else {
        return;
    };
    let sequences = UZH_GT
        .iter()
        .map(|(name, _, _)| {
            let gt = read_groundtruth(&root.join(name).join("groundtruth.txt")).unwrap();
            let imu = [gt[0].t_s, gt.last().unwrap().t_s]
                .map(|t_s| icd_data::ImuSample {
                    t_s,
                    gyro_rad_s: Default::default(),
                    acc_m_s2: Default::default(),
                })
                .to_vec();
            icd_data::Sequence {
                name: name.to_string(),
                imu,
                groundtruth: gt,
                ..Default::default()
            }
        })
        .collect();
    let ds = icd_data::dataset::Dataset {
        root: root.clone(),
        sequences,
    };
    let spec = SplitSpec::default_for(&ds.names()).unwrap();
    let d = spec.apply(&ds).unwrap().durations();
    assert!(
        (d.total_s - 618.97).abs() < 0.05 && (d.train_s - 546.64).abs() < 0.05,
        "{d:?}"
    );
    assert!((d.test_s - 72.33).abs() < 0.05, "{d:?}");
}

#[test]
fn euroc_mh01_windows_at_200_hz() {
    use icd_data::windows::{NormalizationStats, WindowConfig, build_windows};
    let Some(root) = data("euroc/MH_01_easy") else {
        return;
    };
    let ds = load_dataset(&root).unwrap();
    let split = SplitSpec::with_test_sequences(["MH_01_easy"])
        .apply(&ds)
        .unwrap();
    let set = build_windows(&ds, &split, &WindowConfig::default()).unwrap();
    assert_eq!(set.samples, 200);
    let (a, b) = ds.sequences[0].overlap_s().unwrap();
    let len = b - a;
    // Test: chunks 1–2 (2/3 of the span) at 1 Hz; train: the first 90 % of chunk 3 at 5 Hz,
    // validation its last 10 %. A window may be lost at a range end because it starts at the
    // first 5 ms sample at or after its nominal start: allow the formula or one fewer.
    let count = |range_s: f64, stride: f64| ((range_s - 1.0) / stride).floor() as usize + 1;
    let check = |got: usize, want: usize, what: &str| {
        assert!(
            got == want || got + 1 == want,
            "{what}: {got} windows, formula {want}"
        )
    };
    check(set.test.len(), count(2.0 * len / 3.0, 1.0), "test");
    check(set.train.len(), count(0.9 * len / 3.0, 0.2), "train");
    check(
        set.validation.len(),
        count(0.1 * len / 3.0, 0.2),
        "validation",
    );
    // A resting-ish handheld MAV: the accelerometer mean norm is near g.
    let n = NormalizationStats::compute(&set.train).unwrap();
    let g = (n.mean[0].powi(2) + n.mean[1].powi(2) + n.mean[2].powi(2)).sqrt();
    assert!((g - 9.81).abs() < 0.5, "mean specific force {g}");
}

/// `inspect` runs on every dataset in `shared/data`, each either clean or repaired with its
/// repairs listed: the two ground-truth collections as trajectories, both EuRoC flights, and
/// the 31 ansfl-quadrotor flights, whose one repeated IMU timestamp (horizontal_path_13,
/// line 4806) is an error strictly and the only repair with `--drop-nonincreasing-samples`.
/// The 10-Hz RTK ground truth under the 120-Hz IMU gives 1-s windows of T = 120.
#[test]
fn inspect_runs_on_every_shared_dataset_clean_or_with_the_repairs_listed() {
    use icd_data::dataset::{DatasetContent, ReadArgs};
    use icd_data::inspect::{InspectArgs, inspect};
    let Some(root) = shared_data_dir() else {
        eprintln!("SKIPPED: shared data not found (set ICD_SHARED_DATA)");
        return;
    };
    let args = |sub: &str, read: ReadArgs, test: &[&str]| InspectArgs {
        data: root.join(sub),
        json: true,
        test_sequences: test.iter().map(|s| s.to_string()).collect(),
        split: None,
        read,
    };
    for (sub, n) in [("uzh-fpv-gt", 16), ("uzh-fpv-gt-davis", 6)] {
        let r = inspect(&args(sub, ReadArgs::default(), &[])).unwrap();
        assert_eq!(r.content, DatasetContent::GroundTruthOnly);
        assert_eq!(r.sequences.len(), n);
        assert!(
            r.problems.is_empty() && r.split.is_none(),
            "{sub}: {:?}",
            r.problems
        );
        assert!(
            r.sequences
                .iter()
                .all(|q| (q.gt_rate_hz - 500.0).abs() < 0.1)
        );
    }
    for sub in ["euroc/MH_01_easy", "euroc/V1_01_easy", "euroc"] {
        let r = inspect(&args(sub, ReadArgs::default(), &[])).unwrap();
        assert_eq!(r.content, DatasetContent::ImuAndGroundTruth);
        assert!(r.problems.is_empty() && r.split.is_none() && r.split_note.is_some());
        assert!(
            r.sequences
                .iter()
                .all(|q| (q.imu_rate_hz - 200.0).abs() < 0.01)
        );
    }
    let e = inspect(&args("ansfl-quadrotor", ReadArgs::default(), &[])).unwrap_err();
    let shown = e.to_string();
    assert!(
        shown.contains("horizontal_path_13/imu.txt:4806")
            && shown.contains("drop-nonincreasing-samples"),
        "{shown}"
    );
    let repair = ReadArgs {
        drop_nonincreasing_samples: true,
        ..ReadArgs::default()
    };
    let r = inspect(&args("ansfl-quadrotor", repair, &["straightline_path_1"])).unwrap();
    assert_eq!(r.sequences.len(), 31);
    assert_eq!(r.repairs, 1);
    let p = &r.problems[0];
    assert_eq!(p.kind, ProblemKind::DroppedSample);
    assert!(
        p.file.ends_with("horizontal_path_13/imu.txt") && p.line == Some(4806),
        "{p}"
    );
    assert!(
        r.sequences
            .iter()
            .all(|q| (q.imu_rate_hz - 120.0).abs() < 0.05 && (q.gt_rate_hz - 10.0).abs() < 0.01)
    );
    let w = r
        .windows
        .expect("windows at 120 Hz with 10-Hz ground truth");
    assert_eq!(w.samples, 120);
    // Test: the first two thirds of straightline_path_1 (15.87 s) at 1 window per second.
    assert!(w.test == 15 && w.train > 4000, "{w:?}");
    // The loaded dataset carries the repair as provenance (what icd-train's data_source.json
    // lists).
    let ds = icd_data::dataset::load_dataset_with(&root.join("ansfl-quadrotor"), &repair.options())
        .unwrap();
    let repairs: Vec<_> = ds.repairs().collect();
    assert_eq!(repairs.len(), 1);
    assert_eq!(repairs[0], p);
    assert_eq!(
        ds.get("horizontal_path_13").unwrap().source.repairs.len(),
        1
    );
}
