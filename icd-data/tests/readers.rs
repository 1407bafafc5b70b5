//! Reader tests on small hand-written fixtures (tests/fixtures): every malformed file must be
//! rejected with a `DataError` naming the file and the right 1-based line, and the values of
//! well-formed files in unusual layouts must come out as written.

use icd_data::DataError;
use icd_data::dataset::ReadOptions;
use icd_data::formats::{ProblemKind, euroc, tum, uzh};
use std::path::{Path, PathBuf};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// The (line, message) of a Parse/Invalid error, checking it names the file.
fn line_error(e: DataError, file: &str) -> (usize, String) {
    let shown = e.to_string();
    assert!(shown.contains(file), "error must name {file}: {shown}");
    match e {
        DataError::Parse { line, message, .. } | DataError::Invalid { line, message, .. } => {
            (line, message)
        }
        other => panic!("expected a line error, got {other:?}"),
    }
}

#[test]
fn nan_is_rejected_on_its_line_naming_the_column() {
    let e = uzh::read_imu(&fixture("imu_nan.txt")).unwrap_err();
    let (line, msg) = line_error(e, "imu_nan.txt");
    assert_eq!(line, 4);
    assert!(
        msg.contains("ang_vel_y") && msg.contains("not a finite number"),
        "{msg}"
    );
}

#[test]
fn infinity_and_words_are_rejected() {
    let (line, msg) = line_error(
        uzh::read_imu(&fixture("imu_infinite.txt")).unwrap_err(),
        "imu_infinite.txt",
    );
    assert_eq!((line, msg.contains("ang_vel_z")), (2, true), "{msg}");
    let (line, msg) = line_error(
        uzh::read_imu(&fixture("imu_text_word.txt")).unwrap_err(),
        "imu_text_word.txt",
    );
    assert_eq!(line, 2);
    assert!(msg.contains("`abc` is not a number"), "{msg}");
}

#[test]
fn duplicate_timestamp_names_both_lines() {
    // Line 5 is blank: line numbers must still count it.
    let e = uzh::read_imu(&fixture("imu_duplicate_timestamp.txt")).unwrap_err();
    assert!(matches!(e, DataError::Invalid { .. }));
    let (line, msg) = line_error(e, "imu_duplicate_timestamp.txt");
    assert_eq!(line, 6);
    assert!(
        msg.contains("duplicate timestamp") && msg.contains("(line 4)"),
        "{msg}"
    );
}

#[test]
fn backwards_timestamp_is_rejected() {
    let (line, msg) = line_error(
        uzh::read_imu(&fixture("imu_backwards.txt")).unwrap_err(),
        "imu_backwards.txt",
    );
    assert_eq!(line, 3);
    assert!(msg.contains("goes backwards"), "{msg}");
}

#[test]
fn groundtruth_with_seven_columns_names_the_line() {
    let e = uzh::read_groundtruth(&fixture("gt_7_columns.txt")).unwrap_err();
    let (line, msg) = line_error(e, "gt_7_columns.txt");
    assert_eq!(line, 3);
    assert!(
        msg.contains("expected 8 columns") && msg.contains("found 7"),
        "{msg}"
    );
}

#[test]
fn empty_and_header_only_files_are_layout_errors() {
    for (name, needle) in [
        ("empty.txt", "no data lines"),
        ("header_only.txt", "header only (line 1)"),
    ] {
        for e in [
            uzh::read_groundtruth(&fixture(name)).unwrap_err(),
            uzh::read_imu(&fixture(name)).unwrap_err(),
        ] {
            match &e {
                DataError::Layout { path, message } => {
                    assert!(path.ends_with(name));
                    assert!(message.contains(needle), "{message}");
                }
                other => panic!("{name}: expected a layout error, got {other:?}"),
            }
        }
    }
}

#[test]
fn binary_garbage_is_rejected_with_its_line() {
    let (line, msg) = line_error(
        uzh::read_imu(&fixture("garbage.bin")).unwrap_err(),
        "garbage.bin",
    );
    assert_eq!(line, 3);
    assert!(msg.contains("invalid UTF-8"), "{msg}");
}

