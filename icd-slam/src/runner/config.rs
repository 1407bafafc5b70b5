//! Settings of one run and what follows from them alone.
//!
//! Owns [`Mode`], [`RunConfig`] with its defaults, [`NnAnchoring`], [`FocalChoice`], the
//! initializer's constants, [`deterministic`], the estimator settings a run derives from its
//! configuration and the sequence's calibration ([`estimator_config`]), and the parser of a
//! blackout interval ([`parse_blackout`]). It must not run anything or read files.

use crate::estimator::{EstimatorConfig, NnFactorConfig, NnFactorKind};
use crate::initialization::InitOptions;
use crate::measurement::alignment::WorldAlignment;
use crate::preintegration::ImuNoise;
use icd_data::{CameraCalibration, Sequence};

/// Which residuals the estimator uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// VINS-style visual-inertial baseline (no network).
    Baseline,
    /// With ICD-Net velocity and smoothness factors from the network.
    Icd,
    /// With the same factors fed by ground-truth velocity plus Gaussian noise.
    Oracle,
}

/// Settings of one run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunConfig {
    pub mode: Mode,
    /// Blackout `[start, end)` in seconds after the first IMU sample.
    pub blackout: Option<(f64, f64)>,
    /// Start from the ground-truth pose and velocity at the first frame (biases zero).
    pub init_from_groundtruth: bool,
    pub estimator: EstimatorConfig,
    /// Rate of NN measurements \[Hz\] (the paper runs the network at 10 Hz).
    pub nn_rate_hz: f64,
    /// Frames after initialization whose rotation pairs feed the Procrustes alignment.
    pub procrustes_frames: usize,
    /// Length of the frame buffer of the closed-form initializer \[s\].
    pub init_window_s: f64,
    /// Gyroscope-bias estimation, outlier rejection and acceptance gates of the initializer.
    /// `outlier_angle_rad: None` here means: `outlier_threshold_px` at the camera's fx.
    pub init: InitOptions,
    /// Outlier threshold of the initializer \[px\] (turned into an angle with the camera's fx).
    pub init_outlier_px: f64,
    /// Refine the closed form by the visual-inertial bundle adjustment over its buffer.
    pub init_refine: bool,
    /// Where the estimator's IMU noise comes from. Default: the sensor model.
    pub imu_noise: ImuNoiseChoice,
    /// Multiplies the IMU noise taken from the calibration (1 = as given).
    pub imu_noise_scale: f64,
    /// VINS's pixel thresholds (σ 1.5 px, outlier 3 px, parallax 10 px) measured at this
    /// camera's focal length instead of VINS's hard-coded 460 px (`None` = VINS as coded).
    /// Default: the camera's fx. Measured on simulated indoor_forward_3 (Davis, fx = 173 px,
    /// 0.5 px noise, GT init): as coded, the 1.1-px outlier threshold rejects most tracks
    /// (61 landmarks optimised on average, mean APE 0.364 m); at fx, 146 landmarks, 0.189 m.
    pub focal_for_thresholds: Option<FocalChoice>,
    /// NN / oracle factors are queried only for frames in the first `fraction` of the IMU span
    /// `[t_start, t_start + fraction·(t_end − t_start)]`; after it the estimator runs as the
    /// baseline. The paper activates the network factors over the first two thirds of each test
    /// sequence (its test chunks): `icd-slam --mode icd` defaults to 0.6667. In `(0, 1]`;
    /// default 1 (the whole sequence).
    pub nn_active_fraction: f64,
    /// The paper's NN position track (icd / oracle modes). Default: `Record`.
    pub nn_anchoring: NnAnchoring,
    /// Where a re-initialization after a failure starts. Default: `RecentFrames`.
    pub reinit_from: ReinitFrom,
    /// The rotation fitted for world-frame measurements when not [`RunConfig::world_alignment`]'s
    /// default (an ablation). Default: `None`.
    pub world_alignment_override: Option<WorldAlignment>,
    /// An IMU log step longer than this is a fault, not an interval to integrate \[s\]
    /// (default 0.5 s). Shorter gaps are integrated across with the unknown motion's spread
    /// added to the covariance (`preintegration::GAP_ACC_SIGMA_M_S2`); over 0.5 s that
    /// spread reaches 2.5 rad of rotation, past what a linearised preintegration can carry.
    /// Frames inside a longer gap are skipped (no IMU covers them, as OpenVINS refuses to
    /// propagate over missing readings) and the window re-initializes from the frames after it.
    pub max_imu_gap_s: f64,
    /// A newest estimate farther than this from the first one is a divergence \[m\] (default
    /// 1 km: no flight of these datasets leaves a 100-m box): it is not written, and the
    /// window re-initializes.
    pub divergence_bound_m: f64,
}

