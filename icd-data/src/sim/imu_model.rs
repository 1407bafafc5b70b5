//! The IMU sensor model.
//!
//! Measurement equations (body frame, sampled instantaneously at `t0 + k / rate`):
//!
//! ```text
//! ω_m = (I + M_g) S_g ω + b_g + vib_g + n_g
//! a_m = (I + M_a) S_a Rᵀ(a_world + g e_z) + b_a + vib_a + n_a
//! ```
//!
//! with discrete white noise `n ~ N(0, σ_c² · rate)` (σ_d = σ_c·√rate), bias random walk
//! `b_{k+1} = b_k + σ_rw·√dt·N(0, I)` from a per-sequence turn-on bias, fixed scale factors
//! `S = diag(1 + s)`, misalignment `M` (off-diagonal), motor vibration (four rotor sinusoids at
//! a frequency following the collective thrust, amplitude ∝ thrust, plus broadband), then saturation at
//! the full-scale range and quantisation to the LSB.
//!
//! Defaults describe the class of 6-axis consumer MEMS in the DAVIS346 (an InvenSense
//! MPU-6500-class part) on a 5-inch racing quadrotor; each number's source is in
//! [`ImuConfig::parameter_sources`] and in sim.json.

use super::trajectory::Trajectory;
use crate::types::{GRAVITY_M_S2, ImuNoiseDensities, ImuSample};
use nalgebra::{Matrix3, Vector3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal, UnitSphere};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::TAU;

/// Motor vibration model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VibrationConfig {
    /// Rotor rotation frequency at hover \[Hz\]. Rotor speed ∝ √thrust, so the frequency follows
    /// `f_hover · √(T / T_hover)`.
    pub hover_rotor_hz: f64,
    /// Standard deviation of the per-rotor frequency offset (motor/prop differences and the
    /// attitude controller's differential thrust), fraction of the frequency.
    pub rotor_spread_frac: f64,
    /// Accelerometer vibration amplitude per rotor at hover \[m/s²\]; scales with thrust / T_hover
    /// (imbalance force ∝ rotor speed²).
    pub accel_amplitude_hover_m_s2: f64,
    /// Gyroscope vibration amplitude per rotor at hover \[rad/s\].
    pub gyro_amplitude_hover_rad_s: f64,
    /// Broadband (prop-wash, frame resonance) accelerometer noise std per sample at hover \[m/s²\],
    /// scaled with thrust / T_hover.
    pub accel_broadband_hover_m_s2: f64,
    /// Broadband gyroscope noise std per sample at hover \[rad/s\].
    pub gyro_broadband_hover_rad_s: f64,
}

impl Default for VibrationConfig {
    fn default() -> Self {
        VibrationConfig {
            hover_rotor_hz: 180.0,
            rotor_spread_frac: 0.03,
            accel_amplitude_hover_m_s2: 1.0,
            gyro_amplitude_hover_rad_s: 0.03,
            accel_broadband_hover_m_s2: 0.3,
            gyro_broadband_hover_rad_s: 0.01,
        }
    }
}

/// IMU model parameters. Continuous-time noise figures in Kalibr units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImuConfig {
    /// Sample rate \[Hz\].
    pub rate_hz: f64,
    pub accel_noise_density_m_s2_sqrt_hz: f64,
    pub accel_random_walk_m_s3_sqrt_hz: f64,
    pub gyro_noise_density_rad_s_sqrt_hz: f64,
    pub gyro_random_walk_rad_s2_sqrt_hz: f64,
    /// Std of the per-sequence turn-on bias, per axis.
    pub accel_turn_on_bias_sigma_m_s2: f64,
    pub gyro_turn_on_bias_sigma_rad_s: f64,
    /// Std of the per-axis scale-factor error (fraction).
    pub accel_scale_sigma: f64,
    pub gyro_scale_sigma: f64,
    /// Std of each off-diagonal misalignment / cross-axis term (fraction ≈ rad).
    pub accel_misalignment_sigma: f64,
    pub gyro_misalignment_sigma: f64,
    pub vibration: VibrationConfig,
    /// Full-scale range (saturation) \[m/s²\] and \[rad/s\].
    pub accel_range_m_s2: f64,
    pub gyro_range_rad_s: f64,
    /// Quantisation step (16-bit over the full-scale range); 0 disables.
    pub accel_lsb_m_s2: f64,
    pub gyro_lsb_rad_s: f64,
    /// Noise figures written to calibration.json, i.e. what an estimator is told: the values
    /// shipped with UZH-FPV (Kalibr, deliberately inflated for VIO), as a user of the real
    /// dataset would configure them.
    pub nominal: ImuNoiseDensities,
}

