//! ICD-Net's smoothness residual `r = (v_j − v_i)/Δt` between consecutive window frames with a
//! fixed diagonal information `Ω_accel` (an acceleration prior).
//!
//! Owns the residual and its Jacobians only. `Δt = t_j − t_i` of the two frames.

use super::{FrameFactor, FrameSystem, Linearization};
use crate::preintegration::O_V;
use crate::state::{FRAME_DIM, FrameState};
use nalgebra::{DMatrix, DVector, Vector3};

#[derive(Debug, Clone)]
pub struct SmoothnessFactor {
    pub i: usize,
    pub j: usize,
    pub dt: f64,
    /// `√diag(Ω_accel)` [s²/m].
    pub sqrt_info: Vector3<f64>,
}

impl SmoothnessFactor {
    /// `None` for a non-positive interval or information.
    pub fn new(i: usize, j: usize, dt: f64, omega_accel: Vector3<f64>) -> Option<Self> {
        (dt > 0.0 && omega_accel.iter().all(|w| w.is_finite() && *w > 0.0)).then(|| Self {
            i,
            j,
            dt,
            sqrt_info: omega_accel.map(f64::sqrt),
        })
    }
}

impl SmoothnessFactor {
    /// Whitened residual `Ω^½·(v_j − v_i)/Δt`.
    fn residual(&self, states: &[FrameState]) -> Vector3<f64> {
        ((states[self.j].v - states[self.i].v) / self.dt).component_mul(&self.sqrt_info)
    }

    /// Diagonal of `∂r/∂v_i = −∂r/∂v_j`.
    fn jacobian_vi_diagonal(&self) -> Vector3<f64> {
        -self.sqrt_info / self.dt
    }
}

impl FrameFactor for SmoothnessFactor {
    fn frames(&self) -> Vec<usize> {
        vec![self.i, self.j]
    }
    fn linearize(&self, states: &[FrameState]) -> Option<Linearization> {
        let r = self.residual(states);
        let d = self.jacobian_vi_diagonal();
        let mut ji = DMatrix::zeros(3, FRAME_DIM);
        let mut jj = DMatrix::zeros(3, FRAME_DIM);
        for k in 0..3 {
            ji[(k, O_V + k)] = d[k];
            jj[(k, O_V + k)] = -d[k];
        }
        Some(Linearization {
            residual: DVector::from_column_slice(r.as_slice()),
            jacobians: vec![ji, jj],
        })
    }
    fn name(&self) -> &'static str {
        "smoothness"
    }
    fn cost(&self, states: &[FrameState]) -> Option<f64> {
        Some(0.5 * self.residual(states).norm_squared())
    }
    /// `J_i = −J_j` is diagonal on the velocity blocks: 12 entries of `JᵀJ` and 6 of `Jᵀr`,
    /// as [`Self::linearize`]'s Jacobians give them (same products, no dynamic matrices).
    fn accumulate(&self, states: &[FrameState], sys: FrameSystem<'_>) -> Option<f64> {
        let FrameSystem { hxx, gx } = sys;
        let r = self.residual(states);
        let d = self.jacobian_vi_diagonal();
        let (oi, oj) = (self.i * FRAME_DIM + O_V, self.j * FRAME_DIM + O_V);
        for k in 0..3 {
            let (ji, jj) = (d[k], -d[k]);
            gx[oi + k] += ji * r[k];
            gx[oj + k] += jj * r[k];
            hxx[(oi + k, oi + k)] += ji * ji;
            hxx[(oi + k, oj + k)] += ji * jj;
            hxx[(oj + k, oi + k)] += jj * ji;
            hxx[(oj + k, oj + k)] += jj * jj;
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

    #[test]
    fn jacobians_and_value() {
        let mut g = rng(9);
        let s = vec![random_state(&mut g, 0.0), random_state(&mut g, 0.1)];
        let f = SmoothnessFactor::new(0, 1, 0.1, Vector3::new(1.0, 4.0, 9.0)).unwrap();
        check_frame_factor(&f, &s);
        check_direct_accumulate(&f, &s);
        let backwards = SmoothnessFactor::new(1, 0, 0.1, Vector3::new(1.0, 4.0, 9.0)).unwrap();
        check_direct_accumulate(&backwards, &s);
        let r = f.linearize(&s).unwrap().residual;
        let expect = ((s[1].v - s[0].v) / 0.1).component_mul(&Vector3::new(1.0, 2.0, 3.0));
        assert!((r - DVector::from_column_slice(expect.as_slice())).norm() < 1e-12);
        assert!(SmoothnessFactor::new(0, 1, 0.0, Vector3::repeat(1.0)).is_none());
    }
}
