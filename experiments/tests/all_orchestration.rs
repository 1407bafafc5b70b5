//! `experiments all` end to end on a tiny simulated dataset: `--train` makes smoke weights with
//! the icd-train library, the estimator runs through the icd-slam library (baseline / ICD ×
//! blackout / none), and the report states what it used. A second invocation re-uses the runs
//! (same settings), `--rerun-estimator` reproduces them byte for byte (deterministic solver
//! settings, parallel runs), and the Table II numbers are the APE of the written trajectories.

use experiments::ape::{Alignment, ApeOptions, ape};
use icd_data::PoseSample;
use icd_data::sim::{SynthOptions, TrajectorySource, synthesize};
use nalgebra::{UnitQuaternion, Vector3};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The paper's three test sequences (4 s each) and a 12-s training-only one (the paper split
/// keeps the test sequences' first two chunks for testing; the training ranges must hold a
/// validation window).
const SEQUENCES: [(&str, f64); 4] = [
    ("indoor_forward_3", 4.0),
    ("indoor_forward_6", 4.0),
    ("indoor_forward_9", 4.0),
    ("indoor_forward_5", 12.0),
];

/// A flight per sequence (ellipse at 2–3 m/s with a height wave, heading along the velocity so
/// the forward camera looks where it flies), written as UZH-FPV ground truth and turned into
/// IMU + feature tracks by the simulator (spline source, seed 1).
fn tiny_dataset(root: &Path) -> PathBuf {
    let gt_dir = root.join("gt");
    for (k, (seq, duration_s)) in SEQUENCES.iter().enumerate() {
        let phase = k as f64;
        let poses: Vec<PoseSample> = (0..=(duration_s * 500.0) as usize)
            .map(|i| {
                let t = i as f64 / 500.0;
                let a = 0.8 * t + phase;
                let p = Vector3::new(3.0 * a.cos(), 2.0 * a.sin(), 1.5 + 0.3 * (1.3 * t).sin());
                let v = Vector3::new(-3.0 * a.sin(), 2.0 * a.cos(), 0.0);
                PoseSample {
                    t_s: 100.0 + t,
                    position_m: p,
                    orientation: UnitQuaternion::from_euler_angles(0.0, 0.0, v.y.atan2(v.x)),
                }
            })
            .collect();
        icd_data::formats::uzh::write_groundtruth(
            &gt_dir.join(seq).join("groundtruth.txt"),
            &poses,
            &["# test trajectory"],
        )
        .unwrap();
    }
    let data = root.join("data");
    synthesize(
        &data,
        &SynthOptions {
            source: TrajectorySource::GroundTruthDir(gt_dir),
            jobs: 2,
            progress: false,
            ..SynthOptions::default()
        },
    )
    .unwrap();
    data
}

fn all(data: &Path, run: &Path, out: &Path, extra: &[&str]) -> (String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_experiments"))
        .arg("all")
        .arg("--data")
        .arg(data)
        .arg("--weights")
        .arg(run)
        .arg("--out")
        .arg(out)
        .args([
            "--sequences",
            "indoor_forward_9",
            "--blackout",
            "indoor_forward_9=1.5:2.5",
            "--init-from-groundtruth",
            "--threads",
            "2",
        ])
        .args(extra)
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    );
    assert!(o.status.success(), "stdout:\n{stdout}\nstderr:\n{stderr}");
    (stdout, stderr)
}

