//! Runs the estimator over one loaded sequence and collects the newest-frame trajectory and a
//! summary.
//!
//! Owns the time alignment of IMU and camera (Kalibr `timeshift_cam_imu`: `t_imu = t_cam +
//! shift`), the IMU sample interpolated at each frame time, blackouts (all features of frames
//! in `[start, end)` seconds after the first IMU sample are dropped), initialization from ground
//! truth, the R_W→SLAM Procrustes alignment from rotation pairs of the first frames (world-frame
//! NN measurements only; body-frame ones need no ground truth), the IMU history handed to the
//! estimator at its start (the displacement factor's first windows reach back 1 s), the NN /
//! oracle measurement schedule (10 Hz, the network rate of the paper, only inside the active
//! interval: the first `nn_active_fraction` of the IMU span), the re-initialization after an
//! estimator failure (the visual-inertial initializer re-run on the following frames, its state
//! moved into the estimate's position and yaw) and the summary numbers, including every use of
//! ground truth while the estimator runs (`RunSummary::groundtruth_at_run_time`).
//! It must not parse command lines (that is `main.rs`); the one place that writes a run's
//! files is [`output`].
//!
//! Layout: [`config`] (settings, the estimator settings derived from them, blackout
//! parsing), `imu` (clean-up and frame intervals of the IMU log), `init` (start and restart
//! of the window), `frames` (the loop over frames: NN schedule, re-initialization,
//! trajectories), [`summary`] (the summary numbers), [`sources`] (the measurement source of a
//! mode) and [`output`] (the TUM and JSON files of a run). [`run_sequence`] reads as the list
//! of those steps.

pub mod config;
mod frames;
mod imu;
mod imu_check;
mod init;
pub mod output;
pub mod sources;
pub mod summary;

pub use crate::measurement::frame_times_imu;
pub use config::{
    BlackoutError, FocalChoice, INIT_MAX_REPROJECTION_RMS_PX, INIT_WINDOW_S, ImuNoiseChoice, Mode,
    NnAnchoring, ReinitFrom, RunConfig, deterministic, estimator_config, imu_noise_densities,
    parse_blackout,
};
pub use imu_check::{ImuConsistency, imu_consistency_at_truth};
pub use output::{NnTrackFile, OutputError, OutputOptions, summary_json, write_run_outputs};
pub use sources::{ModeSource, OracleSpec, SourceSpec};
pub use summary::{InitSummary, RunSummary};

use crate::SlamError;
use crate::estimator::{Estimator, NnFactorKind};
use crate::factors::projection::Extrinsics;
use crate::measurement::{MeasurementFrame, VelocityMeasurementSource};
use frames::{Step, WindowRun};
use icd_data::{CameraCalibration, CameraFrame, PoseSample, Sequence};
use imu::CleanImu;
use std::time::Instant;

/// The trajectory and summary of a run.
pub struct RunOutput {
    /// Newest-frame estimate after each optimisation (IMU clock).
    pub trajectory: Vec<PoseSample>,
    /// The paper's NN positions (`anchoring`) in the SLAM world, one per NN measurement, with
    /// the estimate's orientation at that frame (the network predicts no rotation). Empty in
    /// baseline mode or with `NnAnchoring::Off`.
    pub nn_trajectory: Vec<PoseSample>,
    pub summary: RunSummary,
}

/// What every step of a run reads and nobody changes: the inputs, the settings, the camera
/// and the run's time line.
struct RunContext<'a> {
    seq: &'a Sequence,
    cfg: &'a RunConfig,
    frames: &'a [CameraFrame],
    camera: &'a CameraCalibration,
    ext: Extrinsics,
    timeline: Timeline,
}

/// The run's clocks: camera-to-IMU shift (Kalibr `timeshift_cam_imu`: `t_imu = t_cam +
/// shift`), the span of the clean IMU log, the interval in which NN measurements are queried
/// and the blackout.
struct Timeline {
    shift: f64,
    t_start: f64,
    t_end: f64,
    /// The first `nn_active_fraction` of the IMU span.
    nn_active: (f64, f64),
    /// `[start, end)` in seconds after `t_start`.
    blackout: Option<(f64, f64)>,
}

impl Timeline {
    fn new(cfg: &RunConfig, imu: &CleanImu, camera: &CameraCalibration) -> Self {
        let (t_start, t_end) = (imu.t_start(), imu.t_end());
        Self {
            shift: camera.timeshift_cam_imu_s,
            t_start,
            t_end,
            nn_active: (
                t_start,
                t_start + cfg.nn_active_fraction * (t_end - t_start),
            ),
            blackout: cfg.blackout,
        }
    }

