//! The training loop (custom, on Burn's autodiff backend).
//!
//! Per epoch `e` (1-based):
//! 1. the loss weights of the phase containing `e` (paper: α = 1, λ_smooth = 5e-5, β = γ = 0
//!    for epochs 1–100; β = 0.1, γ = 8 from epoch 101). At the first epoch of a later phase
//!    the plateau scheduler's best value and the best-checkpoint tracker are reset (the learning
//!    rate is kept): the validation loss they monitor gains β·L_reg + γ·L_NLL there, so a
//!    phase-1 value is not comparable with a phase-2 one (`reset_plateau_at_phase`, default on);
//! 2. the training windows are shuffled and dropout masks drawn from a ChaCha8 stream that is a
//!    pure function of `(seed, e)`, so `--resume` needs no RNG state;
//! 3. one AdamW step per batch (lr from the scheduler, weight decay 0.01, ε = 1e-8);
//! 4. the validation loss (same weights, no dropout) goes to ReduceLROnPlateau, which sets the
//!    learning rate of the next epoch; the `last` checkpoint is written, and `best` when the
//!    validation loss improved within the current phase.
//!
//! A non-finite training or validation loss stops training with an error naming the epoch and
//! batch; the checkpoint of the last completed epoch stays untouched. The export (weights +
//! metadata) is the `best` checkpoint of the last phase.
//!
//! # Which epoch is exported, and the variance calibration
//!
//! "Best" follows [`Selection`](crate::config::Selection): the lowest total validation loss (`paper`, as before: in
//! phase 2 that loss is dominated by γ·NLL, which rises once σ shrinks below the validation
//! error, so it picks an epoch right after the phase starts, 101–104 of 300 measured), or the
//! lowest *calibrated* validation NLL (`body`, [`calibrated_nll`]): the NLL after the per-axis
//! variance scale is fitted on the same windows, which removes the over-confidence a later
//! epoch has and keeps what a scale cannot fix, the displacement error and how well σ ranks
//! the windows. After training, the exported network's scale `s_k = mean(e_k²/σ²_k)` on the
//! validation windows is stored in the metadata (applied by the predictor when
//! `apply_variance_calibration`) and `summary.json` reports raw and calibrated coverage, mean
//! d² and NLL on validation and test.
//!
//! # Files
//!
//! * this file: the options and outcome of a call and [`train`], which runs the steps below in
//!   order;
//! * `start`: a fresh run (config.toml, epoch-0 checkpoint) or a resumed one;
//! * `epoch`: one epoch (shuffled batches, AdamW steps, validation, scheduler, checkpoints,
//!   `metrics.csv`);
//! * `evaluation`: loss and accuracy / uncertainty reports of a network on a set of windows;
//! * `export`: the exported weights, metadata and `summary.json` of a finished run.
//!
//! The trainer gets its configuration, data and run directory from the caller; it must not
//! parse command lines or choose the data source (that is [`crate::request`]).

use std::path::{Path, PathBuf};

use burn::prelude::*;
use icd_model::{BackendKind, IcdNet, IcdNetConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::adamw::FusedAdamW;
use crate::config::TrainConfig;
use crate::data::TrainingData;
use crate::error::{Result, TrainError};
use crate::metrics::EpochMetrics;
use crate::progress::{Progress, ProgressMode};

mod epoch;
mod evaluation;
mod export;
mod start;

pub use evaluation::{
    EvalReport, UncertaintyReport, WindowErrors, calibrated_nll, evaluate, evaluate_loss,
    window_errors,
};
pub use export::write_export;

pub const CONFIG_FILE: &str = "config.toml";
pub const METRICS_FILE: &str = "metrics.csv";
pub const SUMMARY_FILE: &str = "summary.json";
pub const CHECKPOINT_DIR: &str = "checkpoints";

/// Options of one training call that are not part of the (saved) configuration.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    pub backend: BackendKind,
    /// Continue the run found in the run directory.
    pub resume: bool,
    pub progress: ProgressMode,
    /// Stop after this epoch as if interrupted (checkpoint written, no export). For tests.
    pub stop_after_epoch: Option<usize>,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            backend: BackendKind::Flex,
            resume: false,
            progress: ProgressMode::Auto,
            stop_after_epoch: None,
        }
    }
}

