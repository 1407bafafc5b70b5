//! Training-time IMU augmentation (as TLIO's): per-window sensor-bias offsets, a tilt of the
//! gravity direction the `body` formulation is given, optional white noise.
//!
//! The magnitudes of the `body` profile are TLIO's (Liu et al., RA-L 2020, §IV-C): bias offsets
//! uniform in ±0.2 m/s² (accelerometer) and ±0.05 rad/s (gyro) per axis and window, and a
//! gravity-direction perturbation by an angle uniform in [0°, 5°] about a random axis
//! perpendicular to it. The bias offsets stand for a turn-on bias the network has not seen; the
//! tilt for the estimator's attitude error (the only way an attitude error reaches the `body`
//! network: its target does not depend on the attitude, its gravity input does). Noise is off
//! unless asked for: real logs carry their own.
//!
//! Order inside one window (the inference order): the offsets and noise are added to the raw
//! IMU, the gravity direction at the window's end is tilted, and the *perturbed* gyro carries
//! it back over the window (`icd_model::body::gravity_channels`), so a gyro-bias offset also
//! drifts the gravity channels, as a real bias does at inference.
//!
//! Determinism: all draws come from the caller's ChaCha8 stream, one window after the other in
//! batch order (the trainer uses a stream of its own per epoch, a pure function of the seed and
//! the epoch, so `--resume` replays it). Augmentation never touches validation or test windows.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Magnitudes of the augmentation (all 0 = off, the default and the `paper` profile).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AugmentationConfig {
    /// Accelerometer bias offset per window, uniform in ±this per axis \[m/s²\] (TLIO 0.2).
    pub accel_bias_m_s2: f64,
    /// Gyro bias offset per window, uniform in ±this per axis \[rad/s\] (TLIO 0.05).
    pub gyro_bias_rad_s: f64,
    /// Largest tilt of the given gravity direction \[deg\]: a rotation by an angle uniform in
    /// [0, this] about a random axis perpendicular to it (TLIO 5). `body` only.
    pub gravity_tilt_deg: f64,
    /// White noise added to every accelerometer sample, σ \[m/s²\] (default 0).
    pub accel_noise_m_s2: f64,
    /// White noise added to every gyro sample, σ \[rad/s\] (default 0).
    pub gyro_noise_rad_s: f64,
}

impl AugmentationConfig {
    /// TLIO's magnitudes (module docs); no white noise.
    pub fn tlio() -> Self {
        Self {
            accel_bias_m_s2: 0.2,
            gyro_bias_rad_s: 0.05,
            gravity_tilt_deg: 5.0,
            accel_noise_m_s2: 0.0,
            gyro_noise_rad_s: 0.0,
        }
    }

    /// True when nothing is perturbed.
    pub fn is_off(&self) -> bool {
        self.accel_bias_m_s2 == 0.0
            && self.gyro_bias_rad_s == 0.0
            && self.gravity_tilt_deg == 0.0
            && self.accel_noise_m_s2 == 0.0
            && self.gyro_noise_rad_s == 0.0
    }

    /// Checks every magnitude is finite and non-negative, the tilt below 90°.
    pub fn validate(&self) -> Result<(), String> {
        let v = [
            self.accel_bias_m_s2,
            self.gyro_bias_rad_s,
            self.gravity_tilt_deg,
            self.accel_noise_m_s2,
            self.gyro_noise_rad_s,
        ];
        if v.iter().any(|x| !(x.is_finite() && *x >= 0.0)) || self.gravity_tilt_deg >= 90.0 {
            return Err(format!(
                "augmentation magnitudes must be finite and ≥ 0 (tilt below 90°): {self:?}"
            ));
        }
        Ok(())
    }
}

/// A uniform draw in `±a` (exactly 0, and no draw, when `a == 0`).
fn symmetric(rng: &mut ChaCha8Rng, a: f64) -> f64 {
    if a == 0.0 {
        0.0
    } else {
        rng.random_range(-a..a)
    }
}

/// A standard normal draw (Box–Muller on two uniforms; one of the pair is used, so every call
/// consumes exactly two draws whatever came before).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// `g` turned by `angle_rad` about the axis `cos ψ · e1 + sin ψ · e2` perpendicular to it.
pub fn tilt(g: [f64; 3], angle_rad: f64, psi_rad: f64) -> [f64; 3] {
    let n = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
    let g = g.map(|c| c / n);
    // e1: a unit vector ⊥ g (from the coordinate axis least aligned with g); e2 = g × e1.
    let a = if g[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let d = a[0] * g[0] + a[1] * g[1] + a[2] * g[2];
    let e1 = {
        let v = [a[0] - d * g[0], a[1] - d * g[1], a[2] - d * g[2]];
        let m = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        v.map(|c| c / m)
    };
    let e2 = [
        g[1] * e1[2] - g[2] * e1[1],
        g[2] * e1[0] - g[0] * e1[2],
        g[0] * e1[1] - g[1] * e1[0],
    ];
    let (sp, cp) = psi_rad.sin_cos();
    let k: [f64; 3] = std::array::from_fn(|i| cp * e1[i] + sp * e2[i]);
    // Rodrigues with k ⊥ g: g' = g cos θ + (k × g) sin θ.
    let kxg = [
        k[1] * g[2] - k[2] * g[1],
        k[2] * g[0] - k[0] * g[2],
        k[0] * g[1] - k[1] * g[0],
    ];
    let (s, c) = angle_rad.sin_cos();
    std::array::from_fn(|i| g[i] * c + kxg[i] * s)
}

/// One window's perturbation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perturbation {
    pub accel_bias_m_s2: [f64; 3],
    pub gyro_bias_rad_s: [f64; 3],
    /// Tilt angle \[rad\] and the angle ψ of its axis in the plane ⊥ gravity \[rad\].
    pub tilt_rad: f64,
    pub tilt_axis_rad: f64,
}

