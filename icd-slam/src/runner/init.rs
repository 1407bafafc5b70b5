//! How a run's window starts and restarts: from ground truth or from the visual-inertial
//! initializer, at the first frame and after an estimator failure.
//!
//! Owns the initializer's sliding frame buffer ([`InitBuffer`], VINS `initialStructure` /
//! `visualInitialAlign` retried at every frame until accepted), the start of the window
//! ([`start_window`]: the first frame inside the IMU and ground-truth span, the initial state
//! and the cursor after it), the gauge move of a re-initialized state into the estimate's
//! world ([`align_to_estimate`]) and the ground-truth state at a time. It must not run the
//! estimator's window (`frames` does) or write files.

use super::RunContext;
use super::config::{INIT_MAX_REPROJECTION_RMS_PX, RunConfig};
use super::imu::ImuCursor;
use super::summary::InitSummary;
use crate::SlamError;
use crate::estimator::{ACC_BIAS_BOUND_M_S2, EstimatorConfig, GYR_BIAS_BOUND_RAD_S};
use crate::factors::projection::Extrinsics;
use crate::initialization::{
    InitOptions, InitResult, RefineOptions, closed_form_init_with, refine_bundle_adjustment,
};
use crate::preintegration::{ImuNoise, Preintegration};
use crate::state::FrameState;
use icd_data::{CameraFrame, ImuSample, PoseSample, Sequence, interpolate_pose};
use nalgebra::{UnitQuaternion, Vector3};

/// The closed-form visual-inertial initializer over a sliding frame buffer
/// (`RunConfig::init_window_s`), fed frame by frame and retried at every frame until one
/// attempt is accepted (VINS `initialStructure` / `visualInitialAlign` at the start of a run).
pub(super) struct InitBuffer {
    frames: Vec<CameraFrame>,
    /// `pre[k]` integrates from `frames[k]` to `frames[k + 1]` at zero biases.
    pre: Vec<Preintegration>,
    /// The IMU sample at the newest frame's time.
    pub(super) last: ImuSample,
    /// Closed-form attempts so far.
    pub(super) attempts: usize,
    /// Why the last attempt was rejected.
    pub(super) error: String,
    noise: ImuNoise,
    opts: InitOptions,
    refine: Option<RefineOptions>,
    window_s: f64,
    ext: Extrinsics,
    fx: f64,
}

/// An accepted initialization: the closed form, the (refined) states over the buffer and the
/// RMS reprojection error on the normalised plane (NaN without refinement).
pub(super) struct AcceptedInit {
    pub(super) result: InitResult,
    pub(super) states: Vec<FrameState>,
    pub(super) rms: f64,
}

