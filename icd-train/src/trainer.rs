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
//! "Best" follows [`Selection`]: the lowest total validation loss (`paper`, as before: in
//! phase 2 that loss is dominated by γ·NLL, which rises once σ shrinks below the validation
//! error, so it picks an epoch right after the phase starts, 101–104 of 300 measured), or the
//! lowest *calibrated* validation NLL (`body`, [`calibrated_nll`]): the NLL after the per-axis
//! variance scale is fitted on the same windows, which removes the over-confidence a later
//! epoch has and keeps what a scale cannot fix, the displacement error and how well σ ranks
//! the windows. After training, the exported network's scale `s_k = mean(e_k²/σ²_k)` on the
//! validation windows is stored in the metadata (applied by the predictor when
//! `apply_variance_calibration`) and `summary.json` reports raw and calibrated coverage, mean
//! d² and NLL on validation and test.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::optim::GradientsParams;
use burn::prelude::*;
use icd_data::formats::write_atomic;
use icd_model::export::{
    self as model_export, BURN_VERSION, ExportMetadata, FORMAT_VERSION, VarianceCalibration,
};
use icd_model::loss::{LossWeights, total_loss};
use icd_model::{BackendKind, IcdNet, IcdNetConfig};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::adamw::FusedAdamW;
use crate::checkpoint::{self, TrainState};
use crate::config::{Selection, TrainConfig};
use crate::data::{Example, TrainingData, input_batch};
use crate::error::{Result, TrainError};
use crate::metrics::{EpochMetrics, LossValues, to_csv};
use crate::plateau::ReduceLrOnPlateau;
use crate::progress::{EpochLine, Progress, ProgressMode};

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

/// How well predicted variances describe the errors of a set of windows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UncertaintyReport {
    /// Fraction of windows with `|e_k| ≤ σ_k`, per axis (68.3 % for a Gaussian).
    pub coverage_1sigma: [f64; 3],
    /// Fraction with `|e_k| ≤ 2σ_k`, per axis (95.4 %).
    pub coverage_2sigma: [f64; 3],
    /// Mean squared Mahalanobis distance `Σ_k e_k²/σ_k²` (3 for a calibrated 3-D Gaussian).
    pub mean_d2: f64,
    /// Mean per-window Gaussian NLL `½ Σ_k [log σ²_k + e_k²/σ²_k + log 2π]` (eq. 10) [nats].
    pub nll: f64,
    /// Mean σ per axis [m].
    pub mean_sigma_m: [f64; 3],
}

impl UncertaintyReport {
    /// From per-window errors and variances (the variances already scaled if calibrated).
    pub fn new(errors: &[[f64; 3]], variances: &[[f64; 3]]) -> Self {
        let n = errors.len().max(1) as f64;
        let (mut c1, mut c2, mut sig) = ([0.0; 3], [0.0; 3], [0.0; 3]);
        let (mut d2, mut nll) = (0.0, 0.0);
        for (e, v) in errors.iter().zip(variances) {
            for k in 0..3 {
                let s = v[k].sqrt();
                c1[k] += f64::from(u8::from(e[k].abs() <= s));
                c2[k] += f64::from(u8::from(e[k].abs() <= 2.0 * s));
                sig[k] += s;
                let r = e[k] * e[k] / v[k];
                d2 += r;
                nll += 0.5 * (v[k].ln() + r + (2.0 * std::f64::consts::PI).ln());
            }
        }
        Self {
            coverage_1sigma: c1.map(|c| c / n),
            coverage_2sigma: c2.map(|c| c / n),
            mean_d2: d2 / n,
            nll: nll / n,
            mean_sigma_m: sig.map(|s| s / n),
        }
    }
}

/// Window-displacement accuracy and predicted uncertainty on a set of windows, in the frame of
/// the formulation (world for `paper`, body at the window's end for `body`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub windows: usize,
    /// Mean absolute error per axis [m].
    pub mae_m: [f64; 3],
    /// Mean Euclidean norm of the error [m] (frame-independent: the two formulations compare
    /// on this).
    pub mae_3d_m: f64,
    /// MAE of predicting zero displacement, per axis [m] (the trivial baseline, in the
    /// formulation's own frame).
    pub zero_mae_m: [f64; 3],
    /// Mean norm of the displacement, i.e. the 3-D MAE of predicting zero [m].
    #[serde(default)]
    pub zero_mae_3d_m: f64,
    /// Mean predicted (raw) σ per axis [m].
    pub mean_sigma_m: [f64; 3],
    /// The raw network variances against the errors.
    #[serde(default)]
    pub uncertainty_raw: Option<UncertaintyReport>,
    /// The same with the validation-fitted per-axis scale applied (whether or not the export
    /// applies it by default).
    #[serde(default)]
    pub uncertainty_calibrated: Option<UncertaintyReport>,
}

