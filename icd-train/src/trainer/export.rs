//! The end of a finished run: the exported network (`export/model.bpk` + `metadata.json`), the
//! variance calibration fitted on the validation windows, and `summary.json`.
//!
//! Owns the metadata and summary contents and the git revision probe. It runs once, after the
//! last epoch; it must not train, touch checkpoints or `metrics.csv`, or draw random numbers.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use icd_data::formats::write_atomic;
use icd_model::IcdNet;
use icd_model::export::{
    self as model_export, BURN_VERSION, ExportMetadata, FORMAT_VERSION, VarianceCalibration,
};
use serde::{Deserialize, Serialize};

use super::evaluation::{EvalReport, evaluate, window_errors};
use super::{Run, SUMMARY_FILE};
use crate::checkpoint::TrainState;
use crate::config::{Selection, TrainConfig};
use crate::error::Result;

/// The run summary written to `summary.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Summary {
    profile: String,
    formulation: String,
    seed: u64,
    epochs_trained: usize,
    best_epoch: Option<usize>,
    /// How `best_epoch` was chosen.
    selection: String,
    final_lr: f64,
    /// Sum of the epochs' wall-clock times (training + validation) \[s\].
    train_seconds: f64,
    dataset: String,
    /// The variance scale fitted on the validation windows and whether inference applies it.
    variance_calibration: Option<VarianceCalibration>,
    test: Option<EvalReport>,
    validation: Option<EvalReport>,
}

/// How the exported epoch was chosen, for the metadata and the summary.
fn selection_text(config: &TrainConfig) -> String {
    match config.selection {
        Selection::TotalLoss => "lowest total validation loss of the last phase".into(),
        Selection::CalibratedNll => "lowest calibrated validation NLL of the last phase".into(),
    }
}

fn git_revision() -> Option<String> {
    let out = std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
        .filter(|s| !s.is_empty())
}

/// Writes `export/model.bpk` + `export/metadata.json` under `run_dir`.
pub fn write_export(run_dir: &Path, model: &IcdNet, meta: &ExportMetadata) -> Result<PathBuf> {
    let dir = run_dir.join(model_export::EXPORT_DIR);
    write_atomic(
        &dir.join(model_export::WEIGHTS_FILE),
        &model_export::model_to_bytes(model)?,
    )?;
    write_atomic(
        &dir.join(model_export::METADATA_FILE),
        meta.to_json().as_bytes(),
    )?;
    Ok(dir)
}

/// What the export step hands back to [`train`](super::train).
pub(super) struct Exported {
    pub export_dir: PathBuf,
    pub test: Option<EvalReport>,
    pub validation: Option<EvalReport>,
}

/// Exports `final_model` (the best checkpoint of the last phase, or the last weights if none
/// was recorded) with its metadata, evaluates it on validation and test, and writes
/// `summary.json`.
pub(super) fn export_run(run: &Run, state: &TrainState, final_model: &IcdNet) -> Result<Exported> {
    let Run {
        config,
        data,
        run_dir,
        opts,
        net_cfg,
        plain,
        ..
    } = run;
    // The variance scale on the validation windows, s_k = mean(e_k²/σ²_k) (the Gaussian ML scale).
    let val_windows = window_errors(final_model, data, &data.validation, plain)?;
    let scale = VarianceCalibration::fit(&val_windows.errors, &val_windows.variances);
    let variance_calibration = scale.map(|scale| VarianceCalibration {
        scale,
        fitted_on: "validation".into(),
        windows: val_windows.errors.len(),
        applied: config.apply_variance_calibration,
    });
    let selection = selection_text(config);
    let meta = ExportMetadata {
        format_version: FORMAT_VERSION,
        model: net_cfg.clone(),
        rate_hz: data.rate_hz,
        normalization: data.normalization.clone(),
        num_params: final_model.num_params(),
        dataset: data.description.clone(),
        profile: config.profile.name().into(),
        seed: config.seed,
        epochs_trained: state.epoch,
        selected_epoch: state.best_epoch.unwrap_or(state.epoch),
        git_revision: git_revision(),
        burn_version: BURN_VERSION.into(),
        trained_backend: opts.backend.name().into(),
        variance_calibration: variance_calibration.clone(),
        selection: Some(selection.clone()),
        training_data: Some(data.fingerprints.clone()),
    };
    let export_dir = write_export(run_dir, final_model, &meta)?;
    let test = if data.test.is_empty() {
        None
    } else {
        Some(evaluate(final_model, data, &data.test, scale, plain)?)
    };
    let validation = Some(val_windows.report(scale));
    let summary = Summary {
        profile: config.profile.name().into(),
        formulation: data.formulation.name().into(),
        seed: config.seed,
        epochs_trained: state.epoch,
        best_epoch: state.best_epoch,
        selection,
        final_lr: state.scheduler.lr,
        train_seconds: state.metrics.iter().map(|m| m.seconds).sum(),
        dataset: data.description.clone(),
        variance_calibration,
        test: test.clone(),
        validation: validation.clone(),
    };
    let json = serde_json::to_vec_pretty(&summary).expect("summary serialises");
    write_atomic(&run_dir.join(SUMMARY_FILE), &json)?;
    Ok(Exported {
        export_dir,
        test,
        validation,
    })
}
