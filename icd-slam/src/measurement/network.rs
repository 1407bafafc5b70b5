//! ICD-Net as a [`VelocityMeasurementSource`]: the trained network run over a sequence's IMU log.
//!
//! Owns: loading an export (through `icd-model`'s inference API), checking that the network's
//! `T` and IMU rate match the sequence, cutting the 1-s window ending at each query time with
//! the training sample rule (`icd_data::windows::window_ending_at`), batching the forward
//! passes, and turning a [`Prediction`] into the paper's measurement (`d_NN` over the window
//! ending at `t`, `Δt` = the network's window, per-axis `σ²`). It must not align frames (the
//! runner's Procrustes step maps the network's ground-truth world into the SLAM world, exactly
//! as for the oracle), decide the query schedule or the active interval (the runner does), or
//! weight the factor (`factors` does).
//!
//! Batching: a forward pass streams all of FC1's weights (13,000 × 256 at T = 1000) whatever
//! the batch size, so one pass over 64 windows is cheaper than 64 passes (measured with the
//! default network on the shared 2-core machine: 21 ms batched vs 38 ms one by one). The runner
//! only asks for a time when it needs it, and its first query comes after the Procrustes
//! alignment, whose frame is not known in advance. So on a cache miss at `t` the
//! source predicts `t` together with the next frame times that the runner's own 10-Hz rule
//! would select after `t` (inside the active interval), up to [`NetworkVelocitySource::chunk`]
//! windows, in one `predict` call: one forward pass per 6.4 s of sequence. The lookahead only
//! decides *what is precomputed*: a query it did not foresee is a miss and starts a new batch,
//! so which windows are returned never depends on it. Their values depend on the batch only
//! through f32 rounding: a batched matrix product may round differently from a one-row one
//! (measured ~2e-7 relative on flex); `chunk = 1` gives exactly `predict_one`.
//!
//! A `body` export (icd-model's body formulation) predicts the displacement in the
//! body frame at the window's end from the IMU and the gravity direction, which it takes from
//! the body's attitude at the window's end. Here that attitude is the estimator's own IMU
//! propagation of its newest frame (the runner's `measurement_at_attitude` call; the SLAM world
//! is gravity-aligned like the training world, and only the gravity direction reaches the
//! network, not the yaw). So a body network reads no ground truth, needs no Procrustes
//! alignment, and is queried one window at a time, when the runner asks (its attitude is not
//! known in advance; single windows take icd-model's fast path).
//!
//! σ: the export's calibrated variance by default ([`NnVariance::Calibrated`]; raw × the
//! validation-fitted scale when the export carries one), the network's own on request.

use super::{
    DisplacementMeasurement, MeasurementFrame, VelocityMeasurementSource, frame_times_imu,
};
use crate::SlamError;
use icd_data::Sequence;
use icd_data::dataset::nominal_imu_rate_hz;
use icd_data::windows::window_ending_at;
use icd_model::{Formulation, IcdNetPredictor, Prediction};
use nalgebra::{UnitQuaternion, Vector3};
use std::collections::HashMap;
use std::path::Path;

/// Relative tolerance between the sequence's nominal IMU rate and the rate the network was
/// trained at. Real logs jitter by well under 1 %; a different sensor rate (200 vs 1000 Hz)
/// is far outside it, and `T` must match exactly in any case.
const RATE_TOLERANCE: f64 = 0.01;

/// Default number of windows per forward pass.
pub const DEFAULT_CHUNK: usize = 64;

/// Which of the export's variances becomes the measurement's `σ²`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NnVariance {
    /// The export's calibrated variance (icd-model `Prediction::variance_m2`: the raw one
    /// scaled per axis on validation windows when the export applies a calibration).
    #[default]
    Calibrated,
    /// The network's own `σ² = exp(log σ²)`, unscaled.
    Raw,
    /// The raw `σ²` times the validation-fitted scale the export records, whether or not the
    /// export applies it: a `paper` export records its scale without applying it (as the
    /// paper, whose σ is used raw), so this is how its calibrated σ is tried in the estimator
    /// (the variance ablation of `experiments`). The same as `Calibrated` for an export that applies its scale;
    /// raw for one without a recorded scale.
    Fitted,
}

/// The network over one sequence, with a cache of predictions keyed by the query time's bits.
pub struct NetworkVelocitySource<'a> {
    predictor: IcdNetPredictor,
    seq: &'a Sequence,
    /// Frame times on the IMU clock, sorted: the times the runner can query.
    candidates: Vec<f64>,
    /// The runner's measurement rate \[Hz\], used only for the batch lookahead.
    rate_hz: f64,
    /// Measurements are produced only for `t_end` in this interval.
    pub active: (f64, f64),
    /// Windows per forward pass (≥ 1; `paper` exports only, a `body` one predicts each window
    /// when asked).
    pub chunk: usize,
    /// Calibrated (default) or raw σ².
    pub variance: NnVariance,
    cache: HashMap<u64, Option<Prediction>>,
    /// Windows run through the network so far.
    pub windows_predicted: usize,
    /// Forward passes so far.
    pub batches: usize,
    /// Prediction failures (the window is then reported as unavailable); the first few kept.
    pub errors: Vec<String>,
}

