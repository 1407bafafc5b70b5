//! End-to-end report commands on a small dataset assembled from the APE fixtures, so the
//! Table II numbers have an independent truth: evo's own `-a` results for the same files.

use experiments::pipeline::{self, RunInputs};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ape")
}

fn evo_stats(run_id: &str) -> Value {
    let e: Value =
        serde_json::from_str(&std::fs::read_to_string(fixtures().join("expected.json")).unwrap())
            .unwrap();
    e["runs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["id"] == run_id)
        .unwrap()["stats"]
        .clone()
}

/// DATA/<seq>/groundtruth.txt + sim.json, RUN/trajectories/<seq>.{baseline,icd}[.blackout].tum,
/// RUN/metrics.csv. indoor_forward_6 uses the `rates` pair, indoor_forward_3 the `sim3` pair
/// (baseline and ICD are the same file, so the improvement must be exactly 0).
fn make_world(tag: &str) -> (PathBuf, PathBuf, PathBuf) {
    let root = std::env::temp_dir().join(format!("exp-pipeline-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let (data, run) = (root.join("data"), root.join("run"));
    let traj = run.join("trajectories");
    std::fs::create_dir_all(&traj).unwrap();
    for (seq, case) in [("indoor_forward_6", "rates"), ("indoor_forward_3", "sim3")] {
        let d = data.join(seq);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::copy(
            fixtures().join(format!("{case}_ref.tum")),
            d.join("groundtruth.txt"),
        )
        .unwrap();
        std::fs::write(d.join("sim.json"), "{}").unwrap();
        // A short IMU log: only its first stamp matters here (blackouts count from it).
        let imu: Vec<icd_data::ImuSample> = (0..5)
            .map(|i| icd_data::ImuSample {
                t_s: 0.5 + i as f64 * 0.01,
                gyro_rad_s: nalgebra::Vector3::zeros(),
                acc_m_s2: nalgebra::Vector3::new(0.0, 0.0, 9.81),
            })
            .collect();
        icd_data::formats::uzh::write_imu(&d.join("imu.txt"), &imu, &[]).unwrap();
        for name in ["baseline", "icd", "baseline.blackout", "icd.blackout"] {
            std::fs::copy(
                fixtures().join(format!("{case}_est.tum")),
                traj.join(format!("{seq}.{name}.tum")),
            )
            .unwrap();
        }
    }
    // icd-slam's run summary carries the blackout of indoor_forward_6 (relative seconds).
    std::fs::write(
        traj.join("indoor_forward_6.icd.blackout.json"),
        r#"{"sequence":"indoor_forward_6","blackout":[0.5,1.0]}"#,
    )
    .unwrap();
    // metrics.csv as icd-train writes it: losses falling, the NLL going negative in phase 2.
    let rows: Vec<icd_train::metrics::EpochMetrics> = (1..=20)
        .map(|e| {
            let loss = 1.0 / e as f64;
            let nll = 0.5 - 0.1 * e as f64;
            icd_train::metrics::EpochMetrics {
                epoch: e,
                phase: if e <= 10 { 1 } else { 2 },
                lr: 0.002 / (1 + e / 8) as f64,
                train: [loss, loss, loss, nll, 0.0],
                val: [loss, loss, loss, nll, 0.0],
                val_cal_nll: nll,
                seconds: 1.0,
            }
        })
        .collect();
    let csv = icd_train::metrics::to_csv(&rows);
    std::fs::write(run.join("metrics.csv"), csv).unwrap();
    (data, run, root.join("reports/test"))
}

#[test]
fn all_writes_tables_with_evo_numbers_and_lists_what_is_missing() {
    let (data, run, out) = make_world("all");
    let mut inputs = RunInputs::new(&data, &run, &out);
    inputs.sequences = vec!["indoor_forward_6".into(), "indoor_forward_3".into()];
    inputs.trajectories = Some(run.join("trajectories"));
    inputs.blackouts = vec![pipeline::parse_blackout("indoor_forward_3=1.0:2.0").unwrap()];
    let outcome =
        pipeline::full_report(&inputs, pipeline::FullReport::All, "experiments all (test)")
            .unwrap();

    let t2: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("tables/table2.json")).unwrap())
            .unwrap();
    let rows = t2["rows"].as_array().unwrap();
    // Methods by the start of their cell: the report's own run, the paper's published row.
    let method = |src: &str| match src {
        "ours" => "this report's run",
        _ => experiments::report::tables::PAPER_PUBLISHED,
    };
    let is = |r: &Value, seq: &str, src: &str| {
        r[0] == seq && r[1].as_str().is_some_and(|m| m.starts_with(method(src)))
    };
    let find = |seq: &str, src: &str| {
        rows.iter()
            .find(|r| is(r, seq, src))
            .unwrap_or_else(|| panic!("{seq}/{src}"))
    };
    for (seq, run_id) in [("ind_frw_6", "rates_a"), ("ind_frw_3", "sim3_a")] {
        let s = evo_stats(run_id);
        let r = find(seq, "ours");
        for (col, stat) in [(2, "max"), (3, "mean"), (4, "max"), (5, "mean")] {
            let (ours, evo) = (r[col].as_f64().unwrap(), s[stat].as_f64().unwrap());
            assert!(
                (ours - evo).abs() < 1e-9,
                "{seq} col {col}: {ours} vs evo {evo}"
            );
        }
        assert_eq!(r[6].as_f64().unwrap(), 0.0);
        assert_eq!(r[7].as_f64().unwrap(), 0.0);
    }
    // Paper rows sit beside ours; a paper-only row for the sequence we did not evaluate.
    assert_eq!(find("ind_frw_9", "paper")[3].as_f64().unwrap(), 5.35);
    assert!(!rows.iter().any(|r| is(r, "ind_frw_9", "ours")));
    assert!(t2["title"].as_str().unwrap().contains("SIMULATED DATA"));
    let csv = std::fs::read_to_string(out.join("tables/table2.csv")).unwrap();
    assert!(csv.starts_with("sequence,method,baseline_max_m,"));
    assert!(out.join("tables/table3.md").is_file());

    for f in [
        "fig4_trajectory_indoor_forward_6.png",
        "fig5_blackout_indoor_forward_3.png",
        "training_curves.png",
    ] {
        assert!(
            experiments::figures::is_nontrivial_png(&out.join("figures").join(f), 20_000),
            "{f}"
        );
    }
    let readme = std::fs::read_to_string(&outcome.readme).unwrap();
    assert!(readme.contains("> **SIMULATED DATA.**"));
    assert!(readme.contains("![indoor_forward_6: top view"));
    assert!(readme.contains("## Not produced"));
    // Both blackout intervals were found (CLI option for frw_3, icd-slam summary for frw_6).
    assert!(
        !readme.contains("interval unknown") && !readme.contains("interval not shaded"),
        "{readme}"
    );
    let iv = pipeline::blackout_interval(&inputs, "indoor_forward_6")
        .unwrap()
        .unwrap();
    assert!(
        (iv.0 - 1.0).abs() < 1e-12 && (iv.1 - 1.5).abs() < 1e-12,
        "{iv:?}"
    );
    let iv = pipeline::blackout_interval(&inputs, "indoor_forward_3")
        .unwrap()
        .unwrap();
    assert!(
        (iv.0 - 1.5).abs() < 1e-12 && (iv.1 - 2.5).abs() < 1e-12,
        "{iv:?}"
    );
    let missing: Vec<&str> = outcome.missing.iter().map(|(w, _)| w.as_str()).collect();
    assert_eq!(
        missing,
        [
            "Table I and Fig. 3",
            "uncertainty table and calibration plot"
        ]
    );
    assert!(outcome.missing[0].1.contains("ICD-Net inference"));
    assert!(readme.contains(
        "## Table I and Fig. 3 — network only\n\n*Not produced* — missing ICD-Net inference"
    ));
    cleanup(&data);
}

/// Removes a test world (the parent of `data`) unless EXP_KEEP_OUTPUT is set.
fn cleanup(data: &Path) {
    if std::env::var_os("EXP_KEEP_OUTPUT").is_none() {
        let _ = std::fs::remove_dir_all(data.parent().unwrap());
    }
}

/// Runs `experiments SUB --data DATA --weights RUN --out OUT` reading the test world's
/// trajectories only (`--no-estimator`), plus `extra` arguments.
fn run_cli(sub: &str, data: &Path, run: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_experiments"));
    c.arg(sub)
        .arg("--data")
        .arg(data)
        .arg("--weights")
        .arg(run)
        .arg("--out")
        .arg(out);
    if sub != "table1" {
        c.arg("--no-estimator")
            .arg("--trajectories")
            .arg(run.join("trajectories"));
    }
    c.args(extra).output().unwrap()
}

#[test]
fn cli_fails_clearly_when_upstream_pieces_are_missing() {
    let (data, run, out) = make_world("cli");
    // No trajectories for indoor_forward_9 (a default sequence): table2 names the file and the
    // icd-slam command that makes it.
    let o = run_cli("table2", &data, &run, &out, &[]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("missing ground truth") && err.contains("indoor_forward_9"),
        "{err}"
    );
    let o = run_cli("table1", &data, &run, &out, &[]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("missing ICD-Net inference"));
    // With the sequences that exist, table2 succeeds; the icd trajectory removed → clear error.
    std::fs::remove_file(run.join("trajectories/indoor_forward_3.icd.tum")).unwrap();
    let seqs = ["--sequences", "indoor_forward_6,indoor_forward_3"];
    let o = run_cli("table2", &data, &run, &out, &seqs);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("indoor_forward_3.icd.tum") && err.contains("cargo run --release -p icd-slam"),
        "{err}"
    );
    // `all` writes what it can and exits non-zero, listing the rest.
    let o = run_cli(
        "all",
        &data,
        &run,
        &out,
        &["--sequences", "indoor_forward_6"],
    );
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("report: "));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("not produced (2)"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(out.join("README.md").is_file());
    cleanup(&data);
}

