//! Inference API used by the estimator: load an export, feed raw IMU windows, get displacement
//! and variance.
//!
//! The predictor runs on a plain (non-autodiff) device with dropout off. It applies the input
//! normalisation stored with the weights, so callers pass **raw** IMU: one window is `6 × T`
//! `f32` values, channel-major (acc x, y, z \[m/s²\] then gyro x, y, z \[rad/s\], body frame), the
//! same layout as `icd_data::windows::ImuWindow::imu`.
//!
//! # The two formulations
//!
//! * `paper` exports ([`IcdNetPredictor::predict`], [`IcdNetPredictor::predict_one`]): the
//!   window alone; the displacement is in the world frame of the training data
//!   ([`OutputFrame::World`]), which the caller must align to its own (the paper's Procrustes).
//! * `body` exports ([`IcdNetPredictor::predict_body`], [`IcdNetPredictor::predict_body_one`]):
//!   the window **and the caller's orientation at the window's end**, `R_world_body(t_end)` as a
//!   unit quaternion `[x, y, z, w]` of the IMU body in a z-up world (only its gravity direction
//!   is used; yaw is irrelevant). The window's gyro carries it back over the window to give the
//!   gravity direction at each sample ([`crate::body`]). The displacement is
//!   `R_endᵀ (p(t_end) − p(t_start))`, in the body frame at the window's end
//!   ([`OutputFrame::BodyAtWindowEnd`]): a caller with its own estimate `R̂_end` uses
//!   `p(t_end) − p(t_start) ≈ R̂_end · d`. No ground truth is involved.
//!
//! # Variances
//!
//! [`Prediction::variance_m2`] is what the export says to use: the raw network variance times
//! the per-axis scale fitted on validation windows when the export applies one (the `body`
//! profile), else the raw variance (the `paper` profile, as the paper).
//! [`Prediction::raw_variance_m2`] is always the network's own `exp(log σ²)`.
//! [`Prediction::sigma_m`] gives either as a standard deviation ([`Sigma::Calibrated`], the
//! default, or [`Sigma::Raw`]).
//!
//! # Use from the estimator (icd-slam, `body` exports)
//!
//! ```text
//! let net = IcdNetPredictor::load(Path::new("runs/ansfl-body"))?;   // run or export dir
//! assert_eq!(net.output_frame(), OutputFrame::BodyAtWindowEnd);
//! // imu: the T = rate_hz · window_s samples of [t_end − window_s, t_end), 6 × T f32,
//! // channel-major (acc x y z \[m/s²\], gyro x y z \[rad/s\]), raw (bias included), IMU frame;
//! // q_end: the estimator's R_world_imu at t_end, [x, y, z, w], z-up world (yaw unused).
//! let p = net.predict_body_one(&imu, q_end)?;                        // fast batch-1 path
//! // Measurement: p.displacement_m ≈ R_endᵀ (p(t_end) − p(t_end − window_s)),
//! // per-axis variance p.variance_m2 (calibrated; p.raw_variance_m2 uncalibrated),
//! // or σ: p.sigma_m(Sigma::Calibrated) / p.sigma_m(Sigma::Raw).
//! ```
//!
//! The orientation is the only state the network sees, and only its gravity direction:
//! an attitude error of ε rad tilts every gravity channel by ε (training augments the
//! gravity direction by ±5° so that small tilts are expected). No ground truth is involved.

use std::path::Path;

use burn::prelude::*;

use crate::backend::BackendKind;
use crate::body;
use crate::error::{ModelError, Result};
use crate::export::{self, ExportMetadata};
use crate::fast::FastForward;
use crate::model::{Formulation, IMU_CHANNELS, IcdNet};

/// The frame a prediction's displacement is expressed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputFrame {
    /// The world frame of the training data (`paper`).
    World,
    /// The IMU body frame at the window's end (`body`).
    BodyAtWindowEnd,
}

