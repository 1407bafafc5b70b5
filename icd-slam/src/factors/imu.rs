//! The IMU preintegration factor (VINS `factor/imu_factor.h`, `SizedCostFunction<15,7,9,7,9>`),
//! here on two 15-dim frame blocks.
//!
//! Residual (before whitening), with `G = (0, 0, g)` and `T = Σdt`:
//! * `r_p = R_iᵀ(½G·T² + p_j − p_i − v_i·T) − δp_c`
//! * `r_q = Log(δq_c⁻¹ ⊗ q_i⁻¹ ⊗ q_j)` — VINS uses `2·vec(·)`; `Log` is the same to first order
//!   and makes the Jacobians exact (`Jr⁻¹` factors below; module doc of `geometry`).
//! * `r_v = R_iᵀ(G·T + v_j − v_i) − δv_c`, `r_ba = ba_j − ba_i`, `r_bg = bg_j − bg_i`.
//!
//! Whitening: `r ← L⁻¹ r` with `P = L·Lᵀ` (VINS uses `LLT(P⁻¹).matrixL()ᵀ`, an equivalent square
//! root of the same information). Like VINS the factor is skipped when `Σdt > 10 s`.

use super::{DenseNormal, FrameFactor, FrameSystem, Linearization};
use crate::geometry::{exp_so3, log_so3, right_jacobian, right_jacobian_inv, skew};
use crate::preintegration::{Matrix15, O_BA, O_BG, O_P, O_R, O_V, Preintegration};
use crate::state::FrameState;
use nalgebra::{DMatrix, DVector, Matrix3, SVector, Vector3};

/// Longest interval an IMU factor is used for (`imu_factor.h`: skipped above 10 s).
pub const MAX_IMU_INTERVAL_S: f64 = 10.0;

/// `(R_iᵀ, a_p, a_v, r_q, r)` of [`ImuFactor::residual_parts`].
type ResidualParts = (
    Matrix3<f64>,
    Vector3<f64>,
    Vector3<f64>,
    Vector3<f64>,
    SVector<f64, 15>,
);

/// The IMU factor between window slots `i` and `j = i + 1`.
#[derive(Debug, Clone)]
pub struct ImuFactor<'a> {
    pub i: usize,
    pub j: usize,
    pub pre: &'a Preintegration,
    /// `L⁻¹` with `P = L·Lᵀ`.
    sqrt_info: Matrix15,
    /// `Ω = L⁻ᵀ·L⁻¹ = P⁻¹`: the normal equations are formed as `Jᵀ·(Ω·J)` on the raw Jacobians,
    /// whose 3×3 blocks are about half zero (the whitened ones are dense).
    info: Matrix15,
}

impl<'a> ImuFactor<'a> {
    /// `None` when the covariance is not positive definite (empty interval) or the interval is
    /// longer than [`MAX_IMU_INTERVAL_S`].
    pub fn new(i: usize, j: usize, pre: &'a Preintegration) -> Option<Self> {
        if pre.sum_dt <= 0.0 || pre.sum_dt > MAX_IMU_INTERVAL_S {
            return None;
        }
        let chol = pre.covariance.cholesky()?;
        let l_inv = chol.l().try_inverse()?;
        l_inv.iter().all(|x| x.is_finite()).then(|| Self {
            i,
            j,
            pre,
            sqrt_info: l_inv,
            info: l_inv.tr_mul(&l_inv),
        })
    }

    /// `(R_iᵀ, R_iᵀ(½G·T² + p_j − p_i − v_i·T), R_iᵀ(G·T + v_j − v_i), r_q, r)`: the residual and
    /// the intermediate terms its Jacobians reuse.
    fn residual_parts(&self, xi: &FrameState, xj: &FrameState) -> ResidualParts {
        let pre = self.pre;
        let g = Vector3::new(0.0, 0.0, icd_data::GRAVITY_M_S2);
        let t = pre.sum_dt;
        let (dp_c, dq_c, dv_c) = pre.corrected(&xi.ba, &xi.bg);
        let ri_t = xi.q.inverse().to_rotation_matrix().into_inner();
        let a_p = ri_t * (0.5 * g * t * t + xj.p - xi.p - xi.v * t);
        let a_v = ri_t * (g * t + xj.v - xi.v);
        let q_err = dq_c.inverse() * xi.q.inverse() * xj.q;
        let r_q = log_so3(&q_err);

        let mut r = SVector::<f64, 15>::zeros();
        r.fixed_rows_mut::<3>(O_P).copy_from(&(a_p - dp_c));
        r.fixed_rows_mut::<3>(O_R).copy_from(&r_q);
        r.fixed_rows_mut::<3>(O_V).copy_from(&(a_v - dv_c));
        r.fixed_rows_mut::<3>(O_BA).copy_from(&(xj.ba - xi.ba));
        r.fixed_rows_mut::<3>(O_BG).copy_from(&(xj.bg - xi.bg));
        (ri_t, a_p, a_v, r_q, r)
    }

