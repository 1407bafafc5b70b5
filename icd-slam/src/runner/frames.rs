//! The run's loop over camera frames once the window has started.
//!
//! Owns what changes from frame to frame: the IMU interval pushed into the estimator, the NN /
//! oracle query schedule (the network rate, only inside the active interval, only once the
//! frame alignment holds and, after a re-initialization, once the window is
//! `procrustes_frames` old), the re-initialization after a failure (VINS `clearState` →
//! `initialStructure`), the newest-frame trajectory, the paper's NN position track and the
//! per-frame statistics; and at the end, the run's summary. It must not start the window
//! (`init` does), decide settings (`config` does) or write files.

use super::imu::ImuCursor;
use super::init::{InitBuffer, align_to_estimate, carry_from_published};
use super::summary::{FrameStats, InitSummary, RunFault, RunSummary, median, percentile};
use super::{NnAnchoring, NnSetup, ReinitFrom, RunContext, RunOutput};
use crate::SlamError;
use crate::anchoring::{Anchor, NnPositionTrack};
use crate::ape::ape;
use crate::estimator::{Estimator, FrameReport};
use crate::measurement::alignment::FrameAlignment;
use crate::measurement::{DisplacementMeasurement, MeasurementFrame, VelocityMeasurementSource};
use crate::state::FrameState;
use icd_data::{CameraFrame, ImuSample, PoseSample, interpolate_pose};
use nalgebra::Matrix3;
use std::collections::VecDeque;
use std::time::Instant;

/// What one frame did to the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Step {
    /// The frame is not after the newest estimate: skipped.
    Skipped,
    Processed,
    /// Past the IMU log: the run ends.
    End,
}

/// A fault waiting for the re-initialization it forced.
#[derive(Debug, Clone, Copy)]
struct Untrusted {
    /// Index into `WindowRun::faults`.
    fault: usize,
    /// When recovery becomes possible (an IMU gap's end, else the fault itself) \[s, log clock\].
    recover_from_s: f64,
    /// The estimator integrated across an IMU gap: its newest state is no gauge.
    across_gap: bool,
}

/// The run's state between frames.
pub(super) struct WindowRun {
    /// Time of the window's first state.
    t0: f64,
    trajectory: Vec<PoseSample>,
    nn_track: NnPositionTrack,
    nn_trajectory: Vec<PoseSample>,
    stats: FrameStats,
    processed: usize,
    nn_count: usize,
    imu_rejected: usize,
    reinitialized_at_s: Vec<f64>,
    alignment: FrameAlignment,
    last_nn_t: f64,
    reinit: Option<InitBuffer>,
    /// The last `init_window_s` of frames with their IMU intervals: a re-initialization starts
    /// from them instead of waiting for new ones (the camera data before a failure is sound;
    /// what failed is the window's state).
    recent: VecDeque<(CameraFrame, Vec<ImuSample>)>,
    /// As after the first initialization, NN measurements enter a re-initialized window only
    /// once it is `procrustes_frames` old.
    nn_resume_at: usize,
    /// The prior σ that starts a re-initialized window (`EstimatorConfig::rough_prior_sigma`).
    vi_prior: ([f64; 5], f64),
    /// The IMU log's gaps over `max_imu_gap_s`: `(last sample before, first after)` \[s\].
    imu_gaps: Vec<(f64, f64)>,
    /// Time of the last frame handled (processed or skipped in a gap).
    last_t: f64,
    faults: Vec<RunFault>,
    /// Set by a fault until the re-initialization it forced is accepted: the estimate is not
    /// written meanwhile.
    untrusted: Option<Untrusted>,
    frames_without_imu: usize,
    frames_withheld: usize,
    /// IMU samples dropped as saturated before the run.
    imu_saturated: usize,
    trace: bool,
}