#[test]
fn non_unit_quaternion_is_rejected_and_near_unit_is_normalised() {
    let e = uzh::read_groundtruth(&fixture("gt_non_unit_quaternion.txt")).unwrap_err();
    assert!(matches!(e, DataError::Invalid { .. }));
    let (line, msg) = line_error(e, "gt_non_unit_quaternion.txt");
    // line 3 (0.6, 0.8) is unit; line 4 has norm sqrt(0.01+0.04+0.09+0.25) = 0.6245.
    assert_eq!(line, 4);
    assert!(msg.contains("norm 0.624500"), "{msg}");

    // |q| = 1.00005 is within tolerance and comes back normalised.
    let p = uzh::read_groundtruth(&fixture("gt_comma_no_hash_header.csv")).unwrap();
    assert!((p[1].orientation.quaternion().norm() - 1.0).abs() < 1e-15);
}

#[test]
fn a_half_turn_between_poses_is_rejected_but_a_sign_flip_is_not() {
    // Line 3 is −q of line 2 (the same rotation); line 4 is 180° about x from it.
    let e = uzh::read_groundtruth(&fixture("gt_half_turn.txt")).unwrap_err();
    let (line, msg) = line_error(e, "gt_half_turn.txt");
    assert_eq!(line, 4);
    assert!(msg.contains("180.00°"), "{msg}");
}

