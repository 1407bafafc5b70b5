//! Windows against an analytic trajectory p(t) = [sin t, t², 0] (ground truth at 500 Hz, IMU at
//! 1 kHz with channel values that encode their own channel and time), hand-counted window
//! numbers, boundaries, the inference window rule and normalisation statistics.

use icd_data::dataset::Dataset;
use icd_data::split::{DatasetSplit, Role, SequenceSplit, SplitSpec, TimeRange};
use icd_data::windows::{NormalizationStats, WindowConfig, build_windows, window_ending_at};
use icd_data::{ImuSample, PoseSample, Sequence};
use nalgebra::{UnitQuaternion, Vector3};

fn p(t: f64) -> Vector3<f64> {
    Vector3::new(t.sin(), t * t, 0.0)
}

/// IMU samples whose values say which channel they are: acc = (t, 2t, 3t), gyro = (−t, 10+t, 0.5).
fn imu_sample(t: f64) -> ImuSample {
    ImuSample {
        t_s: t,
        acc_m_s2: Vector3::new(t, 2.0 * t, 3.0 * t),
        gyro_rad_s: Vector3::new(-t, 10.0 + t, 0.5),
    }
}

fn analytic_sequence(name: &str, imu_hz: f64, seconds: f64) -> Sequence {
    let n_imu = (seconds * imu_hz).round() as usize;
    let n_gt = (seconds * 500.0).round() as usize;
    Sequence {
        name: name.into(),
        imu: (0..=n_imu).map(|i| imu_sample(i as f64 / imu_hz)).collect(),
        groundtruth: (0..=n_gt)
            .map(|i| {
                let t = i as f64 / 500.0;
                PoseSample {
                    t_s: t,
                    position_m: p(t),
                    orientation: UnitQuaternion::from_euler_angles(0.0, 0.0, 0.1 * t),
                }
            })
            .collect(),
        ..Default::default()
    }
}

fn dataset(seqs: Vec<Sequence>) -> Dataset {
    Dataset {
        root: "mem".into(),
        sequences: seqs,
    }
}

fn split(name: &str, ranges: &[(f64, f64, Role)]) -> SequenceSplit {
    SequenceSplit {
        name: name.into(),
        span_s: (ranges[0].0, ranges.last().unwrap().1),
        ranges: ranges
            .iter()
            .map(|&(start_s, end_s, role)| TimeRange {
                start_s,
                end_s,
                role,
            })
            .collect(),
    }
}

