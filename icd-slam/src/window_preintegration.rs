//! The IMU over the network's window `[t_i − Δt_w, t_i]` that ends at a window frame, integrated
//! so that the displacement factor (`factors::displacement`) can predict what the network
//! measures, `p(t_i) − p(t_i − Δt_w)`, from frame i's state alone.
//!
//! Owns: a forward preintegration over the window (frame 0 = the body at the window's start),
//! `α = ∬ R_0ᵀR(f − b_a)`, `β = ∫ R_0ᵀR(f − b_a)`, `γ = R_0ᵀR_i` (VINS `integration_base.h`'s
//! δp, δv, δq, with the same midpoint mean propagation at the IMU rate), its first-order bias
//! Jacobians, the covariance of `(α, θ, β)` from the IMU white noise, and from them the
//! *backward* term `u = γᵀ(α − Δt_w·β)` with its bias Jacobians and covariance. It must not know
//! window states, NN measurements or residual weighting (that is the factor).
//!
//! Derivation (VINS's preintegrated kinematics, `G = (0, 0, g)`, `T = Δt_w`, start 0, end i):
//! `p_i = p_0 + v_0·T − ½G·T² + R_0·α`, `v_i = v_0 − G·T + R_0·β`, `R_i = R_0·γ`. Eliminating
//! `v_0 = v_i + G·T − R_0·β` and `R_0 = R_i·γᵀ`:
//!
//! `p_i − p_0 = v_i·T + ½G·T² + R_i·γᵀ(α − T·β) = v_i·T + ½G·T² + R_i·u`.
//!
//! So the displacement over the last second is a function of frame i's velocity, attitude and
//! (through `u`) biases, and of the IMU samples; no state one second back is needed. `u` is
//! `−∫₀ᵀ s·R_iᵀR(s)(f − b_a) ds` (s from the window's start), i.e. the IMU integrated
//! backwards from frame i.
//!
//! Mean vs covariance: the mean is integrated at the IMU rate (it is the measurement model and
//! must be exact), the bias Jacobians and the covariance on a coarser grid of `cov_step_s`
//! (default 10 ms: ten 1-kHz samples) with the continuous-time error dynamics
//! `δα̇ = δβ`, `δθ̇ = −[ω̂]×δθ − δb_g − n_g`, `δβ̇ = −R[â]×δθ − R·δb_a − R·n_a`, discretised per
//! block at its mid rotation. Over a 1-s window the block error is O(|ω|·10 ms) ≈ 3 % of the
//! covariance (tested against the full-rate VINS propagation), and the cost is ~1/10 of it: a
//! full-rate 15×15 propagation of every 1-s window at the network's 10 Hz would be ten times the
//! estimator's whole IMU integration (measured: `examples/bench_window`, BENCHMARKS.md). Noise:
//! VINS's per-sample `ACC_N`, `GYR_N` at sample period `dt` correspond to the continuous
//! densities `q = N²·dt/2` (`ImuNoise::from_densities`), which is what the coarse blocks use.

use crate::SlamError;
use crate::geometry::{delta_q_first_order, exp_so3, right_jacobian, skew};
use crate::preintegration::ImuNoise;
use icd_data::ImuSample;
use nalgebra::{Matrix3, SMatrix, UnitQuaternion, Vector3};

/// 9×9 covariance of `(δα, δθ, δβ)`.
pub type Matrix9 = SMatrix<f64, 9, 9>;
/// `∂(α, θ, β)/∂(b_a, b_g)`.
pub type Matrix9x6 = SMatrix<f64, 9, 6>;

/// Default block length of the covariance / bias-Jacobian propagation \[s\].
pub const DEFAULT_COV_STEP_S: f64 = 0.01;

/// Bias change beyond which the first-order correction is not trusted and the window is
/// re-integrated (the thresholds of `Preintegration::needs_repropagation`, VINS's disabled check).
const REPROPAGATE_BA: f64 = 0.10;
const REPROPAGATE_BG: f64 = 0.01;

/// The backward term `u = γᵀ(α − T·β)` at some biases and its Jacobians.
#[derive(Debug, Clone, Copy)]
pub struct BackwardTerm {
    pub u: Vector3<f64>,
    pub du_dba: Matrix3<f64>,
    pub du_dbg: Matrix3<f64>,
}

