//! The `body` formulation's input: the gravity direction in the body frame at every sample.
//!
//! Owns how the three gravity channels are made from a window's gyro and one orientation, the
//! same function in training (icd-train, from the ground-truth orientation) and at inference
//! (icd-slam, from the estimator's orientation). It must not read data or know a frame other
//! than the IMU's body frame and a z-up world.
//!
//! # Definition
//!
//! `ĝ_b(t) = R_world_body(t)ᵀ · (0, 0, −1)`: the unit vector along gravity (pointing down)
//! in the body frame; `(0, 0, −1)` for a level body, `(0, 0, +1)` upside down. Only the
//! direction enters: the network learns gravity's magnitude with everything else (a resting
//! accelerometer reads `−g·ĝ_b`). Yaw does not enter at all, so a caller's heading error
//! cannot reach the network.
//!
//! # From one orientation to every sample
//!
//! The caller gives the orientation at the window's end, `R_end = R_world_body(t_0 + window_s)`
//! (the estimator knows its current attitude; the ground truth's in training). Sample `j`
//! stands for `[t_j, t_j + Δt)`, `Δt = window_s / T`, and the body turns by `Exp(ω_j Δt)`
//! over it (zero-order hold, the rule of the IMU preintegration in icd-slam), so
//! `R(t_j) = R(t_j+1) · Exp(ω_j Δt)ᵀ` and, with `ĝ(t_T) = ĝ_end = R_endᵀ (0, 0, −1)`,
//!
//! ```text
//! ĝ(t_j) = Exp(ω_j Δt) · ĝ(t_j+1),   j = T−1, …, 0        (Rodrigues, in f64)
//! ```
//!
//! i.e. the window's own gyro carries the end orientation back over the window. The gyro is
//! used as given (raw, with its bias); training augments it with bias offsets so the network
//! sees the resulting drift (≤ 3° over 1 s at 0.05 rad/s).

use crate::model::{GRAVITY_CHANNELS, IMU_CHANNELS};

/// `(0, 0, −1)`: gravity's direction in the z-up world frame.
pub const GRAVITY_DIRECTION_WORLD: [f64; 3] = [0.0, 0.0, -1.0];

/// `R(q)ᵀ · v` for a unit Hamilton quaternion `q = [x, y, z, w]` (`R(q)` maps body to world).
pub fn rotate_inverse(q_xyzw: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [x, y, z, w] = q_xyzw;
    let n = (x * x + y * y + z * z + w * w).sqrt();
    let (x, y, z, w) = (x / n, y / n, z / n, w / n);
    // Rotation matrix of q, transposed, times v.
    let r = [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ];
    std::array::from_fn(|i| r[0][i] * v[0] + r[1][i] * v[1] + r[2][i] * v[2])
}

/// The gravity direction in the body frame of an orientation `R_world_body` (`[x, y, z, w]`):
/// `R_world_bodyᵀ (0, 0, −1)`.
pub fn gravity_in_body(q_world_body_xyzw: [f64; 4]) -> [f64; 3] {
    rotate_inverse(q_world_body_xyzw, GRAVITY_DIRECTION_WORLD)
}

/// `Exp(φ) · v` (Rodrigues: `v cos θ + (φ × v) sin θ/θ + φ (φ·v)(1 − cos θ)/θ²`, θ = |φ|).
/// Below θ = 0.01 rad (every step of a ≤ 10 rad/s gyro at ≥ 1 kHz) the three factors come
/// from their Taylor series to θ⁴, exact to f64 rounding there (the first dropped term is
/// θ⁶/5040 < 2·10⁻¹⁶) and free of the square root and sine of the exact form.
fn rotate_by_vector(phi: [f64; 3], v: [f64; 3]) -> [f64; 3] {
    let th2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2];
    let (c, a, b) = if th2 < 1e-4 {
        let th4 = th2 * th2;
        (
            1.0 - th2 / 2.0 + th4 / 24.0,
            1.0 - th2 / 6.0 + th4 / 120.0,
            0.5 - th2 / 24.0 + th4 / 720.0,
        )
    } else {
        let th = th2.sqrt();
        let (s, c) = th.sin_cos();
        (c, s / th, (1.0 - c) / th2)
    };
    let pxv = [
        phi[1] * v[2] - phi[2] * v[1],
        phi[2] * v[0] - phi[0] * v[2],
        phi[0] * v[1] - phi[1] * v[0],
    ];
    let pdv = phi[0] * v[0] + phi[1] * v[1] + phi[2] * v[2];
    std::array::from_fn(|i| v[i] * c + pxv[i] * a + phi[i] * pdv * b)
}

