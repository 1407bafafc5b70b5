//! The unbiased ICD-Net displacement factor: the network's measurement of `p(t_i) − p(t_i − Δt_w)`
//! (the 1-s window ending at frame i) against what frame i's state and the IMU over that window
//! predict.
//!
//! Owns the residual, its analytic Jacobians and its whitening. It must not integrate the IMU
//! (`window_preintegration` does), run the network or decide which measurements enter.
//!
//! Model (derivation in `window_preintegration`'s module doc): with `u = γᵀ(α − T·β)` the backward
//! term of the window's IMU at frame i's biases,
//!
//! `d̂ = p_i − p(t_i − T) = v_i·T + ½G·T² + R_i·u(b_a, b_g)`,
//!
//! a function of frame i's velocity, attitude and biases only (its position drops out). Why not
//! the paper's `v_i − d/Δt`: the mean velocity of the last second lags `v_i` by `½a·T` under
//! acceleration, metres per second on a racing drone (icd-slam README, "Displacement factor"). Why not a
//! two-state factor against a state 1 s back (TLIO's displacement between clones): the VINS window
//! holds keyframes at irregular times (0.03–2 s apart), so no window frame sits at `t_i − 1 s`;
//! it would need an extra cloned state, and the IMU factor already ties `v_i` to that past, which
//! is what `u` expresses.
//!
//! Two measurement frames through the same code ([`MeasurementFrame`]):
//! * `World`: the paper's. The network's displacement lives in the ground-truth world and is
//!   mapped by `R_W→SLAM` (Procrustes on ground-truth rotations, the runner):
//!   `r = Σ^-½·(d̂ − R_W→SLAM·d_NN)`.
//! * `Body`: the displacement in the body frame at the window's end, `R_iᵀ(p_i − p(t_i − T))`:
//!   `r = Σ^-½·(R_iᵀ(v_i·T + ½G·T²) + u − d_NN)`. No ground truth, no Procrustes.
//!
//! Covariance: `Σ = S·Σ_NN + Σ_u`, with `Σ_NN = diag(σ²)` of the network in its frame
//! (`R_W→SLAM·diag(σ²)·R_W→SLAMᵀ` in the SLAM world), `S` the variance scale, and `Σ_u` the
//! IMU-noise covariance of `u` (body frame; `R_i·Σ_u·R_iᵀ` in the world frame, at the state the
//! factor is built from). `Σ_u` can be left out ([`WindowImuCovariance::Omit`]) for comparison.

use super::{FrameFactor, FrameSystem, Linearization};
use crate::geometry::skew;
use crate::measurement::{DisplacementMeasurement, MeasurementFrame};
use crate::preintegration::{O_BA, O_BG, O_R, O_V};
use crate::state::{FRAME_DIM, FrameState};
use crate::window_preintegration::WindowPreintegration;
use nalgebra::{DMatrix, DVector, Matrix3, SMatrix, Vector3};

type Jacobian3x15 = SMatrix<f64, 3, FRAME_DIM>;

/// Whether the factor's covariance holds the IMU-noise term `Σ_u` of the window (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WindowImuCovariance {
    /// `Σ = S·Σ_NN + Σ_u`: the network's and the window's IMU noise.
    Include,
    /// `Σ = S·Σ_NN`: the network's σ² alone, for comparison.
    Omit,
}

impl WindowImuCovariance {
    /// `Include` when `include` (the estimator's `NnFactorConfig::window_imu_covariance`).
    pub fn from_flag(include: bool) -> Self {
        if include { Self::Include } else { Self::Omit }
    }
}

/// `r = Σ^-½·(d̂(x_i) − d_meas)` (module docs).
#[derive(Debug, Clone)]
pub struct DisplacementFactor<'a> {
    pub slot: usize,
    pub frame: MeasurementFrame,
    /// The measured displacement in the residual's frame: `R_W→SLAM·d_NN` (world) or `d_NN` (body).
    pub d_meas: Vector3<f64>,
    pub window: &'a WindowPreintegration,
    /// `L⁻¹` with `Σ = L·Lᵀ`.
    pub sqrt_info: Matrix3<f64>,
}