#[test]
fn old_layout_with_id_and_crlf() {
    let p = uzh::read_groundtruth(&fixture("gt_old_layout_crlf.txt")).unwrap();
    assert_eq!(p.len(), 2);
    assert_eq!(p[0].t_s, 100.5);
    assert_eq!(p[1].t_s, 100.502);
    assert_eq!(p[1].position_m, nalgebra::Vector3::new(1.5, 2.5, 3.5));
    // qz = qw = 1/√2: a 90° yaw.
    let yaw = p[1].orientation.euler_angles().2;
    assert!((yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-6, "{yaw}");
}

#[test]
fn header_without_hash_and_commas() {
    let p = uzh::read_groundtruth(&fixture("gt_comma_no_hash_header.csv")).unwrap();
    assert_eq!(
        p.len(),
        2,
        "the `timestamp,tx,…` line is a header, not data"
    );
    assert_eq!((p[0].t_s, p[1].t_s), (5.0, 5.25));
    assert_eq!(p[1].position_m.x, 2.0);
}

#[test]
fn euroc_state_groundtruth_has_w_first_and_ns_times() {
    let p = uzh::read_groundtruth(&fixture("euroc_state_gt.csv")).unwrap();
    assert_eq!(p.len(), 2);
    assert!((p[0].t_s - 1_403_636_580.838_555_6).abs() < 3e-7);
    let q = p[0].orientation.quaternion();
    // File: w x y z = 0.534108 -0.153029 -0.827383 -0.082152 (norm 0.99999…).
    assert!(
        (q.w - 0.534108).abs() < 1e-5
            && (q.i + 0.153029).abs() < 1e-5
            && (q.k + 0.082152).abs() < 1e-5
    );
    assert_eq!(p[0].position_m.z, 0.783338);
}

#[test]
fn imu_columns_are_gyro_then_acc() {
    let dir = tempdir("imu-order");
    let path = dir.join("imu.txt");
    std::fs::write(&path, "# id timestamp ang_vel_x ang_vel_y ang_vel_z lin_acc_x lin_acc_y lin_acc_z\r\n7 2.5\t0.1  0.2 0.3 4 5 6\r\n8,2.501,0,0,0,0,0,9.81\r\n").unwrap();
    let s = uzh::read_imu(&path).unwrap();
    assert_eq!(s[0].t_s, 2.5);
    assert_eq!(s[0].gyro_rad_s, nalgebra::Vector3::new(0.1, 0.2, 0.3));
    assert_eq!(s[0].acc_m_s2, nalgebra::Vector3::new(4.0, 5.0, 6.0));
    assert_eq!(s[1].acc_m_s2.z, 9.81);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_byte_order_mark_is_not_data() {
    let dir = tempdir("bom");
    let path = dir.join("groundtruth.txt");
    std::fs::write(
        &path,
        "\u{feff}# timestamp tx ty tz qx qy qz qw\n1.0 1 2 3 0 0 0 1\n",
    )
    .unwrap();
    let p = uzh::read_groundtruth(&path).unwrap();
    assert_eq!((p.len(), p[0].position_m.z), (1, 3.0));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn spreadsheet_damage_is_rejected_then_cleaned_on_request() {
    let path = fixture("euroc_imu_damaged.csv");
    let (line, msg) = line_error(euroc::read_imu(&path).unwrap_err(), "euroc_imu_damaged.csv");
    assert_eq!(
        line, 3,
        "line 2 is a proper integer; line 3 is the first damaged one"
    );
    assert!(
        msg.contains("scientific notation") && msg.contains("1.40363657976356E+018"),
        "{msg}"
    );

    let opts = ReadOptions {
        clean_spreadsheet_damage: true,
        ..ReadOptions::default()
    };
    let r = euroc::read_imu_with(&path, &opts).unwrap();
    assert_eq!(r.data.len(), 3);
    // 1.40363657976356E+018 ns = 1403636579.76356 s exactly in decimal.
    assert!((r.data[1].t_s - 1_403_636_579.763_56).abs() < 3e-7);
    assert!((r.stats.median_period_s - 0.005).abs() < 1e-6);
    let skipped: Vec<usize> = r
        .problems
        .iter()
        .filter(|p| p.kind == ProblemKind::SkippedLine)
        .filter_map(|p| p.line)
        .collect();
    assert_eq!(skipped, [5, 6]);
    let sci = r
        .problems
        .iter()
        .find(|p| p.kind == ProblemKind::ScientificTimestamp)
        .unwrap();
    assert_eq!(sci.line, Some(3));
    assert!(sci.message.starts_with("2 timestamps"), "{}", sci.message);
}

#[test]
fn junk_line_without_clean_option_names_its_line() {
    let dir = tempdir("junk");
    let path = dir.join("imu0.csv");
    std::fs::write(&path, "#timestamp [ns],w_x,w_y,w_z,a_x,a_y,a_z\n1000000000,0,0,0,0,0,9.8\n2000000000,0,0,0,0,0,9.8\n,,,,,,\n").unwrap();
    let (line, msg) = line_error(euroc::read_imu(&path).unwrap_err(), "imu0.csv");
    assert_eq!(line, 4);
    assert!(msg.contains("empty fields"), "{msg}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn tum_round_trip_and_strict_column_count() {
    let dir = tempdir("tum");
    let path = dir.join("est.tum");
    let poses: Vec<_> = (0..5)
        .map(|i| icd_data::PoseSample {
            t_s: 10.0 + i as f64 * 0.1,
            position_m: nalgebra::Vector3::new(i as f64, -(i as f64), 0.5),
            orientation: nalgebra::UnitQuaternion::from_euler_angles(0.1, 0.0, i as f64 * 0.2),
        })
        .collect();
    tum::write_tum(&path, &poses, &["# estimate"]).unwrap();
    let back = tum::read_tum(&path).unwrap();
    assert_eq!(back.len(), 5);
    for (a, b) in poses.iter().zip(&back) {
        assert!((a.t_s - b.t_s).abs() < 1e-6);
        assert!((a.position_m - b.position_m).norm() < 1e-6);
        assert!(a.orientation.angle_to(&b.orientation) < 1e-8);
    }
    // A 9-column (id-first) line is not TUM.
    std::fs::write(&path, "0 1.0 0 0 0 0 0 0 1\n").unwrap();
    let (line, msg) = line_error(tum::read_tum(&path).unwrap_err(), "est.tum");
    assert_eq!(line, 1);
    assert!(msg.contains("expected 8 columns"), "{msg}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn gaps_are_reported_not_rejected() {
    let dir = tempdir("gaps");
    let path = dir.join("imu.txt");
    let mut s = String::from(
        "# id timestamp ang_vel_x ang_vel_y ang_vel_z lin_acc_x lin_acc_y lin_acc_z\n",
    );
    let mut t = 0.0;
    for i in 0..100 {
        // 0.005 s steps, one 0.05 s hole after sample 49 (10 periods).
        t = if i == 50 {
            t + 0.05
        } else if i == 0 {
            0.0
        } else {
            t + 0.005
        };
        s.push_str(&format!("{i} {t:.6} 0 0 0 0 0 9.81\n"));
    }
    std::fs::write(&path, s).unwrap();
    let r = uzh::read_imu_with(&path, &ReadOptions::default()).unwrap();
    assert!((r.stats.rate_hz - 200.0).abs() < 1e-6);
    assert_eq!(r.stats.gaps, 1);
    let gap = &r.problems[0];
    assert_eq!(gap.kind, ProblemKind::Gap);
    assert_eq!(
        gap.line,
        Some(52),
        "sample 50 is on line 52 (header + 0-based index + 1)"
    );
    assert!(
        gap.message.contains("10.0 nominal periods"),
        "{}",
        gap.message
    );
    std::fs::remove_dir_all(dir).unwrap();
}

fn tempdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("icd-readers-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn nanoseconds_in_images_txt_are_named_like_in_the_other_readers() {
    // Line 4 holds an integer-nanosecond timestamp; it still increases, so only the
    // seconds-vs-nanoseconds check catches it.
    let e = uzh::read_images(&fixture("images_nanoseconds.txt")).unwrap_err();
    let (line, msg) = line_error(e, "images_nanoseconds.txt");
    assert_eq!(line, 4);
    assert!(msg.contains("nanoseconds in a seconds column"), "{msg}");
    assert!(msg.contains("1540822817262930631"), "{msg}");
    // The same frames in seconds load (the real file's first lines).
    let dir = tempdir("images");
    let p = dir.join("images.txt");
    let text = std::fs::read_to_string(fixture("images_nanoseconds.txt")).unwrap();
    std::fs::write(
        &p,
        text.replace("1540822817262930631", "1540822817.262930631638"),
    )
    .unwrap();
    let img = uzh::read_images(&p).unwrap().data;
    assert_eq!(img.len(), 4);
    assert_eq!(img[2].id, 2);
    assert!((img[2].t_s - 1_540_822_817.262_930_6).abs() < 1e-6);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn unit_mixups_in_timestamps_are_named() {
    let dir = tempdir("units");
    // Nanoseconds in a TUM (seconds) file.
    let p = dir.join("gt.tum");
    std::fs::write(&p, "1403636580838555648 0 0 0 0 0 0 1\n").unwrap();
    let (line, msg) = line_error(tum::read_tum(&p).unwrap_err(), "gt.tum");
    assert_eq!(line, 1);
    assert!(msg.contains("nanoseconds in a seconds column"), "{msg}");
    // Seconds in a EuRoC (ns) file: rejected even with the clean option (it is no spreadsheet form).
    let p = dir.join("imu0.csv");
    std::fs::write(
        &p,
        "#timestamp [ns],w_x,w_y,w_z,a_x,a_y,a_z\n1403636579.758,0,0,0,0,0,9.8\n",
    )
    .unwrap();
    for opts in [
        ReadOptions::default(),
        ReadOptions {
            clean_spreadsheet_damage: true,
            ..ReadOptions::default()
        },
    ] {
        let (line, msg) = line_error(euroc::read_imu_with(&p, &opts).unwrap_err(), "imu0.csv");
        assert_eq!(line, 2);
        assert!(msg.contains("seconds in a nanosecond column"), "{msg}");
    }
    // A headerless file starting with a NaN line: data, rejected, not swallowed as a header.
    let p = dir.join("groundtruth.txt");
    std::fs::write(&p, "nan 0 0 0 0 0 0 1\n1.0 0 0 0 0 0 0 1\n").unwrap();
    let (line, msg) = line_error(uzh::read_groundtruth(&p).unwrap_err(), "groundtruth.txt");
    assert_eq!(line, 1);
    assert!(msg.contains("not a finite number"), "{msg}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn implausible_imu_values_are_refused_or_dropped_and_reported() {
    let dir = tempdir("plausible");
    let p = dir.join("imu.txt");
    // Accelerometer first by mistake: the "gyro" reads gravity, the "acc" ~0; line 4 has a
    // 200 rad/s rate (deg/s?).
    std::fs::write(
        &p,
        "0 1.000 0.1 0.2 9.8 0.01 0.02 0.03\n1 1.001 0.1 0.2 9.8 0.01 0.02 0.03\n\
         2 1.002 0.1 0.2 9.8 0.01 0.02 0.03\n3 1.003 200 0.2 9.8 0.01 0.02 0.03\n",
    )
    .unwrap();
    // Beyond the full scale: strictly an error naming the line and the repair.
    let e = uzh::read_imu_with(&p, &ReadOptions::default()).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("imu.txt:4") && msg.contains("beyond a drone IMU's full scale"),
        "{msg}"
    );
    assert!(msg.contains("--drop-implausible-samples"), "{msg}");
    // Repaired: the sample is dropped and reported on its line; the swap is still noticed.
    let drop = ReadOptions {
        drop_implausible_samples: true,
        ..ReadOptions::default()
    };
    let r = uzh::read_imu_with(&p, &drop).unwrap();
    assert_eq!(r.data.len(), 3);
    let dropped: Vec<_> = r
        .problems
        .iter()
        .filter(|p| p.kind == ProblemKind::DroppedImplausible)
        .collect();
    assert_eq!(dropped.len(), 1, "{:?}", r.problems);
    assert_eq!(dropped[0].line, Some(4));
    assert!(dropped[0].kind.is_repair());
    let imp: Vec<_> = r
        .problems
        .iter()
        .filter(|p| p.kind == ProblemKind::Implausible)
        .collect();
    assert_eq!(imp.len(), 1, "{imp:?}");
    assert!(imp[0].message.contains("swapped"), "{}", imp[0].message);
    // A bit flip (1e30 rad/s) and a non-finite-free but absurd accelerometer: both refused.
    std::fs::write(
        &p,
        "0 1.000 0.01 0.02 0.03 0.1 0.2 9.8
1 1.001 1e30 0.02 0.03 0.1 0.2 9.8
",
    )
    .unwrap();
    let msg = uzh::read_imu_with(&p, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("imu.txt:2") && msg.contains("1.0000e30"),
        "{msg}"
    );
    std::fs::write(
        &p,
        "0 1.000 0.01 0.02 0.03 0.1 0.2 9.8
1 1.001 0.01 0.02 0.03 0.1 0.2 300
",
    )
    .unwrap();
    let msg = uzh::read_imu_with(&p, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("imu.txt:2") && msg.contains("specific force"),
        "{msg}"
    );
    // A hovering IMU in the right order is not flagged.
    std::fs::write(
        &p,
        "0 1.000 0.01 0.02 0.03 0.1 0.2 9.8\n1 1.001 0.01 0.02 0.03 0.1 0.2 9.8\n",
    )
    .unwrap();
    let r = uzh::read_imu_with(&p, &ReadOptions::default()).unwrap();
    assert!(r.problems.is_empty(), "{:?}", r.problems);
    std::fs::remove_dir_all(dir).unwrap();
}

/// Repeated and backwards timestamps: strictly an error on the first one (naming the option
/// that repairs it); with `drop_nonincreasing_samples` each such sample is dropped and
/// reported on its line, the first of a repeated time and everything after the last kept
/// sample are kept, and a malformed line is still an error.
#[test]
fn nonincreasing_samples_are_an_error_or_dropped_and_reported_line_by_line() {
    let dir = tempdir("nonincreasing");
    let p = dir.join("imu.txt");
    // Lines 2–9 (line 1 is the header): 1.003 repeats on line 5, line 7 goes back to 1.002.
    std::fs::write(
        &p,
        "# id timestamp ang_vel_x ang_vel_y ang_vel_z lin_acc_x lin_acc_y lin_acc_z\n\
         0 1.000 0 0 0 0 0 9.8\n1 1.001 0 0 0 0 0 9.8\n2 1.002 0 0 0 0 0 9.8\n\
         3 1.003 0 0 0 0 0 9.8\n4 1.003 9 9 9 9 9 9\n5 1.004 0 0 0 0 0 9.8\n\
         6 1.002 0 0 0 0 0 9.8\n7 1.005 0 0 0 0 0 9.8\n",
    )
    .unwrap();
    let (line, msg) = line_error(uzh::read_imu(&p).unwrap_err(), "imu.txt");
    assert_eq!(line, 6);
    assert!(
        msg.contains("duplicate timestamp") && msg.contains("drop-nonincreasing-samples"),
        "{msg}"
    );
    let drop = ReadOptions {
        drop_nonincreasing_samples: true,
        ..ReadOptions::default()
    };
    let r = uzh::read_imu_with(&p, &drop).unwrap();
    let t: Vec<f64> = r.data.iter().map(|s| s.t_s).collect();
    assert_eq!(t, [1.000, 1.001, 1.002, 1.003, 1.004, 1.005]);
    assert_eq!(
        r.data[3].acc_m_s2.z, 9.8,
        "the first of a repeated time is kept"
    );
    let dropped: Vec<_> = r
        .problems
        .iter()
        .filter(|p| p.kind == ProblemKind::DroppedSample)
        .collect();
    assert_eq!(dropped.len(), 2, "{:?}", r.problems);
    assert_eq!((dropped[0].line, dropped[1].line), (Some(6), Some(8)));
    assert!(
        dropped[0]
            .message
            .contains("repeats the timestamp 1.003 s of line 5")
    );
    assert!(
        dropped[1]
            .message
            .contains("goes back from the timestamp 1.004 s of line 7")
    );
    assert!(dropped.iter().all(|d| d.kind.is_repair() && d.file == p));
    assert_eq!(r.stats.samples, 6);

    // A dropped line is still parsed: garbage in it is an error, not a silent drop.
    let text = std::fs::read_to_string(&p)
        .unwrap()
        .replace("4 1.003 9 9 9", "4 1.003 x 9 9");
    std::fs::write(&p, text).unwrap();
    let (line, msg) = line_error(uzh::read_imu_with(&p, &drop).unwrap_err(), "imu.txt");
    assert_eq!(line, 6);
    assert!(msg.contains("ang_vel_x"), "{msg}");

    // Ground truth and EuRoC's nanosecond IMU go through the same rule.
    let g = dir.join("groundtruth.txt");
    std::fs::write(
        &g,
        "# timestamp tx ty tz qx qy qz qw\n0.0 0 0 0 0 0 0 1\n0.1 1 0 0 0 0 0 1\n\
         0.1 2 0 0 0 0 0 1\n0.2 3 0 0 0 0 0 1\n",
    )
    .unwrap();
    let (line, _) = line_error(uzh::read_groundtruth(&g).unwrap_err(), "groundtruth.txt");
    assert_eq!(line, 4);
    let r = uzh::read_groundtruth_with(&g, &drop).unwrap();
    assert_eq!(r.data.len(), 3);
    assert_eq!(r.data[1].position_m.x, 1.0);
    assert_eq!(r.problems[0].line, Some(4));
    let e = dir.join("imu0.csv");
    std::fs::write(
        &e,
        "#timestamp [ns],w_x,w_y,w_z,a_x,a_y,a_z\n1000000000,0,0,0,0,0,9.8\n\
         1005000000,0,0,0,0,0,9.8\n1005000000,0,0,0,0,0,9.8\n1010000000,0,0,0,0,0,9.8\n",
    )
    .unwrap();
    assert!(euroc::read_imu_with(&e, &ReadOptions::default()).is_err());
    let r = euroc::read_imu_with(&e, &drop).unwrap();
    assert_eq!(r.data.len(), 3);
    assert_eq!(r.problems[0].line, Some(4));

    // Beyond 50 drops the rest are summarised in one problem.
    let mut many = String::from("# timestamp tx ty tz qx qy qz qw\n");
    for i in 0..120 {
        let t = if i % 2 == 0 { i as f64 } else { (i - 1) as f64 };
        many.push_str(&format!("{t} 0 0 0 0 0 0 1\n"));
    }
    std::fs::write(&g, many).unwrap();
    let r = uzh::read_groundtruth_with(&g, &drop).unwrap();
    assert_eq!(r.data.len(), 60);
    assert_eq!(r.problems.len(), 51);
    assert_eq!(r.problems[50].line, None);
    assert!(r.problems[50].message.starts_with("60 samples dropped"));
    std::fs::remove_dir_all(dir).unwrap();
}