/// Which of a sequence's IMU noise figures the estimator uses (`icd-slam --imu-noise`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ImuNoiseChoice {
    /// The simulator's model of its own sensor (`calibration.json` → `imu_sensor_model`) when
    /// the sequence has one, else the calibration's figures: on a simulation the estimator is
    /// told the noise it gets; a real dataset keeps its own calibration.
    SensorModel,
    /// The calibration's figures (`calibration.json` → `imu`): on the simulation, the Kalibr
    /// values shipped with UZH-FPV, 4–7× the simulated accelerometer's and gyroscope's white
    /// densities of the sensor model, as a user of the real data would configure them (what
    /// the estimator used before it knew the sensor model).
    Calibration,
}

/// Where the runner's re-initialization after a failure starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReinitFrom {
    /// VINS's `clearState`: the initializer collects frames from the failed one on, and the
    /// restarted window takes its position and yaw from the failed estimate.
    NewFrames,
    /// The initializer starts on the last `init_window_s` of frames up to the failed one (sound
    /// camera data: what failed is the window's state), and the restarted window takes its
    /// position and yaw from what was published at the first of those frames, carried over
    /// the buffer by the initializer's motion (the newest estimate is the failed one).
    RecentFrames,
}

impl RunConfig {
    /// The defaults that go with `factor`: for the paper's velocity factor its configuration
    /// as it always was (the calibration's Kalibr IMU noise, VINS's recovery: failures from
    /// single solves only, re-initialization from new frames), so that its runs stay what they
    /// were; for the displacement factor the sensor model, the span check of the mass
    /// rejection and the re-initialization from recent frames. The baseline of a report takes
    /// the defaults of the report's factor, so both columns share them.
    pub fn configure_for(&mut self, factor: NnFactorKind) {
        self.imu_noise = ImuNoiseChoice::default_for(factor);
        let paper = factor == NnFactorKind::PaperVelocity;
        self.reinit_from = if paper {
            ReinitFrom::NewFrames
        } else {
            ReinitFrom::RecentFrames
        };
        if paper {
            self.estimator.mass_rejection_span_s = 0.0;
        }
    }
}

impl ImuNoiseChoice {
    /// The default with `factor`: the sensor model, and the calibration's figures with the
    /// paper's velocity factor (the paper's configuration as a user of the real dataset would
    /// set it up, so that the paper's runs stay what they were).
    pub fn default_for(factor: NnFactorKind) -> Self {
        match factor {
            NnFactorKind::PaperVelocity => Self::Calibration,
            NnFactorKind::Displacement => Self::SensorModel,
        }
    }
}

/// What happens with the paper's NN position track (`anchoring`). Either way the estimator
/// uses the NN velocity factor only; the track does not enter the optimisation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NnAnchoring {
    /// No track.
    Off,
    /// Build the track with the paper's bootstrap anchoring (SLAM 1 s earlier for the first 10
    /// samples, then the track 1 s earlier) and return it in `RunOutput::nn_trajectory`.
    Record,
}

/// Initializer buffer length \[s\]. Measured on the default simulation of indoor_forward_3
/// (0.5-px pixel noise, ideal IMU): with 1 s the closed form's algebraic error collapses the
/// scale (tilt error 0.32 rad, velocity error 7.5 m/s); 1.5–3 s give 0.008–0.034 rad.
pub const INIT_WINDOW_S: f64 = 2.0;
/// Largest accepted RMS reprojection error of the initial bundle adjustment \[px\]; a worse
/// buffer is rejected and the next frame tried. Measured 1.3–1.5 px on the default simulation
/// of indoor_forward_3/6/9 (0.5-px noise plus 1 % outliers of 3–20 px under the Huber loss).
pub const INIT_MAX_REPROJECTION_RMS_PX: f64 = 3.0;

/// Which focal length turns VINS's pixel thresholds into normalised-plane thresholds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FocalChoice {
    /// The calibrated `fx` of the camera.
    Camera,
}

/// A configuration whose results do not depend on machine speed: the solver's time cap is
/// lifted so only the iteration cap applies (tests and controlled experiments).
pub fn deterministic(mut cfg: RunConfig) -> RunConfig {
    cfg.estimator.solver.max_time_s = f64::INFINITY;
    cfg
}

impl RunConfig {
    pub fn new(mode: Mode) -> Self {
        let mut estimator = EstimatorConfig::default();
        if mode != Mode::Baseline {
            estimator.nn = Some(NnFactorConfig::default());
        }
        Self {
            mode,
            blackout: None,
            init_from_groundtruth: true,
            estimator,
            nn_rate_hz: 10.0,
            procrustes_frames: 10,
            init_window_s: INIT_WINDOW_S,
            init: InitOptions::default(),
            init_outlier_px: 3.0,
            init_refine: true,
            imu_noise: ImuNoiseChoice::SensorModel,
            imu_noise_scale: 1.0,
            focal_for_thresholds: Some(FocalChoice::Camera),
            nn_active_fraction: 1.0,
            nn_anchoring: NnAnchoring::Record,
            world_alignment_override: None,
            reinit_from: ReinitFrom::RecentFrames,
            max_imu_gap_s: 0.5,
            divergence_bound_m: 1000.0,
        }
    }
}

