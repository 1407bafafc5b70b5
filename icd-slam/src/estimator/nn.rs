//! The window's learned-factor bookkeeping: NN measurements per slot and the IMU history
//! their factors' IMU segments are cut from.
//!
//! Owns the [`ImuHistory`] (the last [`IMU_HISTORY_S`] of IMU samples), the per-slot
//! [`NnEntry`] list (a measurement with the time of its anchor state and the IMU segments of
//! its displacement factor, `factors::displacement`), the anchoring, the re-attachment of a
//! dropped frame's measurements, the innovation gate of `NnFactorConfig::gate_chi2`, and the NN
//! and smoothness factors of a slot. It must not query measurement sources (the runner hands
//! measurements to `Estimator::push_frame`) or change states.
//!
//! A measurement lives at its *end* slot (its own frame, or the next one after a
//! MARGIN_SECOND_NEW re-attachment) and is tied to its *anchor* slot, found by time: the first
//! window state at or after its window's start (the end slot itself when unanchored, and always
//! for the paper's velocity factor). MARGIN_OLD marginalizes every factor anchored at slot 0.

use super::{Estimator, NnFactorKind};
use crate::factors::FrameFactor;
use crate::factors::displacement::{
    DisplacementFactor, DisplacementSpan, DisplacementWeighting, WindowImuCovariance,
};
use crate::factors::nn_velocity::VelocityFactor;
use crate::factors::smoothness::SmoothnessFactor;
use crate::measurement::DisplacementMeasurement;
use crate::state::FrameState;
use crate::window_preintegration::{DEFAULT_COV_STEP_S, WindowPreintegration};
use icd_data::ImuSample;
use nalgebra::Vector3;
use std::collections::VecDeque;

/// Time tolerance when matching a window's ends to states \[s\].
const TIME_TOLERANCE_S: f64 = 1e-6;

/// IMU history the estimator keeps for the displacement factor's windows \[s\] (the network's
/// window is 1 s; the margin covers frame spacing).
pub const IMU_HISTORY_S: f64 = 2.0;

/// The last [`IMU_HISTORY_S`] of IMU samples, strictly increasing in time.
#[derive(Debug, Clone, Default)]
pub(super) struct ImuHistory {
    samples: VecDeque<ImuSample>,
}

impl ImuHistory {
    /// Appends `s` unless it is not after the newest sample held; drops what falls out of the
    /// history.
    pub(super) fn record(&mut self, s: &ImuSample) {
        if self.samples.back().is_some_and(|l| s.t_s <= l.t_s + 1e-9) {
            return;
        }
        self.samples.push_back(*s);
        while self
            .samples
            .front()
            .is_some_and(|f| f.t_s < s.t_s - IMU_HISTORY_S)
        {
            self.samples.pop_front();
        }
    }

    /// The history's samples on `[t0, t1]`, the first interpolated at `t0`; `None` when the
    /// history does not cover `t0`.
    pub(super) fn window(&self, t0: f64, t1: f64) -> Option<Vec<ImuSample>> {
        let h = &self.samples;
        if h.front()?.t_s > t0 + 1e-9 || h.back()?.t_s < t1 - 1e-9 {
            return None;
        }
        let k = h.partition_point(|s| s.t_s < t0 - 1e-9);
        let mut out = Vec::with_capacity(h.len() - k + 1);
        let first = &h[k];
        if (first.t_s - t0).abs() > 1e-9 {
            let a = &h[k - 1];
            let w = (t0 - a.t_s) / (first.t_s - a.t_s);
            out.push(ImuSample {
                t_s: t0,
                gyro_rad_s: a.gyro_rad_s.lerp(&first.gyro_rad_s, w),
                acc_m_s2: a.acc_m_s2.lerp(&first.acc_m_s2, w),
            });
        }
        out.extend(h.range(k..).take_while(|s| s.t_s <= t1 + 1e-9).copied());
        Some(out)
    }
}

/// An NN measurement attached to a window slot, with what its displacement factor needs.
#[derive(Debug, Clone)]
pub(super) struct NnEntry {
    pub(super) m: DisplacementMeasurement,
    /// Time of the anchor state (the end slot's for the paper's factor).
    pub(super) anchor_t: f64,
    /// IMU over `[t_e − T, t_anchor]` at the anchor's biases (`None`: paper factor, or τ = 0).
    pub(super) before: Option<WindowPreintegration>,
    /// IMU over `[t_e, t_end slot]` at the end slot's biases (`None` at the measurement's frame).
    pub(super) after: Option<WindowPreintegration>,
}