fn read_json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn all_trains_runs_the_estimator_and_reports_its_settings() {
    let root = std::env::temp_dir().join(format!("exp-all-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let data = tiny_dataset(&root);
    let (run, out) = (root.join("run"), root.join("report"));
    all(&data, &run, &out, &["--train", "--train-profile", "smoke"]);

    // --train made the weights with the smoke profile.
    assert!(run.join("export/metadata.json").is_file());
    let readme = std::fs::read_to_string(out.join("README.md")).unwrap();
    assert!(readme.contains("--profile smoke"), "{readme}");
    assert!(readme.contains("(`--train`)"));
    // Regeneration commands first, with the spline source of the dataset.
    let pre = readme
        .find("```sh\ncargo run --release -p icd-data -- synth")
        .unwrap();
    assert!(pre < readme.find("## Provenance").unwrap());
    assert!(readme.contains("--trajectories") && readme.contains("--seed 1"));
    assert!(
        readme.contains("**Real trajectories, simulated sensors**")
            || readme.contains("Real trajectories")
    );
    assert!(readme.contains("Estimator initialization: **from ground truth**"));
    assert!(
        readme.contains(
            "| estimator initialization | from ground truth (`--init-from-groundtruth`) |"
        )
    );
    assert!(!readme.contains("## Not produced"), "{readme}");

    // Eight runs, each with its settings recorded next to the trajectory: the report's
    // baseline and ICD run, and the paper's recipe with its Kalibr-noise baseline, each
    // without and with the blackout (no body weights: no working version, and the tables
    // say how to make it).
    let runs = read_json(&out.join("tables/estimator_runs.json"));
    let rows = runs["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 8, "{rows:?}");
    let t2 = std::fs::read_to_string(out.join("tables/table2.md")).unwrap();
    assert!(
        t2.contains("the paper's recipe: paper factor + paper network, raw σ, Kalibr IMU noise"),
        "{t2}"
    );
    assert!(t2.contains("The working version (displacement factor + body network, calibrated σ) is not in this table: no `--body-weights`"), "{t2}");
    assert!(rows.iter().all(|r| r[3] == "ran"), "{rows:?}");
    let traj = out.join("trajectories");
    let summary = read_json(&traj.join("indoor_forward_9.icd.blackout.json"));
    assert_eq!(
        summary["experiments"]["blackout_s"],
        serde_json::json!([1.5, 2.5])
    );
    assert_eq!(summary["experiments"]["init_from_groundtruth"], true);
    assert_eq!(summary["experiments"]["deterministic"], true);
    assert!(summary["nn_measurements"].as_u64().unwrap() > 0);
    assert_eq!(summary["network"]["profile"], "smoke");

    // Table II is the evo-rule APE of the trajectories written (SE(3)-aligned).
    let gt = experiments::pipeline::load_ground_truth(&data, "indoor_forward_9").unwrap();
    let opts = ApeOptions {
        alignment: Alignment::Se3,
        ..Default::default()
    };
    let t2 = read_json(&out.join("tables/table2.json"));
    let ours = t2["rows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| {
            r[0] == "ind_frw_9"
                && r[1]
                    .as_str()
                    .is_some_and(|m| m.starts_with("this report's run"))
        })
        .unwrap()
        .clone();
    for (mode, col) in [("baseline", 3), ("icd", 5)] {
        let est =
            experiments::tum::read_tum(&traj.join(format!("indoor_forward_9.{mode}.tum"))).unwrap();
        let a = ape(&gt, &est, &opts).unwrap();
        assert!(
            (ours[col].as_f64().unwrap() - a.stats.mean).abs() < 1e-12,
            "{mode}"
        );
    }

    // Same settings again: the runs are re-used and the tables do not change.
    let tum = |name: &str| std::fs::read(traj.join(name)).unwrap();
    let before = tum("indoor_forward_9.icd.blackout.tum");
    let t2_before = std::fs::read(out.join("tables/table2.json")).unwrap();
    all(&data, &run, &out, &[]);
    let rows = read_json(&out.join("tables/estimator_runs.json"))["rows"].clone();
    assert!(
        rows.as_array().unwrap().iter().all(|r| r[3] == "reused"),
        "{rows:?}"
    );
    assert_eq!(
        std::fs::read(out.join("tables/table2.json")).unwrap(),
        t2_before
    );
    // Forced re-run: byte-identical trajectories (the solver's time cap is lifted).
    all(&data, &run, &out, &["--rerun-estimator"]);
    assert_eq!(tum("indoor_forward_9.icd.blackout.tum"), before);
    // --no-estimator only reads: the blackout comes from the run summaries.
    let o = Command::new(env!("CARGO_BIN_EXE_experiments"))
        .args(["all", "--sequences", "indoor_forward_9", "--no-estimator"])
        .arg("--data")
        .arg(&data)
        .arg("--weights")
        .arg(&run)
        .arg("--out")
        .arg(root.join("report2"))
        .arg("--trajectories")
        .arg(&traj)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r2 = std::fs::read_to_string(root.join("report2/README.md")).unwrap();
    assert!(r2.contains("not run by this command (`--no-estimator`)"));
    let b = read_json(&root.join("report2/tables/blackouts.json"));
    assert_eq!(b["rows"][0][1].as_f64(), Some(1.5), "{b}");
    assert_eq!(b["rows"][0][4], "run summary");
    if std::env::var_os("EXP_KEEP_OUTPUT").is_none() {
        let _ = std::fs::remove_dir_all(&root);
    }
}

/// `all --ablation --blackout-sweep` with a smoke-trained paper network and a smoke-trained
/// body network: every ablation and sweep APE cell is the evo-rule APE of the trajectory the
/// row wrote, the shared runs (baseline, no blackout) equal Table II's, the body rows read no
/// ground truth while the paper and oracle rows say they do, and the regeneration commands
/// train both networks.
#[test]
fn ablation_and_sweep_cells_are_the_ape_of_their_runs() {
    use icd_train::config::{Profile, Selection, TrainConfig};
    let root = std::env::temp_dir().join(format!("exp-studies-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let data = tiny_dataset(&root);
    let (run, body, out) = (root.join("run"), root.join("body"), root.join("report"));
    // A smoke-sized body network (the body profile's formulation, augmentation, selection
    // and calibration on the smoke schedule).
    let mut cfg = TrainConfig::profile(Profile::Smoke, 0);
    cfg.model.formulation = icd_model::Formulation::Body;
    cfg.augmentation = icd_train::augment::AugmentationConfig::tlio();
    cfg.selection = Selection::CalibratedNll;
    cfg.apply_variance_calibration = true;
    let cfg_path = root.join("body.toml");
    std::fs::write(&cfg_path, cfg.to_toml()).unwrap();
    icd_train::cli::run(
        [
            "icd-train".into(),
            "--data".into(),
            data.clone().into_os_string(),
            "--out".into(),
            body.clone().into_os_string(),
            "--config".into(),
            cfg_path.into_os_string(),
        ]
        .to_vec(),
    )
    .unwrap();
    let body_arg = body.to_str().unwrap();
    all(
        &data,
        &run,
        &out,
        &[
            "--train",
            "--train-profile",
            "smoke",
            "--ablation",
            "--blackout-sweep",
            "--body-weights",
            body_arg,
        ],
    );
    let readme = std::fs::read_to_string(out.join("README.md")).unwrap();
    assert!(!readme.contains("## Not produced"), "{readme}");
    assert!(readme.contains("## Ablation") && readme.contains("## Blackout-length sweep"));
    // Both networks' training commands (the body run's profile is its config's, smoke).
    assert!(
        readme.contains(&format!("--out {body_arg} --profile smoke --seed 0")),
        "{readme}"
    );
    for f in ["ablation.png", "blackout_sweep.png"] {
        assert!(experiments::figures::is_nontrivial_png(
            &out.join("figures").join(f),
            10_000
        ));
    }
    let gt = experiments::pipeline::load_ground_truth(&data, "indoor_forward_9").unwrap();
    let opts = ApeOptions {
        alignment: Alignment::Se3,
        ..Default::default()
    };
    let traj = out.join("trajectories");
    let mean_ape = |file: &str| {
        let est = experiments::tum::read_tum(&traj.join(file)).unwrap();
        ape(&gt, &est, &opts).unwrap().stats.mean
    };
    let close = |a: &Value, b: f64, what: &str| {
        assert!(
            (a.as_f64().unwrap() - b).abs() < 1e-12,
            "{what}: {a} vs {b}"
        );
    };
    let ab = read_json(&out.join("tables/ablation.json"));
    let rows = ab["rows"].as_array().unwrap();
    let tags = [
        "baseline",
        "baseline-kalibr",
        "paper",
        "disp-paper-raw",
        "disp-paper-cal",
        "body-cal",
        "body-whole-second",
        "body-no-reattach",
        "body-kalibr",
        "body-no-huber",
        "body-independent",
        "body-1hz",
        "body-cal-gate",
        "oracle-0.3",
        "oracle-0.3-body",
        "oracle-0.3-full-rotation",
    ];
    assert_eq!(rows.len(), tags.len());
    // Columns: 8 = Table II mean APE, 9 = its improvement, 10 / 11 = its mean / worst ratio
    // (equal on one sequence), 12 = Table III mean APE, 17 = ground truth. The Kalibr rows are compared with the Kalibr baseline.
    let base = mean_ape("indoor_forward_9.baseline.tum");
    let base_kalibr = mean_ape("indoor_forward_9.baseline-kalibr.tum");
    for (row, tag) in rows.iter().zip(tags) {
        let normal = mean_ape(&format!("indoor_forward_9.{tag}.tum"));
        close(&row[8], normal, tag);
        close(
            &row[12],
            mean_ape(&format!("indoor_forward_9.{tag}.blackout.tum")),
            tag,
        );
        if !tag.starts_with("baseline") {
            let b = if matches!(tag, "paper" | "body-kalibr") {
                base_kalibr
            } else {
                base
            };
            close(&row[9], 100.0 * (b - normal) / b, tag);
            close(&row[10], normal / b, tag);
            close(&row[11], normal / b, tag);
        }
        // Every run here starts from the ground truth (`--init-from-groundtruth`); beyond
        // that only the world-frame paper network and oracle (Procrustes) and the oracles
        // read it.
        let gt_used = row[17].as_str().unwrap();
        assert!(
            gt_used.contains("--init-from-groundtruth"),
            "{tag}: {gt_used}"
        );
        let (procrustes, oracle) = (gt_used.contains("Procrustes"), gt_used.contains("oracle"));
        match tag {
            t if t.starts_with("baseline") || t.starts_with("body-") => {
                assert!(!procrustes && !oracle, "{tag}")
            }
            "oracle-0.3-body" => assert!(oracle && !procrustes, "{tag}: {gt_used}"),
            t if t.starts_with("oracle") => assert!(oracle && procrustes, "{tag}: {gt_used}"),
            _ => assert!(procrustes && !oracle, "{tag}: {gt_used}"),
        }
    }
    // The ablation's baseline is Table II's baseline run.
    let t2 = read_json(&out.join("tables/table2.json"));
    let ours = t2["rows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| {
            r[0] == "ind_frw_9"
                && r[1]
                    .as_str()
                    .is_some_and(|m| m.starts_with("this report's run"))
        })
        .unwrap()
        .clone();
    close(&ours[3], rows[0][8].as_f64().unwrap(), "Table II baseline");
    // Raw and calibrated σ rows of the paper network differ only in coverage.
    assert_eq!(rows[3][2], rows[4][2]);
    // The gated run's summary records the gate.
    let s = read_json(&traj.join("indoor_forward_9.body-cal-gate.json"));
    assert_eq!(s["experiments"]["nn_gate_chi2"], 7.81);
    assert_eq!(s["network"]["formulation"], "body");

    let sw = read_json(&out.join("tables/blackout_sweep.json"));
    let rows = sw["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 4 * 5);
    for row in rows {
        let mode = row[0].as_str().unwrap();
        let tag = match mode {
            m if m.starts_with("baseline") => "baseline",
            m if m.starts_with("paper factor") => "paper",
            m if m.contains("body network") => "body-cal",
            _ => "oracle-0.3",
        };
        let l = row[1].as_f64().unwrap();
        let file = if l == 0.0 {
            format!("indoor_forward_9.{tag}.tum")
        } else {
            format!("indoor_forward_9.{tag}.bo{l}s.tum")
        };
        close(&row[2], mean_ape(&file), &file);
    }
    let s = read_json(&traj.join("indoor_forward_9.baseline.bo4s.json"));
    assert_eq!(
        s["experiments"]["blackout_s"],
        serde_json::json!([1.5, 5.5])
    );
    if std::env::var_os("EXP_KEEP_OUTPUT").is_none() {
        let _ = std::fs::remove_dir_all(&root);
    }
}
