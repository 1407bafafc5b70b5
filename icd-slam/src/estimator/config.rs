//! Settings of the sliding window and its learned factors.
//!
//! Owns [`EstimatorConfig`] (VINS-Fusion's defaults: `config/euroc/euroc_stereo_imu_config.yaml`
//! and `estimator/parameters.cpp`), [`NnFactorConfig`] with its two presets, and the bounds and
//! constants the window flow checks against. It must not hold state or run anything.

use crate::factors::nn_velocity::VarianceScaling;
use crate::preintegration::ImuNoise;
use crate::solver::SolverOptions;

/// Which residual an NN displacement measurement becomes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NnFactorKind {
    /// The paper's velocity factor `v_i − R_W→SLAM·d/Δt` (`factors::nn_velocity`): biased under
    /// acceleration (it reads the mean velocity of the last second as `v_i`).
    PaperVelocity,
    /// The displacement factor `v_i·T + ½G·T² + R_i·u(b) − d` (`factors::displacement`): models
    /// `p(t_i) − p(t_i − T)` through the window's IMU; world or body frame.
    Displacement,
}

/// ICD-Net factor settings.
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct NnFactorConfig {
    pub factor: NnFactorKind,
    /// Velocity information of the paper's factor (ignored by the displacement factor, which
    /// weights the displacement itself).
    pub scaling: VarianceScaling,
    /// Multiplies the reported variance (1 = the paper).
    pub variance_scale: f64,
    /// `diag(Ω_accel)` of the smoothness factor [s⁴/m²]; `None` disables it. The paper gives no
    /// value; the default 0.01 is σ_accel = 10 m/s² per axis, i.e. about 1 g, a loose bound for
    /// racing-drone accelerations between consecutive keyframes.
    pub omega_accel: Option<[f64; 3]>,
    /// Innovation gate on each NN measurement (opt-in; `None` = the paper, every measurement
    /// enters the window). The measurement is dropped when the squared Mahalanobis distance
    /// `Σ_k ((v̂_k − v_meas,k)·sqrt_info_k)²` between the IMU-predicted velocity of its frame and
    /// the measured velocity, under the measurement's own (scaled) covariance, exceeds this
    /// value. The state's own covariance is left out (not available without inverting the
    /// window), so the gate is conservative: it rejects at least as often as the exact
    /// `rᵀ(P + R)⁻¹r` test. A principled value is the χ²(3) quantile, 7.81 at 95 %
    /// ([`CHI2_3DOF_95`]).
    pub gate_chi2: Option<f64>,
    /// Displacement factor: add the IMU-noise covariance of the window's backward term to the
    /// network's (`window_preintegration`); `false` weights by the network's σ² alone.
    pub window_imu_covariance: bool,
    /// Displacement factor: anchor each measurement at the first window state at or after its
    /// window's start, so it shares IMU samples with the window's IMU factors only over the
    /// stretch before that state (`factors::displacement`); `false` = the single-slot form
    /// over the whole second (double-counts the IMU; for comparison).
    #[serde(default)]
    pub anchored: bool,
    /// Displacement factor: a measurement whose frame MARGIN_SECOND_NEW drops is re-attached
    /// to the next frame (through the IMU between them) instead of being lost with it (VINS
    /// discards a non-keyframe's measurements; the paper's factor keeps doing so).
    #[serde(default)]
    pub reattach_dropped: bool,
    /// Displacement factor: Huber threshold on the norm of the whitened residual (`None` =
    /// plain least squares, the paper). Default [`NN_HUBER`].
    #[serde(default)]
    pub huber: Option<f64>,
    /// Displacement factor: multiplies the network's variance for the correlation of its
    /// overlapping windows (1 = each measurement independent, the paper). Default
    /// [`NN_CORRELATION_INFLATION`].
    #[serde(default = "one")]
    pub correlation_inflation: f64,
}

fn one() -> f64 {
    1.0
}

/// Huber threshold of the displacement factor: `√χ²(3, 95 %)` ≈ 2.80, so a measurement
/// consistent with its covariance is weighted as least squares and only the worst 5 % of
/// consistent ones (and every gross error) get a bounded pull.
pub const NN_HUBER: f64 = 2.795_483_482_915_107;

