//! Runs the estimator over one loaded sequence and collects the newest-frame trajectory and a
//! summary.
//!
//! Owns the time alignment of IMU and camera (Kalibr `timeshift_cam_imu`: `t_imu = t_cam +
//! shift`), the IMU sample interpolated at each frame time, blackouts (all features of frames
//! in `[start, end)` seconds after the first IMU sample are dropped), initialization from ground
//! truth, the R_W→SLAM Procrustes alignment from rotation pairs of the first frames (world-frame
//! NN measurements only; body-frame ones need no ground truth), the IMU history handed to the
//! estimator at its start (the displacement factor's first windows reach back 1 s), the NN /
//! oracle measurement schedule (10 Hz, the network rate of the paper, only inside the active
//! interval: the first `nn_active_fraction` of the IMU span), the re-initialization after an
//! estimator failure (the visual-inertial initializer re-run on the following frames, its state
//! moved into the estimate's position and yaw) and the summary numbers, including every use of
//! ground truth while the estimator runs (`RunSummary::groundtruth_at_run_time`).
//! It must not parse command lines or write files (that is `main.rs`).

use crate::SlamError;
use crate::anchoring::{Anchor, NnPositionTrack};
use crate::ape::{ApeStats, ape};
use crate::estimator::{
    ACC_BIAS_BOUND_M_S2, Estimator, EstimatorConfig, GYR_BIAS_BOUND_RAD_S, IMU_HISTORY_S,
    NnFactorConfig, NnFactorKind,
};
use crate::factors::nn_velocity::{
    MeasurementFrame, VelocityMeasurementSource, procrustes_rotation,
};
use crate::factors::projection::Extrinsics;
use crate::initialization::{
    InitOptions, InitResult, RefineOptions, closed_form_init_with, refine_bundle_adjustment,
};
use crate::preintegration::{ImuNoise, Preintegration};
use crate::state::FrameState;
use icd_data::{CameraFrame, ImuSample, PoseSample, Sequence, interpolate_pose};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use std::time::Instant;

/// Which residuals the estimator uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// VINS-style visual-inertial baseline (no network).
    Baseline,
    /// With ICD-Net velocity and smoothness factors from the network.
    Icd,
    /// With the same factors fed by ground-truth velocity plus Gaussian noise.
    Oracle,
}

/// Settings of one run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunConfig {
    pub mode: Mode,
    /// Blackout `[start, end)` in seconds after the first IMU sample.
    pub blackout: Option<(f64, f64)>,
    /// Start from the ground-truth pose and velocity at the first frame (biases zero).
    pub init_from_groundtruth: bool,
    pub estimator: EstimatorConfig,
    /// Rate of NN measurements [Hz] (the paper runs the network at 10 Hz).
    pub nn_rate_hz: f64,
    /// Frames after initialization whose rotation pairs feed the Procrustes alignment.
    pub procrustes_frames: usize,
    /// Length of the frame buffer of the closed-form initializer [s].
    pub init_window_s: f64,
    /// Gyroscope-bias estimation, outlier rejection and acceptance gates of the initializer.
    /// `outlier_angle_rad: None` here means: `outlier_threshold_px` at the camera's fx.
    pub init: InitOptions,
    /// Outlier threshold of the initializer [px] (turned into an angle with the camera's fx).
    pub init_outlier_px: f64,
    /// Refine the closed form by the visual-inertial bundle adjustment over its buffer.
    pub init_refine: bool,
    /// Multiplies the IMU noise taken from the calibration (1 = as given).
    pub imu_noise_scale: f64,
    /// VINS's pixel thresholds (σ 1.5 px, outlier 3 px, parallax 10 px) measured at this
    /// camera's focal length instead of VINS's hard-coded 460 px (`None` = VINS as coded).
    /// Default: the camera's fx. Measured on simulated indoor_forward_3 (Davis, fx = 173 px,
    /// 0.5 px noise, GT init): as coded, the 1.1-px outlier threshold rejects most tracks
    /// (61 landmarks optimised on average, mean APE 0.364 m); at fx, 146 landmarks, 0.189 m.
    pub focal_for_thresholds: Option<FocalChoice>,
    /// NN / oracle factors are queried only for frames in the first `fraction` of the IMU span
    /// `[t_start, t_start + fraction·(t_end − t_start)]`; after it the estimator runs as the
    /// baseline. The paper activates the network factors over the first two thirds of each test
    /// sequence (its test chunks): `icd-slam --mode icd` defaults to 0.6667. In `(0, 1]`;
    /// default 1 (the whole sequence).
    pub nn_active_fraction: f64,
    /// The paper's NN position track (icd / oracle modes). Default: `Record`.
    pub nn_anchoring: NnAnchoring,
}

/// What happens with the paper's NN position track (`anchoring`). Either way the estimator
/// uses the NN velocity factor only; the track does not enter the optimisation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NnAnchoring {
    /// No track.
    Off,
    /// Build the track with the paper's bootstrap anchoring (SLAM 1 s earlier for the first 10
    /// samples, then the track 1 s earlier) and return it in `RunOutput::nn_trajectory`.
    Record,
}

/// Initializer buffer length [s]. Measured on the default simulation of indoor_forward_3
/// (0.5-px pixel noise, ideal IMU): with 1 s the closed form's algebraic error collapses the
/// scale (tilt error 0.32 rad, velocity error 7.5 m/s); 1.5–3 s give 0.008–0.034 rad.
pub const INIT_WINDOW_S: f64 = 2.0;
/// Largest accepted RMS reprojection error of the initial bundle adjustment [px]; a worse
/// buffer is rejected and the next frame tried. Measured 1.3–1.5 px on the default simulation
/// of indoor_forward_3/6/9 (0.5-px noise plus 1 % outliers of 3–20 px under the Huber loss).
pub const INIT_MAX_REPROJECTION_RMS_PX: f64 = 3.0;

