//! The exported-weights format: what a trained ICD-Net is, on disk.
//!
//! An export directory holds two files, written by `icd-train` (atomically):
//!
//! * [`WEIGHTS_FILE`] (`model.bpk`): the parameters in Burn's burnpack format;
//! * [`METADATA_FILE`] (`metadata.json`): [`ExportMetadata`] — the network config (so the exact
//!   module can be rebuilt, its `formulation` included), `T`, IMU rate, window length, the
//!   per-channel input normalisation computed on the training windows (6 channels, 9 for
//!   `body`), the variance calibration fitted on the validation windows
//!   ([`VarianceCalibration`]), how the exported epoch was chosen, and provenance (dataset,
//!   training profile, git revision, Burn version). Files written before the `body` formulation existed have no
//!   `formulation`, calibration or selection: they load as the `paper` network with raw σ.
//!
//! A run directory keeps its export in [`EXPORT_DIR`] (`export/`); the loaders accept either.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use serde::{Deserialize, Serialize};

use crate::error::{ModelError, Result};
use crate::model::{IMU_CHANNELS, IcdNet, IcdNetConfig};

pub const WEIGHTS_FILE: &str = "model.bpk";
pub const METADATA_FILE: &str = "metadata.json";
pub const EXPORT_DIR: &str = "export";
/// Version of the metadata layout; bumped on incompatible changes.
pub const FORMAT_VERSION: u32 = 1;
/// The Burn version the weights were written with (the workspace pins it).
pub const BURN_VERSION: &str = "0.22.1";

/// Per-channel input normalisation `x' = (x − mean)/std`, computed on training windows only.
/// Channel order: acc x, y, z \[m/s²\], gyro x, y, z \[rad/s\], and for the body formulation the
/// gravity direction x, y, z [unit vector] (6 or 9 channels; the JSON is the same arrays).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalization {
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
}

impl Normalization {
    /// The identity transform (mean 0, std 1) of the paper's 6 channels.
    pub fn identity() -> Self {
        Self::identity_of(IMU_CHANNELS)
    }

    /// The identity transform of `channels` channels.
    pub fn identity_of(channels: usize) -> Self {
        Self {
            mean: vec![0.0; channels],
            std: vec![1.0; channels],
        }
    }

    /// Number of channels.
    pub fn channels(&self) -> usize {
        self.mean.len()
    }

    /// Checks that there are `channels` channels and every std is positive and finite.
    pub fn validate(&self, channels: usize) -> Result<(), String> {
        if self.mean.len() != channels || self.std.len() != channels {
            return Err(format!(
                "{} means and {} standard deviations for a network of {channels} input channels",
                self.mean.len(),
                self.std.len()
            ));
        }
        for c in 0..channels {
            if !(self.mean[c].is_finite() && self.std[c].is_finite() && self.std[c] > 0.0) {
                return Err(format!(
                    "channel {c}: mean {} / std {} must be finite with std > 0",
                    self.mean[c], self.std[c]
                ));
            }
        }
        Ok(())
    }

    /// Normalises one channel-major window `channels × T` in place.
    pub fn apply_in_place(&self, window: &mut [f32]) {
        let t = window.len() / self.channels();
        for (c, chunk) in window.chunks_exact_mut(t).enumerate() {
            let (m, s) = (self.mean[c], self.std[c]);
            for v in chunk {
                *v = ((*v as f64 - m) / s) as f32;
            }
        }
    }
}

/// The per-axis variance scale fitted after training: on held-out windows with
/// errors `e_k` and predicted variances `σ²_k`, `s_k = mean(e_k² / σ²_k)`, the maximum-likelihood
/// scale of a Gaussian whose variance is `s_k σ²_k`. Calibrated variance = `s_k · σ²_k`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VarianceCalibration {
    /// `s_x, s_y, s_z`.
    pub scale: [f64; 3],
    /// The windows it was fitted on (`validation`) and how many.
    pub fitted_on: String,
    pub windows: usize,
    /// Whether the predictor's `variance_m2` applies it (the `body` profile) or reports the raw
    /// variance (the `paper` profile, as the paper; the scale is then only recorded).
    pub applied: bool,
}

impl VarianceCalibration {
    /// The scale `s_k = mean(e_k²/σ²_k)` of windows with errors `e` and variances `var`
    /// (per window `[x, y, z]`). `None` without windows or with a non-positive variance.
    pub fn fit(errors: &[[f64; 3]], variances: &[[f64; 3]]) -> Option<[f64; 3]> {
        if errors.is_empty() || errors.len() != variances.len() {
            return None;
        }
        let mut s = [0.0; 3];
        for (e, v) in errors.iter().zip(variances) {
            for k in 0..3 {
                if !(v[k] > 0.0 && v[k].is_finite()) {
                    return None;
                }
                s[k] += e[k] * e[k] / v[k];
            }
        }
        Some(s.map(|x| x / errors.len() as f64))
    }

    fn validate(&self) -> Result<(), String> {
        if self.scale.iter().all(|s| s.is_finite() && *s > 0.0) {
            Ok(())
        } else {
            Err(format!(
                "variance_calibration.scale {:?} must be finite and positive",
                self.scale
            ))
        }
    }
}