#[test]
fn ape_cli_json_matches_evo() {
    let f = fixtures();
    let o = Command::new(env!("CARGO_BIN_EXE_experiments"))
        .args([
            "ape",
            f.join("sim3_ref.tum").to_str().unwrap(),
            f.join("sim3_est.tum").to_str().unwrap(),
            "-a",
            "-s",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success());
    let j: Value = serde_json::from_slice(&o.stdout).unwrap();
    let s = evo_stats("sim3_as");
    for k in ["rmse", "mean", "median", "std", "min", "max", "sse"] {
        assert!(
            (j["stats"][k].as_f64().unwrap() - s[k].as_f64().unwrap()).abs() < 1e-9,
            "{k}"
        );
    }
    assert_eq!(j["n_matched"], 151);
}

/// Predictions = true displacement + a constant offset c per window, so the integrated error
/// at the k-th window end is k·c: Table I values follow by hand.
#[test]
fn table1_and_uncertainty_from_predictions_csv() {
    let (data, run, out) = make_world("pred");
    let pred_dir = run.join("predictions");
    std::fs::create_dir_all(&pred_dir).unwrap();
    let c = [0.1, -0.2, 0.05];
    let lv = (0.15f64 * 0.15).ln();
    for (seq, n) in [("indoor_forward_6", 3), ("indoor_forward_3", 4)] {
        let gt = experiments::tum::read_tum(&data.join(seq).join("groundtruth.txt")).unwrap();
        let at = |t: f64| gt.iter().find(|p| p.t_s == t).unwrap().position_m;
        let mut csv = String::from("t_start_s,t_end_s,dx,dy,dz,logvar_x,logvar_y,logvar_z\n");
        for k in 0..n {
            let (t0, t1) = (k as f64, k as f64 + 1.0);
            let d = at(t1) - at(t0);
            csv.push_str(&format!(
                "{t0},{t1},{},{},{},{lv},{lv},{lv}\n",
                d.x + c[0],
                d.y + c[1],
                d.z + c[2]
            ));
        }
        std::fs::write(pred_dir.join(format!("{seq}.predictions.csv")), csv).unwrap();
    }
    let mut inputs = RunInputs::new(&data, &run, &out);
    inputs.sequences = vec!["indoor_forward_6".into(), "indoor_forward_3".into()];
    inputs.predictions = Some(pred_dir);
    pipeline::table1_report(&inputs, "experiments table1 (test)").unwrap();
    let t1: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("tables/table1.json")).unwrap())
            .unwrap();
    let rows = t1["rows"].as_array().unwrap();
    let norm_c = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
    // Mean (= median) of k over k = 1..n is (n+1)/2.
    for (seq, n) in [("ind_frw_6", 3.0), ("ind_frw_3", 4.0)] {
        let r = rows.iter().find(|r| r[0] == seq && r[1] == "ours").unwrap();
        let m = (n + 1.0) / 2.0;
        let want = [
            m * 0.1,
            m * 0.2,
            m * 0.05,
            m * 0.1,
            m * 0.2,
            m * 0.05,
            m * norm_c,
            m * norm_c,
        ];
        for (j, w) in want.iter().enumerate() {
            let v = r[2 + j].as_f64().unwrap();
            assert!((v - w).abs() < 1e-9, "{seq} column {}: {v} vs {w}", 2 + j);
        }
    }
    for seq in ["indoor_forward_6", "indoor_forward_3"] {
        assert!(experiments::figures::is_nontrivial_png(
            &out.join(format!("figures/fig3_xyz_{seq}.png")),
            20_000
        ));
    }
    pipeline::uncertainty_report(&inputs, "experiments uncertainty (test)").unwrap();
    let u: Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("tables/uncertainty.json")).unwrap(),
    )
    .unwrap();
    let r = &u["rows"][0];
    // |e| = (0.1, 0.2, 0.05) against σ = 0.15: x and z inside 1σ, y inside 2σ only.
    assert_eq!(
        [r[3].as_f64(), r[4].as_f64(), r[5].as_f64()],
        [Some(100.0), Some(0.0), Some(100.0)]
    );
    assert_eq!(
        [r[6].as_f64(), r[7].as_f64(), r[8].as_f64()],
        [Some(100.0), Some(100.0), Some(100.0)]
    );
    assert!((r[9].as_f64().unwrap() - (0.01 + 0.04 + 0.0025) / 0.0225).abs() < 1e-9);
    assert!(experiments::figures::is_nontrivial_png(
        &out.join("figures/calibration.png"),
        20_000
    ));
    cleanup(&data);
}

/// The real UZH-FPV ground truth beside the checkout (read-only; skipped when absent) loads
/// through the pipeline's reader and is not labelled simulated.
#[test]
fn real_ground_truth_loads_when_present() {
    let Some(shared) = icd_data::dataset::shared_data_dir() else {
        eprintln!("skipped: shared data directory not found (set ICD_SHARED_DATA)");
        return;
    };
    let data = shared.join("uzh-fpv-gt");
    let gt = pipeline::load_ground_truth(&data, "indoor_forward_9").unwrap();
    assert_eq!(gt.len(), 14400);
    assert!(!pipeline::dataset_is_simulated(&data).unwrap());
    // APE of the ground truth against itself shifted by 1 cm in z is 1 cm everywhere.
    let est: Vec<_> = gt
        .iter()
        .step_by(50)
        .map(|p| icd_data::PoseSample {
            position_m: p.position_m + nalgebra::Vector3::new(0.0, 0.0, 0.01),
            ..*p
        })
        .collect();
    let r = experiments::ape::ape(&gt, &est, &Default::default()).unwrap();
    assert_eq!(r.errors.len(), est.len());
    assert!((r.stats.max - 0.01).abs() < 1e-9 && (r.stats.min - 0.01).abs() < 1e-9);
}