/// The Kalibr values shipped with UZH-FPV (`imu.yaml` of the calibration sequences).
pub const UZH_FPV_KALIBR_NOISE: ImuNoiseDensities = ImuNoiseDensities {
    accelerometer_noise_density: 0.1,
    accelerometer_random_walk: 0.002,
    gyroscope_noise_density: 0.05,
    gyroscope_random_walk: 4.0e-5,
    rate_hz: 1000.0,
};

impl Default for ImuConfig {
    fn default() -> Self {
        let g = GRAVITY_M_S2;
        ImuConfig {
            rate_hz: 1000.0,
            // MPU-6500-class datasheet: accelerometer noise 300 µg/√Hz, gyro 0.01 °/s/√Hz.
            accel_noise_density_m_s2_sqrt_hz: 300e-6 * g,
            accel_random_walk_m_s3_sqrt_hz: 3.0e-3,
            gyro_noise_density_rad_s_sqrt_hz: 0.01f64.to_radians(),
            gyro_random_walk_rad_s2_sqrt_hz: 1.9393e-5,
            // Datasheet initial tolerances (±60 mg zero-g offset, ±5 °/s zero-rate offset) as 3σ.
            accel_turn_on_bias_sigma_m_s2: 0.060 * g / 3.0,
            gyro_turn_on_bias_sigma_rad_s: 5.0f64.to_radians() / 3.0,
            // Datasheet sensitivity tolerance ±3 % as 3σ; cross-axis sensitivity ±2 % as 3σ.
            accel_scale_sigma: 0.01,
            gyro_scale_sigma: 0.01,
            accel_misalignment_sigma: 0.02 / 3.0,
            gyro_misalignment_sigma: 0.02 / 3.0,
            vibration: VibrationConfig::default(),
            // ±16 g and ±2000 °/s: the ranges a racing quadrotor needs (multi-g turns plus
            // vibration, > 10 rad/s flips); 16-bit converters.
            accel_range_m_s2: 16.0 * g,
            gyro_range_rad_s: 2000f64.to_radians(),
            accel_lsb_m_s2: 16.0 * g / 32768.0,
            gyro_lsb_rad_s: 2000f64.to_radians() / 32768.0,
            nominal: UZH_FPV_KALIBR_NOISE,
        }
    }
}

impl ImuConfig {
    /// The `--ideal` model: exact kinematics, no noise, bias, scale, vibration, clipping or
    /// quantisation.
    pub fn ideal() -> Self {
        ImuConfig {
            accel_noise_density_m_s2_sqrt_hz: 0.0,
            accel_random_walk_m_s3_sqrt_hz: 0.0,
            gyro_noise_density_rad_s_sqrt_hz: 0.0,
            gyro_random_walk_rad_s2_sqrt_hz: 0.0,
            accel_turn_on_bias_sigma_m_s2: 0.0,
            gyro_turn_on_bias_sigma_rad_s: 0.0,
            accel_scale_sigma: 0.0,
            gyro_scale_sigma: 0.0,
            accel_misalignment_sigma: 0.0,
            gyro_misalignment_sigma: 0.0,
            vibration: VibrationConfig {
                accel_amplitude_hover_m_s2: 0.0,
                gyro_amplitude_hover_rad_s: 0.0,
                accel_broadband_hover_m_s2: 0.0,
                gyro_broadband_hover_rad_s: 0.0,
                ..VibrationConfig::default()
            },
            accel_range_m_s2: f64::INFINITY,
            gyro_range_rad_s: f64::INFINITY,
            accel_lsb_m_s2: 0.0,
            gyro_lsb_rad_s: 0.0,
            ..ImuConfig::default()
        }
    }