impl RunConfig {
    /// The rotation fitted between the ground-truth world and the SLAM world for world-frame
    /// measurements: the paper's full rotation with its velocity factor, a yaw about gravity
    /// with the displacement factor (`measurement::alignment::yaw_procrustes_rotation`), unless
    /// `world_alignment_override` says otherwise.
    pub fn world_alignment(&self) -> WorldAlignment {
        if let Some(a) = self.world_alignment_override {
            return a;
        }
        match self.estimator.nn.map(|nn| nn.factor) {
            Some(NnFactorKind::Displacement) => WorldAlignment::Yaw,
            _ => WorldAlignment::Rotation,
        }
    }
}

/// The IMU noise densities `choice` takes from `seq` (`None`: the sequence has none, the
/// estimator keeps its defaults).
pub fn imu_noise_densities(
    choice: ImuNoiseChoice,
    seq: &Sequence,
) -> Option<icd_data::ImuNoiseDensities> {
    match choice {
        ImuNoiseChoice::SensorModel => seq
            .imu_sensor_noise
            .as_ref()
            .map(|n| n.densities)
            .or(seq.imu_noise),
        ImuNoiseChoice::Calibration => seq.imu_noise,
    }
}

/// The estimator settings of a run on `seq` seen by `camera`: the sequence's IMU noise
/// densities of `imu_noise` ([`imu_noise_densities`], when it has them) times `imu_noise_scale`, no NN factors in baseline mode, and
/// VINS's pixel thresholds at the camera's focal length unless `focal_for_thresholds` is
/// `None`. The initial prior is the runner's to widen (it depends on how the run starts).
pub fn estimator_config(
    cfg: &RunConfig,
    seq: &Sequence,
    camera: &CameraCalibration,
) -> EstimatorConfig {
    let mut ecfg = cfg.estimator.clone();
    if let Some(d) = imu_noise_densities(cfg.imu_noise, seq) {
        ecfg.noise = ImuNoise::from_densities(&d);
    }
    let k = cfg.imu_noise_scale;
    ecfg.noise = ImuNoise {
        acc_n: ecfg.noise.acc_n * k,
        gyr_n: ecfg.noise.gyr_n * k,
        acc_w: ecfg.noise.acc_w * k,
        gyr_w: ecfg.noise.gyr_w * k,
    };
    if cfg.mode == Mode::Baseline {
        ecfg.nn = None;
    }
    if cfg.focal_for_thresholds == Some(FocalChoice::Camera) && camera.fx > 0.0 {
        ecfg.projection_sigma = 1.5 / camera.fx;
        ecfg.outlier_threshold = 3.0 / camera.fx;
        ecfg.min_parallax = 10.0 / camera.fx;
    }
    ecfg
}

/// A blackout `START:END` in seconds after the first IMU sample (`icd-slam --blackout`):
/// `0 <= START < END`, both finite. The error says what is wrong, naming the option.
pub fn parse_blackout(s: &str) -> Result<(f64, f64), BlackoutError> {
    use icd_data::interval::{IntervalError, parse_seconds_interval};
    parse_seconds_interval(s).map_err(|e| {
        BlackoutError(match e {
            IntervalError::Format => "--blackout must be START:END (seconds)".into(),
            IntervalError::Number { which, source } => format!("blackout {which}: {source}"),
            IntervalError::Range => format!("--blackout {s}: need 0 <= START < END"),
        })
    })
}

/// Why a blackout interval could not be parsed ([`parse_blackout`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct BlackoutError(pub String);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blackout_intervals_parse_and_are_checked() {
        assert_eq!(parse_blackout("2:3.5"), Ok((2.0, 3.5)));
        assert_eq!(parse_blackout(" 0 : 1 "), Ok((0.0, 1.0)));
        assert_eq!(
            parse_blackout("2-3").unwrap_err().0,
            "--blackout must be START:END (seconds)"
        );
        assert!(
            parse_blackout("x:3")
                .unwrap_err()
                .0
                .starts_with("blackout start: ")
        );
        assert!(
            parse_blackout("1:y")
                .unwrap_err()
                .0
                .starts_with("blackout end: ")
        );
        assert_eq!(
            parse_blackout("3:2").unwrap_err().0,
            "--blackout 3:2: need 0 <= START < END"
        );
        assert!(parse_blackout("-1:2").is_err());
        assert!(parse_blackout("1:inf").is_err());
    }
}
