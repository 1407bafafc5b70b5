//! SO(3) helpers on nalgebra: skew matrices, the exponential and logarithm maps, right Jacobians.
//!
//! Owns the Lie-group arithmetic every other module relies on (the skew matrix and the `Exp` /
//! `Log` maps are [`icd_data::so3`]'s, re-exported here). It must not know about frames,
//! factors or the window.
//!
//! Conventions (the same as VINS-Fusion's `utility.h` and `pose_local_parameterization.cpp`):
//! * rotations are Hamilton unit quaternions `q = R_world_body`;
//! * perturbations are on the **right**: `q ⊞ δθ = q ⊗ Exp(δθ)`.
//!
//! Deviation from VINS: VINS retracts with the first-order quaternion `[1, δθ/2]` (normalised) and
//! measures rotation errors as `2·vec(q)`. Here retraction uses the exact `Exp` and rotation errors
//! use the exact `Log`, so the analytic Jacobians (with `Jr⁻¹`) are exact derivatives and can be
//! checked by finite differences to 1e-5 relative. Both agree to first order at zero error.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

// The SO(3) maps are icd-data's, shared with the simulator and the mounting estimate (one
// implementation in the lowest crate that needs them); re-exported under the estimator's names.
use icd_data::so3::SMALL_ANGLE;
pub use icd_data::so3::skew;
pub use icd_data::so3::{exp as exp_so3, log as log_so3};

/// Right Jacobian of SO(3): `Exp(ω + δ) ≈ Exp(ω)·Exp(Jr(ω)·δ)`.
pub fn right_jacobian(omega: &Vector3<f64>) -> Matrix3<f64> {
    let theta2 = omega.norm_squared();
    let theta = theta2.sqrt();
    let w = skew(omega);
    let (a, b) = if theta < SMALL_ANGLE {
        (0.5 - theta2 / 24.0, 1.0 / 6.0 - theta2 / 120.0)
    } else {
        (
            (1.0 - theta.cos()) / theta2,
            (theta - theta.sin()) / (theta2 * theta),
        )
    };
    Matrix3::identity() - w * a + w * w * b
}

/// Inverse of the right Jacobian: `Log(Exp(φ)·Exp(δ)) ≈ φ + Jr⁻¹(φ)·δ`.
pub fn right_jacobian_inv(omega: &Vector3<f64>) -> Matrix3<f64> {
    let theta2 = omega.norm_squared();
    let theta = theta2.sqrt();
    let w = skew(omega);
    let c = if theta < SMALL_ANGLE {
        1.0 / 12.0 + theta2 / 720.0
    } else {
        1.0 / theta2 - (1.0 + theta.cos()) / (2.0 * theta * theta.sin())
    };
    Matrix3::identity() + w * 0.5 + w * w * c
}

/// The first-order quaternion `[1, θ/2]`, normalised. This is VINS's `Utility::deltaQ` followed by
/// the normalisation `integration_base.h` applies after each step; used only by the midpoint
/// integrator so that it reproduces VINS's mean propagation.
pub fn delta_q_first_order(theta: &Vector3<f64>) -> UnitQuaternion<f64> {
    let h = theta * 0.5;
    UnitQuaternion::from_quaternion(Quaternion::new(1.0, h.x, h.y, h.z))
}

/// Rotation that takes the measured gravity direction (the accelerometer's mean reading, "up" in
/// the body frame) to world +z, with zero yaw (VINS `Utility::g2R`).
pub fn gravity_aligned_rotation(acc_body: &Vector3<f64>) -> Option<UnitQuaternion<f64>> {
    let up = acc_body.try_normalize(1e-9)?;
    // R maps body "up" to world z.
    let r = UnitQuaternion::rotation_between(&up, &Vector3::z()).unwrap_or_else(|| {
        // up = −z: rotate by π about x.
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    let yaw = yaw_of(&r);
    Some(UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -yaw) * r)
}

/// Yaw (rotation about world z) of `R_world_body`, from the body x axis projected on the plane.
pub fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    let x = q * Vector3::x();
    x.y.atan2(x.x)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vecs() -> Vec<Vector3<f64>> {
        vec![
            Vector3::new(0.3, -0.2, 0.5),
            Vector3::new(1e-7, 2e-7, -3e-7),
            Vector3::new(2.0, 1.0, -1.5),
            Vector3::new(0.0, 0.0, 3.1),
            Vector3::zeros(),
        ]
    }

    #[test]
    fn exp_matches_nalgebra_and_log_inverts_it() {
        for w in vecs() {
            let q = exp_so3(&w);
            let reference = UnitQuaternion::from_scaled_axis(w);
            assert!(q.angle_to(&reference) < 1e-14, "{w}");
            assert!((log_so3(&q) - w).norm() < 1e-12 * (1.0 + w.norm()), "{w}");
            assert!((log_so3(&UnitQuaternion::new_unchecked(-q.into_inner())) - w).norm() < 1e-12);
        }
    }

    #[test]
    fn skew_is_the_cross_product() {
        let (a, b) = (Vector3::new(1.0, 2.0, 3.0), Vector3::new(-0.5, 0.7, 0.1));
        assert!((skew(&a) * b - a.cross(&b)).norm() < 1e-15);
    }

    /// Independent truth: central finite differences of Exp and Log themselves.
    #[test]
    fn right_jacobians_match_finite_differences() {
        let h = 1e-6;
        for w in vecs() {
            let jr = right_jacobian(&w);
            let jri = right_jacobian_inv(&w);
            assert!((jr * jri - Matrix3::identity()).norm() < 1e-9);
            let mut fd = Matrix3::zeros();
            let mut fd_inv = Matrix3::zeros();
            let q = exp_so3(&w);
            for k in 0..3 {
                let mut e = Vector3::zeros();
                e[k] = h;
                // Exp(w)^-1 Exp(w + e) = Exp(Jr e)
                let plus = log_so3(&(q.inverse() * exp_so3(&(w + e))));
                let minus = log_so3(&(q.inverse() * exp_so3(&(w - e))));
                fd.set_column(k, &((plus - minus) / (2.0 * h)));
                let lp = log_so3(&(q * exp_so3(&e)));
                let lm = log_so3(&(q * exp_so3(&-e)));
                fd_inv.set_column(k, &((lp - lm) / (2.0 * h)));
            }
            assert!((fd - jr).norm() < 1e-8, "Jr {w}: {fd} vs {jr}");
            assert!((fd_inv - jri).norm() < 1e-8, "Jr^-1 {w}");
        }
    }

    #[test]
    fn gravity_alignment_levels_the_body() {
        let tilt = exp_so3(&Vector3::new(0.2, -0.3, 1.0));
        // Body at rest with R_world_body = tilt reads f = Rᵀ·(0,0,g).
        let f = tilt.inverse() * Vector3::new(0.0, 0.0, 9.81);
        let r = gravity_aligned_rotation(&f).unwrap();
        assert!((r * f - Vector3::new(0.0, 0.0, 9.81)).norm() < 1e-12);
        assert!(yaw_of(&r).abs() < 1e-12);
        assert!(gravity_aligned_rotation(&Vector3::zeros()).is_none());
    }
}