impl Estimator {
    /// The IMU history on `[t0, t1]` integrated at `(ba, bg)`; `None` when the history does
    /// not cover it. An empty span (`t1 ≈ t0`) is `Some(None)`.
    fn imu_segment(
        &self,
        t0: f64,
        t1: f64,
        x: &FrameState,
    ) -> Option<Option<WindowPreintegration>> {
        if t1 - t0 <= TIME_TOLERANCE_S {
            return Some(None);
        }
        let samples = self.imu_history.window(t0, t1)?;
        WindowPreintegration::new(samples, x.ba, x.bg, self.config.noise, DEFAULT_COV_STEP_S)
            .ok()
            .map(Some)
    }

    /// The first state at or after `t` among `states` (the last one when none is).
    fn anchor_for(states: &[FrameState], t: f64) -> Option<&FrameState> {
        states
            .iter()
            .find(|x| x.t >= t - TIME_TOLERANCE_S)
            .or(states.last())
    }

    /// The slot of the state at time `t`.
    pub(super) fn slot_at(&self, t: f64) -> Option<usize> {
        self.frames
            .iter()
            .position(|x| (x.t - t).abs() <= TIME_TOLERANCE_S)
    }

    /// Builds the entry of measurement `m` ending at the frame `new` (not yet in the window):
    /// its anchor and IMU segments. `None` (counted in `nn_no_imu`) when the IMU history does
    /// not cover them or the window does not end at the frame.
    pub(super) fn nn_entry(
        &mut self,
        m: DisplacementMeasurement,
        new: &FrameState,
    ) -> Option<NnEntry> {
        let nn = self.config.nn?;
        let paper = NnEntry {
            m,
            anchor_t: new.t,
            before: None,
            after: None,
        };
        if nn.factor == NnFactorKind::PaperVelocity {
            return Some(paper);
        }
        let start = m.t_end - m.window_s;
        let anchor = if nn.anchored {
            let mut states = self.frames.clone();
            states.push(*new);
            *Self::anchor_for(&states, start)?
        } else {
            *new
        };
        let before = ((m.t_end - new.t).abs() <= TIME_TOLERANCE_S)
            .then(|| self.imu_segment(start, anchor.t, &anchor))
            .flatten();
        match before {
            Some(before) => Some(NnEntry {
                anchor_t: anchor.t,
                before,
                ..paper
            }),
            None => {
                self.nn_no_imu += 1;
                None
            }
        }
    }

    /// Moves entry `e` to end at `end` (a later frame than its measurement's) and, when its
    /// anchor left the window, re-anchors it at the first remaining state after its window's
    /// start; `None` (counted in `nn_no_imu`) when the IMU history does not cover the segments.
    pub(super) fn reattach(&mut self, mut e: NnEntry, end: &FrameState) -> Option<NnEntry> {
        let start = e.m.t_end - e.m.window_s;
        if self.slot_at(e.anchor_t).is_none() {
            let anchor = *Self::anchor_for(&self.frames, start)?;
            match self.imu_segment(start, anchor.t, &anchor) {
                Some(before) => {
                    e.anchor_t = anchor.t;
                    e.before = before;
                }
                None => {
                    self.nn_no_imu += 1;
                    return None;
                }
            }
        }
        if (end.t - e.m.t_end).abs() > TIME_TOLERANCE_S {
            match self.imu_segment(e.m.t_end, end.t, end) {
                Some(after) => e.after = after,
                None => {
                    self.nn_no_imu += 1;
                    return None;
                }
            }
        }
        Some(e)
    }

    /// The weighting of the displacement factor from the configuration.
    fn displacement_weighting(&self) -> Option<DisplacementWeighting> {
        let nn = self.config.nn?;
        Some(DisplacementWeighting {
            variance_scale: nn.variance_scale,
            correlation_inflation: nn.correlation_inflation,
            imu_covariance: WindowImuCovariance::from_flag(nn.window_imu_covariance),
            huber: nn.huber,
        })
    }

