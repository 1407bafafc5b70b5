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

use super::camera::{
    CameraSimConfig, CameraStats, LandmarkMap, davis_calibration, simulate_camera,
    trajectory_bounds,
};
use super::imu_model::{BiasSample, ImuConfig, ImuErrors, generate_imu};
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
use crate::types::{CameraCalibration, CameraFrame, ImuNoiseDensities, ImuSample, PoseSample};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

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
fn fnv1a(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

fn stream_rng(seed: u64, name: &str, stream: Stream) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ fnv1a(name));
    rng.set_stream(stream as u64);
    rng
}

fn all_sources() -> BTreeMap<String, String> {
    let mut m: BTreeMap<String, String> = ImuConfig::parameter_sources()
        .into_iter()
        .chain(CameraSimConfig::parameter_sources())
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    m.insert(
        "groundtruth.rate_hz".into(),
        "500 Hz like the real UZH-FPV v3 ground truth".into(),
    );
    m.insert("spline.knot_spacing_s".into(), "0.02 s: keeps FPV dynamics (OpenVINS' 0.05 s clamps them, vio-digest §4.4) while averaging 10 samples per knot against the files' 1e-6 quantisation".into());
    m.insert("racing".into(), "lap extent and mean speed from the real sequence's motion statistics (data README); shape chosen among candidates to be closest to its max speed, p99 |a| and p99 |ω|".into());
    m.insert("attitude".into(), "built-in laps: quadrotor differential flatness with linear rotor drag (Faessler, Franchi, Scaramuzza, RA-L 2018, §IV): a = −g e_z + c R e_z − R D Rᵀ v, so x_b ⟂ a + g e_z + d_x v, y_b ⟂ a + g e_z + d_y v, body x in the vertical plane of the heading, which is the horizontal chord to the position 2 × heading_lead_s ahead (leads the velocity in turns, as the real pilots' does); the accelerometer reads c e_z − D v_body. Spline fit: the real ground-truth orientation".into());
    m.insert("racing.rotor_drag".into(), "identified, not chosen: `icd-data identify-drag --trajectories ../shared/data/uzh-fpv-gt` (least-squares line of the body specific force Rᵀ(a + g e_z) implied by the spline-fitted real ground truth on the body velocity Rᵀv, per body axis). Indoor sequences pooled (12 flights, 453 s): d_x 0.252 (R² 0.77), d_y 0.383 (R² 0.78) 1/s; outdoor pooled (4 flights, 166 s): d_x 0.372 (R² 0.86), d_y 0.315 (R² 0.95); per sequence d_x 0.199–0.460 (std 0.064), d_y 0.280–0.392 (std 0.033); all 16 pooled 0.301 / 0.346, not used because it mixes the faster outdoor flights (the x slope grows with speed) into the indoor laps. d_z = 0: not identifiable (the collective thrust along z is unknown) and without effect on the simulated IMU".into());
    m.insert("racing.lap_variation".into(), "measured, not chosen: `icd-data identify-laps --trajectories ../shared/data/uzh-fpv-gt --sequences indoor_forward_3,indoor_forward_5,indoor_forward_6,indoor_forward_7,indoor_forward_9,indoor_forward_10`: each point of a lap against the closest point of the next lap (same direction, take-off lap excluded), pooled over the lap flights indoor_forward_3, 6, 9, 10 (5: no repeated lap; 7: free flight, 39 % matched): RMS horizontal 0.625 m, vertical 0.408 m, relative speed difference 0.174, relative lap-time spread 0.032. Deformation terms at k + μ cycles per lap (k = 0–3, μ in [0.3, 0.7]) are sized to 1.15 × the position spread (a 2–6-lap realization scatters ±10 % around its expectation; the built-in laps must vary at least as much as the real ones), pace terms (k = 0–2) to the lap-time spread; the speed spread follows from the deformation".into());
    m.insert("racing.heading_lead_s".into(), "measured, not chosen: `icd-data identify-laps` (same lap flights pooled): the real sideslip (yaw of body x minus course) follows the course rate with a slope of 0.38 s (correlation 0.81, sideslip std 27°); the built-in heading is the chord to the position 2 × 0.38 s ahead, which leads the course by 0.38 s × the course rate".into());
    m
}

