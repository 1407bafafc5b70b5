//! IMU preintegration between two window frames, exactly as VINS-Fusion's
//! `factor/integration_base.h`: midpoint mean propagation, the 15×15 error-state Jacobian and
//! covariance (`J ← F·J`, `P ← F·P·Fᵀ + V·Q·Vᵀ`), first-order bias correction and
//! repropagation from the stored raw samples.
//!
//! Owns the deltas `δp, δq, δv` (frame i, gravity-free), their bias Jacobians and covariance.
//! It must not know about window states or residual weighting (that is `factors::imu`).
//!
//! Error-state order is VINS's `StateOrder`: `[δp(0), δθ(3), δv(6), δba(9), δbg(12)]`.
//!
//! Deviations from VINS, and why:
//! * The bias-corrected rotation is `δq ⊗ Exp(J_q_bg·δbg)` instead of `δq ⊗ [1, ½J_q_bg·δbg]`
//!   (unnormalised in VINS). They agree to first order; `Exp` keeps the IMU factor's rotation
//!   residual exactly differentiable (see `geometry`).
//! * `push` rejects non-finite or non-positive `dt` and non-finite samples with an error instead
//!   of integrating NaN into the window.

use crate::SlamError;
use crate::geometry::{delta_q_first_order, exp_so3, skew};
use nalgebra::{Matrix3, SMatrix, UnitQuaternion, Vector3};

/// 15×15 matrix of the preintegration error state.
pub type Matrix15 = SMatrix<f64, 15, 15>;
type Matrix15x18 = SMatrix<f64, 15, 18>;
type Matrix18 = SMatrix<f64, 18, 18>;

/// Offsets of the error-state blocks (VINS `StateOrder`).
/// An IMU step longer than this is a gap in the log \[s\]: 1.8 periods of the slowest IMU
/// here (ansfl 120 Hz: 8.3 ms; EuRoC 5 ms, UZH-FPV 1–2 ms), and shorter than a 30-Hz frame
/// interval, the step the runner interpolates across a gap.
pub const GAP_STEP_S: f64 = 0.015;
/// Spread of a racing drone's specific force over a gap \[m/s²\]: 2 g, the order of the
/// UZH-FPV flights' (up to 3–4 g in the turns).
pub const GAP_ACC_SIGMA_M_S2: f64 = 20.0;
/// Spread of its body rate over a gap \[rad/s\] (UZH-FPV flights reach 5–10 rad/s).
pub const GAP_GYRO_SIGMA_RAD_S: f64 = 5.0;

pub const O_P: usize = 0;
pub const O_R: usize = 3;
pub const O_V: usize = 6;
pub const O_BA: usize = 9;
pub const O_BG: usize = 12;

/// IMU noise in VINS's discrete per-sample semantics (`ACC_N, GYR_N, ACC_W, GYR_W` of
/// `parameters.cpp`): the white-noise entries are per-sample standard deviations and the
/// random-walk entries enter through `V_b = I·dt`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ImuNoise {
    pub acc_n: f64,
    pub gyr_n: f64,
    pub acc_w: f64,
    pub gyr_w: f64,
}

impl ImuNoise {
    /// From Kalibr continuous-time densities at sample period `dt`, with the mapping that makes
    /// VINS's covariance equal GTSAM's continuous one (GTSAM `PreintegrationParams`, VINS `integration_base.h`):
    /// `ACC_N = σ_a·√(2/dt)`, `GYR_N = σ_g·√(2/dt)`, `ACC_W = σ_ba/√dt`, `GYR_W = σ_bg/√dt`.
    pub fn from_densities(d: &icd_data::ImuNoiseDensities) -> Self {
        let dt = 1.0 / d.rate_hz;
        Self {
            acc_n: d.accelerometer_noise_density * (2.0 / dt).sqrt(),
            gyr_n: d.gyroscope_noise_density * (2.0 / dt).sqrt(),
            acc_w: d.accelerometer_random_walk / dt.sqrt(),
            gyr_w: d.gyroscope_random_walk / dt.sqrt(),
        }
    }