/// Which focal length turns VINS's pixel thresholds into normalised-plane thresholds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FocalChoice {
    /// The calibrated `fx` of the camera.
    Camera,
}

/// A configuration whose results do not depend on machine speed: the solver's time cap is
/// lifted so only the iteration cap applies (tests and controlled experiments).
pub fn deterministic(mut cfg: RunConfig) -> RunConfig {
    cfg.estimator.solver.max_time_s = f64::INFINITY;
    cfg
}

impl RunConfig {
    pub fn new(mode: Mode) -> Self {
        let mut estimator = EstimatorConfig::default();
        if mode != Mode::Baseline {
            estimator.nn = Some(NnFactorConfig::default());
        }
        Self {
            mode,
            blackout: None,
            init_from_groundtruth: true,
            estimator,
            nn_rate_hz: 10.0,
            procrustes_frames: 10,
            init_window_s: INIT_WINDOW_S,
            init: InitOptions::default(),
            init_outlier_px: 3.0,
            init_refine: true,
            imu_noise_scale: 1.0,
            focal_for_thresholds: Some(FocalChoice::Camera),
            nn_active_fraction: 1.0,
            nn_anchoring: NnAnchoring::Record,
        }
    }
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
    /// Frame times (IMU clock) [s] at which a re-initialization after a failure was accepted.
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
    /// The NN factor and the frame of the measurements (`None` in baseline mode).
    pub nn_factor: Option<NnFactorKind>,
    pub nn_frame: Option<MeasurementFrame>,
    /// Every use of ground truth while the estimator ran (empty: none). The APE self-check
    /// below reads ground truth after the run, for evaluation only, and is not listed.
    pub groundtruth_at_run_time: Vec<String>,
    /// The `t_end` interval (IMU clock [s]) in which NN / oracle measurements were queried;
    /// `None` in baseline mode.
    pub nn_active_s: Option<(f64, f64)>,
    /// IMU samples skipped because they could not be integrated (non-finite, out of order).
    pub imu_samples_rejected: usize,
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
    /// Time of the frame the window starts at (IMU clock) [s].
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

/// The trajectory and summary of a run.
pub struct RunOutput {
    /// Newest-frame estimate after each optimisation (IMU clock).
    pub trajectory: Vec<PoseSample>,
    /// The paper's NN positions (`anchoring`) in the SLAM world, one per NN measurement, with
    /// the estimate's orientation at that frame (the network predicts no rotation). Empty in
    /// baseline mode or with `NnAnchoring::Off`.
    pub nn_trajectory: Vec<PoseSample>,
    pub summary: RunSummary,
}

/// Walks the IMU log frame interval by frame interval: each interval is the samples strictly
/// inside it plus one at its end time (the exact sample or one interpolated linearly).
struct ImuCursor<'a> {
    imu: &'a [ImuSample],
    next: usize,
}

impl<'a> ImuCursor<'a> {
    /// The sample at `t` and a cursor positioned after it.
    fn start(imu: &'a [ImuSample], t: f64) -> Option<(Self, ImuSample)> {
        let hi = imu.partition_point(|s| s.t_s <= t + 1e-9);
        if hi == 0 || hi >= imu.len() {
            return None;
        }
        let a = &imu[hi - 1];
        let at = if (a.t_s - t).abs() <= 1e-9 {
            *a
        } else {
            interpolate_imu(a, &imu[hi], t)
        };
        Some((Self { imu, next: hi }, at))
    }

    /// Samples in (previous end, `t`) followed by the sample at `t`; `None` past the log's end.
    fn advance(&mut self, t: f64) -> Option<Vec<ImuSample>> {
        let mut out = Vec::new();
        while self.next < self.imu.len() && self.imu[self.next].t_s < t - 1e-9 {
            out.push(self.imu[self.next]);
            self.next += 1;
        }
        if self.next >= self.imu.len() {
            return None;
        }
        let n = &self.imu[self.next];
        if (n.t_s - t).abs() <= 1e-9 {
            out.push(*n);
            self.next += 1;
        } else {
            out.push(interpolate_imu(&self.imu[self.next - 1], n, t));
        }
        Some(out)
    }
}

/// The closed-form visual-inertial initializer over a sliding frame buffer
/// (`RunConfig::init_window_s`), fed frame by frame and retried at every frame until one
/// attempt is accepted (VINS `initialStructure` / `visualInitialAlign` at the start of a run).
struct InitBuffer {
    frames: Vec<CameraFrame>,
    /// `pre[k]` integrates from `frames[k]` to `frames[k + 1]` at zero biases.
    pre: Vec<Preintegration>,
    /// The IMU sample at the newest frame's time.
    last: ImuSample,
    /// Closed-form attempts so far.
    attempts: usize,
    /// Why the last attempt was rejected.
    error: String,
    noise: ImuNoise,
    opts: InitOptions,
    refine: Option<RefineOptions>,
    window_s: f64,
    ext: Extrinsics,
    fx: f64,
}

/// An accepted initialization: the closed form, the (refined) states over the buffer and the
/// RMS reprojection error on the normalised plane (NaN without refinement).
struct AcceptedInit {
    result: InitResult,
    states: Vec<FrameState>,
    rms: f64,
}

impl InitBuffer {
    fn new(
        first: CameraFrame,
        imu_at_first: ImuSample,
        cfg: &RunConfig,
        ecfg: &EstimatorConfig,
        ext: &Extrinsics,
        fx: f64,
    ) -> Self {
        let mut opts = cfg.init;
        if opts.outlier_angle_rad.is_none() && fx > 0.0 && cfg.init_outlier_px > 0.0 {
            opts.outlier_angle_rad = Some(cfg.init_outlier_px / fx);
        }
        Self {
            frames: vec![first],
            pre: Vec::new(),
            last: imu_at_first,
            attempts: 0,
            error: String::from("not enough frames yet"),
            noise: ecfg.noise,
            opts,
            refine: cfg.init_refine.then(|| RefineOptions {
                projection_sigma: ecfg.projection_sigma,
                huber: ecfg.huber,
                ..RefineOptions::default()
            }),
            window_s: cfg.init_window_s,
            ext: *ext,
            fx,
        }
    }

