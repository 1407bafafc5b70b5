//! One epoch of the loop in the module docs of [`super`]: the phase's loss weights (and the
//! plateau / best-checkpoint reset at a phase start), the shuffled batches with one AdamW step
//! each, the validation loss, the scheduler step, the `best` / `last` checkpoints and
//! `metrics.csv`.
//!
//! Owns the order of everything an epoch draws and writes: the shuffle and dropout stream and
//! the augmentation stream of `(seed, epoch)`, then the batches in shuffled order; a resumed run
//! replays exactly this. It must not start, resume or export a run.

use std::time::Instant;

use burn::optim::GradientsParams;
use burn::prelude::*;
use icd_data::formats::write_atomic;
use icd_model::IcdNet;
use icd_model::loss::{LossWeights, total_loss};
use rand::seq::SliceRandom;

use super::evaluation::{calibrated_nll, evaluate_loss};
use super::{AUGMENTATION_STREAM, METRICS_FILE, Run, epoch_rng};
use crate::adamw::FusedAdamW;
use crate::checkpoint::{self, TrainState};
use crate::config::Selection;
use crate::data::input_batch;
use crate::error::{Result, TrainError};
use crate::metrics::{EpochMetrics, LossValues, to_csv};
use crate::progress::{EpochLine, Progress};

/// What the loop carries from epoch to epoch besides the weights.
pub(super) struct Training {
    pub optim: FusedAdamW,
    pub state: TrainState,
    /// The `best` network of the current phase (validation mode, plain device).
    pub best_model: Option<IcdNet>,
}

/// The settings of one epoch, fixed before its first batch.
struct EpochPlan {
    epoch: usize,
    phase: usize,
    weights: LossWeights,
    /// The learning rate of every batch of the epoch (the scheduler's, set by the previous
    /// epoch's validation loss).
    lr: f64,
}

/// Runs epoch `epoch` on `model` and returns the updated weights.
pub(super) fn run_epoch(
    run: &Run,
    model: IcdNet,
    t: &mut Training,
    epoch: usize,
    progress: &mut Progress,
) -> Result<IcdNet> {
    let t0 = Instant::now();
    let (phase, weights) = run.config.phase_at(epoch);
    let mut note = String::new();
    if run.config.is_phase_start(epoch) && run.config.reset_plateau_at_phase {
        t.state.scheduler.reset_best();
        t.state.best_val = None;
        note = format!(" [phase {phase} starts: plateau best and best checkpoint reset]");
    }
    let plan = EpochPlan {
        epoch,
        phase,
        weights,
        lr: t.state.scheduler.lr,
    };
    let (model, train_vals) = train_batches(run, model, t, &plan, progress)?;
    let val = validate_and_record(run, &model, t, &plan, train_vals, t0, progress)?;
    let lr = plan.lr;
    if t.state.scheduler.lr < lr {
        note.push_str(&format!(" [lr {lr:.2e} → {:.2e}]", t.state.scheduler.lr));
    }
    progress.end_epoch(&EpochLine {
        epoch,
        epochs: run.config.epochs,
        phase,
        train_loss: train_vals[0],
        val_loss: val[0],
        val_l1: val[1],
        lr,
        seconds: t0.elapsed().as_secs_f64(),
        note,
    });
    Ok(model)
}

/// One AdamW step per batch of the shuffled training windows; returns the new weights and the
/// window-weighted mean of each loss term.
fn train_batches(
    run: &Run,
    mut model: IcdNet,
    t: &mut Training,
    plan: &EpochPlan,
    progress: &mut Progress,
) -> Result<(IcdNet, LossValues)> {
    let (config, data) = (run.config, run.data);
    let n_train = data.train.len();
    let batches = n_train.div_ceil(config.batch_size);
    let mut rng = epoch_rng(config.seed, plan.epoch);
    // Augmentation draws from a stream of its own, so turning it on changes neither the
    // shuffling nor the dropout masks (and `paper`, with it off, draws nothing).
    let mut aug_rng = epoch_rng(config.seed ^ AUGMENTATION_STREAM, plan.epoch);
    let mut order: Vec<usize> = (0..n_train).collect();
    order.shuffle(&mut rng);

    progress.start_epoch(plan.epoch, batches);
    let mut train_acc = [0.0; 5];
    for (b, idx) in order.chunks(config.batch_size).enumerate() {
        let (x, y) = input_batch(
            data,
            &data.train,
            idx,
            Some((&config.augmentation, &mut aug_rng)),
            &run.ad,
        );
        let out = model.forward_train(x, &mut rng);
        let terms = total_loss(&out, y, model.dt(), &plan.weights);
        let v = terms.values();
        if !v.iter().all(|x| x.is_finite()) {
            progress.finish();
            return Err(TrainError::NonFinite {
                what: "training loss",
                epoch: plan.epoch,
                batch: Some(b + 1),
                detail: format!(
                    "total {} l1 {} smooth {} nll {} reg {}",
                    v[0], v[1], v[2], v[3], v[4]
                ),
                last_good_epoch: t.state.epoch,
                checkpoint: run.ck_last.clone(),
            });
        }
        let grads = GradientsParams::from_grads(terms.total.backward(), &model);
        model = t.optim.step(plan.lr, model, grads);
        for k in 0..5 {
            train_acc[k] += v[k] * idx.len() as f64;
        }
        progress.batch_done(v[0]);
    }
    Ok((model, train_acc.map(|a| a / n_train as f64)))
}

/// The validation loss of the epoch's weights, the scheduler step, the selection criterion,
/// the metrics row, the `best` (when improved) and `last` checkpoints and `metrics.csv`.
/// Returns the validation loss terms.
fn validate_and_record(
    run: &Run,
    model: &IcdNet,
    t: &mut Training,
    plan: &EpochPlan,
    train_vals: LossValues,
    t0: Instant,
    progress: &mut Progress,
) -> Result<LossValues> {
    let (config, data) = (run.config, run.data);
    let epoch = plan.epoch;
    let state = &mut t.state;
    let eval_model = model.valid();
    let (val, val_windows) = evaluate_loss(
        &eval_model,
        data,
        &data.validation,
        &plan.weights,
        &run.plain,
    )?;
    let val_cal_nll = calibrated_nll(&val_windows);
    if !val.iter().all(|x| x.is_finite()) {
        progress.finish();
        return Err(TrainError::NonFinite {
            what: "validation loss",
            epoch,
            batch: None,
            detail: format!("{val:?}"),
            last_good_epoch: state.epoch,
            checkpoint: run.ck_last.clone(),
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
        phase: plan.phase,
        lr: plan.lr,
        train: train_vals,
        val,
        val_cal_nll,
        seconds: t0.elapsed().as_secs_f64(),
    });
    state.epoch = epoch;
    if improved {
        state.best_val = Some(criterion);
        state.best_epoch = Some(epoch);
        checkpoint::save(&run.ck_best, &eval_model, None, state)?;
        t.best_model = Some(eval_model);
    }
    checkpoint::save(&run.ck_last, model, Some(&t.optim), state)?;
    write_atomic(
        &run.run_dir.join(METRICS_FILE),
        to_csv(&state.metrics).as_bytes(),
    )?;
    Ok(val)
}