/// What a finished (or deliberately stopped) training returns.
#[derive(Debug, Clone)]
pub struct TrainOutcome {
    pub run_dir: PathBuf,
    pub export_dir: Option<PathBuf>,
    pub epochs_trained: usize,
    pub best_epoch: Option<usize>,
    pub metrics: Vec<EpochMetrics>,
    pub test: Option<EvalReport>,
    pub validation: Option<EvalReport>,
    /// The exported network (validation mode, plain device); `None` when stopped early.
    pub model: Option<IcdNet>,
}

/// Seed offset of the augmentation stream (`epoch_rng(seed ^ this, epoch)`).
const AUGMENTATION_STREAM: u64 = 0xA06_2014;

/// AdamW as configured (fused host-side update, see [`crate::adamw`]).
fn optimizer(config: &TrainConfig) -> FusedAdamW {
    FusedAdamW::new(config.optimizer)
}

/// The ChaCha8 stream of epoch `epoch`: shuffling and dropout masks.
fn epoch_rng(seed: u64, epoch: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(epoch as u64);
    rng
}

/// The network configuration `config` builds for `data`.
pub fn network_config(config: &TrainConfig, data: &TrainingData) -> IcdNetConfig {
    config.model.network(data.samples, data.window_s)
}

/// One training call's inputs and what is derived from them once: the network configuration,
/// the devices and the paths of the run directory. Every step reads it; none changes it.
struct Run<'a> {
    config: &'a TrainConfig,
    data: &'a TrainingData,
    run_dir: &'a Path,
    opts: &'a TrainOptions,
    net_cfg: IcdNetConfig,
    /// The device of evaluation and export.
    plain: Device,
    /// The autodiff device of training.
    ad: Device,
    ck_last: PathBuf,
    ck_best: PathBuf,
    config_path: PathBuf,
}

/// Trains (or resumes) a run in `run_dir`. See the module docs for the loop.
pub fn train(
    config: &TrainConfig,
    data: &TrainingData,
    run_dir: &Path,
    opts: &TrainOptions,
) -> Result<TrainOutcome> {
    config.validate()?;
    if data.train.is_empty() {
        return Err(TrainError::Dataset("no training windows".into()));
    }
    if data.validation.is_empty() {
        return Err(TrainError::Dataset(
            "no validation windows (the plateau scheduler needs them)".into(),
        ));
    }
    let net_cfg = network_config(config, data);
    net_cfg.validate()?;
    let plain = opts.backend.device()?;
    let ad = plain.clone().autodiff();
    let run = Run {
        config,
        data,
        run_dir,
        opts,
        net_cfg,
        ck_last: run_dir.join(CHECKPOINT_DIR).join("last"),
        ck_best: run_dir.join(CHECKPOINT_DIR).join("best"),
        config_path: run_dir.join(CONFIG_FILE),
        plain,
        ad,
    };

    let (mut model, mut training) = start::start_or_resume(&run)?;
    let last_epoch = opts
        .stop_after_epoch
        .map_or(config.epochs, |s| s.min(config.epochs));
    let mut progress = Progress::new(opts.progress, training.state.epoch + 1, config.epochs);
    if training.state.epoch > 0 {
        progress.message(&format!(
            "resuming {} after epoch {}",
            run_dir.display(),
            training.state.epoch
        ));
    }
    for epoch in training.state.epoch + 1..=last_epoch {
        model = epoch::run_epoch(&run, model, &mut training, epoch, &mut progress)?;
    }
    progress.finish();

    let state = training.state;
    if state.epoch < config.epochs {
        return Ok(TrainOutcome {
            run_dir: run_dir.into(),
            export_dir: None,
            epochs_trained: state.epoch,
            best_epoch: state.best_epoch,
            metrics: state.metrics,
            test: None,
            validation: None,
            model: None,
        });
    }

    // Export the best checkpoint of the last phase (the last weights if none was recorded).
    let final_model = training.best_model.unwrap_or_else(|| model.valid());
    let exported = export::export_run(&run, &state, &final_model)?;
    Ok(TrainOutcome {
        run_dir: run_dir.into(),
        export_dir: Some(exported.export_dir),
        epochs_trained: state.epoch,
        best_epoch: state.best_epoch,
        metrics: state.metrics,
        test: exported.test,
        validation: exported.validation,
        model: Some(final_model),
    })
}
