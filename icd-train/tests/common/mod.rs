//! What the binary's integration tests (`cli.rs`, `repair.rs`) share: fresh temporary
//! directories, the two-sequence simulated dataset in the UZH-FPV layout, and the smoke-profile
//! command line that tests `indoor_forward_9`.

// Each test file uses its own subset of these helpers.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use icd_data::sim::synth::{SynthOptions, synthesize};

/// The `icd-train` binary of this build.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_icd-train"))
}

/// `$TMP/icd-train-<test>-<name>-<pid>`, removed if it exists.
pub fn tmp(test: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("icd-train-{test}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Simulates `indoor_forward_9` and `indoor_forward_10` into `dir`.
pub fn two_sequence_dataset(dir: &Path) {
    let opts = SynthOptions {
        sequences: Some(vec!["indoor_forward_9".into(), "indoor_forward_10".into()]),
        progress: false,
        ..SynthOptions::default()
    };
    synthesize(dir, &opts).unwrap();
}

/// `icd-train --profile smoke --test-sequences indoor_forward_9 --data DATA --out RUN`.
pub fn smoke_command(data: &Path, run: &Path) -> Command {
    let mut c = bin();
    c.args([
        "--profile",
        "smoke",
        "--test-sequences",
        "indoor_forward_9",
        "--data",
    ])
    .arg(data)
    .arg("--out")
    .arg(run);
    c
}