/// The preintegrated IMU over one network window (module docs).
#[derive(Debug, Clone)]
pub struct WindowPreintegration {
    /// Bias linearisation point.
    pub lin_ba: Vector3<f64>,
    pub lin_bg: Vector3<f64>,
    /// Window start and end on the IMU clock \[s\].
    pub t_start: f64,
    pub t_end: f64,
    pub sum_dt: f64,
    pub alpha: Vector3<f64>,
    pub gamma: UnitQuaternion<f64>,
    pub beta: Vector3<f64>,
    /// `∂(α, θ, β)/∂(b_a, b_g)` (rows α, θ, β; columns b_a, b_g).
    pub jacobian: Matrix9x6,
    /// Covariance of `(δα, δθ, δβ)` from the accelerometer and gyroscope white noise.
    pub covariance: Matrix9,
    samples: Vec<ImuSample>,
    noise: ImuNoise,
    cov_step_s: f64,
}

impl WindowPreintegration {
    /// Integrates `samples` (sorted, strictly increasing, the first at the window's start and
    /// the last at its end) at biases `(ba, bg)`.
    pub fn new(
        samples: Vec<ImuSample>,
        ba: Vector3<f64>,
        bg: Vector3<f64>,
        noise: ImuNoise,
        cov_step_s: f64,
    ) -> Result<Self, SlamError> {
        if samples.len() < 2 {
            return Err(SlamError::BadImu(
                "a network window needs at least two IMU samples".into(),
            ));
        }
        for w in samples.windows(2) {
            let dt = w[1].t_s - w[0].t_s;
            if !(dt > 0.0 && dt.is_finite()) {
                return Err(SlamError::BadImu(format!(
                    "window samples at {} and {} are not increasing",
                    w[0].t_s, w[1].t_s
                )));
            }
        }
        if !samples.iter().all(|s| {
            s.acc_m_s2
                .iter()
                .chain(s.gyro_rad_s.iter())
                .all(|x| x.is_finite())
        }) {
            return Err(SlamError::BadImu(
                "non-finite sample in a network window".into(),
            ));
        }
        let mut w = Self {
            lin_ba: ba,
            lin_bg: bg,
            t_start: samples[0].t_s,
            t_end: samples[samples.len() - 1].t_s,
            sum_dt: 0.0,
            alpha: Vector3::zeros(),
            gamma: UnitQuaternion::identity(),
            beta: Vector3::zeros(),
            jacobian: Matrix9x6::zeros(),
            covariance: Matrix9::zeros(),
            samples,
            noise,
            cov_step_s: cov_step_s.max(0.0),
        };
        w.integrate();
        Ok(w)
    }

    /// Re-integrates at a new bias linearisation point.
    pub fn repropagate(&mut self, ba: Vector3<f64>, bg: Vector3<f64>) {
        self.lin_ba = ba;
        self.lin_bg = bg;
        self.integrate();
    }

    /// True when `(ba, bg)` is outside the first-order region around the linearisation point.
    pub fn needs_repropagation(&self, ba: &Vector3<f64>, bg: &Vector3<f64>) -> bool {
        (ba - self.lin_ba).norm() > REPROPAGATE_BA || (bg - self.lin_bg).norm() > REPROPAGATE_BG
    }