impl<'a> NetworkVelocitySource<'a> {
    /// Loads the export in `weights` (a run directory or its `export/`) on the default backend.
    pub fn from_dir(weights: &Path, seq: &'a Sequence, rate_hz: f64) -> Result<Self, SlamError> {
        let predictor = IcdNetPredictor::load(weights).map_err(|source| SlamError::Weights {
            path: weights.to_path_buf(),
            source,
        })?;
        Self::new(predictor, seq, rate_hz)
    }

    /// Wraps a loaded predictor; fails when its `T` or IMU rate does not match the sequence.
    /// `rate_hz` is the runner's measurement rate (`RunConfig::nn_rate_hz`).
    pub fn new(
        predictor: IcdNetPredictor,
        seq: &'a Sequence,
        rate_hz: f64,
    ) -> Result<Self, SlamError> {
        let seq_rate = nominal_imu_rate_hz(seq).ok_or_else(|| {
            SlamError::Input(format!(
                "sequence {} has too few IMU samples to measure its rate",
                seq.name
            ))
        })?;
        let (net_rate, window_s, t_net) = (
            predictor.rate_hz(),
            predictor.window_s(),
            predictor.samples(),
        );
        // The same rounding as training (`icd_data::windows::samples_per_window`).
        let t_seq = (seq_rate * window_s).round() as usize;
        if t_seq != t_net || ((seq_rate - net_rate) / net_rate).abs() > RATE_TOLERANCE {
            return Err(SlamError::Input(format!(
                "IMU rate mismatch: sequence {} is sampled at {seq_rate:.2} Hz (T = {t_seq} per {window_s}-s window), \
                 the network was trained at {net_rate:.2} Hz with T = {t_net}; resample the IMU or use weights trained at this rate",
                seq.name
            )));
        }
        if !(rate_hz > 0.0 && rate_hz.is_finite()) {
            return Err(SlamError::Input(format!(
                "network measurement rate {rate_hz} Hz must be positive"
            )));
        }
        let mut candidates = frame_times_imu(seq);
        candidates.retain(|t| t.is_finite());
        candidates.sort_by(f64::total_cmp);
        Ok(Self {
            predictor,
            seq,
            candidates,
            rate_hz,
            active: (f64::NEG_INFINITY, f64::INFINITY),
            chunk: DEFAULT_CHUNK,
            variance: NnVariance::default(),
            cache: HashMap::new(),
            windows_predicted: 0,
            batches: 0,
            errors: Vec::new(),
        })
    }

    /// Which network produced the factors and how much of it ran, as the `network` block of a
    /// run summary (written by icd-slam's CLI and by `experiments all`). `weights` is the run
    /// directory the user named.
    pub fn summary_json(&self, weights: Option<&std::path::Path>) -> serde_json::Value {
        let m = self.predictor().metadata();
        serde_json::json!({
            "weights": weights.map(|p| p.display().to_string()),
            "samples": m.model.samples,
            "window_s": m.model.window_s,
            "rate_hz": m.rate_hz,
            "dataset": m.dataset,
            "profile": m.profile,
            "seed": m.seed,
            "selected_epoch": m.selected_epoch,
            "formulation": self.predictor.formulation(),
            "measurement_frame": self.frame(),
            "variance": self.variance,
            "variance_scale": match self.variance {
                NnVariance::Calibrated => self.predictor.variance_scale(),
                NnVariance::Raw => [1.0; 3],
                NnVariance::Fitted => self.predictor.metadata().recorded_variance_scale(),
            },
            "git_revision": m.git_revision,
            "windows_predicted": self.windows_predicted,
            "batches": self.batches,
            "errors": self.errors,
        })
    }

    /// The loaded network.
    pub fn predictor(&self) -> &IcdNetPredictor {
        &self.predictor
    }

    /// The window ending at `t` if one can be cut and fed to the network.
    fn window(&self, t: f64) -> Option<Vec<f32>> {
        let w = window_ending_at(
            self.seq,
            t,
            self.predictor.window_s(),
            self.predictor.samples(),
        )?;
        // A non-finite sample would fail the whole batch: that window alone is unavailable
        // (the runner likewise skips corrupt IMU samples).
        w.imu.iter().all(|v| v.is_finite()).then_some(w.imu)
    }