impl<'a> DisplacementFactor<'a> {
    /// Builds the factor for slot `slot` from its measurement and window IMU; `state` is the
    /// state the world-frame IMU covariance is rotated with. `None` for a non-positive or
    /// non-finite variance, a non-finite displacement, or a window that does not end at the
    /// measurement's time.
    pub fn new(
        slot: usize,
        m: &DisplacementMeasurement,
        window: &'a WindowPreintegration,
        r_slam_world: &Matrix3<f64>,
        state: &FrameState,
        variance_scale: f64,
        imu_covariance: WindowImuCovariance,
    ) -> Option<Self> {
        let valid = m.displacement_m.iter().all(|x| x.is_finite())
            && m.variance_m2.iter().all(|x| x.is_finite() && *x > 0.0)
            && variance_scale > 0.0
            && variance_scale.is_finite()
            && (window.t_end - m.t_end).abs() <= 1e-6;
        if !valid {
            return None;
        }
        let nn = Matrix3::from_diagonal(&(m.variance_m2 * variance_scale));
        let imu = match imu_covariance {
            WindowImuCovariance::Include => window.backward_covariance(),
            WindowImuCovariance::Omit => Matrix3::zeros(),
        };
        let (d_meas, cov) = match m.frame {
            MeasurementFrame::World => {
                let r_i = state.q.to_rotation_matrix().into_inner();
                (
                    r_slam_world * m.displacement_m,
                    r_slam_world * nn * r_slam_world.transpose() + r_i * imu * r_i.transpose(),
                )
            }
            MeasurementFrame::Body => (m.displacement_m, nn + imu),
        };
        let cov = 0.5 * (cov + cov.transpose());
        let l = cov.cholesky()?.l();
        let sqrt_info = l.try_inverse()?;
        sqrt_info.iter().all(|x| x.is_finite()).then_some(Self {
            slot,
            frame: m.frame,
            d_meas,
            window,
            sqrt_info,
        })
    }

    /// `v_i·T + ½G·T²` and `R_i`.
    fn kinematics(&self, x: &FrameState) -> (Vector3<f64>, Matrix3<f64>) {
        let t = self.window.sum_dt;
        let g = Vector3::new(0.0, 0.0, icd_data::GRAVITY_M_S2);
        (
            x.v * t + 0.5 * g * t * t,
            x.q.to_rotation_matrix().into_inner(),
        )
    }

    /// The unwhitened residual from its parts (shared by the cost and the linearisation, so
    /// both give the same bits).
    fn error(&self, kin: &Vector3<f64>, r_i: &Matrix3<f64>, u: &Vector3<f64>) -> Vector3<f64> {
        match self.frame {
            MeasurementFrame::World => kin + r_i * u - self.d_meas,
            MeasurementFrame::Body => r_i.transpose() * kin + u - self.d_meas,
        }
    }

    /// The unwhitened residual and its Jacobian (3×15) with respect to the slot's tangent.
    pub fn evaluate_raw(&self, x: &FrameState) -> (Vector3<f64>, Jacobian3x15) {
        let t = self.window.sum_dt;
        let bt = self.window.backward_term(&x.ba, &x.bg);
        let (kin, r_i) = self.kinematics(x);
        let mut j = Jacobian3x15::zeros();
        match self.frame {
            MeasurementFrame::World => {
                // R_i·Exp(δθ)·u ≈ R_i·u − R_i·[u]×·δθ.
                j.fixed_view_mut::<3, 3>(0, O_R)
                    .copy_from(&(-r_i * skew(&bt.u)));
                j.fixed_view_mut::<3, 3>(0, O_V)
                    .copy_from(&(Matrix3::identity() * t));
                j.fixed_view_mut::<3, 3>(0, O_BA)
                    .copy_from(&(r_i * bt.du_dba));
                j.fixed_view_mut::<3, 3>(0, O_BG)
                    .copy_from(&(r_i * bt.du_dbg));
            }
            MeasurementFrame::Body => {
                // Exp(−δθ)·R_iᵀ·k ≈ R_iᵀk + [R_iᵀk]×·δθ.
                j.fixed_view_mut::<3, 3>(0, O_R)
                    .copy_from(&skew(&(r_i.transpose() * kin)));
                j.fixed_view_mut::<3, 3>(0, O_V)
                    .copy_from(&(r_i.transpose() * t));
                j.fixed_view_mut::<3, 3>(0, O_BA).copy_from(&bt.du_dba);
                j.fixed_view_mut::<3, 3>(0, O_BG).copy_from(&bt.du_dbg);
            }
        }
        (self.error(&kin, &r_i, &bt.u), j)
    }

    /// The whitened residual only (the solver's trial-step cost).
    fn residual(&self, x: &FrameState) -> Vector3<f64> {
        let (u, _) = self.window.backward_u(&x.ba, &x.bg);
        let (kin, r_i) = self.kinematics(x);
        self.sqrt_info * self.error(&kin, &r_i, &u)
    }