    /// Number of IMU samples in the window.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Never true (a window has at least two samples); for clippy's `len` convention.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Midpoint mean (VINS `midPointIntegration`) over every sample pair; bias Jacobians and
    /// covariance over blocks of `cov_step_s` (module docs).
    fn integrate(&mut self) {
        let (ba, bg) = (self.lin_ba, self.lin_bg);
        let n = self.samples.len();
        let total = self.samples[n - 1].t_s - self.samples[0].t_s;
        // The sensor's sample period: the median interval (the runner's interpolated frame-time
        // samples split some intervals and must not count as extra samples).
        let mut dts: Vec<f64> = self
            .samples
            .windows(2)
            .map(|w| w[1].t_s - w[0].t_s)
            .collect();
        let mid = dts.len() / 2;
        let dt_sample = *dts.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1;
        let q_acc = self.noise.acc_n * self.noise.acc_n * dt_sample / 2.0;
        let q_gyr = self.noise.gyr_n * self.noise.gyr_n * dt_sample / 2.0;

        let (mut alpha, mut beta) = (Vector3::zeros(), Vector3::zeros());
        let mut gamma = UnitQuaternion::identity();
        let mut jac = Matrix9x6::zeros();
        let mut cov = Matrix9::zeros();
        // The block being accumulated: its duration, Σ dt·(f − b_a) and Σ dt·(ω − b_g) in the
        // body frame, and the rotation at its start.
        let mut blk = Block::new(gamma);
        for k in 0..n - 1 {
            let (s0, s1) = (&self.samples[k], &self.samples[k + 1]);
            let dt = s1.t_s - s0.t_s;
            let r0 = gamma.to_rotation_matrix().into_inner();
            let w_hat = 0.5 * (s0.gyro_rad_s + s1.gyro_rad_s) - bg;
            let g1 = UnitQuaternion::new_normalize(
                (gamma * delta_q_first_order(&(w_hat * dt))).into_inner(),
            );
            let r1 = g1.to_rotation_matrix().into_inner();
            let a_hat = 0.5 * (r0 * (s0.acc_m_s2 - ba) + r1 * (s1.acc_m_s2 - ba));
            alpha += beta * dt + 0.5 * a_hat * dt * dt;
            beta += a_hat * dt;
            gamma = g1;

            let f_mid = 0.5 * (s0.acc_m_s2 + s1.acc_m_s2) - ba;
            blk.add(dt, f_mid, w_hat);
            if blk.dt >= self.cov_step_s || k + 2 == n {
                blk.apply(gamma, &mut jac, &mut cov, q_acc, q_gyr);
                blk = Block::new(gamma);
            }
        }
        self.alpha = alpha;
        self.beta = beta;
        self.gamma = gamma;
        self.jacobian = jac;
        self.covariance = cov;
        self.sum_dt = total;
    }

    /// First-order bias-corrected `(α, γ, β)` (as `Preintegration::corrected`).
    pub fn corrected(
        &self,
        ba: &Vector3<f64>,
        bg: &Vector3<f64>,
    ) -> (Vector3<f64>, UnitQuaternion<f64>, Vector3<f64>) {
        let (dba, dbg) = (ba - self.lin_ba, bg - self.lin_bg);
        let j = &self.jacobian;
        let alpha =
            self.alpha + j.fixed_view::<3, 3>(0, 0) * dba + j.fixed_view::<3, 3>(0, 3) * dbg;
        let gamma = self.gamma * exp_so3(&(j.fixed_view::<3, 3>(3, 3) * dbg));
        let beta = self.beta + j.fixed_view::<3, 3>(6, 0) * dba + j.fixed_view::<3, 3>(6, 3) * dbg;
        (alpha, gamma, beta)
    }

    /// `u = γᵀ(α − T·β)` at `(ba, bg)` with its exact Jacobians under the first-order
    /// correction: `∂u/∂b_a = γᵀ(J_α,ba − T·J_β,ba)` and, with `φ = J_θ,bg·δb_g`,
    /// `∂u/∂b_g = [u]×·Jr(φ)·J_θ,bg + γᵀ(J_α,bg − T·J_β,bg)` (from
    /// `Exp(φ + δ)ᵀ = Exp(−Jr(φ)δ)·Exp(φ)ᵀ`).
    pub fn backward_term(&self, ba: &Vector3<f64>, bg: &Vector3<f64>) -> BackwardTerm {
        let t = self.sum_dt;
        let (u, gt) = self.backward_u(ba, bg);
        let j = &self.jacobian;
        let j_q_bg = j.fixed_view::<3, 3>(3, 3).into_owned();
        let phi = j_q_bg * (bg - self.lin_bg);
        let du_dba = gt * (j.fixed_view::<3, 3>(0, 0) - t * j.fixed_view::<3, 3>(6, 0));
        let du_dbg = skew(&u) * right_jacobian(&phi) * j_q_bg
            + gt * (j.fixed_view::<3, 3>(0, 3) - t * j.fixed_view::<3, 3>(6, 3));
        BackwardTerm { u, du_dba, du_dbg }
    }

    /// `u` at `(ba, bg)` and the corrected `γᵀ` (the cost path: no Jacobians).
    pub fn backward_u(&self, ba: &Vector3<f64>, bg: &Vector3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
        let (alpha, gamma, beta) = self.corrected(ba, bg);
        let gt = gamma.inverse().to_rotation_matrix().into_inner();
        (gt * (alpha - self.sum_dt * beta), gt)
    }