    /// Where each default comes from (written to sim.json).
    pub fn parameter_sources() -> BTreeMap<&'static str, &'static str> {
        BTreeMap::from([
            (
                "imu.rate_hz",
                "UZH-FPV Davis IMU rate, 1000 Hz (data README)",
            ),
            (
                "imu.accel_noise_density_m_s2_sqrt_hz",
                "300 µg/√Hz: accelerometer noise spectral density of the InvenSense MPU-6500 datasheet, the consumer 6-axis MEMS class of the DAVIS346 IMU; the Kalibr value 0.1 shipped with UZH-FPV is inflated for VIO",
            ),
            (
                "imu.gyro_noise_density_rad_s_sqrt_hz",
                "0.01 °/s/√Hz: gyroscope rate noise spectral density of the MPU-6500 datasheet (Kalibr's 0.05 rad/s/√Hz is inflated ~290×)",
            ),
            (
                "imu.accel_random_walk_m_s3_sqrt_hz",
                "3.0e-3: Allan-variance value of the EuRoC ADIS16448 (sensor.yaml); MEMS datasheets give no random walk, and a consumer part is not better than this",
            ),
            (
                "imu.gyro_random_walk_rad_s2_sqrt_hz",
                "1.9393e-5: Allan-variance value of the EuRoC ADIS16448 (sensor.yaml)",
            ),
            (
                "imu.accel_turn_on_bias_sigma_m_s2",
                "MPU-6500 datasheet initial zero-g tolerance ±60 mg taken as 3σ (raw, uncompensated sensor data)",
            ),
            (
                "imu.gyro_turn_on_bias_sigma_rad_s",
                "MPU-6500 datasheet initial zero-rate tolerance ±5 °/s taken as 3σ",
            ),
            (
                "imu.accel_scale_sigma / gyro_scale_sigma",
                "datasheet sensitivity tolerance ±3 % taken as 3σ",
            ),
            (
                "imu.accel_misalignment_sigma / gyro_misalignment_sigma",
                "datasheet cross-axis sensitivity ±2 % taken as 3σ",
            ),
            (
                "imu.vibration.hover_rotor_hz",
                "5-inch racing quadrotor: ~28k rpm loaded maximum on 4S, thrust-to-weight ~6 ⇒ hover ≈ 28k/√6 ≈ 11k rpm ≈ 180 Hz; frequency ∝ √thrust",
            ),
            (
                "imu.vibration.rotor_spread_frac",
                "3 %: motor/propeller differences and differential thrust of the attitude controller",
            ),
            (
                "imu.vibration.accel_amplitude_hover_m_s2",
                "1 m/s² (~0.1 g) per rotor at hover, ∝ thrust (imbalance force ∝ rpm²): order of magnitude of unfiltered accelerometer traces of hard-mounted flight controllers on racing quadrotors",
            ),
            (
                "imu.vibration.gyro_amplitude_hover_rad_s",
                "0.03 rad/s (~2 °/s) per rotor at hover, ∝ thrust: order of magnitude of raw gyro noise peaks at the motor frequency in racing-quad flight logs",
            ),
            (
                "imu.vibration.accel_broadband_hover_m_s2 / gyro_broadband_hover_rad_s",
                "broadband prop-wash and frame-resonance noise, 0.3 m/s² and 0.01 rad/s per sample at hover, ∝ thrust (same sources, order of magnitude)",
            ),
            (
                "imu.accel_range_m_s2 / gyro_range_rad_s",
                "±16 g, ±2000 °/s: largest MPU-6500 ranges, needed by multi-g racing manoeuvres",
            ),
            (
                "imu.accel_lsb_m_s2 / gyro_lsb_rad_s",
                "16-bit converters over the full-scale range",
            ),
            (
                "imu.nominal",
                "Kalibr values shipped with UZH-FPV (0.1, 0.002, 0.05, 4e-5): what an estimator on the real data is configured with; written to calibration.json",
            ),
        ])
    }
}

