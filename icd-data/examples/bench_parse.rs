//! Parse-speed benchmark of the strict IMU readers (prints figures; not a test).
//!
//! `cargo run --release -p icd-data --example bench_parse [LINES]`
//!
//! Writes a UZH-FPV `imu.txt` of LINES samples (default 2,000,000; 1 kHz, values with the
//! writer's 7 decimals) to the temp directory, reads it back five times and reports the best
//! and median lines per second; then a `features.txt` of about as many lines (40 Hz frames of
//! 150 features), and the real EuRoC `imu0.csv` when the shared data is present. Reading includes the file read, UTF-8 check, validation and rate/gap stats.

use icd_data::dataset::{ReadOptions, shared_data_dir};
use icd_data::formats::features::{read_features, write_features};
use icd_data::formats::{euroc, uzh};
use icd_data::{CameraFrame, FeatureObservation, ImuSample};
use nalgebra::Vector3;
use std::path::Path;
use std::time::Instant;

/// CPU time of this process \[s\] from `/proc/self/stat` (Linux; `None` elsewhere). Wall
/// time on a shared machine measures the other jobs too; CPU time measures the parser.
fn cpu_time_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the `(comm)`: state is field 3, utime 14, stime 15 (clock ticks, 100 Hz on
    // Linux by default).
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

fn time_reads(label: &str, lines: usize, mut read: impl FnMut() -> usize) {
    let mut secs = Vec::new();
    let cpu0 = cpu_time_s();
    for _ in 0..5 {
        let t = Instant::now();
        let n = read();
        secs.push(t.elapsed().as_secs_f64());
        assert_eq!(n, lines, "{label}: read a different number of samples");
    }
    let cpu = cpu0.zip(cpu_time_s()).map(|(a, b)| b - a);
    secs.sort_by(f64::total_cmp);
    println!(
        "{label}: {lines} lines, wall best {:.3} s = {:.2} M lines/s, median {:.3} s = {:.2} M lines/s",
        secs[0],
        lines as f64 / secs[0] / 1e6,
        secs[2],
        lines as f64 / secs[2] / 1e6
    );
    if let Some(cpu) = cpu.filter(|c| *c > 0.0) {
        println!(
            "    CPU time {cpu:.2} s for 5 reads = {:.2} M lines per CPU-second",
            5.0 * lines as f64 / cpu / 1e6
        );
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let lines: usize = match std::env::args().nth(1) {
        Some(a) => a.parse()?,
        None => 2_000_000,
    };
    let dir = std::env::temp_dir().join(format!("icd-bench-parse-{}", std::process::id()));
    let path = dir.join("imu.txt");
    let samples: Vec<ImuSample> = (0..lines)
        .map(|i| {
            let t = 1_540_820_265.0 + i as f64 * 1e-3;
            let s = (i as f64 * 0.37).sin();
            ImuSample {
                t_s: t,
                gyro_rad_s: Vector3::new(0.1 * s, -0.2 * s, 1.5 * s),
                acc_m_s2: Vector3::new(2.0 * s, 0.3 - s, 9.81 + s),
            }
        })
        .collect();
    uzh::write_imu(&path, &samples, &[])?;
    let mb = std::fs::metadata(&path)?.len() as f64 / 1e6;
    println!("synthetic imu.txt: {mb:.1} MB");
    time_reads("uzh::read_imu (synthetic imu.txt)", lines, || {
        uzh::read_imu(&path).map(|v| v.len()).unwrap_or(0)
    });

    // features.txt: 40 Hz frames with 150 tracked features each (a simulated sequence of
    // `lines / 6000` seconds would have about this many observations per IMU line / 6).
    let n_frames = (lines / 150).max(1);
    let frames: Vec<CameraFrame> = (0..n_frames)
        .map(|f| CameraFrame {
            t_s: 1_540_820_265.0 + f as f64 * 0.025,
            features: (0..150)
                .map(|k| FeatureObservation {
                    id: (f / 20 * 150 + k) as u64,
                    x: 0.001 * k as f64,
                    y: -0.3,
                    u_px: 170.0 + k as f64,
                    v_px: 130.5,
                    vx_per_s: 0.01,
                    vy_per_s: -0.02,
                })
                .collect(),
        })
        .collect();
    let fpath = dir.join("features.txt");
    write_features(&fpath, &frames, &[])?;
    // Frame times as images.txt would give them (written with 6 decimals).
    let times: Vec<f64> = frames
        .iter()
        .map(|f| format!("{:.6}", f.t_s).parse().unwrap_or(f.t_s))
        .collect();
    time_reads(
        "features::read_features (synthetic)",
        n_frames * 150,
        || {
            read_features(&fpath, &times)
                .map(|f| f.iter().map(|f| f.features.len()).sum())
                .unwrap_or(0)
        },
    );
    std::fs::remove_dir_all(&dir)?;

    match shared_data_dir() {
        Some(d) => {
            let p = d.join("euroc/MH_01_easy/imu0.csv");
            let n = euroc::read_imu(&p)?.len();
            time_reads("euroc::read_imu (real MH_01 imu0.csv)", n, || {
                euroc::read_imu_with(Path::new(&p), &ReadOptions::default())
                    .map(|v| v.data.len())
                    .unwrap_or(0)
            });
        }
        None => println!("shared data not found: real EuRoC file skipped"),
    }
    Ok(())
}