    /// The frame on the IMU clock, its features dropped inside the blackout.
    fn camera_frame(&self, frame: &CameraFrame) -> CameraFrame {
        let mut f = frame.clone();
        f.t_s += self.shift;
        let t = f.t_s;
        if self
            .blackout
            .is_some_and(|(a, b)| t - self.t_start >= a && t - self.t_start < b)
        {
            f.features.clear();
        }
        f
    }
}

/// The measurement source's part of a run: its frame, the NN factor it feeds and every use
/// of ground truth while the estimator runs.
struct NnSetup {
    frame: Option<MeasurementFrame>,
    factor: Option<NnFactorKind>,
    groundtruth_at_run_time: Vec<String>,
}

/// The run's inputs, checked: camera frames, calibration, at least two IMU samples, a
/// source for the icd/oracle modes and an active fraction in `(0, 1]`.
fn checked_inputs<'a>(
    seq: &'a Sequence,
    cfg: &RunConfig,
    has_source: bool,
) -> Result<(&'a [CameraFrame], &'a CameraCalibration), SlamError> {
    let frames = seq.frames.as_ref().ok_or_else(|| {
        SlamError::Input(format!(
            "sequence {} has no camera frames (features.txt)",
            seq.name
        ))
    })?;
    let camera = seq.camera.as_ref().ok_or_else(|| {
        SlamError::Input(format!("sequence {} has no camera calibration", seq.name))
    })?;
    if seq.imu.len() < 2 {
        return Err(SlamError::Input(format!(
            "sequence {} has fewer than 2 IMU samples",
            seq.name
        )));
    }
    if cfg.mode != Mode::Baseline && !has_source {
        return Err(SlamError::Input(format!(
            "mode {:?} needs a velocity measurement source",
            cfg.mode
        )));
    }
    if !(cfg.nn_active_fraction > 0.0 && cfg.nn_active_fraction <= 1.0) {
        return Err(SlamError::Input(format!(
            "nn_active_fraction = {} must be in (0, 1]",
            cfg.nn_active_fraction
        )));
    }
    Ok((frames, camera))
}

/// Tells the source its active interval and checks that its frame suits the NN factor and
/// the sequence (world-frame measurements need ground-truth rotations for the alignment).
fn prepare_source(
    run: &RunContext<'_>,
    nn_factor: Option<NnFactorKind>,
    source: &mut Option<&mut dyn VelocityMeasurementSource>,
) -> Result<NnSetup, SlamError> {
    let (seq, cfg) = (run.seq, run.cfg);
    if let Some(src) = source.as_mut() {
        src.set_active_interval(run.timeline.nn_active);
    }
    let nn_frame = source.as_ref().map(|s| s.frame());
    let nn_factor = source.as_ref().and(nn_factor);
    if nn_factor == Some(NnFactorKind::PaperVelocity) && nn_frame == Some(MeasurementFrame::Body) {
        return Err(SlamError::Input(
            "the paper's velocity factor takes world-frame displacements; body-frame \
             measurements need the displacement factor"
                .into(),
        ));
    }
    if nn_frame == Some(MeasurementFrame::World) && seq.groundtruth.is_empty() {
        return Err(SlamError::Input(format!(
            "world-frame NN measurements need ground-truth rotations for the Procrustes \
             alignment R_W→SLAM, and {} has none; use body-frame measurements",
            seq.name
        )));
    }
    let mut groundtruth_at_run_time = Vec::new();
    if cfg.init_from_groundtruth {
        groundtruth_at_run_time.push("initial state (--init-from-groundtruth)".to_string());
    }
    if nn_frame == Some(MeasurementFrame::World) {
        groundtruth_at_run_time
            .push("R_W→SLAM: Procrustes on ground-truth rotations (world-frame NN)".to_string());
    }
    if let Some(u) = source.as_ref().and_then(|s| s.groundtruth_use()) {
        groundtruth_at_run_time.push(u);
    }
    Ok(NnSetup {
        frame: nn_frame,
        factor: nn_factor,
        groundtruth_at_run_time,
    })
}