    /// The displacement factor of entry `e` ending at slot `end` over `states`.
    fn displacement_factor<'a>(
        &self,
        end: usize,
        e: &'a NnEntry,
        states: &[FrameState],
    ) -> Option<DisplacementFactor<'a>> {
        let anchor = states
            .iter()
            .position(|x| (x.t - e.anchor_t).abs() <= TIME_TOLERANCE_S)?;
        let span = DisplacementSpan {
            anchor,
            end,
            before: e.before.as_ref(),
            after: e.after.as_ref(),
        };
        DisplacementFactor::new(
            span,
            &e.m,
            &self.r_slam_world,
            states,
            &self.displacement_weighting()?,
        )
    }

    /// The innovation gate of `NnFactorConfig::gate_chi2` on the IMU-predicted state of the new
    /// frame; true without a gate. A measurement that cannot form a factor passes (it is
    /// dropped later by the factor's constructor anyway).
    pub(super) fn passes_nn_gate(&mut self, predicted: &FrameState, e: &NnEntry) -> bool {
        let Some(nn) = self.config.nn else {
            return true;
        };
        let Some(gate) = nn.gate_chi2 else {
            return true;
        };
        let m = &e.m;
        let d2 = match nn.factor {
            NnFactorKind::Displacement => {
                let mut states = self.frames.clone();
                states.push(*predicted);
                let Some(f) = self.displacement_factor(states.len() - 1, e, &states) else {
                    return true;
                };
                f.mahalanobis2(&states)
            }
            NnFactorKind::PaperVelocity => {
                let Some(f) =
                    VelocityFactor::new(0, m, &self.r_slam_world, nn.scaling, nn.variance_scale)
                else {
                    return true;
                };
                (predicted.v - f.v_meas)
                    .component_mul(&f.sqrt_info)
                    .norm_squared()
            }
        };
        let pass = d2 <= gate;
        self.nn_gated += (!pass) as usize;
        pass
    }

    /// The NN factors of the entries ending at `slot` whose anchor is `anchor` (any anchor when
    /// `None`).
    pub(super) fn nn_factors(
        &self,
        slot: usize,
        anchor: Option<usize>,
    ) -> Vec<Box<dyn FrameFactor + '_>> {
        let Some(nn) = self.config.nn else {
            return Vec::new();
        };
        let Some(entries) = self.nn_meas.get(slot) else {
            return Vec::new();
        };
        entries
            .iter()
            .filter(|e| anchor.is_none_or(|a| self.slot_at(e.anchor_t) == Some(a)))
            .filter_map(|e| match nn.factor {
                NnFactorKind::PaperVelocity => VelocityFactor::new(
                    slot,
                    &e.m,
                    &self.r_slam_world,
                    nn.scaling,
                    nn.variance_scale,
                )
                .map(|f| Box::new(f) as Box<dyn FrameFactor>),
                NnFactorKind::Displacement => self
                    .displacement_factor(slot, e, &self.frames)
                    .map(|f| Box::new(f) as Box<dyn FrameFactor + '_>),
            })
            .collect()
    }

    /// Re-integrates every entry's IMU segments whose state's biases left the first-order
    /// region (the anchor's for `before`, the end slot's for `after`).
    pub(super) fn repropagate_nn_segments(&mut self) {
        let frames = &self.frames;
        for (slot, entries) in self.nn_meas.iter_mut().enumerate() {
            for e in entries.iter_mut() {
                let anchor = frames
                    .iter()
                    .find(|x| (x.t - e.anchor_t).abs() <= TIME_TOLERANCE_S);
                if let (Some(w), Some(x)) = (e.before.as_mut(), anchor)
                    && w.needs_repropagation(&x.ba, &x.bg)
                {
                    w.repropagate(x.ba, x.bg);
                }
                let x = &frames[slot];
                if let Some(w) = e.after.as_mut()
                    && w.needs_repropagation(&x.ba, &x.bg)
                {
                    w.repropagate(x.ba, x.bg);
                }
            }
        }
    }

    /// The paper's smoothness factor between slots `i` and `i + 1`, if configured.
    pub(super) fn smoothness_factor(&self, i: usize) -> Option<SmoothnessFactor> {
        let w = self.config.nn?.omega_accel?;
        SmoothnessFactor::new(
            i,
            i + 1,
            self.frames[i + 1].t - self.frames[i].t,
            Vector3::from(w),
        )
    }
}
