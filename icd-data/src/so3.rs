//! SO(3) arithmetic shared by the simulator, the mounting estimate and the estimator: the
//! skew matrix and its inverse, and the exponential and logarithm maps.
//!
//! Conventions (VINS-Fusion `utility.h`): Hamilton unit quaternions, `[v]× w = v × w`, rotation
//! vectors with the angle in \[0, π\].
//!
//! Two exponential forms exist on purpose, and each caller keeps the one its outputs were
//! defined with (they agree to round-off, not bit for bit):
//! * [`exp`] / [`log`]: the closed-form quaternion maps with Taylor series below
//!   [`SMALL_ANGLE`], whose cancellation-free small-angle behaviour the estimator's
//!   finite-difference-checked Jacobians rely on;
//! * [`exp_rotation`]: the Rodrigues rotation matrix (nalgebra's `Rotation3::new`), the
//!   integrator of the simulator's splines and of the mounting estimate.
//!
//! Pure functions of their arguments; it must not know about frames, trajectories or factors.

use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};

/// Below this angle \[rad\] the closed forms switch to Taylor series (their cancellation error
/// would otherwise exceed ~1e-10).
pub const SMALL_ANGLE: f64 = 1e-5;

/// The skew-symmetric matrix `[v]×` with `[v]× w = v × w`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Inverse of [`skew`], taking the antisymmetric part (robust to round-off).
pub fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        0.5 * (m[(2, 1)] - m[(1, 2)]),
        0.5 * (m[(0, 2)] - m[(2, 0)]),
        0.5 * (m[(1, 0)] - m[(0, 1)]),
    )
}

/// `Exp(ω)`: the rotation by angle `|ω|` about `ω/|ω|`, as a unit quaternion
/// `[cos(θ/2), sin(θ/2) ω/θ]` (series of `sin(θ/2)/θ` below [`SMALL_ANGLE`]).
pub fn exp(omega: &Vector3<f64>) -> UnitQuaternion<f64> {
    let theta = omega.norm();
    let half = 0.5 * theta;
    // sin(θ/2)/θ, with its series below SMALL_ANGLE.
    let k = if theta < SMALL_ANGLE {
        0.5 - theta * theta / 48.0
    } else {
        half.sin() / theta
    };
    UnitQuaternion::new_unchecked(Quaternion::new(
        half.cos(),
        k * omega.x,
        k * omega.y,
        k * omega.z,
    ))
}

/// `Log(q)`: the rotation vector with angle in \[0, π\]. Uses `atan2` rather than `acos` so
/// small rotations keep full precision (nalgebra's `scaled_axis` uses `acos(w)`, which loses
/// half the digits near the identity and would spoil finite-difference Jacobian checks).
pub fn log(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let (mut w, mut v) = (q.w, q.imag());
    // q and -q are the same rotation; pick w >= 0 so the angle is in [0, π].
    if w < 0.0 {
        w = -w;
        v = -v;
    }
    let s = v.norm();
    if s < SMALL_ANGLE {
        // θ = 2·atan(s/w) ≈ 2s/w·(1 − s²/(3w²)); the factor is θ/s.
        let k = 2.0 / w * (1.0 - s * s / (3.0 * w * w));
        return v * k;
    }
    let theta = 2.0 * s.atan2(w);
    v * (theta / s)
}

/// `Exp(ω)` as a rotation matrix by the Rodrigues formula (nalgebra's
/// `Rotation3::from_scaled_axis`): the form the simulator's splines and the mounting estimate
/// integrate with.
pub fn exp_rotation(omega: &Vector3<f64>) -> Rotation3<f64> {
    Rotation3::from_scaled_axis(*omega)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rotation_vectors() -> Vec<Vector3<f64>> {
        vec![
            Vector3::new(0.3, -0.2, 0.1),
            Vector3::new(-1.2, 0.4, 2.0),
            Vector3::new(1e-7, -2e-7, 3e-8),
            Vector3::new(0.0, 0.0, 3.0),
            Vector3::new(2e-6, 1e-6, -3e-6),
        ]
    }

    #[test]
    fn skew_is_the_cross_product_and_vee_inverts_it() {
        let (a, b) = (Vector3::new(1.0, -2.0, 0.5), Vector3::new(0.3, 0.7, -1.1));
        assert_eq!(skew(&a) * b, a.cross(&b));
        assert_eq!(vee(&skew(&a)), a);
        // vee takes the antisymmetric part: a symmetric addition does not change it.
        let sym = Matrix3::new(1.0, 2.0, 3.0, 2.0, 5.0, 6.0, 3.0, 6.0, 9.0);
        assert_eq!(vee(&(skew(&a) + sym)), a);
    }

    #[test]
    fn exp_matches_nalgebra_and_rodrigues() {
        for w in rotation_vectors() {
            let q = exp(&w);
            let truth = UnitQuaternion::from_scaled_axis(w);
            assert!(q.angle_to(&truth) < 1e-14, "{w:?}");
            assert!((q.norm() - 1.0).abs() < 1e-15);
            let r = exp_rotation(&w);
            assert!((r.matrix() - q.to_rotation_matrix().matrix()).norm() < 1e-14);
        }
        // Rodrigues by hand: 90° about z takes x to y.
        let r = exp_rotation(&Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2));
        assert!((r * Vector3::x() - Vector3::y()).norm() < 1e-15);
    }

    #[test]
    fn log_inverts_exp_and_matches_nalgebra_away_from_identity() {
        for w in rotation_vectors() {
            let back = log(&exp(&w));
            assert!(
                (back - w).norm() <= 1e-15 * w.norm().max(1.0),
                "{w:?} {back:?}"
            );
            if w.norm() > 0.1 {
                let truth = UnitQuaternion::from_scaled_axis(w).scaled_axis();
                assert!((log(&exp(&w)) - truth).norm() < 1e-13);
            }
        }
        // q and −q give the same rotation vector.
        let q = exp(&Vector3::new(0.4, 0.1, -0.3));
        let neg = UnitQuaternion::new_unchecked(-q.into_inner());
        assert!((log(&q) - log(&neg)).norm() < 1e-15);
    }

    #[test]
    fn vee_of_the_derivative_of_exp_is_the_rate() {
        // d/dt Exp(t ω) at t = 0 is [ω]×: central differences of the Rodrigues matrix.
        let w = Vector3::new(0.7, -0.4, 0.2);
        let h = 1e-6;
        let d = (exp_rotation(&(w * h)).into_inner() - exp_rotation(&(-w * h)).into_inner())
            / (2.0 * h);
        assert!((vee(&d) - w).norm() < 1e-9);
    }
}