    /// Time of the newest buffered frame.
    fn newest_t(&self) -> f64 {
        self.frames.last().map_or(f64::NEG_INFINITY, |f| f.t_s)
    }

    /// Adds frame `f` with the IMU samples since the previous frame (the last one at `f.t_s`)
    /// and attempts the initialization once the buffer spans 80 % of the window.
    fn push(
        &mut self,
        f: CameraFrame,
        samples: &[ImuSample],
    ) -> Result<Option<AcceptedInit>, SlamError> {
        let zero = nalgebra::Vector3::zeros();
        let mut p = Preintegration::new(
            self.last.acc_m_s2,
            self.last.gyro_rad_s,
            zero,
            zero,
            self.noise,
        );
        let mut prev_t = self.last.t_s;
        for smp in samples {
            p.push(smp.t_s - prev_t, smp.acc_m_s2, smp.gyro_rad_s)?;
            prev_t = smp.t_s;
        }
        self.last = *samples
            .last()
            .ok_or_else(|| SlamError::Input("frame interval without IMU samples".into()))?;
        self.frames.push(f);
        self.pre.push(p);
        while self.frames.len() > 2 && self.newest_t() - self.frames[1].t_s >= self.window_s {
            self.frames.remove(0);
            self.pre.remove(0);
        }
        if self.frames.len() < 4 || self.newest_t() - self.frames[0].t_s < 0.8 * self.window_s {
            return Ok(None);
        }
        self.attempts += 1;
        match self.attempt() {
            Ok(a) => Ok(Some(a)),
            Err(e) => {
                self.error = e.to_string();
                Ok(None)
            }
        }
    }

    fn attempt(&self) -> Result<AcceptedInit, SlamError> {
        let r = closed_form_init_with(&self.frames, &self.pre, &self.ext, &self.opts)?;
        let Some(ropts) = &self.refine else {
            let states = r.states.clone();
            return Ok(AcceptedInit {
                result: r,
                states,
                rms: f64::NAN,
            });
        };
        let refined = refine_bundle_adjustment(&r, &self.pre, &self.ext, ropts)?;
        let rms_px = refined.reprojection_rms * self.fx;
        let bad_bias = refined
            .states
            .iter()
            .any(|f| f.ba.norm() > ACC_BIAS_BOUND_M_S2 || f.bg.norm() > GYR_BIAS_BOUND_RAD_S);
        if !(rms_px <= INIT_MAX_REPROJECTION_RMS_PX) || bad_bias {
            return Err(SlamError::Input(format!(
                "initial bundle adjustment rejected: RMS {rms_px:.2} px, biases out of range: {bad_bias}"
            )));
        }
        Ok(AcceptedInit {
            result: r,
            states: refined.states,
            rms: refined.reprojection_rms,
        })
    }
}

/// An initializer state moved into the estimate's world: position and yaw (the gauge the
/// initializer cannot know) from `estimate`, roll, pitch, velocity and biases from `init`.
/// The yaw is the one of the rotation about z closest to `R_estimate·R_initᵀ`, which stays
/// well conditioned when the body x axis is near vertical (Euler yaw would amplify the tilt
/// difference there).
fn align_to_estimate(init: &FrameState, estimate: &FrameState) -> FrameState {
    let m = (estimate.q * init.q.inverse()).to_rotation_matrix();
    let m = m.matrix();
    let yaw = (m[(1, 0)] - m[(0, 1)]).atan2(m[(0, 0)] + m[(1, 1)]);
    let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
    FrameState {
        t: estimate.t,
        p: estimate.p,
        q: r * init.q,
        v: r * init.v,
        ba: init.ba,
        bg: init.bg,
    }
}

