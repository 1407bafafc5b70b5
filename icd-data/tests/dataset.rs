//! Dataset loading on a temporary dataset written with the crate's own writers (UZH layout
//! with frames, calibration and sim.json; EuRoC layout in `mav0/`), layout errors, and the
//! `inspect` binary (JSON output, non-zero exit on bad input).

use icd_data::dataset::{
    ReadOptions, SequenceCalibration, SequenceLayout, load_dataset, load_dataset_report,
    load_sequence, write_calibration,
};
use icd_data::formats::{ProblemKind, features::write_features, uzh};
use icd_data::{
    CameraCalibration, CameraFrame, DataError, DistortionModel, FeatureObservation,
    ImuNoiseDensities,
};
use icd_data::{ImuSample, PoseSample};
use nalgebra::{UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};
use std::process::Command;

struct TempDir(PathBuf);
impl TempDir {
    fn new(tag: &str) -> TempDir {
        let d = std::env::temp_dir().join(format!("icd-dataset-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TempDir(d)
    }
}
impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn calibration() -> SequenceCalibration {
    SequenceCalibration {
        camera: Some(CameraCalibration {
            width_px: 346,
            height_px: 260,
            fx: 172.99,
            fy: 172.983,
            cx: 163.336,
            cy: 134.995,
            distortion_model: DistortionModel::Equidistant,
            distortion: [-0.02758, -0.00659, 0.00086, -0.00031],
            t_imu_cam_translation_m: [0.00018, -0.00432, -0.02755],
            t_imu_cam_quaternion_xyzw: [0.0, 0.0, 0.0, 1.0],
            timeshift_cam_imu_s: 0.0055,
            rate_hz: 30.0,
        }),
        imu: Some(ImuNoiseDensities {
            accelerometer_noise_density: 0.1,
            accelerometer_random_walk: 0.002,
            gyroscope_noise_density: 0.05,
            gyroscope_random_walk: 4e-5,
            rate_hz: 1000.0,
        }),
        imu_sensor_model: None,
    }
}

/// A 6 s UZH-layout sequence at 1 kHz / 500 Hz with 30 Hz frames of two features each.
fn write_uzh_sequence(dir: &Path, simulated: bool) {
    let imu: Vec<ImuSample> = (0..=6000)
        .map(|i| ImuSample {
            t_s: 20.0 + i as f64 * 1e-3,
            gyro_rad_s: Vector3::new(0.0, 0.0, 0.1),
            acc_m_s2: Vector3::new(0.0, 0.0, 9.81),
        })
        .collect();
    let gt: Vec<PoseSample> = (0..=3000)
        .map(|i| {
            let t = i as f64 * 2e-3;
            PoseSample {
                t_s: 20.0 + t,
                position_m: Vector3::new(t, 0.0, 1.0),
                orientation: UnitQuaternion::from_euler_angles(0.0, 0.0, 0.1 * t),
            }
        })
        .collect();
    let banner = [icd_data::formats::SIMULATED_BANNER];
    let comments: &[&str] = if simulated { &banner } else { &[] };
    uzh::write_imu(&dir.join("imu.txt"), &imu, comments).unwrap();
    uzh::write_groundtruth(&dir.join("groundtruth.txt"), &gt, comments).unwrap();
    let times: Vec<f64> = (0..180).map(|i| 20.0 + i as f64 / 30.0).collect();
    let names: Vec<String> = (0..180).map(|i| format!("img/{i}.png")).collect();
    uzh::write_images(&dir.join("images.txt"), &times, &names, comments).unwrap();
    let frames: Vec<CameraFrame> = times
        .iter()
        .enumerate()
        .map(|(i, &t_s)| CameraFrame {
            t_s,
            // Frames 60–89 are a blackout: no features.
            features: if (60..90).contains(&i) {
                vec![]
            } else {
                (0..2)
                    .map(|k| FeatureObservation {
                        id: k as u64 + 10 * (i as u64 / 50),
                        x: 0.1 * k as f64,
                        y: -0.2,
                        u_px: 100.0 + k as f64,
                        v_px: 50.0,
                        vx_per_s: 0.0,
                        vy_per_s: 0.01,
                    })
                    .collect()
            },
        })
        .collect();
    write_features(&dir.join("features.txt"), &frames, comments).unwrap();
    write_calibration(&dir.join("calibration.json"), &calibration()).unwrap();
    if simulated {
        std::fs::write(dir.join("sim.json"), r#"{"simulated": true, "seed": 1}"#).unwrap();
    }
}

/// An EuRoC-layout sequence: `mav0/imu0/data.csv` in ns at 200 Hz, TUM ground truth.
fn write_euroc_sequence(dir: &Path) {
    let imu_dir = dir.join("mav0/imu0");
    std::fs::create_dir_all(&imu_dir).unwrap();
    let mut s = String::from(
        "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\r\n",
    );
    for i in 0..=1000u64 {
        s.push_str(&format!(
            "{},0.01,0.02,0.03,0.1,0.2,9.8\r\n",
            1_403_636_579_000_000_000 + i * 5_000_000
        ));
    }
    std::fs::write(imu_dir.join("data.csv"), s).unwrap();
    let gt: Vec<PoseSample> = (0..=500)
        .map(|i| PoseSample {
            t_s: 1_403_636_579.5 + i as f64 * 0.008,
            position_m: Vector3::new(0.0, i as f64 * 0.01, 0.0),
            orientation: UnitQuaternion::identity(),
        })
        .collect();
    icd_data::formats::tum::write_tum(
        &dir.join("groundtruth.txt"),
        &gt,
        &["# timestamp(s) tx ty tz qx qy qz qw"],
    )
    .unwrap();
}

#[test]
fn a_mixed_dataset_loads_sorted_with_frames_calibration_and_labels() {
    let root = TempDir::new("mixed");
    write_uzh_sequence(&root.0.join("zeta_sim"), true);
    write_euroc_sequence(&root.0.join("alpha_euroc"));
    std::fs::create_dir_all(root.0.join("notes")).unwrap(); // not a sequence: ignored
    std::fs::write(root.0.join("normalization.json"), "{}").unwrap();

    let (ds, report) = load_dataset_report(&root.0, &ReadOptions::default()).unwrap();
    assert_eq!(ds.names(), ["alpha_euroc", "zeta_sim"]);
    let e = &ds.sequences[0];
    assert_eq!((e.imu.len(), e.groundtruth.len()), (1001, 501));
    assert!(!e.source.simulated && e.frames.is_none() && e.camera.is_none());
    assert_eq!(report.sequences[0].layout, SequenceLayout::Euroc);
    assert!((report.sequences[0].imu.rate_hz - 200.0).abs() < 0.02);
    // IMU 1403636579.0 … +5 s, GT 1403636579.5 … +4 s: overlap 0.5 … 4.5 → 4 s.
    let (a, b) = e.overlap_s().unwrap();
    assert!((b - a - 4.0).abs() < 1e-6, "{}", b - a);

    let u = &ds.sequences[1];
    assert!(u.source.simulated);
    assert_eq!(u.imu.len(), 6001);
    let frames = u.frames.as_ref().unwrap();
    assert_eq!(frames.len(), 180);
    assert!(
        frames[60..90].iter().all(|f| f.features.is_empty()),
        "blackout frames are kept, empty"
    );
    assert_eq!(frames[55].features.len(), 2);
    assert_eq!(frames[55].features[1].id, 11);
    assert!((frames[55].features[1].u_px - 101.0).abs() < 1e-9);
    assert_eq!(u.camera, calibration().camera);
    assert_eq!(u.imu_noise, calibration().imu);
    let r = &report.sequences[1];
    assert_eq!(r.feature_observations, 150 * 2);
    assert!((r.frames.unwrap().rate_hz - 30.0).abs() < 0.01);
    assert!(r.problems.is_empty(), "{:?}", r.problems);

    // 200 Hz and 1 kHz in one dataset: inspect still reports, windows cannot share one T.
    let args = icd_data::inspect::InspectArgs {
        data: root.0.clone(),
        json: true,
        test_sequences: vec!["zeta_sim".into()],
        split: None,
        read: Default::default(),
    };
    let rep = icd_data::inspect::inspect(&args).unwrap();
    assert!(rep.windows.is_none());
    let note = &rep.problems.last().unwrap().message;
    assert!(
        note.contains("T = 1000") && note.contains("T = 200"),
        "{note}"
    );
}

#[test]
fn a_single_sequence_directory_is_a_dataset_of_one() {
    let root = TempDir::new("single");
    let dir = root.0.join("indoor_forward_3");
    write_uzh_sequence(&dir, false);
    std::fs::remove_file(dir.join("features.txt")).unwrap();
    let (ds, report) = load_dataset_report(&dir, &ReadOptions::default()).unwrap();
    assert_eq!(ds.names(), ["indoor_forward_3"]);
    assert!(ds.sequences[0].frames.is_none());
    assert_eq!(
        report.sequences[0].problems[0].kind,
        ProblemKind::ImagesWithoutFeatures
    );
    assert!(!ds.sequences[0].source.simulated);
}

#[test]
fn incomplete_or_broken_sequences_are_errors() {
    let root = TempDir::new("broken");
    let gt_only = root.0.join("gt_only");
    std::fs::create_dir_all(&gt_only).unwrap();
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/gt_comma_no_hash_header.csv"),
        gt_only.join("groundtruth.txt"),
    )
    .unwrap();
    match load_dataset(&root.0).unwrap_err() {
        DataError::Layout { path, message } => {
            assert!(path.ends_with("gt_only"));
            assert!(message.contains("no IMU file"), "{message}");
        }
        e => panic!("{e:?}"),
    }
    std::fs::remove_dir_all(&gt_only).unwrap();
    let e = load_dataset(&root.0).unwrap_err().to_string();
    assert!(e.contains("no sequences found"), "{e}");

    // A feature observation at a time that is no frame.
    let seq = root.0.join("s");
    write_uzh_sequence(&seq, true);
    let text = std::fs::read_to_string(seq.join("features.txt")).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let n = lines.len();
    lines[n - 1] = lines[n - 1].replacen("25.966667", "25.970000", 1);
    std::fs::write(seq.join("features.txt"), lines.join("\n")).unwrap();
    match load_sequence(&seq).unwrap_err() {
        DataError::Invalid {
            path,
            line,
            message,
        } => {
            assert!(path.ends_with("features.txt"));
            assert_eq!(line, n);
            assert!(message.contains("matches no frame"), "{message}");
        }
        e => panic!("{e:?}"),
    }
    // Malformed calibration.json names its line.
    write_uzh_sequence(&seq, true);
    std::fs::write(
        seq.join("calibration.json"),
        "{\n  \"camera\": null,\n  \"imu\": 3\n}\n",
    )
    .unwrap();
    match load_sequence(&seq).unwrap_err() {
        DataError::Parse { path, line, .. } => {
            assert!(path.ends_with("calibration.json"));
            assert_eq!(line, 3);
        }
        e => panic!("{e:?}"),
    }
}

#[test]
fn calibration_round_trips_through_json() {
    let root = TempDir::new("calib");
    let p = root.0.join("calibration.json");
    write_calibration(&p, &calibration()).unwrap();
    assert_eq!(
        icd_data::dataset::read_calibration(&p).unwrap(),
        calibration()
    );
    write_calibration(&p, &SequenceCalibration::default()).unwrap();
    assert_eq!(
        icd_data::dataset::read_calibration(&p).unwrap(),
        SequenceCalibration::default()
    );
}

#[test]
fn inspect_prints_json_and_fails_on_bad_input() {
    let root = TempDir::new("inspect");
    write_uzh_sequence(&root.0.join("s1"), true);
    write_uzh_sequence(&root.0.join("s2"), false);
    let exe = env!("CARGO_BIN_EXE_icd-data");
    let out = Command::new(exe)
        .args(["inspect", "--data"])
        .arg(&root.0)
        .args(["--json", "--test-sequences", "s1"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["simulated"], true);
    assert_eq!(v["sequences"][0]["name"], "s1");
    assert_eq!(v["sequences"][0]["frames"], 180);
    assert_eq!(v["sequences"][0]["imu_samples"], 6001);
    assert!((v["sequences"][0]["imu_rate_hz"].as_f64().unwrap() - 1000.0).abs() < 1e-3);
    assert!((v["sequences"][0]["gt_rate_hz"].as_f64().unwrap() - 500.0).abs() < 1e-3);
    // s1 and s2 span 6 s each: s1 test 4 s + train 2 s, s2 train 6 s.
    let d = &v["split"]["durations"];
    let secs = |k: &str| d[k].as_f64().unwrap();
    assert!((secs("test_s") - 4.0).abs() < 1e-6, "{d}");
    assert!((secs("train_s") - 8.0).abs() < 1e-6, "{d}");
    assert!((secs("total_s") - 12.0).abs() < 1e-6, "{d}");
    assert_eq!(v["split"]["sequences"][0]["ranges"][0]["role"], "test");
    assert!(v["problems"].as_array().unwrap().is_empty());
    // Windows with the defaults (1 s, stride 0.2 s, test stride 1 s, 10 % validation):
    // s1 test [20, 24] at 1 Hz → starts 20, 21, 22, 23 → 4; s1 train [24, 26] → train
    // [24, 25.8] → starts 24.0 … 24.8 → 5, validation [25.8, 26] too short → 0;
    // s2 train [20, 26] → train [20, 25.4] → starts 20.0 … 24.4 → 23, validation 0.6 s → 0.
    let w = &v["windows"];
    assert_eq!(w["samples"], 1000, "{w}");
    assert_eq!(
        (
            w["train"].as_u64(),
            w["validation"].as_u64(),
            w["test"].as_u64()
        ),
        (Some(28), Some(0), Some(4)),
        "{w}"
    );

    // No paper sequences and no split option: sequences, rates and problems are reported,
    // without a split section but with a note saying how to get one.
    let out = Command::new(exe)
        .args(["inspect", "--json", "--data"])
        .arg(&root.0)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["sequences"][1]["name"], "s2");
    assert!(v["split"].is_null() && v["windows"].is_null(), "{v}");
    assert!(
        v["split_note"]
            .as_str()
            .unwrap()
            .contains("--test-sequences"),
        "{v}"
    );
    let out = Command::new(exe)
        .args(["inspect", "--data"])
        .arg(&root.0)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && text.contains("split: no split applies"),
        "{text}"
    );
    let (seq_at, problems_at, split_at) = (
        text.find("s1 ").unwrap(),
        text.find("problems found").unwrap(),
        text.find("split:").unwrap(),
    );
    assert!(seq_at < problems_at && problems_at < split_at, "{text}");

    // A NaN in an IMU file: the error names file and line.
    let imu = root.0.join("s1/imu.txt");
    let text = std::fs::read_to_string(&imu).unwrap();
    let bad: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 9 {
                l.replacen("9.8100000", "NaN", 1)
            } else {
                l.to_string()
            }
        })
        .collect();
    std::fs::write(&imu, bad.join("\n")).unwrap();
    let out = Command::new(exe)
        .args(["inspect", "--data"])
        .arg(&root.0)
        .args(["--test-sequences", "s1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("imu.txt:10:") && err.contains("not a finite number"),
        "{err}"
    );
}

