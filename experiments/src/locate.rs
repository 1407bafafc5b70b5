//! Locating and reading the upstream artefacts of a report: the dataset directory (and
//! whether it is simulated), the training run directory, each sequence's ground truth and IMU
//! start, the estimator's trajectories and the blackout interval recorded in their summaries.
//!
//! Every locator fails with [`ExpError::Missing`] naming the missing file and what produces
//! it. Nothing here computes a metric or writes a file.

use crate::error::{ExpError, Result};
use crate::evaluation::tum::read_tum;
use crate::inputs::{Protocol, RunInputs};
pub use crate::runs::trajectory_path;
use icd_data::PoseSample;
use std::path::{Path, PathBuf};

/// The dataset directory must exist; returns whether it is simulated: a `sim.json` at its root
/// or in a sequence directory marks it, unless its top-level `"simulated"` is `false` (the
/// data crate's rule).
pub fn dataset_is_simulated(data: &Path) -> Result<bool> {
    if !data.is_dir() {
        return Err(ExpError::missing(
            format!("dataset directory {}", data.display()),
            "pass --data DIR with a UZH-FPV-layout dataset (make one with `cargo run --release -p icd-data -- synth --out DIR`)",
        ));
    }
    let mut candidates = vec![data.join("sim.json")];
    let entries = std::fs::read_dir(data).map_err(|e| ExpError::io(data, e))?;
    for e in entries {
        candidates.push(
            e.map_err(|e| ExpError::io(data, e))?
                .path()
                .join("sim.json"),
        );
    }
    for p in candidates.iter().filter(|p| p.is_file()) {
        let text = std::fs::read_to_string(p).map_err(|e| ExpError::io(p, e))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| ExpError::parse(p, e.line(), format!("not valid JSON: {e}")))?;
        match v.get("simulated") {
            None | Some(serde_json::Value::Bool(true)) => return Ok(true),
            Some(serde_json::Value::Bool(false)) => {}
            Some(other) => {
                return Err(ExpError::File {
                    path: p.clone(),
                    message: format!(
                        "top-level \"simulated\" must be true or false, found {other}"
                    ),
                });
            }
        }
    }
    Ok(false)
}

pub(crate) fn require_weights(weights: &Path) -> Result<()> {
    if weights.is_dir() {
        Ok(())
    } else {
        Err(ExpError::missing(
            format!("training run directory {}", weights.display()),
            "pass --weights RUN_DIR as exported by `cargo run --release -p icd-train -- --out RUN_DIR`",
        ))
    }
}

/// `RUN/export/metadata.json` as untyped JSON, `None` when missing or not JSON: what a report
/// reads of an export without requiring every field of the current format (older exports,
/// partial ones), leaving the full check to loading the network.
pub fn export_metadata_json(weights: &Path) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(weights.join("export/metadata.json")).ok()?;
    serde_json::from_str(&text).ok()
}

/// Whether `weights` were trained on the data `inputs` evaluates: the export's recorded
/// fingerprint of each evaluated sequence (`training_data` in `export/metadata.json`,
/// `icd_data::fingerprint`) against the dataset's. Differing data is refused unless
/// `--allow-other-data`; returns the sentence the report states (checked, differing but
/// allowed, or not recorded by an older export).
pub fn check_training_data(weights: &Path, inputs: &RunInputs) -> Result<String> {
    let meta_path = weights.join("export").join("metadata.json");
    let trained: Option<std::collections::BTreeMap<String, String>> = export_metadata_json(weights)
        .and_then(|m| serde_json::from_value(m["training_data"].clone()).ok());
    let Some(trained) = trained else {
        return Ok(format!(
            "Training data of `{}`: not recorded (an export older than the training-data fingerprints), so not checked against `{}`.",
            weights.display(),
            inputs.data.display()
        ));
    };
    let dirs: Vec<(&str, std::path::PathBuf)> = inputs
        .sequences
        .iter()
        .map(|s| (s.as_str(), inputs.data.join(s)))
        .filter(|(_, d)| d.is_dir())
        .collect();
    let evaluated =
        icd_data::fingerprint::fingerprints(dirs.iter().map(|(s, d)| (*s, d.as_path())))?;
    let differ = icd_data::fingerprint::differing(&trained, &evaluated);
    let compared = evaluated
        .keys()
        .filter(|k| trained.contains_key(*k))
        .count();
    match (differ.is_empty(), inputs.allow_other_data) {
        (true, _) => Ok(format!(
            "Training data of `{}`: the export's content fingerprints of the dataset it was trained from match `{}` on the {compared} evaluated sequence(s) (whether a sequence was trained on is the split's, not this check's).",
            weights.display(),
            inputs.data.display()
        )),
        (false, true) => Ok(format!(
            "**Training data of `{}` differ from `{}`** on {} (`--allow-other-data`): the network is evaluated on data other than it was trained on.",
            weights.display(),
            inputs.data.display(),
            differ.join(", ")
        )),
        (false, false) => Err(ExpError::Input(format!(
            "{}: the weights were trained on other data than {} — the fingerprint of {} differs (simulator settings, or the files of a real sequence; icd_data::fingerprint). Evaluate on the dataset they were trained on, retrain, or pass --allow-other-data to evaluate anyway",
            meta_path.display(),
            inputs.data.display(),
            differ.join(", ")
        ))),
    }
}

