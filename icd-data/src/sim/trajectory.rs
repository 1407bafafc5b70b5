//! The kinematic interface between trajectory sources and the sensor models.
//!
//! A trajectory gives, at any time of its domain, the full kinematic state the IMU and the
//! camera need: position, velocity and acceleration in the world frame, orientation
//! `R_world_body` and the body-frame angular rate. Sources must give these *consistently*
//! (velocity and acceleration are the exact derivatives of position, the angular rate is
//! exactly `vee(Rᵀ Ṙ)`), because the IMU is generated from the derivatives while the ground
//! truth is written from the pose: an inconsistency would show as a drift no estimator can
//! explain.

use crate::types::{GRAVITY_M_S2, PoseSample};
use nalgebra::{Rotation3, UnitQuaternion, Vector3};

/// Everything a sensor model needs at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicState {
    pub t_s: f64,
    /// Body origin in the world frame \[m\].
    pub position_m: Vector3<f64>,
    /// World-frame velocity \[m/s\].
    pub velocity_m_s: Vector3<f64>,
    /// World-frame acceleration \[m/s²\] (gravity not included).
    pub acceleration_m_s2: Vector3<f64>,
    /// `R_world_body`.
    pub orientation: UnitQuaternion<f64>,
    /// Body-frame angular rate `vee(Rᵀ Ṙ)` \[rad/s\].
    pub angular_velocity_rad_s: Vector3<f64>,
}

impl KinematicState {
    /// Specific force in the body frame, what an ideal accelerometer reads:
    /// `Rᵀ (a + g e_z)` \[m/s²\] (world z-up, so a resting sensor reads +g on its up axis).
    pub fn specific_force_body_m_s2(&self) -> Vector3<f64> {
        self.orientation.inverse_transform_vector(
            &(self.acceleration_m_s2 + Vector3::new(0.0, 0.0, GRAVITY_M_S2)),
        )
    }

    /// The pose part, as written to `groundtruth.txt`.
    pub fn pose(&self) -> PoseSample {
        PoseSample {
            t_s: self.t_s,
            position_m: self.position_m,
            orientation: self.orientation,
        }
    }
}

/// A continuous-time trajectory of the IMU body.
pub trait Trajectory: Send + Sync {
    /// First time of the domain \[s\] (the sequence's first IMU / ground-truth time).
    fn start_s(&self) -> f64;
    /// Last time of the domain \[s\]; `end_s() - start_s()` is the sequence duration.
    fn end_s(&self) -> f64;
    /// State at `t_s`; times outside the domain are clamped to it.
    fn state(&self, t_s: f64) -> KinematicState;
}

pub use crate::so3::{skew, vee};

/// SO(3) exponential of a rotation vector: the Rodrigues matrix [`crate::so3::exp_rotation`],
/// which the splines integrate with.
pub fn exp_so3(w: &Vector3<f64>) -> Rotation3<f64> {
    crate::so3::exp_rotation(w)
}

/// SO(3) logarithm as a rotation vector (angle in [0, π]), through the unit quaternion with
/// `atan2`, which stays accurate near the identity (the matrix `acos((tr − 1)/2)` form loses
/// precision there and returns NaN when round-off pushes the trace above 3).
pub fn log_so3(r: &Rotation3<f64>) -> Vector3<f64> {
    log_quat(&UnitQuaternion::from_rotation_matrix(r))
}

/// Logarithm of a unit quaternion as a rotation vector (shortest rotation). The simulator's
/// own form: `atan2` down to 1e-12 rad, where [`crate::so3::log`] switches to its series below
/// 1e-5 rad; the two agree to round-off, and the spline fit of the ground-truth datasets is
/// defined with this one, so it stays.
pub fn log_quat(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let q = q.quaternion();
    let (mut v, mut w) = (q.imag(), q.scalar());
    if w < 0.0 {
        v = -v;
        w = -w;
    }
    let n = v.norm();
    if n < 1e-12 {
        return v * (2.0 / w);
    }
    v * (2.0 * n.atan2(w) / n)
}

/// Finite-difference body rate of an orientation function: `vee(log(R(t-h)ᵀ R(t+h))) / 2h`.
/// Used by tests as an independent check of analytic angular rates.
pub fn central_difference_rate(
    f: impl Fn(f64) -> UnitQuaternion<f64>,
    t_s: f64,
    h_s: f64,
) -> Vector3<f64> {
    let (a, b) = (f(t_s - h_s), f(t_s + h_s));
    log_quat(&(a.inverse() * b)) / (2.0 * h_s)
}
