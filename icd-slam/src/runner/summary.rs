//! What a run reports: the summary numbers and the per-frame statistics they come from.
//!
//! Owns [`RunSummary`] (serialised as the run's JSON; field names and order are the file
//! format), [`InitSummary`], the per-frame accumulator `FrameStats` and the median /
//! percentile of the timing numbers (icd-data's shared statistics, 0 for no frames). It must not run the
//! estimator or write files.

use super::config::{ImuNoiseChoice, Mode, RunConfig};
use crate::ape::ApeStats;
use crate::estimator::{FrameReport, NnFactorKind};
use crate::measurement::MeasurementFrame;
use crate::preintegration::ImuNoise;

/// A fault the run met and how it ended.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RunFault {
    /// `"imu_gap"` or `"divergence"`.
    pub kind: &'static str,
    /// When it started \[s after the first IMU sample\].
    pub t_s: f64,
    pub detail: String,
    /// Seconds from the fault (the gap's end for a gap) to the re-initialization that ended
    /// it; `None` when the run ended first.
    pub recovered_after_s: Option<f64>,
}

/// Numbers of one run (written as JSON next to the trajectory).
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunSummary {
    pub sequence: String,
    pub simulated: bool,
    pub mode: Mode,
    pub frames: usize,
    pub keyframes: usize,
    pub failures: usize,
    pub failure_messages: Vec<String>,
    /// Frame times (IMU clock) \[s\] at which a re-initialization after a failure was accepted.
    pub reinitialized_at_s: Vec<f64>,
    pub mean_features_per_frame: f64,
    pub mean_landmarks_optimized: f64,
    pub optimize_ms_median: f64,
    /// 90th percentile of the per-frame optimisation time.
    pub optimize_ms_p90: f64,
    pub optimize_ms_mean: f64,
    pub optimize_ms_max: f64,
    pub solver_iterations_mean: f64,
    /// Fraction of LM iterations whose step was rejected (cost not lowered, or no step).
    pub solver_rejected_fraction: f64,
    /// Schur complements + Cholesky factorisations per frame (LM: one per iteration; dogleg:
    /// one per linearisation).
    pub solver_factorizations_mean: f64,
    pub ms_per_iteration_median: f64,
    pub marginalize_ms_median: f64,
    pub wall_s: f64,
    pub duration_s: f64,
    pub realtime_factor: f64,
    pub nn_measurements: usize,
    /// NN measurements the estimator's innovation gate dropped (`NnFactorConfig::gate_chi2`).
    pub nn_gated: usize,
    /// NN measurements dropped because the IMU did not cover their window (displacement
    /// factor).
    pub nn_no_imu: usize,
    /// NN measurements lost with a non-keyframe (MARGIN_SECOND_NEW drops its measurements).
    pub nn_dropped_second_new: usize,
    /// NN measurements of dropped non-keyframes re-attached to the next frame.
    pub nn_reattached: usize,
    /// The IMU noise the estimator used (VINS per-sample figures) and where it came from.
    pub imu_noise: ImuNoise,
    pub imu_noise_source: ImuNoiseChoice,
    /// Mean χ² per degree of freedom of the IMU factors at marginalization
    /// (`estimator::ImuChi2`; ≈ 1 when the noise model matches the sensor), and their number.
    pub imu_chi2_per_dof: Option<f64>,
    /// The same per block `[p, θ, v, b_a, b_g]` under each block's marginal covariance.
    pub imu_chi2_per_dof_blocks: Option<[f64; 5]>,
    pub imu_chi2_factors: usize,
    /// The NN factor and the frame of the measurements (`None` in baseline mode).
    pub nn_factor: Option<NnFactorKind>,
    pub nn_frame: Option<MeasurementFrame>,
    /// Every use of ground truth while the estimator ran (empty: none). The APE self-check
    /// below reads ground truth after the run, for evaluation only, and is not listed.
    pub groundtruth_at_run_time: Vec<String>,
    /// The `t_end` interval (IMU clock \[s\]) in which NN / oracle measurements were queried;
    /// `None` in baseline mode.
    pub nn_active_s: Option<(f64, f64)>,
    /// IMU samples skipped because they could not be integrated (non-finite, out of order).
    pub imu_samples_rejected: usize,
    /// IMU gaps and divergences met, with their recovery.
    pub faults: Vec<RunFault>,
    /// Frames skipped because no IMU covers them (inside a gap).
    pub frames_without_imu: usize,
    /// Frames whose estimate was not written: after a fault, until the re-initialization.
    pub frames_withheld: usize,
    /// IMU samples dropped as saturated (an axis at the full scale) and integrated across.
    pub imu_samples_saturated: usize,
    pub blackout: Option<(f64, f64)>,
    /// What the initializer did (`None` with `init_from_groundtruth`).
    pub init: Option<InitSummary>,
    /// Quick APE self-check (SE(3)-aligned, GT interpolated); `experiments ape` is authoritative.
    pub ape: Option<ApeStats>,
    /// NN position track (`anchoring`): samples anchored to SLAM (bootstrap and re-anchors
    /// after gaps) and to the track itself.
    pub nn_track_slam_anchored: usize,
    pub nn_track_nn_anchored: usize,
    /// Quick SE(3)-aligned APE of the NN position track against ground truth.
    pub nn_track_ape: Option<ApeStats>,
    pub config: RunConfig,
}

