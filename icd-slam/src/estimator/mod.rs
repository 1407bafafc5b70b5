//! The sliding-window estimator: window bookkeeping, keyframe policy, feature management,
//! triangulation, optimisation, outlier rejection and sliding with marginalization
//! (VINS `estimator/estimator.cpp` and `estimator/feature_manager.cpp`).
//!
//! Owns the window (11 frames, slots 0..=10, 10 newest), the preintegrations between
//! consecutive slots, the feature tracks with inverse depths anchored at their first
//! observation, the marginalization prior, the per-frame NN displacement measurements (with
//! the IMU over each one's window, `window_preintegration`, for the displacement factor) and
//! the last [`IMU_HISTORY_S`] of IMU samples those windows are cut from.
//! It must not read files, run the network or know about ground truth except through
//! [`Estimator::initialize`], which the caller feeds with whatever initial state it has.
//!
//! Flow per camera frame (`push_frame`): close the IMU interval into a new slot (initial guess
//! by IMU prediction) → add features and decide keyframe / non-keyframe
//! (`addFeatureCheckParallax`) → triangulate → optimise (LM, 8 iterations / 40 ms, ×0.8 when
//! marginalizing the oldest frame) → reject outliers by mean reprojection error → slide
//! (MARGIN_OLD marginalizes slot 0 with its IMU, visual, NN (displacement or the paper's
//! velocity) and smoothness factors; MARGIN_SECOND_NEW drops slot 9's visual and NN
//! measurements and merges its IMU interval).
//!
//! Failure handling: a frame without features still becomes a slot (IMU-only window, always
//! MARGIN_OLD since the track counts are below VINS's thresholds). A non-finite or diverging
//! optimisation (or biases past VINS's bounds) discards the solve and resets the window like
//! VINS's `clearState`: the states from before the solve stay, the biases go back to the
//! initial ones, the marginalization prior becomes a loose state prior on slot 0, and the
//! window's NN measurements, landmark depths and outlier blacklist are dropped. The estimator
//! keeps propagating with the IMU and re-triangulates when features return; VINS's
//! re-initialization is the caller's (the runner re-runs the initializer and restarts the
//! window with [`Estimator::initialize_with_prior`]). Keeping the prior and the NN measurements
//! instead made a bias-bound failure repeat at every following frame (measured: icd-slam
//! README, "Failure recovery"). A solve after which more than half of the optimised
//! landmarks (at least 20) fail outlier rejection is a failure too: independent tracks do not
//! go bad together, so the solve is undone and the window reset, the tracks kept.
//!
//! Deviations from VINS (each measured or forced by the data):
//! * An initial prior on the first frame (from the initializer) fixes the gauge and the first
//!   biases; VINS instead removes the yaw/position drift of frame 0 after each solve
//!   (`double2vector`). With the prior that correction is unnecessary.
//! * Triangulation uses all observations (linear DLT) instead of the first two frames only.
//! * IMU intervals end with a sample interpolated at the frame time (the runner inserts it),
//!   instead of using the first sample after the frame as if it were at the frame time.
//! * Repropagation runs when the bias leaves the first-order region (VINS's disabled check).
//! * Failure detection (VINS `failureDetection`, disabled upstream) is enabled with its dead
//!   bias thresholds `|ba| > 2.5`, `|bg| > 1.0`, plus the mass-rejection check (not in VINS);
//!   until the caller re-initializes, the reset state prior stands in for VINS's full
//!   re-initialization (visual SfM + alignment).
//!
//! Layout: `config` (settings and bounds), `features` (the feature manager: tracks,
//! keyframe decision, triangulation, outlier detection), `nn` (NN measurements per slot,
//! the IMU history, the gate, the NN and smoothness factors), `slide` (MARGIN_OLD /
//! MARGIN_SECOND_NEW); this file holds the window itself and its flow per frame: IMU
//! propagation, `push_frame`, the solve and the failure handling.

mod config;
mod features;
mod nn;
mod slide;

pub use config::{
    ACC_BIAS_BOUND_M_S2, CHI2_3DOF_95, DISPLACEMENT_OMEGA_ACCEL, EstimatorConfig,
    GYR_BIAS_BOUND_RAD_S, MASS_REJECTION_MIN_LANDMARKS, NN_CORRELATION_INFLATION, NN_HUBER,
    NnFactorConfig, NnFactorKind, RoughStateSigma,
};
pub use nn::IMU_HISTORY_S;
pub use slide::MarginFlag;

use crate::SlamError;
use crate::factors::FrameFactor;
use crate::factors::imu::ImuFactor;
use crate::factors::prior::MarginalizationPrior;
use crate::factors::projection::{Extrinsics, ProjectionFactor};
use crate::measurement::DisplacementMeasurement;
use crate::preintegration::Preintegration;
use crate::solver::{Problem, SolveSummary, Termination, Variables, solve};
use crate::state::{FRAME_DIM, FrameState};
use features::{CamPose, FeatureManager, Outlier, cam_from_world};
use icd_data::{CameraFrame, ImuSample};
use nalgebra::{Matrix3, Vector3};
use nn::{ImuHistory, NnEntry};
use std::time::Instant;

/// What one `push_frame` did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FrameReport {
    pub t: f64,
    pub keyframe: bool,
    pub features_in_frame: usize,
    pub landmarks_optimized: usize,
    pub outliers_removed: usize,
    pub solve: Option<SolveSummary>,
    pub optimize_s: f64,
    pub marginalize_s: f64,
    pub failure: Option<String>,
}

/// A prior `x ⊟ state ~ N(0, Σ)` on slot 0 with σ `[p, θ_yaw, v, ba, bg]` per 3-block and
/// `tilt_sigma` on roll/pitch.
fn frame_prior(state: &FrameState, sigma: &[f64; 5], tilt_sigma: f64) -> MarginalizationPrior {
    let mut j = nalgebra::DMatrix::zeros(FRAME_DIM, FRAME_DIM);
    for k in 0..FRAME_DIM {
        let s = sigma[k / 3];
        if s.is_finite() && s > 0.0 {
            j[(k, k)] = 1.0 / s;
        }
    }
    // Rotation block in world axes: r = diag(1/σ_tilt, 1/σ_tilt, 1/σ_yaw)·R·δθ, since a body
    // perturbation δθ rotates the world axes by R·δθ.
    let w = Matrix3::from_diagonal(&Vector3::new(
        1.0 / tilt_sigma,
        1.0 / tilt_sigma,
        1.0 / sigma[1],
    ));
    let block = w * state.q.to_rotation_matrix().into_inner();
    j.view_mut((3, 3), (3, 3)).copy_from(&block);
    MarginalizationPrior::new(
        vec![0],
        vec![*state],
        j,
        nalgebra::DVector::zeros(FRAME_DIM),
    )
}

