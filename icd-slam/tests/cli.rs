//! End-to-end through files: an analytic sequence written in the UZH-FPV layout with
//! icd-data's writers, loaded by `icd_data::dataset::load_sequence` inside the `icd-slam`
//! binary, and the outputs checked (TUM format as evo parses it, JSON summary, accuracy).

mod common;

use icd_data::dataset::{SequenceCalibration, write_calibration};
use icd_data::formats::{features::write_features, uzh};
use std::path::Path;
use std::process::Command;

fn write_sequence(dir: &Path) {
    let seq = icd_slam::synthetic::analytic_sequence(
        6.0,
        icd_slam::synthetic::SimulatedImu::NoiseFree,
        0.0,
        4,
    );
    std::fs::create_dir_all(dir).unwrap();
    uzh::write_imu(
        &dir.join("imu.txt"),
        &seq.imu,
        &["# analytic test sequence"],
    )
    .unwrap();
    uzh::write_groundtruth(
        &dir.join("groundtruth.txt"),
        &seq.groundtruth,
        &["# analytic test sequence"],
    )
    .unwrap();
    let frames = seq.frames.as_ref().unwrap();
    let times: Vec<f64> = frames.iter().map(|f| f.t_s).collect();
    let names: Vec<String> = (0..frames.len())
        .map(|k| format!("img/image_{k}.png"))
        .collect();
    uzh::write_images(
        &dir.join("images.txt"),
        &times,
        &names,
        &["# analytic test sequence"],
    )
    .unwrap();
    write_features(
        &dir.join("features.txt"),
        frames,
        &[icd_data::formats::features::FEATURES_HEADER],
    )
    .unwrap();
    let cal = SequenceCalibration {
        camera: seq.camera.clone(),
        ..SequenceCalibration::default()
    };
    write_calibration(&dir.join("calibration.json"), &cal).unwrap();
}