    /// Covariance of `u` (body frame at the window's end) from the IMU noise, at the
    /// linearisation point: `G·P·Gᵀ` with `G = ∂u/∂(δα, δθ, δβ) = [γᵀ, [u]×, −T·γᵀ]` (a right
    /// perturbation `γ·Exp(δθ)` turns `γᵀw` into `γᵀw + [γᵀw]×δθ`).
    pub fn backward_covariance(&self) -> Matrix3<f64> {
        let t = self.sum_dt;
        let gt = self.gamma.inverse().to_rotation_matrix().into_inner();
        let u = gt * (self.alpha - t * self.beta);
        let mut g = SMatrix::<f64, 3, 9>::zeros();
        g.fixed_view_mut::<3, 3>(0, 0).copy_from(&gt);
        g.fixed_view_mut::<3, 3>(0, 3).copy_from(&skew(&u));
        g.fixed_view_mut::<3, 3>(0, 6).copy_from(&(-t * gt));
        let c = g * self.covariance * g.transpose();
        0.5 * (c + c.transpose())
    }
}

/// One block of the coarse covariance / bias-Jacobian propagation.
struct Block {
    dt: f64,
    /// Σ dt·(f − b_a) and Σ dt·(ω − b_g), body frame.
    f_dt: Vector3<f64>,
    w_dt: Vector3<f64>,
    r_start: UnitQuaternion<f64>,
}

impl Block {
    fn new(r_start: UnitQuaternion<f64>) -> Self {
        Self {
            dt: 0.0,
            f_dt: Vector3::zeros(),
            w_dt: Vector3::zeros(),
            r_start,
        }
    }

    fn add(&mut self, dt: f64, f: Vector3<f64>, w: Vector3<f64>) {
        self.dt += dt;
        self.f_dt += f * dt;
        self.w_dt += w * dt;
    }