/// Fewest optimised landmarks for which `EstimatorConfig::mass_rejection_fraction` applies
/// (a window with few landmarks can lose half of them to ordinary outliers).
pub const MASS_REJECTION_MIN_LANDMARKS: usize = 20;

/// Accelerometer-bias norm above which a solve counts as diverged (VINS `failureDetection`).
pub const ACC_BIAS_BOUND_M_S2: f64 = 2.5;
/// Gyroscope-bias norm above which a solve counts as diverged (VINS `failureDetection`).
pub const GYR_BIAS_BOUND_RAD_S: f64 = 1.0;

/// 95 % quantile of the χ² distribution with 3 degrees of freedom (a velocity residual).
pub const CHI2_3DOF_95: f64 = 7.814_727_903_251_178;

/// Variance inflation of the displacement factor's network measurements at the runner's
/// 10 Hz: `F = 1 + 2·Σ_{k=1}^{9} (1 − k/10)·ρ(k·0.1 s)`, the factor by which ten consecutive
/// measurements treated as independent overstate their information. Measured by
/// `experiments nn-correlation` on the validation windows of the builtin body network
/// (reports/builtin/tables/nn_correlation.md): F = 6.29 pooled over the axes (6.16–6.40 per
/// axis; the paper network 7.03); pure window overlap with independent per-0.1-s errors would
/// give 6.7. Errors of windows 1 s apart are nearly independent (ρ = 0.05), so a 1-Hz spacing
/// is the alternative (`RunConfig::nn_rate_hz`, the ablation).
pub const NN_CORRELATION_INFLATION: f64 = 6.29;

/// `diag(Ω_accel)` of the smoothness factor with the displacement factor; see
/// [`NnFactorConfig::displacement`].
pub const DISPLACEMENT_OMEGA_ACCEL: Option<[f64; 3]> = None;

impl NnFactorConfig {
    /// The paper's factors: velocity factor with `diag(1/σ²)` and the smoothness factor at
    /// `Ω_accel = 0.01` s⁴/m² (σ_accel 10 m/s²; the paper gives no value).
    pub fn paper() -> Self {
        Self {
            factor: NnFactorKind::PaperVelocity,
            scaling: VarianceScaling::Paper,
            variance_scale: 1.0,
            omega_accel: Some([0.01; 3]),
            gate_chi2: None,
            window_imu_covariance: false,
            anchored: false,
            reattach_dropped: false,
            huber: None,
            correlation_inflation: 1.0,
        }
    }

    /// The project's default: the unbiased displacement factor with the window's IMU
    /// covariance, and the smoothness factor at [`DISPLACEMENT_OMEGA_ACCEL`] (chosen by
    /// measurement, icd-slam README "Displacement factor").
    pub fn displacement() -> Self {
        Self {
            factor: NnFactorKind::Displacement,
            omega_accel: DISPLACEMENT_OMEGA_ACCEL,
            window_imu_covariance: true,
            anchored: true,
            reattach_dropped: true,
            huber: Some(NN_HUBER),
            correlation_inflation: NN_CORRELATION_INFLATION,
            ..Self::paper()
        }
    }
}

impl Default for NnFactorConfig {
    /// [`NnFactorConfig::displacement`].
    fn default() -> Self {
        Self::displacement()
    }
}

/// See `EstimatorConfig::rough_state_sigma`.
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct RoughStateSigma {
    pub tilt_rad: f64,
    pub velocity_m_s: f64,
}