    /// `r_bᵀ·P_bb⁻¹·r_b` of each 3-block `[p, θ, v, b_a, b_g]` of the residual at `states`
    /// under its own marginal covariance (3 degrees of freedom each): where a noise model is
    /// too tight or too loose. A block whose covariance is singular gives NaN.
    pub fn block_chi2(&self, states: &[FrameState]) -> [f64; 5] {
        let r = self.residual_parts(&states[self.i], &states[self.j]).4;
        std::array::from_fn(|b| {
            let rb = r.fixed_rows::<3>(3 * b).into_owned();
            let p = self
                .pre
                .covariance
                .fixed_view::<3, 3>(3 * b, 3 * b)
                .into_owned();
            p.cholesky().map_or(f64::NAN, |c| rb.dot(&c.solve(&rb)))
        })
    }

    /// Unwhitened residual and Jacobians with respect to frame i's and frame j's tangents.
    pub fn evaluate_raw(
        &self,
        xi: &FrameState,
        xj: &FrameState,
    ) -> (SVector<f64, 15>, Matrix15, Matrix15) {
        let pre = self.pre;
        let t = pre.sum_dt;
        let (ri_t, a_p, a_v, r_q, r) = self.residual_parts(xi, xj);

        let jr_inv = right_jacobian_inv(&r_q);
        let rj_t_ri = (xj.q.inverse() * xi.q).to_rotation_matrix().into_inner();
        let id = Matrix3::identity();
        let mut ji = Matrix15::zeros();
        ji.fixed_view_mut::<3, 3>(O_P, O_P).copy_from(&(-ri_t));
        ji.fixed_view_mut::<3, 3>(O_P, O_R).copy_from(&skew(&a_p));
        ji.fixed_view_mut::<3, 3>(O_P, O_V).copy_from(&(-ri_t * t));
        ji.fixed_view_mut::<3, 3>(O_P, O_BA)
            .copy_from(&(-pre.j_p_ba()));
        ji.fixed_view_mut::<3, 3>(O_P, O_BG)
            .copy_from(&(-pre.j_p_bg()));
        ji.fixed_view_mut::<3, 3>(O_R, O_R)
            .copy_from(&(-jr_inv * rj_t_ri));
        // ∂/∂bg of Log((δq·Exp(J·δbg))⁻¹·X): −Jr⁻¹(r)·Exp(r)ᵀ·Jr(J·δbg)·J_q_bg.
        let phi = pre.j_q_bg() * (xi.bg - pre.lin_bg);
        let exp_r_t = exp_so3(&r_q).inverse().to_rotation_matrix().into_inner();
        ji.fixed_view_mut::<3, 3>(O_R, O_BG)
            .copy_from(&(-jr_inv * exp_r_t * right_jacobian(&phi) * pre.j_q_bg()));
        ji.fixed_view_mut::<3, 3>(O_V, O_R).copy_from(&skew(&a_v));
        ji.fixed_view_mut::<3, 3>(O_V, O_V).copy_from(&(-ri_t));
        ji.fixed_view_mut::<3, 3>(O_V, O_BA)
            .copy_from(&(-pre.j_v_ba()));
        ji.fixed_view_mut::<3, 3>(O_V, O_BG)
            .copy_from(&(-pre.j_v_bg()));
        ji.fixed_view_mut::<3, 3>(O_BA, O_BA).copy_from(&(-id));
        ji.fixed_view_mut::<3, 3>(O_BG, O_BG).copy_from(&(-id));

        let mut jj = Matrix15::zeros();
        jj.fixed_view_mut::<3, 3>(O_P, O_P).copy_from(&ri_t);
        jj.fixed_view_mut::<3, 3>(O_R, O_R).copy_from(&jr_inv);
        jj.fixed_view_mut::<3, 3>(O_V, O_V).copy_from(&ri_t);
        jj.fixed_view_mut::<3, 3>(O_BA, O_BA).copy_from(&id);
        jj.fixed_view_mut::<3, 3>(O_BG, O_BG).copy_from(&id);
        (r, ji, jj)
    }
}

