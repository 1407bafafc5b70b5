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
use crate::types::{GRAVITY_M_S2, ImuNoiseDensities, ImuSample, ImuSensorNoise};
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

/// The span an estimator's error budget is matched over \[s\]: the noise model's white
/// densities give each error term's variance over integrals of this length. VINS's window of
/// eleven keyframes spans 0.3–1 s on the simulated racing flights (18 keyframes per second on
/// indoor_forward_3 at 30-Hz frames), and the network's window is 1 s.
pub const NOISE_MATCHING_SPAN_S: f64 = 1.0;

/// What the sensor noise of a flight depends on besides the sensor ([`flight_stats`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightStats {
    /// `E[(T/T_hover)²]`: the vibration amplitudes scale with the thrust ratio.
    pub thrust_ms: f64,
    /// `Σ_axes Var(∫₀ᵀ x̃ dt)/T` of the fluctuation `x̃ = x − E[x]` of the angular rate
    /// \[rad²/s\] and of the specific force \[m²/s³\] (body axes), `T` =
    /// [`NOISE_MATCHING_SPAN_S`]: the low-frequency power the scale-factor and misalignment
    /// errors see. The mean is left out: a constant error is a bias (a state of the estimator).
    pub angular_rate_density2: f64,
    pub specific_force_density2: f64,
}

/// `Var(∫₀ᵀ x dt)/T = 2∫₀ᵀ (1 − τ/T)·R(τ) dτ` of a zero-mean stationary signal sampled every
/// `dt` (its autocovariance `R` estimated from the samples, trapezoidal rule): the white
/// density² that gives the same variance of integrals over `T`.
pub fn span_density2(x: &[f64], dt: f64, span_s: f64) -> f64 {
    let n = x.len();
    let lags = ((span_s / dt).round() as usize).min(n.saturating_sub(1));
    if n < 2 || lags == 0 {
        return 0.0;
    }
    let r = |k: usize| {
        x[..n - k]
            .iter()
            .zip(&x[k..])
            .map(|(a, b)| a * b)
            .sum::<f64>()
            / (n - k) as f64
    };
    let w = |k: usize| 1.0 - k as f64 * dt / span_s;
    let mut sum = 0.5 * r(0);
    for k in 1..lags {
        sum += w(k) * r(k);
    }
    sum += 0.5 * w(lags) * r(lags);
    2.0 * sum * dt
}

/// [`FlightStats`] of a trajectory on a 100-Hz grid: the collective thrust ratio is the body-z
/// specific force over g, as [`generate_imu`] sets the vibration amplitude.
pub fn flight_stats(traj: &dyn Trajectory) -> FlightStats {
    let (t0, t1) = (traj.start_s(), traj.end_s());
    let dt = 0.01;
    let n = ((t1 - t0) / dt).floor() as usize + 1;
    let (mut c2, mut w, mut f) = (0.0, Vec::with_capacity(n), Vec::with_capacity(n));
    for k in 0..n {
        let s = traj.state(t0 + k as f64 * dt);
        let sf = s.specific_force_body_m_s2();
        let c = sf.z.max(0.0) / GRAVITY_M_S2;
        c2 += c * c;
        w.push(s.angular_velocity_rad_s);
        f.push(sf);
    }
    let fluctuation_density2 = |v: &[Vector3<f64>]| {
        let mean = v.iter().sum::<Vector3<f64>>() / v.len().max(1) as f64;
        (0..3)
            .map(|a| {
                let x: Vec<f64> = v.iter().map(|s| s[a] - mean[a]).collect();
                span_density2(&x, dt, NOISE_MATCHING_SPAN_S)
            })
            .sum::<f64>()
    };
    FlightStats {
        thrust_ms: c2 / n.max(1) as f64,
        angular_rate_density2: fluctuation_density2(&w),
        specific_force_density2: fluctuation_density2(&f),
    }
}

/// The terms of one channel's equivalent white density², per axis \[unit²/Hz\].
struct ChannelTerms {
    white: f64,
    broadband: f64,
    rotors: f64,
    quantisation: f64,
    scale_misalignment: f64,
}

impl ChannelTerms {
    fn total(&self) -> f64 {
        self.white + self.broadband + self.rotors + self.quantisation + self.scale_misalignment
    }
}

/// One channel's parameters for [`channel_terms`].
struct Channel {
    density: f64,
    broadband_hover: f64,
    amplitude_hover: f64,
    lsb: f64,
    scale_sigma: f64,
    misalignment_sigma: f64,
    /// [`FlightStats`]' low-frequency density² of the measured signal, summed over the axes.
    signal_density2: f64,
}

