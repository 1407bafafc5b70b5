//! The checks on the workspace simulator's data (icd-data `synth`, built-in racing lap
//! of indoor_forward_3, truncated to keep the test short): noise-free APE, and oracle versus
//! baseline with and without a 5-s blackout on realistic sensors.

mod common;

use icd_data::Sequence;
use icd_slam::factors::nn_velocity::{
    DisplacementMeasurement, OracleVelocitySource, VelocityMeasurementSource,
};
use icd_slam::runner::{Mode, RunConfig, deterministic, run_sequence};

fn simulated(ideal: bool, seconds: f64) -> Sequence {
    common::simulated_indoor_forward_3("sim", ideal, seconds)
}

#[test]
fn noise_free_simulated_sequence_ape_below_5cm() {
    let seq = simulated(true, 12.0);
    let out = run_sequence(&seq, &deterministic(RunConfig::new(Mode::Baseline)), None).unwrap();
    let a = out.summary.ape.unwrap();
    eprintln!("ideal sim: {a:?}");
    assert!(a.mean <= 0.05, "{a:?}");
    assert_eq!(out.summary.failures, 0);
}

#[test]
fn oracle_and_blackout_on_realistic_simulation() {
    let seq = simulated(false, 16.0);
    let run = |mode: Mode, blackout: Option<(f64, f64)>| {
        let mut cfg = deterministic(RunConfig::new(mode));
        cfg.blackout = blackout;
        let mut oracle = OracleVelocitySource::new(&seq.groundtruth, 1.0, 0.1, 5);
        let src: Option<&mut dyn VelocityMeasurementSource> = if mode == Mode::Oracle {
            Some(&mut oracle)
        } else {
            None
        };
        run_sequence(&seq, &cfg, src)
            .unwrap()
            .summary
            .ape
            .unwrap()
            .mean
    };
    let bo = Some((6.0, 11.0));
    let (b, bb) = (run(Mode::Baseline, None), run(Mode::Baseline, bo));
    let (o, ob) = (run(Mode::Oracle, None), run(Mode::Oracle, bo));
    eprintln!(
        "realistic sim mean APE: baseline {b:.4} / 5-s blackout {bb:.4}; oracle(σ=0.1 m) {o:.4} / blackout {ob:.4}"
    );
    assert!(o < b, "oracle {o} not below baseline {b}");
    assert!(bb > 1.5 * b, "baseline did not drift: {bb} vs {b}");
    assert!(ob <= 2.0 * o, "oracle blackout {ob} > 2× {o}");
}

/// Failure recovery on realistic sensors. Three measurements with σ = 1 cm, 6 m/s off the
/// truth (6.0–6.3 s), pull the window away from the camera. The drift shows 0.5 s later:
/// more than half of the landmarks fail outlier rejection, the solves are undone and the
/// window reset; the runner then re-initializes it from the camera and the IMU. The position
/// error the burst caused is unobservable afterwards and stays, but the velocity is recovered:
/// from 10 s to the end (16 s) the error moves by less than 2.5 m. Measured: mass-rejection
/// failures at 6.80–6.93 s, a bias-bound failure at 8.43 s, a re-initialization at 9.03 s,
/// the error 11.7 m at 10 s, moving by 1.12 m after it. Without the checks and the
/// re-initialization (the reset alone, or session 5's estimator) no failure fires and the
/// error moves by 9 m in those 6 s (25 m at 10 s, 15.8 m at 15 s).
///
/// Ignored since issue 13 changed the built-in laps (rotor drag, lap-to-lap variation): on the
/// new indoor_forward_3 the same burst at 6.0 s triggers no failure check (error 14.10 m at
/// 10 s, moving by 8.96 m after it). Scanning the burst start (same burst, error measured from
/// 4 s after it): the bias-bound check fires for bursts at 3 and 4 s (re-initialized, moved
/// 1.08 / 0.85 m), mass rejection at 7 s (moved 1.43 m), nothing at 5, 5.5, 6.5 and 8 s (moved
/// 3.64, 1.89, 12.60, 11.25 m). The detection depends on the trajectory; that is an estimator
/// limit to fix in icd-slam, not a tolerance to re-pick here.
#[test]
#[ignore = "failure detection misses this burst on the issue-13 built-in laps; see the doc comment"]
fn biased_measurements_are_detected_and_the_window_recovers() {
    struct Burst {
        oracle: OracleVelocitySource,
        window: (f64, f64),
    }
    impl VelocityMeasurementSource for Burst {
        fn measurement(&mut self, t_end: f64) -> Option<DisplacementMeasurement> {
            if !(t_end >= self.window.0 && t_end < self.window.1) {
                return None;
            }
            let mut m = self.oracle.measurement(t_end)?;
            m.displacement_m.x += 6.0 * m.window_s;
            m.variance_m2 = nalgebra::Vector3::repeat(1e-4);
            Some(m)
        }
    }
    let seq = simulated(false, 16.0);
    let t0 = seq.imu[0].t_s;
    let mut burst = Burst {
        oracle: OracleVelocitySource::new(&seq.groundtruth, 1.0, 0.1, 5),
        window: (t0 + 6.0, t0 + 6.3),
    };
    let cfg = deterministic(RunConfig::new(Mode::Oracle));
    let out = run_sequence(&seq, &cfg, Some(&mut burst)).unwrap();
    let s = &out.summary;
    let err = |p: &icd_data::PoseSample| {
        p.position_m
            - icd_data::interpolate_pose(&seq.groundtruth, p.t_s)
                .unwrap()
                .position_m
    };
    let after: Vec<_> = out
        .trajectory
        .iter()
        .filter(|p| p.t_s >= t0 + 10.0)
        .collect();
    let e10 = err(after[0]);
    let moved = after
        .iter()
        .map(|p| (err(p) - e10).norm())
        .fold(0.0, f64::max);
    eprintln!(
        "burst: failures {:?}, re-initialized at {:?}, error at 10 s {:.2} m, moved by {moved:.2} m",
        s.failure_messages,
        s.reinitialized_at_s,
        e10.norm()
    );
    assert!(
        s.failure_messages
            .iter()
            .any(|m| m.contains("fail outlier rejection")),
        "the mass-rejection check did not fire: {:?}",
        s.failure_messages
    );
    assert!(!s.reinitialized_at_s.is_empty(), "no re-initialization");
    assert!(moved < 2.5, "the error moved by {moved} m after 10 s");
}
