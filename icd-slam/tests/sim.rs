//! The checks on the workspace simulator's data (icd-data `synth`, built-in racing lap
//! of indoor_forward_3, truncated to keep the test short): noise-free APE, and oracle versus
//! baseline with and without a 5-s blackout on realistic sensors.

mod common;

use icd_data::Sequence;
use icd_slam::factors::nn_velocity::{OracleVelocitySource, VelocityMeasurementSource};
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
