//! Checkpoints and the training state that `--resume` restores.
//!
//! A checkpoint is a directory with `model.bpk` (parameters), `optimizer.bin` (AdamW step count
//! and moments, [`FusedAdamW::to_bytes`]), and `state.json` ([`TrainState`]: completed epoch,
//! plateau scheduler, best-checkpoint tracker, metrics so far). It is written into
//! `NAME.tmp/` and then swapped in by renames, so a crash never leaves a half-written
//! checkpoint under `NAME/` (at worst the previous one survives as `NAME.old/`, which
//! [`resolve`] falls back to).
//!
//! Random streams need no state: the shuffling and dropout stream of epoch `e` is a pure
//! function of `(seed, e)` (see `trainer`), so resuming after epoch `e` replays exactly what an
//! uninterrupted run would have drawn.

use std::fs;
use std::path::{Path, PathBuf};

use burn::prelude::*;
use icd_data::formats::write_atomic;
use icd_model::export::{load_model_bytes, model_to_bytes};
use icd_model::{IcdNet, IcdNetConfig};
use serde::{Deserialize, Serialize};

use crate::adamw::FusedAdamW;
use crate::config::OptimizerConfig;
use crate::error::{Result, TrainError};
use crate::metrics::EpochMetrics;
use crate::plateau::ReduceLrOnPlateau;

pub const MODEL_FILE: &str = "model.bpk";
pub const OPTIMIZER_FILE: &str = "optimizer.bin";
pub const STATE_FILE: &str = "state.json";

/// Everything besides weights and optimizer moments that `--resume` needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Last completed epoch (0 = initial weights, nothing trained yet).
    pub epoch: usize,
    pub scheduler: ReduceLrOnPlateau,
    /// Best validation loss within the current phase and the epoch it was reached.
    pub best_val: Option<f64>,
    pub best_epoch: Option<usize>,
    pub metrics: Vec<EpochMetrics>,
    /// Backend the run trains on; a resume on another backend is refused (numerics differ).
    pub backend: String,
}

/// Writes a checkpoint to `dir` (atomically replacing a previous one).
pub fn save(
    dir: &Path,
    model: &IcdNet,
    optim: Option<&FusedAdamW>,
    state: &TrainState,
) -> Result<()> {
    let tmp = sibling(dir, "tmp");
    let old = sibling(dir, "old");
    let _ = fs::remove_dir_all(&tmp);
    fs::create_dir_all(&tmp).map_err(|e| TrainError::io(&tmp, e))?;
    let ck = |message: String| TrainError::Checkpoint {
        path: tmp.clone(),
        message,
    };
    write_atomic(&tmp.join(MODEL_FILE), &model_to_bytes(model)?)?;
    if let Some(optim) = optim {
        write_atomic(&tmp.join(OPTIMIZER_FILE), &optim.to_bytes())?;
    }
    let json = serde_json::to_vec_pretty(state).map_err(|e| ck(e.to_string()))?;
    write_atomic(&tmp.join(STATE_FILE), &json)?;
    // Swap: NAME → NAME.old, NAME.tmp → NAME, drop NAME.old.
    let _ = fs::remove_dir_all(&old);
    if dir.exists() {
        fs::rename(dir, &old).map_err(|e| TrainError::io(dir, e))?;
    }
    fs::rename(&tmp, dir).map_err(|e| TrainError::io(dir, e))?;
    let _ = fs::remove_dir_all(&old);
    Ok(())
}

fn sibling(dir: &Path, suffix: &str) -> PathBuf {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    dir.with_file_name(format!("{name}.{suffix}"))
}

/// The checkpoint directory to read: `dir`, or `dir.old` if a swap was interrupted.
pub fn resolve(dir: &Path) -> Option<PathBuf> {
    if dir.join(STATE_FILE).is_file() {
        return Some(dir.to_path_buf());
    }
    let old = sibling(dir, "old");
    old.join(STATE_FILE).is_file().then_some(old)
}

/// Reads the training state of a checkpoint.
pub fn load_state(dir: &Path) -> Result<TrainState> {
    let path = dir.join(STATE_FILE);
    let text = fs::read_to_string(&path).map_err(|e| TrainError::io(&path, e))?;
    serde_json::from_str(&text).map_err(|e| TrainError::Checkpoint {
        path,
        message: e.to_string(),
    })
}

/// Loads the checkpoint's weights into a network of `config` on `device`.
pub fn load_model(dir: &Path, config: &IcdNetConfig, device: &Device) -> Result<IcdNet> {
    let path = dir.join(MODEL_FILE);
    let raw = fs::read(&path).map_err(|e| TrainError::io(&path, e))?;
    load_model_bytes(config, raw, device).map_err(|e| TrainError::Checkpoint {
        path,
        message: e.to_string(),
    })
}

/// Restores the optimizer state of a checkpoint.
pub fn load_optimizer(dir: &Path, config: OptimizerConfig) -> Result<FusedAdamW> {
    let path = dir.join(OPTIMIZER_FILE);
    let raw = fs::read(&path).map_err(|e| TrainError::io(&path, e))?;
    FusedAdamW::from_bytes(config, &raw).map_err(|message| TrainError::Checkpoint { path, message })
}