/// Metadata stored beside the weights (`metadata.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExportMetadata {
    pub format_version: u32,
    /// The network; `model.samples` is `T`, `model.window_s` the window length,
    /// `model.formulation` what it predicts (`paper` when absent: older exports).
    pub model: IcdNetConfig,
    /// IMU rate the network was trained at \[Hz\] (`T = rate · window_s`).
    pub rate_hz: f64,
    /// Input normalisation (applied inside the predictor: feed raw IMU).
    pub normalization: Normalization,
    /// Parameter count of the network.
    pub num_params: usize,
    /// Free-text description of the training data (path, sequences, whether simulated).
    pub dataset: String,
    /// Training profile (`paper`, `quick`, `smoke`, …) and seed.
    pub profile: String,
    pub seed: u64,
    /// Epochs actually trained and the epoch whose weights these are.
    pub epochs_trained: usize,
    pub selected_epoch: usize,
    /// `git rev-parse HEAD` of the workspace at training time, if available.
    pub git_revision: Option<String>,
    pub burn_version: String,
    /// Backend the network was trained on (`flex` / `ndarray`).
    pub trained_backend: String,
    /// The per-axis variance scale fitted on validation windows (absent in older exports).
    #[serde(default)]
    pub variance_calibration: Option<VarianceCalibration>,
    /// How the exported epoch was chosen (free text; absent in older exports, which used the
    /// lowest total validation loss of the last phase).
    #[serde(default)]
    pub selection: Option<String>,
    /// Per training-data sequence its content fingerprint (`icd_data::fingerprint`: the
    /// simulator settings of a simulated sequence, the text files of a real one), so an
    /// evaluation can tell whether it reads the data the network was trained on (absent in
    /// older exports).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub training_data: Option<std::collections::BTreeMap<String, String>>,
}

impl ExportMetadata {
    /// Reads and validates `metadata.json`.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| ModelError::Io {
            path: path.into(),
            source,
        })?;
        let meta: ExportMetadata =
            serde_json::from_str(&text).map_err(|e| ModelError::Metadata {
                path: path.into(),
                message: e.to_string(),
            })?;
        let bad = |message: String| ModelError::Metadata {
            path: path.into(),
            message,
        };
        if meta.format_version != FORMAT_VERSION {
            return Err(bad(format!(
                "format_version {} is not supported (this build reads {FORMAT_VERSION})",
                meta.format_version
            )));
        }
        meta.model.validate().map_err(|e| bad(e.to_string()))?;
        meta.normalization
            .validate(meta.model.input_channels())
            .map_err(bad)?;
        if let Some(c) = &meta.variance_calibration {
            c.validate().map_err(bad)?;
        }
        if !(meta.rate_hz.is_finite() && meta.rate_hz > 0.0) {
            return Err(bad(format!("rate_hz = {} must be positive", meta.rate_hz)));
        }
        Ok(meta)
    }

    /// The per-axis variance scale fitted on validation windows, applied or not (ones when the
    /// export records none). The estimator's `--nn-variance fitted` uses it on the raw variance.
    pub fn recorded_variance_scale(&self) -> [f64; 3] {
        self.variance_calibration
            .as_ref()
            .map_or([1.0; 3], |c| c.scale)
    }

    /// The per-axis factor the predictor's calibrated variance carries over the raw one: the
    /// recorded scale when the export applies it (the `body` profile), else ones (the `paper`
    /// profile records it only, as the paper reports raw σ).
    pub fn applied_variance_scale(&self) -> [f64; 3] {
        match &self.variance_calibration {
            Some(c) if c.applied => c.scale,
            _ => [1.0; 3],
        }
    }

    /// Pretty JSON of the metadata.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("metadata serialises (plain data)")
    }
}

/// Resolves `dir` to an export directory: `dir` itself if it holds `metadata.json`, else
/// `dir/export/`.
pub fn resolve_export_dir(dir: &Path) -> Result<PathBuf> {
    if dir.join(METADATA_FILE).is_file() {
        return Ok(dir.to_path_buf());
    }
    let nested = dir.join(EXPORT_DIR);
    if nested.join(METADATA_FILE).is_file() {
        return Ok(nested);
    }
    Err(ModelError::NoExport {
        dir: dir.to_path_buf(),
        as_export: dir.join(METADATA_FILE),
        as_run: nested.join(METADATA_FILE),
    })
}

/// Serialises the module's parameters to burnpack bytes (for an atomic write by the caller).
pub fn model_to_bytes(model: &IcdNet) -> Result<Vec<u8>> {
    let bytes = model
        .valid()
        .into_record()
        .into_bytes()
        .map_err(|e| ModelError::Weights {
            path: PathBuf::new(),
            message: e.to_string(),
        })?;
    Ok(bytes.to_vec())
}

/// Builds the network of `config` on `device` and loads burnpack weights from `path`.
pub fn load_model(config: &IcdNetConfig, path: &Path, device: &Device) -> Result<IcdNet> {
    let raw = std::fs::read(path).map_err(|source| ModelError::Io {
        path: path.into(),
        source,
    })?;
    load_model_bytes(config, raw, device).map_err(|e| match e {
        ModelError::Weights { message, .. } => ModelError::Weights {
            path: path.into(),
            message,
        },
        other => other,
    })
}

/// As [`load_model`], from bytes already in memory.
pub fn load_model_bytes(config: &IcdNetConfig, raw: Vec<u8>, device: &Device) -> Result<IcdNet> {
    let weights_err = |message: String| ModelError::Weights {
        path: PathBuf::new(),
        message,
    };
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(raw))
        .map_err(|e| weights_err(e.to_string()))?;
    // The seed only fills the parameters the record then overwrites (all of them: partial
    // loads are refused).
    let model = config.init(device, 0)?;
    model
        .try_load_record(record)
        .map_err(|e| weights_err(e.to_string()))
}