/// The per-sequence realisation of the sensor errors (saved in sim.json: the truth an
/// estimator or calibration study can compare against).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImuErrors {
    pub accel_turn_on_bias_m_s2: [f64; 3],
    pub gyro_turn_on_bias_rad_s: [f64; 3],
    /// Row-major `(I + M) S`.
    pub accel_matrix: [[f64; 3]; 3],
    pub gyro_matrix: [[f64; 3]; 3],
    /// Per-rotor frequency factor `1 + δ_r`.
    pub rotor_frequency_factor: [f64; 4],
    pub rotor_phase0_rad: [f64; 4],
    /// Unit directions of each rotor's vibration in the body frame.
    pub accel_vibration_dir: [[f64; 3]; 4],
    pub gyro_vibration_dir: [[f64; 3]; 4],
}

fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
    )
}

fn error_matrix(rng: &mut ChaCha8Rng, scale_sigma: f64, mis_sigma: f64) -> [[f64; 3]; 3] {
    let s = Vector3::from_fn(|_, _| {
        let x: f64 = StandardNormal.sample(rng);
        1.0 + scale_sigma * x
    });
    let mut m = Matrix3::identity();
    for r in 0..3 {
        for c in 0..3 {
            if r != c {
                let x: f64 = StandardNormal.sample(rng);
                m[(r, c)] = mis_sigma * x;
            }
        }
    }
    let t = m * Matrix3::from_diagonal(&s);
    [
        [t[(0, 0)], t[(0, 1)], t[(0, 2)]],
        [t[(1, 0)], t[(1, 1)], t[(1, 2)]],
        [t[(2, 0)], t[(2, 1)], t[(2, 2)]],
    ]
}

impl ImuErrors {
    /// Draws the fixed errors of one sequence.
    pub fn draw(config: &ImuConfig, rng: &mut ChaCha8Rng) -> Self {
        let ba = normal3(rng) * config.accel_turn_on_bias_sigma_m_s2;
        let bg = normal3(rng) * config.gyro_turn_on_bias_sigma_rad_s;
        let accel_matrix = error_matrix(
            rng,
            config.accel_scale_sigma,
            config.accel_misalignment_sigma,
        );
        let gyro_matrix =
            error_matrix(rng, config.gyro_scale_sigma, config.gyro_misalignment_sigma);
        let mut out = ImuErrors {
            accel_turn_on_bias_m_s2: ba.into(),
            gyro_turn_on_bias_rad_s: bg.into(),
            accel_matrix,
            gyro_matrix,
            rotor_frequency_factor: [1.0; 4],
            rotor_phase0_rad: [0.0; 4],
            accel_vibration_dir: [[0.0; 3]; 4],
            gyro_vibration_dir: [[0.0; 3]; 4],
        };
        for r in 0..4 {
            let d: f64 = StandardNormal.sample(rng);
            out.rotor_frequency_factor[r] = 1.0 + config.vibration.rotor_spread_frac * d;
            out.rotor_phase0_rad[r] = rng.random_range(0.0..TAU);
            out.accel_vibration_dir[r] = UnitSphere.sample(rng);
            out.gyro_vibration_dir[r] = UnitSphere.sample(rng);
        }
        out
    }
}

fn mat(m: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::new(
        m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
    )
}

fn quantize(x: f64, lsb: f64, range: f64) -> f64 {
    let c = x.clamp(-range, range);
    if lsb > 0.0 {
        (c / lsb).round() * lsb
    } else {
        c
    }
}

/// Biases at each IMU sample (for `groundtruth_state.txt`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BiasSample {
    pub accel_m_s2: Vector3<f64>,
    pub gyro_rad_s: Vector3<f64>,
}