/// The sliding-window estimator.
pub struct Estimator {
    pub config: EstimatorConfig,
    extrinsics: Extrinsics,
    frames: Vec<FrameState>,
    /// `pre[k]` integrates from slot k to slot k + 1.
    pre: Vec<Preintegration>,
    /// IMU since the newest slot.
    pending: Option<Preintegration>,
    /// NN measurements ending at each slot (`nn` module docs).
    nn_meas: Vec<Vec<NnEntry>>,
    /// The last [`IMU_HISTORY_S`] of IMU samples (the displacement factor's windows).
    imu_history: ImuHistory,
    /// `R_W→SLAM` for NN measurements.
    pub r_slam_world: Matrix3<f64>,
    /// Feature tracks and the outlier blacklist.
    features: FeatureManager,
    prior: Option<MarginalizationPrior>,
    last_imu: Option<ImuSample>,
    /// `(ba, bg)` of the initial state: what a failure resets the biases to.
    initial_biases: (Vector3<f64>, Vector3<f64>),
    pub failures: usize,
    /// `(t, outliers removed, landmarks optimised)` of the solves in the last
    /// `mass_rejection_span_s` (the span check of the mass rejection).
    recent_rejections: std::collections::VecDeque<(f64, usize, usize)>,
    /// NN measurements dropped by the innovation gate (`NnFactorConfig::gate_chi2`).
    pub nn_gated: usize,
    /// NN measurements dropped because the IMU history did not cover their window.
    pub nn_no_imu: usize,
    /// NN measurements lost with their frame in MARGIN_SECOND_NEW (VINS discards a
    /// non-keyframe's measurements; only its IMU interval is kept).
    pub nn_dropped_second_new: usize,
    /// NN measurements of MARGIN_SECOND_NEW-dropped frames re-attached to the next frame
    /// (`NnFactorConfig::reattach_dropped`).
    pub nn_reattached: usize,
    /// The normalised IMU-factor residuals (`ImuChi2`).
    pub imu_chi2: ImuChi2,
}

/// `χ² = ‖Σ^-½·r‖²` of the IMU factor between slots 0 and 1 at the estimate it is marginalized
/// with (MARGIN_OLD: the most data it will ever see), summed over the run. With an IMU noise
/// model that matches the sensor, `sum / (15·count)` is about 1 (each factor has 15
/// components); far above 1 says the noise is understated, far below overstated.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct ImuChi2 {
    pub sum: f64,
    pub count: usize,
    /// Sums of the per-block statistics `[p, θ, v, b_a, b_g]` (`ImuFactor::block_chi2`, 3
    /// degrees of freedom each).
    pub block_sum: [f64; 5],
}

impl ImuChi2 {
    /// Mean χ² per degree of freedom; `None` before any factor was marginalized.
    pub fn per_dof(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum / (15.0 * self.count as f64))
    }

    /// Mean χ² per degree of freedom of each block `[p, θ, v, b_a, b_g]` under its marginal
    /// covariance.
    pub fn block_per_dof(&self) -> Option<[f64; 5]> {
        (self.count > 0).then(|| self.block_sum.map(|s| s / (3.0 * self.count as f64)))
    }
}

impl Estimator {
    pub fn new(config: EstimatorConfig, extrinsics: Extrinsics) -> Self {
        Self {
            config,
            extrinsics,
            frames: Vec::new(),
            pre: Vec::new(),
            pending: None,
            nn_meas: Vec::new(),
            imu_history: ImuHistory::default(),
            r_slam_world: Matrix3::identity(),
            features: FeatureManager::default(),
            prior: None,
            last_imu: None,
            initial_biases: (Vector3::zeros(), Vector3::zeros()),
            failures: 0,
            recent_rejections: std::collections::VecDeque::new(),
            nn_gated: 0,
            nn_no_imu: 0,
            nn_dropped_second_new: 0,
            nn_reattached: 0,
            imu_chi2: ImuChi2::default(),
        }
    }

    /// Starts the window with one frame at `state` (time `state.t`) and the IMU sample at that
    /// time; puts the initial prior (`initial_prior_sigma`, `initial_tilt_sigma`) on it.
    pub fn initialize(&mut self, state: FrameState, imu_at_t: &ImuSample) -> Result<(), SlamError> {
        let (sigma, tilt) = (
            self.config.initial_prior_sigma,
            self.config.initial_tilt_sigma,
        );
        self.initialize_with_prior(state, imu_at_t, &sigma, tilt)
    }

    /// [`Self::initialize`] with the prior's σ given (`[p, θ_yaw, v, ba, bg]`, roll/pitch);
    /// also a re-initialization, which drops the whole window, its tracks and rejections.
    pub fn initialize_with_prior(
        &mut self,
        state: FrameState,
        imu_at_t: &ImuSample,
        sigma: &[f64; 5],
        tilt_sigma: f64,
    ) -> Result<(), SlamError> {
        if !state.is_finite() {
            return Err(SlamError::Input("non-finite initial state".into()));
        }
        self.frames = vec![state];
        self.initial_biases = (state.ba, state.bg);
        self.recent_rejections.clear();
        self.pre.clear();
        self.nn_meas = vec![Vec::new()];
        self.features.clear();
        let prior = frame_prior(&state, sigma, tilt_sigma);
        self.prior = Some(prior);
        self.record_imu(imu_at_t);
        self.last_imu = Some(*imu_at_t);
        self.pending = Some(Preintegration::new(
            imu_at_t.acc_m_s2,
            imu_at_t.gyro_rad_s,
            state.ba,
            state.bg,
            self.config.noise,
        ));
        Ok(())
    }

    pub fn is_initialized(&self) -> bool {
        !self.frames.is_empty()
    }

    /// The window's frames, oldest first.
    pub fn frames(&self) -> &[FrameState] {
        &self.frames
    }

    /// The newest frame's state.
    pub fn newest(&self) -> Option<&FrameState> {
        self.frames.last()
    }

