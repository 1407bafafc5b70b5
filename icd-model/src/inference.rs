//! Inference API used by the estimator: load an export, feed raw IMU windows, get displacement
//! and variance.
//!
//! The predictor runs on a plain (non-autodiff) device with dropout off. It applies the input
//! normalisation stored with the weights, so callers pass **raw** IMU: one window is `6 × T`
//! `f32` values, channel-major (acc x, y, z [m/s²] then gyro x, y, z [rad/s], body frame), the
//! same layout as `icd_data::windows::ImuWindow::imu`.

use std::path::Path;

use burn::prelude::*;

use crate::backend::BackendKind;
use crate::error::{ModelError, Result};
use crate::export::{self, ExportMetadata};
use crate::fast::FastForward;
use crate::model::{IMU_CHANNELS, IcdNet};

/// One window's prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// Displacement over the window, world frame of the training data [m].
    pub displacement_m: [f64; 3],
    /// Predicted variance of each displacement component, `σ² = exp(log σ²)` [m²].
    pub variance_m2: [f64; 3],
}

/// A loaded ICD-Net ready for inference.
#[derive(Debug)]
pub struct IcdNetPredictor {
    model: IcdNet,
    /// Weights prepared for single-window calls (see [`crate::fast`]).
    fast: FastForward,
    meta: ExportMetadata,
    device: Device,
}

impl IcdNetPredictor {
    /// Loads an export directory, or a run directory (its `export/`), on the default backend.
    pub fn load(run_dir_or_export_dir: &Path) -> Result<Self> {
        Self::load_on(run_dir_or_export_dir, BackendKind::default_compiled()?)
    }

    /// As [`load`](Self::load), on the given backend.
    pub fn load_on(run_dir_or_export_dir: &Path, backend: BackendKind) -> Result<Self> {
        let dir = export::resolve_export_dir(run_dir_or_export_dir)?;
        let meta = ExportMetadata::read(&dir.join(export::METADATA_FILE))?;
        let device = backend.device()?;
        let model =
            export::load_model(&meta.model, &dir.join(export::WEIGHTS_FILE), &device)?.valid();
        let fast = FastForward::new(&model);
        Ok(Self {
            model,
            fast,
            meta,
            device,
        })
    }

    /// Wraps an in-memory model (e.g. right after training) with its metadata.
    pub fn from_parts(model: IcdNet, meta: ExportMetadata, device: Device) -> Self {
        let model = model.valid();
        let fast = FastForward::new(&model);
        Self {
            model,
            fast,
            meta,
            device,
        }
    }

    /// Samples per window `T`.
    pub fn samples(&self) -> usize {
        self.meta.model.samples
    }

    /// Window length [s].
    pub fn window_s(&self) -> f64 {
        self.meta.model.window_s
    }

    /// IMU rate the network expects [Hz].
    pub fn rate_hz(&self) -> f64 {
        self.meta.rate_hz
    }

    /// The metadata stored with the weights.
    pub fn metadata(&self) -> &ExportMetadata {
        &self.meta
    }

    /// The underlying network (validation mode).
    pub fn model(&self) -> &IcdNet {
        &self.model
    }

    /// The single-window forward pass `predict_one` uses.
    pub fn fast_forward(&self) -> &FastForward {
        &self.fast
    }

    /// Predicts one raw window (`6 × T` values, channel-major), on the single-window path
    /// ([`FastForward`]; equal to the module's forward up to f32 summation order).
    pub fn predict_one(&self, window: &[f32]) -> Result<Prediction> {
        Ok(self.predict(&[window])?[0])
    }

    /// As [`predict_one`](Self::predict_one) but through the Burn module (the reference the
    /// fast path is benchmarked and tested against).
    pub fn predict_one_module(&self, window: &[f32]) -> Result<Prediction> {
        let input = self.normalized(&[window])?;
        Ok(self.predict_module(input, 1)?[0])
    }

    /// Predicts a batch of raw windows (each `6 × T` values, channel-major) in one forward pass.
    /// A single window takes the single-window path ([`FastForward`]), more go through the Burn
    /// module (its GEMM wins from two windows on).
    pub fn predict(&self, windows: &[&[f32]]) -> Result<Vec<Prediction>> {
        if windows.is_empty() {
            return Ok(Vec::new());
        }
        let input = self.normalized(windows)?;
        if windows.len() == 1 {
            let (d, lv) = self.fast.forward(&input);
            return Ok(vec![Prediction {
                displacement_m: d.map(|v| v as f64),
                variance_m2: lv.map(|v| (v as f64).exp()),
            }]);
        }
        self.predict_module(input, windows.len())
    }

    /// Checks and normalises raw windows into one `[B, 6, T]` buffer.
    fn normalized(&self, windows: &[&[f32]]) -> Result<Vec<f32>> {
        let t = self.samples();
        let n = IMU_CHANNELS * t;
        let mut input = Vec::with_capacity(windows.len() * n);
        for (index, w) in windows.iter().enumerate() {
            if w.len() != n {
                return Err(ModelError::WindowLength {
                    index,
                    expected: n,
                    samples: t,
                    got: w.len(),
                });
            }
            if let Some(pos) = w.iter().position(|v| !v.is_finite()) {
                return Err(ModelError::NonFiniteInput {
                    index,
                    channel: pos / t,
                    sample: pos % t,
                });
            }
            let start = input.len();
            input.extend_from_slice(w);
            self.meta.normalization.apply_in_place(&mut input[start..]);
        }
        Ok(input)
    }

    fn predict_module(&self, input: Vec<f32>, b: usize) -> Result<Vec<Prediction>> {
        let t = self.samples();
        let x = Tensor::<3>::from_data(TensorData::new(input, [b, IMU_CHANNELS, t]), &self.device);
        let out = self.model.forward(x);
        let disp = read_f32(out.displacement)?;
        let log_var = read_f32(out.log_var)?;
        Ok((0..b)
            .map(|i| Prediction {
                displacement_m: std::array::from_fn(|k| disp[3 * i + k] as f64),
                variance_m2: std::array::from_fn(|k| (log_var[3 * i + k] as f64).exp()),
            })
            .collect())
    }
}

fn read_f32<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.into_data()
        .try_to_vec::<f32>()
        .map_err(|e| ModelError::Readback(format!("{e:?}")))
}
