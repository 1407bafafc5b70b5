//! The first step of a training call: a fresh run (its `config.toml` and an epoch-0
//! checkpoint) or a resumed one (the saved configuration, state, weights and AdamW moments,
//! checked against this call), and the `best` network found so far.
//!
//! Owns the refusals of a resume that would not continue the same run (other configuration,
//! other backend, no checkpoint) and of a fresh start over an existing run. It must not train
//! or evaluate.

use icd_data::formats::write_atomic;
use icd_model::IcdNet;

use super::epoch::Training;
use super::{Run, optimizer};
use crate::checkpoint::{self, TrainState};
use crate::config::TrainConfig;
use crate::error::{Result, TrainError};
use crate::plateau::ReduceLrOnPlateau;

/// The network being trained (autodiff device) and the loop's state at the first epoch to run.
pub(super) fn start_or_resume(run: &Run) -> Result<(IcdNet, Training)> {
    let (model, optim, state) = if run.opts.resume {
        resume(run)?
    } else {
        start(run)?
    };
    let best_model: Option<IcdNet> =
        if state.best_epoch.is_some() && run.ck_best.join(checkpoint::MODEL_FILE).is_file() {
            Some(checkpoint::load_model(
                &run.ck_best,
                &run.net_cfg,
                &run.plain,
            )?)
        } else {
            None
        };
    Ok((
        model,
        Training {
            optim,
            state,
            best_model,
        },
    ))
}

/// Loads the `last` checkpoint of the run, refusing one this call would not continue.
fn resume(run: &Run) -> Result<(IcdNet, crate::adamw::FusedAdamW, TrainState)> {
    let (config, run_dir, ck_last, config_path) =
        (run.config, run.run_dir, &run.ck_last, &run.config_path);
    let dir = checkpoint::resolve(ck_last).ok_or_else(|| TrainError::Resume {
        dir: run_dir.into(),
        message: format!("no checkpoint in {}", ck_last.display()),
    })?;
    let saved = TrainConfig::from_toml_file(config_path)?;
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
    if state.backend != run.opts.backend.name() {
        return Err(TrainError::Resume {
            dir: run_dir.into(),
            message: format!(
                "the run trains on `{}`, not `{}`",
                state.backend, run.opts.backend
            ),
        });
    }
    let model = checkpoint::load_model(&dir, &run.net_cfg, &run.ad)?;
    let optim = if state.epoch > 0 {
        checkpoint::load_optimizer(&dir, config.optimizer)?
    } else {
        optimizer(config)
    };
    Ok((model, optim, state))
}

/// Starts a new run: `config.toml`, the initial weights and their epoch-0 checkpoint.
fn start(run: &Run) -> Result<(IcdNet, crate::adamw::FusedAdamW, TrainState)> {
    let (config, run_dir, ck_last, config_path) =
        (run.config, run.run_dir, &run.ck_last, &run.config_path);
    if checkpoint::resolve(ck_last).is_some() {
        return Err(TrainError::Resume {
            dir: run_dir.into(),
            message: "the directory already holds a run; pass --resume to continue it or --out to train into a new directory".into(),
        });
    }
    std::fs::create_dir_all(run_dir).map_err(|e| TrainError::io(run_dir, e))?;
    write_atomic(config_path, config.to_toml().as_bytes())?;
    let model = run.net_cfg.init(&run.ad, config.seed)?;
    let state = TrainState {
        epoch: 0,
        scheduler: ReduceLrOnPlateau::new(config.plateau, config.optimizer.lr),
        best_val: None,
        best_epoch: None,
        metrics: Vec::new(),
        backend: run.opts.backend.name().into(),
    };
    // Epoch-0 checkpoint: even a failure in the first epoch leaves a good checkpoint.
    checkpoint::save(ck_last, &model, None, &state)?;
    Ok((model, optimizer(config), state))
}