    /// Adds IMU samples (sorted) that precede the next `push_imu` to the history the
    /// displacement factor's windows are cut from, e.g. the samples the caller consumed before
    /// initializing. Samples not after the newest one held are skipped.
    pub fn prime_imu_history(&mut self, samples: &[ImuSample]) {
        for s in samples {
            self.record_imu(s);
        }
    }

    fn record_imu(&mut self, s: &ImuSample) {
        self.imu_history.record(s);
    }

    /// The newest frame propagated by the IMU pushed since it (VINS's `Ps/Rs/Vs[frame_count]`
    /// prediction in `processIMU`), biases unchanged: the state a frame at the last IMU time
    /// would start from. `None` before initialization or before any IMU after the newest frame.
    pub fn propagated_newest(&self) -> Option<FrameState> {
        let (last, pre, prev) = (self.last_imu?, self.pending.as_ref()?, self.frames.last()?);
        if pre.sum_dt <= 0.0 {
            return None;
        }
        let (p, q, v) = pre.predict(&prev.p, &prev.q, &prev.v, &prev.ba, &prev.bg);
        Some(FrameState {
            t: last.t_s,
            p,
            q,
            v,
            ba: prev.ba,
            bg: prev.bg,
        })
    }

    /// Integrates one IMU sample (ignored before initialization, except for the history;
    /// out-of-order samples are reported).
    pub fn push_imu(&mut self, s: &ImuSample) -> Result<(), SlamError> {
        let (Some(last), Some(pre)) = (self.last_imu, self.pending.as_mut()) else {
            self.record_imu(s);
            return Ok(());
        };
        let dt = s.t_s - last.t_s;
        if dt <= 1e-9 {
            return Err(SlamError::BadImu(format!(
                "sample at {} not after {}",
                s.t_s, last.t_s
            )));
        }
        pre.push(dt, s.acc_m_s2, s.gyro_rad_s)?;
        self.last_imu = Some(*s);
        self.record_imu(s);
        Ok(())
    }

    /// Processes one camera frame at time `frame.t_s` (IMU time); IMU must have been pushed up
    /// to exactly that time. `nn` is the NN displacement for the window ending at this frame.
    pub fn push_frame(
        &mut self,
        frame: &CameraFrame,
        nn: Option<DisplacementMeasurement>,
    ) -> Result<FrameReport, SlamError> {
        let Some(last) = self.last_imu else {
            return Err(SlamError::Input("estimator not initialized".into()));
        };
        if (last.t_s - frame.t_s).abs() > 1e-6 {
            return Err(SlamError::Input(format!(
                "IMU ends at {} but frame is at {}",
                last.t_s, frame.t_s
            )));
        }
        let pre = self
            .pending
            .take()
            .ok_or_else(|| SlamError::Input("no pending IMU".into()))?;
        if pre.sum_dt <= 0.0 {
            self.pending = Some(pre);
            return Err(SlamError::Input(format!(
                "frame at {} has no IMU interval",
                frame.t_s
            )));
        }
        let prev = *self.frames.last().expect("initialized");
        let (p, q, v) = pre.predict(&prev.p, &prev.q, &prev.v, &prev.ba, &prev.bg);
        let new = FrameState {
            t: frame.t_s,
            p,
            q,
            v,
            ba: prev.ba,
            bg: prev.bg,
        };
        self.pending = Some(Preintegration::new(
            last.acc_m_s2,
            last.gyro_rad_s,
            prev.ba,
            prev.bg,
            self.config.noise,
        ));
        let nn = nn
            .and_then(|m| self.nn_entry(m, &new))
            .filter(|e| self.passes_nn_gate(&new, e));
        self.frames.push(new);
        self.pre.push(pre);
        self.nn_meas.push(nn.into_iter().collect());
        let slot = self.frames.len() - 1;
        let keyframe =
            self.features
                .add_frame_check_parallax(slot, frame, self.config.min_parallax);
        let mut report = FrameReport {
            t: frame.t_s,
            keyframe,
            features_in_frame: frame.features.len(),
            landmarks_optimized: 0,
            outliers_removed: 0,
            solve: None,
            optimize_s: 0.0,
            marginalize_s: 0.0,
            failure: None,
        };
        let full = self.frames.len() == self.config.window_size + 1;
        let flag = if keyframe {
            MarginFlag::Old
        } else {
            MarginFlag::SecondNew
        };

        self.triangulate();
        let t_opt = Instant::now();
        let budget = if full && flag == MarginFlag::Old {
            0.8
        } else {
            1.0
        };
        // A solve that the mass-rejection check refuses is undone like a failed one.
        let frames_before = self.frames.clone();
        match self.optimize(budget) {
            Ok((summary, n_lm)) => {
                report.solve = Some(summary);
                report.landmarks_optimized = n_lm;
                let outliers = self.find_outliers();
                let n_bad = outliers.len();
                if n_lm >= MASS_REJECTION_MIN_LANDMARKS
                    && n_bad as f64 > self.config.mass_rejection_fraction * n_lm as f64
                {
                    // Independent tracks do not turn bad together: the window's state did. The
                    // tracks are the evidence against it, so they stay (re-triangulated).
                    self.frames = frames_before;
                    self.reset_after_failure();
                    self.failures += 1;
                    report.failure = Some(format!(
                        "{n_bad} of {n_lm} landmarks fail outlier rejection; solve undone, window reset, tracks kept"
                    ));
                } else if let Some(msg) = self.span_rejection(frame.t_s, n_bad, n_lm) {
                    // The state drifted away from the camera over several solves: undo the
                    // last one and reset as above.
                    self.frames = frames_before;
                    self.reset_after_failure();
                    self.failures += 1;
                    report.failure = Some(msg);
                } else {
                    report.outliers_removed = self.remove_outliers(&outliers);
                }
            }
            Err(e) => {
                self.reset_after_failure();
                self.failures += 1;
                report.failure = Some(e.to_string());
            }
        }
        report.optimize_s = t_opt.elapsed().as_secs_f64();
        self.repropagate_if_needed();
        if full {
            let t_m = Instant::now();
            match flag {
                MarginFlag::Old => self.slide_old()?,
                MarginFlag::SecondNew => self.slide_second_new()?,
            }
            report.marginalize_s = t_m.elapsed().as_secs_f64();
        }
        Ok(report)
    }

    /// Camera poses `T_cam_world` of every slot.
    fn cam_poses(&self) -> Vec<CamPose> {
        self.frames
            .iter()
            .map(|s| cam_from_world(s, &self.extrinsics))
            .collect()
    }