/// Estimator settings; defaults are VINS-Fusion's (its EuRoC configuration and
/// `estimator/parameters.cpp`; pixel thresholds at its 460-px focal length).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct EstimatorConfig {
    /// `WINDOW_SIZE` (the window holds one more frame).
    pub window_size: usize,
    /// Keyframe parallax threshold on the normalised plane (`10 / 460`).
    pub min_parallax: f64,
    /// Projection σ on the normalised plane (`1.5 / 460`).
    pub projection_sigma: f64,
    /// Huber threshold on the whitened projection residual.
    pub huber: f64,
    /// Mean reprojection error above which a feature is removed (`3 / 460`).
    pub outlier_threshold: f64,
    /// Observations a feature needs to enter the optimisation (`used_num ≥ 4`).
    pub min_observations: usize,
    /// Depth given to features whose triangulation fails \[m\] (`INIT_DEPTH`).
    pub init_depth: f64,
    pub solver: SolverOptions,
    pub noise: ImuNoise,
    /// σ of the initial prior on the first frame: `[p, θ, v, ba, bg]` per 3-block. The θ block
    /// applies to yaw (world z, a gauge direction); roll and pitch use `initial_tilt_sigma`.
    pub initial_prior_sigma: [f64; 5],
    /// σ of the initial roll/pitch (world x/y rotation) \[rad\].
    pub initial_tilt_sigma: f64,
    /// σ of roll/pitch \[rad\] and velocity \[m/s\] of a state that is only roughly known: the
    /// visual-inertial initializer's (its errors reach 0.05 rad and 0.4 m/s on the default
    /// simulation, `initialization` module doc; the runner widens the initial prior to these)
    /// and the one a failed window leaves (the reset prior, module docs).
    pub rough_state_sigma: RoughStateSigma,
    /// A solve after which more than this fraction of the optimised landmarks (at least
    /// [`MASS_REJECTION_MIN_LANDMARKS`]) fail outlier rejection is a failure: the camera
    /// contradicts the solved state, so the solve is undone and the window reset with its
    /// tracks kept. Not in VINS; default 0.5; `f64::INFINITY` turns it off.
    pub mass_rejection_fraction: f64,
    /// The same check summed over a span \[s\]: a failure when the outliers removed over the
    /// last `mass_rejection_span_s` exceed `mass_rejection_fraction` of the landmarks the
    /// window held at the span's start (at least [`MASS_REJECTION_MIN_LANDMARKS`]) and the
    /// window kept fewer than the rest of them (removed, not replaced), while the window holds
    /// NN factors (only they can pull it away from its camera). A state
    /// pulled away from the camera gradually (a burst of biased NN measurements) loses its
    /// landmarks a few per frame, never half in one solve: measured on the simulated
    /// indoor_forward_3 with a 6-m/s burst, 10–20 outliers per frame against 2–4 normally,
    /// the window shrinking from 150 to 15 landmarks in 0.9 s (icd-slam README, "Failure
    /// recovery"). 0 turns the span check off. Default 0.3 s (ten frames at 30 Hz).
    #[serde(default)]
    pub mass_rejection_span_s: f64,
    /// NN velocity / smoothness factors (`None` = baseline).
    pub nn: Option<NnFactorConfig>,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            window_size: 10,
            min_parallax: 10.0 / 460.0,
            projection_sigma: 1.5 / 460.0,
            huber: 1.0,
            outlier_threshold: 3.0 / 460.0,
            min_observations: 4,
            init_depth: 5.0,
            solver: SolverOptions::default(),
            noise: ImuNoise {
                acc_n: 0.1,
                gyr_n: 0.01,
                acc_w: 0.001,
                gyr_w: 1e-4,
            },
            initial_prior_sigma: [1e-3, 1e-3, 0.1, 0.2, 0.02],
            initial_tilt_sigma: 1e-3,
            rough_state_sigma: RoughStateSigma {
                tilt_rad: 0.2,
                velocity_m_s: 2.0,
            },
            mass_rejection_fraction: 0.5,
            mass_rejection_span_s: 0.3,
            nn: None,
        }
    }
}

impl EstimatorConfig {
    /// The prior σ (`[p, θ_yaw, v, ba, bg]`, roll/pitch) for a roughly known state: the
    /// initial prior's, widened on roll/pitch and velocity to `rough_state_sigma`.
    pub fn rough_prior_sigma(&self) -> ([f64; 5], f64) {
        let rough = self.rough_state_sigma;
        let mut sigma = self.initial_prior_sigma;
        sigma[2] = sigma[2].max(rough.velocity_m_s);
        (sigma, self.initial_tilt_sigma.max(rough.tilt_rad))
    }
}