    /// `Q = diag(ACC_N², GYR_N², ACC_N², GYR_N², ACC_W², GYR_W²)`, one 3×3 block per noise
    /// `n_a0, n_g0, n_a1, n_g1, n_ba, n_bg`.
    fn q_matrix(&self) -> Matrix18 {
        let mut q = Matrix18::zeros();
        let vals = [
            self.acc_n, self.gyr_n, self.acc_n, self.gyr_n, self.acc_w, self.gyr_w,
        ];
        for (b, s) in vals.iter().enumerate() {
            for k in 0..3 {
                q[(3 * b + k, 3 * b + k)] = s * s;
            }
        }
        q
    }
}

/// One raw IMU step as stored for repropagation (`dt_buf/acc_buf/gyr_buf`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuStep {
    pub dt: f64,
    pub acc: Vector3<f64>,
    pub gyr: Vector3<f64>,
}

/// `f·x` for a sparse `f` (F of [`Preintegration::propagate`]), as `(xᵀ·fᵀ)ᵀ`: column `i` of
/// `xᵀ·fᵀ` is a sum of contiguous 15-long columns of `xᵀ` scaled by the non-zeros of row `i`
/// of `f` (vectorisable axpys; a column-by-column sparse product of `f·x` runs on 1–15-long
/// spans instead and was no faster than the dense one). Every entry sums `f[i,k]·x[k,j]` over
/// increasing `k` like nalgebra's dense product; the skipped terms are exact zeros.
fn mul_sparse(f: &Matrix15, x: &Matrix15) -> Matrix15 {
    mul_tr_sparse(&x.transpose(), f).transpose()
}

/// `x·fᵀ` for a sparse `f` with `C` columns: column `j` of the result adds column `k` of `x`
/// times `f[j,k]` for the non-zero `f[j,k]` only, in increasing `k` (nalgebra's order).
fn mul_tr_sparse<const C: usize>(x: &SMatrix<f64, 15, C>, f: &SMatrix<f64, 15, C>) -> Matrix15 {
    let mut out = Matrix15::zeros();
    let xs = x.as_slice();
    for (j, oc) in out.as_mut_slice().chunks_exact_mut(15).enumerate() {
        // A fixed-size accumulator stays in registers across the axpys.
        let mut acc = [0.0f64; 15];
        for k in 0..C {
            let v = f[(j, k)];
            if v != 0.0 {
                let xk: &[f64; 15] = xs[15 * k..15 * k + 15].try_into().expect("15 rows");
                for (a, xv) in acc.iter_mut().zip(xk) {
                    *a += xv * v;
                }
            }
        }
        oc.copy_from_slice(&acc);
    }
    out
}

/// Preintegrated IMU measurement between two frames (VINS `IntegrationBase`).
#[derive(Debug, Clone)]
pub struct Preintegration {
    /// Bias linearisation point.
    pub lin_ba: Vector3<f64>,
    pub lin_bg: Vector3<f64>,
    /// First sample (`linearized_acc/gyr`), the start of every repropagation.
    first_acc: Vector3<f64>,
    first_gyr: Vector3<f64>,
    /// Last sample used (`acc_0/gyr_0` of the next midpoint step).
    acc_prev: Vector3<f64>,
    gyr_prev: Vector3<f64>,
    pub sum_dt: f64,
    pub delta_p: Vector3<f64>,
    pub delta_q: UnitQuaternion<f64>,
    pub delta_v: Vector3<f64>,
    pub jacobian: Matrix15,
    pub covariance: Matrix15,
    buf: Vec<ImuStep>,
    noise: ImuNoise,
    q_noise: Matrix18,
}

impl Preintegration {
    /// Starts an empty preintegration whose first midpoint uses `(acc0, gyr0)` as sample 0.
    pub fn new(
        acc0: Vector3<f64>,
        gyr0: Vector3<f64>,
        ba: Vector3<f64>,
        bg: Vector3<f64>,
        noise: ImuNoise,
    ) -> Self {
        Self {
            lin_ba: ba,
            lin_bg: bg,
            first_acc: acc0,
            first_gyr: gyr0,
            acc_prev: acc0,
            gyr_prev: gyr0,
            sum_dt: 0.0,
            delta_p: Vector3::zeros(),
            delta_q: UnitQuaternion::identity(),
            delta_v: Vector3::zeros(),
            jacobian: Matrix15::identity(),
            covariance: Matrix15::zeros(),
            buf: Vec::new(),
            noise,
            q_noise: noise.q_matrix(),
        }
    }

