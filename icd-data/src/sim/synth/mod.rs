//! `synth`: simulate whole sequences and write them in the UZH-FPV layout.
//!
//! Per sequence directory:
//! * `imu.txt` — `# id timestamp ang_vel_x ang_vel_y ang_vel_z lin_acc_x lin_acc_y lin_acc_z`
//!   at 1000 Hz, `t0 + k/1000` up to and including `t0 + duration`;
//! * `groundtruth.txt` — v3 `# timestamp tx ty tz qx qy qz qw` at 500 Hz over the same span
//!   (the simulated truth: the trajectory the IMU was generated from);
//! * `groundtruth_state.txt` — `# timestamp vx vy vz bax bay baz bgx bgy bgz` at the
//!   ground-truth times: true world velocity and the IMU biases in effect;
//! * `images.txt` — `# id timestamp image_name` for every camera frame (no image files exist);
//! * `features.txt` — `# timestamp feature_id x y u v vx vy` feature tracks;
//! * `calibration.json` — camera calibration and nominal IMU noise densities;
//! * `sim.json` — every parameter, its source, the seed, the trajectory source, the drawn
//!   sensor errors and `"simulated": true`.
//!
//! Every text file starts with [`SIMULATED_BANNER`].
//!
//! Randomness: each sequence and purpose has its own ChaCha8 stream derived from the seed and
//! the sequence name, so sequences are independent of each other, of their order and of the
//! number of threads, and the same seed gives byte-identical files.
//!
//! Files: this one holds the settings, the per-sequence simulation ([`simulate_builtin`],
//! [`simulate_from_poses`], [`simulate_trajectory`]) and its random streams; `files` writes and
//! reads a sequence directory, `dataset` runs a whole `synth` (jobs, threads, staging,
//! `normalization.json`), `provenance` holds the parameter sources and file descriptions
//! written to `sim.json`. Every public item is re-exported here.

use super::camera::{
    CameraSimConfig, CameraStats, LandmarkMap, davis_calibration, simulate_camera,
    trajectory_bounds,
};
use super::imu_model::{
    BiasSample, ImuConfig, ImuErrors, flight_stats, generate_imu, sensor_noise,
};
use super::racing::{
    CameraRig, Environment, FlyableLap, LapStats, LapTrajectory, MotionEnvelope, RacingConfig,
    SequenceSpec, UZH_FPV_SEQUENCES, build_lap,
};
use super::spline::{FitReport, SplineConfig, SplineTrajectory};
use super::trajectory::Trajectory;
use crate::dataset::{CALIBRATION_FILE, SequenceCalibration, write_calibration};
use crate::error::{DataError, Result};
use crate::formats::fixed::{push_fields, push_fixed};
use crate::formats::{
    SIMULATED_BANNER, comment_block, features::write_features, uzh, write_atomic,
};
use crate::types::{
    CameraCalibration, CameraFrame, ImuNoiseDensities, ImuSample, ImuSensorNoise, PoseSample,
};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

mod dataset;
mod files;
mod provenance;

pub use dataset::{
    NORMALIZATION_FILE, SequenceSummary, SynthOptions, SynthSummary, synthesize,
    write_normalization,
};
pub use files::{StateSample, read_state, write_sequence};
use provenance::{all_sources, files_doc};

/// Default seed of `synth` (and of the embedded default dataset).
pub const DEFAULT_SEED: u64 = 1;

/// All simulator parameters (saved in every sim.json).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    pub imu: ImuConfig,
    pub camera: CameraSimConfig,
    pub racing: RacingConfig,
    pub spline: SplineConfig,
    pub groundtruth: GroundTruthConfig,
    /// Product of the factors applied by [`SimConfig::with_degradation`] (1 = as documented).
    pub degradation_applied: f64,
}

/// Output ground-truth rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GroundTruthConfig {
    /// 500 Hz, like the real v3 files.
    pub rate_hz: f64,
}

impl Default for GroundTruthConfig {
    fn default() -> Self {
        GroundTruthConfig { rate_hz: 500.0 }
    }
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            imu: ImuConfig::default(),
            camera: CameraSimConfig::default(),
            racing: RacingConfig::default(),
            spline: SplineConfig::default(),
            groundtruth: GroundTruthConfig::default(),
            degradation_applied: 1.0,
        }
    }
}

