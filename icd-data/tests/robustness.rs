//! Bad input never panics: seeded random corruptions of valid files (bytes deleted, inserted,
//! replaced, lines duplicated or swapped) go through every reader and through dataset loading;
//! each must return `Ok` or a `DataError`, and every error that points at a line must point at
//! a line the file has.

use icd_data::DataError;
use icd_data::dataset::{ReadOptions, load_sequence_with};
use icd_data::formats::{euroc, features, tum, uzh};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

const UZH_IMU: &str = "# id timestamp ang_vel_x ang_vel_y ang_vel_z lin_acc_x lin_acc_y lin_acc_z\n\
0 10.000000 0.1 0.2 0.3 1.0 2.0 9.81\n1 10.001000 0.1 0.2 0.3 1.0 2.0 9.81\n\
2 10.002000 0.1 0.2 0.3 1.0 2.0 9.81\n3 10.003000 0.1 0.2 0.3 1.0 2.0 9.81\n\
4 10.004000 0.1 0.2 0.3 1.0 2.0 9.81\n";
const GT: &str = "# timestamp tx ty tz qx qy qz qw\n10.000 0 0 0 0 0 0 1\n10.002 0.1 0 0 0 0 0.0998 0.995\n\
10.004 0.2 0 0 0 0 0.1987 0.98\n10.006 0.3 0 0 0 0 0.2955 0.9553\n";
const EUROC: &str = "#timestamp [ns],w_x,w_y,w_z,a_x,a_y,a_z\n10000000000,0,0,0,0,0,9.8\n\
10005000000,0,0,0,0,0,9.8\n1.0010E+010,0,0,0,0,0,9.8\n10015000000,0,0,0,0,0,9.8\n,,,,,,\n";
const IMAGES: &str = "# id timestamp image_name\n0 10.000000 a.png\n1 10.003000 b.png\n";
const FEATURES: &str = "# timestamp feature_id x y u v vx vy\n10.000000 1 0.1 0.2 10 20 0 0\n\
10.000000 2 0.1 0.2 10 20 0 0\n10.003000 1 0.1 0.2 10 20 0 0\n";

/// Bytes that make parsers take unusual paths.
const NASTY: &[&[u8]] = &[
    b",",
    b" ",
    b"\t",
    b"\r",
    b"\n",
    b"#",
    b"e",
    b"E+",
    b".",
    b"-",
    b"nan",
    b"inf",
    b"\0",
    b"\xff",
    b"\xc3",
    "é".as_bytes(),
    b"1e400",
    b"99999999999999999999999",
    b"timestamp",
];

fn corrupt(rng: &mut ChaCha8Rng, src: &[u8]) -> Vec<u8> {
    let mut b = src.to_vec();
    for _ in 0..rng.random_range(1..4) {
        let at = rng.random_range(0..=b.len());
        match rng.random_range(0..5) {
            0 => {
                let end = (at + rng.random_range(1..12)).min(b.len());
                b.drain(at..end);
            }
            1 => {
                let s = NASTY[rng.random_range(0..NASTY.len())];
                b.splice(at..at, s.iter().copied());
            }
            2 if at < b.len() => b[at] = rng.random(),
            3 => {
                // Duplicate a line (duplicate timestamps, repeated headers).
                let text = b.clone();
                let lines: Vec<&[u8]> = text.split(|&c| c == b'\n').collect();
                let l = lines[rng.random_range(0..lines.len())];
                let mut ins = l.to_vec();
                ins.push(b'\n');
                b.splice(at..at, ins);
            }
            _ => b.truncate(at),
        }
    }
    b
}

fn check<T>(what: &str, case: usize, bytes: &[u8], r: Result<T, DataError>) {
    if let Err(DataError::Parse { line, .. } | DataError::Invalid { line, .. }) = r {
        let lines = bytes.split(|&c| c == b'\n').count();
        assert!(
            line >= 1 && line <= lines,
            "{what} case {case}: error at line {line} of {lines}"
        );
    }
}

#[test]
fn corrupted_files_give_errors_not_panics() {
    let dir = std::env::temp_dir().join(format!("icd-robust-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(20260101);
    let clean = ReadOptions {
        clean_spreadsheet_damage: true,
        ..ReadOptions::default()
    };
    let frame_times = [10.0, 10.003];
    for case in 0..300 {
        let files: [(&str, &str); 5] = [
            ("imu.txt", UZH_IMU),
            ("groundtruth.txt", GT),
            ("imu0.csv", EUROC),
            ("images.txt", IMAGES),
            ("features.txt", FEATURES),
        ];
        // A fresh directory per case: rewriting a file in place (truncate + write) makes ext4
        // flush it to disk on close, which turns this test I/O-bound.
        let seq = dir.join(format!("s{case}"));
        std::fs::create_dir_all(&seq).unwrap();
        for (name, src) in files {
            let bytes = corrupt(&mut rng, src.as_bytes());
            let p = seq.join(name);
            std::fs::write(&p, &bytes).unwrap();
            let res = catch_unwind(AssertUnwindSafe(|| {
                let p: &Path = &p;
                match name {
                    "imu.txt" => {
                        check(name, case, &bytes, uzh::read_imu(p));
                        check(name, case, &bytes, uzh::read_imu_with(p, &clean));
                    }
                    "groundtruth.txt" => {
                        check(name, case, &bytes, uzh::read_groundtruth(p));
                        check(name, case, &bytes, tum::read_tum(p));
                    }
                    "imu0.csv" => {
                        check(name, case, &bytes, euroc::read_imu(p));
                        check(name, case, &bytes, euroc::read_imu_with(p, &clean));
                    }
                    "images.txt" => check(name, case, &bytes, uzh::read_images(p)),
                    _ => check(name, case, &bytes, features::read_features(p, &frame_times)),
                }
            }));
            assert!(
                res.is_ok(),
                "{name} case {case} panicked on:\n{}",
                String::from_utf8_lossy(&bytes)
            );
        }
        // The whole sequence directory (UZH layout wins; frames from images + features).
        let res = catch_unwind(AssertUnwindSafe(|| {
            let _ = load_sequence_with(&seq, &clean);
        }));
        assert!(res.is_ok(), "load_sequence case {case} panicked");
        std::fs::remove_dir_all(&seq).unwrap();
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