#[test]
fn targets_match_the_analytic_trajectory() {
    let ds = dataset(vec![analytic_sequence("a", 1000.0, 10.0)]);
    let sp = DatasetSplit {
        sequences: vec![split(
            "a",
            &[(0.0, 7.0, Role::Train), (7.0, 10.0, Role::Test)],
        )],
    };
    let set = build_windows(&ds, &sp, &WindowConfig::default()).unwrap();
    assert_eq!(set.samples, 1000);
    assert!((set.rate_hz - 1000.0).abs() < 1e-6);
    let t_ = 1000;
    for w in set.train.iter().chain(&set.validation).chain(&set.test) {
        let (t0, t1) = (w.t_start_s, w.t_end_s);
        assert_eq!(w.imu.len(), 6 * t_);
        assert_eq!(w.velocities_m_s.len(), 3 * t_ / 2);
        // Channel-major, accelerometer first.
        for k in [0, 1, 499, 999] {
            let tk = t0 + k as f64 / 1000.0;
            let ch = |c: usize| w.imu[c * t_ + k] as f64;
            let tol = 1e-5 * (1.0 + tk);
            assert!(
                (ch(0) - tk).abs() < tol
                    && (ch(1) - 2.0 * tk).abs() < tol
                    && (ch(2) - 3.0 * tk).abs() < tol
            );
            assert!(
                (ch(3) + tk).abs() < tol
                    && (ch(4) - 10.0 - tk).abs() < tol
                    && (ch(5) - 0.5).abs() < 1e-7
            );
        }
        // Displacement = p(t1) − p(t0) analytically.
        let d = p(t1) - p(t0);
        for i in 0..3 {
            assert!(
                (w.displacement_m[i] as f64 - d[i]).abs() < 1e-4,
                "{t0}: {:?} vs {d}",
                w.displacement_m
            );
        }
        // Σ v_k Δt = displacement, and each v_k is the analytic mean velocity of its sub-interval.
        let dt = 1.0 / 500.0;
        let mut sum = [0.0f64; 3];
        for k in 0..t_ / 2 {
            let (a, b) = (t0 + k as f64 * dt, t0 + (k + 1) as f64 * dt);
            let v_true = (p(b) - p(a)) / dt;
            for i in 0..3 {
                let v = w.velocities_m_s[3 * k + i] as f64;
                sum[i] += v * dt;
                assert!(
                    (v - v_true[i]).abs() < 1e-3,
                    "window {t0} step {k} axis {i}: {v} vs {}",
                    v_true[i]
                );
            }
        }
        for i in 0..3 {
            assert!(
                (sum[i] - w.displacement_m[i] as f64).abs() < 1e-4,
                "{sum:?} vs {:?}",
                w.displacement_m
            );
        }
        // Start orientation: yaw 0.1 t0 as xyzw.
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.1 * t0);
        let o = w.start_orientation;
        assert!((o[2] as f64 - q.k).abs() < 1e-6 && (o[3] as f64 - q.w).abs() < 1e-6);
    }
}

#[test]
fn window_counts_match_hand_arithmetic_and_respect_boundaries() {
    let ds = dataset(vec![analytic_sequence("a", 1000.0, 10.0)]);
    let ranges = [(0.0, 7.0, Role::Train), (7.0, 10.0, Role::Test)];
    let sp = DatasetSplit {
        sequences: vec![split("a", &ranges)],
    };
    let cfg = WindowConfig {
        validation_fraction: 0.25,
        ..Default::default()
    };
    let set = build_windows(&ds, &sp, &cfg).unwrap();
    // Train [0, 5.25]: starts 0, 0.2, …, 4.2 (4.2 + 1 ≤ 5.25 < 4.4 + 1) → 22 windows.
    // Validation = last 25 % of the train range, [5.25, 7]: starts 5.25 … 5.85 → 4 windows.
    // Test [7, 10] at 1 Hz: starts 7, 8, 9 (the last ends exactly at the final GT sample) → 3.
    assert_eq!(
        (set.train.len(), set.validation.len(), set.test.len()),
        (22, 4, 3)
    );
    assert!((set.train[21].t_start_s - 4.2).abs() < 1e-9);
    assert!((set.validation[0].t_start_s - 5.25).abs() < 1e-9);
    assert!((set.test[2].t_end_s - 10.0).abs() < 1e-9);
    let inside = |w: &icd_data::windows::ImuWindow, a: f64, b: f64| {
        w.t_start_s >= a - 1e-9 && w.t_end_s <= b + 1e-9
    };
    assert!(set.train.iter().all(|w| inside(w, 0.0, 5.25)));
    assert!(set.validation.iter().all(|w| inside(w, 5.25, 7.0)));
    assert!(set.test.iter().all(|w| inside(w, 7.0, 10.0)));

    let d = icd_data::windows::effective_durations(&sp, &cfg);
    assert!(
        (d.train_s - 5.25).abs() < 1e-12 && (d.validation_s - 1.75).abs() < 1e-12,
        "{d:?}"
    );
    assert_eq!((d.test_s, d.total_s), (3.0, 10.0));
    // The ranges those windows come from, as with_validation_holdout reports them.
    let held = icd_data::windows::with_validation_holdout(&sp, &cfg);
    let r: Vec<(f64, f64, Role)> = held.sequences[0]
        .ranges
        .iter()
        .map(|r| (r.start_s, r.end_s, r.role))
        .collect();
    assert_eq!(
        r,
        [
            (0.0, 5.25, Role::Train),
            (5.25, 7.0, Role::Validation),
            (7.0, 10.0, Role::Test)
        ]
    );

    // Explicit validation ranges replace the hold-out: train [0,5] → 21, validation [5,7] → 6.
    let sp = DatasetSplit {
        sequences: vec![split(
            "a",
            &[
                (0.0, 5.0, Role::Train),
                (5.0, 7.0, Role::Validation),
                (7.0, 10.0, Role::Test),
            ],
        )],
    };
    let set = build_windows(&ds, &sp, &cfg).unwrap();
    assert_eq!(
        (set.train.len(), set.validation.len(), set.test.len()),
        (21, 6, 3)
    );
    assert_eq!(icd_data::windows::with_validation_holdout(&sp, &cfg), sp);
    let d = icd_data::windows::effective_durations(&sp, &cfg);
    assert_eq!(
        (d.train_s, d.validation_s),
        (5.0, 2.0),
        "the split's own validation"
    );
}