impl SimConfig {
    /// Scales every sensor degradation by `k` for sensitivity sweeps (`--degradation K`):
    /// IMU white noise, bias random walk, turn-on bias, scale and misalignment errors and
    /// vibration amplitudes; camera pixel noise, outlier rate, per-frame track loss (capped
    /// at one) and blur (through the exposure times). k = 1 is the documented model, k = 0
    /// ideal sensors (quantisation and saturation stay).
    pub fn with_degradation(mut self, k: f64) -> Result<Self> {
        if !(k.is_finite() && k >= 0.0) {
            return Err(DataError::Config(format!(
                "degradation must be a finite number >= 0, got {k}"
            )));
        }
        let i = &mut self.imu;
        i.accel_noise_density_m_s2_sqrt_hz *= k;
        i.accel_random_walk_m_s3_sqrt_hz *= k;
        i.gyro_noise_density_rad_s_sqrt_hz *= k;
        i.gyro_random_walk_rad_s2_sqrt_hz *= k;
        i.accel_turn_on_bias_sigma_m_s2 *= k;
        i.gyro_turn_on_bias_sigma_rad_s *= k;
        i.accel_scale_sigma *= k;
        i.gyro_scale_sigma *= k;
        i.accel_misalignment_sigma *= k;
        i.gyro_misalignment_sigma *= k;
        let v = &mut i.vibration;
        v.accel_amplitude_hover_m_s2 *= k;
        v.gyro_amplitude_hover_rad_s *= k;
        v.accel_broadband_hover_m_s2 *= k;
        v.gyro_broadband_hover_rad_s *= k;
        let c = &mut self.camera;
        c.pixel_noise_px *= k;
        c.outlier_rate = (c.outlier_rate * k).min(1.0);
        c.track_loss_per_frame = (c.track_loss_per_frame * k).min(1.0);
        c.exposure_indoor_s *= k;
        c.exposure_outdoor_s *= k;
        self.degradation_applied *= k;
        Ok(self)
    }

    /// `--ideal`: noise-free, bias-free, vibration-free IMU and a perfect camera; trajectory
    /// settings unchanged. Blackouts are kept (they are an experiment, not a sensor error).
    pub fn into_ideal(self) -> Self {
        let blackouts = self.camera.blackouts_s.clone();
        SimConfig {
            imu: ImuConfig {
                rate_hz: self.imu.rate_hz,
                nominal: self.imu.nominal,
                ..ImuConfig::ideal()
            },
            camera: CameraSimConfig {
                rate_hz: self.camera.rate_hz,
                blackouts_s: blackouts,
                ..CameraSimConfig::ideal()
            },
            ..self
        }
    }

    /// Rejects values that would make the simulation meaningless.
    pub fn validate(&self) -> Result<()> {
        let pos = |x: f64, what: &str| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(DataError::Config(format!(
                    "{what} must be a positive number, got {x}"
                )))
            }
        };
        pos(self.imu.rate_hz, "imu.rate_hz")?;
        pos(self.camera.rate_hz, "camera.rate_hz")?;
        pos(self.groundtruth.rate_hz, "groundtruth.rate_hz")?;
        pos(self.spline.knot_spacing_s, "spline.knot_spacing_s")?;
        if !(0.0..=1.0).contains(&self.camera.outlier_rate)
            || !(0.0..=1.0).contains(&self.camera.track_loss_per_frame)
        {
            return Err(DataError::Config("camera rates must be in [0, 1]".into()));
        }
        if !(self.camera.outlier_max_px > self.camera.outlier_min_px) {
            return Err(DataError::Config(
                "camera.outlier_max_px must exceed outlier_min_px".into(),
            ));
        }
        for &(a, b) in &self.camera.blackouts_s {
            if !(a.is_finite() && b.is_finite() && b > a && a >= 0.0) {
                return Err(DataError::Config(format!(
                    "blackout ({a}, {b}) must satisfy 0 <= start < end"
                )));
            }
        }
        Ok(())
    }
}