/// Ground truth of one sequence, `DATA/SEQ/groundtruth.txt`, read with the data crate's
/// UZH-FPV reader (v3 and older `id` layouts, CRLF; strict: increasing stamps, unit quaternions).
pub fn load_ground_truth(data: &Path, sequence: &str) -> Result<Vec<PoseSample>> {
    let p = data.join(sequence).join("groundtruth.txt");
    if !p.is_file() {
        return Err(ExpError::missing(
            format!("ground truth {}", p.display()),
            format!("the dataset has no sequence {sequence:?} with a groundtruth.txt"),
        ));
    }
    Ok(icd_data::formats::uzh::read_groundtruth(&p)?)
}

pub(crate) fn load_estimate(
    inputs: &RunInputs,
    sequence: &str,
    mode: &str,
    protocol: Protocol,
) -> Result<Vec<PoseSample>> {
    let dir = inputs.trajectories_dir();
    let p = trajectory_path(&dir, sequence, mode, protocol);
    if !p.is_file() {
        let weights = if mode == "icd" {
            format!(" --weights {}", inputs.weights.display())
        } else {
            String::new()
        };
        let bo = if protocol.is_blackout() {
            " --blackout START:END"
        } else {
            ""
        };
        return Err(ExpError::missing(
            format!("estimator trajectory {}", p.display()),
            format!(
                "produce it with `cargo run --release -p icd-slam -- --data {} --sequence {sequence}{weights} --mode {mode}{bo} --out {}`",
                inputs.data.display(),
                p.display()
            ),
        ));
    }
    read_tum(&p)
}

/// The icd-slam run summary beside the ICD blackout trajectory (`<out>.json`).
pub(crate) fn summary_path(dir: &Path, sequence: &str) -> PathBuf {
    trajectory_path(dir, sequence, "icd", Protocol::Blackout).with_extension("json")
}

/// The `"blackout"` field (`[start, end]`, seconds after the first IMU sample) of the icd-slam
/// summary beside the ICD blackout trajectory; `None` when there is no summary or no field.
pub(crate) fn summary_blackout(inputs: &RunInputs, sequence: &str) -> Result<Option<(f64, f64)>> {
    let p = summary_path(&inputs.trajectories_dir(), sequence);
    if !p.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&p).map_err(|e| ExpError::io(&p, e))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| ExpError::parse(&p, e.line(), format!("not valid JSON: {e}")))?;
    match v.get("blackout").and_then(|b| b.as_array()) {
        Some(a) if a.len() == 2 => match (a[0].as_f64(), a[1].as_f64()) {
            (Some(x), Some(y)) => Ok(Some((x, y))),
            _ => Err(ExpError::File {
                path: p,
                message: "\"blackout\" must be [start, end] in seconds".into(),
            }),
        },
        _ => Ok(None),
    }
}

/// The blackout interval of a sequence on the estimator's (IMU) clock. Given as seconds after
/// the first IMU sample, like `icd-slam --blackout`: from `--blackout SEQ=START:END`, else from
/// the `"blackout"` field of the icd-slam summary; the first IMU stamp comes from
/// `DATA/SEQ/imu.txt`. `Ok(None)` when no interval is known.
pub fn blackout_interval(inputs: &RunInputs, sequence: &str) -> Result<Option<(f64, f64)>> {
    let relative = match inputs.blackouts.iter().find(|(s, _)| s == sequence) {
        Some((_, iv)) => Some(*iv),
        None => summary_blackout(inputs, sequence)?,
    };
    let Some((a, b)) = relative else {
        return Ok(None);
    };
    let imu_path = inputs.data.join(sequence).join("imu.txt");
    if !imu_path.is_file() {
        return Err(ExpError::missing(
            format!("IMU log {}", imu_path.display()),
            "the blackout interval counts from the first IMU sample",
        ));
    }
    let imu = icd_data::formats::uzh::read_imu(&imu_path)?;
    let t0 = imu.first().map(|s| s.t_s).ok_or_else(|| ExpError::File {
        path: imu_path.clone(),
        message: "no IMU samples".into(),
    })?;
    Ok(Some((t0 + a, t0 + b)))
}

/// The first IMU stamp of a sequence (the origin of blackout intervals), if readable.
pub(crate) fn imu_start_s(inputs: &RunInputs, sequence: &str) -> Option<f64> {
    let p = inputs.data.join(sequence).join("imu.txt");
    icd_data::formats::uzh::read_imu(&p)
        .ok()?
        .first()
        .map(|s| s.t_s)
}