    /// Linear DLT triangulation over all observations of features without depth.
    fn triangulate(&mut self) {
        let poses = self.cam_poses();
        self.features.triangulate(&poses, self.config.init_depth);
    }

    /// Features that enter the optimisation: enough observations and a depth.
    fn used_features(&self) -> Vec<u64> {
        self.features.used(self.config.min_observations)
    }

    fn projection_factors(&self, ids: &[u64], only_anchor: Option<usize>) -> Vec<ProjectionFactor> {
        let sqrt_info = 1.0 / self.config.projection_sigma;
        self.features
            .projection_factors(ids, only_anchor, sqrt_info)
    }

    /// The frame factors of the whole window.
    fn frame_factors(&self) -> Vec<Box<dyn FrameFactor + '_>> {
        let mut ff: Vec<Box<dyn FrameFactor + '_>> = Vec::new();
        if let Some(p) = &self.prior {
            ff.push(Box::new(p));
        }
        for (k, pre) in self.pre.iter().enumerate() {
            if let Some(f) = ImuFactor::new(k, k + 1, pre) {
                ff.push(Box::new(f));
            }
        }
        for k in 0..self.frames.len() {
            ff.extend(self.nn_factors(k, None));
            if k + 1 < self.frames.len()
                && let Some(f) = self.smoothness_factor(k)
            {
                ff.push(Box::new(f));
            }
        }
        ff
    }

    /// One solve over the window; `Err(Diverged)` when its result is discarded (non-finite,
    /// solver failure, biases past the bounds), the window then being as before the solve.
    fn optimize(&mut self, budget: f64) -> Result<(SolveSummary, usize), SlamError> {
        let ids = self.used_features();
        let problem = Problem {
            frame_factors: self.frame_factors(),
            projections: self.projection_factors(&ids, None),
            extrinsics: self.extrinsics,
            huber: Some(self.config.huber),
        };
        let mut vars = Variables {
            frames: self.frames.clone(),
            inv_depths: self.features.inv_depths(&ids, 1.0 / self.config.init_depth),
        };
        let mut opts = self.config.solver;
        opts.max_time_s *= budget;
        let summary = solve(&problem, &mut vars, &opts);
        drop(problem);
        let max_ba = vars.frames.iter().map(|f| f.ba.norm()).fold(0.0, f64::max);
        let max_bg = vars.frames.iter().map(|f| f.bg.norm()).fold(0.0, f64::max);
        let reason = if !vars.frames.iter().all(|f| f.is_finite()) {
            Some("non-finite state".to_string())
        } else if summary.termination == Termination::Failed {
            Some("solver failed".to_string())
        } else if max_ba > ACC_BIAS_BOUND_M_S2 || max_bg > GYR_BIAS_BOUND_RAD_S {
            Some(format!(
                "bias bound, |ba| {max_ba:.2} m/s², |bg| {max_bg:.3} rad/s"
            ))
        } else {
            None
        };
        if let Some(reason) = reason {
            return Err(SlamError::Diverged(format!(
                "{reason} ({:?}, final cost {:.1}); window reset",
                summary.termination, summary.final_cost
            )));
        }
        self.frames = vars.frames;
        self.features.set_inv_depths(&ids, &vars.inv_depths);
        Ok((summary, ids.len()))
    }

    /// The span check of the mass rejection (`EstimatorConfig::mass_rejection_span_s`) after a
    /// solve at `t` that would remove `n_bad` of `n_lm` landmarks: the failure message when
    /// the outliers of the span exceed the fraction of the landmarks at its start.
    fn span_rejection(&mut self, t: f64, n_bad: usize, n_lm: usize) -> Option<String> {
        let span = self.config.mass_rejection_span_s;
        // Only a window with learned factors can be pulled away from its camera by anything
        // but its camera; without them a shrinking window is the tracker's (thresholds tight
        // for the pixel noise), and the single-solve check stays the only one.
        if span <= 0.0 || self.nn_meas.iter().all(Vec::is_empty) {
            self.recent_rejections.clear();
            return None;
        }
        self.recent_rejections.push_back((t, n_bad, n_lm));
        while self
            .recent_rejections
            .front()
            .is_some_and(|(t0, _, _)| *t0 < t - span - 1e-9)
        {
            self.recent_rejections.pop_front();
        }
        let (t0, _, lm0) = *self.recent_rejections.front()?;
        let removed: usize = self.recent_rejections.iter().map(|r| r.1).sum();
        // Removed *and* not replaced: a window that keeps its size while tracks come and go
        // (steady outlier removal on noisy pixels) is healthy.
        let f = self.config.mass_rejection_fraction;
        let kept = n_lm.saturating_sub(n_bad);
        (t - t0 >= span - 1e-6
            && lm0 >= MASS_REJECTION_MIN_LANDMARKS
            && removed as f64 > f * lm0 as f64
            && (kept as f64) < (1.0 - f) * lm0 as f64)
            .then(|| {
                self.recent_rejections.clear();
                format!(
                    "{removed} of {lm0} landmarks fail outlier rejection within {:.2} s; solve undone, window reset, tracks kept",
                    t - t0
                )
            })
    }

    /// The recovery after a failed solve (VINS `failureDetection` → `clearState`, module docs).
    /// The window keeps its states from before the solve but loses what would carry the
    /// failure into the next one: the marginalization prior becomes a state prior on slot 0
    /// (the initial prior's σ, widened to `rough_state_sigma` on roll/pitch and velocity), the
    /// biases go back to the initial ones with every preintegration repropagated there, and
    /// the window's NN measurements, the landmark depths and the outlier blacklist are dropped.
    fn reset_after_failure(&mut self) {
        let (ba, bg) = self.initial_biases;
        for f in &mut self.frames {
            f.ba = ba;
            f.bg = bg;
        }
        for pre in self.pre.iter_mut().chain(self.pending.as_mut()) {
            pre.repropagate(ba, bg);
        }
        let (sigma, tilt) = self.config.rough_prior_sigma();
        self.prior = Some(frame_prior(&self.frames[0], &sigma, tilt));
        self.nn_meas.iter_mut().for_each(Vec::clear);
        self.recent_rejections.clear();
        self.features.forget_depths_and_rejections();
    }

    /// Features with non-positive depth or mean reprojection error above the threshold
    /// (`outliersRejection`, `solve_flag == 2` removal), each with whether its error (not only
    /// its depth) is bad.
    fn find_outliers(&self) -> Vec<Outlier> {
        let ids = self.used_features();
        let factors = self.projection_factors(&ids, None);
        self.features.find_outliers(
            &ids,
            &factors,
            &self.frames,
            &self.extrinsics,
            self.config.outlier_threshold,
        )
    }

    /// Drops the outliers' tracks; those with a bad error are blacklisted.
    fn remove_outliers(&mut self, outliers: &[Outlier]) -> usize {
        self.features.remove_outliers(outliers)
    }

    fn repropagate_if_needed(&mut self) {
        for (k, pre) in self.pre.iter_mut().enumerate() {
            let s = &self.frames[k];
            if pre.needs_repropagation(&s.ba, &s.bg) {
                pre.repropagate(s.ba, s.bg);
            }
        }
        self.repropagate_nn_segments();
    }

    /// Number of feature tracks currently held.
    pub fn num_features(&self) -> usize {
        self.features.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measurement::MeasurementFrame;
    use crate::preintegration::ImuNoise;
    use crate::synthetic::{LandmarkScene, LissajousTrajectory};

    /// Runs the estimator on noise-free data from the closed-form trajectory at 20 Hz.
    fn run(duration: f64, blackout: Option<(f64, f64)>) -> (Vec<(FrameState, FrameState)>, usize) {
        let (pairs, failures) = run_with_nn(duration, blackout, None, 0.5, |_, _| None);
        (pairs, failures.len())
    }

    /// [`run`] with NN factors configured by `nn`, the measurement of the frame at `t` given
    /// by `meas(t, true state)` and `EstimatorConfig::mass_rejection_fraction`; returns the
    /// times of the failed frames.
    fn run_with_nn(
        duration: f64,
        blackout: Option<(f64, f64)>,
        nn: Option<NnFactorConfig>,
        mass_rejection_fraction: f64,
        meas: impl Fn(f64, &crate::synthetic::TruthState) -> Option<DisplacementMeasurement>,
    ) -> (Vec<(FrameState, FrameState)>, Vec<f64>) {
        let tr = LissajousTrajectory::gentle();
        let t0 = 1.0;
        let imu = tr.imu(t0, t0 + duration, 1000.0);
        let scene = LandmarkScene::random_shell(2000, tr.state(t0).p, 4.0, 12.0, 3);
        let mut cfg = EstimatorConfig {
            noise: ImuNoise {
                acc_n: 0.05,
                gyr_n: 0.005,
                acc_w: 0.002,
                gyr_w: 2e-5,
            },
            nn,
            mass_rejection_fraction,
            ..EstimatorConfig::default()
        };
        // Iteration cap only, so the result does not depend on machine load.
        cfg.solver.max_time_s = f64::INFINITY;
        let mut est = Estimator::new(cfg, Extrinsics::from_isometry(&scene.imu_from_cam));
        let s0 = tr.state(t0);
        est.initialize(s0.frame_state(t0), &imu[0]).unwrap();
        let mut pairs = Vec::new();
        let mut failures = Vec::new();
        for (k, s) in imu.iter().enumerate().skip(1) {
            est.push_imu(s).unwrap();
            if k % 50 == 0 {
                let truth = tr.state(s.t_s);
                let mut frame = scene.observe(s.t_s, &truth.p, &truth.q);
                if blackout.is_some_and(|(a, b)| s.t_s >= a && s.t_s < b) {
                    frame.features.clear();
                }
                let rep = est.push_frame(&frame, meas(s.t_s, &truth)).unwrap();
                if std::env::var_os("ICD_SLAM_TRACE").is_some() {
                    eprintln!(
                        "{:.2} kf={} feat={} lm={} opt={:.1}ms marg={:.1}ms it={:?} err={:.4}",
                        rep.t,
                        rep.keyframe,
                        rep.features_in_frame,
                        rep.landmarks_optimized,
                        rep.optimize_s * 1e3,
                        rep.marginalize_s * 1e3,
                        rep.solve.map(|s| (s.iterations, s.termination)),
                        (est.newest().unwrap().p - tr.state(s.t_s).p).norm()
                    );
                }
                if rep.failure.is_some() {
                    failures.push(s.t_s);
                }
                let e = *est.newest().unwrap();
                pairs.push((e, truth.frame_state(s.t_s)));
            }
        }
        (pairs, failures)
    }

    /// Noise-free closed-form motion through the full estimator loop (keyframes, sliding,
    /// marginalization): the newest-frame estimate stays within 2 cm of the truth.
    #[test]
    fn noise_free_run_tracks_the_truth() {
        let (pairs, failures) = run(6.0, None);
        assert_eq!(failures, 0);
        let max_err = pairs
            .iter()
            .map(|(e, t)| (e.p - t.p).norm())
            .fold(0.0, f64::max);
        let mean_err =
            pairs.iter().map(|(e, t)| (e.p - t.p).norm()).sum::<f64>() / pairs.len() as f64;
        eprintln!(
            "noise-free: mean {mean_err} max {max_err} over {} frames",
            pairs.len()
        );
        assert!(
            mean_err < 0.02 && max_err < 0.05,
            "mean {mean_err} max {max_err}"
        );
        let rot = pairs
            .iter()
            .map(|(e, t)| e.q.angle_to(&t.q))
            .fold(0.0, f64::max);
        assert!(rot < 0.01, "rotation error {rot}");
    }

    /// The NN velocity factor of the oldest frame enters the MARGIN_OLD marginalization: the
    /// prior it leaves carries more velocity information on the next frame than without it.
    /// `propagated_newest` is the IMU prediction a frame at the last IMU time starts from:
    /// on noise-free closed-form motion it matches the truth at that time (the attitude a
    /// body-frame network receives), and it equals the state `push_frame` then creates.
    #[test]
    fn propagated_newest_is_the_frame_prediction() {
        let tr = LissajousTrajectory::gentle();
        let t0 = 1.0;
        let imu = tr.imu(t0, t0 + 0.3, 1000.0);
        let scene = LandmarkScene::random_shell(500, tr.state(t0).p, 4.0, 12.0, 3);
        let mut est = Estimator::new(
            EstimatorConfig::default(),
            Extrinsics::from_isometry(&scene.imu_from_cam),
        );
        let s0 = tr.state(t0);
        let init = s0.frame_state(t0);
        est.initialize(init, &imu[0]).unwrap();
        assert!(
            est.propagated_newest().is_none(),
            "no IMU after the newest frame yet"
        );
        for s in &imu[1..=200] {
            est.push_imu(s).unwrap();
        }
        let t = imu[200].t_s;
        let pred = est.propagated_newest().unwrap();
        let truth = tr.state(t);
        assert!((pred.t - t).abs() < 1e-12);
        assert!(
            pred.q.angle_to(&truth.q) < 1e-5,
            "attitude {}",
            pred.q.angle_to(&truth.q)
        );
        assert!((pred.p - truth.p).norm() < 1e-4 && (pred.v - truth.v).norm() < 1e-4);
        let frame = scene.observe(t, &truth.p, &truth.q);
        est.push_frame(&frame, None).unwrap();
        // The solve moves the newest frame only by what the (exact) features say: the
        // prediction it started from is the one reported above.
        let after = est.frames().last().unwrap();
        assert!(after.q.angle_to(&pred.q) < 1e-4 && (after.p - pred.p).norm() < 1e-3);
    }

    /// Velocity information on the frame after slot 0 in the prior that MARGIN_OLD leaves,
    /// on the noise-free closed-form motion from `t0` (IMU from `t0 − history_s`, that part
    /// primed into the IMU history), frames every 50 ms without features. Just before the
    /// push that fills the window and slides, `attach` gives slot 0's NN entry (only when
    /// `nn` is set: without NN factors an entry builds no factor anyway).
    fn prior_velocity_information(
        nn: Option<NnFactorConfig>,
        t0: f64,
        history_s: f64,
        attach: impl Fn(&mut Estimator, &LissajousTrajectory) -> Option<NnEntry>,
    ) -> f64 {
        let tr = LissajousTrajectory::gentle();
        let imu = tr.imu(t0 - history_s, t0 + 1.0, 1000.0);
        let first = (history_s * 1000.0).round() as usize;
        let mut cfg = EstimatorConfig::default();
        cfg.solver.max_time_s = f64::INFINITY;
        cfg.nn = nn;
        let mut est = Estimator::new(
            cfg,
            Extrinsics::from_isometry(&crate::synthetic::forward_camera()),
        );
        if first > 0 {
            est.prime_imu_history(&imu[..first]);
        }
        let s0 = tr.state(t0);
        est.initialize(s0.frame_state(t0), &imu[first]).unwrap();
        for (k, s) in imu.iter().enumerate().skip(first + 1) {
            est.push_imu(s).unwrap();
            if (k - first).is_multiple_of(50) {
                let slides = est.frames().len() == est.config.window_size;
                if slides && nn.is_some() {
                    est.nn_meas[0] = attach(&mut est, &tr).into_iter().collect();
                }
                est.push_frame(
                    &CameraFrame {
                        t_s: s.t_s,
                        features: vec![],
                    },
                    None,
                )
                .unwrap();
                if slides {
                    break;
                }
            }
        }
        let prior = est.prior.as_ref().unwrap();
        let k = prior.index_of(0).unwrap();
        let h = prior.jacobian.transpose() * &prior.jacobian;
        (0..3)
            .map(|i| h[(k * FRAME_DIM + 6 + i, k * FRAME_DIM + 6 + i)])
            .sum::<f64>()
    }

    #[test]
    fn velocity_factor_enters_marginalization() {
        // A tight measurement of the true velocity on slot 0 (the paper's factor).
        let info_on_v = |nn| {
            prior_velocity_information(nn, 1.0, 0.0, |est, tr| {
                Some(NnEntry {
                    m: DisplacementMeasurement {
                        t_end: est.frames[0].t,
                        window_s: 1.0,
                        displacement_m: tr.state(est.frames[0].t).v,
                        variance_m2: Vector3::repeat(1e-4),
                        frame: MeasurementFrame::World,
                    },
                    anchor_t: est.frames[0].t,
                    before: None,
                    after: None,
                })
            })
        };
        let (with, without) = (info_on_v(Some(NnFactorConfig::paper())), info_on_v(None));
        // Measured: 3.77e4 vs 7.80e3 (the factor adds 1e4 per axis on slot 0, passed on through
        // the IMU factor); a factor left out of marginalization would give equal values.
        assert!(
            with > 3.0 * without,
            "velocity information with NN {with} vs without {without}"
        );
    }

    /// A 1.5-s blackout: the estimator keeps propagating with the IMU (no panic, no failure)
    /// and recovers when features return.
    #[test]
    fn blackout_propagates_with_imu_and_recovers() {
        let (pairs, _failures) = run(7.0, Some((3.0, 4.5)));
        let after: Vec<_> = pairs.iter().filter(|(e, _)| e.t > 6.0).collect();
        assert!(!after.is_empty());
        let err = after
            .iter()
            .map(|(e, t)| (e.p - t.p).norm())
            .fold(0.0, f64::max);
        eprintln!("blackout: max error after recovery {err}, failures {_failures}");
        assert!(err < 0.3, "error after recovery {err}");
        assert!(pairs.iter().all(|(e, _)| e.is_finite()));
    }

    /// Two NN measurements 6 m/s off the true velocity with σ = 1 cm (frames at 2.00 s and
    /// 2.05 s) run through [`run_with_nn`] with the mass-rejection check set to
    /// `mass_rejection_fraction`; returns the failure times and, over the frames after
    /// `after_s`, the largest velocity \[m/s\], position \[m\] and roll/pitch \[rad\] errors.
    fn biased_burst(mass_rejection_fraction: f64, after_s: f64) -> (Vec<f64>, f64, f64, f64) {
        let offset = Vector3::new(6.0, 0.0, 0.0);
        let (pairs, failures) = run_with_nn(
            9.0,
            None,
            Some(NnFactorConfig::paper()),
            mass_rejection_fraction,
            |t, truth| {
                (2.0..2.1).contains(&t).then(|| DisplacementMeasurement {
                    t_end: t,
                    window_s: 1.0,
                    displacement_m: (truth.v + offset) * 1.0,
                    variance_m2: Vector3::repeat(1e-4),
                    frame: MeasurementFrame::World,
                })
            },
        );
        let tilt = |e: &FrameState, t: &FrameState| {
            (e.q.inverse() * Vector3::z()).angle(&(t.q.inverse() * Vector3::z()))
        };
        let after: Vec<_> = pairs.iter().filter(|(e, _)| e.t > after_s).collect();
        assert!(!after.is_empty());
        let max = |f: &dyn Fn(&FrameState, &FrameState) -> f64| {
            after.iter().map(|(e, t)| f(e, t)).fold(0.0, f64::max)
        };
        let dv = max(&|e, t| (e.v - t.v).norm());
        let dp = max(&|e, t| (e.p - t.p).norm());
        let dtilt = max(&tilt);
        eprintln!(
            "biased NN (mass rejection {mass_rejection_fraction}): failures at {failures:?}; \
             after {after_s} s: dv {dv} dp {dp} tilt {dtilt}"
        );
        (failures, dv, dp, dtilt)
    }

    /// The burst's solves are refused. Each pulls the window ≈ 4 m/s and 0.5 rad off the camera,
    /// so more than half of the landmarks fail outlier rejection; the check undoes the solve
    /// and resets the window with its tracks kept. Asserted: one failure per biased frame, no
    /// other, and the estimate never more than 1 cm, 1 cm/s, 1 mrad off. Measured: failures at
    /// 2.00 s and 2.05 s, errors from 2 s on ≤ 1.5e-4 m/s, 1.5e-4 m, 1.5e-5 rad. With the solve
    /// kept (the check resetting around the solved state) the window fails at every second or
    /// third frame until 6.3 s and stays 0.55 rad off, the velocity error growing to 50 m/s.
    #[test]
    fn biased_nn_solves_are_undone_by_the_mass_rejection_check() {
        let (failures, dv, dp, dtilt) = biased_burst(0.5, 0.0);
        assert!(
            failures.len() == 2 && failures.iter().all(|t| (2.0..2.1).contains(t)),
            "failures at {failures:?}"
        );
        assert!(
            dv < 0.01 && dp < 0.01 && dtilt < 1e-3,
            "velocity error {dv} m/s, tilt {dtilt} rad, position {dp} m"
        );
    }

    /// A failure is not absorbing. With the mass-rejection check off, the same burst drives
    /// the accelerometer bias past its bound at 2.05 s. The reset (state prior instead of the
    /// marginalization prior, biases back to the initial ones, NN measurements dropped) lets
    /// the visual-inertial window find the truth again. Asserted: a failure, none after 3 s,
    /// and after 8 s errors below 0.1 m/s, 0.05 rad roll/pitch and 0.3 m. Measured: one
    /// failure (2.05 s); the velocity error peaks at 2.7 m/s and is below 5 cm/s from 7.6 s on
    /// (after 8 s: ≤ 0.048 m/s, ≤ 0.038 rad, ≤ 0.143 m).
    /// Without the reset (prior and NN measurements kept, depths dropped) the same run fails
    /// at every frame from 2.05 s to 2.6 s and again from 8.6 s, with a velocity error of
    /// 17–22 m/s after 8 s.
    #[test]
    fn failure_from_biased_nn_measurements_recovers() {
        let (failures, dv, dp, dtilt) = biased_burst(f64::INFINITY, 8.0);
        assert!(
            !failures.is_empty(),
            "the biased measurements forced no failure"
        );
        assert!(
            failures.iter().all(|&t| t < 3.0),
            "failures after the reset: {failures:?}"
        );
        assert!(
            dv < 0.1 && dtilt < 0.05 && dp < 0.3,
            "after 8 s: velocity error {dv} m/s, tilt {dtilt} rad, position {dp} m"
        );
    }

    /// The innovation gate against hand-computed Mahalanobis distances: predicted velocity
    /// (1, 0, 0) m/s, σ_d = 0.1 m over 1 s (Paper scaling, so σ_v = 0.1 m/s). A measurement
    /// 0.2 m/s off gives d² = 4 ≤ 7.81 (kept), 0.3 m/s off gives d² = 9 > 7.81 (dropped); with a
    /// variance scale of 4 (σ_v = 0.2 m/s) the 0.3-m/s one gives 2.25 (kept). The measurement
    /// is rotated by R_W→SLAM before the test: 90° about z maps d = (0, −1, 0) to (1, 0, 0).
    #[test]
    fn nn_gate_uses_the_rotated_measurement_and_its_variance() {
        let m = |d: Vector3<f64>| NnEntry {
            m: DisplacementMeasurement {
                t_end: 1.0,
                window_s: 1.0,
                displacement_m: d,
                variance_m2: Vector3::repeat(0.01),
                frame: MeasurementFrame::World,
            },
            anchor_t: 1.0,
            before: None,
            after: None,
        };
        let predicted = FrameState {
            v: Vector3::new(1.0, 0.0, 0.0),
            ..FrameState::identity(1.0)
        };
        let cfg = |gate: Option<f64>, scale: f64| EstimatorConfig {
            nn: Some(NnFactorConfig {
                variance_scale: scale,
                gate_chi2: gate,
                ..NnFactorConfig::paper()
            }),
            ..EstimatorConfig::default()
        };
        let ext = Extrinsics::from_isometry(&nalgebra::Isometry3::identity());
        let mut est = Estimator::new(cfg(Some(CHI2_3DOF_95), 1.0), ext);
        assert!(est.passes_nn_gate(&predicted, &m(Vector3::new(1.2, 0.0, 0.0))));
        assert!(!est.passes_nn_gate(&predicted, &m(Vector3::new(1.3, 0.0, 0.0))));
        assert!(!est.passes_nn_gate(&predicted, &m(Vector3::new(1.0, 0.0, 0.3))));
        assert_eq!(est.nn_gated, 2);
        est.r_slam_world =
            nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2)
                .into_inner();
        assert!(est.passes_nn_gate(&predicted, &m(Vector3::new(0.0, -1.0, 0.0))));
        assert!(!est.passes_nn_gate(&predicted, &m(Vector3::new(1.0, 0.0, 0.0))));
        let mut loose = Estimator::new(cfg(Some(CHI2_3DOF_95), 4.0), ext);
        assert!(loose.passes_nn_gate(&predicted, &m(Vector3::new(1.3, 0.0, 0.0))));
        // Without a gate (the default) every measurement passes.
        let mut off = Estimator::new(cfg(None, 1.0), ext);
        assert!(off.passes_nn_gate(&predicted, &m(Vector3::new(50.0, 0.0, 0.0))));
        assert_eq!(off.nn_gated, 0);
        assert_eq!(NnFactorConfig::default().gate_chi2, None);
    }
    /// Exact window displacements `p(t) − p(t − 1 s)` of analytic motion (σ = 1 cm) at 10 Hz:
    /// through the displacement factor the estimate stays on the truth, in the world frame
    /// (R_W→SLAM = I here) and in the body frame; through the paper's velocity factor the same
    /// measurements drag the velocity off, because on this motion the mean velocity of the
    /// last second differs from `v_i` by up to ≈ 1 m/s. The last check is what makes the first
    /// two meaningful: the measurements carry information the factor must model correctly.
    #[test]
    fn exact_displacements_keep_the_estimate_on_the_truth() {
        let tr = LissajousTrajectory::gentle();
        let meas = |frame: MeasurementFrame| {
            let tr = tr.clone();
            move |t: f64, truth: &crate::synthetic::TruthState| {
                let k = (t * 1000.0).round() as i64;
                (t >= 2.0 && k % 100 == 0).then(|| {
                    let d = truth.p - tr.state(t - 1.0).p;
                    DisplacementMeasurement {
                        t_end: t,
                        window_s: 1.0,
                        displacement_m: match frame {
                            MeasurementFrame::World => d,
                            MeasurementFrame::Body => truth.q.inverse() * d,
                        },
                        variance_m2: Vector3::repeat(1e-4),
                        frame,
                    }
                })
            }
        };
        let errors = |nn: NnFactorConfig, frame: MeasurementFrame| {
            let (pairs, failures) = run_with_nn(6.0, None, Some(nn), 0.5, meas(frame));
            let after: Vec<_> = pairs.iter().filter(|(e, _)| e.t >= 2.0).collect();
            let dv = after
                .iter()
                .map(|(e, t)| (e.v - t.v).norm())
                .fold(0.0, f64::max);
            let dp = after
                .iter()
                .map(|(e, t)| (e.p - t.p).norm())
                .fold(0.0, f64::max);
            (dv, dp, failures.len())
        };
        for frame in [MeasurementFrame::World, MeasurementFrame::Body] {
            let (dv, dp, failures) = errors(NnFactorConfig::displacement(), frame);
            eprintln!("displacement factor, {frame:?}: dv {dv} dp {dp} failures {failures}");
            assert!(
                dv < 0.03 && dp < 0.03 && failures == 0,
                "{frame:?}: dv {dv} dp {dp}"
            );
        }
        let (dv, dp, failures) = errors(NnFactorConfig::paper(), MeasurementFrame::World);
        eprintln!("paper velocity factor: dv {dv} dp {dp} failures {failures}");
        assert!(dv > 0.2 || failures > 0, "paper factor: dv {dv} dp {dp}");
    }

    /// The displacement factor of the oldest frame enters the MARGIN_OLD marginalization: the
    /// prior it leaves carries more velocity information on the next frame than without it.
    #[test]
    fn displacement_factor_enters_marginalization() {
        // Start at 2 s with the second before it in the IMU history; slot 0 gets the exact
        // window displacement.
        let info_on_v = |nn| {
            prior_velocity_information(nn, 2.0, 1.0, |est, tr| {
                let x0 = est.frames[0];
                let m = DisplacementMeasurement {
                    t_end: x0.t,
                    window_s: 1.0,
                    displacement_m: tr.state(x0.t).p - tr.state(x0.t - 1.0).p,
                    variance_m2: Vector3::repeat(1e-4),
                    frame: MeasurementFrame::World,
                };
                Some(est.nn_entry(m, &x0).expect("IMU covers it"))
            })
        };
        // One measurement, weighted by its own σ (no correlation inflation).
        let nn = NnFactorConfig {
            correlation_inflation: 1.0,
            ..NnFactorConfig::displacement()
        };
        let (with, without) = (info_on_v(Some(nn)), info_on_v(None));
        eprintln!("velocity information with the displacement factor {with}, without {without}");
        assert!(
            with > 3.0 * without,
            "velocity information with NN {with} vs without {without}"
        );
    }

    /// The innovation gate for the displacement factor: the squared Mahalanobis distance of
    /// the predicted window displacement under `σ²_NN` (IMU covariance off: hand-computable).
    /// At rest (predicted displacement 0), σ = 0.1 m: 0.2 m off gives 4 (kept), 0.3 m gives 9
    /// (dropped).
    #[test]
    fn displacement_gate_uses_the_window_prediction() {
        let cfg = EstimatorConfig {
            nn: Some(NnFactorConfig {
                gate_chi2: Some(CHI2_3DOF_95),
                window_imu_covariance: false,
                correlation_inflation: 1.0,
                ..NnFactorConfig::displacement()
            }),
            ..EstimatorConfig::default()
        };
        let ext = Extrinsics::from_isometry(&nalgebra::Isometry3::identity());
        let mut est = Estimator::new(cfg, ext);
        let rest: Vec<ImuSample> = (0..=1000)
            .map(|k| ImuSample {
                t_s: 1.0 + k as f64 * 1e-3,
                gyro_rad_s: Vector3::zeros(),
                acc_m_s2: Vector3::new(0.0, 0.0, icd_data::GRAVITY_M_S2),
            })
            .collect();
        est.prime_imu_history(&rest);
        let x = FrameState::identity(2.0);
        for (d, frame, pass) in [
            (Vector3::new(0.2, 0.0, 0.0), MeasurementFrame::World, true),
            (Vector3::new(0.0, 0.3, 0.0), MeasurementFrame::World, false),
            (Vector3::new(0.0, 0.0, 0.2), MeasurementFrame::Body, true),
            (Vector3::new(0.3, 0.0, 0.0), MeasurementFrame::Body, false),
        ] {
            let m = DisplacementMeasurement {
                t_end: 2.0,
                window_s: 1.0,
                displacement_m: d,
                variance_m2: Vector3::repeat(0.01),
                frame,
            };
            let e = est.nn_entry(m, &x).expect("history covers the window");
            assert_eq!(est.passes_nn_gate(&x, &e), pass, "{d} {frame:?}");
        }
        assert_eq!(est.nn_gated, 2);
        // A window the history does not cover is dropped and counted.
        let early = DisplacementMeasurement {
            t_end: 1.5,
            window_s: 1.0,
            displacement_m: Vector3::zeros(),
            variance_m2: Vector3::repeat(0.01),
            frame: MeasurementFrame::Body,
        };
        assert!(est.nn_entry(early, &FrameState::identity(1.5)).is_none());
        assert_eq!(est.nn_no_imu, 1);
    }
}