/// Where trajectories come from.
#[derive(Debug, Clone, PartialEq)]
pub enum TrajectorySource {
    /// Built-in racing laps with the 16 real names and durations.
    Builtin,
    /// A directory of `<sequence>/groundtruth.txt` files, each fitted with a spline.
    GroundTruthDir(PathBuf),
}

/// How a sequence's trajectory was made (sim.json).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum TrajectoryMeta {
    BuiltinLap {
        lap: LapTrajectory,
        achieved: LapStats,
        target_envelope: MotionEnvelope,
    },
    GroundTruthSpline {
        file: PathBuf,
        fit: FitReport,
    },
}

/// Everything simulated for one sequence, in memory.
#[derive(Debug, Clone)]
pub struct SimulatedSequence {
    pub name: String,
    pub imu: Vec<ImuSample>,
    pub biases: Vec<BiasSample>,
    pub groundtruth: Vec<PoseSample>,
    /// True world velocity at the ground-truth times.
    pub velocities: Vec<Vector3<f64>>,
    pub frames: Vec<CameraFrame>,
    pub camera: CameraCalibration,
    pub imu_nominal: ImuNoiseDensities,
    /// The simulated sensor's own noise (`imu_model::sensor_noise`), for `calibration.json`.
    pub imu_sensor_noise: Option<ImuSensorNoise>,
    pub meta: SequenceMeta,
}

/// sim.json of one sequence.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SequenceMeta {
    pub simulated: bool,
    pub generator: String,
    pub sequence: String,
    pub seed: u64,
    pub ideal: bool,
    pub environment: Environment,
    pub camera_rig: CameraRig,
    pub start_s: f64,
    pub end_s: f64,
    pub duration_s: f64,
    pub trajectory: TrajectoryMeta,
    pub imu_errors: ImuErrors,
    pub camera_stats: CameraStats,
    pub config: SimConfig,
    pub parameter_sources: BTreeMap<String, String>,
    pub files: BTreeMap<String, String>,
    pub randomness: String,
}

/// Purposes of the random streams of a sequence.
#[derive(Debug, Clone, Copy)]
#[repr(u64)]
enum Stream {
    Trajectory = 1,
    ImuErrors = 2,
    ImuNoise = 3,
    LandmarkMap = 4,
    Tracking = 5,
}

/// FNV-1a: a hash of the sequence name that is stable across Rust versions and platforms.
pub(crate) fn fnv1a(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

fn stream_rng(seed: u64, name: &str, stream: Stream) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ fnv1a(name));
    rng.set_stream(stream as u64);
    rng
}

/// The built-in lap of one sequence exactly as [`simulate_builtin`] flies it (same random
/// stream), without the sensor models.
pub fn builtin_lap(
    spec: &SequenceSpec,
    seed: u64,
    config: &SimConfig,
) -> Result<(FlyableLap, LapStats)> {
    let mut rng = stream_rng(seed, spec.name, Stream::Trajectory);
    build_lap(spec, 0.0, &config.racing, &mut rng)
}

/// Which sensor model a run's settings are: recorded in `sim.json` (`"ideal"`). The settings
/// themselves already carry it ([`SimConfig::into_ideal`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sensors {
    /// The documented sensor model (noise, biases, tracker losses).
    Modelled,
    /// Ideal sensors ([`SimConfig::into_ideal`]).
    Ideal,
}

/// The settings one sequence is simulated with: the seed, the settings and which sensor model
/// they are.
#[derive(Debug, Clone, Copy)]
pub struct SimRun<'a> {
    pub seed: u64,
    pub config: &'a SimConfig,
    pub sensors: Sensors,
}

/// What a simulated sequence is, besides its trajectory: its name, where and with which camera
/// mounting it was flown, and the trajectory's provenance.
#[derive(Debug, Clone)]
pub struct SequenceIdentity<'a> {
    pub name: &'a str,
    pub environment: Environment,
    pub rig: CameraRig,
    pub trajectory: TrajectoryMeta,
}