/// Linear interpolation of an IMU sample at `t` between `a` and `b`.
fn interpolate_imu(a: &ImuSample, b: &ImuSample, t: f64) -> ImuSample {
    let s = (t - a.t_s) / (b.t_s - a.t_s);
    ImuSample {
        t_s: t,
        gyro_rad_s: a.gyro_rad_s.lerp(&b.gyro_rad_s, s),
        acc_m_s2: a.acc_m_s2.lerp(&b.acc_m_s2, s),
    }
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The `q`-quantile (nearest rank) of `v`; 0 for an empty slice.
fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

/// Ground-truth state at `t`: interpolated pose, velocity by central differences (±5 ms).
fn groundtruth_state(gt: &[PoseSample], t: f64) -> Option<FrameState> {
    let p = interpolate_pose(gt, t)?;
    let h = 0.005;
    let (a, b) = (interpolate_pose(gt, t - h)?, interpolate_pose(gt, t + h)?);
    let v = (b.position_m - a.position_m) / (2.0 * h);
    Some(FrameState {
        t,
        p: p.position_m,
        q: p.orientation,
        v,
        ..FrameState::identity(t)
    })
}

/// Frame times on the IMU clock (`t_imu = t_cam + timeshift_cam_imu`), computed exactly as the
/// runner computes them, so a source can precompute measurements for the times it will be
/// asked about (bitwise-equal keys). Empty without frames.
pub fn frame_times_imu(seq: &Sequence) -> Vec<f64> {
    let shift = seq.camera.as_ref().map_or(0.0, |c| c.timeshift_cam_imu_s);
    seq.frames
        .as_ref()
        .map_or_else(Vec::new, |f| f.iter().map(|f| f.t_s + shift).collect())
}

/// Runs the estimator over `seq`. `source` provides NN (or oracle) measurements for the
/// icd/oracle modes.
pub fn run_sequence(
    seq: &Sequence,
    cfg: &RunConfig,
    mut source: Option<&mut dyn VelocityMeasurementSource>,
) -> Result<RunOutput, SlamError> {
    let wall = Instant::now();
    let frames = seq.frames.as_ref().ok_or_else(|| {
        SlamError::Input(format!(
            "sequence {} has no camera frames (features.txt)",
            seq.name
        ))
    })?;
    let camera = seq.camera.as_ref().ok_or_else(|| {
        SlamError::Input(format!("sequence {} has no camera calibration", seq.name))
    })?;
    if seq.imu.len() < 2 {
        return Err(SlamError::Input(format!(
            "sequence {} has fewer than 2 IMU samples",
            seq.name
        )));
    }
    if cfg.mode != Mode::Baseline && source.is_none() {
        return Err(SlamError::Input(format!(
            "mode {:?} needs a velocity measurement source",
            cfg.mode
        )));
    }
    if !(cfg.nn_active_fraction > 0.0 && cfg.nn_active_fraction <= 1.0) {
        return Err(SlamError::Input(format!(
            "nn_active_fraction = {} must be in (0, 1]",
            cfg.nn_active_fraction
        )));
    }
    let mut ecfg = cfg.estimator.clone();
    if let Some(d) = &seq.imu_noise {
        ecfg.noise = ImuNoise::from_densities(d);
    }
    let k = cfg.imu_noise_scale;
    ecfg.noise = ImuNoise {
        acc_n: ecfg.noise.acc_n * k,
        gyr_n: ecfg.noise.gyr_n * k,
        acc_w: ecfg.noise.acc_w * k,
        gyr_w: ecfg.noise.gyr_w * k,
    };
    if cfg.mode == Mode::Baseline {
        ecfg.nn = None;
    }
    if cfg.focal_for_thresholds == Some(FocalChoice::Camera) && camera.fx > 0.0 {
        ecfg.projection_sigma = 1.5 / camera.fx;
        ecfg.outlier_threshold = 3.0 / camera.fx;
        ecfg.min_parallax = 10.0 / camera.fx;
    }
    let shift = camera.timeshift_cam_imu_s;
    // Corrupt IMU samples (non-finite, not after their predecessor) are dropped up front and
    // counted; the intervals are integrated from the neighbouring samples.
    let mut imu_rejected = 0usize;
    let mut clean: Vec<ImuSample> = Vec::with_capacity(seq.imu.len());
    for s in &seq.imu {
        let finite = s.t_s.is_finite()
            && s.acc_m_s2
                .iter()
                .chain(s.gyro_rad_s.iter())
                .all(|x| x.is_finite());
        if finite && clean.last().is_none_or(|l| s.t_s > l.t_s + 1e-9) {
            clean.push(*s);
        } else {
            imu_rejected += 1;
        }
    }
    if clean.len() < 2 {
        return Err(SlamError::Input(format!(
            "sequence {} has fewer than 2 valid IMU samples",
            seq.name
        )));
    }
    let imu = &clean;
    let t_start = imu[0].t_s;
    let t_end = imu[imu.len() - 1].t_s;
    let nn_active = (
        t_start,
        t_start + cfg.nn_active_fraction * (t_end - t_start),
    );
    if cfg.mode == Mode::Baseline {
        source = None;
    }
    if let Some(src) = source.as_mut() {
        src.set_active_interval(nn_active);
    }
    let nn_frame = source.as_ref().map(|s| s.frame());
    let nn_factor = source.as_ref().and(ecfg.nn.map(|n| n.factor));
    if nn_factor == Some(NnFactorKind::PaperVelocity) && nn_frame == Some(MeasurementFrame::Body) {
        return Err(SlamError::Input(
            "the paper's velocity factor takes world-frame displacements; body-frame \
             measurements need the displacement factor"
                .into(),
        ));
    }
    if nn_frame == Some(MeasurementFrame::World) && seq.groundtruth.is_empty() {
        return Err(SlamError::Input(format!(
            "world-frame NN measurements need ground-truth rotations for the Procrustes \
             alignment R_W→SLAM, and {} has none; use body-frame measurements",
            seq.name
        )));
    }
    let mut groundtruth_at_run_time = Vec::new();
    if cfg.init_from_groundtruth {
        groundtruth_at_run_time.push("initial state (--init-from-groundtruth)".to_string());
    }
    if nn_frame == Some(MeasurementFrame::World) {
        groundtruth_at_run_time
            .push("R_W→SLAM: Procrustes on ground-truth rotations (world-frame NN)".to_string());
    }
    if let Some(u) = source.as_ref().and_then(|s| s.groundtruth_use()) {
        groundtruth_at_run_time.push(u);
    }
    // Roll, pitch and velocity come from the initializer: let the window correct them. The
    // same prior starts the window at every re-initialization.
    let vi_prior = ecfg.rough_prior_sigma();
    if !cfg.init_from_groundtruth {
        (ecfg.initial_prior_sigma, ecfg.initial_tilt_sigma) = vi_prior;
    }
    let ext = Extrinsics::from_isometry(&camera.imu_from_cam());
    let mut est = Estimator::new(ecfg, ext);

    // Initialization: the first frame inside the IMU (and, for ground-truth init, GT) span.
    let mut frame_idx = 0usize;
    while frame_idx < frames.len() {
        let t = frames[frame_idx].t_s + shift;
        let gt_ok = !cfg.init_from_groundtruth || groundtruth_state(&seq.groundtruth, t).is_some();
        if t > t_start && t < t_end && gt_ok {
            break;
        }
        frame_idx += 1;
    }
    if frame_idx >= frames.len() {
        return Err(SlamError::Input(format!(
            "no camera frame of {} lies inside the IMU and ground-truth span",
            seq.name
        )));
    }
    let blackout = |t: f64| {
        cfg.blackout
            .is_some_and(|(a, b)| t - t_start >= a && t - t_start < b)
    };
    let shifted = |k: usize| {
        let mut f = frames[k].clone();
        f.t_s += shift;
        if blackout(f.t_s) {
            f.features.clear();
        }
        f
    };
    let t_first = frames[frame_idx].t_s + shift;
    let (mut cursor, s_first) = ImuCursor::start(imu, t_first)
        .ok_or_else(|| SlamError::Input("first frame outside the IMU span".into()))?;
    let mut init_summary = None;
    let (init, s_init) = if cfg.init_from_groundtruth {
        (
            groundtruth_state(&seq.groundtruth, t_first).expect("checked above"),
            s_first,
        )
    } else {
        // Closed-form VI initialization over a sliding ~1-s buffer of frames, retried at every
        // frame until it succeeds.
        let mut vi = InitBuffer::new(
            shifted(frame_idx),
            s_first,
            cfg,
            &est.config,
            &ext,
            camera.fx,
        );
        let mut found = None;
        while found.is_none() {
            frame_idx += 1;
            if frame_idx >= frames.len() {
                return Err(SlamError::Input(format!(
                    "initialization never succeeded on {}: {}",
                    seq.name, vi.error
                )));
            }
            let f = shifted(frame_idx);
            if f.t_s <= vi.newest_t() + 1e-6 {
                continue;
            }
            let Some(samples) = cursor.advance(f.t_s) else {
                return Err(SlamError::Input(format!(
                    "initialization never succeeded on {} before the IMU ended: {}",
                    seq.name, vi.error
                )));
            };
            if let Some(acc) = vi.push(f, &samples)? {
                let (r, states, rms) = (&acc.result, &acc.states, acc.rms);
                let last = states.last().expect("≥ 4 states");
                init_summary = Some(InitSummary {
                    t_s: last.t,
                    attempts: vi.attempts,
                    features: r.features_used,
                    observations: r.observations_used,
                    observations_rejected: r.observations_rejected,
                    linear_gravity_norm_m_s2: r.linear_gravity_norm,
                    velocity_m_s: last.v.into(),
                    gyro_bias_rad_s: last.bg.into(),
                    accel_bias_m_s2: last.ba.into(),
                    reprojection_rms_px: rms * camera.fx,
                });
                if std::env::var_os("ICD_SLAM_TRACE").is_some() {
                    let err = |st: &FrameState| {
                        groundtruth_state(&seq.groundtruth, st.t).map(|g| {
                            let up_err = (st.q.inverse() * nalgebra::Vector3::z())
                                .angle(&(g.q.inverse() * nalgebra::Vector3::z()));
                            let v_err = (st.q.inverse() * st.v - g.q.inverse() * g.v).norm();
                            (up_err, v_err)
                        })
                    };
                    let st = r.states.last().unwrap();
                    if let (Some((a, b)), Some((c, d))) = (err(st), err(states.last().unwrap())) {
                        eprintln!(
                            "init at {:.2}: |g|lin={:.3} tilt err {:.4} rad (σ {:.4}), body-v err {:.3} m/s (σ {:.3}), {} features, {} obs, {} rejected bg {:.4?}; refined: tilt {:.4} v {:.3} rms {:.2} px bg {:.4?} ba {:.3?}",
                            st.t,
                            r.linear_gravity_norm,
                            a,
                            r.tilt_sigma_rad,
                            b,
                            r.velocity_sigma_m_s,
                            r.features_used,
                            r.observations_used,
                            r.observations_rejected,
                            r.gyro_bias.as_slice(),
                            c,
                            d,
                            rms * camera.fx,
                            states.last().unwrap().bg.as_slice(),
                            states.last().unwrap().ba.as_slice()
                        );
                    }
                }
                found = Some(*last);
            }
        }
        (found.expect("loop exits with a state"), vi.last)
    };
    let t0 = init.t;
    // The displacement factor's windows reach a second back: hand the estimator the IMU
    // before its start.
    let lo = imu.partition_point(|s| s.t_s < t0 - IMU_HISTORY_S);
    let hi = imu.partition_point(|s| s.t_s < t0 - 1e-9);
    est.prime_imu_history(&imu[lo..hi]);
    est.initialize(init, &s_init)?;
    let mut trajectory = vec![PoseSample {
        t_s: t0,
        position_m: init.p,
        orientation: init.q,
    }];
    let (mut opt_ms, mut marg_ms, mut per_iter) = (Vec::new(), Vec::new(), Vec::new());
    let (mut keyframes, mut feat_sum, mut lm_sum, mut iters, mut nn_count) =
        (0usize, 0usize, 0usize, 0usize, 0usize);
    let mut failure_messages = Vec::new();
    let mut rejected = 0usize;
    let mut factorizations = 0usize;
    let mut pairs: Vec<(Matrix3<f64>, Matrix3<f64>)> = Vec::new();
    let mut aligned = false;
    let mut last_nn_t = f64::NEG_INFINITY;
    let mut processed = 0usize;
    let mut nn_track = NnPositionTrack::default();
    let mut nn_trajectory: Vec<PoseSample> = Vec::new();
    let mut reinit: Option<InitBuffer> = None;
    let mut reinitialized_at_s = Vec::new();
    // As after the first initialization, NN measurements enter a re-initialized window only
    // once it is `procrustes_frames` old.
    let mut nn_resume_at = 0usize;

    let trace = std::env::var_os("ICD_SLAM_TRACE").is_some();
    let shifted_frame = |frame: &icd_data::CameraFrame, t: f64| {
        let mut f = frame.clone();
        f.t_s = t;
        if blackout(t) {
            f.features.clear();
        }
        f
    };
    for frame in &frames[frame_idx + 1..] {
        let t = frame.t_s + shift;
        if t <= trajectory.last().map_or(t0, |p| p.t_s) + 1e-6 {
            continue;
        }
        if t >= t_end {
            break;
        }
        let Some(samples) = cursor.advance(t) else {
            break;
        };
        for smp in &samples {
            // A corrupt sample (NaN, repeated stamp) is skipped and counted; the interval is
            // integrated from the neighbouring samples.
            if let Err(e) = est.push_imu(smp) {
                imu_rejected += 1;
                if !matches!(e, SlamError::BadImu(_)) {
                    return Err(e);
                }
            }
        }
        let f = shifted_frame(frame, t);
        let nn = match (&mut source, aligned) {
            (Some(src), true)
                if t <= nn_active.1
                    && t - last_nn_t >= 1.0 / cfg.nn_rate_hz - 1e-6
                    && processed >= nn_resume_at =>
            {
                // The attitude the frame will start from: what a body-frame network takes as
                // its gravity reference (no ground truth).
                let m = match est.propagated_newest() {
                    Some(pred) => src.measurement_at_attitude(t, &pred.q),
                    None => src.measurement(t),
                };
                if m.is_some() {
                    last_nn_t = t;
                    nn_count += 1;
                }
                m
            }
            _ => None,
        };
        let nn_for_track = nn.filter(|_| cfg.nn_anchoring == NnAnchoring::Record);
        let rep = est.push_frame(&f, nn)?;
        // Re-initialization after a failure (VINS `clearState` → `initialStructure`): the
        // initializer runs on the frames from the failed one on while the estimator goes on
        // from its reset window; once accepted, its state restarts the window.
        if let Some(vi) = reinit.as_mut() {
            if let Some(acc) = vi.push(f.clone(), &samples)? {
                let newest = *est.newest().expect("initialized");
                let state = align_to_estimate(acc.states.last().expect("≥ 4 states"), &newest);
                est.initialize_with_prior(state, &vi.last, &vi_prior.0, vi_prior.1)?;
                reinitialized_at_s.push(t);
                reinit = None;
                nn_resume_at = processed + 1 + cfg.procrustes_frames;
            }
        } else if rep.failure.is_some() {
            let at_t = *samples.last().expect("advance returns the frame sample");
            reinit = Some(InitBuffer::new(
                f.clone(),
                at_t,
                cfg,
                &est.config,
                &ext,
                camera.fx,
            ));
        }
        processed += 1;
        keyframes += rep.keyframe as usize;
        feat_sum += rep.features_in_frame;
        lm_sum += rep.landmarks_optimized;
        opt_ms.push(rep.optimize_s * 1e3);
        marg_ms.push(rep.marginalize_s * 1e3);
        if let Some(s) = rep.solve {
            iters += s.iterations;
            rejected += s.iterations - s.accepted;
            factorizations += s.factorizations;
            if s.iterations > 0 {
                per_iter.push(rep.optimize_s * 1e3 / s.iterations as f64);
            }
        }
        if let Some(msg) = rep.failure
            && failure_messages.len() < 20
        {
            failure_messages.push(format!("t={t:.3}: {msg}"));
        }
        let newest = *est.newest().expect("initialized");
        if trace && (t - t_start).fract() < 1.0 / 30.0 {
            eprintln!(
                "trace t={:.2} ba={:.3?} bg={:.4?} features={} landmarks={} outliers={} kf={} failures so far={}",
                t - t_start,
                newest.ba.as_slice(),
                newest.bg.as_slice(),
                rep.features_in_frame,
                rep.landmarks_optimized,
                rep.outliers_removed,
                rep.keyframe,
                failure_messages.len()
            );
        }
        trajectory.push(PoseSample {
            t_s: t,
            position_m: newest.p,
            orientation: newest.q,
        });
        if let Some(m) = nn_for_track {
            // Bootstrap anchors come from what SLAM published at `t − Δt` (the real-time
            // trajectory), not from the current window's re-estimate.
            let slam = |u: f64| interpolate_pose(&trajectory, u).map(|p| p.position_m);
            // A body-frame displacement enters the track through the estimate's attitude at the
            // window's end (no ground-truth world to map).
            let (d, r) = match m.frame {
                MeasurementFrame::World => (m.displacement_m, est.r_slam_world),
                MeasurementFrame::Body => (newest.q * m.displacement_m, Matrix3::identity()),
            };
            if let Some(s) = nn_track.push(m.t_end, m.window_s, &d, &r, slam) {
                nn_trajectory.push(PoseSample {
                    t_s: s.t_s,
                    position_m: s.position_m,
                    orientation: newest.q,
                });
            }
        }

        // Procrustes alignment of the NN frame (ground-truth world) to the SLAM world. Body-frame
        // measurements need none; they wait the same number of frames, so that both frames
        // start their factors at the same time.
        if !aligned && nn_frame == Some(MeasurementFrame::Body) {
            aligned = processed >= cfg.procrustes_frames;
        } else if !aligned && source.is_some() {
            if let Some(g) = interpolate_pose(&seq.groundtruth, t) {
                pairs.push((
                    newest.q.to_rotation_matrix().into_inner(),
                    g.orientation.inverse().to_rotation_matrix().into_inner(),
                ));
            }
            if pairs.len() >= cfg.procrustes_frames
                && let Some(r) = procrustes_rotation(&pairs)
            {
                est.r_slam_world = r.into_inner();
                aligned = true;
            }
        }
    }
    let duration_s = trajectory.last().map_or(0.0, |p| p.t_s) - t0;
    let wall_s = wall.elapsed().as_secs_f64();
    let n = processed.max(1) as f64;
    let summary = RunSummary {
        sequence: seq.name.clone(),
        simulated: seq.source.simulated,
        mode: cfg.mode,
        frames: processed,
        keyframes,
        failures: est.failures,
        failure_messages,
        reinitialized_at_s,
        mean_features_per_frame: feat_sum as f64 / n,
        mean_landmarks_optimized: lm_sum as f64 / n,
        optimize_ms_median: median(&mut opt_ms.clone()),
        optimize_ms_p90: percentile(&mut opt_ms.clone(), 0.9),
        optimize_ms_mean: opt_ms.iter().sum::<f64>() / n,
        optimize_ms_max: opt_ms.iter().cloned().fold(0.0, f64::max),
        solver_iterations_mean: iters as f64 / n,
        solver_rejected_fraction: rejected as f64 / iters.max(1) as f64,
        solver_factorizations_mean: factorizations as f64 / n,
        ms_per_iteration_median: median(&mut per_iter),
        marginalize_ms_median: median(&mut marg_ms),
        wall_s,
        duration_s,
        realtime_factor: if wall_s > 0.0 {
            duration_s / wall_s
        } else {
            0.0
        },
        nn_measurements: nn_count,
        nn_gated: est.nn_gated,
        nn_no_imu: est.nn_no_imu,
        nn_dropped_second_new: est.nn_dropped_second_new,
        nn_factor,
        nn_frame,
        groundtruth_at_run_time,
        nn_active_s: (cfg.mode != Mode::Baseline).then_some(nn_active),
        imu_samples_rejected: imu_rejected,
        blackout: cfg.blackout,
        init: init_summary,
        ape: ape(&trajectory, &seq.groundtruth),
        nn_track_slam_anchored: nn_track
            .positions()
            .iter()
            .filter(|s| s.anchor == Anchor::Slam)
            .count(),
        nn_track_nn_anchored: nn_track
            .positions()
            .iter()
            .filter(|s| s.anchor == Anchor::Nn)
            .count(),
        nn_track_ape: ape(&nn_trajectory, &seq.groundtruth),
        config: cfg.clone(),
    };
    Ok(RunOutput {
        trajectory,
        nn_trajectory,
        summary,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::factors::nn_velocity::OracleVelocitySource;
    use crate::synthetic::analytic_sequence;

    /// The re-initialization's gauge: the initializer's world differs from the estimate's by a
    /// yaw and a translation. The aligned state must take position and yaw from the estimate and
    /// roll, pitch, velocity and biases from the initializer. Here the initializer has the true
    /// attitude in a world turned by −2.5 rad, the estimate a 0.15-rad tilt error (about a
    /// horizontal axis, so no yaw error) and wrong velocity and biases: the result is the true
    /// state. Also with the body x axis 4° from vertical, where differences of Euler yaws would
    /// amplify the tilt error by ≈ 1 / sin 4°.
    #[test]
    fn reinitialized_state_keeps_the_gauge_of_the_estimate() {
        let world = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -2.5);
        let tilt = UnitQuaternion::from_axis_angle(
            &nalgebra::Unit::new_normalize(Vector3::new(0.6, 0.8, 0.0)),
            0.15,
        );
        for pitch in [-0.2, 1.5] {
            let q_true = UnitQuaternion::from_euler_angles(0.3, pitch, 1.0);
            let v_true = Vector3::new(2.0, -1.0, 0.5);
            let init = FrameState {
                t: 4.0,
                p: Vector3::new(-3.0, 1.0, 0.2),
                q: world * q_true,
                v: world * v_true,
                ba: Vector3::new(0.1, -0.2, 0.05),
                bg: Vector3::new(0.01, 0.0, -0.02),
            };
            let estimate = FrameState {
                t: 4.0,
                p: Vector3::new(5.0, 6.0, 7.0),
                q: tilt * q_true,
                v: Vector3::new(9.0, 0.0, 0.0),
                ba: Vector3::repeat(2.0),
                bg: Vector3::repeat(0.5),
            };
            let a = align_to_estimate(&init, &estimate);
            assert_eq!(a.t, estimate.t);
            assert_eq!(a.p, estimate.p);
            let dq = a.q.angle_to(&q_true);
            assert!(dq < 1e-9, "pitch {pitch}: attitude {dq} rad off");
            assert!(
                (a.v - v_true).norm() < 1e-9,
                "pitch {pitch}: {}",
                a.v - v_true
            );
            assert_eq!((a.ba, a.bg), (init.ba, init.bg));
        }
    }

    #[test]
    fn noise_free_sequence_ape_is_tiny() {
        let seq = analytic_sequence(8.0, false, 0.0, 1);
        let out = run_sequence(&seq, &deterministic(RunConfig::new(Mode::Baseline)), None).unwrap();
        let a = out.summary.ape.unwrap();
        eprintln!(
            "noise-free APE {a:?}, {} ms median step",
            out.summary.optimize_ms_median
        );
        assert!(a.mean <= 0.05, "{a:?}");
        assert_eq!(out.summary.failures, 0);
        assert_eq!(out.trajectory.len(), out.summary.frames + 1);
    }

    /// The checks on noisy analytic data (1-px pixel noise, Kalibr-level IMU noise,
    /// constant biases): the oracle (σ = 0.05 m per 1-s window) lowers APE against the baseline;
    /// with a 5-s blackout the baseline drifts and the oracle stays within 2× its no-blackout
    /// APE. Run with VINS's thresholds as coded (460-px focal). Measured (seed 9/11): baseline
    /// 0.042 → 0.594 m in the blackout; oracle σ = 0.05 m: 0.0345 → 0.0418 m (1.2×). With
    /// σ = 0.1 m the oracle gives 0.0420 → 0.103 m (2.5×), i.e. the 2× bar is *not* met at that
    /// noise level here. With the default camera-focal thresholds the baseline is tighter
    /// (0.0199 → 0.0561 m) and the σ = 0.05 m oracle does *not* beat it (0.0228 → 0.0332 m).
    #[test]
    fn oracle_and_five_second_blackout() {
        let seq = analytic_sequence(14.0, true, 1.0 / 300.0, 9);
        let sigma = 0.05;
        let run = |mode: Mode, blackout: Option<(f64, f64)>| {
            let mut cfg = deterministic(RunConfig::new(mode));
            cfg.blackout = blackout;
            cfg.focal_for_thresholds = None;
            // The paper's factor with the velocity-kind oracle (what these numbers measured).
            if mode == Mode::Oracle {
                cfg.estimator.nn = Some(NnFactorConfig::paper());
            }
            let mut oracle = OracleVelocitySource::new(&seq.groundtruth, 1.0, sigma, 11);
            let src: Option<&mut dyn VelocityMeasurementSource> = if mode == Mode::Oracle {
                Some(&mut oracle)
            } else {
                None
            };
            run_sequence(&seq, &cfg, src)
                .unwrap()
                .summary
                .ape
                .unwrap()
                .mean
        };
        let bo = Some((4.0, 9.0));
        let (b, bb) = (run(Mode::Baseline, None), run(Mode::Baseline, bo));
        let (o, ob) = (run(Mode::Oracle, None), run(Mode::Oracle, bo));
        eprintln!("mean APE: baseline {b:.4} / blackout {bb:.4}; oracle {o:.4} / blackout {ob:.4}");
        assert!(o < b, "oracle {o} not below baseline {b}");
        assert!(
            bb > 2.0 * b,
            "baseline did not drift in the blackout: {bb} vs {b}"
        );
        assert!(ob <= 2.0 * o, "oracle blackout {ob} > 2× {o}");
    }

    /// Noisy IMU (with bias) and 1-px-like pixel noise, a 3-s blackout: the oracle velocity
    /// factor keeps the error lower than the baseline.
    #[test]
    fn oracle_beats_baseline_through_a_blackout() {
        let seq = analytic_sequence(10.0, true, 1.0 / 300.0, 2);
        let mut cfg = deterministic(RunConfig::new(Mode::Baseline));
        cfg.blackout = Some((4.0, 7.0));
        let base = run_sequence(&seq, &cfg, None).unwrap().summary.ape.unwrap();
        let mut ocfg = deterministic(RunConfig::new(Mode::Oracle));
        ocfg.estimator.nn = Some(NnFactorConfig::paper());
        ocfg.blackout = cfg.blackout;
        let mut oracle = OracleVelocitySource::new(&seq.groundtruth, 1.0, 0.1, 3);
        let orc = run_sequence(&seq, &ocfg, Some(&mut oracle))
            .unwrap()
            .summary
            .ape
            .unwrap();
        eprintln!("blackout: baseline {base:?}\noracle {orc:?}");
        assert!(orc.mean < base.mean, "oracle {orc:?} vs baseline {base:?}");
    }

    /// Without ground truth: the closed-form initializer starts the window; SE(3)-aligned APE
    /// stays small on noise-free data and reasonable with IMU and pixel noise.
    #[test]
    fn runs_without_groundtruth_initialization() {
        let seq = analytic_sequence(8.0, false, 0.0, 6);
        let mut cfg = deterministic(RunConfig::new(Mode::Baseline));
        cfg.init_from_groundtruth = false;
        let out = run_sequence(&seq, &cfg, None).unwrap();
        let a = out.summary.ape.unwrap();
        eprintln!(
            "VI init, noise-free: {a:?}, first estimate at {:.2} s",
            out.trajectory[0].t_s
        );
        assert!(a.mean < 0.05, "{a:?}");
        assert!(out.trajectory[0].t_s < 2.0);
        let noisy = analytic_sequence(8.0, true, 1.0 / 300.0, 7);
        let out = run_sequence(&noisy, &cfg, None).unwrap();
        let a = out.summary.ape.unwrap();
        eprintln!("VI init, noisy: {a:?}");
        assert!(a.mean < 0.2, "{a:?}");
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let mut seq = analytic_sequence(1.0, false, 0.0, 1);
        seq.frames = None;
        assert!(run_sequence(&seq, &RunConfig::new(Mode::Baseline), None).is_err());
        let seq = analytic_sequence(1.0, false, 0.0, 1);
        assert!(run_sequence(&seq, &RunConfig::new(Mode::Oracle), None).is_err());
        // Too short for the initializer to see enough motion: an error, not a panic.
        let short = analytic_sequence(0.5, false, 0.0, 1);
        let mut cfg = RunConfig::new(Mode::Baseline);
        cfg.init_from_groundtruth = false;
        assert!(run_sequence(&short, &cfg, None).is_err());
        // NaN IMU samples and a NaN feature are skipped, not integrated.
        let mut corrupt = analytic_sequence(3.0, false, 0.0, 1);
        for k in (500..2500).step_by(97) {
            corrupt.imu[k].acc_m_s2.x = f64::NAN;
        }
        corrupt.frames.as_mut().unwrap()[20].features[0].x = f64::NAN;
        let out = run_sequence(
            &corrupt,
            &deterministic(RunConfig::new(Mode::Baseline)),
            None,
        )
        .unwrap();
        assert!(
            out.summary.imu_samples_rejected >= 20,
            "{}",
            out.summary.imu_samples_rejected
        );
        assert!(
            out.trajectory
                .iter()
                .all(|p| p.position_m.iter().all(|x| x.is_finite()))
        );
        assert!(out.summary.ape.unwrap().mean < 0.05);
        let mut no_imu = seq.clone();
        no_imu.imu.truncate(1);
        assert!(run_sequence(&no_imu, &RunConfig::new(Mode::Baseline), None).is_err());
    }
}