    /// `x ← F·x + B·δb + noise` for one block of length `Δ` at the block's mid rotation:
    /// `F = [[I, −½R[â]×Δ², IΔ], [0, Exp(−ω̂Δ), 0], [0, −R[â]×Δ, I]]`, bias inputs
    /// `α: (−½RΔ², ⅙R[â]×Δ³)`, `θ: (0, −Jr(ω̂Δ)Δ)`, `β: (−RΔ, ½R[â]×Δ²)` (the last columns are
    /// the in-block coupling of `δb_g` through `δθ`, as VINS's `F_p,bg`, `F_v,bg`), and white
    /// noise `θ: q_g·Δ`, `β: q_a·Δ`, `α: q_a·Δ³/3`, `αβ: q_a·Δ²/2`.
    fn apply(
        &self,
        r_end: UnitQuaternion<f64>,
        jac: &mut Matrix9x6,
        cov: &mut Matrix9,
        q_acc: f64,
        q_gyr: f64,
    ) {
        let d = self.dt;
        if !(d > 0.0) {
            return;
        }
        let a = self.f_dt / d;
        let w = self.w_dt / d;
        let r_mid = self
            .r_start
            .slerp(&r_end, 0.5)
            .to_rotation_matrix()
            .into_inner();
        let ra = r_mid * skew(&a);
        let id = Matrix3::identity();
        let e = exp_so3(&(-w * d)).to_rotation_matrix().into_inner();
        let mut f = Matrix9::identity();
        f.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-0.5 * ra * d * d));
        f.fixed_view_mut::<3, 3>(0, 6).copy_from(&(id * d));
        f.fixed_view_mut::<3, 3>(3, 3).copy_from(&e);
        f.fixed_view_mut::<3, 3>(6, 3).copy_from(&(-ra * d));
        let mut b = Matrix9x6::zeros();
        b.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(-0.5 * r_mid * d * d));
        b.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(ra * (d * d * d / 6.0)));
        b.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(-right_jacobian(&(w * d)) * d));
        b.fixed_view_mut::<3, 3>(6, 0).copy_from(&(-r_mid * d));
        b.fixed_view_mut::<3, 3>(6, 3)
            .copy_from(&(0.5 * ra * d * d));
        *jac = f * *jac + b;
        let mut c = f * *cov * f.transpose();
        for k in 0..3 {
            c[(3 + k, 3 + k)] += q_gyr * d;
            c[(6 + k, 6 + k)] += q_acc * d;
            c[(k, k)] += q_acc * d * d * d / 3.0;
            c[(k, 6 + k)] += q_acc * d * d / 2.0;
            c[(6 + k, k)] += q_acc * d * d / 2.0;
        }
        *cov = c;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preintegration::{O_P, O_R, O_V, Preintegration};
    use crate::synthetic::LissajousTrajectory;
    use icd_data::GRAVITY_M_S2;

    fn noise() -> ImuNoise {
        // The Davis calibration's densities at 1 kHz (`ImuNoise::from_densities`).
        ImuNoise {
            acc_n: 0.1 * (2.0f64 * 1000.0).sqrt(),
            gyr_n: 0.05 * (2.0f64 * 1000.0).sqrt(),
            acc_w: 0.002 * 1000f64.sqrt(),
            gyr_w: 4e-5 * 1000f64.sqrt(),
        }
    }

    fn window(
        traj: &LissajousTrajectory,
        t_end: f64,
        ba: Vector3<f64>,
        bg: Vector3<f64>,
    ) -> WindowPreintegration {
        let samples = traj.imu(t_end - 1.0, t_end, 1000.0);
        WindowPreintegration::new(samples, ba, bg, noise(), DEFAULT_COV_STEP_S).unwrap()
    }

    /// On exact IMU samples of analytic motion, `v_i·T + ½G·T² + R_i·u` is the true
    /// displacement over the window (the midpoint rule's error only), for racing-like motion.
    #[test]
    fn backward_term_gives_the_true_displacement() {
        let traj = LissajousTrajectory::aggressive();
        for t_end in [1.3, 2.7, 4.05] {
            let w = window(&traj, t_end, Vector3::zeros(), Vector3::zeros());
            let (s0, s1) = (traj.state(t_end - 1.0), traj.state(t_end));
            let g = Vector3::new(0.0, 0.0, GRAVITY_M_S2);
            let u = w.backward_term(&Vector3::zeros(), &Vector3::zeros()).u;
            let d = s1.v * w.sum_dt + 0.5 * g * w.sum_dt * w.sum_dt + s1.q * u;
            let err = (d - (s1.p - s0.p)).norm();
            assert!(err < 2e-5, "t_end {t_end}: {err} m off ({})", s1.p - s0.p);
            // The mean velocity of the second (the paper's reading) is metres per second off.
            let lag = ((s1.p - s0.p) - s1.v * w.sum_dt).norm();
            assert!(lag > 0.3, "{lag}");
        }
    }

    /// The first-order bias correction against re-integration at the perturbed biases: the
    /// corrected `u` is within a few percent of the exact change.
    #[test]
    fn bias_jacobians_match_reintegration() {
        let traj = LissajousTrajectory::aggressive();
        let (ba, bg) = (
            Vector3::new(0.05, -0.1, 0.08),
            Vector3::new(0.01, 0.02, -0.015),
        );
        let w = window(&traj, 2.5, ba, bg);
        let dba = Vector3::new(0.03, 0.02, -0.04);
        let dbg = Vector3::new(-0.004, 0.003, 0.005);
        for (da, dg) in [(dba, Vector3::zeros()), (Vector3::zeros(), dbg), (dba, dbg)] {
            let exact = window(&traj, 2.5, ba + da, bg + dg)
                .backward_term(&(ba + da), &(bg + dg))
                .u;
            let base = w.backward_term(&ba, &bg).u;
            let approx = w.backward_term(&(ba + da), &(bg + dg)).u;
            let rel = (approx - exact).norm() / (exact - base).norm();
            assert!(rel < 0.05, "relative error {rel} for δba {da:?} δbg {dg:?}");
        }
    }

    /// The analytic `∂u/∂b` equals central differences of `backward_term` itself.
    #[test]
    fn backward_term_jacobians_are_exact() {
        let traj = LissajousTrajectory::aggressive();
        let (ba, bg) = (
            Vector3::new(0.05, -0.1, 0.08),
            Vector3::new(0.01, 0.02, -0.015),
        );
        let w = window(&traj, 3.3, ba, bg);
        // Evaluate away from the linearisation point so Jr(φ) ≠ I matters.
        let (ba1, bg1) = (
            ba + Vector3::new(0.02, 0.0, -0.01),
            bg + Vector3::new(0.004, -0.003, 0.002),
        );
        let bt = w.backward_term(&ba1, &bg1);
        let mut analytic = nalgebra::DMatrix::zeros(3, 6);
        analytic.view_mut((0, 0), (3, 3)).copy_from(&bt.du_dba);
        analytic.view_mut((0, 3), (3, 3)).copy_from(&bt.du_dbg);
        let f = |d: &nalgebra::DVector<f64>| {
            let da = Vector3::new(d[0], d[1], d[2]);
            let dg = Vector3::new(d[3], d[4], d[5]);
            let u = w.backward_term(&(ba1 + da), &(bg1 + dg)).u;
            nalgebra::DVector::from_column_slice(u.as_slice())
        };
        crate::assert_jacobian!("backward term", f, analytic);
    }

    /// The coarse covariance and bias Jacobians against VINS's full-rate 15×15 propagation
    /// (`Preintegration`, an independent implementation) on the same samples.
    #[test]
    fn coarse_covariance_matches_the_full_rate_propagation() {
        let traj = LissajousTrajectory::aggressive();
        let samples = traj.imu(1.5, 2.5, 1000.0);
        let (ba, bg) = (
            Vector3::new(0.05, -0.1, 0.08),
            Vector3::new(0.01, 0.02, -0.015),
        );
        let w = WindowPreintegration::new(samples.clone(), ba, bg, noise(), DEFAULT_COV_STEP_S)
            .unwrap();
        let p = Preintegration::over(&samples, ba, bg, noise()).unwrap();
        // Same mean (the same midpoint rule).
        assert!((p.delta_p - w.alpha).norm() < 1e-12);
        assert!((p.delta_v - w.beta).norm() < 1e-12);
        assert!(p.delta_q.angle_to(&w.gamma) < 1e-12);
        let idx = [O_P, O_R, O_V];
        let mut full = Matrix9::zeros();
        for (a, &ia) in idx.iter().enumerate() {
            for (b, &ib) in idx.iter().enumerate() {
                full.fixed_view_mut::<3, 3>(3 * a, 3 * b)
                    .copy_from(&p.covariance.fixed_view::<3, 3>(ia, ib));
            }
        }
        let rel = (full - w.covariance).norm() / full.norm();
        assert!(rel < 0.05, "covariance relative error {rel}");
        // The u covariance, the quantity the factor uses.
        let t = w.sum_dt;
        let gt = w.gamma.inverse().to_rotation_matrix().into_inner();
        let u = gt * (w.alpha - t * w.beta);
        let mut g = SMatrix::<f64, 3, 9>::zeros();
        g.fixed_view_mut::<3, 3>(0, 0).copy_from(&gt);
        g.fixed_view_mut::<3, 3>(0, 3).copy_from(&skew(&u));
        g.fixed_view_mut::<3, 3>(0, 6).copy_from(&(-t * gt));
        let cu_full = g * full * g.transpose();
        let rel_u = (cu_full - w.backward_covariance()).norm() / cu_full.norm();
        assert!(rel_u < 0.05, "u covariance relative error {rel_u}");
        let jb = [
            (0, p.j_p_ba(), 0),
            (0, p.j_p_bg(), 3),
            (3, p.j_q_bg(), 3),
            (6, p.j_v_ba(), 0),
            (6, p.j_v_bg(), 3),
        ];
        for (row, full_block, col) in jb {
            let coarse = w.jacobian.fixed_view::<3, 3>(row, col).into_owned();
            let rel = (full_block - coarse).norm() / full_block.norm();
            assert!(
                rel < 0.05,
                "bias Jacobian block ({row}, {col}) relative error {rel}"
            );
        }
    }

    #[test]
    fn rejects_bad_windows() {
        let s = |t: f64| ImuSample {
            t_s: t,
            gyro_rad_s: Vector3::zeros(),
            acc_m_s2: Vector3::new(0.0, 0.0, GRAVITY_M_S2),
        };
        let z = Vector3::zeros();
        assert!(WindowPreintegration::new(vec![s(0.0)], z, z, noise(), 0.01).is_err());
        assert!(WindowPreintegration::new(vec![s(0.0), s(0.0)], z, z, noise(), 0.01).is_err());
        let mut bad = s(0.5);
        bad.acc_m_s2.x = f64::NAN;
        assert!(WindowPreintegration::new(vec![s(0.0), bad], z, z, noise(), 0.01).is_err());
        // At rest the window predicts no displacement.
        let rest: Vec<_> = (0..=1000).map(|k| s(k as f64 * 1e-3)).collect();
        let w = WindowPreintegration::new(rest, z, z, noise(), 0.01).unwrap();
        let u = w.backward_term(&z, &z).u;
        let d = 0.5 * Vector3::new(0.0, 0.0, GRAVITY_M_S2) * w.sum_dt * w.sum_dt + u;
        assert!(d.norm() < 1e-12, "{d}");
    }
}