/// Runs the estimator over `seq`. `source` provides NN (or oracle) measurements for the
/// icd/oracle modes.
pub fn run_sequence(
    seq: &Sequence,
    cfg: &RunConfig,
    source: Option<&mut dyn VelocityMeasurementSource>,
) -> Result<RunOutput, SlamError> {
    let wall = Instant::now();
    let (frames, camera) = checked_inputs(seq, cfg, source.is_some())?;
    let mut ecfg = estimator_config(cfg, seq, camera);
    let imu = CleanImu::of(seq)?;
    let run = RunContext {
        seq,
        cfg,
        frames,
        camera,
        ext: Extrinsics::from_isometry(&camera.imu_from_cam()),
        timeline: Timeline::new(cfg, &imu, camera),
    };
    let mut source = if cfg.mode == Mode::Baseline {
        None
    } else {
        source
    };
    let setup = prepare_source(&run, ecfg.nn.map(|n| n.factor), &mut source)?;
    // Roll, pitch and velocity come from the initializer: let the window correct them. The
    // same prior starts the window at every re-initialization.
    let vi_prior = ecfg.rough_prior_sigma();
    if !cfg.init_from_groundtruth {
        (ecfg.initial_prior_sigma, ecfg.initial_tilt_sigma) = vi_prior;
    }
    let mut est = Estimator::new(ecfg, run.ext);
    let mut start = init::start_window(&run, &imu.samples, &est.config)?;
    imu.prime_history(&mut est, start.state.t);
    est.initialize(start.state, &start.imu_at)?;
    let mut window = WindowRun::new(
        &run,
        &start.state,
        &setup,
        (&imu.samples, imu.rejected, imu.saturated),
        vi_prior,
    );
    for frame in &frames[start.frame_idx + 1..] {
        let step = window.step(&run, &mut est, &mut start.cursor, &mut source, frame)?;
        if step == Step::End {
            break;
        }
    }
    Ok(window.finish(&run, &est, setup, start.summary, wall))
}

#[cfg(test)]
mod tests {
    use super::init::align_to_estimate;
    use super::*;
    use crate::estimator::NnFactorConfig;
    use crate::measurement::OracleVelocitySource;
    use crate::state::FrameState;
    use crate::synthetic::{SimulatedImu, analytic_sequence};
    use nalgebra::{UnitQuaternion, Vector3};