/// One window's prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// Displacement over the window \[m\], in [`IcdNetPredictor::output_frame`].
    pub displacement_m: [f64; 3],
    /// Variance of each displacement component to use \[m²\]: calibrated (`s_k · σ²_k`) when the
    /// export applies its variance calibration, else the raw `σ²_k` (module docs).
    pub variance_m2: [f64; 3],
    /// The network's own variance `σ² = exp(log σ²)` \[m²\], never scaled.
    pub raw_variance_m2: [f64; 3],
}

/// Which standard deviation [`Prediction::sigma_m`] returns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Sigma {
    /// What the export says to use (`s_k · σ²_k` when it applies its calibration, as the
    /// `body` profile does; else raw): [`Prediction::variance_m2`].
    #[default]
    Calibrated,
    /// The network's own `σ_k`: [`Prediction::raw_variance_m2`].
    Raw,
}

impl Prediction {
    /// Per-axis standard deviation \[m\] of [`Prediction::displacement_m`].
    pub fn sigma_m(&self, which: Sigma) -> [f64; 3] {
        match which {
            Sigma::Calibrated => self.variance_m2.map(f64::sqrt),
            Sigma::Raw => self.raw_variance_m2.map(f64::sqrt),
        }
    }
}

/// One `body` window: raw IMU and the caller's orientation at the window's end.
#[derive(Debug, Clone, Copy)]
pub struct BodyWindow<'a> {
    /// `6 × T` raw IMU values, channel-major (as for `paper`).
    pub imu: &'a [f32],
    /// `R_world_body(t_end)` as `[x, y, z, w]` (Hamilton), z-up world.
    pub orientation_end_xyzw: [f64; 4],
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

    /// Window length \[s\].
    pub fn window_s(&self) -> f64 {
        self.meta.model.window_s
    }

    /// IMU rate the network expects \[Hz\].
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

    /// `paper` or `body`.
    pub fn formulation(&self) -> Formulation {
        self.meta.model.formulation
    }

    /// The frame of [`Prediction::displacement_m`].
    pub fn output_frame(&self) -> OutputFrame {
        match self.formulation() {
            Formulation::Paper => OutputFrame::World,
            Formulation::Body => OutputFrame::BodyAtWindowEnd,
        }
    }

    /// The per-axis factor [`Prediction::variance_m2`] applies to the raw variance (ones when
    /// the export applies no calibration).
    pub fn variance_scale(&self) -> [f64; 3] {
        self.meta.applied_variance_scale()
    }

    /// Predicts one raw window (`6 × T` values, channel-major) of a `paper` export, on the
    /// single-window path ([`FastForward`]; equal to the module's forward up to f32 summation
    /// order).
    pub fn predict_one(&self, window: &[f32]) -> Result<Prediction> {
        Ok(self.predict(&[window])?[0])
    }

    /// As [`predict_one`](Self::predict_one) but through the Burn module (the reference the
    /// fast path is benchmarked and tested against). Takes the network input: `6 × T` for
    /// `paper`, `9 × T` ([`body::body_input`]) for `body`.
    pub fn predict_one_module(&self, input: &[f32]) -> Result<Prediction> {
        let input = self.normalized(&[input])?;
        Ok(self.predict_module(input, 1)?[0])
    }

    /// Predicts a batch of raw windows of a `paper` export (each `6 × T` values,
    /// channel-major) in one forward pass. A single window takes the single-window path
    /// ([`FastForward`]), more go through the Burn module (its GEMM wins from two windows on).
    /// A `body` export needs each window's orientation: [`predict_body`](Self::predict_body).
    pub fn predict(&self, windows: &[&[f32]]) -> Result<Vec<Prediction>> {
        if self.formulation() == Formulation::Body {
            return Err(ModelError::NeedsOrientation);
        }
        self.predict_inputs(windows)
    }

    /// Predicts `body` windows (module docs): each window's raw IMU and the orientation at its
    /// end. Displacements are in the body frame at each window's end.
    pub fn predict_body(&self, windows: &[BodyWindow<'_>]) -> Result<Vec<Prediction>> {
        if self.formulation() != Formulation::Body {
            return Err(ModelError::NotBody);
        }
        let n = IMU_CHANNELS * self.samples();
        let mut inputs = Vec::with_capacity(windows.len());
        for (index, w) in windows.iter().enumerate() {
            if w.imu.len() != n {
                return Err(ModelError::WindowLength {
                    index,
                    expected: n,
                    samples: self.samples(),
                    got: w.imu.len(),
                });
            }
            let q = w.orientation_end_xyzw;
            let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            if !(norm.is_finite() && (norm - 1.0).abs() < 1e-3) {
                return Err(ModelError::BadOrientation { index, q });
            }
            // Non-finite IMU values are reported by `normalized` with their channel/sample.
            inputs.push(body::body_input(w.imu, q, self.window_s()));
        }
        let refs: Vec<&[f32]> = inputs.iter().map(Vec::as_slice).collect();
        self.predict_inputs(&refs)
    }

    /// One `body` window on the single-window path: the API icd-slam calls (module docs).
    ///
    /// `imu`: the window's `6 × T` raw IMU values, channel-major, `T` = [`samples`](Self::samples)
    /// samples at [`rate_hz`](Self::rate_hz) ending at the window's end; `orientation_end_xyzw`:
    /// `R_world_body` at the window's end, `[x, y, z, w]`, z-up world (norm within 1e-3 of 1;
    /// only the gravity direction is used, the gyro carries it back over the window). Returns
    /// the displacement over the window in the body frame at its end,
    /// `R_endᵀ (p(t_end) − p(t_start))` \[m\], with calibrated (`variance_m2`) and raw
    /// (`raw_variance_m2`) variances. Errors: not a `body` export, wrong length, a
    /// non-unit orientation, non-finite IMU values.
    pub fn predict_body_one(
        &self,
        imu: &[f32],
        orientation_end_xyzw: [f64; 4],
    ) -> Result<Prediction> {
        Ok(self.predict_body(&[BodyWindow {
            imu,
            orientation_end_xyzw,
        }])?[0])
    }

    /// Predicts network inputs that are already built (raw, not normalised): `6 × T` for
    /// `paper`, `9 × T` for `body` ([`body::body_input`]). What [`predict`](Self::predict) and
    /// [`predict_body`](Self::predict_body) end in; training's evaluation uses it with the
    /// ground-truth orientation.
    pub fn predict_inputs(&self, windows: &[&[f32]]) -> Result<Vec<Prediction>> {
        if windows.is_empty() {
            return Ok(Vec::new());
        }
        let input = self.normalized(windows)?;
        if windows.len() == 1 {
            let (d, lv) = self.fast.forward(&input);
            return Ok(vec![self.prediction(d, lv)]);
        }
        self.predict_module(input, windows.len())
    }

    fn prediction(&self, d: [f32; 3], log_var: [f32; 3]) -> Prediction {
        let raw = log_var.map(|v| (v as f64).exp());
        let s = self.variance_scale();
        Prediction {
            displacement_m: d.map(|v| v as f64),
            variance_m2: std::array::from_fn(|k| raw[k] * s[k]),
            raw_variance_m2: raw,
        }
    }

    /// Checks and normalises raw inputs into one `[B, C, T]` buffer.
    fn normalized(&self, windows: &[&[f32]]) -> Result<Vec<f32>> {
        let t = self.samples();
        let channels = self.meta.model.input_channels();
        let n = channels * t;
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
        let channels = self.meta.model.input_channels();
        let x = Tensor::<3>::from_data(TensorData::new(input, [b, channels, t]), &self.device);
        let out = self.model.forward(x);
        let disp = read_f32(out.displacement)?;
        let log_var = read_f32(out.log_var)?;
        Ok((0..b)
            .map(|i| {
                self.prediction(
                    std::array::from_fn(|k| disp[3 * i + k]),
                    std::array::from_fn(|k| log_var[3 * i + k]),
                )
            })
            .collect())
    }
}

fn read_f32<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.into_data()
        .try_to_vec::<f32>()
        .map_err(|e| ModelError::Readback(format!("{e:?}")))
}
