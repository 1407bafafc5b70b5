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

use super::{DenseNormal, FrameFactor, FrameSystem, Linearization};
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
    /// O(n²) per iteration instead of O(m·n²). Stored only on the coordinates that carry
    /// information (`runs`; the others have exactly zero rows, columns and gradient — after
    /// marginalization the velocity and biases of every frame but the first, ~half of them),
    /// so each iteration touches ~¼ of the dense `n × n`.
    h0: DMatrix<f64>,
    b0: DVector<f64>,
    r0_sq: f64,
    runs: Vec<Run>,
}

/// Consecutive stored coordinates `dim..dim + len` of the prior's `k`-th slot, at `at..at + len`
/// of the compact `h0`, `b0`. A rotation run is always the whole triple `O_R..O_R + 3` (its
/// Jacobian `Jr⁻¹` mixes the three).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Run {
    k: usize,
    dim: usize,
    at: usize,
    len: usize,
    rot: bool,
}

/// The runs covering the coordinates (of `n_slots · 15`) for which `keep` holds, each rotation
/// triple whole if any of its coordinates is kept.
fn runs_of(n_slots: usize, keep: impl Fn(usize) -> bool) -> Vec<Run> {
    let mut runs: Vec<Run> = Vec::new();
    let mut at = 0;
    for k in 0..n_slots {
        let base = k * FRAME_DIM;
        let mut d = 0;
        while d < FRAME_DIM {
            if d == O_R {
                if (O_R..O_R + 3).any(|r| keep(base + r)) {
                    runs.push(Run {
                        k,
                        dim: O_R,
                        at,
                        len: 3,
                        rot: true,
                    });
                    at += 3;
                }
                d = O_R + 3;
                continue;
            }
            if keep(base + d) {
                match runs.last_mut() {
                    Some(r) if !r.rot && r.k == k && r.dim + r.len == d => r.len += 1,
                    _ => runs.push(Run {
                        k,
                        dim: d,
                        at,
                        len: 1,
                        rot: false,
                    }),
                }
                at += 1;
            }
            d += 1;
        }
    }
    runs
}

/// The stored coordinates of `runs`, in compact order.
fn coordinates(runs: &[Run]) -> Vec<usize> {
    runs.iter()
        .flat_map(|r| (0..r.len).map(move |i| r.k * FRAME_DIM + r.dim + i))
        .collect()
}

impl MarginalizationPrior {
    /// A prior `r = residual + jacobian·dx` over `slots` linearised at `linearization_point`.
    pub fn new(
        slots: Vec<usize>,
        linearization_point: Vec<FrameState>,
        jacobian: DMatrix<f64>,
        residual: DVector<f64>,
    ) -> Self {
        // Zero columns of J are zero rows and columns of JᵀJ and zeros of Jᵀr0.
        let runs = runs_of(slots.len(), |c| {
            jacobian.column(c).iter().any(|x| *x != 0.0)
        });
        let cols = coordinates(&runs);
        let ja = jacobian.select_columns(&cols);
        let h0 = ja.tr_mul(&ja);
        let b0 = ja.tr_mul(&residual);
        Self::from_parts(slots, linearization_point, jacobian, residual, runs, h0, b0)
    }

    /// The prior from its parts, `h0`/`b0` already restricted to the coordinates of `runs`.
    fn from_parts(
        slots: Vec<usize>,
        linearization_point: Vec<FrameState>,
        jacobian: DMatrix<f64>,
        residual: DVector<f64>,
        runs: Vec<Run>,
        h0: DMatrix<f64>,
        b0: DVector<f64>,
    ) -> Self {
        let r0_sq = residual.norm_squared();
        Self {
            slots,
            linearization_point,
            jacobian,
            residual,
            h0,
            b0,
            r0_sq,
            runs,
        }
    }