    /// The re-initialization's gauge: the initializer's world differs from the estimate's by a
    /// yaw and a translation. The aligned state must take position and yaw from the estimate and
    /// roll, pitch, velocity and biases from the initializer. Here the initializer has the true
    /// attitude in a world turned by −2.5 rad, the estimate a 0.15-rad tilt error (about a
    /// horizontal axis, so no yaw error) and wrong velocity and biases: the result is the true
    /// state. Also with the body x axis 4° from vertical, where differences of Euler yaws would
    /// amplify the tilt error by ≈ 1 / sin 4°.
    #[test]
    fn reinitialized_state_keeps_the_gauge_of_the_estimate() {
        let world = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -2.5);
        let tilt = UnitQuaternion::from_axis_angle(
            &nalgebra::Unit::new_normalize(Vector3::new(0.6, 0.8, 0.0)),
            0.15,
        );
        for pitch in [-0.2, 1.5] {
            let q_true = UnitQuaternion::from_euler_angles(0.3, pitch, 1.0);
            let v_true = Vector3::new(2.0, -1.0, 0.5);
            let init = FrameState {
                t: 4.0,
                p: Vector3::new(-3.0, 1.0, 0.2),
                q: world * q_true,
                v: world * v_true,
                ba: Vector3::new(0.1, -0.2, 0.05),
                bg: Vector3::new(0.01, 0.0, -0.02),
            };
            let estimate = FrameState {
                t: 4.0,
                p: Vector3::new(5.0, 6.0, 7.0),
                q: tilt * q_true,
                v: Vector3::new(9.0, 0.0, 0.0),
                ba: Vector3::repeat(2.0),
                bg: Vector3::repeat(0.5),
            };
            let a = align_to_estimate(&init, &estimate);
            assert_eq!(a.t, estimate.t);
            assert_eq!(a.p, estimate.p);
            let dq = a.q.angle_to(&q_true);
            assert!(dq < 1e-9, "pitch {pitch}: attitude {dq} rad off");
            assert!(
                (a.v - v_true).norm() < 1e-9,
                "pitch {pitch}: {}",
                a.v - v_true
            );
            assert_eq!((a.ba, a.bg), (init.ba, init.bg));
        }
    }

    #[test]
    fn noise_free_sequence_ape_is_tiny() {
        let seq = analytic_sequence(8.0, SimulatedImu::NoiseFree, 0.0, 1);
        let out = run_sequence(&seq, &deterministic(RunConfig::new(Mode::Baseline)), None).unwrap();
        let a = out.summary.ape.unwrap();
        eprintln!(
            "noise-free APE {a:?}, {} ms median step",
            out.summary.optimize_ms_median
        );
        assert!(a.mean <= 0.05, "{a:?}");
        assert_eq!(out.summary.failures, 0);
        assert_eq!(out.trajectory.len(), out.summary.frames + 1);
    }

    /// Noisy IMU (with bias) and 1-px-like pixel noise, a 3-s blackout: the oracle velocity
    /// factor keeps the error lower than the baseline.
    #[test]
    fn oracle_beats_baseline_through_a_blackout() {
        let seq = analytic_sequence(10.0, SimulatedImu::Noisy, 1.0 / 300.0, 2);
        let mut cfg = deterministic(RunConfig::new(Mode::Baseline));
        cfg.blackout = Some((4.0, 7.0));
        let base = run_sequence(&seq, &cfg, None).unwrap().summary.ape.unwrap();
        let mut ocfg = deterministic(RunConfig::new(Mode::Oracle));
        ocfg.estimator.nn = Some(NnFactorConfig::paper());
        ocfg.blackout = cfg.blackout;
        let mut oracle = OracleVelocitySource::new(&seq.groundtruth, 1.0, 0.1, 3);
        let orc = run_sequence(&seq, &ocfg, Some(&mut oracle))
            .unwrap()
            .summary
            .ape
            .unwrap();
        eprintln!("blackout: baseline {base:?}\noracle {orc:?}");
        assert!(orc.mean < base.mean, "oracle {orc:?} vs baseline {base:?}");
    }

    /// Without ground truth: the closed-form initializer starts the window; SE(3)-aligned APE
    /// stays small on noise-free data and reasonable with IMU and pixel noise.
    #[test]
    fn runs_without_groundtruth_initialization() {
        let seq = analytic_sequence(8.0, SimulatedImu::NoiseFree, 0.0, 6);
        let mut cfg = deterministic(RunConfig::new(Mode::Baseline));
        cfg.init_from_groundtruth = false;
        let out = run_sequence(&seq, &cfg, None).unwrap();
        let a = out.summary.ape.unwrap();
        eprintln!(
            "VI init, noise-free: {a:?}, first estimate at {:.2} s",
            out.trajectory[0].t_s
        );
        assert!(a.mean < 0.05, "{a:?}");
        assert!(out.trajectory[0].t_s < 2.0);
        let noisy = analytic_sequence(8.0, SimulatedImu::Noisy, 1.0 / 300.0, 7);
        let out = run_sequence(&noisy, &cfg, None).unwrap();
        let a = out.summary.ape.unwrap();
        eprintln!("VI init, noisy: {a:?}");
        assert!(a.mean < 0.2, "{a:?}");
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let mut seq = analytic_sequence(1.0, SimulatedImu::NoiseFree, 0.0, 1);
        seq.frames = None;
        assert!(run_sequence(&seq, &RunConfig::new(Mode::Baseline), None).is_err());
        let seq = analytic_sequence(1.0, SimulatedImu::NoiseFree, 0.0, 1);
        assert!(run_sequence(&seq, &RunConfig::new(Mode::Oracle), None).is_err());
        // Too short for the initializer to see enough motion: an error, not a panic.
        let short = analytic_sequence(0.5, SimulatedImu::NoiseFree, 0.0, 1);
        let mut cfg = RunConfig::new(Mode::Baseline);
        cfg.init_from_groundtruth = false;
        assert!(run_sequence(&short, &cfg, None).is_err());
        // NaN IMU samples and a NaN feature are skipped, not integrated.
        let mut corrupt = analytic_sequence(3.0, SimulatedImu::NoiseFree, 0.0, 1);
        for k in (500..2500).step_by(97) {
            corrupt.imu[k].acc_m_s2.x = f64::NAN;
        }
        corrupt.frames.as_mut().unwrap()[20].features[0].x = f64::NAN;
        let out = run_sequence(
            &corrupt,
            &deterministic(RunConfig::new(Mode::Baseline)),
            None,
        )
        .unwrap();
        assert!(
            out.summary.imu_samples_rejected >= 20,
            "{}",
            out.summary.imu_samples_rejected
        );
        assert!(
            out.trajectory
                .iter()
                .all(|p| p.position_m.iter().all(|x| x.is_finite()))
        );
        assert!(out.summary.ape.unwrap().mean < 0.05);
        let mut no_imu = seq.clone();
        no_imu.imu.truncate(1);
        assert!(run_sequence(&no_imu, &RunConfig::new(Mode::Baseline), None).is_err());
    }
}