fn files_doc() -> BTreeMap<String, String> {
    BTreeMap::from([
        ("imu.txt".into(), "# id timestamp ang_vel_x ang_vel_y ang_vel_z lin_acc_x lin_acc_y lin_acc_z (s, rad/s, m/s², gravity included, body frame)".into()),
        ("groundtruth.txt".into(), "# timestamp tx ty tz qx qy qz qw (v3; body = IMU frame in the world, z up)".into()),
        ("groundtruth_state.txt".into(), "# timestamp vx vy vz bax bay baz bgx bgy bgz (world velocity m/s; biases in effect, m/s² and rad/s)".into()),
        ("images.txt".into(), "# id timestamp image_name (camera clock; no image files exist)".into()),
        ("features.txt".into(), "# timestamp feature_id x y u v vx vy (VINS front-end form)".into()),
        ("calibration.json".into(), "camera intrinsics/extrinsics (T_imu_cam) and nominal IMU noise densities".into()),
    ])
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
        meta,
    }
}

/// Writes one simulated sequence into `dir` (created if needed). Every file is atomic.
pub fn write_sequence(dir: &Path, seq: &SimulatedSequence) -> Result<()> {
    fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    let id_line = format!(
        "# sequence {} (seed {}{}), trajectory: {}",
        seq.name,
        seq.meta.seed,
        if seq.meta.ideal {
            ", ideal sensors"
        } else {
            ""
        },
        match &seq.meta.trajectory {
            TrajectoryMeta::BuiltinLap { .. } => "built-in racing lap".to_string(),
            TrajectoryMeta::GroundTruthSpline { file, .. } =>
                format!("spline fitted to {}", file.display()),
        }
    );
    let header = [SIMULATED_BANNER, id_line.as_str()];
    uzh::write_imu(&dir.join("imu.txt"), &seq.imu, &header)?;
    uzh::write_groundtruth(&dir.join("groundtruth.txt"), &seq.groundtruth, &header)?;
    write_state(&dir.join("groundtruth_state.txt"), seq, &header)?;
    let times: Vec<f64> = seq.frames.iter().map(|f| f.t_s).collect();
    let names: Vec<String> = (0..seq.frames.len())
        .map(|i| format!("sim/frame_{i:06}"))
        .collect();
    let no_image = "# no image files exist: image_name is a placeholder; the simulated camera's feature tracks are in features.txt";
    uzh::write_images(
        &dir.join("images.txt"),
        &times,
        &names,
        &[SIMULATED_BANNER, id_line.as_str(), no_image],
    )?;
    write_features(&dir.join("features.txt"), &seq.frames, &header)?;
    let calibration = SequenceCalibration {
        camera: Some(seq.camera.clone()),
        imu: Some(seq.imu_nominal),
    };
    write_calibration(&dir.join(CALIBRATION_FILE), &calibration)?;
    let json = serde_json::to_string_pretty(&seq.meta)
        .map_err(|e| DataError::Config(format!("sim.json: {e}")))?;
    write_atomic(&dir.join("sim.json"), json.as_bytes())
}

