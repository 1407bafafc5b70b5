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

use super::{DenseNormal, FrameFactor, Linearization};
use crate::geometry::right_jacobian_inv;
use crate::preintegration::O_R;
use crate::state::{FRAME_DIM, FrameState};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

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
    /// `JᵀJ`, `Jᵀr0`, `‖r0‖²`, computed once: `J` never changes, so the normal equations cost
    /// O(n²) per iteration instead of O(m·n²).
    h0: DMatrix<f64>,
    b0: DVector<f64>,
    r0_sq: f64,
}

impl MarginalizationPrior {
    /// A prior `r = residual + jacobian·dx` over `slots` linearised at `linearization_point`.
    pub fn new(
        slots: Vec<usize>,
        linearization_point: Vec<FrameState>,
        jacobian: DMatrix<f64>,
        residual: DVector<f64>,
    ) -> Self {
        let h0 = jacobian.transpose() * &jacobian;
        let b0 = jacobian.transpose() * &residual;
        let r0_sq = residual.norm_squared();
        Self {
            slots,
            linearization_point,
            jacobian,
            residual,
            h0,
            b0,
            r0_sq,
        }
    }

    /// [`Self::new`] with the normal equations `JᵀJ`, `Jᵀr0` supplied by the caller, who already
    /// has them (marginalization: `A*`, `b*`), instead of recomputed from the square root.
    pub(crate) fn with_normal_equations(
        slots: Vec<usize>,
        linearization_point: Vec<FrameState>,
        jacobian: DMatrix<f64>,
        residual: DVector<f64>,
        h0: DMatrix<f64>,
        b0: DVector<f64>,
    ) -> Self {
        let n = slots.len() * FRAME_DIM;
        debug_assert_eq!(jacobian.shape(), (residual.len(), n));
        debug_assert_eq!(h0.shape(), (n, n));
        debug_assert_eq!(b0.len(), n);
        let r0_sq = residual.norm_squared();
        Self {
            slots,
            linearization_point,
            jacobian,
            residual,
            h0,
            b0,
            r0_sq,
        }
    }

    /// A prior `x ⊟ x0 ~ N(0, diag(σ²))` on one frame; entries with σ = ∞ are left out.
    pub fn from_state_prior(slot: usize, x0: FrameState, sigmas: &[f64; FRAME_DIM]) -> Self {
        let mut j = DMatrix::zeros(FRAME_DIM, FRAME_DIM);
        for (k, s) in sigmas.iter().enumerate() {
            if s.is_finite() && *s > 0.0 {
                j[(k, k)] = 1.0 / s;
            }
        }
        Self::new(vec![slot], vec![x0], j, DVector::zeros(FRAME_DIM))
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

    /// `x ⊟ x0` of every covered slot, stacked.
    fn dx(&self, states: &[FrameState]) -> DVector<f64> {
        let mut dx = DVector::zeros(self.slots.len() * FRAME_DIM);
        for (k, (&s, x0)) in self.slots.iter().zip(&self.linearization_point).enumerate() {
            dx.fixed_rows_mut::<FRAME_DIM>(k * FRAME_DIM)
                .copy_from(&states[s].local(x0));
        }
        dx
    }

    /// All entries finite (a prior built from a diverged window is refused).
    pub fn is_finite(&self) -> bool {
        self.jacobian
            .iter()
            .chain(self.residual.iter())
            .all(|x| x.is_finite())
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
        residual
            .iter()
            .all(|x| x.is_finite())
            .then_some(Linearization {
                residual,
                jacobians,
            })
    }

    fn name(&self) -> &'static str {
        "marginalization_prior"
    }

    /// `½‖r0 + J·dx‖²` expanded with the cached `JᵀJ`, `Jᵀr0` (O(n²) instead of O(m·n)); the same
    /// expression as the cost of `normal_equations`, so LM compares like with like.
    fn cost(&self, states: &[FrameState]) -> Option<f64> {
        let dx = self.dx(states);
        let cost = 0.5 * self.r0_sq + self.b0.dot(&dx) + 0.5 * dx.dot(&(&self.h0 * &dx));
        cost.is_finite().then_some(cost)
    }

    fn normal_equations(&self, states: &[FrameState]) -> Option<DenseNormal> {
        let dx = self.dx(states);
        let jr: Vec<Matrix3<f64>> = (0..self.slots.len())
            .map(|k| right_jacobian_inv(&dx.fixed_rows::<3>(k * FRAME_DIM + O_R).into_owned()))
            .collect();
        let h0dx = &self.h0 * &dx;
        let cost = 0.5 * self.r0_sq + self.b0.dot(&dx) + 0.5 * dx.dot(&h0dx);
        // H = Dᵀ·H0·D and g = Dᵀ·(b0 + H0·dx) with D = blockdiag(I, Jr⁻¹(dθ_k), I, I, I).
        let mut h = self.h0.clone();
        let mut g = &self.b0 + h0dx;
        for (k, m) in jr.iter().enumerate() {
            let c = k * FRAME_DIM + O_R;
            let cols = h.columns(c, 3) * m;
            h.columns_mut(c, 3).copy_from(&cols);
        }
        for (k, m) in jr.iter().enumerate() {
            let c = k * FRAME_DIM + O_R;
            let rows = m.transpose() * h.rows(c, 3);
            h.rows_mut(c, 3).copy_from(&rows);
            let gr = m.transpose() * g.rows(c, 3);
            g.rows_mut(c, 3).copy_from(&gr);
        }
        (cost.is_finite() && g.iter().all(|x| x.is_finite())).then_some(DenseNormal { h, g, cost })
    }