/// The initializer's outcome (the state the window starts from and how it was found).
#[derive(Debug, Clone, serde::Serialize)]
pub struct InitSummary {
    /// Time of the frame the window starts at (IMU clock) \[s\].
    pub t_s: f64,
    /// Closed-form attempts until one was accepted (one per frame once the buffer is full).
    pub attempts: usize,
    pub features: usize,
    pub observations: usize,
    pub observations_rejected: usize,
    pub linear_gravity_norm_m_s2: f64,
    /// Velocity (world frame of the estimate) and biases of the initial state.
    pub velocity_m_s: [f64; 3],
    pub gyro_bias_rad_s: [f64; 3],
    pub accel_bias_m_s2: [f64; 3],
    /// RMS reprojection error after the bundle adjustment [px at the camera's fx]; NaN when
    /// refinement is off.
    pub reprojection_rms_px: f64,
}

/// Per-frame numbers of a run, summed or collected as the frames are processed.
#[derive(Debug, Default)]
pub(super) struct FrameStats {
    pub(super) opt_ms: Vec<f64>,
    pub(super) marg_ms: Vec<f64>,
    pub(super) per_iter: Vec<f64>,
    pub(super) keyframes: usize,
    pub(super) feat_sum: usize,
    pub(super) lm_sum: usize,
    pub(super) iters: usize,
    pub(super) rejected: usize,
    pub(super) factorizations: usize,
    /// The first 20 failures, with their frame time.
    pub(super) failure_messages: Vec<String>,
}

impl FrameStats {
    /// Adds the report of the frame at `t`.
    pub(super) fn record(&mut self, rep: &FrameReport, t: f64) {
        self.keyframes += rep.keyframe as usize;
        self.feat_sum += rep.features_in_frame;
        self.lm_sum += rep.landmarks_optimized;
        self.opt_ms.push(rep.optimize_s * 1e3);
        self.marg_ms.push(rep.marginalize_s * 1e3);
        if let Some(s) = rep.solve {
            self.iters += s.iterations;
            self.rejected += s.iterations - s.accepted;
            self.factorizations += s.factorizations;
            if s.iterations > 0 {
                self.per_iter
                    .push(rep.optimize_s * 1e3 / s.iterations as f64);
            }
        }
        if let Some(msg) = &rep.failure
            && self.failure_messages.len() < 20
        {
            self.failure_messages.push(format!("t={t:.3}: {msg}"));
        }
    }
}

/// The median of `v` ([`icd_data::stats::median`]); 0 for an empty slice (a run without
/// frames reports zero time).
pub(super) fn median(v: &mut [f64]) -> f64 {
    icd_data::stats::median(v).unwrap_or(0.0)
}

/// The `q`-percentile of `v` ([`icd_data::stats::percentile`]: rank `round((n − 1) q)`); 0 for
/// an empty slice. Only timing numbers use it, which differ from run to run anyway.
pub(super) fn percentile(v: &mut [f64], q: f64) -> f64 {
    icd_data::stats::percentile(v, q).unwrap_or(0.0)
}
