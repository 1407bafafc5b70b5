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
    // Every sequence's content fingerprint: its simulator settings.
    let recorded = meta["training_data"].as_object().unwrap();
    assert_eq!(recorded.len(), 2, "{recorded:?}");
    let seq = "indoor_forward_10";
    assert_eq!(
        recorded[seq],
        icd_data::fingerprint::sequence_fingerprint(&data.join(seq)).unwrap()
    );
    assert!(recorded[seq].as_str().unwrap().starts_with("sim.json:"));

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

/// `TrainRequest::run` (what experiments' `--train` calls) is the binary's run: the same
/// weights, metrics and data_source.json for the same flags.
#[test]
fn the_library_request_trains_what_the_binary_trains() {
    use icd_train::config::Profile;
    use icd_train::request::TrainRequest;

    let data = tmp("libdata");
    two_sequence_dataset(&data);
    let by_bin = tmp("librun-bin");
    let out = smoke_command(&data, &by_bin).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let by_lib = tmp("librun-lib");
    let request = TrainRequest {
        data: Some(data.clone()),
        out: Some(by_lib.clone()),
        profile: Profile::Smoke,
        test_sequences: Some(vec!["indoor_forward_9".into()]),
        ..TrainRequest::default()
    };
    let outcome = request.run().unwrap();
    assert_eq!(outcome.export_dir, Some(by_lib.join("export")));
    let read = |dir: &std::path::Path, f: &str| std::fs::read(dir.join(f)).unwrap();
    assert_eq!(
        read(&by_bin, "export/model.bpk"),
        read(&by_lib, "export/model.bpk")
    );
    assert_eq!(read(&by_bin, "config.toml"), read(&by_lib, "config.toml"));
    let without_seconds = |dir: &std::path::Path| {
        icd_train::metrics::read_csv(&dir.join("metrics.csv"))
            .unwrap()
            .into_iter()
            .map(|mut m| {
                m.seconds = 0.0;
                m
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(without_seconds(&by_bin), without_seconds(&by_lib));
    assert_eq!(
        read(&by_bin, "data_source.json"),
        read(&by_lib, "data_source.json")
    );
    for d in [&data, &by_bin, &by_lib] {
        std::fs::remove_dir_all(d).unwrap();
    }
}