impl InitBuffer {
    pub(super) fn new(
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
    pub(super) fn newest_t(&self) -> f64 {
        self.frames.last().map_or(f64::NEG_INFINITY, |f| f.t_s)
    }

    /// Adds frame `f` with the IMU samples since the previous frame (the last one at `f.t_s`)
    /// and attempts the initialization once the buffer spans 80 % of the window.
    pub(super) fn push(
        &mut self,
        f: CameraFrame,
        samples: &[ImuSample],
    ) -> Result<Option<AcceptedInit>, SlamError> {
        self.add(f, samples)?;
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

    /// Adds frame `f` as [`Self::push`] does, without attempting the initialization (a buffer
    /// refilled from past frames attempts only at the newest).
    pub(super) fn add(&mut self, f: CameraFrame, samples: &[ImuSample]) -> Result<(), SlamError> {
        let zero = nalgebra::Vector3::zeros();
        let p = Preintegration::over(
            std::iter::once(&self.last).chain(samples),
            zero,
            zero,
            self.noise,
        )?;
        self.last = *samples
            .last()
            .ok_or_else(|| SlamError::Input("frame interval without IMU samples".into()))?;
        self.frames.push(f);
        self.pre.push(p);
        while self.frames.len() > 2 && self.newest_t() - self.frames[1].t_s >= self.window_s {
            self.frames.remove(0);
            self.pre.remove(0);
        }
        Ok(())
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
pub(super) fn align_to_estimate(init: &FrameState, estimate: &FrameState) -> FrameState {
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

/// The initializer's newest state `last` moved into the estimate's world by the pose
/// published at its first state's time: position and yaw from `published` at `first`
/// ([`align_to_estimate`]), carried to `last` by the initializer's own motion; roll, pitch,
/// velocity and biases the initializer's.
pub(super) fn carry_from_published(
    first: &FrameState,
    last: &FrameState,
    published: &PoseSample,
) -> FrameState {
    let at_first = align_to_estimate(
        first,
        &FrameState {
            t: published.t_s,
            p: published.position_m,
            q: published.orientation,
            ..*first
        },
    );
    let r = at_first.q * first.q.inverse();
    FrameState {
        t: last.t,
        p: at_first.p + r * (last.p - first.p),
        q: r * last.q,
        v: r * last.v,
        ba: last.ba,
        bg: last.bg,
    }
}

/// Ground-truth state at `t`: interpolated pose, velocity by central differences (±5 ms).
pub(super) fn groundtruth_state(gt: &[PoseSample], t: f64) -> Option<FrameState> {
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

/// The window's start: its first state, the IMU sample at that time, the cursor after it and
/// the index of the frame it starts at.
pub(super) struct Start<'a> {
    pub(super) state: FrameState,
    pub(super) imu_at: ImuSample,
    pub(super) cursor: ImuCursor<'a>,
    pub(super) frame_idx: usize,
    /// What the initializer did (`None` with `init_from_groundtruth`).
    pub(super) summary: Option<InitSummary>,
}

/// The first frame inside the IMU (and, for ground-truth init, GT) span, and the state the
/// window starts from there: ground truth, or the closed-form visual-inertial initializer over
/// a sliding buffer of frames, retried at every frame until it succeeds.
pub(super) fn start_window<'a>(
    run: &RunContext<'_>,
    imu: &'a [ImuSample],
    ecfg: &EstimatorConfig,
) -> Result<Start<'a>, SlamError> {
    let (seq, cfg, frames, tl) = (run.seq, run.cfg, run.frames, &run.timeline);
    let mut frame_idx = 0usize;
    while frame_idx < frames.len() {
        let t = frames[frame_idx].t_s + tl.shift;
        let gt_ok = !cfg.init_from_groundtruth || groundtruth_state(&seq.groundtruth, t).is_some();
        if t > tl.t_start && t < tl.t_end && gt_ok {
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
    let t_first = frames[frame_idx].t_s + tl.shift;
    let (mut cursor, s_first) = ImuCursor::start(imu, t_first)
        .ok_or_else(|| SlamError::Input("first frame outside the IMU span".into()))?;
    if cfg.init_from_groundtruth {
        return Ok(Start {
            state: groundtruth_state(&seq.groundtruth, t_first).expect("checked above"),
            imu_at: s_first,
            cursor,
            frame_idx,
            summary: None,
        });
    }
    let fx = run.camera.fx;
    let mut vi = InitBuffer::new(
        tl.camera_frame(&frames[frame_idx]),
        s_first,
        cfg,
        ecfg,
        &run.ext,
        fx,
    );
    loop {
        frame_idx += 1;
        if frame_idx >= frames.len() {
            return Err(SlamError::NotInitialized(format!(
                "initialization never succeeded on {}: {}",
                seq.name, vi.error
            )));
        }
        let f = tl.camera_frame(&frames[frame_idx]);
        if f.t_s <= vi.newest_t() + 1e-6 {
            continue;
        }
        let Some(samples) = cursor.advance(f.t_s) else {
            return Err(SlamError::NotInitialized(format!(
                "initialization never succeeded on {} before the IMU ended: {}",
                seq.name, vi.error
            )));
        };
        if let Some(acc) = vi.push(f, &samples)? {
            let last = *acc.states.last().expect("≥ 4 states");
            let summary = InitSummary {
                t_s: last.t,
                attempts: vi.attempts,
                features: acc.result.features_used,
                observations: acc.result.observations_used,
                observations_rejected: acc.result.observations_rejected,
                linear_gravity_norm_m_s2: acc.result.linear_gravity_norm,
                velocity_m_s: last.v.into(),
                gyro_bias_rad_s: last.bg.into(),
                accel_bias_m_s2: last.ba.into(),
                reprojection_rms_px: acc.rms * fx,
            };
            if std::env::var_os("ICD_SLAM_TRACE").is_some() {
                trace_init(seq, &acc, fx);
            }
            return Ok(Start {
                state: last,
                imu_at: vi.last,
                cursor,
                frame_idx,
                summary: Some(summary),
            });
        }
    }
}

/// `ICD_SLAM_TRACE`: the accepted initialization's tilt and body-velocity errors against
/// ground truth, before and after refinement (diagnostics only; not in any output file).
fn trace_init(seq: &Sequence, acc: &AcceptedInit, fx: f64) {
    let (r, states, rms) = (&acc.result, &acc.states, acc.rms);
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
            rms * fx,
            states.last().unwrap().bg.as_slice(),
            states.last().unwrap().ba.as_slice()
        );
    }
}