impl WindowRun {
    /// A run whose window starts at `init`; `imu_rejected` samples were dropped before it;
    /// `imu` is the log, whose gaps over `max_imu_gap_s` are faults.
    pub(super) fn new(
        run: &RunContext<'_>,
        init: &FrameState,
        setup: &NnSetup,
        imu: (&[ImuSample], usize, usize),
        vi_prior: ([f64; 5], f64),
    ) -> Self {
        let (samples, imu_rejected, imu_saturated) = imu;
        let imu_gaps = samples
            .windows(2)
            .filter(|w| w[1].t_s - w[0].t_s > run.cfg.max_imu_gap_s)
            .map(|w| (w[0].t_s, w[1].t_s))
            .collect();
        Self {
            t0: init.t,
            trajectory: vec![PoseSample {
                t_s: init.t,
                position_m: init.p,
                orientation: init.q,
            }],
            nn_track: NnPositionTrack::default(),
            nn_trajectory: Vec::new(),
            stats: FrameStats::default(),
            processed: 0,
            nn_count: 0,
            imu_rejected,
            reinitialized_at_s: Vec::new(),
            alignment: FrameAlignment::new(setup.frame, run.cfg.procrustes_frames)
                .with_fit(run.cfg.world_alignment()),
            last_nn_t: f64::NEG_INFINITY,
            reinit: None,
            recent: VecDeque::new(),
            nn_resume_at: 0,
            vi_prior,
            imu_gaps,
            last_t: init.t,
            faults: Vec::new(),
            untrusted: None,
            frames_without_imu: 0,
            frames_withheld: 0,
            imu_saturated,
            trace: std::env::var_os("ICD_SLAM_TRACE").is_some(),
        }
    }

    /// The IMU gap this frame's interval `(last_t, t]` meets: `Some(true)` when `t` is inside
    /// it (no IMU covers the frame), `Some(false)` for the first frame after it.
    fn gap_at(&self, t: f64) -> Option<(f64, f64, bool)> {
        self.imu_gaps
            .iter()
            .find(|(a, b)| *b > self.last_t && *a < t)
            .map(|&(a, b)| (a, b, t < b))
    }

    /// Records a fault that started at `t` and withholds the estimate until the
    /// re-initialization it forces; recovery is counted from `recover_from_s`.
    fn fault(
        &mut self,
        run: &RunContext<'_>,
        kind: &'static str,
        (t, recover_from_s): (f64, f64),
        detail: String,
    ) {
        self.faults.push(RunFault {
            kind,
            t_s: t - run.timeline.t_start,
            detail,
            recovered_after_s: None,
        });
        self.untrusted = Some(Untrusted {
            fault: self.faults.len() - 1,
            recover_from_s,
            across_gap: kind == "imu_gap",
        });
    }