    /// Predicts `t` and the windows the runner will ask for next, in one forward pass, and
    /// caches the results (`None` where no window can be cut or the prediction failed).
    ///
    /// The lookahead replays the runner's rule over the frame times after `t`: a frame is
    /// queried when at least one period (minus the runner's 1 µs slack) has passed since the
    /// last *available* measurement, so after an unavailable window (the first second of a
    /// sequence, a gap) every following frame is queried until one is available.
    fn fill_from(&mut self, t: f64) {
        let period = 1.0 / self.rate_hz - 1e-6;
        let mut keys = Vec::new();
        let mut windows = Vec::new();
        let mut last = f64::NEG_INFINITY;
        let from = self.candidates.partition_point(|c| *c <= t);
        let next = self.candidates[from..]
            .iter()
            .copied()
            .take_while(|c| *c <= self.active.1);
        for c in std::iter::once(t).chain(next) {
            if windows.len() >= self.chunk.max(1) {
                break;
            }
            if c - last < period {
                continue;
            }
            let key = c.to_bits();
            if let Some(cached) = self.cache.get(&key) {
                if cached.is_some() {
                    last = c;
                }
                continue;
            }
            match self.window(c) {
                Some(w) => {
                    keys.push(key);
                    windows.push(w);
                    last = c;
                }
                None => {
                    self.cache.insert(key, None);
                }
            }
        }
        if windows.is_empty() {
            return;
        }
        let refs: Vec<&[f32]> = windows.iter().map(Vec::as_slice).collect();
        self.batches += 1;
        self.windows_predicted += refs.len();
        match self.predictor.predict(&refs) {
            Ok(preds) => {
                for (k, p) in keys.into_iter().zip(preds) {
                    self.cache.insert(k, Some(p));
                }
            }
            Err(e) => {
                self.record_error(e);
                for k in keys {
                    self.cache.insert(k, None);
                }
            }
        }
    }
}

impl NetworkVelocitySource<'_> {
    fn is_body(&self) -> bool {
        self.predictor.formulation() == Formulation::Body
    }

    fn to_measurement(&self, t_end: f64, p: &Prediction) -> DisplacementMeasurement {
        let variance = match self.variance {
            NnVariance::Calibrated => p.variance_m2,
            NnVariance::Raw => p.raw_variance_m2,
            NnVariance::Fitted => {
                let s = self.predictor.metadata().recorded_variance_scale();
                std::array::from_fn(|k| p.raw_variance_m2[k] * s[k])
            }
        };
        DisplacementMeasurement {
            t_end,
            window_s: self.predictor.window_s(),
            displacement_m: Vector3::from(p.displacement_m),
            variance_m2: Vector3::from(variance),
            frame: self.frame(),
        }
    }

    fn record_error(&mut self, e: impl std::fmt::Display) {
        if self.errors.len() < 10 {
            self.errors.push(e.to_string());
        }
    }
}

impl VelocityMeasurementSource for NetworkVelocitySource<'_> {
    /// A `paper` export's measurement (batched, cached). A `body` export needs the attitude
    /// at `t_end` ([`measurement_at_attitude`](Self::measurement_at_attitude)): `None` here.
    fn measurement(&mut self, t_end: f64) -> Option<DisplacementMeasurement> {
        if self.is_body() || !(t_end >= self.active.0 && t_end <= self.active.1) {
            return None;
        }
        if !self.cache.contains_key(&t_end.to_bits()) {
            self.fill_from(t_end);
        }
        let p = (*self.cache.get(&t_end.to_bits())?)?;
        Some(self.to_measurement(t_end, &p))
    }

    fn measurement_at_attitude(
        &mut self,
        t_end: f64,
        q_slam_body: &UnitQuaternion<f64>,
    ) -> Option<DisplacementMeasurement> {
        if !self.is_body() {
            return self.measurement(t_end);
        }
        if !(t_end >= self.active.0 && t_end <= self.active.1) {
            return None;
        }
        let w = self.window(t_end)?;
        let q = q_slam_body.quaternion();
        let xyzw = [q.i, q.j, q.k, q.w];
        self.batches += 1;
        self.windows_predicted += 1;
        match self.predictor.predict_body_one(&w, xyzw) {
            Ok(p) => Some(self.to_measurement(t_end, &p)),
            Err(e) => {
                self.record_error(e);
                None
            }
        }
    }

    fn set_active_interval(&mut self, active: (f64, f64)) {
        self.active = active;
    }

    /// `body` exports predict in the body frame at the window's end, `paper` ones in the
    /// training data's (ground-truth) world.
    fn frame(&self) -> MeasurementFrame {
        if self.is_body() {
            MeasurementFrame::Body
        } else {
            MeasurementFrame::World
        }
    }
}
