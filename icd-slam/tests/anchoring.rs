//! The paper's NN position track through the runner: on the noise-free analytic sequence with
//! an exact-displacement oracle (σ = 0, so no velocity factor enters and the estimate is the
//! baseline's), the recorded track follows the ground truth, the first 10 samples are anchored
//! to SLAM and the rest to the track, one sample per NN measurement; `Off` records nothing.

use icd_slam::measurement::{
    DisplacementMeasurement, OracleKind, OracleVelocitySource, VelocityMeasurementSource,
};
use icd_slam::runner::{Mode, NnAnchoring, RunConfig, deterministic, run_sequence};
use icd_slam::synthetic::{SimulatedImu, analytic_sequence};

/// Keeps the times of the measurements the runner received.
struct Logged {
    inner: OracleVelocitySource,
    times: Vec<f64>,
}

impl VelocityMeasurementSource for Logged {
    fn measurement(&mut self, t_end: f64) -> Option<DisplacementMeasurement> {
        let m = self.inner.measurement(t_end);
        if m.is_some() {
            self.times.push(t_end);
        }
        m
    }
    fn set_active_interval(&mut self, active: (f64, f64)) {
        self.inner.set_active_interval(active);
    }
}

#[test]
fn runner_records_the_anchored_track() {
    let seq = analytic_sequence(8.0, SimulatedImu::NoiseFree, 0.0, 1);
    let cfg = deterministic(RunConfig::new(Mode::Oracle));
    let mut oracle = OracleVelocitySource::new(&seq.groundtruth, 1.0, 0.0, 1);
    oracle.kind = OracleKind::Displacement;
    let mut logged = Logged {
        inner: oracle,
        times: Vec::new(),
    };
    let out = run_sequence(&seq, &cfg, Some(&mut logged)).unwrap();
    let s = &out.summary;
    eprintln!(
        "estimate {:?}\nNN track {:?}, {} samples of {} measurements",
        s.ape,
        s.nn_track_ape,
        out.nn_trajectory.len(),
        s.nn_measurements
    );
    assert!(s.nn_measurements > 40, "{}", s.nn_measurements);
    assert_eq!(logged.times.len(), s.nn_measurements);
    // A measurement whose anchor time (t − 1 s) precedes the first published estimate has no
    // SLAM anchor and is dropped; every other one gives a track sample at its time.
    let t0 = out.trajectory[0].t_s;
    let anchored: Vec<f64> = logged
        .times
        .iter()
        .copied()
        .filter(|t| t - 1.0 >= t0)
        .collect();
    assert!(
        anchored.len() < logged.times.len(),
        "the first measurements come before t0 + 1 s here"
    );
    assert_eq!(
        out.nn_trajectory.iter().map(|p| p.t_s).collect::<Vec<_>>(),
        anchored
    );
    assert_eq!(s.nn_track_slam_anchored, 10);
    assert_eq!(s.nn_track_nn_anchored, anchored.len() - 10);
    // Unaligned error against the true positions (the estimate starts from ground truth, so
    // the SLAM and ground-truth worlds coincide up to the tiny estimation error).
    for p in &out.nn_trajectory {
        let g = icd_data::interpolate_pose(&seq.groundtruth, p.t_s).unwrap();
        assert!(
            (p.position_m - g.position_m).norm() < 0.01,
            "t = {}: {} vs {}",
            p.t_s,
            p.position_m,
            g.position_m
        );
    }
    assert!(s.nn_track_ape.unwrap().mean < 0.005);

    let mut off = cfg.clone();
    off.nn_anchoring = NnAnchoring::Off;
    let mut oracle = OracleVelocitySource::new(&seq.groundtruth, 1.0, 0.0, 1);
    oracle.kind = OracleKind::Displacement;
    let out_off = run_sequence(&seq, &off, Some(&mut oracle)).unwrap();
    assert!(out_off.nn_trajectory.is_empty());
    assert!(out_off.summary.nn_track_ape.is_none());
    // Recording does not change the estimate.
    assert_eq!(out_off.trajectory, out.trajectory);
}