    /// Processes one camera frame: its IMU interval, its NN measurement, the window update,
    /// the re-initialization, the trajectory, the NN track and the frame alignment.
    pub(super) fn step(
        &mut self,
        run: &RunContext<'_>,
        est: &mut Estimator,
        cursor: &mut ImuCursor<'_>,
        source: &mut Option<&mut dyn VelocityMeasurementSource>,
        frame: &CameraFrame,
    ) -> Result<Step, SlamError> {
        let t = frame.t_s + run.timeline.shift;
        if t <= self.trajectory.last().map_or(self.t0, |p| p.t_s) + 1e-6 {
            return Ok(Step::Skipped);
        }
        if t >= run.timeline.t_end {
            return Ok(Step::End);
        }
        let Some(samples) = cursor.advance(t) else {
            return Ok(Step::End);
        };
        let mut forced = false;
        if let Some((a, b, inside)) = self.gap_at(t) {
            self.last_t = t;
            if inside {
                self.frames_without_imu += 1;
                return Ok(Step::Skipped);
            }
            // Counted from the gap's end: the first moment recovery is possible.
            self.fault(
                run,
                "imu_gap",
                (a, b),
                format!(
                    "no IMU samples for {:.3} s (over {} s): frames inside skipped, window re-initialized from the frames after it",
                    b - a,
                    run.cfg.max_imu_gap_s
                ),
            );
            // The frames before the gap cannot be joined to those after it by the IMU.
            self.recent.clear();
            self.reinit = None;
            forced = true;
        }
        self.last_t = t;
        for smp in &samples {
            // A corrupt sample (NaN, repeated stamp) is skipped and counted; the interval is
            // integrated from the neighbouring samples.
            if let Err(e) = est.push_imu(smp) {
                self.imu_rejected += 1;
                if !matches!(e, SlamError::BadImu(_)) {
                    return Err(e);
                }
            }
        }
        let f = run.timeline.camera_frame(frame);
        let nn = self.query_nn(run, est, source, t);
        let nn_for_track = nn.filter(|_| run.cfg.nn_anchoring == NnAnchoring::Record);
        let rep = est.push_frame(&f, nn)?;
        let origin = self.trajectory[0].position_m;
        let newest = *est.newest().expect("initialized");
        let distance = (newest.p - origin).norm();
        if !(distance <= run.cfg.divergence_bound_m) && self.untrusted.is_none() {
            self.fault(
                run,
                "divergence",
                (t, t),
                format!(
                    "the estimate is {distance:.3e} m from the first one (bound {} m): not written, window re-initialized",
                    run.cfg.divergence_bound_m
                ),
            );
            forced = true;
        }
        self.reinitialize(run, est, &f, &samples, &rep, t, forced)?;
        self.processed += 1;
        self.stats.record(&rep, t);
        let newest = *est.newest().expect("initialized");
        if self.trace && (t - run.timeline.t_start).fract() < 1.0 / 30.0 {
            eprintln!(
                "trace t={:.2} ba={:.3?} bg={:.4?} features={} landmarks={} outliers={} kf={} failures so far={}",
                t - run.timeline.t_start,
                newest.ba.as_slice(),
                newest.bg.as_slice(),
                rep.features_in_frame,
                rep.landmarks_optimized,
                rep.outliers_removed,
                rep.keyframe,
                self.stats.failure_messages.len()
            );
        }
        if self.untrusted.is_some() {
            self.frames_withheld += 1;
            return Ok(Step::Processed);
        }
        self.trajectory.push(PoseSample {
            t_s: t,
            position_m: newest.p,
            orientation: newest.q,
        });
        if let Some(m) = nn_for_track {
            self.extend_nn_track(est, &newest, &m);
        }
        // Procrustes alignment of the NN frame (ground-truth world) to the SLAM world.
        if let Some(r) = self.alignment.observe(self.processed, &newest.q, || {
            interpolate_pose(&run.seq.groundtruth, t)
        }) {
            est.r_slam_world = r;
        }
        Ok(Step::Processed)
    }

    /// The NN measurement of the frame at `t`, when the schedule asks for one: the source is
    /// aligned, `t` inside the active interval, one period since the last measurement, and
    /// the window old enough after a re-initialization.
    fn query_nn(
        &mut self,
        run: &RunContext<'_>,
        est: &Estimator,
        source: &mut Option<&mut dyn VelocityMeasurementSource>,
        t: f64,
    ) -> Option<DisplacementMeasurement> {
        match (source, self.alignment.is_aligned()) {
            (Some(src), true)
                if t <= run.timeline.nn_active.1
                    && t - self.last_nn_t >= 1.0 / run.cfg.nn_rate_hz - 1e-6
                    && self.processed >= self.nn_resume_at =>
            {
                // The attitude the frame will start from: what a body-frame network takes as
                // its gravity reference (no ground truth).
                let m = match est.propagated_newest() {
                    Some(pred) => src.measurement_at_attitude(t, &pred.q),
                    None => src.measurement(t),
                };
                if m.is_some() {
                    self.last_nn_t = t;
                    self.nn_count += 1;
                }
                m
            }
            _ => None,
        }
    }