impl FrameFactor for ImuFactor<'_> {
    fn frames(&self) -> Vec<usize> {
        vec![self.i, self.j]
    }

    fn linearize(&self, states: &[FrameState]) -> Option<Linearization> {
        let (r, ji, jj) = self.evaluate_raw(&states[self.i], &states[self.j]);
        let r = self.sqrt_info * r;
        if !r.iter().all(|x| x.is_finite()) {
            return None;
        }
        let to_d = |m: Matrix15| DMatrix::from_iterator(15, 15, m.iter().cloned());
        Some(Linearization {
            residual: DVector::from_iterator(15, r.iter().cloned()),
            jacobians: vec![to_d(self.sqrt_info * ji), to_d(self.sqrt_info * jj)],
        })
    }

    fn name(&self) -> &'static str {
        "imu"
    }

    fn cost(&self, states: &[FrameState]) -> Option<f64> {
        let (.., r) = self.residual_parts(&states[self.i], &states[self.j]);
        let c = 0.5 * (self.sqrt_info * r).norm_squared();
        c.is_finite().then_some(c)
    }

    /// `JᵀJ`, `Jᵀr` from the fixed-size 15×15 blocks (no dynamic matrices per block product).
    fn normal_equations(&self, states: &[FrameState]) -> Option<DenseNormal> {
        let (r, ji, jj) = self.evaluate_raw(&states[self.i], &states[self.j]);
        let (r, ji, jj) = (self.sqrt_info * r, self.sqrt_info * ji, self.sqrt_info * jj);
        if !all_finite(&r, &ji, &jj) {
            return None;
        }
        let mut h = DMatrix::zeros(30, 30);
        let hij = ji.tr_mul(&jj);
        h.fixed_view_mut::<15, 15>(0, 0).copy_from(&ji.tr_mul(&ji));
        h.fixed_view_mut::<15, 15>(0, 15).copy_from(&hij);
        h.fixed_view_mut::<15, 15>(15, 0)
            .copy_from(&hij.transpose());
        h.fixed_view_mut::<15, 15>(15, 15)
            .copy_from(&jj.tr_mul(&jj));
        let mut g = DVector::zeros(30);
        g.fixed_rows_mut::<15>(0).copy_from(&ji.tr_mul(&r));
        g.fixed_rows_mut::<15>(15).copy_from(&jj.tr_mul(&r));
        Some(DenseNormal {
            h,
            g,
            cost: 0.5 * r.norm_squared(),
        })
    }

    /// The blocks of [`Self::normal_equations`] written straight into the window's system, as
    /// `Jᵀ·(Ω·J)` with the zero 3×3 blocks of the raw Jacobians skipped (`J_j` is block
    /// diagonal, `J_i` has 13 of 25 blocks): ~2.5× fewer multiplications than the whitened
    /// dense products.
    fn accumulate(&self, states: &[FrameState], sys: FrameSystem<'_>) -> Option<f64> {
        let FrameSystem { hxx, gx } = sys;
        let (r, ji, jj) = self.evaluate_raw(&states[self.i], &states[self.j]);
        if !all_finite(&r, &ji, &jj) {
            return None;
        }
        let (mi, mj) = (block_mask(&ji), block_mask(&jj));
        let oi = mul_block_sparse(&self.info, &ji, &mi);
        let oj = mul_block_sparse(&self.info, &jj, &mj);
        let (a, b) = (self.i * 15, self.j * 15);
        let hij = tr_mul_block_sparse(&ji, &mi, &oj);
        let mut blk = hxx.fixed_view_mut::<15, 15>(a, a);
        blk += tr_mul_block_sparse(&ji, &mi, &oi);
        let mut blk = hxx.fixed_view_mut::<15, 15>(a, b);
        blk += hij;
        let mut blk = hxx.fixed_view_mut::<15, 15>(b, a);
        blk += hij.transpose();
        let mut blk = hxx.fixed_view_mut::<15, 15>(b, b);
        blk += tr_mul_block_sparse(&jj, &mj, &oj);
        let mut gs = gx.fixed_rows_mut::<15>(a);
        gs += oi.tr_mul(&r);
        let mut gs = gx.fixed_rows_mut::<15>(b);
        gs += oj.tr_mul(&r);
        let cost = 0.5 * r.dot(&(self.info * r));
        cost.is_finite().then_some(cost)
    }
}

/// The residual and both Jacobians are finite (else the factor is left out of the system).
fn all_finite(r: &SVector<f64, 15>, ji: &Matrix15, jj: &Matrix15) -> bool {
    r.iter()
        .chain(ji.iter())
        .chain(jj.iter())
        .all(|x| x.is_finite())
}