#[test]
fn uzh_release_directory_names_map_to_sequence_names() {
    use icd_data::dataset::sequence_name;
    assert_eq!(
        sequence_name("indoor_forward_3_davis_with_gt"),
        "indoor_forward_3"
    );
    assert_eq!(
        sequence_name("outdoor_45_1_snapdragon_with_gt"),
        "outdoor_45_1"
    );
    assert_eq!(sequence_name("indoor_45_12_davis"), "indoor_45_12");
    assert_eq!(sequence_name("indoor_forward_3"), "indoor_forward_3");
    assert_eq!(sequence_name("MH_01_easy"), "MH_01_easy");
    assert_eq!(
        sequence_name("my_davis"),
        "my_davis",
        "only UZH-FPV names are rewritten"
    );

    // Both releases of one flight in one dataset: an error naming both directories.
    let root = TempDir::new("release-names");
    write_uzh_sequence(&root.0.join("indoor_forward_3_davis_with_gt"), false);
    let (ds, rep) = load_dataset_report(&root.0, &ReadOptions::default()).unwrap();
    assert_eq!(ds.names(), ["indoor_forward_3"]);
    assert!(
        rep.sequences[0]
            .problems
            .iter()
            .any(|p| p.message.contains("release directory"))
    );
    write_uzh_sequence(&root.0.join("indoor_forward_3_snapdragon_with_gt"), false);
    let e = load_dataset(&root.0).unwrap_err().to_string();
    assert!(
        e.contains("both named indoor_forward_3") && e.contains("snapdragon"),
        "{e}"
    );
}