#[test]
fn t_follows_the_imu_rate_and_must_be_shared_and_even() {
    let ds = dataset(vec![analytic_sequence("b200", 200.0, 4.0)]);
    let sp = DatasetSplit {
        sequences: vec![split("b200", &[(0.0, 4.0, Role::Train)])],
    };
    let set = build_windows(
        &ds,
        &sp,
        &WindowConfig {
            validation_fraction: 0.0,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(set.samples, 200);
    assert_eq!(set.train.len(), 16); // starts 0 … 3.0 in 0.2 s steps
    assert_eq!(set.train[0].velocities_m_s.len(), 300);

    let ds = dataset(vec![
        analytic_sequence("a1000", 1000.0, 4.0),
        analytic_sequence("b200", 200.0, 4.0),
    ]);
    let sp = DatasetSplit {
        sequences: vec![
            split("a1000", &[(0.0, 4.0, Role::Train)]),
            split("b200", &[(0.0, 4.0, Role::Train)]),
        ],
    };
    let e = build_windows(&ds, &sp, &WindowConfig::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("sequence b200 has T = 200") && e.contains("a1000 has T = 1000"),
        "{e}"
    );

    let ds = dataset(vec![analytic_sequence("a", 1000.0, 4.0)]);
    let sp = DatasetSplit {
        sequences: vec![split("a", &[(0.0, 4.0, Role::Train)])],
    };
    let e = build_windows(
        &ds,
        &sp,
        &WindowConfig {
            window_s: 0.999,
            ..Default::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("999 samples") && e.contains("even"), "{e}");
    let e = build_windows(
        &ds,
        &sp,
        &WindowConfig {
            validation_fraction: 1.0,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("validation_fraction"));
}

#[test]
fn a_gap_inside_a_window_drops_it() {
    let mut seq = analytic_sequence("a", 1000.0, 3.0);
    // Remove 1.5005 s … 1.5045 s (5 samples): windows containing the hole are skipped.
    seq.imu.retain(|s| !(s.t_s > 1.5 && s.t_s < 1.5055));
    let ds = dataset(vec![seq]);
    let sp = DatasetSplit {
        sequences: vec![split("a", &[(0.0, 3.0, Role::Train)])],
    };
    let cfg = WindowConfig {
        validation_fraction: 0.0,
        ..Default::default()
    };
    let set = build_windows(&ds, &sp, &cfg).unwrap();
    // Starts 0 … 2.0 (11); those at 0.6 … 1.4 contain the hole (1.6 starts after it) → 6 kept.
    let starts: Vec<f64> = set
        .train
        .iter()
        .map(|w| (w.t_start_s * 10.0).round() / 10.0)
        .collect();
    assert_eq!(starts, [0.0, 0.2, 0.4, 1.6, 1.8, 2.0]);
}

#[test]
fn inference_window_uses_the_training_sample_rule() {
    let seq = analytic_sequence("a", 1000.0, 10.0);
    assert_eq!(icd_data::windows::samples_for(&seq, 1.0).unwrap(), 1000);
    assert_eq!(icd_data::windows::samples_for(&seq, 0.5).unwrap(), 500);
    let w = window_ending_at(&seq, 5.0, 1.0, 1000).unwrap();
    assert!((w.t_start_s - 4.0).abs() < 1e-12 && (w.t_end_s - 5.0).abs() < 1e-12);
    assert!((w.imu[0] - 4.0).abs() < 1e-6 && (w.imu[999] - 4.999).abs() < 1e-5);
    assert!(
        (w.imu[3000] + 4.0).abs() < 1e-6,
        "gyro_x starts at channel 3"
    );
    // Same samples as the training window starting at 4.0.
    let ds = dataset(vec![seq.clone()]);
    let sp = DatasetSplit {
        sequences: vec![split("a", &[(4.0, 5.0, Role::Test)])],
    };
    let set = build_windows(&ds, &sp, &WindowConfig::default()).unwrap();
    assert_eq!(set.test[0].imu, w.imu);
    // Off-grid end: first sample at or after 3.2345 is 3.235.
    let w = window_ending_at(&seq, 4.2345, 1.0, 1000).unwrap();
    assert!((w.t_start_s - 3.235).abs() < 1e-9);
    // Not enough data before the start or after the end.
    assert!(window_ending_at(&seq, 0.5, 1.0, 1000).is_none());
    assert!(window_ending_at(&seq, 10.5, 1.0, 1000).is_none());
    assert!(window_ending_at(&seq, 1.0, 1.0, 1000).is_some());
}

#[test]
fn normalization_statistics_are_hand_checkable_and_round_trip() {
    // Two windows of T = 2: channel c of window j holds values (2c + 1 + 4j, 2c + 3 + 4j):
    // per channel {1, 3, 5, 7} + 2c → mean 4 + 2c, population std √5 (within every channel's
    // full scale, which the statistics check).
    let win = |j: usize| icd_data::windows::ImuWindow {
        sequence: "x".into(),
        t_start_s: j as f64,
        t_end_s: j as f64 + 1.0,
        samples: 2,
        imu: (0..6)
            .flat_map(|c| [2 * c + 1 + 4 * j, 2 * c + 3 + 4 * j])
            .map(|v| v as f32)
            .collect(),
        displacement_m: [0.0; 3],
        velocities_m_s: vec![0.0; 3],
        start_orientation: [0.0, 0.0, 0.0, 1.0],
        end_orientation: [0.0, 0.0, 0.0, 1.0],
        displacement_body_m: [0.0; 3],
    };
    let s = NormalizationStats::compute(&[win(0), win(1)]).unwrap();
    for c in 0..6 {
        assert!((s.mean[c] - (4.0 + 2.0 * c as f64)).abs() < 1e-12);
        assert!((s.std[c] - 5f64.sqrt()).abs() < 1e-12);
    }
    let mut x = win(1).imu;
    s.apply_in_place(&mut x).unwrap();
    // Window 1, channel 0: (5 − 4)/√5 and (7 − 4)/√5.
    assert!(
        (x[0] as f64 - 1.0 / 5f64.sqrt()).abs() < 1e-6
            && (x[1] as f64 - 3.0 / 5f64.sqrt()).abs() < 1e-6
    );
    assert!(s.apply_in_place(&mut [0.0; 7]).is_err());
    assert!(NormalizationStats::compute(&[]).is_err());

    let dir = std::env::temp_dir().join(format!("icd-norm-{}", std::process::id()));
    let path = dir.join("normalization.json");
    s.save_json(&path).unwrap();
    assert_eq!(NormalizationStats::load_json(&path).unwrap(), s);
    std::fs::write(&path, r#"{"mean":[0,0,0,0,0,0],"std":[1,1,0,1,1,1]}"#).unwrap();
    let e = NormalizationStats::load_json(&path)
        .unwrap_err()
        .to_string();
    assert!(e.contains("acc_z") && e.contains("std > 0"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn shuffled_order_is_a_seeded_permutation() {
    use icd_data::windows::shuffled_order;
    let a = shuffled_order(100, 7, 0);
    assert_eq!(a, shuffled_order(100, 7, 0));
    assert_ne!(a, shuffled_order(100, 7, 1));
    let mut sorted = a.clone();
    sorted.sort();
    assert_eq!(sorted, (0..100).collect::<Vec<_>>());
}

/// A body turning at a constant yaw rate `w` while moving at a constant world velocity `v`:
/// `R(t) = R_z(w t)`, `p(t) = v t`. Over `[t0, t0 + 1]` the world displacement is `v` and the
/// displacement in the body frame at the window's end is `R_z(w (t0 + 1))ᵀ v`, by hand.
fn turning_sequence(v: Vector3<f64>, w: f64, tau: f64, r_gt_imu: UnitQuaternion<f64>) -> Sequence {
    // Ground truth of a frame `gt` on a clock `tau` ahead of the IMU's: the IMU attitude is
    // R_z(w t), so the ground truth's is R_z(w t)·R_gt_imuᵀ, stamped t + tau.
    Sequence {
        name: "turn".into(),
        imu: (0..=6000).map(|i| imu_sample(i as f64 / 1000.0)).collect(),
        groundtruth: (0..=3000)
            .map(|i| {
                let t = i as f64 / 500.0;
                PoseSample {
                    t_s: t + tau,
                    position_m: v * t,
                    orientation: UnitQuaternion::from_euler_angles(0.0, 0.0, w * t)
                        * r_gt_imu.inverse(),
                }
            })
            .collect(),
        ..Default::default()
    }
}

#[test]
fn body_frame_targets_of_a_turning_body_by_hand() {
    let v = Vector3::new(2.0, -1.0, 0.5);
    let w = 0.8;
    let ds = dataset(vec![turning_sequence(
        v,
        w,
        0.0,
        UnitQuaternion::identity(),
    )]);
    let sp = DatasetSplit {
        sequences: vec![split("turn", &[(0.0, 6.0, Role::Test)])],
    };
    let set = build_windows(&ds, &sp, &WindowConfig::default()).unwrap();
    assert_eq!(set.test.len(), 6); // starts 0, 1, …, 5 s (test stride 1 s; the last ends at 6 s)
    for win in &set.test {
        let t_end = win.t_end_s;
        let r_end = UnitQuaternion::from_euler_angles(0.0, 0.0, w * t_end);
        let want = r_end.inverse_transform_vector(&v);
        for k in 0..3 {
            assert!((win.displacement_m[k] as f64 - v[k]).abs() < 1e-5);
            assert!(
                (win.displacement_body_m[k] as f64 - want[k]).abs() < 1e-5,
                "window at {}: {:?} vs {want:?}",
                win.t_start_s,
                win.displacement_body_m
            );
        }
        // The end orientation is the body's at t_end (slerp between 500-Hz samples).
        let q = win.end_orientation;
        let got = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q[3] as f64,
            q[0] as f64,
            q[1] as f64,
            q[2] as f64,
        ));
        assert!(got.angle_to(&r_end) < 1e-6);
    }
}

#[test]
fn ground_truth_alignment_undoes_a_rotation_and_a_clock_offset() {
    use icd_data::mounting::GroundTruthAlignment;
    let v = Vector3::new(1.5, 0.5, -0.2);
    let w = 0.6;
    let r_gt_imu = UnitQuaternion::from_euler_angles(0.05, -0.03, 0.4);
    let tau = 0.137;
    let ds = dataset(vec![turning_sequence(v, w, tau, r_gt_imu)]);
    let sp = DatasetSplit {
        sequences: vec![split("turn", &[(0.5, 5.5, Role::Test)])],
    };
    let q = r_gt_imu.quaternion();
    let aligned = WindowConfig {
        gt_alignment: Some(GroundTruthAlignment {
            rotation_gt_imu_xyzw: Some([q.i, q.j, q.k, q.w]),
            imu_time_offset_s: [("turn".to_string(), tau)].into_iter().collect(),
        }),
        ..WindowConfig::default()
    };
    let set = build_windows(&ds, &sp, &aligned).unwrap();
    assert!(!set.test.is_empty());
    for win in &set.test {
        // On the IMU clock and in the IMU frame, as if the ground truth were the IMU's.
        let r_end = UnitQuaternion::from_euler_angles(0.0, 0.0, w * win.t_end_s);
        let want = r_end.inverse_transform_vector(&v);
        for k in 0..3 {
            assert!((win.displacement_body_m[k] as f64 - want[k]).abs() < 1e-5);
        }
    }
    // Without the alignment the body-frame target is in the wrong frame.
    let raw = build_windows(&ds, &sp, &WindowConfig::default()).unwrap();
    let win = &raw.test[0];
    let r_end = UnitQuaternion::from_euler_angles(0.0, 0.0, w * win.t_end_s);
    let want = r_end.inverse_transform_vector(&v);
    assert!((0..3).any(|k| (win.displacement_body_m[k] as f64 - want[k]).abs() > 0.05));
    // Offsets for some sequences but not this one: an error naming it.
    let other = WindowConfig {
        gt_alignment: Some(GroundTruthAlignment {
            rotation_gt_imu_xyzw: None,
            imu_time_offset_s: [("elsewhere".to_string(), 0.1)].into_iter().collect(),
        }),
        ..WindowConfig::default()
    };
    let err = build_windows(&ds, &sp, &other).unwrap_err().to_string();
    assert!(err.contains("turn"), "{err}");
}

/// Ground truth at 10 Hz (the RTK rate of `ansfl-quadrotor`) under a 120-Hz IMU: every 1-s
/// window still starts on an IMU sample and spans exactly 1 s, its displacement is the
/// linearly interpolated ground truth — exact along a constant-velocity axis, within the
/// interpolation bound h²/8 · max|p̈| per end on a curved one — and its sub-interval velocities
/// sum to it.
#[test]
fn ten_hz_groundtruth_gives_correct_one_second_windows() {
    let q = |t: f64| Vector3::new(3.0 * t, (0.8 * t).sin(), 0.0);
    let seconds = 30.0;
    let seq = Sequence {
        name: "rtk".into(),
        imu: (0..=(seconds * 120.0) as usize)
            .map(|i| imu_sample(i as f64 / 120.0))
            .collect(),
        groundtruth: (0..=(seconds * 10.0) as usize)
            .map(|i| {
                let t = i as f64 / 10.0;
                PoseSample {
                    t_s: t,
                    position_m: q(t),
                    orientation: UnitQuaternion::identity(),
                }
            })
            .collect(),
        ..Default::default()
    };
    let ds = dataset(vec![seq]);
    let sp = DatasetSplit {
        sequences: vec![split(
            "rtk",
            &[(0.0, 20.0, Role::Train), (20.0, 30.0, Role::Test)],
        )],
    };
    let set = build_windows(&ds, &sp, &WindowConfig::default()).unwrap();
    assert_eq!(set.samples, 120);
    // Train 0–18 s (validation 18–20 s): starts every 0.2 s up to 17 s; test: 20, 21, … 29 s.
    assert_eq!(set.train.len(), 86);
    assert_eq!(set.test.len(), 10);
    let bound = 2.0 * 0.1f64.powi(2) / 8.0 * 0.8f64.powi(2) + 1e-6;
    for w in set.train.iter().chain(&set.validation).chain(&set.test) {
        assert!((w.t_end_s - w.t_start_s - 1.0).abs() < 1e-12);
        let k = (w.t_start_s * 120.0).round();
        assert!(
            (w.t_start_s - k / 120.0).abs() < 1e-9,
            "starts on an IMU sample"
        );
        let d = q(w.t_end_s) - q(w.t_start_s);
        assert!((w.displacement_m[0] as f64 - d.x).abs() < 1e-5, "{w:?}");
        assert!((w.displacement_m[1] as f64 - d.y).abs() < bound, "{w:?}");
        let dt = 1.0 / 60.0;
        for axis in 0..3 {
            let sum: f64 = (0..60)
                .map(|i| w.velocities_m_s[3 * i + axis] as f64 * dt)
                .sum();
            assert!((sum - w.displacement_m[axis] as f64).abs() < 1e-4);
        }
    }
}

/// With a clock offset the split's spans are the IMU times whose shifted ground truth exists,
/// so the first window starts where the ground truth begins on the IMU clock, not one stride
/// later (the grid anchored at the unshifted span would lose a window per range).
#[test]
fn aligned_spans_start_where_the_shifted_ground_truth_begins() {
    use icd_data::mounting::GroundTruthAlignment;
    // IMU 0 .. 6 s; the ground truth is stamped IMU time − 0.689 s and covers IMU times
    // 0.69 .. 6 s (its 500-Hz samples from 0.69 s), so stamps 0.001 .. 5.311 s.
    let tau = -0.689;
    let mut seq = turning_sequence(
        Vector3::new(1.0, 0.0, 0.0),
        0.3,
        tau,
        UnitQuaternion::identity(),
    );
    seq.groundtruth.retain(|p| p.t_s - tau >= 0.69 - 1e-12);
    let ds = dataset(vec![seq]);
    let alignment = GroundTruthAlignment {
        rotation_gt_imu_xyzw: None,
        imu_time_offset_s: [("turn".to_string(), tau)].into_iter().collect(),
    };
    let spec = SplitSpec::from_toml("chunks = 1\n[sequences.turn]\ntest = [1]\n").unwrap();
    let plain = spec.apply(&ds).unwrap();
    let p = &plain.sequences[0].ranges[0];
    assert!(
        (p.start_s - 0.001).abs() < 1e-12 && (p.end_s - (6.0 + tau)).abs() < 1e-12,
        "{p:?}"
    );
    let split = spec.apply_aligned(&ds, Some(&alignment)).unwrap();
    let r = &split.sequences[0].ranges[0];
    assert!(
        (r.start_s - 0.69).abs() < 1e-9 && (r.end_s - 6.0).abs() < 1e-12,
        "{r:?}"
    );
    let cfg = WindowConfig {
        gt_alignment: Some(alignment.clone()),
        ..WindowConfig::default()
    };
    let set = build_windows(&ds, &split, &cfg).unwrap();
    // Starts at 0.69, 1.69, …, 4.69 s (1-kHz samples; the last ends at 5.69 s ≤ 6 s); the
    // unshifted span's grid (0.001, 1.001, …) has no ground truth for its first window and
    // ends at 5.311 s, so it gives four windows, from 1.001 s.
    let starts: Vec<f64> = set.test.iter().map(|w| w.t_start_s).collect();
    assert_eq!(starts.len(), 5, "{starts:?}");
    for (k, t) in starts.iter().enumerate() {
        assert!((t - (0.69 + k as f64)).abs() < 1e-9, "{starts:?}");
    }
    let anchored_unshifted = build_windows(&ds, &plain, &cfg).unwrap();
    assert_eq!(anchored_unshifted.test.len(), 4);
    // The inference grid over the same range gives the same windows.
    let inputs =
        icd_data::windows::grid_inputs(&ds.sequences[0], (r.start_s, r.end_s), 1.0, 1.0, 1000);
    let grid: Vec<f64> = inputs.iter().flatten().map(|w| w.t_start_s).collect();
    assert_eq!(grid, starts);
}