/// Generates the IMU stream at `t0 + k / rate`, k = 0..=round(duration · rate), so the last
/// sample falls on the trajectory's end time.
pub fn generate_imu(
    traj: &dyn Trajectory,
    config: &ImuConfig,
    errors: &ImuErrors,
    rng: &mut ChaCha8Rng,
) -> (Vec<ImuSample>, Vec<BiasSample>) {
    let t0 = traj.start_s();
    let n = ((traj.end_s() - t0) * config.rate_hz).round() as usize;
    let dt = 1.0 / config.rate_hz;
    let (sd_a, sd_g) = (
        config.accel_noise_density_m_s2_sqrt_hz * config.rate_hz.sqrt(),
        config.gyro_noise_density_rad_s_sqrt_hz * config.rate_hz.sqrt(),
    );
    let (rw_a, rw_g) = (
        config.accel_random_walk_m_s3_sqrt_hz * dt.sqrt(),
        config.gyro_random_walk_rad_s2_sqrt_hz * dt.sqrt(),
    );
    let (ma, mg) = (mat(&errors.accel_matrix), mat(&errors.gyro_matrix));
    let mut ba = Vector3::from(errors.accel_turn_on_bias_m_s2);
    let mut bg = Vector3::from(errors.gyro_turn_on_bias_rad_s);
    let vib = &config.vibration;
    let mut phase = errors.rotor_phase0_rad;
    let adir: Vec<Vector3<f64>> = errors
        .accel_vibration_dir
        .iter()
        .map(|d| Vector3::from(*d))
        .collect();
    let gdir: Vec<Vector3<f64>> = errors
        .gyro_vibration_dir
        .iter()
        .map(|d| Vector3::from(*d))
        .collect();
    let vibrating = vib.accel_amplitude_hover_m_s2 > 0.0
        || vib.gyro_amplitude_hover_rad_s > 0.0
        || vib.accel_broadband_hover_m_s2 > 0.0
        || vib.gyro_broadband_hover_rad_s > 0.0;
    let noisy = sd_a > 0.0 || sd_g > 0.0;
    let walking = rw_a > 0.0 || rw_g > 0.0;

    let mut imu = Vec::with_capacity(n + 1);
    let mut biases = Vec::with_capacity(n + 1);
    for k in 0..=n {
        let t = t0 + k as f64 * dt;
        let s = traj.state(t);
        let f = s.specific_force_body_m_s2();
        let mut acc = ma * f + ba;
        let mut gyro = mg * s.angular_velocity_rad_s + bg;
        if vibrating {
            // Mass-normalised collective thrust over hover thrust: the body-z specific force
            // (with linear rotor drag, f = c e_z − D v_body and the simulator's d_z = 0, so
            // f_z = c; the horizontal drag force does not set the rotor speed).
            let thrust = f.z.max(0.0) / GRAVITY_M_S2;
            let f_rotor = vib.hover_rotor_hz * thrust.max(0.0).sqrt();
            for r in 0..4 {
                let sn = phase[r].sin();
                acc += adir[r] * (vib.accel_amplitude_hover_m_s2 * thrust * sn);
                gyro += gdir[r] * (vib.gyro_amplitude_hover_rad_s * thrust * sn);
                phase[r] = (phase[r] + TAU * f_rotor * errors.rotor_frequency_factor[r] * dt) % TAU;
            }
            acc += normal3(rng) * (vib.accel_broadband_hover_m_s2 * thrust);
            gyro += normal3(rng) * (vib.gyro_broadband_hover_rad_s * thrust);
        }
        if noisy {
            acc += normal3(rng) * sd_a;
            gyro += normal3(rng) * sd_g;
        }
        let acc = acc.map(|x| quantize(x, config.accel_lsb_m_s2, config.accel_range_m_s2));
        let gyro = gyro.map(|x| quantize(x, config.gyro_lsb_rad_s, config.gyro_range_rad_s));
        imu.push(ImuSample {
            t_s: t,
            gyro_rad_s: gyro,
            acc_m_s2: acc,
        });
        biases.push(BiasSample {
            accel_m_s2: ba,
            gyro_rad_s: bg,
        });
        if walking {
            ba += normal3(rng) * rw_a;
            bg += normal3(rng) * rw_g;
        }
    }
    (imu, biases)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::trajectory::KinematicState;
    use nalgebra::UnitQuaternion;
    use rand::SeedableRng;

    /// At rest, level: specific force +g on z.
    struct Rest;
    impl Trajectory for Rest {
        fn start_s(&self) -> f64 {
            0.0
        }
        fn end_s(&self) -> f64 {
            200.0
        }
        fn state(&self, t_s: f64) -> KinematicState {
            KinematicState {
                t_s,
                position_m: Vector3::zeros(),
                velocity_m_s: Vector3::zeros(),
                acceleration_m_s2: Vector3::zeros(),
                orientation: UnitQuaternion::identity(),
                angular_velocity_rad_s: Vector3::zeros(),
            }
        }
    }

    #[test]
    fn white_noise_and_random_walk_have_the_configured_densities() {
        let mut cfg = ImuConfig::ideal();
        cfg.accel_noise_density_m_s2_sqrt_hz = 0.01;
        cfg.gyro_noise_density_rad_s_sqrt_hz = 0.002;
        cfg.accel_random_walk_m_s3_sqrt_hz = 0.01;
        cfg.gyro_random_walk_rad_s2_sqrt_hz = 0.001;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let errors = ImuErrors::draw(&cfg, &mut rng);
        let (imu, bias) = generate_imu(&Rest, &cfg, &errors, &mut rng);
        assert_eq!(imu.len(), 200_001);
        assert_eq!(imu.last().unwrap().t_s, 200.0);
        // White part: measurement minus bias minus truth.
        let (mut sa, mut sg) = (0.0, 0.0);
        for (m, b) in imu.iter().zip(&bias) {
            sa += (m.acc_m_s2 - b.accel_m_s2 - Vector3::z() * GRAVITY_M_S2).norm_squared();
            sg += (m.gyro_rad_s - b.gyro_rad_s).norm_squared();
        }
        let n = 3.0 * imu.len() as f64;
        let (sda, sdg) = ((sa / n).sqrt(), (sg / n).sqrt());
        assert!((sda / (0.01 * 1000f64.sqrt()) - 1.0).abs() < 0.01, "{sda}");
        assert!((sdg / (0.002 * 1000f64.sqrt()) - 1.0).abs() < 0.01, "{sdg}");
        // Random walk: increments over 1 s have std σ_rw·√1 s.
        let mut inc = 0.0;
        let mut cnt = 0.0;
        for k in (1000..bias.len()).step_by(1000) {
            inc += (bias[k].gyro_rad_s - bias[k - 1000].gyro_rad_s).norm_squared();
            cnt += 3.0;
        }
        let sd = (inc / cnt).sqrt();
        assert!((sd / 0.001 - 1.0).abs() < 0.1, "{sd}");
    }

    #[test]
    fn ideal_model_reads_the_exact_specific_force_and_default_vibration_follows_rotor_frequency() {
        let cfg = ImuConfig::ideal();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let errors = ImuErrors::draw(&cfg, &mut rng);
        let (imu, _) = generate_imu(&Rest, &cfg, &errors, &mut rng);
        assert!(
            imu.iter()
                .all(|m| m.acc_m_s2 == Vector3::z() * GRAVITY_M_S2
                    && m.gyro_rad_s == Vector3::zeros())
        );

        // Vibration only: the spectrum peaks at the hover rotor frequency.
        let mut cfg = ImuConfig::ideal();
        cfg.vibration = VibrationConfig {
            accel_broadband_hover_m_s2: 0.0,
            gyro_broadband_hover_rad_s: 0.0,
            ..Default::default()
        };
        let errors = ImuErrors::draw(&cfg, &mut rng);
        let (imu, _) = generate_imu(&Rest, &cfg, &errors, &mut rng);
        let x: Vec<f64> = imu[..2000].iter().map(|m| m.acc_m_s2.x).collect();
        let power = |f: f64| {
            let (mut c, mut s) = (0.0, 0.0);
            for (k, v) in x.iter().enumerate() {
                let ph = TAU * f * k as f64 / 1000.0;
                c += v * ph.cos();
                s += v * ph.sin();
            }
            c * c + s * s
        };
        // The four rotors sit within a few % of 180 Hz; take the strongest bin of that band.
        let peak = (0..80)
            .map(|i| power(160.0 + 0.5 * i as f64))
            .fold(0.0, f64::max);
        assert!(peak > 50.0 * power(100.0) && peak > 50.0 * power(300.0));
    }
}
