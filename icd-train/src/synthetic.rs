//! Analytic test trajectories with consistent IMU, for tests and demos that must not wait for a
//! dataset.
//!
//! Each sequence moves the body (IMU) frame, aligned with the world frame, along
//! `p_k(t) = Σ_j A_kj sin(ω_j t + φ_kj)` per axis k with fixed frequencies and random amplitudes
//! (velocity amplitudes `A·ω` of 0.3–1.5 m/s) and phases. The accelerometer measures specific force `p̈ + (0, 0, g)` (z-up world, gravity
//! `(0, 0, −g)`), the gyroscope zero; both get white noise. The displacement over a window is
//! `p(t_end) − p(t_start)` evaluated in closed form. Because the frequencies are shared, the
//! velocity at a window's start is a linear function of its accelerations, so the displacement
//! is learnable from the IMU window alone.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::data::RawWindow;

const G: f64 = 9.81;
/// Frequencies of the components [Hz]: at least one cycle per 1-s window for all but the
/// slowest, so a window's accelerations pin down amplitudes and phases, hence the velocity.
const FREQS_HZ: [f64; 3] = [0.8, 1.3, 2.1];

/// Settings of the analytic generator.
#[derive(Debug, Clone, Copy)]
pub struct SyntheticSpec {
    pub rate_hz: f64,
    pub window_s: f64,
    pub stride_s: f64,
    pub sequence_s: f64,
    pub acc_noise: f64,
    pub gyro_noise: f64,
}

impl Default for SyntheticSpec {
    fn default() -> Self {
        Self {
            rate_hz: 100.0,
            window_s: 1.0,
            stride_s: 0.25,
            sequence_s: 10.0,
            acc_noise: 0.05,
            gyro_noise: 0.01,
        }
    }
}

impl SyntheticSpec {
    pub fn samples(&self) -> usize {
        (self.rate_hz * self.window_s).round() as usize
    }
}

/// One analytic trajectory: `p_k(t) = Σ_j A_kj sin(ω_j t + φ_kj)`.
#[derive(Debug, Clone, Copy)]
pub struct Trajectory {
    amp: [[f64; 3]; 3],
    phase: [[f64; 3]; 3],
}

impl Trajectory {
    pub fn random(rng: &mut ChaCha8Rng) -> Self {
        Self {
            amp: std::array::from_fn(|_| {
                std::array::from_fn(|j| {
                    rng.random_range(0.3..1.5) / (std::f64::consts::TAU * FREQS_HZ[j])
                })
            }),
            phase: std::array::from_fn(|_| {
                std::array::from_fn(|_| rng.random_range(0.0..std::f64::consts::TAU))
            }),
        }
    }

    fn sum(&self, k: usize, t: f64, f: impl Fn(f64, f64) -> f64) -> f64 {
        (0..3)
            .map(|j| {
                let w = std::f64::consts::TAU * FREQS_HZ[j];
                self.amp[k][j] * f(w, w * t + self.phase[k][j])
            })
            .sum()
    }

    /// Position \[m\] of axis `k` at `t`.
    pub fn position(&self, k: usize, t: f64) -> f64 {
        self.sum(k, t, |_, a| a.sin())
    }

    /// Acceleration \[m/s²\] of axis `k` at `t` (second derivative of [`position`](Self::position)).
    pub fn acceleration(&self, k: usize, t: f64) -> f64 {
        self.sum(k, t, |w, a| -w * w * a.sin())
    }
}

/// Windows of `sequences` random analytic trajectories drawn from `seed`.
pub fn windows(spec: &SyntheticSpec, sequences: usize, seed: u64) -> Vec<RawWindow> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let t_n = spec.samples();
    let mut out = Vec::new();
    for _ in 0..sequences {
        let traj = Trajectory::random(&mut rng);
        let mut start = 0.0;
        while start + spec.window_s <= spec.sequence_s + 1e-9 {
            let mut imu = vec![0.0f32; 6 * t_n];
            for i in 0..t_n {
                let t = start + i as f64 / spec.rate_hz;
                for k in 0..3 {
                    let g = if k == 2 { G } else { 0.0 };
                    // Uniform noise with standard deviation acc_noise / gyro_noise.
                    let noise: f64 = rng.random_range(-1.0..1.0) * spec.acc_noise * 3f64.sqrt();
                    imu[k * t_n + i] = (traj.acceleration(k, t) + g + noise) as f32;
                    let gnoise: f64 = rng.random_range(-1.0..1.0) * spec.gyro_noise * 3f64.sqrt();
                    imu[(3 + k) * t_n + i] = gnoise as f32;
                }
            }
            let end = start + spec.window_s;
            let displacement_m =
                std::array::from_fn(|k| (traj.position(k, end) - traj.position(k, start)) as f32);
            out.push(RawWindow {
                imu,
                displacement_m,
                gravity_end: None,
            });
            start += spec.stride_s;
        }
    }
    out
}

/// The same windows as `body` examples: the synthetic body stays aligned with the world, so the
/// displacement in the body frame is the world one and gravity points along body −z.
pub fn as_body(windows: Vec<RawWindow>) -> Vec<RawWindow> {
    windows
        .into_iter()
        .map(|w| RawWindow {
            gravity_end: Some([0.0, 0.0, -1.0]),
            ..w
        })
        .collect()
}

/// Mean absolute displacement component, i.e. the MAE of always predicting zero.
pub fn zero_prediction_mae(windows: &[RawWindow]) -> f64 {
    let s: f64 = windows
        .iter()
        .flat_map(|w| w.displacement_m)
        .map(|v| v.abs() as f64)
        .sum();
    s / (3 * windows.len()) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn acceleration_is_the_second_derivative_of_position() {
        let traj = Trajectory::random(&mut ChaCha8Rng::seed_from_u64(5));
        let h = 1e-3;
        for k in 0..3 {
            for t in [0.0, 0.7, 3.3] {
                let fd = (traj.position(k, t + h) - 2.0 * traj.position(k, t)
                    + traj.position(k, t - h))
                    / (h * h);
                assert!(
                    (fd - traj.acceleration(k, t)).abs() < 1e-3,
                    "axis {k} t {t}: {fd}"
                );
            }
        }
    }

    #[test]
    fn windows_carry_specific_force_and_exact_displacement() {
        let spec = SyntheticSpec {
            acc_noise: 0.0,
            gyro_noise: 0.0,
            ..Default::default()
        };
        let ws = windows(&spec, 1, 3);
        assert_eq!(ws.len(), 37, "(10 s − 1 s)/0.25 s + 1 windows");
        let traj = Trajectory::random(&mut ChaCha8Rng::seed_from_u64(3));
        let t_n = spec.samples();
        // Window 4 starts at 1 s: its first z sample is p̈_z(1) + g, its displacement p(2) − p(1).
        assert!((ws[4].imu[2 * t_n] as f64 - (traj.acceleration(2, 1.0) + G)).abs() < 1e-4);
        assert!(
            (ws[4].displacement_m[0] as f64 - (traj.position(0, 2.0) - traj.position(0, 1.0)))
                .abs()
                < 1e-5
        );
        assert!(zero_prediction_mae(&ws) > 0.1);
    }
}
