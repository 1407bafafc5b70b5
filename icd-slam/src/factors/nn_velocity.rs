//! ICD-Net's velocity residual (the paper's factor).
//!
//! Owns the [`VelocityFactor`] `r = v_i − R_W→SLAM·d/Δt` and [`VarianceScaling`]. It must not
//! produce measurements (`measurement` does: the network, the oracle, the Procrustes
//! alignment: [`crate::measurement`]) or decide when factors enter the window (the estimator
//! does).
//!
//! Reading of the paper: `d` is the network's displacement over the **1-s window ending at
//! frame i**, so `Δt = 1 s` and `d/Δt` is the mean velocity of that second, used as a
//! measurement of `v_i`. Information: the paper uses `diag(1/σ²_d)` directly
//! ([`VarianceScaling::Paper`], the default). [`VarianceScaling::Propagated`] uses the variance of
//! `d/Δt`, `σ²_d/Δt²`; at `Δt = 1 s` the two coincide numerically, and the choice is explicit so a
//! different window length cannot silently change the weighting. `scale` multiplies the variance
//! in both modes (1 by default) for sensitivity studies.

use super::{FrameFactor, FrameSystem, Linearization};
use crate::measurement::{DisplacementMeasurement, MeasurementFrame};
use crate::preintegration::O_V;
use crate::state::{FRAME_DIM, FrameState};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// How a displacement variance becomes a velocity information (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VarianceScaling {
    /// `Ω = diag(1/σ²_d)` as in the paper.
    Paper,
    /// `Ω = diag(Δt²/σ²_d)`, the variance of `d/Δt`.
    Propagated,
}

/// `r = sqrt_info ⊙ (v_i − v_meas)` with `v_meas = R_W→SLAM·d/Δt`.
#[derive(Debug, Clone)]
pub struct VelocityFactor {
    pub slot: usize,
    pub v_meas: Vector3<f64>,
    pub sqrt_info: Vector3<f64>,
}

impl VelocityFactor {
    /// Builds the factor; `None` for a non-positive or non-finite variance or window.
    pub fn new(
        slot: usize,
        m: &DisplacementMeasurement,
        r_slam_world: &Matrix3<f64>,
        scaling: VarianceScaling,
        scale: f64,
    ) -> Option<Self> {
        // The paper's factor reads a world-frame displacement; a body-frame one would need the
        // window-end attitude, which is the displacement factor's job.
        if !(m.window_s > 0.0)
            || !m.displacement_m.iter().all(|x| x.is_finite())
            || m.frame != MeasurementFrame::World
        {
            return None;
        }
        let var_v = match scaling {
            VarianceScaling::Paper => m.variance_m2 * scale,
            VarianceScaling::Propagated => m.variance_m2 * (scale / (m.window_s * m.window_s)),
        };
        if !var_v.iter().all(|x| x.is_finite() && *x > 0.0) {
            return None;
        }
        Some(Self {
            slot,
            v_meas: r_slam_world * m.displacement_m / m.window_s,
            sqrt_info: var_v.map(|x| 1.0 / x.sqrt()),
        })
    }
}

impl VelocityFactor {
    /// Whitened residual `Σ^-½·(v_i − v_meas)`; its Jacobian is `diag(sqrt_info)` on `v_i`.
    fn residual(&self, states: &[FrameState]) -> Vector3<f64> {
        (states[self.slot].v - self.v_meas).component_mul(&self.sqrt_info)
    }
}

impl FrameFactor for VelocityFactor {
    fn frames(&self) -> Vec<usize> {
        vec![self.slot]
    }
    fn linearize(&self, states: &[FrameState]) -> Option<Linearization> {
        let r = self.residual(states);
        let mut j = DMatrix::zeros(3, FRAME_DIM);
        for k in 0..3 {
            j[(k, O_V + k)] = self.sqrt_info[k];
        }
        Some(Linearization {
            residual: DVector::from_column_slice(r.as_slice()),
            jacobians: vec![j],
        })
    }
    fn name(&self) -> &'static str {
        "nn_velocity"
    }
    fn cost(&self, states: &[FrameState]) -> Option<f64> {
        let r = self.residual(states);
        Some(0.5 * r.norm_squared())
    }
    /// `J` is diagonal on the velocity block: three entries of `JᵀJ` and `Jᵀr` (the generic
    /// path allocates a 3×15 Jacobian and two dynamic products per evaluation).
    fn accumulate(&self, states: &[FrameState], sys: FrameSystem<'_>) -> Option<f64> {
        let FrameSystem { hxx, gx } = sys;
        let r = self.residual(states);
        let o = self.slot * FRAME_DIM + O_V;
        for k in 0..3 {
            let s = self.sqrt_info[k];
            gx[o + k] += s * r[k];
            hxx[(o + k, o + k)] += s * s;
        }
        Some(0.5 * r.norm_squared())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factors::test_support::{
        check_direct_accumulate, check_frame_factor, random_state, rng,
    };
    use crate::geometry::exp_so3;

    #[test]
    fn jacobian_and_weighting() {
        let m = DisplacementMeasurement {
            t_end: 3.0,
            window_s: 1.0,
            displacement_m: Vector3::new(1.0, 2.0, 3.0),
            variance_m2: Vector3::new(0.04, 0.01, 0.25),
            frame: MeasurementFrame::World,
        };
        let r = exp_so3(&Vector3::new(0.0, 0.0, 0.7))
            .to_rotation_matrix()
            .into_inner();
        let f = VelocityFactor::new(0, &m, &r, VarianceScaling::Paper, 1.0).unwrap();
        let mut g = rng(1);
        let states = [random_state(&mut g, 0.0), random_state(&mut g, 0.1)];
        check_frame_factor(&f, &states[..1]);
        check_direct_accumulate(&f, &states);
        let f1 = VelocityFactor {
            slot: 1,
            ..f.clone()
        };
        check_direct_accumulate(&f1, &states);
        assert!((f.sqrt_info - Vector3::new(5.0, 10.0, 2.0)).norm() < 1e-12);
        assert!((f.v_meas - r * m.displacement_m).norm() < 1e-12);
        // A half-second window: the paper weighting ignores Δt, the propagated one does not.
        let half = DisplacementMeasurement { window_s: 0.5, ..m };
        let p = VelocityFactor::new(0, &half, &r, VarianceScaling::Paper, 1.0).unwrap();
        let q = VelocityFactor::new(0, &half, &r, VarianceScaling::Propagated, 1.0).unwrap();
        assert!((p.sqrt_info - Vector3::new(5.0, 10.0, 2.0)).norm() < 1e-12);
        // Var(d/Δt) = σ²/Δt²: a shorter window gives a *less* certain velocity.
        assert!((q.sqrt_info - Vector3::new(2.5, 5.0, 1.0)).norm() < 1e-12);
        assert!((p.v_meas - r * m.displacement_m * 2.0).norm() < 1e-12);
        let bad = DisplacementMeasurement {
            variance_m2: Vector3::new(0.0, 1.0, 1.0),
            ..m
        };
        assert!(VelocityFactor::new(0, &bad, &r, VarianceScaling::Paper, 1.0).is_none());
    }
}
