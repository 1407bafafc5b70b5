//! Kinematic consistency of the simulator against independent truth:
//! * the noise-free IMU, integrated with RK4 from the true initial state, reproduces the
//!   ground truth (built-in aggressive lap with rotor drag and a leading heading, and a spline
//!   fitted to real ground truth);
//! * the spline fitted to the real UZH-FPV ground truth reproduces its poses and its motion
//!   statistics (no spurious acceleration from the files' quantisation).

use icd_data::dataset::{read_groundtruth, shared_data_dir};
use icd_data::sim::racing::{UZH_FPV_SEQUENCES, sequence_spec};
use icd_data::sim::spline::{SplineConfig, SplineTrajectory};
use icd_data::sim::synth::{
    Sensors, SimConfig, SimRun, SimulatedSequence, TrajectoryMeta, simulate_builtin,
    simulate_from_poses,
};
use icd_data::sim::trajectory::Trajectory;
use icd_data::stats::percentile;
use icd_data::{GRAVITY_M_S2, ImuSample};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// State derivative of (q, v, p) under body rate w and specific force f.
fn deriv(
    q: &Quaternion<f64>,
    v: &Vector3<f64>,
    w: &Vector3<f64>,
    f: &Vector3<f64>,
) -> (Quaternion<f64>, Vector3<f64>, Vector3<f64>) {
    let qn = UnitQuaternion::from_quaternion(*q);
    let dq = q * Quaternion::from_imag(*w) * 0.5;
    let dv = qn * f - Vector3::z() * GRAVITY_M_S2;
    (dq, dv, *v)
}