    /// Re-initialization after a failure (VINS `clearState` → `initialStructure`): the
    /// initializer runs on the last `init_window_s` of frames up to the failed one and on the
    /// frames after it, while the estimator goes on from its reset window; once accepted, its
    /// state restarts the window. Deviation from VINS, which collects new frames only: the
    /// frames before a failure are sound camera data (what failed is the window's state), and
    /// waiting for two new seconds left a burst of bad NN measurements 3 s to corrupt the
    /// window (icd-slam tests/sim.rs, the biased-burst test).
    /// `forced`: a fault (IMU gap, divergence) asks for it whatever the solve reported.
    #[allow(clippy::too_many_arguments)]
    fn reinitialize(
        &mut self,
        run: &RunContext<'_>,
        est: &mut Estimator,
        f: &CameraFrame,
        samples: &[ImuSample],
        rep: &FrameReport,
        t: f64,
        forced: bool,
    ) -> Result<(), SlamError> {
        let recent_frames = run.cfg.reinit_from == ReinitFrom::RecentFrames;
        if recent_frames {
            self.recent.push_back((f.clone(), samples.to_vec()));
            while self
                .recent
                .front()
                .is_some_and(|(g, _)| g.t_s < f.t_s - run.cfg.init_window_s)
            {
                self.recent.pop_front();
            }
        }
        let accepted = if let Some(vi) = self.reinit.as_mut() {
            vi.push(f.clone(), samples)?
        } else if rep.failure.is_some() || forced {
            // The buffer starts at this frame (NewFrames) or at the oldest recent one, and only
            // the newest of several attempts.
            let mut frames: Vec<_> = if recent_frames {
                std::mem::take(&mut self.recent).into_iter().collect()
            } else {
                vec![(f.clone(), samples.to_vec())]
            };
            let newest = if frames.len() > 1 { frames.pop() } else { None };
            let mut frames = frames.into_iter();
            let (first, first_samples) = frames.next().expect("holds this frame");
            let at_t = *first_samples
                .last()
                .expect("advance returns the frame sample");
            let mut vi =
                InitBuffer::new(first, at_t, run.cfg, &est.config, &run.ext, run.camera.fx);
            for (g, smp) in frames {
                vi.add(g, &smp)?;
            }
            let accepted = match newest {
                Some((g, smp)) => vi.push(g, &smp)?,
                None => None,
            };
            self.reinit = Some(vi);
            accepted
        } else {
            None
        };
        if let Some(acc) = accepted {
            let vi = self.reinit.take().expect("set above");
            let newest = *est.newest().expect("initialized");
            let last = acc.states.last().expect("≥ 4 states");
            // Position and yaw (the gauge the initializer cannot know) from what was published
            // at the buffer's first frame, before the failure took hold; the newest estimate
            // is the failed one.
            let first = &acc.states[0];
            let before = self
                .trajectory
                .iter()
                .rev()
                .find(|p| recent_frames && (p.t_s - first.t).abs() <= 1e-6);
            // After a fault the newest estimate may be the broken one (it integrated across an
            // IMU gap, or left the bound): the gauge then comes from the last pose written.
            let bound = run.cfg.divergence_bound_m;
            let broken = self.untrusted.is_some_and(|u| u.across_gap)
                || !((newest.p - self.trajectory[0].position_m).norm() <= bound);
            let anchor = match self.trajectory.last() {
                Some(p) if broken => FrameState {
                    p: p.position_m,
                    q: p.orientation,
                    ..newest
                },
                _ => newest,
            };
            let state = match before {
                Some(p) => carry_from_published(first, last, p),
                None => align_to_estimate(last, &anchor),
            };
            let (sigma, tilt) = &self.vi_prior;
            est.initialize_with_prior(state, &vi.last, sigma, *tilt)?;
            self.reinitialized_at_s.push(t);
            self.nn_resume_at = self.processed + 1 + run.cfg.procrustes_frames;
            if let Some(u) = self.untrusted.take() {
                self.faults[u.fault].recovered_after_s = Some(t - u.recover_from_s);
            }
        }
        Ok(())
    }

    /// The paper's NN position track: measurement `m` chained onto the published trajectory.
    fn extend_nn_track(
        &mut self,
        est: &Estimator,
        newest: &FrameState,
        m: &DisplacementMeasurement,
    ) {
        // Bootstrap anchors come from what SLAM published at `t − Δt` (the real-time
        // trajectory), not from the current window's re-estimate.
        let trajectory = &self.trajectory;
        let slam = |u: f64| interpolate_pose(trajectory, u).map(|p| p.position_m);
        // A body-frame displacement enters the track through the estimate's attitude at the
        // window's end (no ground-truth world to map).
        let (d, r) = match m.frame {
            MeasurementFrame::World => (m.displacement_m, est.r_slam_world),
            MeasurementFrame::Body => (newest.q * m.displacement_m, Matrix3::identity()),
        };
        if let Some(s) = self.nn_track.push(m.t_end, m.window_s, &d, &r, slam) {
            self.nn_trajectory.push(PoseSample {
                t_s: s.t_s,
                position_m: s.position_m,
                orientation: newest.q,
            });
        }
    }

