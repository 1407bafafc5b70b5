//! Sensor faults on the workspace simulator's data (built-in indoor_forward_3, realistic
//! sensors, 25 s): a 5-s IMU gap is a fault — frames inside it skipped, the window
//! re-initialized from the frames after it within 3 s, said so in the summary — and a
//! divergence is never written: with the bound set below the flight's extent, no written
//! position leaves it.

mod common;

use icd_slam::runner::{Mode, RunConfig, deterministic, run_sequence};

fn baseline() -> RunConfig {
    deterministic(RunConfig::new(Mode::Baseline))
}

#[test]
fn a_five_second_imu_gap_is_a_fault_the_window_recovers_from() {
    let mut seq = common::simulated_indoor_forward_3("faults-gap", false, 25.0);
    let t0 = seq.imu[0].t_s;
    let (a, b) = (t0 + 10.0, t0 + 15.0);
    seq.imu.retain(|s| s.t_s < a || s.t_s >= b);
    let out = run_sequence(&seq, &baseline(), None).unwrap();
    let s = &out.summary;
    eprintln!(
        "faults {:?}; frames without IMU {}, withheld {}, reinitialized at {:?}",
        s.faults, s.frames_without_imu, s.frames_withheld, s.reinitialized_at_s
    );
    let gap = s
        .faults
        .iter()
        .find(|f| f.kind == "imu_gap")
        .expect("the gap is reported");
    assert!((gap.t_s - 10.0).abs() < 0.01, "{gap:?}");
    assert!(gap.detail.contains("no IMU samples for 5.0"), "{gap:?}");
    let recovered = gap.recovered_after_s.expect("re-initialized after the gap");
    assert!(
        recovered <= 3.0,
        "re-initialized {recovered} s after the gap"
    );
    // 30 Hz × 5 s of frames have no IMU: skipped, not integrated.
    assert!((145..=151).contains(&s.frames_without_imu), "{s:?}");
    // Nothing is written inside the gap or before the re-initialization, and the track goes on
    // after it.
    let t_recovered = b + recovered;
    assert!(
        out.trajectory
            .iter()
            .all(|p| p.t_s <= a + 0.04 || p.t_s >= t_recovered - 1e-6)
    );
    let after: Vec<_> = out.trajectory.iter().filter(|p| p.t_s > b).collect();
    assert!(after.len() > 150, "{} poses after the gap", after.len());
    // Tracking again: the poses after the gap follow the ground truth's motion (SE(3)-aligned
    // on that stretch alone).
    let stretch: Vec<_> = after.iter().map(|p| **p).collect();
    let ape = icd_slam::ape::ape(&stretch, &seq.groundtruth).expect("overlaps");
    eprintln!("APE after the gap (aligned alone): {:.3} m", ape.mean);
    assert!(ape.mean < 1.0, "{ape:?}");
}

#[test]
fn a_diverging_estimate_is_never_written() {
    let seq = common::simulated_indoor_forward_3("faults-bound", false, 20.0);
    let mut cfg = baseline();
    // The lap leaves a 3-m ball around its start: every frame past it counts as diverged.
    cfg.divergence_bound_m = 3.0;
    let out = run_sequence(&seq, &cfg, None).unwrap();
    let s = &out.summary;
    let origin = out.trajectory[0].position_m;
    let far = out
        .trajectory
        .iter()
        .map(|p| (p.position_m - origin).norm())
        .fold(0.0, f64::max);
    assert!(far <= 3.0, "a written position {far} m from the first");
    assert!(
        s.faults.iter().any(|f| f.kind == "divergence") && s.frames_withheld > 0,
        "{:?}, withheld {}",
        s.faults,
        s.frames_withheld
    );
    // With the default bound (1 km) the same run has no fault.
    let out = run_sequence(&seq, &baseline(), None).unwrap();
    assert!(out.summary.faults.is_empty(), "{:?}", out.summary.faults);
    assert_eq!(out.summary.frames_withheld, 0);
}
