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

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::optim::GradientsParams;
use burn::prelude::*;
use icd_data::formats::write_atomic;
use icd_model::export::{self as model_export, BURN_VERSION, ExportMetadata, FORMAT_VERSION};
use icd_model::loss::{LossWeights, total_loss};
use icd_model::{BackendKind, IcdNet, IcdNetConfig};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::adamw::FusedAdamW;
use crate::checkpoint::{self, TrainState};
use crate::config::TrainConfig;
use crate::data::{Example, TrainingData, batch};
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

/// Window-displacement accuracy and predicted uncertainty on a set of windows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub windows: usize,
    /// Mean absolute error per axis [m].
    pub mae_m: [f64; 3],
    /// Mean Euclidean norm of the error [m].
    pub mae_3d_m: f64,
    /// MAE of predicting zero displacement, per axis [m] (the trivial baseline).
    pub zero_mae_m: [f64; 3],
    /// Mean predicted σ per axis [m].
    pub mean_sigma_m: [f64; 3],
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
    seed: u64,
    epochs_trained: usize,
    best_epoch: Option<usize>,
    final_lr: f64,
    dataset: String,
    test: Option<EvalReport>,
    validation: Option<EvalReport>,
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

/// Loss values of `model` (validation mode) on `examples`, batch-weighted means.
pub fn evaluate_loss(
    model: &IcdNet,
    examples: &[Example],
    samples: usize,
    weights: &LossWeights,
    device: &Device,
) -> LossValues {
    let mut acc = [0.0; 5];
    let chunk = 256;
    let all: Vec<usize> = (0..examples.len()).collect();
    for idx in all.chunks(chunk) {
        let (x, y) = batch(examples, idx, samples, device);
        let out = model.forward(x);
        let v = total_loss(&out, y, model.dt(), weights).values();
        for k in 0..5 {
            acc[k] += v[k] * idx.len() as f64;
        }
    }
    acc.map(|a| a / examples.len().max(1) as f64)
}

/// Displacement MAE and mean σ of `model` (validation mode) on `examples`.
pub fn evaluate(
    model: &IcdNet,
    examples: &[Example],
    samples: usize,
    device: &Device,
) -> Result<EvalReport> {
    let mut abs = [0.0; 3];
    let mut zero = [0.0; 3];
    let mut sigma = [0.0; 3];
    let mut norm = 0.0;
    let all: Vec<usize> = (0..examples.len()).collect();
    for idx in all.chunks(256) {
        let (x, _) = batch(examples, idx, samples, device);
        let out = model.forward(x);
        let d: Vec<f32> = out
            .displacement
            .into_data()
            .try_to_vec()
            .map_err(|e| TrainError::Dataset(format!("readback: {e:?}")))?;
        let lv: Vec<f32> = out
            .log_var
            .into_data()
            .try_to_vec()
            .map_err(|e| TrainError::Dataset(format!("readback: {e:?}")))?;
        for (j, &i) in idx.iter().enumerate() {
            let gt = examples[i].displacement_m;
            let mut n2 = 0.0;
            for k in 0..3 {
                let e = d[3 * j + k] as f64 - gt[k] as f64;
                abs[k] += e.abs();
                n2 += e * e;
                zero[k] += (gt[k] as f64).abs();
                sigma[k] += (0.5 * lv[3 * j + k] as f64).exp();
            }
            norm += n2.sqrt();
        }
    }
    let n = examples.len().max(1) as f64;
    Ok(EvalReport {
        windows: examples.len(),
        mae_m: abs.map(|v| v / n),
        mae_3d_m: norm / n,
        zero_mae_m: zero.map(|v| v / n),
        mean_sigma_m: sigma.map(|v| v / n),
    })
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
        let mut order: Vec<usize> = (0..n_train).collect();
        order.shuffle(&mut rng);

        progress.start_epoch(epoch, batches);
        let mut train_acc = [0.0; 5];
        for (b, idx) in order.chunks(config.batch_size).enumerate() {
            let (x, y) = batch(&data.train, idx, data.samples, &ad);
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
        let val = evaluate_loss(
            &eval_model,
            &data.validation,
            data.samples,
            &weights,
            &plain,
        );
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
        let improved = state.best_val.is_none_or(|b| val[0] < b);
        state.metrics.push(EpochMetrics {
            epoch,
            phase,
            lr,
            train: train_vals,
            val,
            seconds: t0.elapsed().as_secs_f64(),
        });
        state.epoch = epoch;
        if improved {
            state.best_val = Some(val[0]);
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
    let meta = ExportMetadata {
        format_version: FORMAT_VERSION,
        model: net_cfg.clone(),
        rate_hz: data.rate_hz,
        normalization: data.normalization,
        num_params: final_model.num_params(),
        dataset: data.description.clone(),
        profile: config.profile.name().into(),
        seed: config.seed,
        epochs_trained: state.epoch,
        selected_epoch: state.best_epoch.unwrap_or(state.epoch),
        git_revision: git_revision(),
        burn_version: BURN_VERSION.into(),
        trained_backend: opts.backend.name().into(),
    };
    let export_dir = write_export(run_dir, &final_model, &meta)?;
    let test = if data.test.is_empty() {
        None
    } else {
        Some(evaluate(&final_model, &data.test, data.samples, &plain)?)
    };
    let validation = Some(evaluate(
        &final_model,
        &data.validation,
        data.samples,
        &plain,
    )?);
    let summary = Summary {
        profile: config.profile.name().into(),
        seed: config.seed,
        epochs_trained: state.epoch,
        best_epoch: state.best_epoch,
        final_lr: state.scheduler.lr,
        dataset: data.description.clone(),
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