    /// [`Self::normal_equations`] block by block into the window's system: `H_kl =
    /// D_kᵀ·H0_kl·D_l` on fixed-size 15×15 copies, without cloning the dense `H0` per iteration.
    fn accumulate(
        &self,
        states: &[FrameState],
        hxx: &mut DMatrix<f64>,
        gx: &mut DVector<f64>,
    ) -> Option<f64> {
        let dx = self.dx(states);
        let jr: Vec<Matrix3<f64>> = (0..self.slots.len())
            .map(|k| right_jacobian_inv(&dx.fixed_rows::<3>(k * FRAME_DIM + O_R).into_owned()))
            .collect();
        let h0dx = &self.h0 * &dx;
        let cost = 0.5 * self.r0_sq + self.b0.dot(&dx) + 0.5 * dx.dot(&h0dx);
        let g = &self.b0 + h0dx;
        if !(cost.is_finite() && g.iter().all(|x| x.is_finite())) {
            return None;
        }
        for (k, &sk) in self.slots.iter().enumerate() {
            let mut gk = g.fixed_rows::<FRAME_DIM>(k * FRAME_DIM).into_owned();
            let gr = jr[k].transpose() * gk.fixed_rows::<3>(O_R);
            gk.fixed_rows_mut::<3>(O_R).copy_from(&gr);
            let mut gs = gx.fixed_rows_mut::<FRAME_DIM>(sk * FRAME_DIM);
            gs += gk;
        }
        // Column by column on the column-major storage: column `cc` of slot `l` is H0's column
        // (times Jr⁻¹ for the three rotation columns), added into each slot's rows with the
        // rotation rows multiplied by Jr⁻ᵀ.
        let m = self.slots.len() * FRAME_DIM;
        let dim = hxx.nrows();
        let h0 = self.h0.as_slice();
        let hx = hxx.as_mut_slice();
        let mut rot_col = vec![0.0; m];
        for (l, &sl) in self.slots.iter().enumerate() {
            for cc in 0..FRAME_DIM {
                let src: &[f64] = if (O_R..O_R + 3).contains(&cc) {
                    let c = cc - O_R;
                    rot_col.fill(0.0);
                    for jn in 0..3 {
                        let f = jr[l][(jn, c)];
                        let h0c = &h0[(l * FRAME_DIM + O_R + jn) * m..][..m];
                        for (x, y) in rot_col.iter_mut().zip(h0c) {
                            *x += f * y;
                        }
                    }
                    &rot_col
                } else {
                    &h0[(l * FRAME_DIM + cc) * m..][..m]
                };
                let dst = (sl * FRAME_DIM + cc) * dim;
                for (k, &sk) in self.slots.iter().enumerate() {
                    let sb = &src[k * FRAME_DIM..][..FRAME_DIM];
                    let db = &mut hx[dst + sk * FRAME_DIM..][..FRAME_DIM];
                    let rot = jr[k].transpose() * Vector3::new(sb[O_R], sb[O_R + 1], sb[O_R + 2]);
                    for (r, (x, y)) in db.iter_mut().zip(sb).enumerate() {
                        *x += if (O_R..O_R + 3).contains(&r) {
                            rot[r - O_R]
                        } else {
                            *y
                        };
                    }
                }
            }
        }
        Some(cost)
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
        let prior = MarginalizationPrior::new(
            vec![2, 0],
            vec![x0[2], x0[0]],
            DMatrix::from_fn(m, 30, |_, _| r.random_range(-1.0..1.0)),
            DVector::from_fn(m, |_, _| r.random_range(-1.0..1.0)),
        );
        // Evaluate away from the linearisation point so Jr⁻¹ is not the identity.
        let states: Vec<_> = x0
            .iter()
            .map(|x| {
                x.retract(&crate::state::FrameTangent::from_fn(|i, _| {
                    0.05 * i as f64 - 0.3
                }))
            })
            .collect();
        check_frame_factor(&prior, &states);
        let at_lin = prior.linearize(&x0).unwrap();
        assert!((at_lin.residual - &prior.residual).norm() < 1e-12);
        // The cached normal equations equal those of the explicit residual.
        let lin = prior.linearize(&states).unwrap();
        let j = crate::factors::test_support::stacked(&lin);
        let ne = prior.normal_equations(&states).unwrap();
        assert!((&ne.h - j.transpose() * &j).norm() < 1e-9 * ne.h.norm());
        assert!((&ne.g - j.transpose() * &lin.residual).norm() < 1e-9 * ne.g.norm());
        assert!((ne.cost - 0.5 * lin.residual.norm_squared()).abs() < 1e-9 * ne.cost);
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