/// RK4 with step 2/rate over sample triples (k, k+1, k+2): the middle sample is the midpoint.
fn integrate(
    imu: &[ImuSample],
    k0: usize,
    steps: usize,
    q0: UnitQuaternion<f64>,
    v0: Vector3<f64>,
    p0: Vector3<f64>,
) -> (UnitQuaternion<f64>, Vector3<f64>, Vector3<f64>) {
    let (mut q, mut v, mut p) = (*q0.quaternion(), v0, p0);
    for s in 0..steps {
        let k = k0 + 2 * s;
        let h = imu[k + 2].t_s - imu[k].t_s;
        let (a, m, b) = (&imu[k], &imu[k + 1], &imu[k + 2]);
        let (k1q, k1v, k1p) = deriv(&q, &v, &a.gyro_rad_s, &a.acc_m_s2);
        let (k2q, k2v, k2p) = deriv(
            &(q + k1q * (h / 2.0)),
            &(v + k1v * (h / 2.0)),
            &m.gyro_rad_s,
            &m.acc_m_s2,
        );
        let (k3q, k3v, k3p) = deriv(
            &(q + k2q * (h / 2.0)),
            &(v + k2v * (h / 2.0)),
            &m.gyro_rad_s,
            &m.acc_m_s2,
        );
        let (k4q, k4v, k4p) = deriv(&(q + k3q * h), &(v + k3v * h), &b.gyro_rad_s, &b.acc_m_s2);
        q += (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (h / 6.0);
        q = q.normalize();
        v += (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (h / 6.0);
        p += (k1p + k2p * 2.0 + k3p * 2.0 + k4p) * (h / 6.0);
    }
    (UnitQuaternion::from_quaternion(q), v, p)
}

/// Integrates 10 s of the sequence's IMU from the true state at `start_rel_s` and compares with
/// the written ground truth (500 Hz) 10 s later. Returns (position error m, rotation error deg).
fn integration_error(seq: &SimulatedSequence, imu: &[ImuSample], start_rel_s: f64) -> (f64, f64) {
    let k0 = (start_rel_s * 1000.0).round() as usize;
    let g0 = (start_rel_s * 500.0).round() as usize;
    let g1 = g0 + 5000;
    assert!((seq.groundtruth[g0].t_s - imu[k0].t_s).abs() < 1e-9);
    let gt0 = &seq.groundtruth[g0];
    let (q, _v, p) = integrate(
        imu,
        k0,
        5000,
        gt0.orientation,
        seq.velocities[g0],
        gt0.position_m,
    );
    let gt1 = &seq.groundtruth[g1];
    assert!((gt1.t_s - imu[k0 + 10_000].t_s).abs() < 1e-9);
    (
        (p - gt1.position_m).norm(),
        q.angle_to(&gt1.orientation).to_degrees(),
    )
}

#[test]
fn ideal_imu_of_an_aggressive_builtin_lap_integrates_to_the_groundtruth() {
    let spec = sequence_spec("indoor_forward_6").unwrap(); // p99 |a| 20.7 m/s², 4.1 rad/s
    let seq = simulate_builtin(
        spec,
        &SimRun {
            seed: 1,
            config: &SimConfig::default().into_ideal(),
            sensors: Sensors::Ideal,
        },
    )
    .unwrap();
    // The lap flies with rotor drag and a heading that leads the course: the IMU's horizontal
    // specific force is −D v_body, not zero, and the integration must still close.
    let TrajectoryMeta::BuiltinLap { lap, .. } = &seq.meta.trajectory else {
        panic!("a built-in sequence has a built-in lap")
    };
    assert!(
        lap.rotor_drag_1_s[0] > 0.1 && lap.rotor_drag_1_s[1] > 0.1 && lap.heading_lookahead_s > 0.5
    );
    let horizontal: f64 =
        seq.imu.iter().map(|m| m.acc_m_s2.xy().norm()).sum::<f64>() / seq.imu.len() as f64;
    assert!(
        horizontal > 0.5,
        "mean horizontal specific force {horizontal} m/s²"
    );
    let (ep, er) = integration_error(&seq, &seq.imu, 5.0);
    eprintln!("built-in indoor_forward_6, 10 s: position error {ep:.2e} m, rotation {er:.2e}°");
    assert!(
        ep < 0.01 && er < 0.01,
        "position error {ep} m, rotation error {er}°"
    );

    // The same through the written file (its decimals are part of the contract).
    let dir = std::env::temp_dir().join(format!("icd-sim-kin-{}", std::process::id()));
    icd_data::sim::synth::write_sequence(&dir, &seq).unwrap();
    let imu = icd_data::formats::uzh::read_imu(&dir.join("imu.txt")).unwrap();
    assert_eq!(imu.len(), seq.imu.len());
    let (ep2, _) = integration_error(&seq, &imu, 5.0);
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(ep2 < 0.01, "from imu.txt: position error {ep2} m");

    // A non-ideal IMU does drift: the test can fail.
    let noisy = simulate_builtin(
        spec,
        &SimRun {
            seed: 1,
            config: &SimConfig::default(),
            sensors: Sensors::Modelled,
        },
    )
    .unwrap();
    let (ep3, _) = integration_error(&noisy, &noisy.imu, 5.0);
    eprintln!("noisy IMU: from imu.txt {ep2:.2e} m; default sensor model {ep3:.2} m");
    assert!(ep3 > 0.1, "noisy IMU should not integrate to 1 cm: {ep3}");
}

#[test]
fn ideal_imu_of_a_spline_fitted_to_real_groundtruth_integrates_to_it() {
    let Some(data) = shared_data_dir() else {
        eprintln!("SKIPPED: ../shared/data not present (set ICD_SHARED_DATA)");
        return;
    };
    // indoor_forward_7 has the fastest rotations of the dataset (p99 |ω| 5.8 rad/s).
    let file = data.join("uzh-fpv-gt/indoor_forward_7/groundtruth.txt");
    let poses = read_groundtruth(&file).unwrap();
    let seq = simulate_from_poses(
        "indoor_forward_7",
        &poses,
        &file,
        &SimRun {
            seed: 1,
            config: &SimConfig::default().into_ideal(),
            sensors: Sensors::Ideal,
        },
    )
    .unwrap();
    for start in [20.0, 40.0] {
        let (ep, er) = integration_error(&seq, &seq.imu, start);
        eprintln!(
            "spline indoor_forward_7 from {start} s, 10 s: position error {ep:.2e} m, rotation {er:.2e}°"
        );
        assert!(
            ep < 0.01 && er < 0.01,
            "from {start} s: position error {ep} m, rotation error {er}°"
        );
    }
}

#[test]
fn spline_fit_of_real_groundtruth_keeps_poses_durations_and_motion_statistics() {
    let Some(data) = shared_data_dir() else {
        eprintln!("SKIPPED: ../shared/data not present (set ICD_SHARED_DATA)");
        return;
    };
    for spec in &UZH_FPV_SEQUENCES {
        let poses = read_groundtruth(
            &data
                .join("uzh-fpv-gt")
                .join(spec.name)
                .join("groundtruth.txt"),
        )
        .unwrap();
        let (traj, fit) = SplineTrajectory::fit(&poses, &SplineConfig::default()).unwrap();
        assert!(
            fit.position_max_m < 0.01 && fit.rotation_max_deg < 0.5,
            "{}: {fit:?}",
            spec.name
        );
        assert_eq!(traj.start_s(), poses[0].t_s);
        assert_eq!(traj.end_s(), poses.last().unwrap().t_s);
        assert!(
            (traj.end_s() - traj.start_s() - spec.duration_s).abs() < 1e-6,
            "{}",
            spec.name
        );
        // Motion statistics of the fitted spline at 500 Hz against the README table (computed
        // from the files by finite differences): quantisation spikes would inflate the p99.
        let n = (spec.duration_s * 500.0).round() as usize;
        let (mut acc, mut gyro, mut speed) = (Vec::new(), Vec::new(), Vec::new());
        for k in 0..=n {
            let s = traj.state(traj.start_s() + k as f64 / 500.0);
            acc.push(s.acceleration_m_s2.norm());
            gyro.push(s.angular_velocity_rad_s.norm());
            speed.push(s.velocity_m_s.norm());
        }
        let e = &spec.envelope;
        let a99 = percentile(&mut acc, 0.99).unwrap();
        let w99 = percentile(&mut gyro, 0.99).unwrap();
        let vmax = speed.iter().cloned().fold(0.0, f64::max);
        let vmean = speed.iter().sum::<f64>() / speed.len() as f64;
        // The table has two significant digits; allow 10 % (+0.1 for rounding).
        eprintln!(
            "{:18} fit max {:.1e} m {:.1e}°; p99|a| {a99:.1}/{} p99|ω| {w99:.2}/{} vmax {vmax:.1}/{} vmean {vmean:.1}/{}",
            spec.name,
            fit.position_max_m,
            fit.rotation_max_deg,
            e.p99_acc_m_s2,
            e.p99_gyro_rad_s,
            e.max_speed_m_s,
            e.mean_speed_m_s
        );
        let close = |got: f64, want: f64| (got - want).abs() <= 0.1 * want + 0.1;
        assert!(
            close(a99, e.p99_acc_m_s2),
            "{}: p99 |a| {a99} vs {}",
            spec.name,
            e.p99_acc_m_s2
        );
        assert!(
            close(w99, e.p99_gyro_rad_s),
            "{}: p99 |ω| {w99} vs {}",
            spec.name,
            e.p99_gyro_rad_s
        );
        assert!(
            close(vmax, e.max_speed_m_s) && close(vmean, e.mean_speed_m_s),
            "{}: speed {vmax} {vmean}",
            spec.name
        );
    }
}