    /// The noise model this preintegration uses.
    pub fn noise(&self) -> ImuNoise {
        self.noise
    }

    /// The last sample integrated (the next preintegration starts from it, as in VINS).
    pub fn last_sample(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.acc_prev, self.gyr_prev)
    }

    /// Raw steps integrated so far.
    pub fn steps(&self) -> &[ImuStep] {
        &self.buf
    }

    /// The preintegration over consecutive samples: the first is sample 0 ([`Self::new`]), each
    /// further one is pushed `t_k − t_(k−1)` after its predecessor. An error for no samples and
    /// for a sample [`Self::push`] rejects.
    pub fn over<'s>(
        samples: impl IntoIterator<Item = &'s icd_data::ImuSample>,
        ba: Vector3<f64>,
        bg: Vector3<f64>,
        noise: ImuNoise,
    ) -> Result<Self, SlamError> {
        let mut samples = samples.into_iter();
        let first = samples
            .next()
            .ok_or_else(|| SlamError::Input("preintegration over no IMU samples".into()))?;
        let mut p = Self::new(first.acc_m_s2, first.gyro_rad_s, ba, bg, noise);
        let mut prev_t = first.t_s;
        for smp in samples {
            p.push(smp.t_s - prev_t, smp.acc_m_s2, smp.gyro_rad_s)?;
            prev_t = smp.t_s;
        }
        Ok(p)
    }

    /// Integrates one sample that arrives `dt` after the previous one (`push_back`).
    pub fn push(&mut self, dt: f64, acc: Vector3<f64>, gyr: Vector3<f64>) -> Result<(), SlamError> {
        if !(dt.is_finite() && dt > 0.0 && acc.iter().chain(gyr.iter()).all(|x| x.is_finite())) {
            return Err(SlamError::BadImu(format!(
                "dt={dt}, acc={acc:?}, gyr={gyr:?}"
            )));
        }
        self.buf.push(ImuStep { dt, acc, gyr });
        self.propagate(dt, acc, gyr);
        Ok(())
    }

    /// Appends another preintegration's raw steps (MARGIN_SECOND_NEW merges frame 10's IMU into
    /// frame 9's, `estimator.cpp::slideWindowNew`).
    pub fn append(&mut self, other: &Preintegration) {
        for s in other.buf.clone() {
            self.buf.push(s);
            self.propagate(s.dt, s.acc, s.gyr);
        }
    }

    /// Re-integrates every stored sample with a new bias linearisation point (`repropagate`).
    pub fn repropagate(&mut self, ba: Vector3<f64>, bg: Vector3<f64>) {
        let buf = std::mem::take(&mut self.buf);
        *self = Self::new(self.first_acc, self.first_gyr, ba, bg, self.noise);
        for s in &buf {
            self.propagate(s.dt, s.acc, s.gyr);
        }
        self.buf = buf;
    }

    /// One midpoint step (`midPointIntegration` + the bookkeeping of `propagate`).
    fn propagate(&mut self, dt: f64, acc1: Vector3<f64>, gyr1: Vector3<f64>) {
        let (acc0, gyr0) = (self.acc_prev, self.gyr_prev);
        let (ba, bg) = (self.lin_ba, self.lin_bg);
        let r0 = self.delta_q.to_rotation_matrix().into_inner();
        let w_hat = 0.5 * (gyr0 + gyr1) - bg;
        let q1 = self.delta_q * delta_q_first_order(&(w_hat * dt));
        let r1 = q1.to_rotation_matrix().into_inner();
        let a_hat = 0.5 * (r0 * (acc0 - ba) + r1 * (acc1 - ba));
        let dp = self.delta_p + self.delta_v * dt + 0.5 * a_hat * dt * dt;
        let dv = self.delta_v + a_hat * dt;

        let a0x = skew(&(acc0 - ba));
        let a1x = skew(&(acc1 - ba));
        let wx = skew(&w_hat);
        let id = Matrix3::identity();
        let e = id - wx * dt;
        let (dt2, dt3) = (dt * dt, dt * dt * dt);

        // F (15×15), blocks as in VINS-Fusion's `integration_base.h` `midPointIntegration`.
        let mut f = Matrix15::identity();
        f.fixed_view_mut::<3, 3>(O_P, O_R)
            .copy_from(&(-0.25 * r0 * a0x * dt2 - 0.25 * r1 * a1x * e * dt2));
        f.fixed_view_mut::<3, 3>(O_P, O_V).copy_from(&(id * dt));
        f.fixed_view_mut::<3, 3>(O_P, O_BA)
            .copy_from(&(-0.25 * (r0 + r1) * dt2));
        f.fixed_view_mut::<3, 3>(O_P, O_BG)
            .copy_from(&(0.25 * r1 * a1x * dt3));
        f.fixed_view_mut::<3, 3>(O_R, O_R).copy_from(&e);
        f.fixed_view_mut::<3, 3>(O_R, O_BG).copy_from(&(-id * dt));
        f.fixed_view_mut::<3, 3>(O_V, O_R)
            .copy_from(&(-0.5 * r0 * a0x * dt - 0.5 * r1 * a1x * e * dt));
        f.fixed_view_mut::<3, 3>(O_V, O_BA)
            .copy_from(&(-0.5 * (r0 + r1) * dt));
        f.fixed_view_mut::<3, 3>(O_V, O_BG)
            .copy_from(&(0.5 * r1 * a1x * dt2));

        // V (15×18): noise inputs n_a0, n_g0, n_a1, n_g1, n_ba, n_bg.
        let mut v = Matrix15x18::zeros();
        v.fixed_view_mut::<3, 3>(O_P, 0)
            .copy_from(&(0.25 * r0 * dt2));
        v.fixed_view_mut::<3, 3>(O_P, 3)
            .copy_from(&(-0.125 * r1 * a1x * dt3));
        v.fixed_view_mut::<3, 3>(O_P, 6)
            .copy_from(&(0.25 * r1 * dt2));
        v.fixed_view_mut::<3, 3>(O_P, 9)
            .copy_from(&(-0.125 * r1 * a1x * dt3));
        v.fixed_view_mut::<3, 3>(O_R, 3).copy_from(&(0.5 * id * dt));
        v.fixed_view_mut::<3, 3>(O_R, 9).copy_from(&(0.5 * id * dt));
        v.fixed_view_mut::<3, 3>(O_V, 0).copy_from(&(0.5 * r0 * dt));
        v.fixed_view_mut::<3, 3>(O_V, 3)
            .copy_from(&(-0.25 * r1 * a1x * dt2));
        v.fixed_view_mut::<3, 3>(O_V, 6).copy_from(&(0.5 * r1 * dt));
        v.fixed_view_mut::<3, 3>(O_V, 9)
            .copy_from(&(-0.25 * r1 * a1x * dt2));
        v.fixed_view_mut::<3, 3>(O_BA, 12).copy_from(&(id * dt));
        v.fixed_view_mut::<3, 3>(O_BG, 15).copy_from(&(id * dt));

        // `J ← F·J`, `P ← F·P·Fᵀ + V·Q·Vᵀ` skipping zeros: F has 81 non-zeros of 225, V 84 of
        // 270, Q is diagonal; ~6.7k multiply-adds instead of the dense products' 19k (which
        // were ~6 % of a whole run, one propagation per 1 kHz sample plus repropagations). Each
        // entry sums the same non-zero products in the same increasing order as nalgebra's
        // dense product, so the result is bit-identical (test
        // `sparse_propagation_equals_the_dense_products`).
        self.jacobian = mul_sparse(&f, &self.jacobian);
        let fp = mul_sparse(&f, &self.covariance);
        let mut vq = v;
        for (k, mut col) in vq.column_iter_mut().enumerate() {
            col *= self.q_noise[(k, k)];
        }
        self.covariance = mul_tr_sparse(&fp, &f) + mul_tr_sparse(&vq, &v);
        if dt > GAP_STEP_S {
            // A gap in the log (the runner interpolates across gaps up to its fault limit):
            // the motion inside it is unknown, so the step adds the spread of a racing drone's
            // motion over `dt` (white acceleration and rate of GAP_ACC_SIGMA_M_S2 /
            // GAP_GYRO_SIGMA_RAD_S held over the step), not the sensor's noise alone. VINS
            // integrates any dt with the sensor noise; OpenVINS warns and propagates.
            let (sa, sw) = (GAP_ACC_SIGMA_M_S2 * dt, GAP_GYRO_SIGMA_RAD_S * dt);
            for k in 0..3 {
                self.covariance[(O_P + k, O_P + k)] += (0.5 * sa * dt).powi(2);
                self.covariance[(O_V + k, O_V + k)] += sa * sa;
                self.covariance[(O_R + k, O_R + k)] += sw * sw;
            }
        }

        self.delta_p = dp;
        self.delta_v = dv;
        // integration_base.h normalises delta_q after every step.
        self.delta_q = UnitQuaternion::new_normalize(q1.into_inner());
        self.sum_dt += dt;
        self.acc_prev = acc1;
        self.gyr_prev = gyr1;
    }

    /// Bias Jacobian blocks used by the first-order correction.
    pub fn j_p_ba(&self) -> Matrix3<f64> {
        self.jacobian.fixed_view::<3, 3>(O_P, O_BA).into_owned()
    }
    pub fn j_p_bg(&self) -> Matrix3<f64> {
        self.jacobian.fixed_view::<3, 3>(O_P, O_BG).into_owned()
    }
    pub fn j_q_bg(&self) -> Matrix3<f64> {
        self.jacobian.fixed_view::<3, 3>(O_R, O_BG).into_owned()
    }
    pub fn j_v_ba(&self) -> Matrix3<f64> {
        self.jacobian.fixed_view::<3, 3>(O_V, O_BA).into_owned()
    }
    pub fn j_v_bg(&self) -> Matrix3<f64> {
        self.jacobian.fixed_view::<3, 3>(O_V, O_BG).into_owned()
    }

    /// First-order bias-corrected deltas `(δp_c, δq_c, δv_c)` for biases `(ba, bg)`
    /// (`imu_factor.h` / `integration_base.h::evaluate`).
    pub fn corrected(
        &self,
        ba: &Vector3<f64>,
        bg: &Vector3<f64>,
    ) -> (Vector3<f64>, UnitQuaternion<f64>, Vector3<f64>) {
        let dba = ba - self.lin_ba;
        let dbg = bg - self.lin_bg;
        let dq = self.delta_q * exp_so3(&(self.j_q_bg() * dbg));
        let dv = self.delta_v + self.j_v_ba() * dba + self.j_v_bg() * dbg;
        let dp = self.delta_p + self.j_p_ba() * dba + self.j_p_bg() * dbg;
        (dp, dq, dv)
    }

    /// Predicts frame j's position, orientation and velocity from frame i's state.
    pub fn predict(
        &self,
        p_i: &Vector3<f64>,
        q_i: &UnitQuaternion<f64>,
        v_i: &Vector3<f64>,
        ba: &Vector3<f64>,
        bg: &Vector3<f64>,
    ) -> (Vector3<f64>, UnitQuaternion<f64>, Vector3<f64>) {
        let g = Vector3::new(0.0, 0.0, icd_data::GRAVITY_M_S2);
        let t = self.sum_dt;
        let (dp, dq, dv) = self.corrected(ba, bg);
        let p_j = p_i + v_i * t - 0.5 * g * t * t + q_i * dp;
        let v_j = v_i - g * t + q_i * dv;
        (p_j, q_i * dq, v_j)
    }

    /// True when the bias estimate has left the region where first-order correction holds
    /// (VINS's disabled check in `IMUFactor::Evaluate`: `|δba| > 0.10`, `|δbg| > 0.01`).
    pub fn needs_repropagation(&self, ba: &Vector3<f64>, bg: &Vector3<f64>) -> bool {
        (ba - self.lin_ba).norm() > 0.10 || (bg - self.lin_bg).norm() > 0.01
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::log_so3;
    use crate::synthetic::LissajousTrajectory;
    use icd_data::GRAVITY_M_S2;
    use nalgebra::{DMatrix, DVector};

    fn noise() -> ImuNoise {
        ImuNoise {
            acc_n: 0.08,
            gyr_n: 0.004,
            acc_w: 0.02,
            gyr_w: 5e-4,
        }
    }

    fn integrate(
        samples: &[icd_data::ImuSample],
        ba: Vector3<f64>,
        bg: Vector3<f64>,
    ) -> Preintegration {
        Preintegration::over(samples, ba, bg, noise()).unwrap()
    }

    /// Noise-free IMU from the closed-form trajectory reproduces the true relative motion over
    /// 0.1 s of aggressive motion (required bounds: 1e-4 rad, 1e-3 m/s, 1e-3 m).
    #[test]
    fn noise_free_preintegration_matches_analytic_motion() {
        let tr = LissajousTrajectory::aggressive();
        for &t0 in &[0.3, 2.1, 5.7] {
            let t1 = t0 + 0.1;
            let samples = tr.imu(t0, t1, 1000.0);
            let pre = integrate(&samples, Vector3::zeros(), Vector3::zeros());
            let (si, sj) = (tr.state(t0), tr.state(t1));
            let g = Vector3::new(0.0, 0.0, GRAVITY_M_S2);
            let t = pre.sum_dt;
            assert!((t - 0.1).abs() < 1e-12);
            let dq_true = si.q.inverse() * sj.q;
            let dv_true = si.q.inverse() * (sj.v - si.v + g * t);
            let dp_true = si.q.inverse() * (sj.p - si.p - si.v * t + 0.5 * g * t * t);
            let rot_err = log_so3(&(dq_true.inverse() * pre.delta_q)).norm();
            let vel_err = (pre.delta_v - dv_true).norm();
            let pos_err = (pre.delta_p - dp_true).norm();
            assert!(rot_err < 1e-4, "rot {rot_err}");
            assert!(vel_err < 1e-3, "vel {vel_err}");
            assert!(pos_err < 1e-3, "pos {pos_err}");
            // The midpoint scheme is in fact far better than those bounds (second order: the
            // trapezoidal rule over each 1-ms step).
            assert!(
                rot_err < 1e-6 && vel_err < 1e-4 && pos_err < 1e-5,
                "{rot_err} {vel_err} {pos_err}"
            );
            // And predict() closes the loop in the world frame.
            let (p, q, v) = pre.predict(&si.p, &si.q, &si.v, &Vector3::zeros(), &Vector3::zeros());
            assert!(
                (p - sj.p).norm() < 1e-5 && (v - sj.v).norm() < 1e-4 && q.angle_to(&sj.q) < 1e-6
            );
        }
    }

    /// `(δp, δR, δv, ba_end, bg_end)` of [`noisy_integration`].
    type IntegratedMotion = (
        Vector3<f64>,
        nalgebra::Rotation3<f64>,
        Vector3<f64>,
        Vector3<f64>,
        Vector3<f64>,
    );

    /// Independent midpoint integrator with injected per-step noise (rotation matrices, written
    /// separately from `propagate`). Returns `[δp, δq, δv, ba_end, bg_end]`.
    fn noisy_integration(samples: &[icd_data::ImuSample], n: &DVector<f64>) -> IntegratedMotion {
        let mut r = nalgebra::Rotation3::identity();
        let (mut p, mut v) = (Vector3::zeros(), Vector3::zeros());
        let (mut ba, mut bg) = (Vector3::zeros(), Vector3::zeros());
        for (k, w) in samples.windows(2).enumerate() {
            let dt = w[1].t_s - w[0].t_s;
            let nk = |b: usize| {
                Vector3::new(
                    n[18 * k + 3 * b],
                    n[18 * k + 3 * b + 1],
                    n[18 * k + 3 * b + 2],
                )
            };
            let (a0, g0) = (w[0].acc_m_s2 + nk(0), w[0].gyro_rad_s + nk(1));
            let (a1, g1) = (w[1].acc_m_s2 + nk(2), w[1].gyro_rad_s + nk(3));
            let wm = 0.5 * (g0 + g1) - bg;
            let r1 = r * nalgebra::Rotation3::new(wm * dt);
            let a = 0.5 * (r * (a0 - ba) + r1 * (a1 - ba));
            p += v * dt + 0.5 * a * dt * dt;
            v += a * dt;
            r = r1;
            ba += nk(4) * dt;
            bg += nk(5) * dt;
        }
        (p, r, v, ba, bg)
    }

    /// The propagated covariance equals `J·Q·Jᵀ` where `J` is the finite-difference Jacobian of
    /// an independent noisy integration with respect to every injected per-step noise.
    #[test]
    fn covariance_matches_linearised_noise_propagation() {
        let tr = LissajousTrajectory::aggressive();
        let samples = tr.imu(1.0, 1.05, 1000.0);
        let pre = integrate(&samples, Vector3::zeros(), Vector3::zeros());
        let steps = samples.len() - 1;
        let dim = 18 * steps;
        let zero = DVector::zeros(dim);
        let (p0, r0, v0, _, _) = noisy_integration(&samples, &zero);
        let mut jac = DMatrix::zeros(15, dim);
        let h = 1e-6;
        for c in 0..dim {
            let mut np = zero.clone();
            np[c] = h;
            let mut nm = zero.clone();
            nm[c] = -h;
            let (pp, rp, vp, bap, bgp) = noisy_integration(&samples, &np);
            let (pm, rm, vm, bam, bgm) = noisy_integration(&samples, &nm);
            let th = |r: &nalgebra::Rotation3<f64>| {
                log_so3(&UnitQuaternion::from_rotation_matrix(&(r0.inverse() * r)))
            };
            let col = [
                (pp - pm) / (2.0 * h),
                (th(&rp) - th(&rm)) / (2.0 * h),
                (vp - vm) / (2.0 * h),
                (bap - bam) / (2.0 * h),
                (bgp - bgm) / (2.0 * h),
            ];
            for (b, x) in col.iter().enumerate() {
                jac.fixed_view_mut::<3, 1>(3 * b, c).copy_from(x);
            }
        }
        let _ = (p0, v0);
        let nz = noise();
        let mut q = DVector::zeros(dim);
        for k in 0..steps {
            for (b, s) in [nz.acc_n, nz.gyr_n, nz.acc_n, nz.gyr_n, nz.acc_w, nz.gyr_w]
                .iter()
                .enumerate()
            {
                for i in 0..3 {
                    q[18 * k + 3 * b + i] = s * s;
                }
            }
        }
        let cov_fd = &jac * DMatrix::from_diagonal(&q) * jac.transpose();
        let cov = DMatrix::from_iterator(15, 15, pre.covariance.iter().cloned());
        // Compare blockwise relative to each block's size: the bias blocks are tiny.
        for bi in 0..5 {
            for bj in 0..5 {
                let a = cov.view((3 * bi, 3 * bj), (3, 3));
                let b = cov_fd.view((3 * bi, 3 * bj), (3, 3));
                let scale = (cov.view((3 * bi, 3 * bi), (3, 3)).norm()
                    * cov.view((3 * bj, 3 * bj), (3, 3)).norm())
                .sqrt();
                let err = (a - b).norm() / scale;
                assert!(err < 5e-3, "block ({bi},{bj}): rel err {err}\n{a}\n{b}");
            }
        }
    }

    /// The bias Jacobians equal finite differences of repropagation with respect to the
    /// linearisation bias, and first-order correction is second-order accurate.
    #[test]
    fn bias_jacobians_and_correction_match_repropagation() {
        let tr = LissajousTrajectory::aggressive();
        let samples = tr.imu(0.5, 0.6, 1000.0);
        let pre = integrate(&samples, Vector3::zeros(), Vector3::zeros());
        let h = 1e-6;
        for axis in 0..3 {
            let mut e = Vector3::zeros();
            e[axis] = h;
            let mut plus = pre.clone();
            plus.repropagate(e, Vector3::zeros());
            let mut minus = pre.clone();
            minus.repropagate(-e, Vector3::zeros());
            let dp = (plus.delta_p - minus.delta_p) / (2.0 * h);
            let dv = (plus.delta_v - minus.delta_v) / (2.0 * h);
            assert!((dp - pre.j_p_ba().column(axis)).norm() < 1e-3 * pre.j_p_ba().norm());
            assert!((dv - pre.j_v_ba().column(axis)).norm() < 1e-3 * pre.j_v_ba().norm());
            let mut plus = pre.clone();
            plus.repropagate(Vector3::zeros(), e);
            let mut minus = pre.clone();
            minus.repropagate(Vector3::zeros(), -e);
            let dp = (plus.delta_p - minus.delta_p) / (2.0 * h);
            let dv = (plus.delta_v - minus.delta_v) / (2.0 * h);
            let dth = (log_so3(&(pre.delta_q.inverse() * plus.delta_q))
                - log_so3(&(pre.delta_q.inverse() * minus.delta_q)))
                / (2.0 * h);
            assert!(
                (dp - pre.j_p_bg().column(axis)).norm() < 1e-2 * pre.j_p_bg().norm(),
                "p_bg"
            );
            assert!(
                (dv - pre.j_v_bg().column(axis)).norm() < 1e-2 * pre.j_v_bg().norm(),
                "v_bg"
            );
            assert!(
                (dth - pre.j_q_bg().column(axis)).norm() < 1e-3 * pre.j_q_bg().norm(),
                "q_bg"
            );
        }
        // Correction error shrinks quadratically with the bias offset.
        let err = |s: f64| {
            let (ba, bg) = (
                Vector3::new(0.2, -0.1, 0.15) * s,
                Vector3::new(0.02, 0.01, -0.03) * s,
            );
            let (dp, dq, dv) = pre.corrected(&ba, &bg);
            let mut re = pre.clone();
            re.repropagate(ba, bg);
            (dp - re.delta_p).norm()
                + (dv - re.delta_v).norm()
                + log_so3(&(dq.inverse() * re.delta_q)).norm()
        };
        let (e1, e2) = (err(1.0), err(0.5));
        assert!(e1 < 1e-4, "{e1}");
        assert!(e2 < 0.35 * e1, "not second order: {e1} {e2}");
    }

    /// The sparse products of `propagate` equal nalgebra's dense `F·J`, `F·P·Fᵀ + V·Q·Vᵀ`
    /// bit for bit, on matrices with the sparsity of F and V plus random extra zeros.
    #[test]
    fn sparse_propagation_equals_the_dense_products() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..20 {
            let mut f = Matrix15::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let mut v = Matrix15x18::from_fn(|_, _| rng.random_range(-1.0..1.0));
            // Structural zeros: F's block rows R, BA, BG; V's bias columns; plus random ones.
            f.fixed_view_mut::<3, 9>(O_R, 0).fill(0.0);
            f.fixed_view_mut::<6, 12>(O_BA, 0).fill(0.0);
            v.fixed_view_mut::<15, 6>(0, 12).fill(0.0);
            for x in f.iter_mut().chain(v.iter_mut()) {
                if rng.random_range(0.0..1.0) < 0.3 {
                    *x = 0.0;
                }
            }
            let j = Matrix15::from_fn(|_, _| rng.random_range(-2.0..2.0));
            let a = Matrix15::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let p = a * a.transpose();
            let q = noise().q_matrix();

            assert_eq!(mul_sparse(&f, &j), f * j);
            let mut vq = v;
            for (k, mut col) in vq.column_iter_mut().enumerate() {
                col *= q[(k, k)];
            }
            let sparse = mul_tr_sparse(&mul_sparse(&f, &p), &f) + mul_tr_sparse(&vq, &v);
            let dense = f * p * f.transpose() + v * q * v.transpose();
            assert_eq!(sparse, dense);
        }
    }

    #[test]
    fn append_equals_one_long_integration_and_bad_samples_are_rejected() {
        let tr = LissajousTrajectory::aggressive();
        let samples = tr.imu(0.0, 0.2, 1000.0);
        let whole = integrate(&samples, Vector3::zeros(), Vector3::zeros());
        let mut a = integrate(&samples[..101], Vector3::zeros(), Vector3::zeros());
        let b = integrate(&samples[100..], Vector3::zeros(), Vector3::zeros());
        a.append(&b);
        assert!((a.delta_p - whole.delta_p).norm() < 1e-14);
        assert!((a.covariance - whole.covariance).norm() < 1e-14);
        assert!(a.push(0.0, Vector3::zeros(), Vector3::zeros()).is_err());
        assert!(
            a.push(0.001, Vector3::new(f64::NAN, 0.0, 0.0), Vector3::zeros())
                .is_err()
        );
        assert_eq!(a.steps().len(), 200);
    }
}