fn write_state(path: &Path, seq: &SimulatedSequence, header: &[&str]) -> Result<()> {
    let mut s = comment_block(header, seq.groundtruth.len() * 120);
    s.push_str("# timestamp vx vy vz bax bay baz bgx bgy bgz\n");
    let t0 = seq.imu.first().map_or(0.0, |m| m.t_s);
    let rate = seq.meta.config.imu.rate_hz;
    for (p, v) in seq.groundtruth.iter().zip(&seq.velocities) {
        let k = (((p.t_s - t0) * rate).round() as usize).min(seq.biases.len().saturating_sub(1));
        let b = seq.biases.get(k).copied().unwrap_or(BiasSample {
            accel_m_s2: Vector3::zeros(),
            gyro_rad_s: Vector3::zeros(),
        });
        // `{t:.6} {v_xyz:.7}×3 {ba_xyz:.9}×3 {bg_xyz:.9}×3`.
        push_fixed(&mut s, p.t_s, 6);
        let (ba, bg) = (&b.accel_m_s2, &b.gyro_rad_s);
        push_fields(
            &mut s,
            &[
                (v.x, 7),
                (v.y, 7),
                (v.z, 7),
                (ba.x, 9),
                (ba.y, 9),
                (ba.z, 9),
                (bg.x, 9),
                (bg.y, 9),
                (bg.z, 9),
            ],
        );
    }
    write_atomic(path, s.as_bytes())
}

/// One row of `groundtruth_state.txt`: the simulator's truth beside the pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateSample {
    pub t_s: f64,
    /// True world velocity \[m/s\].
    pub velocity_m_s: Vector3<f64>,
    /// Accelerometer and gyroscope biases in effect \[m/s², rad/s\].
    pub accel_bias_m_s2: Vector3<f64>,
    pub gyro_bias_rad_s: Vector3<f64>,
}

/// Reads a simulated sequence's `groundtruth_state.txt`
/// (`timestamp vx vy vz bax bay baz bgx bgy bgz`), strictly: ten finite columns, strictly
/// increasing times; errors name file and line.
pub fn read_state(path: &Path) -> Result<Vec<StateSample>> {
    use crate::formats::{ReadOptions, TableScan, TextFile, parse_f64};
    const COLUMNS: [&str; 10] = [
        "timestamp",
        "vx",
        "vy",
        "vz",
        "bax",
        "bay",
        "baz",
        "bgx",
        "bgy",
        "bgz",
    ];
    let file = TextFile::read(path)?;
    let mut scan = TableScan::new(&file, ReadOptions::default());
    scan.first_data_line()?;
    let mut out: Vec<StateSample> = Vec::new();
    let mut prev_line = 0usize;
    scan.for_each_row(|no, f| {
        if f.len() != COLUMNS.len() {
            return Err(file.parse_error(
                no,
                format!(
                    "expected {} columns ({}), found {}",
                    COLUMNS.len(),
                    COLUMNS.join(" "),
                    f.len()
                ),
            ));
        }
        let mut v = [0.0; 10];
        for (k, x) in v.iter_mut().enumerate() {
            *x = parse_f64(&file, no, f[k], COLUMNS[k])?;
        }
        if let Some(p) = out.last()
            && !(v[0] > p.t_s)
        {
            return Err(file.invalid(
                no,
                format!(
                    "timestamp {} s is not after {} s (line {prev_line})",
                    v[0], p.t_s
                ),
            ));
        }
        prev_line = no;
        out.push(StateSample {
            t_s: v[0],
            velocity_m_s: Vector3::new(v[1], v[2], v[3]),
            accel_bias_m_s2: Vector3::new(v[4], v[5], v[6]),
            gyro_bias_rad_s: Vector3::new(v[7], v[8], v[9]),
        });
        Ok(())
    })?;
    Ok(out)
}

