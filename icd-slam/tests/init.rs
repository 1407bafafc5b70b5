//! Initialization without ground truth on the workspace simulator's data (icd-data `synth`,
//! built-in racing lap of indoor_forward_3, SIMULATED): the closed form + gyroscope-bias
//! estimation + bundle adjustment must start the window close to the truth on the realistic
//! default simulation, and exactly on the noise-free one. The truth is the simulator's ground
//! truth (pose interpolated, velocity by central differences of the 500-Hz poses).

mod common;

use icd_data::{Sequence, interpolate_pose};
use icd_slam::runner::{InitSummary, Mode, RunConfig, deterministic, run_sequence};
use nalgebra::{UnitQuaternion, Vector3};

fn simulated(ideal: bool, seconds: f64) -> Sequence {
    common::simulated_indoor_forward_3("init", ideal, seconds)
}

/// Initializes (and runs to the end of the stretch); returns the initializer's summary, the
/// tilt error (angle between estimated and true "up" in the body frame) \[rad\] and the
/// body-frame velocity error \[m/s\] at the initial frame.
fn init_errors(seq: &Sequence) -> (InitSummary, f64, f64) {
    let mut cfg = deterministic(RunConfig::new(Mode::Baseline));
    cfg.init_from_groundtruth = false;
    let out = run_sequence(seq, &cfg, None).unwrap();
    let init = out
        .summary
        .init
        .clone()
        .expect("initialized without ground truth");
    let first = out.trajectory[0];
    assert!((first.t_s - init.t_s).abs() < 1e-12);
    let truth = interpolate_pose(&seq.groundtruth, init.t_s).unwrap();
    let h = 0.005;
    let (a, b) = (
        interpolate_pose(&seq.groundtruth, init.t_s - h).unwrap(),
        interpolate_pose(&seq.groundtruth, init.t_s + h).unwrap(),
    );
    let v_true = (b.position_m - a.position_m) / (2.0 * h);
    let up = |q: &UnitQuaternion<f64>| q.inverse() * Vector3::z();
    let tilt = up(&first.orientation).angle(&up(&truth.orientation));
    let v_est = Vector3::from(init.velocity_m_s);
    let v_err = (first.orientation.inverse() * v_est - truth.orientation.inverse() * v_true).norm();
    eprintln!(
        "init at {:.2} s after {} attempts: tilt error {tilt:.4} rad, velocity error {v_err:.3} m/s, {init:?}",
        init.t_s, init.attempts
    );
    (init, tilt, v_err)
}

/// Realistic default simulation (0.5-px noise, 1 % outliers, turn-on biases, scale and
/// misalignment, vibration). Measured: tilt 0.023 rad, velocity 0.36 m/s, gyro bias
/// (−0.005, −0.008, 0.068) vs the simulator's turn-on (−0.013, −0.012, 0.056) rad/s; without
/// the refinement and with a 1-s buffer (the previous initializer) 0.32 rad and 7.6 m/s.
#[test]
fn initializes_on_the_realistic_simulation() {
    let seq = simulated(false, 3.6);
    let (init, tilt, v_err) = init_errors(&seq);
    assert!(tilt < 0.05, "tilt error {tilt} rad");
    assert!(v_err < 0.6, "velocity error {v_err} m/s");
    assert!((init.linear_gravity_norm_m_s2 - 9.81).abs() < 0.5);
    // The simulator's turn-on gyro bias of this sequence is (−0.0126, −0.0123, 0.0562) rad/s
    // (sim.json), seen through a gyro matrix with 1–2 % scale/misalignment.
    let bg = Vector3::from(init.gyro_bias_rad_s);
    assert!(
        (bg - Vector3::new(-0.0126, -0.0123, 0.0562)).norm() < 0.03,
        "gyro bias {bg:?}"
    );
    assert!(init.reprojection_rms_px < 2.0, "{init:?}");
}

/// Noise-free (`--ideal`) simulation: the initializer is exact up to integration error.
#[test]
fn initializes_exactly_on_the_noise_free_simulation() {
    let seq = simulated(true, 3.0);
    let (init, tilt, v_err) = init_errors(&seq);
    assert!(tilt < 1e-3, "tilt error {tilt} rad");
    assert!(v_err < 1e-2, "velocity error {v_err} m/s");
    assert!(
        Vector3::from(init.gyro_bias_rad_s).norm() < 1e-3,
        "{init:?}"
    );
    assert!(init.reprojection_rms_px < 0.05, "{init:?}");
}