/// Per-window errors (prediction − ground truth) [m] and raw variances [m²] of a set.
#[derive(Debug, Clone, Default)]
pub struct WindowErrors {
    pub errors: Vec<[f64; 3]>,
    pub variances: Vec<[f64; 3]>,
    /// Ground-truth displacements [m].
    pub targets: Vec<[f64; 3]>,
}

impl WindowErrors {
    /// The accuracy and uncertainty report, with `scale` (the calibration) for the calibrated
    /// part.
    pub fn report(&self, scale: Option<[f64; 3]>) -> EvalReport {
        let n = self.errors.len().max(1) as f64;
        let (mut abs, mut zero) = ([0.0; 3], [0.0; 3]);
        let (mut norm, mut zero3) = (0.0, 0.0);
        for (e, g) in self.errors.iter().zip(&self.targets) {
            for k in 0..3 {
                abs[k] += e[k].abs();
                zero[k] += g[k].abs();
            }
            norm += (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
            zero3 += (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        }
        let raw = UncertaintyReport::new(&self.errors, &self.variances);
        let calibrated = scale.map(|s| {
            let v: Vec<[f64; 3]> = self
                .variances
                .iter()
                .map(|v| std::array::from_fn(|k| v[k] * s[k]))
                .collect();
            UncertaintyReport::new(&self.errors, &v)
        });
        EvalReport {
            windows: self.errors.len(),
            mae_m: abs.map(|v| v / n),
            mae_3d_m: norm / n,
            zero_mae_m: zero.map(|v| v / n),
            zero_mae_3d_m: zero3 / n,
            mean_sigma_m: raw.mean_sigma_m,
            uncertainty_raw: Some(raw),
            uncertainty_calibrated: calibrated,
        }
    }
}

/// The validation NLL after the per-axis variance calibration fitted on the same windows:
/// with `s_k = mean(e_k²/σ²_k)`, `mean_windows ½ Σ_k [log(s_k σ²_k) + e_k²/(s_k σ²_k) + log 2π]
/// = ½ Σ_k [mean log σ²_k + log s_k + 1 + log 2π]`. NaN without windows.
pub fn calibrated_nll(w: &WindowErrors) -> f64 {
    let Some(s) = VarianceCalibration::fit(&w.errors, &w.variances) else {
        return f64::NAN;
    };
    let n = w.variances.len() as f64;
    (0..3)
        .map(|k| {
            let mean_log = w.variances.iter().map(|v| v[k].ln()).sum::<f64>() / n;
            0.5 * (mean_log + s[k].ln() + 1.0 + (2.0 * std::f64::consts::PI).ln())
        })
        .sum()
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
    /// Sum of the epochs' wall-clock times (training + validation) [s].
    train_seconds: f64,
    dataset: String,
    /// The variance scale fitted on the validation windows and whether inference applies it.
    variance_calibration: Option<VarianceCalibration>,
    test: Option<EvalReport>,
    validation: Option<EvalReport>,
}

/// Seed offset of the augmentation stream (`epoch_rng(seed ^ this, epoch)`).
const AUGMENTATION_STREAM: u64 = 0xA06_2014;

/// How the exported epoch was chosen, for the metadata and the summary.
fn selection_text(config: &TrainConfig) -> String {
    match config.selection {
        Selection::TotalLoss => "lowest total validation loss of the last phase".into(),
        Selection::CalibratedNll => "lowest calibrated validation NLL of the last phase".into(),
    }
}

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

/// Loss values of `model` (validation mode) on `examples`, batch-weighted means, and the
/// per-window errors and raw variances of the same forward passes.
pub fn evaluate_loss(
    model: &IcdNet,
    data: &TrainingData,
    examples: &[Example],
    weights: &LossWeights,
    device: &Device,
) -> Result<(LossValues, WindowErrors)> {
    let mut acc = [0.0; 5];
    let chunk = 256;
    let all: Vec<usize> = (0..examples.len()).collect();
    let mut w = WindowErrors::default();
    for idx in all.chunks(chunk) {
        let (x, y) = input_batch(data, examples, idx, None, device);
        let out = model.forward(x);
        let v = total_loss(&out, y, model.dt(), weights).values();
        for k in 0..5 {
            acc[k] += v[k] * idx.len() as f64;
        }
        collect_errors(&out, examples, idx, &mut w)?;
    }
    Ok((acc.map(|a| a / examples.len().max(1) as f64), w))
}

fn collect_errors(
    out: &icd_model::IcdNetOutput,
    examples: &[Example],
    idx: &[usize],
    w: &mut WindowErrors,
) -> Result<()> {
    let read = |t: Tensor<2>| -> Result<Vec<f32>> {
        t.into_data()
            .try_to_vec()
            .map_err(|e| TrainError::Dataset(format!("readback: {e:?}")))
    };
    let d = read(out.displacement.clone())?;
    let lv = read(out.log_var.clone())?;
    for (j, &i) in idx.iter().enumerate() {
        let gt = examples[i].displacement_m.map(|v| v as f64);
        w.errors
            .push(std::array::from_fn(|k| d[3 * j + k] as f64 - gt[k]));
        w.variances
            .push(std::array::from_fn(|k| (lv[3 * j + k] as f64).exp()));
        w.targets.push(gt);
    }
    Ok(())
}

/// Per-window errors and raw variances of `model` (validation mode) on `examples`.
pub fn window_errors(
    model: &IcdNet,
    data: &TrainingData,
    examples: &[Example],
    device: &Device,
) -> Result<WindowErrors> {
    let mut w = WindowErrors::default();
    let all: Vec<usize> = (0..examples.len()).collect();
    for idx in all.chunks(256) {
        let (x, _) = input_batch(data, examples, idx, None, device);
        let out = model.forward(x);
        collect_errors(&out, examples, idx, &mut w)?;
    }
    Ok(w)
}

/// Displacement MAE and uncertainty of `model` (validation mode) on `examples`; `scale` is
/// the variance calibration for the report's calibrated part.
pub fn evaluate(
    model: &IcdNet,
    data: &TrainingData,
    examples: &[Example],
    scale: Option<[f64; 3]>,
    device: &Device,
) -> Result<EvalReport> {
    Ok(window_errors(model, data, examples, device)?.report(scale))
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
    let ck_last = run_dir.join(CHECKPOINT_DIR).join("last");
    let ck_best = run_dir.join(CHECKPOINT_DIR).join("best");
    let config_path = run_dir.join(CONFIG_FILE);

    // Start or resume.
    let (mut model, mut optim, mut state) = if opts.resume {
        let dir = checkpoint::resolve(&ck_last).ok_or_else(|| TrainError::Resume {
            dir: run_dir.into(),
            message: format!("no checkpoint in {}", ck_last.display()),
        })?;
        let saved = TrainConfig::from_toml_file(&config_path)?;
        if &saved != config {
            return Err(TrainError::Resume {
                dir: run_dir.into(),
                message: format!(
                    "{} differs from the configuration of this call; resume with the saved one",
                    config_path.display()
                ),
            });
        }
        let state = checkpoint::load_state(&dir)?;
        if state.backend != opts.backend.name() {
            return Err(TrainError::Resume {
                dir: run_dir.into(),
                message: format!(
                    "the run trains on `{}`, not `{}`",
                    state.backend, opts.backend
                ),
            });
        }
        let model = checkpoint::load_model(&dir, &net_cfg, &ad)?;
        let optim = if state.epoch > 0 {
            checkpoint::load_optimizer(&dir, config.optimizer)?
        } else {
            optimizer(config)
        };
        (model, optim, state)
    } else {
        if checkpoint::resolve(&ck_last).is_some() {
            return Err(TrainError::Resume {
                dir: run_dir.into(),
                message: "the directory already holds a run; pass --resume to continue it or --out to train into a new directory".into(),
            });
        }
        std::fs::create_dir_all(run_dir).map_err(|e| TrainError::io(run_dir, e))?;
        write_atomic(&config_path, config.to_toml().as_bytes())?;
        let model = net_cfg.init(&ad, config.seed)?;
        let state = TrainState {
            epoch: 0,
            scheduler: ReduceLrOnPlateau::new(config.plateau, config.optimizer.lr),
            best_val: None,
            best_epoch: None,
            metrics: Vec::new(),
            backend: opts.backend.name().into(),
        };
        // Epoch-0 checkpoint: even a failure in the first epoch leaves a good checkpoint.
        checkpoint::save(&ck_last, &model, None, &state)?;
        (model, optimizer(config), state)
    };

    let mut best_model: Option<IcdNet> =
        if state.best_epoch.is_some() && ck_best.join(checkpoint::MODEL_FILE).is_file() {
            Some(checkpoint::load_model(&ck_best, &net_cfg, &plain)?)
        } else {
            None
        };

    let n_train = data.train.len();
    let batches = n_train.div_ceil(config.batch_size);
    let last_epoch = opts
        .stop_after_epoch
        .map_or(config.epochs, |s| s.min(config.epochs));
    let mut progress = Progress::new(opts.progress, state.epoch + 1, config.epochs);
    if state.epoch > 0 {
        progress.message(&format!(
            "resuming {} after epoch {}",
            run_dir.display(),
            state.epoch
        ));
    }

    for epoch in state.epoch + 1..=last_epoch {
        let t0 = Instant::now();
        let (phase, weights) = config.phase_at(epoch);
        let mut note = String::new();
        if config.is_phase_start(epoch) && config.reset_plateau_at_phase {
            state.scheduler.reset_best();
            state.best_val = None;
            note = format!(" [phase {phase} starts: plateau best and best checkpoint reset]");
        }
        let lr = state.scheduler.lr;
        let mut rng = epoch_rng(config.seed, epoch);
        // Augmentation draws from a stream of its own, so turning it on changes neither the
        // shuffling nor the dropout masks (and `paper`, with it off, draws nothing).
        let mut aug_rng = epoch_rng(config.seed ^ AUGMENTATION_STREAM, epoch);
        let mut order: Vec<usize> = (0..n_train).collect();
        order.shuffle(&mut rng);

        progress.start_epoch(epoch, batches);
        let mut train_acc = [0.0; 5];
        for (b, idx) in order.chunks(config.batch_size).enumerate() {
            let (x, y) = input_batch(
                data,
                &data.train,
                idx,
                Some((&config.augmentation, &mut aug_rng)),
                &ad,
            );
            let out = model.forward_train(x, &mut rng);
            let terms = total_loss(&out, y, model.dt(), &weights);
            let v = terms.values();
            if !v.iter().all(|x| x.is_finite()) {
                progress.finish();
                return Err(TrainError::NonFinite {
                    what: "training loss",
                    epoch,
                    batch: Some(b + 1),
                    detail: format!(
                        "total {} l1 {} smooth {} nll {} reg {}",
                        v[0], v[1], v[2], v[3], v[4]
                    ),
                    last_good_epoch: state.epoch,
                    checkpoint: ck_last.clone(),
                });
            }
            let grads = GradientsParams::from_grads(terms.total.backward(), &model);
            model = optim.step(lr, model, grads);
            for k in 0..5 {
                train_acc[k] += v[k] * idx.len() as f64;
            }
            progress.batch_done(v[0]);
        }
        let train_vals = train_acc.map(|a| a / n_train as f64);

        let eval_model = model.valid();
        let (val, val_windows) =
            evaluate_loss(&eval_model, data, &data.validation, &weights, &plain)?;
        let val_cal_nll = calibrated_nll(&val_windows);
        if !val.iter().all(|x| x.is_finite()) {
            progress.finish();
            return Err(TrainError::NonFinite {
                what: "validation loss",
                epoch,
                batch: None,
                detail: format!("{val:?}"),
                last_good_epoch: state.epoch,
                checkpoint: ck_last.clone(),
            });
        }
        state.scheduler.step(val[0]);
        // The selection criterion (the scheduler always follows the total validation loss).
        let criterion = match config.selection {
            Selection::TotalLoss => val[0],
            Selection::CalibratedNll => val_cal_nll,
        };
        let improved = criterion.is_finite() && state.best_val.is_none_or(|b| criterion < b);
        state.metrics.push(EpochMetrics {
            epoch,
            phase,
            lr,
            train: train_vals,
            val,
            val_cal_nll,
            seconds: t0.elapsed().as_secs_f64(),
        });
        state.epoch = epoch;
        if improved {
            state.best_val = Some(criterion);
            state.best_epoch = Some(epoch);
            checkpoint::save(&ck_best, &eval_model, None, &state)?;
            best_model = Some(eval_model);
        }
        checkpoint::save(&ck_last, &model, Some(&optim), &state)?;
        write_atomic(
            &run_dir.join(METRICS_FILE),
            to_csv(&state.metrics).as_bytes(),
        )?;
        if state.scheduler.lr < lr {
            note.push_str(&format!(" [lr {lr:.2e} → {:.2e}]", state.scheduler.lr));
        }
        progress.end_epoch(&EpochLine {
            epoch,
            epochs: config.epochs,
            phase,
            train_loss: train_vals[0],
            val_loss: val[0],
            val_l1: val[1],
            lr,
            seconds: t0.elapsed().as_secs_f64(),
            note,
        });
    }
    progress.finish();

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
    let final_model = best_model.unwrap_or_else(|| model.valid());
    // The variance scale on the validation windows, s_k = mean(e_k²/σ²_k) (the Gaussian ML scale).
    let val_windows = window_errors(&final_model, data, &data.validation, &plain)?;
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
    };
    let export_dir = write_export(run_dir, &final_model, &meta)?;
    let test = if data.test.is_empty() {
        None
    } else {
        Some(evaluate(&final_model, data, &data.test, scale, &plain)?)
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
    Ok(TrainOutcome {
        run_dir: run_dir.into(),
        export_dir: Some(export_dir),
        epochs_trained: state.epoch,
        best_epoch: state.best_epoch,
        metrics: state.metrics,
        test,
        validation,
        model: Some(final_model),
    })
}
