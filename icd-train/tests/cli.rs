//! The `icd-train` binary: clear errors with a non-zero exit on bad input, and a smoke run on a
//! small simulated dataset in the UZH-FPV layout (made with icd-data's simulator) that writes
//! the documented run directory and can be resumed.

mod common;

use common::{bin, smoke_command, two_sequence_dataset};

fn tmp(name: &str) -> std::path::PathBuf {
    common::tmp("cli", name)
}

#[test]
fn missing_dataset_and_bad_options_fail_clearly() {
    let out = bin()
        .args(["--data", "/nonexistent/icd-data", "--profile", "smoke"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/nonexistent/icd-data") && err.contains("does not exist"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");

    let out = bin()
        .args(["--backend", "cuda", "--data", "/tmp"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown backend"));

    let dir = tmp("noresume");
    let out = bin()
        .args(["--resume", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nothing to resume"));
}

#[test]
fn smoke_run_on_simulated_sequences_writes_the_run_directory() {
    let data = tmp("data");
    two_sequence_dataset(&data);
    let run = tmp("run");
    let out = smoke_command(&data, &run).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(
        stdout.contains("run directory")
            && stdout.contains("displacement MAE")
            && stdout.contains("mean predicted sigma"),
        "{stdout}"
    );
    // Not a terminal here: one plain progress line per epoch.
    assert_eq!(
        stderr.lines().filter(|l| l.starts_with("epoch ")).count(),
        4,
        "{stderr}"
    );
    for f in [
        "config.toml",
        "data_source.json",
        "metrics.csv",
        "summary.json",
        "export/model.bpk",
        "export/metadata.json",
    ] {
        assert!(run.join(f).is_file(), "{f}");
    }
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("export/metadata.json")).unwrap())
            .unwrap();
    assert_eq!(meta["model"]["samples"], 1000, "1 kHz IMU → T = 1000");
    assert!(meta["dataset"].as_str().unwrap().contains("SIMULATED"));

    // Resuming a finished run trains nothing more and exports again.
    let out = bin()
        .args(["--resume", "--profile", "smoke", "--out"])
        .arg(&run)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        String::from_utf8_lossy(&out.stderr)
            .lines()
            .filter(|l| l.starts_with("epoch "))
            .count(),
        0
    );
    std::fs::remove_dir_all(&data).unwrap();
    std::fs::remove_dir_all(&run).unwrap();
}