    /// The run's trajectory, NN track and summary; `wall` started with the run.
    pub(super) fn finish(
        self,
        run: &RunContext<'_>,
        est: &Estimator,
        setup: NnSetup,
        init: Option<InitSummary>,
        wall: Instant,
    ) -> RunOutput {
        let (seq, cfg) = (run.seq, run.cfg);
        let mut st = self.stats;
        let duration_s = self.trajectory.last().map_or(0.0, |p| p.t_s) - self.t0;
        let wall_s = wall.elapsed().as_secs_f64();
        let n = self.processed.max(1) as f64;
        let summary = RunSummary {
            sequence: seq.name.clone(),
            simulated: seq.source.simulated,
            mode: cfg.mode,
            frames: self.processed,
            keyframes: st.keyframes,
            failures: est.failures,
            failure_messages: st.failure_messages,
            reinitialized_at_s: self.reinitialized_at_s,
            mean_features_per_frame: st.feat_sum as f64 / n,
            mean_landmarks_optimized: st.lm_sum as f64 / n,
            optimize_ms_median: median(&mut st.opt_ms.clone()),
            optimize_ms_p90: percentile(&mut st.opt_ms.clone(), 0.9),
            optimize_ms_mean: st.opt_ms.iter().sum::<f64>() / n,
            optimize_ms_max: st.opt_ms.iter().cloned().fold(0.0, f64::max),
            solver_iterations_mean: st.iters as f64 / n,
            solver_rejected_fraction: st.rejected as f64 / st.iters.max(1) as f64,
            solver_factorizations_mean: st.factorizations as f64 / n,
            ms_per_iteration_median: median(&mut st.per_iter),
            marginalize_ms_median: median(&mut st.marg_ms),
            wall_s,
            duration_s,
            realtime_factor: if wall_s > 0.0 {
                duration_s / wall_s
            } else {
                0.0
            },
            nn_measurements: self.nn_count,
            nn_gated: est.nn_gated,
            nn_no_imu: est.nn_no_imu,
            nn_dropped_second_new: est.nn_dropped_second_new,
            nn_reattached: est.nn_reattached,
            imu_noise: est.config.noise,
            imu_noise_source: cfg.imu_noise,
            imu_chi2_per_dof: est.imu_chi2.per_dof(),
            imu_chi2_per_dof_blocks: est.imu_chi2.block_per_dof(),
            imu_chi2_factors: est.imu_chi2.count,
            nn_factor: setup.factor,
            nn_frame: setup.frame,
            groundtruth_at_run_time: setup.groundtruth_at_run_time,
            nn_active_s: (cfg.mode != super::Mode::Baseline).then_some(run.timeline.nn_active),
            imu_samples_rejected: self.imu_rejected,
            faults: self.faults,
            frames_without_imu: self.frames_without_imu,
            frames_withheld: self.frames_withheld,
            imu_samples_saturated: self.imu_saturated,
            blackout: cfg.blackout,
            init,
            ape: ape(&self.trajectory, &seq.groundtruth),
            nn_track_slam_anchored: self
                .nn_track
                .positions()
                .iter()
                .filter(|s| s.anchor == Anchor::Slam)
                .count(),
            nn_track_nn_anchored: self
                .nn_track
                .positions()
                .iter()
                .filter(|s| s.anchor == Anchor::Nn)
                .count(),
            nn_track_ape: ape(&self.nn_trajectory, &seq.groundtruth),
            config: cfg.clone(),
        };
        RunOutput {
            trajectory: self.trajectory,
            nn_trajectory: self.nn_trajectory,
            summary,
        }
    }
}