/// The three gravity channels of one window (`3 × T`, channel-major x, y, z), from its raw
/// gyro (`3 × T`, channel-major, rad/s) and the gravity direction in the body frame at the
/// window's end (module docs). `dt_s` = `window_s / T`.
///
/// # Panics
/// If `gyro.len()` is not a multiple of 3.
pub fn gravity_channels(gyro: &[f32], gravity_end_body: [f64; 3], dt_s: f64) -> Vec<f32> {
    assert!(gyro.len().is_multiple_of(3), "gyro is 3 × T values");
    let t = gyro.len() / 3;
    let mut out = vec![0.0f32; GRAVITY_CHANNELS * t];
    let n = gravity_end_body.iter().map(|c| c * c).sum::<f64>().sqrt();
    let mut g = gravity_end_body.map(|c| c / n);
    for j in (0..t).rev() {
        let phi = [
            gyro[j] as f64 * dt_s,
            gyro[t + j] as f64 * dt_s,
            gyro[2 * t + j] as f64 * dt_s,
        ];
        // A rotation keeps the norm; 1000 f64 steps drift by ~1e-13, far below f32.
        g = rotate_by_vector(phi, g);
        for (c, v) in g.iter().enumerate() {
            out[c * t + j] = *v as f32;
        }
    }
    out
}

/// A body-formulation input window (`9 × T`, channel-major: acc, gyro, gravity direction) from
/// a raw `6 × T` IMU window and the orientation `R_world_body` at the window's end.
///
/// # Panics
/// If `imu.len()` is not a multiple of 6.
pub fn body_input(imu: &[f32], q_world_body_end_xyzw: [f64; 4], window_s: f64) -> Vec<f32> {
    body_input_from_gravity(imu, gravity_in_body(q_world_body_end_xyzw), window_s)
}