/// The equivalent white density² of each error term of one channel: the density whose
/// integral over the matching span `span` ([`NOISE_MATCHING_SPAN_S`]) has the term's variance.
/// * white noise `σ_c²`, and the broadband vibration `(b·c)²` per sample, white at the sample
///   rate: `(b·c)²/rate`;
/// * four rotor lines of amplitude `A·c` at `f ≥ f_hover` along random directions (per axis
///   `V = ⅔A²c²` in all): their integral over `T` is a bounded oscillation of variance
///   `2V/(2πf)²·(1 − cos 2πf·T)`, which averages to `2V/(2πf)²` over the rotor speeds of a
///   flight, i.e. `2V/((2πf)²·T)`;
/// * quantisation `LSB²/12` per sample: `LSB²/(12·rate)`;
/// * the scale-factor and misalignment tolerances (`σ_s`, `σ_m`): per axis an error
///   `s_i·x_i + Σ_j m_ij·x_j` of the signal's fluctuation, whose density² over `T` is on
///   average `(σ_s² + 2σ_m²)/3 · Σ_axes Var(∫₀ᵀ x̃)/T` ([`FlightStats`]): unlike white noise
///   it does not average out between consecutive preintegration intervals.
fn channel_terms(
    ch: &Channel,
    rate_hz: f64,
    f_rotor_hz: f64,
    thrust_ms: f64,
    span: f64,
) -> ChannelTerms {
    let v_rot = 4.0 * ch.amplitude_hover * ch.amplitude_hover / 2.0 / 3.0 * thrust_ms;
    let w = std::f64::consts::TAU * f_rotor_hz;
    ChannelTerms {
        white: ch.density * ch.density,
        broadband: ch.broadband_hover * ch.broadband_hover * thrust_ms / rate_hz,
        rotors: if f_rotor_hz > 0.0 {
            2.0 * v_rot / (w * w * span)
        } else {
            0.0
        },
        quantisation: ch.lsb * ch.lsb / (12.0 * rate_hz),
        scale_misalignment: (ch.scale_sigma.powi(2) + 2.0 * ch.misalignment_sigma.powi(2)) / 3.0
            * ch.signal_density2,
    }
}

