//! `icd-data mounting` on a synthetic flight with a known IMU rotation and clock offset: the
//! IMU is made from an analytic motion (rotating body, accelerating), the ground truth is
//! another frame's attitude at 10 Hz on a shifted clock, as ansfl-quadrotor's DJI log. The
//! estimate must find both; with the identity it must find the identity; and the alignment
//! file it writes must read back.

use icd_data::mounting::{GroundTruthAlignment, MountingOptions, estimate_mounting};
use icd_data::types::GRAVITY_M_S2;
use icd_data::{ImuSample, PoseSample, Sequence};
use nalgebra::{UnitQuaternion, Vector3};

/// Attitude and position of the IMU at `t`: rolling, pitching and yawing at a few rad/s,
/// moving on a curved path (so the accelerometer sees horizontal accelerations too).
fn motion(t: f64) -> (UnitQuaternion<f64>, Vector3<f64>) {
    let q = UnitQuaternion::from_euler_angles(
        0.4 * (2.1 * t).sin(),
        0.3 * (1.3 * t + 0.5).sin(),
        0.5 * t + 0.8 * (0.7 * t).sin(),
    );
    let p = Vector3::new(
        3.0 * (0.5 * t).sin(),
        2.0 * (0.3 * t).cos(),
        0.5 * (0.9 * t).sin(),
    );
    (q, p)
}

fn flight(name: &str, r_gt_imu: UnitQuaternion<f64>, tau: f64, seconds: f64) -> Sequence {
    let rate = 120.0;
    let h = 1e-4;
    let imu = (0..(seconds * rate) as usize)
        .map(|i| {
            let t = i as f64 / rate;
            // Body rate and specific force by central differences of the analytic motion
            // (ω over the ZOH step [t, t + 1/rate) is the mean rate there: the rotation log).
            let (q0, _) = motion(t);
            let (q1, _) = motion(t + 1.0 / rate);
            let w = (q0.inverse() * q1).scaled_axis() * rate;
            let (_, pm) = motion(t - h);
            let (_, p0) = motion(t);
            let (_, pp) = motion(t + h);
            let a = (pp - 2.0 * p0 + pm) / (h * h);
            let f = q0.inverse_transform_vector(&(a + Vector3::new(0.0, 0.0, GRAVITY_M_S2)));
            ImuSample {
                t_s: t,
                gyro_rad_s: w,
                acc_m_s2: f,
            }
        })
        .collect();
    let groundtruth = (0..(seconds * 10.0) as usize)
        .map(|i| {
            let t = i as f64 / 10.0;
            let (q, p) = motion(t);
            PoseSample {
                t_s: t + tau,
                position_m: p,
                orientation: q * r_gt_imu.inverse(),
            }
        })
        .collect();
    Sequence {
        name: name.into(),
        imu,
        groundtruth,
        ..Default::default()
    }
}

#[test]
fn recovers_a_known_rotation_and_clock_offset() {
    let r = UnitQuaternion::from_euler_angles(0.03, -0.02, 0.05); // ~3.4°
    let a = flight("a", r, 0.25, 40.0);
    let b = flight("b", r, -0.4, 40.0);
    let opts = MountingOptions {
        max_offset_s: 0.6,
        ..MountingOptions::default()
    };
    let rep = estimate_mounting(&[&a, &b], &opts).unwrap();
    let q = rep.joint.rotation_xyzw;
    let est = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
    assert!(
        est.angle_to(&r).to_degrees() < 0.05,
        "{:.4}°",
        est.angle_to(&r).to_degrees()
    );
    assert!(
        (rep.sequences[0].imu_time_offset_s - 0.25).abs() < 0.002,
        "{:?}",
        rep.sequences[0]
    );
    assert!(
        (rep.sequences[1].imu_time_offset_s + 0.4).abs() < 0.002,
        "{:?}",
        rep.sequences[1]
    );
    assert!(rep.gyro_vs_accel_deg < 0.5, "{}", rep.gyro_vs_accel_deg);
    assert!(rep.joint.gyro_rms_rad < 0.1 * rep.identity.gyro_rms_rad);

    // The alignment it would write reads back and validates.
    let al = rep.alignment();
    let text = toml::to_string(&al).unwrap();
    let path = std::env::temp_dir().join(format!("icd-mounting-{}.toml", std::process::id()));
    std::fs::write(&path, &text).unwrap();
    let back = GroundTruthAlignment::from_toml_file(&path).unwrap();
    assert_eq!(back, al);
    assert_eq!(back.offset_s("a").unwrap(), 0.25);
    assert!(back.offset_s("c").is_err());
    std::fs::write(&path, "rotation_gt_imu_xyzw = [0.0, 0.0, 0.0, 2.0]\n").unwrap();
    let err = GroundTruthAlignment::from_toml_file(&path)
        .unwrap_err()
        .to_string();
    assert!(err.contains("unit quaternion"), "{err}");
    std::fs::write(&path, "rotation = 1\n").unwrap();
    let err = GroundTruthAlignment::from_toml_file(&path)
        .unwrap_err()
        .to_string();
    assert!(err.contains(":1:"), "{err}");
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn the_imu_own_ground_truth_gives_the_identity() {
    let a = flight("a", UnitQuaternion::identity(), 0.0, 30.0);
    let opts = MountingOptions {
        max_offset_s: 0.2,
        ..MountingOptions::default()
    };
    let rep = estimate_mounting(&[&a], &opts).unwrap();
    assert!(rep.joint.angle_deg < 0.05, "{}", rep.joint.angle_deg);
    assert!(rep.sequences[0].imu_time_offset_s.abs() < 0.002);
}