#[test]
fn cli_writes_an_evo_compatible_trajectory_and_a_summary() {
    let root = std::env::temp_dir().join(format!("icd-slam-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    write_sequence(&root.join("analytic"));
    let out = root.join("est.tum");
    let status = Command::new(env!("CARGO_BIN_EXE_icd-slam"))
        .args([
            "--data",
            root.to_str().unwrap(),
            "--sequence",
            "analytic",
            "--mode",
            "baseline",
            "--init-from-groundtruth",
            "--deterministic",
            "--blackout",
            "2:3",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&status.stderr)
    );
    let text = std::fs::read_to_string(&out).unwrap();
    let rows: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
    assert!(rows.len() > 100);
    for r in &rows {
        let fields: Vec<&str> = r.split(' ').collect();
        assert_eq!(fields.len(), 8, "row {r:?}");
        assert!(fields.iter().all(|f| f.parse::<f64>().is_ok()), "row {r:?}");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    let mean = summary["ape"]["mean"].as_f64().unwrap();
    assert!(mean < 0.05, "APE mean {mean}");
    assert_eq!(summary["blackout"][0].as_f64(), Some(2.0));

    // Bad input: a missing sequence is a clear error with exit code 2, not a panic.
    let bad = Command::new(env!("CARGO_BIN_EXE_icd-slam"))
        .args([
            "--data",
            root.to_str().unwrap(),
            "--sequence",
            "nope",
            "--out",
            "/tmp/x.tum",
        ])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("nope"));
    let _ = std::fs::remove_dir_all(&root);
}

/// `--mode icd --weights RUN_DIR` with a random network: runs to the end and writes both files
/// (accuracy is meaningless with random weights). Then the error paths: no --weights, a missing
/// run directory, a network trained at another IMU rate — each exit code 2 with a message.
#[test]
fn cli_icd_mode_runs_with_exported_weights() {
    let root = std::env::temp_dir().join(format!("icd-slam-cli-icd-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    write_sequence(&root.join("analytic"));
    let run = root.join("run");
    common::export_random_model(&run, 1000, 1000.0, 7);
    let out = root.join("icd.tum");
    let base = [
        "--data",
        root.to_str().unwrap(),
        "--sequence",
        "analytic",
        "--mode",
        "icd",
        "--init-from-groundtruth",
        "--deterministic",
    ];
    let res = Command::new(env!("CARGO_BIN_EXE_icd-slam"))
        .args(base)
        .arg("--weights")
        .arg(&run)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        res.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&res.stderr)
    );
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(
        text.lines()
            .any(|l| l.starts_with('#') && l.contains("icd-slam Icd estimate of analytic")),
        "header missing"
    );
    let rows: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
    assert!(rows.len() > 100, "{} rows", rows.len());
    for r in &rows {
        let fields: Vec<f64> = r.split(' ').map(|f| f.parse::<f64>().unwrap()).collect();
        assert_eq!(fields.len(), 8, "row {r:?}");
        // Unit quaternion (qx qy qz qw), finite position.
        let qn: f64 = fields[4..].iter().map(|x| x * x).sum();
        assert!(
            (qn - 1.0).abs() < 1e-6 && fields.iter().all(|x| x.is_finite()),
            "row {r:?}"
        );
    }
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(s["mode"], "icd");
    assert_eq!(
        s["config"]["nn_active_fraction"].as_f64(),
        Some(0.6667),
        "icd mode defaults to the paper's two thirds"
    );
    let (a, b) = (
        s["nn_active_s"][0].as_f64().unwrap(),
        s["nn_active_s"][1].as_f64().unwrap(),
    );
    assert!((b - a - 0.6667 * 6.0).abs() < 1e-6, "{a} {b}");
    let n = s["nn_measurements"].as_u64().unwrap();
    assert!(n >= 25, "{n} NN measurements");
    assert_eq!(s["network"]["samples"].as_u64(), Some(1000));
    assert_eq!(s["network"]["windows_predicted"].as_u64(), Some(n));
    assert_eq!(s["network"]["errors"].as_array().map(Vec::len), Some(0));
    assert_eq!(s["network"]["weights"].as_str(), run.to_str());
    // The paper's NN position track beside the estimate (--nn-anchoring record, the default).
    let nn_text = std::fs::read_to_string(root.join("icd.nn.tum")).unwrap();
    assert!(
        nn_text
            .lines()
            .any(|l| l.starts_with('#') && l.contains("NN position track of analytic")),
        "nn.tum header"
    );
    let nn_rows = nn_text.lines().filter(|l| !l.starts_with('#')).count() as u64;
    let anchored =
        s["nn_track_slam_anchored"].as_u64().unwrap() + s["nn_track_nn_anchored"].as_u64().unwrap();
    assert_eq!(nn_rows, anchored);
    assert!(
        nn_rows + 10 >= n && s["nn_track_slam_anchored"].as_u64() == Some(10),
        "{nn_rows} of {n}"
    );

    let fail = |extra: &[&std::ffi::OsStr]| {
        let r = Command::new(env!("CARGO_BIN_EXE_icd-slam"))
            .args(base)
            .args(extra)
            .arg("--out")
            .arg(root.join("bad.tum"))
            .output()
            .unwrap();
        assert_eq!(
            r.status.code(),
            Some(2),
            "stderr: {}",
            String::from_utf8_lossy(&r.stderr)
        );
        String::from_utf8_lossy(&r.stderr).into_owned()
    };
    assert!(fail(&[]).contains("--weights"));
    let w: &std::ffi::OsStr = run.as_os_str();
    assert!(
        fail(&["--weights".as_ref(), w, "--omega-accel=-1".as_ref()]).contains("--omega-accel")
    );
    assert!(
        fail(&["--weights".as_ref(), w, "--nn-variance-scale=0".as_ref()])
            .contains("--nn-variance-scale")
    );
    let missing = root.join("no-such-run");
    let msg = fail(&["--weights".as_ref(), missing.as_os_str()]);
    assert!(msg.contains(missing.to_str().unwrap()), "{msg}");
    let slow = root.join("run200");
    common::export_random_model(&slow, 200, 200.0, 1);
    let msg = fail(&["--weights".as_ref(), slow.as_os_str()]);
    assert!(msg.contains("IMU rate mismatch"), "{msg}");
    assert!(!root.join("bad.tum").exists());
    let _ = std::fs::remove_dir_all(&root);
}

/// Sensor faults through the binary: a gyro bit flip (1e30 rad/s) is refused with file:line,
/// exit code 2 and the repair flag named; with `--drop-implausible-samples` the run goes on and
/// says what it dropped. A 1-s IMU gap is a warning at load and a fault in the run, reported on
/// stderr and in the summary, and no written coordinate leaves a 1-km box.
#[test]
fn cli_refuses_a_bit_flip_repairs_it_on_request_and_reports_an_imu_gap() {
    let root = std::env::temp_dir().join(format!("icd-slam-cli-faults-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let dir = root.join("analytic");
    write_sequence(&dir);
    let imu_path = dir.join("imu.txt");
    let clean = uzh::read_imu(&imu_path).unwrap();
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_icd-slam"))
            .args(["--data", root.to_str().unwrap(), "--sequence", "analytic"])
            .args([
                "--mode",
                "baseline",
                "--init-from-groundtruth",
                "--deterministic",
            ])
            .args(extra)
            .arg("--out")
            .arg(root.join("est.tum"))
            .output()
            .unwrap()
    };
    // The bit flip: sample 3000 (t ≈ 3 s).
    let mut flipped = clean.clone();
    flipped[3000].gyro_rad_s.y = 1e30;
    uzh::write_imu(&imu_path, &flipped, &["# analytic test sequence"]).unwrap();
    let out = run(&[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    // Line = 1 comment + the header + 3000 earlier samples + 1.
    assert!(
        stderr.contains("imu.txt:3003") && stderr.contains("--drop-implausible-samples"),
        "{stderr}"
    );
    let out = run(&["--drop-implausible-samples"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("repaired:") && stderr.contains("imu.txt:3003"),
        "{stderr}"
    );

    // A 1-s gap from t = 2.5 s.
    let t0 = clean[0].t_s;
    let gap: Vec<_> = clean
        .iter()
        .copied()
        .filter(|s| !(s.t_s >= t0 + 2.5 && s.t_s < t0 + 3.5))
        .collect();
    uzh::write_imu(&imu_path, &gap, &["# analytic test sequence"]).unwrap();
    let out = run(&[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("the IMU log has 1 gap") && stderr.contains("warning: imu gap at t = 2.4"),
        "{stderr}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("est.json")).unwrap()).unwrap();
    assert_eq!(summary["faults"][0]["kind"], "imu_gap", "{summary}");
    let text = std::fs::read_to_string(root.join("est.tum")).unwrap();
    for r in text.lines().filter(|l| !l.starts_with('#')) {
        let f: Vec<f64> = r.split(' ').map(|x| x.parse().unwrap()).collect();
        assert!(f[1..4].iter().all(|x| x.abs() < 1000.0), "row {r:?}");
    }
    let _ = std::fs::remove_dir_all(&root);
}