    /// Squared Mahalanobis distance of the residual at `x` (the innovation gate).
    pub fn mahalanobis2(&self, x: &FrameState) -> f64 {
        self.residual(x).norm_squared()
    }
}

impl FrameFactor for DisplacementFactor<'_> {
    fn frames(&self) -> Vec<usize> {
        vec![self.slot]
    }

    fn linearize(&self, states: &[FrameState]) -> Option<Linearization> {
        let (e, j) = self.evaluate_raw(&states[self.slot]);
        let r = self.sqrt_info * e;
        let j = self.sqrt_info * j;
        if !r.iter().chain(j.iter()).all(|x| x.is_finite()) {
            return None;
        }
        Some(Linearization {
            residual: DVector::from_column_slice(r.as_slice()),
            jacobians: vec![DMatrix::from_column_slice(3, FRAME_DIM, j.as_slice())],
        })
    }

    fn name(&self) -> &'static str {
        "nn_displacement"
    }

    fn cost(&self, states: &[FrameState]) -> Option<f64> {
        let c = 0.5 * self.residual(&states[self.slot]).norm_squared();
        c.is_finite().then_some(c)
    }

    /// `JᵀJ` (15×15) and `Jᵀr` of the one slot from fixed-size matrices.
    fn accumulate(&self, states: &[FrameState], sys: FrameSystem<'_>) -> Option<f64> {
        let FrameSystem { hxx, gx } = sys;
        let (e, j) = self.evaluate_raw(&states[self.slot]);
        let r = self.sqrt_info * e;
        let j = self.sqrt_info * j;
        if !r.iter().chain(j.iter()).all(|x| x.is_finite()) {
            return None;
        }
        let o = self.slot * FRAME_DIM;
        let mut g = gx.fixed_rows_mut::<FRAME_DIM>(o);
        g += j.tr_mul(&r);
        let mut h = hxx.fixed_view_mut::<FRAME_DIM, FRAME_DIM>(o, o);
        h += j.tr_mul(&j);
        Some(0.5 * r.norm_squared())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factors::test_support::{check_frame_factor, random_state, rng};
    use crate::geometry::exp_so3;
    use crate::preintegration::ImuNoise;
    use crate::synthetic::LissajousTrajectory;
    use crate::window_preintegration::DEFAULT_COV_STEP_S;

    fn noise() -> ImuNoise {
        ImuNoise {
            acc_n: 4.0,
            gyr_n: 1.5,
            acc_w: 0.06,
            gyr_w: 1e-3,
        }
    }

    fn truth_window(t_end: f64) -> (LissajousTrajectory, WindowPreintegration) {
        let traj = LissajousTrajectory::aggressive();
        let z = Vector3::zeros();
        let w = WindowPreintegration::new(
            traj.imu(t_end - 1.0, t_end, 1000.0),
            z,
            z,
            noise(),
            DEFAULT_COV_STEP_S,
        )
        .unwrap();
        (traj, w)
    }

    fn measurement(
        t_end: f64,
        d: Vector3<f64>,
        frame: MeasurementFrame,
    ) -> DisplacementMeasurement {
        DisplacementMeasurement {
            t_end,
            window_s: 1.0,
            displacement_m: d,
            variance_m2: Vector3::new(0.04, 0.09, 0.01),
            frame,
        }
    }

    /// Exact measurements of analytic motion give a zero residual at the true state, in both
    /// frames (the world frame through a non-trivial R_W→SLAM), and the paper's reading of the
    /// same displacement as a velocity does not.
    #[test]
    fn true_state_explains_the_true_displacement() {
        let t_end = 2.6;
        let (traj, w) = truth_window(t_end);
        let (s0, s1) = (traj.state(t_end - 1.0), traj.state(t_end));
        let d_world = s1.p - s0.p;
        let x = s1.frame_state(t_end);
        // Both worlds are gravity-aligned, so they differ by a yaw; the state lives in the
        // SLAM world, the measurement in the ground-truth world.
        let yaw = exp_so3(&Vector3::new(0.0, 0.0, 0.9))
            .to_rotation_matrix()
            .into_inner();
        let x_yaw = FrameState {
            p: yaw * x.p,
            q: nalgebra::UnitQuaternion::from_matrix(&yaw) * x.q,
            v: yaw * x.v,
            ..x
        };
        let mw = measurement(t_end, d_world, MeasurementFrame::World);
        let fw =
            DisplacementFactor::new(0, &mw, &w, &yaw, &x_yaw, 1.0, WindowImuCovariance::Include)
                .unwrap();
        let (ew, _) = fw.evaluate_raw(&x_yaw);
        assert!(ew.norm() < 2e-5, "world residual {ew}");
        let mb = measurement(t_end, s1.q.inverse() * d_world, MeasurementFrame::Body);
        let fb =
            DisplacementFactor::new(0, &mb, &w, &yaw, &x_yaw, 1.0, WindowImuCovariance::Include)
                .unwrap();
        let (eb, _) = fb.evaluate_raw(&x_yaw);
        assert!(eb.norm() < 2e-5, "body residual {eb}");
        // The paper's factor reads d/Δt as v_i: metres per second off here.
        assert!((d_world - s1.v).norm() > 0.3);
    }

    /// Jacobians against central differences w.r.t. every block the factor touches (attitude,
    /// velocity, both biases; position must be zero), away from the bias linearisation point,
    /// in both frames.
    #[test]
    fn jacobians_match_finite_differences() {
        let (_, w) = truth_window(3.1);
        let mut g = rng(21);
        let r_sw = exp_so3(&Vector3::new(0.0, 0.0, -1.2))
            .to_rotation_matrix()
            .into_inner();
        for frame in [MeasurementFrame::World, MeasurementFrame::Body] {
            let states = [random_state(&mut g, 3.1), random_state(&mut g, 3.2)];
            let m = measurement(3.1, Vector3::new(4.0, -2.0, 0.5), frame);
            let f = DisplacementFactor::new(
                1,
                &m,
                &w,
                &r_sw,
                &states[1],
                1.0,
                WindowImuCovariance::Include,
            )
            .unwrap();
            check_frame_factor(&f, &states);
            let (_, j) = f.evaluate_raw(&states[1]);
            assert!(j.fixed_view::<3, 3>(0, 0).norm() == 0.0, "position block");
            assert!(j.fixed_view::<3, 3>(0, O_BG).norm() > 0.0);
            crate::factors::test_support::check_direct_accumulate(&f, &states);
        }
    }

    /// Whitening: with the IMU covariance off, `Σ = S·diag(σ²)` (body) and its rotation by
    /// R_W→SLAM (world); with it on, Σ grows by exactly the window's backward covariance.
    #[test]
    fn whitening_combines_network_and_imu_covariance() {
        let (_, w) = truth_window(2.0);
        let x = FrameState::identity(2.0);
        let r_sw = exp_so3(&Vector3::new(0.0, 0.0, 0.5))
            .to_rotation_matrix()
            .into_inner();
        let cov_of = |f: &DisplacementFactor| {
            let l_inv = f.sqrt_info;
            (l_inv.transpose() * l_inv).try_inverse().unwrap()
        };
        let mb = measurement(2.0, Vector3::zeros(), MeasurementFrame::Body);
        let fb =
            DisplacementFactor::new(0, &mb, &w, &r_sw, &x, 4.0, WindowImuCovariance::Omit).unwrap();
        let expect = Matrix3::from_diagonal(&(mb.variance_m2 * 4.0));
        assert!((cov_of(&fb) - expect).norm() < 1e-12);
        let mw = measurement(2.0, Vector3::zeros(), MeasurementFrame::World);
        let fw =
            DisplacementFactor::new(0, &mw, &w, &r_sw, &x, 1.0, WindowImuCovariance::Omit).unwrap();
        let expect_w = r_sw * Matrix3::from_diagonal(&mw.variance_m2) * r_sw.transpose();
        assert!((cov_of(&fw) - expect_w).norm() < 1e-12);
        let fb_imu =
            DisplacementFactor::new(0, &mb, &w, &r_sw, &x, 4.0, WindowImuCovariance::Include)
                .unwrap();
        let extra = cov_of(&fb_imu) - expect;
        assert!((extra - w.backward_covariance()).norm() < 1e-9 * (1.0 + extra.norm()));
        assert!(w.backward_covariance().trace() > 0.0);
        // Invalid inputs give no factor.
        let bad = DisplacementMeasurement {
            variance_m2: Vector3::new(0.0, 1.0, 1.0),
            ..mb
        };
        assert!(
            DisplacementFactor::new(0, &bad, &w, &r_sw, &x, 1.0, WindowImuCovariance::Include)
                .is_none()
        );
        let late = DisplacementMeasurement { t_end: 2.1, ..mb };
        assert!(
            DisplacementFactor::new(0, &late, &w, &r_sw, &x, 1.0, WindowImuCovariance::Include)
                .is_none()
        );
    }
}
