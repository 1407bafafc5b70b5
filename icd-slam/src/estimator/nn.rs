//! The window's learned-factor bookkeeping: NN measurements per slot and the IMU history
//! their windows are cut from.
//!
//! Owns the [`ImuHistory`] (the last [`IMU_HISTORY_S`] of IMU samples), the per-slot
//! [`NnEntry`] (a measurement with the IMU over its window, `window_preintegration`, for the
//! displacement factor), the innovation gate of `NnFactorConfig::gate_chi2`, and the NN and
//! smoothness factors of a slot. It must not query measurement sources (the runner hands
//! measurements to `Estimator::push_frame`) or change states.

use super::{Estimator, NnFactorKind};
use crate::factors::FrameFactor;
use crate::factors::displacement::{DisplacementFactor, WindowImuCovariance};
use crate::factors::nn_velocity::VelocityFactor;
use crate::factors::smoothness::SmoothnessFactor;
use crate::measurement::DisplacementMeasurement;
use crate::state::FrameState;
use crate::window_preintegration::{DEFAULT_COV_STEP_S, WindowPreintegration};
use icd_data::ImuSample;
use nalgebra::Vector3;
use std::collections::VecDeque;

/// IMU history the estimator keeps for the displacement factor's windows [s] (the network's
/// window is 1 s; the margin covers frame spacing).
pub const IMU_HISTORY_S: f64 = 2.0;

/// An NN measurement attached to a window slot, with its window's IMU when the displacement
/// factor uses it.
#[derive(Debug, Clone)]
pub(super) struct NnEntry {
    pub(super) m: DisplacementMeasurement,
    pub(super) window: Option<WindowPreintegration>,
}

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

impl Estimator {
    /// The measurement with what its factor needs: for the displacement factor, the IMU over
    /// its window integrated at the new frame's biases. `None` (counted in `nn_no_imu`) when
    /// the IMU history does not cover the window or the window does not end at the frame.
    pub(super) fn nn_entry(
        &mut self,
        m: DisplacementMeasurement,
        new: &FrameState,
    ) -> Option<NnEntry> {
        let nn = self.config.nn?;
        let window = match nn.factor {
            NnFactorKind::PaperVelocity => None,
            NnFactorKind::Displacement => {
                let w = ((m.t_end - new.t).abs() <= 1e-6)
                    .then(|| self.imu_history.window(m.t_end - m.window_s, m.t_end))
                    .flatten()
                    .and_then(|samples| {
                        WindowPreintegration::new(
                            samples,
                            new.ba,
                            new.bg,
                            self.config.noise,
                            DEFAULT_COV_STEP_S,
                        )
                        .ok()
                    });
                if w.is_none() {
                    self.nn_no_imu += 1;
                    return None;
                }
                w
            }
        };
        Some(NnEntry { m, window })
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
        let d2 = match (nn.factor, &e.window) {
            (NnFactorKind::Displacement, Some(w)) => {
                let Some(f) = DisplacementFactor::new(
                    0,
                    m,
                    w,
                    &self.r_slam_world,
                    predicted,
                    nn.variance_scale,
                    WindowImuCovariance::from_flag(nn.window_imu_covariance),
                ) else {
                    return true;
                };
                f.mahalanobis2(predicted)
            }
            _ => {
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

    /// The NN factor of a slot (the configured kind), if it has a usable measurement.
    pub(super) fn nn_factor(&self, slot: usize) -> Option<Box<dyn FrameFactor + '_>> {
        let nn = self.config.nn?;
        let e = self.nn_meas.get(slot)?.as_ref()?;
        match nn.factor {
            NnFactorKind::PaperVelocity => VelocityFactor::new(
                slot,
                &e.m,
                &self.r_slam_world,
                nn.scaling,
                nn.variance_scale,
            )
            .map(|f| Box::new(f) as Box<dyn FrameFactor>),
            NnFactorKind::Displacement => DisplacementFactor::new(
                slot,
                &e.m,
                e.window.as_ref()?,
                &self.r_slam_world,
                &self.frames[slot],
                nn.variance_scale,
                WindowImuCovariance::from_flag(nn.window_imu_covariance),
            )
            .map(|f| Box::new(f) as Box<dyn FrameFactor + '_>),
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