/// As [`body_input`] with the gravity direction at the window's end given directly.
///
/// # Panics
/// If `imu.len()` is not a multiple of 6.
pub fn body_input_from_gravity(imu: &[f32], gravity_end_body: [f64; 3], window_s: f64) -> Vec<f32> {
    assert!(
        imu.len().is_multiple_of(IMU_CHANNELS),
        "imu is 6 × T values"
    );
    let t = imu.len() / IMU_CHANNELS;
    let mut out = Vec::with_capacity((IMU_CHANNELS + GRAVITY_CHANNELS) * t);
    out.extend_from_slice(imu);
    out.extend(gravity_channels(
        &imu[3 * t..],
        gravity_end_body,
        window_s / t as f64,
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < tol)
    }

    #[test]
    fn gravity_in_body_by_hand() {
        // Level: straight down. Rolled +90° about x: body y points down, so ĝ_b = (0, −1, 0)
        // ... R_x(90°)ᵀ (0, 0, −1) = (0, −1, 0)? R_x(θ)ᵀ e_z = (0, −sin θ, cos θ)·(−1) → (0, 1, 0)·…
        assert!(close(
            gravity_in_body([0.0, 0.0, 0.0, 1.0]),
            [0.0, 0.0, -1.0],
            1e-15
        ));
        let h = std::f64::consts::FRAC_1_SQRT_2;
        // R_x(90°): body z = world −y, body y = world z. Gravity (world −z) = body −y.
        assert!(close(
            gravity_in_body([h, 0.0, 0.0, h]),
            [0.0, -1.0, 0.0],
            1e-15
        ));
        // R_y(90°): body x = world −z, so gravity is body +x.
        assert!(close(
            gravity_in_body([0.0, h, 0.0, h]),
            [1.0, 0.0, 0.0],
            1e-15
        ));
        // Yaw changes nothing.
        let (s, c) = (0.7f64 / 2.0).sin_cos();
        assert!(close(
            gravity_in_body([0.0, 0.0, s, c]),
            [0.0, 0.0, -1.0],
            1e-15
        ));
        // A non-unit quaternion is normalised.
        assert!(close(
            gravity_in_body([0.0, 2.0, 0.0, 2.0]),
            [1.0, 0.0, 0.0],
            1e-15
        ));
    }

    #[test]
    fn gravity_channels_follow_a_constant_roll_rate_exactly() {
        // ω = (w, 0, 0) for the whole window: R(t_j) = R_end · R_x(w (T − j) Δt)ᵀ, so
        // ĝ(t_j) = R_x(w (T − j) Δt) ĝ_end; with ĝ_end = (0, 0, −1):
        // R_x(a) (0, 0, −1) = (0, sin a, −cos a).
        let (t, w, window_s) = (100usize, 1.3f64, 1.0);
        let dt = window_s / t as f64;
        let mut gyro = vec![0.0f32; 3 * t];
        gyro[..t].fill(w as f32);
        let ch = gravity_channels(&gyro, [0.0, 0.0, -1.0], dt);
        for j in [0, 1, 50, 99] {
            let a = (w as f32 as f64) * (t - j) as f64 * dt;
            let want = [0.0, a.sin(), -a.cos()];
            let got = [ch[j] as f64, ch[t + j] as f64, ch[2 * t + j] as f64];
            assert!(close(got, want, 2e-7), "sample {j}: {got:?} vs {want:?}");
        }
        // Zero rate: every sample is the end direction.
        let ch = gravity_channels(&vec![0.0; 3 * t], [0.6, 0.0, -0.8], dt);
        assert!(ch[..t].iter().all(|&v| v == 0.6f32) && ch[2 * t..].iter().all(|&v| v == -0.8f32));
    }

    #[test]
    fn large_steps_use_the_exact_rotation() {
        // θ = 0.5 rad per step (above the series threshold) about z on ĝ = (1, 0, 0).
        let ch = gravity_channels(&[0.0, 0.0, 0.5], [1.0, 0.0, 0.0], 1.0);
        assert!(close(
            [ch[0] as f64, ch[1] as f64, ch[2] as f64],
            [0.5f64.cos(), 0.5f64.sin(), 0.0],
            1e-7
        ));
        // Series and exact form agree at the threshold.
        let phi: [f64; 3] = [0.006, -0.005, 0.0045];
        let v: [f64; 3] = [0.3, -0.2, 0.93];
        let th = (phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]).sqrt();
        let k = phi.map(|c| c / th);
        let kxv = [
            k[1] * v[2] - k[2] * v[1],
            k[2] * v[0] - k[0] * v[2],
            k[0] * v[1] - k[1] * v[0],
        ];
        let kdv = k[0] * v[0] + k[1] * v[1] + k[2] * v[2];
        let exact: [f64; 3] = std::array::from_fn(|i| {
            v[i] * th.cos() + kxv[i] * th.sin() + k[i] * kdv * (1.0 - th.cos())
        });
        assert!(close(rotate_by_vector(phi, v), exact, 1e-15));
    }

    #[test]
    fn body_input_is_imu_then_gravity() {
        let t = 4;
        let imu: Vec<f32> = (0..6 * t).map(|i| i as f32 * 0.01).collect();
        let x = body_input(&imu, [0.0, 0.0, 0.0, 1.0], 1.0);
        assert_eq!(x.len(), 9 * t);
        assert_eq!(&x[..6 * t], &imu[..]);
        assert_eq!(
            &x[6 * t..],
            &gravity_channels(&imu[3 * t..], [0.0, 0.0, -1.0], 0.25)[..]
        );
    }
}