/// Which 3×3 blocks of a 15×15 matrix are non-zero (`[block row][block column]`).
fn block_mask(j: &Matrix15) -> [[bool; 5]; 5] {
    let mut m = [[false; 5]; 5];
    for (b, row) in m.iter_mut().enumerate() {
        for (c, x) in row.iter_mut().enumerate() {
            *x = j.fixed_view::<3, 3>(3 * b, 3 * c).iter().any(|v| *v != 0.0);
        }
    }
    m
}

/// `Ω·J`, skipping the zero blocks of `J` given by `mask`.
fn mul_block_sparse(omega: &Matrix15, j: &Matrix15, mask: &[[bool; 5]; 5]) -> Matrix15 {
    let mut out = Matrix15::zeros();
    // Block row b outer, block column c inner: each output block still sums over b in
    // increasing order.
    for (b, row) in mask.iter().enumerate() {
        for (c, &nonzero) in row.iter().enumerate() {
            if nonzero {
                let mut o = out.fixed_view_mut::<15, 3>(0, 3 * c);
                o += omega.fixed_view::<15, 3>(0, 3 * b) * j.fixed_view::<3, 3>(3 * b, 3 * c);
            }
        }
    }
    out
}

/// `Jᵀ·M`, skipping the zero blocks of `J` given by `mask`.
fn tr_mul_block_sparse(j: &Matrix15, mask: &[[bool; 5]; 5], m: &Matrix15) -> Matrix15 {
    let mut out = Matrix15::zeros();
    for (b, row) in mask.iter().enumerate() {
        for (c, &nonzero) in row.iter().enumerate() {
            if nonzero {
                let mut o = out.fixed_view_mut::<3, 15>(3 * c, 0);
                o += j.fixed_view::<3, 3>(3 * b, 3 * c).transpose()
                    * m.fixed_view::<3, 15>(3 * b, 0);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factors::test_support::{check_frame_factor, random_state, rng};
    use crate::preintegration::ImuNoise;
    use crate::synthetic::LissajousTrajectory;

    fn preintegration(t0: f64, t1: f64) -> Preintegration {
        let tr = LissajousTrajectory::aggressive();
        let s = tr.imu(t0, t1, 1000.0);
        let noise = ImuNoise {
            acc_n: 0.08,
            gyr_n: 0.004,
            acc_w: 0.02,
            gyr_w: 5e-4,
        };
        Preintegration::over(
            &s,
            Vector3::new(0.01, -0.02, 0.03),
            Vector3::new(0.001, 0.002, -0.001),
            noise,
        )
        .unwrap()
    }

    /// Analytic Jacobians against central differences at random states whose biases are away
    /// from the linearisation point (so the bias-correction terms are exercised).
    #[test]
    fn jacobians_match_finite_differences() {
        let pre = preintegration(0.4, 0.5);
        let f = ImuFactor::new(0, 1, &pre).unwrap();
        let mut r = rng(7);
        for _ in 0..5 {
            let states = vec![random_state(&mut r, 0.0), random_state(&mut r, 0.1)];
            check_frame_factor(&f, &states);
        }
    }

    /// At the true states (and the biases the measurements were integrated with) the residual
    /// is at the level of the integration error.
    #[test]
    fn residual_vanishes_on_the_true_motion() {
        let tr = LissajousTrajectory::aggressive();
        let mut pre = preintegration(1.0, 1.1);
        pre.repropagate(Vector3::zeros(), Vector3::zeros());
        let f = ImuFactor::new(0, 1, &pre).unwrap();
        let st = |t: f64| {
            let s = tr.state(t);
            s.frame_state(t)
        };
        let (r, _, _) = f.evaluate_raw(&st(1.0), &st(1.1));
        assert!(r.norm() < 1e-4, "{r}");
        // A wrong end velocity shows up in r_v.
        let mut bad = st(1.1);
        bad.v.x += 0.1;
        let (r, _, _) = f.evaluate_raw(&st(1.0), &bad);
        assert!(r.fixed_rows::<3>(O_V).norm() > 0.09);
    }

    #[test]
    fn degenerate_intervals_are_refused() {
        let noise = ImuNoise {
            acc_n: 0.08,
            gyr_n: 0.004,
            acc_w: 0.02,
            gyr_w: 5e-4,
        };
        let pre = Preintegration::new(
            Vector3::zeros(),
            Vector3::zeros(),
            Vector3::zeros(),
            Vector3::zeros(),
            noise,
        );
        assert!(ImuFactor::new(0, 1, &pre).is_none());
    }
}