/// The sensor's noise as an estimator should be told it ([`ImuSensorNoise`]) for a flight
/// ([`FlightStats`]); `None` for a sensor without white noise (the `--ideal` model: an
/// estimator then keeps the nominal figures).
///
/// White densities: every error term that is not a bias, each as the white density that gives
/// its variance over integrals of [`NOISE_MATCHING_SPAN_S`] (`channel_terms`). Random walks:
/// the model's own. Not included: turn-on biases (estimated as states) and clipping. The
/// scale-factor and misalignment tolerances enter from the datasheet σ, not from the
/// sequence's drawn errors.
pub fn sensor_noise(config: &ImuConfig, flight: &FlightStats) -> Option<ImuSensorNoise> {
    let positive = |x: f64| x > 0.0 && x.is_finite();
    if !(positive(config.accel_noise_density_m_s2_sqrt_hz)
        && positive(config.gyro_noise_density_rad_s_sqrt_hz))
    {
        return None;
    }
    let (rate, span) = (config.rate_hz, NOISE_MATCHING_SPAN_S);
    let vib = &config.vibration;
    let f_rotor = vib.hover_rotor_hz;
    let acc = channel_terms(
        &Channel {
            density: config.accel_noise_density_m_s2_sqrt_hz,
            broadband_hover: vib.accel_broadband_hover_m_s2,
            amplitude_hover: vib.accel_amplitude_hover_m_s2,
            lsb: config.accel_lsb_m_s2,
            scale_sigma: config.accel_scale_sigma,
            misalignment_sigma: config.accel_misalignment_sigma,
            signal_density2: flight.specific_force_density2,
        },
        rate,
        f_rotor,
        flight.thrust_ms,
        span,
    );
    let gyr = channel_terms(
        &Channel {
            density: config.gyro_noise_density_rad_s_sqrt_hz,
            broadband_hover: vib.gyro_broadband_hover_rad_s,
            amplitude_hover: vib.gyro_amplitude_hover_rad_s,
            lsb: config.gyro_lsb_rad_s,
            scale_sigma: config.gyro_scale_sigma,
            misalignment_sigma: config.gyro_misalignment_sigma,
            signal_density2: flight.angular_rate_density2,
        },
        rate,
        f_rotor,
        flight.thrust_ms,
        span,
    );
    let densities = ImuNoiseDensities {
        accelerometer_noise_density: acc.total().sqrt(),
        accelerometer_random_walk: config.accel_random_walk_m_s3_sqrt_hz,
        gyroscope_noise_density: gyr.total().sqrt(),
        gyroscope_random_walk: config.gyro_random_walk_rad_s2_sqrt_hz,
        rate_hz: rate,
    };
    let explain = |t: &ChannelTerms, unit: &str| {
        format!(
            "√(sum of equivalent white densities² per axis, each giving its term's variance over {span} s integrals) = {:.4e} {unit}/√Hz; white {:.3e} + broadband vibration {:.3e} + rotor lines {:.3e} (at ≥ {f_rotor} Hz, bounded when integrated) + quantisation {:.3e} + scale-factor and misalignment tolerances {:.3e} ({unit})²/Hz, at this flight's E[(T/T_hover)²] = {:.3} and low-frequency signal densities² ω {:.3e} rad²/s, f {:.3e} m²/s³",
            t.total().sqrt(),
            t.white,
            t.broadband,
            t.rotors,
            t.quantisation,
            t.scale_misalignment,
            flight.thrust_ms,
            flight.angular_rate_density2,
            flight.specific_force_density2,
        )
    };
    let derivation = BTreeMap::from([
        (
            "accelerometer_noise_density".to_string(),
            explain(&acc, "m/s²"),
        ),
        (
            "gyroscope_noise_density".to_string(),
            explain(&gyr, "rad/s"),
        ),
        (
            "accelerometer_random_walk".to_string(),
            "the simulated bias random walk (imu.accel_random_walk_m_s3_sqrt_hz)".to_string(),
        ),
        (
            "gyroscope_random_walk".to_string(),
            "the simulated bias random walk (imu.gyro_random_walk_rad_s2_sqrt_hz)".to_string(),
        ),
        (
            "not included".to_string(),
            "turn-on biases (estimated as states) and clipping".to_string(),
        ),
    ]);
    Some(ImuSensorNoise {
        densities,
        derivation,
    })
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

    /// The derived sensor noise is what the generator produces: at rest and level (thrust
    /// ratio 1, no rotation, so the scale and misalignment terms vanish), with the errors and
    /// biases known, the variance of the integral of `a − M·f − b` over disjoint 1-s spans
    /// (averaged over the three axes) is `σ_eq²·T` within 10 % (200 spans), for both channels.
    #[test]
    fn sensor_noise_matches_the_generated_scatter_at_hover() {
        let cfg = ImuConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let errors = ImuErrors::draw(&cfg, &mut rng);
        let (imu, biases) = generate_imu(&Rest, &cfg, &errors, &mut rng);
        let flight = flight_stats(&Rest);
        assert!((flight.thrust_ms - 1.0).abs() < 1e-12);
        assert!(flight.angular_rate_density2 == 0.0 && flight.specific_force_density2 < 1e-20);
        let model = sensor_noise(&cfg, &flight).unwrap().densities;
        let span = NOISE_MATCHING_SPAN_S;
        let f = Vector3::new(0.0, 0.0, GRAVITY_M_S2);
        let ma = mat(&errors.accel_matrix);
        let per = (span * cfg.rate_hz).round() as usize;
        let (mut va, mut vg, mut n) = (0.0, 0.0, 0.0);
        for (chunk, b) in imu.chunks_exact(per).zip(biases.chunks_exact(per)) {
            let mut ia = Vector3::zeros();
            let mut ig = Vector3::zeros();
            for (s, b) in chunk.iter().zip(b) {
                ia += (s.acc_m_s2 - ma * f - b.accel_m_s2) / cfg.rate_hz;
                ig += (s.gyro_rad_s - b.gyro_rad_s) / cfg.rate_hz;
            }
            va += ia.norm_squared() / 3.0;
            vg += ig.norm_squared() / 3.0;
            n += 1.0;
        }
        let want_a = model.accelerometer_noise_density.powi(2) * span;
        let want_g = model.gyroscope_noise_density.powi(2) * span;
        assert!(
            (va / n / want_a - 1.0).abs() < 0.1,
            "accel {} vs {want_a}",
            va / n
        );
        assert!(
            (vg / n / want_g - 1.0).abs() < 0.1,
            "gyro {} vs {want_g}",
            vg / n
        );
        // Far below the Kalibr figures an estimator on the real data is configured with.
        assert!(model.accelerometer_noise_density < cfg.nominal.accelerometer_noise_density);
        assert!(model.gyroscope_noise_density < cfg.nominal.gyroscope_noise_density / 10.0);
        assert_eq!(
            model.accelerometer_random_walk,
            cfg.accel_random_walk_m_s3_sqrt_hz
        );
        assert!(sensor_noise(&ImuConfig::ideal(), &flight).is_none());
    }

    /// `span_density2` against the analytic variance of integrals of a sinusoid,
    /// `Var(∫₀ᵀ A·sin(ωt + φ))/T = A²(1 − cos ωT)/(ω²T)`, and of white noise (`σ²·dt`).
    #[test]
    fn span_density_matches_analytic_signals() {
        let (a, w, dt, span) = (1.3, 2.0, 0.001, 1.0);
        let x: Vec<f64> = (0..400_000)
            .map(|k| a * (w * k as f64 * dt).sin())
            .collect();
        let want = a * a * (1.0 - (w * span).cos()) / (w * w * span);
        let got = span_density2(&x, dt, span);
        assert!((got / want - 1.0).abs() < 0.01, "{got} vs {want}");
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let white: Vec<f64> = (0..200_000)
            .map(|_| StandardNormal.sample(&mut rng))
            .collect();
        let got = span_density2(&white, 0.01, span);
        assert!((got / 0.01 - 1.0).abs() < 0.1, "{got}");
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