/// Simulates one built-in sequence.
pub fn simulate_builtin(spec: &SequenceSpec, run: &SimRun<'_>) -> Result<SimulatedSequence> {
    let (lap, achieved) = builtin_lap(spec, run.seed, run.config)?;
    let identity = SequenceIdentity {
        name: spec.name,
        environment: spec.environment(),
        rig: spec.rig(),
        trajectory: TrajectoryMeta::BuiltinLap {
            lap: lap.lap().clone(),
            achieved,
            target_envelope: spec.envelope,
        },
    };
    Ok(simulate_trajectory(&lap, identity, run))
}

/// Simulates a sequence whose trajectory is a spline fitted to real ground-truth poses.
pub fn simulate_from_poses(
    name: &str,
    poses: &[PoseSample],
    file: &Path,
    run: &SimRun<'_>,
) -> Result<SimulatedSequence> {
    let (traj, fit) =
        SplineTrajectory::fit(poses, &run.config.spline).map_err(|e| DataError::Layout {
            path: file.to_path_buf(),
            message: e.to_string(),
        })?;
    let identity = SequenceIdentity {
        name,
        environment: Environment::from_name(name),
        rig: CameraRig::from_name(name),
        trajectory: TrajectoryMeta::GroundTruthSpline {
            file: file.to_path_buf(),
            fit,
        },
    };
    Ok(simulate_trajectory(&traj, identity, run))
}

/// Runs the sensor models along any trajectory.
pub fn simulate_trajectory(
    traj: &dyn Trajectory,
    identity: SequenceIdentity<'_>,
    run: &SimRun<'_>,
) -> SimulatedSequence {
    let SequenceIdentity {
        name,
        environment: env,
        rig,
        trajectory,
    } = identity;
    let SimRun {
        seed,
        config,
        sensors,
    } = *run;
    let ideal = sensors == Sensors::Ideal;
    let (t0, t1) = (traj.start_s(), traj.end_s());
    let errors = ImuErrors::draw(&config.imu, &mut stream_rng(seed, name, Stream::ImuErrors));
    let (imu, biases) = generate_imu(
        traj,
        &config.imu,
        &errors,
        &mut stream_rng(seed, name, Stream::ImuNoise),
    );

    let n_gt = ((t1 - t0) * config.groundtruth.rate_hz).round() as usize;
    let mut groundtruth = Vec::with_capacity(n_gt + 1);
    let mut velocities = Vec::with_capacity(n_gt + 1);
    for k in 0..=n_gt {
        let t = (t0 + k as f64 / config.groundtruth.rate_hz).min(t1);
        let s = traj.state(t);
        groundtruth.push(PoseSample { t_s: t, ..s.pose() });
        velocities.push(s.velocity_m_s);
    }

    let camera = davis_calibration(rig, &config.camera);
    let (lo, hi) = trajectory_bounds(traj);
    let map = LandmarkMap::build(
        env,
        lo,
        hi,
        &config.camera.map,
        &mut stream_rng(seed, name, Stream::LandmarkMap),
    );
    let (frames, camera_stats) = simulate_camera(
        traj,
        &camera,
        env,
        &map,
        &config.camera,
        &mut stream_rng(seed, name, Stream::Tracking),
    );

    let meta = SequenceMeta {
        simulated: true,
        generator: format!("icd-data {} simulator", env!("CARGO_PKG_VERSION")),
        sequence: name.to_string(),
        seed,
        ideal,
        environment: env,
        camera_rig: rig,
        start_s: t0,
        end_s: t1,
        duration_s: t1 - t0,
        trajectory,
        imu_errors: errors,
        camera_stats,
        config: config.clone(),
        parameter_sources: all_sources(),
        files: files_doc(),
        randomness: "ChaCha8Rng seeded with seed XOR FNV-1a(sequence name); stream 1 trajectory shape, 2 IMU errors, 3 IMU noise and vibration, 4 landmark map, 5 tracking".into(),
    };
    SimulatedSequence {
        name: name.to_string(),
        imu,
        biases,
        groundtruth,
        velocities,
        frames,
        camera,
        imu_nominal: config.imu.nominal,
        imu_sensor_noise: sensor_noise(&config.imu, &flight_stats(traj)),
        meta,
    }
}
