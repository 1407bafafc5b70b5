//! The linear prior that marginalization leaves behind (VINS `MarginalizationFactor`).
//!
//! `r = r0 + J·dx`, with `dx_k = x_k ⊟ x0_k` for each kept frame `k` and `J`, `r0`, `x0` frozen
//! at marginalization time (the first-estimate linearisation point of the prior; VINS does not
//! use FEJ for the other factors, and neither does this crate).
//!
//! Deviation: VINS measures the rotation part of `dx` as `2·vec(q0⁻¹q)` and uses an identity
//! Jacobian for it; here it is `Log(q0⁻¹q)` with its exact Jacobian `Jr⁻¹`. The difference is
//! second order in the rotation change since marginalization.
//!
//! The same type also serves as the initial state prior (`from_state_prior`), which fixes the
//! gauge (position, yaw) and the first biases before any marginalization has happened.

use super::{FrameFactor, Linearization};
use crate::geometry::right_jacobian_inv;
use crate::preintegration::O_R;
use crate::state::{FrameState, FRAME_DIM};
use nalgebra::{DMatrix, DVector, Matrix3};

/// A Gaussian prior on whole frames, in square-root form.
#[derive(Debug, Clone)]
pub struct MarginalizationPrior {
    /// Window slots covered, one 15-dim block each, in this order.
    pub slots: Vec<usize>,
    /// Linearisation point of each covered slot.
    pub linearization_point: Vec<FrameState>,
    /// `m × 15·slots` square-root information.
    pub jacobian: DMatrix<f64>,
    /// Residual at the linearisation point (`m`).
    pub residual: DVector<f64>,
}

impl MarginalizationPrior {
    /// A prior `x ⊟ x0 ~ N(0, diag(σ²))` on one frame; entries with σ = ∞ are left out.
    pub fn from_state_prior(slot: usize, x0: FrameState, sigmas: &[f64; FRAME_DIM]) -> Self {
        let mut j = DMatrix::zeros(FRAME_DIM, FRAME_DIM);
        for (k, s) in sigmas.iter().enumerate() {
            if s.is_finite() && *s > 0.0 {
                j[(k, k)] = 1.0 / s;
            }
        }
        Self { slots: vec![slot], linearization_point: vec![x0], jacobian: j, residual: DVector::zeros(FRAME_DIM) }
    }

    /// Position of `slot` in this prior.
    pub fn index_of(&self, slot: usize) -> Option<usize> {
        self.slots.iter().position(|&s| s == slot)
    }

    /// Renumbers slots after the window slid (`addr_shift`): `new = map(old)`.
    pub fn remap_slots(&mut self, map: impl Fn(usize) -> usize) {
        for s in &mut self.slots {
            *s = map(*s);
        }
    }

    /// All entries finite (a prior built from a diverged window is refused).
    pub fn is_finite(&self) -> bool {
        self.jacobian.iter().chain(self.residual.iter()).all(|x| x.is_finite())
    }
}

impl FrameFactor for MarginalizationPrior {
    fn frames(&self) -> Vec<usize> {
        self.slots.clone()
    }

    fn linearize(&self, states: &[FrameState]) -> Option<Linearization> {
        let n = self.slots.len();
        let mut dx = DVector::zeros(n * FRAME_DIM);
        let mut jacobians = Vec::with_capacity(n);
        for (k, (&s, x0)) in self.slots.iter().zip(&self.linearization_point).enumerate() {
            let d = states[s].local(x0);
            dx.rows_mut(k * FRAME_DIM, FRAME_DIM).copy_from(&d);
            // d(dx)/dδ = diag(I, Jr⁻¹(dθ), I, I, I).
            let jr_inv: Matrix3<f64> = right_jacobian_inv(&d.fixed_rows::<3>(O_R).into_owned());
            let mut jb = self.jacobian.columns(k * FRAME_DIM, FRAME_DIM).into_owned();
            let rot_cols = self.jacobian.columns(k * FRAME_DIM + O_R, 3) * jr_inv;
            jb.columns_mut(O_R, 3).copy_from(&rot_cols);
            jacobians.push(jb);
        }
        let residual = &self.residual + &self.jacobian * dx;
        residual.iter().all(|x| x.is_finite()).then_some(Linearization { residual, jacobians })
    }

    fn name(&self) -> &'static str {
        "marginalization_prior"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factors::test_support::{check_frame_factor, random_state, rng};
    use rand::RngExt;

    #[test]
    fn jacobians_match_finite_differences() {
        let mut r = rng(3);
        let x0: Vec<_> = (0..3).map(|k| random_state(&mut r, k as f64)).collect();
        let m = 20;
        let prior = MarginalizationPrior {
            slots: vec![2, 0],
            linearization_point: vec![x0[2], x0[0]],
            jacobian: DMatrix::from_fn(m, 30, |_, _| r.random_range(-1.0..1.0)),
            residual: DVector::from_fn(m, |_, _| r.random_range(-1.0..1.0)),
        };
        // Evaluate away from the linearisation point so Jr⁻¹ is not the identity.
        let states: Vec<_> = x0.iter().map(|x| x.retract(&crate::state::FrameTangent::from_fn(|i, _| 0.05 * i as f64 - 0.3))).collect();
        check_frame_factor(&prior, &states);
        let at_lin = prior.linearize(&x0).unwrap();
        assert!((at_lin.residual - &prior.residual).norm() < 1e-12);
    }

    #[test]
    fn state_prior_whitens_by_sigma() {
        let x0 = FrameState::identity(0.0);
        let mut sig = [1.0; FRAME_DIM];
        sig[0] = 0.5;
        sig[14] = f64::INFINITY;
        let p = MarginalizationPrior::from_state_prior(4, x0, &sig);
        let mut s = vec![FrameState::identity(0.0); 5];
        s[4].p.x = 1.0;
        s[4].bg.z = 3.0;
        let lin = p.linearize(&s).unwrap();
        assert!((lin.residual[0] - 2.0).abs() < 1e-12);
        assert_eq!(lin.residual[14], 0.0);
    }
}