    /// [`Self::new`] with the normal equations `JᵀJ`, `Jᵀr0` supplied by the caller, who already
    /// has them (marginalization: `A*`, `b*`), instead of recomputed from the square root:
    /// `h0`, `b0` on the coordinates `active` (indices into the `15·slots` tangent, increasing),
    /// every other row, column and gradient entry being zero.
    pub(crate) fn with_normal_equations(
        slots: Vec<usize>,
        linearization_point: Vec<FrameState>,
        jacobian: DMatrix<f64>,
        residual: DVector<f64>,
        active: &[usize],
        h0: DMatrix<f64>,
        b0: DVector<f64>,
    ) -> Self {
        let n = slots.len() * FRAME_DIM;
        debug_assert_eq!(jacobian.shape(), (residual.len(), n));
        debug_assert_eq!(h0.shape(), (active.len(), active.len()));
        debug_assert_eq!(b0.len(), active.len());
        let mut slot_of = vec![usize::MAX; n];
        for (c, &i) in active.iter().enumerate() {
            slot_of[i] = c;
        }
        let runs = runs_of(slots.len(), |i| slot_of[i] != usize::MAX);
        let cols = coordinates(&runs);
        let (h0, b0) = if cols == active {
            (h0, b0)
        } else {
            // Rotation triples completed with zero rows and columns.
            let at = |i: usize| slot_of[i];
            let h = DMatrix::from_fn(cols.len(), cols.len(), |r, c| {
                let (a, b) = (at(cols[r]), at(cols[c]));
                if a == usize::MAX || b == usize::MAX {
                    0.0
                } else {
                    h0[(a, b)]
                }
            });
            let g = DVector::from_fn(cols.len(), |r, _| {
                let a = at(cols[r]);
                if a == usize::MAX { 0.0 } else { b0[a] }
            });
            (h, g)
        };
        Self::from_parts(slots, linearization_point, jacobian, residual, runs, h0, b0)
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

    /// `dx` on the stored coordinates, `None` if any entry of `dx` is not finite (the dense
    /// expression would be NaN then).
    fn compact_dx(&self, dx: &DVector<f64>) -> Option<DVector<f64>> {
        if !dx.iter().all(|x| x.is_finite()) {
            return None;
        }
        let mut out = DVector::zeros(self.b0.len());
        for r in &self.runs {
            let base = r.k * FRAME_DIM + r.dim;
            out.rows_mut(r.at, r.len).copy_from(&dx.rows(base, r.len));
        }
        Some(out)
    }

    /// The dense `JᵀJ`, `Jᵀr0` over all `15·slots` coordinates.
    fn dense_normal(&self) -> (DMatrix<f64>, DVector<f64>) {
        let n = self.slots.len() * FRAME_DIM;
        let cols = coordinates(&self.runs);
        let mut h = DMatrix::zeros(n, n);
        let mut g = DVector::zeros(n);
        for (c, &j) in cols.iter().enumerate() {
            g[j] = self.b0[c];
            for (r, &i) in cols.iter().enumerate() {
                h[(i, j)] = self.h0[(r, c)];
            }
        }
        (h, g)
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
        let dx = self.compact_dx(&self.dx(states))?;
        let cost = 0.5 * self.r0_sq + self.b0.dot(&dx) + 0.5 * dx.dot(&(&self.h0 * &dx));
        cost.is_finite().then_some(cost)
    }

    fn normal_equations(&self, states: &[FrameState]) -> Option<DenseNormal> {
        let dx = self.dx(states);
        let dxa = self.compact_dx(&dx)?;
        let jr: Vec<Matrix3<f64>> = (0..self.slots.len())
            .map(|k| right_jacobian_inv(&dx.fixed_rows::<3>(k * FRAME_DIM + O_R).into_owned()))
            .collect();
        let cost = 0.5 * self.r0_sq + self.b0.dot(&dxa) + 0.5 * dxa.dot(&(&self.h0 * &dxa));
        let (h0, b0) = self.dense_normal();
        // H = Dᵀ·H0·D and g = Dᵀ·(b0 + H0·dx) with D = blockdiag(I, Jr⁻¹(dθ_k), I, I, I).
        let mut g = b0 + &h0 * &dx;
        let mut h = h0;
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

    /// [`Self::normal_equations`] run by run into the window's system: `H_kl = D_kᵀ·H0_kl·D_l`
    /// on the stored coordinates only, without a dense copy of `H0` per iteration.
    fn accumulate(&self, states: &[FrameState], sys: FrameSystem<'_>) -> Option<f64> {
        let FrameSystem { hxx, gx } = sys;
        let dx_full = self.dx(states);
        let dx = self.compact_dx(&dx_full)?;
        let jr: Vec<Matrix3<f64>> = (0..self.slots.len())
            .map(|k| right_jacobian_inv(&dx_full.fixed_rows::<3>(k * FRAME_DIM + O_R).into_owned()))
            .collect();
        let h0dx = &self.h0 * &dx;
        let cost = 0.5 * self.r0_sq + self.b0.dot(&dx) + 0.5 * dx.dot(&h0dx);
        let g = &self.b0 + h0dx;
        if !(cost.is_finite() && g.iter().all(|x| x.is_finite())) {
            return None;
        }
        let row_of = |r: &Run| self.slots[r.k] * FRAME_DIM + r.dim;
        for r in &self.runs {
            let src = &g.as_slice()[r.at..r.at + r.len];
            let dst = &mut gx.as_mut_slice()[row_of(r)..row_of(r) + r.len];
            add_run(dst, src, r.rot.then(|| &jr[r.k]));
        }
        // Column by column on the column-major storage: a stored column of H0 (times Jr⁻¹ for a
        // rotation triple), added into each run's rows with the rotation rows times Jr⁻ᵀ.
        let m = self.b0.len();
        let dim = hxx.nrows();
        let h0 = self.h0.as_slice();
        let hx = hxx.as_mut_slice();
        let mut rot_col = vec![0.0; m];
        for rc in &self.runs {
            for cc in 0..rc.len {
                let src: &[f64] = if rc.rot {
                    rot_col.fill(0.0);
                    for jn in 0..3 {
                        let f = jr[rc.k][(jn, cc)];
                        let h0c = &h0[(rc.at + jn) * m..][..m];
                        for (x, y) in rot_col.iter_mut().zip(h0c) {
                            *x += f * y;
                        }
                    }
                    &rot_col
                } else {
                    &h0[(rc.at + cc) * m..][..m]
                };
                let dst = (row_of(rc) + cc) * dim;
                for r in &self.runs {
                    let d0 = dst + row_of(r);
                    add_run(
                        &mut hx[d0..d0 + r.len],
                        &src[r.at..r.at + r.len],
                        r.rot.then(|| &jr[r.k]),
                    );
                }
            }
        }
        Some(cost)
    }
}

/// `dst += src`, or `dst += Jr⁻ᵀ·src` for a rotation triple.
fn add_run(dst: &mut [f64], src: &[f64], rot: Option<&Matrix3<f64>>) {
    match rot {
        Some(jr) => {
            let v = jr.transpose() * Vector3::new(src[0], src[1], src[2]);
            for (x, y) in dst.iter_mut().zip(v.iter()) {
                *x += y;
            }
        }
        None => {
            for (x, y) in dst.iter_mut().zip(src) {
                *x += y;
            }
        }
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

    /// The compact normal equations (only coordinates with information stored) against the
    /// explicit residual: `accumulate` and `cost` equal `JᵀJ`, `Jᵀr`, `½‖r‖²` of `linearize`,
    /// for a Jacobian with zero velocity/bias columns and a partly zero rotation triple, built
    /// by `new` and by `with_normal_equations`.
    #[test]
    fn compact_normal_equations_equal_the_explicit_residual() {
        let mut g = rng(8);
        let x0: Vec<_> = (0..4).map(|k| random_state(&mut g, k as f64)).collect();
        let slots = vec![2, 0, 3];
        let m = 25;
        let mut j = DMatrix::from_fn(m, 45, |_, _| g.random_range(-1.0..1.0));
        j.columns_mut(FRAME_DIM + 6, 9).fill(0.0);
        j.column_mut(2 * FRAME_DIM + O_R + 1).fill(0.0);
        j.columns_mut(2 * FRAME_DIM + 9, 3).fill(0.0);
        let r0 = DVector::from_fn(m, |_, _| g.random_range(-1.0..1.0));
        let lin0: Vec<_> = slots.iter().map(|&s| x0[s]).collect();
        let by_new = MarginalizationPrior::new(slots.clone(), lin0.clone(), j.clone(), r0.clone());
        assert_eq!(by_new.b0.len(), 45 - 9 - 3, "stored coordinates");
        // The same prior from its dense normal equations on the non-zero columns (the rotation
        // triple of slot 2 is incomplete there and gets completed).
        let active: Vec<usize> = (0..45)
            .filter(|&c| j.column(c).iter().any(|x| *x != 0.0))
            .collect();
        let ja = j.select_columns(&active);
        let by_parts = MarginalizationPrior::with_normal_equations(
            slots.clone(),
            lin0,
            j.clone(),
            r0.clone(),
            &active,
            ja.tr_mul(&ja),
            ja.tr_mul(&r0),
        );
        let states: Vec<_> = x0
            .iter()
            .map(|x| {
                x.retract(&crate::state::FrameTangent::from_fn(|i, _| {
                    0.04 * i as f64 - 0.25
                }))
            })
            .collect();
        for prior in [&by_new, &by_parts] {
            let lin = prior.linearize(&states).unwrap();
            let js = crate::factors::test_support::stacked(&lin);
            let (h_ref, g_ref) = (js.transpose() * &js, js.transpose() * &lin.residual);
            let cost_ref = 0.5 * lin.residual.norm_squared();
            let dim = 4 * FRAME_DIM;
            let mut hxx = DMatrix::from_element(dim, dim, 0.5);
            let mut gx = DVector::from_element(dim, -0.5);
            let sys = FrameSystem {
                hxx: &mut hxx,
                gx: &mut gx,
            };
            let cost = prior.accumulate(&states, sys).unwrap();
            assert!((cost - cost_ref).abs() < 1e-10 * cost_ref);
            assert!((prior.cost(&states).unwrap() - cost_ref).abs() < 1e-10 * cost_ref);
            for (ka, &a) in slots.iter().enumerate() {
                let gs = gx.rows(a * FRAME_DIM, FRAME_DIM).add_scalar(0.5);
                let e = (gs - g_ref.rows(ka * FRAME_DIM, FRAME_DIM)).norm();
                assert!(e < 1e-10 * g_ref.norm(), "g slot {a}: {e}");
                for (kb, &b) in slots.iter().enumerate() {
                    let hs = hxx
                        .view((a * FRAME_DIM, b * FRAME_DIM), (FRAME_DIM, FRAME_DIM))
                        .add_scalar(-0.5);
                    let hr = h_ref.view((ka * FRAME_DIM, kb * FRAME_DIM), (FRAME_DIM, FRAME_DIM));
                    assert!((hs - hr).norm() < 1e-10 * h_ref.norm(), "H ({a}, {b})");
                }
            }
            // Frame 1 is not covered: untouched.
            assert!(gx.rows(FRAME_DIM, FRAME_DIM).iter().all(|x| *x == -0.5));
            let ne = prior.normal_equations(&states).unwrap();
            assert!((&ne.h - &h_ref).norm() < 1e-10 * h_ref.norm());
            assert!((&ne.g - &g_ref).norm() < 1e-10 * g_ref.norm());
        }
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