/// One sequence to simulate.
enum Job {
    Builtin(&'static SequenceSpec),
    Poses {
        name: String,
        file: PathBuf,
        poses: Vec<PoseSample>,
    },
}

impl Job {
    fn name(&self) -> &str {
        match self {
            Job::Builtin(s) => s.name,
            Job::Poses { name, .. } => name,
        }
    }
}

/// What `synthesize` did.
#[derive(Debug, Clone, Serialize)]
pub struct SynthSummary {
    pub sequences: Vec<SequenceSummary>,
    pub total_duration_s: f64,
    /// `Ok(path)` of `normalization.json`, or why it was not written.
    pub normalization: std::result::Result<PathBuf, String>,
}

/// File name of the training-window normalisation statistics written beside the sequences.
pub const NORMALIZATION_FILE: &str = "normalization.json";

/// Writes `out/normalization.json`: per-channel statistics of the training windows of the
/// dataset in `out` under the paper split with the default window settings (what icd-train
/// normalises with). Fails when the dataset does not hold the paper's sequences.
pub fn write_normalization(out: &Path) -> Result<PathBuf> {
    use crate::split::SplitSpec;
    use crate::windows::{WindowConfig, training_normalization};
    let dataset = crate::dataset::load_dataset(out)?;
    let stats = training_normalization(&dataset, &SplitSpec::paper(), &WindowConfig::default())?;
    let path = out.join(NORMALIZATION_FILE);
    stats.save_json(&path)?;
    Ok(path)
}

#[derive(Debug, Clone, Serialize)]
pub struct SequenceSummary {
    pub name: String,
    pub duration_s: f64,
    pub imu_samples: usize,
    pub frames: usize,
    pub observations: usize,
}

/// Options of [`synthesize`].
#[derive(Debug, Clone)]
pub struct SynthOptions {
    pub source: TrajectorySource,
    pub seed: u64,
    pub ideal: bool,
    pub config: SimConfig,
    /// Only these sequences (all when `None`).
    pub sequences: Option<Vec<String>>,
    /// Worker threads.
    pub jobs: usize,
    /// Print one progress line per sequence to stderr.
    pub progress: bool,
}

impl Default for SynthOptions {
    /// The embedded default dataset: built-in laps, [`DEFAULT_SEED`], realistic sensors, all 16
    /// sequences, one worker per core, progress lines on.
    fn default() -> Self {
        SynthOptions {
            source: TrajectorySource::Builtin,
            seed: DEFAULT_SEED,
            ideal: false,
            config: SimConfig::default(),
            sequences: None,
            jobs: std::thread::available_parallelism().map_or(2, |n| n.get()),
            progress: true,
        }
    }
}

fn load_jobs(opts: &SynthOptions) -> Result<Vec<Job>> {
    let wanted = |n: &str| {
        opts.sequences
            .as_ref()
            .is_none_or(|s| s.iter().any(|w| w == n))
    };
    let jobs: Vec<Job> = match &opts.source {
        TrajectorySource::Builtin => {
            if let Some(s) = &opts.sequences {
                for n in s {
                    if !UZH_FPV_SEQUENCES.iter().any(|sp| sp.name == n) {
                        let names: Vec<_> = UZH_FPV_SEQUENCES.iter().map(|s| s.name).collect();
                        return Err(DataError::Config(format!(
                            "unknown built-in sequence {n:?}; known: {}",
                            names.join(", ")
                        )));
                    }
                }
            }
            UZH_FPV_SEQUENCES
                .iter()
                .filter(|s| wanted(s.name))
                .map(Job::Builtin)
                .collect()
        }
        TrajectorySource::GroundTruthDir(dir) => {
            let entries = fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
            let mut found = Vec::new();
            for e in entries {
                let e = e.map_err(|e| DataError::io(dir, e))?;
                let file = e.path().join("groundtruth.txt");
                if e.path().is_dir() && file.is_file() {
                    found.push((e.file_name().to_string_lossy().into_owned(), file));
                }
            }
            found.sort();
            if found.is_empty() {
                return Err(DataError::Layout {
                    path: dir.clone(),
                    message: "no <sequence>/groundtruth.txt found".into(),
                });
            }
            let mut jobs = Vec::new();
            for (name, file) in found.into_iter().filter(|(n, _)| wanted(n)) {
                let poses = crate::dataset::read_groundtruth(&file)?;
                jobs.push(Job::Poses { name, file, poses });
            }
            if let Some(s) = &opts.sequences {
                for n in s {
                    if !jobs.iter().any(|j| j.name() == n) {
                        return Err(DataError::Layout {
                            path: dir.clone(),
                            message: format!("no sequence {n:?} with groundtruth.txt"),
                        });
                    }
                }
            }
            jobs
        }
    };
    Ok(jobs)
}

/// Simulates the requested sequences and writes them under `out`. Nothing appears under
/// `out/<sequence>` unless every sequence succeeded: sequences are staged in a hidden
/// directory and moved into place at the end. An existing `out/<sequence>` is replaced only
/// if it is itself simulated (has sim.json).
pub fn synthesize(out: &Path, opts: &SynthOptions) -> Result<SynthSummary> {
    opts.config.validate()?;
    let config = if opts.ideal {
        opts.config.clone().into_ideal()
    } else {
        opts.config.clone()
    };
    let jobs = load_jobs(opts)?;
    for j in &jobs {
        let target = out.join(j.name());
        if target.exists() && !target.join("sim.json").is_file() {
            return Err(DataError::Layout {
                path: target,
                message:
                    "exists and is not a simulated sequence (no sim.json); refusing to overwrite"
                        .into(),
            });
        }
    }
    fs::create_dir_all(out).map_err(|e| DataError::io(out, e))?;
    let staging = out.join(format!(".synth-staging-{}", std::process::id()));
    let result = run_jobs(&staging, &jobs, &config, opts);
    let result = result.and_then(|summary| {
        for j in &jobs {
            let target = out.join(j.name());
            if target.exists() {
                fs::remove_dir_all(&target).map_err(|e| DataError::io(&target, e))?;
            }
            fs::rename(staging.join(j.name()), &target).map_err(|e| DataError::io(&target, e))?;
        }
        Ok(summary)
    });
    let _ = fs::remove_dir_all(&staging);
    let mut summary = result?;
    // Statistics of the dataset now in `out` (only meaningful for the paper's sequences; a
    // partial `--sequences` run skips it and says why).
    summary.normalization = write_normalization(out).map_err(|e| e.to_string());
    Ok(summary)
}

fn run_jobs(
    staging: &Path,
    jobs: &[Job],
    config: &SimConfig,
    opts: &SynthOptions,
) -> Result<SynthSummary> {
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let run = SimRun {
        seed: opts.seed,
        config,
        sensors: if opts.ideal {
            Sensors::Ideal
        } else {
            Sensors::Modelled
        },
    };
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<SequenceSummary>>>> =
        Mutex::new((0..jobs.len()).map(|_| None).collect());
    let workers = opts.jobs.clamp(1, jobs.len().max(1));
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    if i >= jobs.len() {
                        break;
                    }
                    let job = &jobs[i];
                    let r = (|| {
                        let seq = match job {
                            Job::Builtin(spec) => simulate_builtin(spec, &run)?,
                            Job::Poses { name, file, poses } => simulate_from_poses(name, poses, file, &run)?,
                        };
                        write_sequence(&staging.join(&seq.name), &seq)?;
                        Ok(SequenceSummary {
                            name: seq.name.clone(),
                            duration_s: seq.meta.duration_s,
                            imu_samples: seq.imu.len(),
                            frames: seq.frames.len(),
                            observations: seq.meta.camera_stats.observations,
                        })
                    })();
                    if opts.progress {
                        let d = done.fetch_add(1, Ordering::SeqCst) + 1;
                        match &r {
                            Ok(s) => eprintln!(
                                "synth [{d}/{}] {}: {:.3} s, {} IMU samples, {} frames, {} feature observations",
                                jobs.len(),
                                s.name,
                                s.duration_s,
                                s.imu_samples,
                                s.frames,
                                s.observations
                            ),
                            Err(e) => eprintln!("synth [{d}/{}] {}: failed: {e}", jobs.len(), job.name()),
                        }
                    }
                    results.lock().expect("no panics while holding the lock")[i] = Some(r);
                }
            });
        }
    });
    let mut sequences = Vec::new();
    for r in results.into_inner().expect("threads joined") {
        sequences.push(r.expect("every job ran")?);
    }
    let total_duration_s = sequences.iter().map(|s| s.duration_s).sum();
    Ok(SynthSummary {
        sequences,
        total_duration_s,
        normalization: Err("not computed".into()),
    })
}