impl Perturbation {
    /// Draws the per-window part (biases, tilt) in a fixed order: accelerometer x y z, gyro
    /// x y z, tilt angle, tilt axis; a magnitude of 0 draws nothing.
    pub fn draw(cfg: &AugmentationConfig, rng: &mut ChaCha8Rng) -> Self {
        let accel_bias_m_s2 = std::array::from_fn(|_| symmetric(rng, cfg.accel_bias_m_s2));
        let gyro_bias_rad_s = std::array::from_fn(|_| symmetric(rng, cfg.gyro_bias_rad_s));
        let (tilt_rad, tilt_axis_rad) = if cfg.gravity_tilt_deg > 0.0 {
            (
                rng.random_range(0.0..cfg.gravity_tilt_deg.to_radians()),
                rng.random_range(0.0..std::f64::consts::TAU),
            )
        } else {
            (0.0, 0.0)
        };
        Self {
            accel_bias_m_s2,
            gyro_bias_rad_s,
            tilt_rad,
            tilt_axis_rad,
        }
    }
}

/// Perturbs one raw `6 × T` window in place (biases and noise, drawn from `rng` after the
/// per-window part) and returns the per-window perturbation (for the gravity tilt).
pub fn perturb_raw(
    cfg: &AugmentationConfig,
    imu: &mut [f32],
    rng: &mut ChaCha8Rng,
) -> Perturbation {
    let p = Perturbation::draw(cfg, rng);
    let t = imu.len() / 6;
    for (c, chunk) in imu.chunks_exact_mut(t).enumerate() {
        let (bias, sigma) = if c < 3 {
            (p.accel_bias_m_s2[c], cfg.accel_noise_m_s2)
        } else {
            (p.gyro_bias_rad_s[c - 3], cfg.gyro_noise_rad_s)
        };
        for v in chunk.iter_mut() {
            let noise = if sigma > 0.0 {
                sigma * normal(rng)
            } else {
                0.0
            };
            *v = (*v as f64 + bias + noise) as f32;
        }
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn tilt_turns_by_the_angle_about_a_perpendicular_axis() {
        let g = [0.0, 0.0, -1.0];
        for psi in [0.0, 1.0, 4.0] {
            let t = tilt(g, 5f64.to_radians(), psi);
            let cos = -t[2];
            assert!((cos - 5f64.to_radians().cos()).abs() < 1e-12, "{t:?}");
            let n = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
            assert!((n - 1.0).abs() < 1e-12);
        }
        // ψ selects the axis: ψ and ψ + π tilt in opposite directions.
        let a = tilt(g, 0.1, 0.3);
        let b = tilt(g, 0.1, 0.3 + std::f64::consts::PI);
        assert!((a[0] + b[0]).abs() < 1e-12 && (a[1] + b[1]).abs() < 1e-12);
    }

    #[test]
    fn same_seed_same_perturbation_and_bounds_hold() {
        let cfg = AugmentationConfig {
            accel_noise_m_s2: 0.1,
            gyro_noise_rad_s: 0.01,
            ..AugmentationConfig::tlio()
        };
        let run = |seed: u64| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut w = vec![1.0f32; 6 * 20];
            let p = perturb_raw(&cfg, &mut w, &mut rng);
            (w, p)
        };
        let (a, pa) = run(3);
        let (b, pb) = run(3);
        assert_eq!(a, b);
        assert_eq!(pa, pb);
        assert_ne!(run(4).0, a);
        for k in 0..3 {
            assert!(pa.accel_bias_m_s2[k].abs() <= 0.2 && pa.gyro_bias_rad_s[k].abs() <= 0.05);
        }
        assert!((0.0..5f64.to_radians()).contains(&pa.tilt_rad));
        // Everything off: the window is untouched and nothing is drawn.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut w = vec![1.0f32; 12];
        let p = perturb_raw(&AugmentationConfig::default(), &mut w, &mut rng);
        assert_eq!(w, vec![1.0f32; 12]);
        assert_eq!(p.tilt_rad, 0.0);
        assert_eq!(
            rng.random::<u64>(),
            ChaCha8Rng::seed_from_u64(3).random::<u64>()
        );
    }
}
