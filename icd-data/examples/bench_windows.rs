//! Window-building benchmark on a paper-sized dataset (prints figures; not a test).
//!
//! `cargo run --release -p icd-data --example bench_windows`
//!
//! Uses the 16 real UZH-FPV ground-truth trajectories (shared data) with a 1 kHz IMU stream of
//! placeholder values spanning each (window cutting does not look at the IMU values), applies
//! the paper split and times `build_windows` with `WindowConfig::default()`, then
//! `NormalizationStats::compute` on the training windows.

use icd_data::dataset::{Dataset, read_groundtruth, shared_data_dir};
use icd_data::split::SplitSpec;
use icd_data::windows::{NormalizationStats, WindowConfig, build_windows};
use icd_data::{ImuSample, Sequence};
use nalgebra::Vector3;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let Some(data) = shared_data_dir() else {
        println!("shared data not found: nothing to measure");
        return Ok(());
    };
    let root = data.join("uzh-fpv-gt");
    let mut names: Vec<String> = std::fs::read_dir(&root)?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let t = Instant::now();
    let mut sequences = Vec::new();
    for name in names {
        let gt = read_groundtruth(&root.join(&name).join("groundtruth.txt"))?;
        let (t0, t1) = (gt[0].t_s, gt[gt.len() - 1].t_s);
        let n = ((t1 - t0) * 1000.0).floor() as usize;
        let imu = (0..=n)
            .map(|i| ImuSample {
                t_s: t0 + i as f64 * 1e-3,
                gyro_rad_s: Vector3::new(0.0, 0.0, 0.1),
                acc_m_s2: Vector3::new(0.0, 0.0, 9.81),
            })
            .collect();
        sequences.push(Sequence {
            name,
            imu,
            groundtruth: gt,
            ..Default::default()
        });
    }
    let ds = Dataset { root, sequences };
    println!(
        "read 16 ground-truth files and made 1 kHz IMU streams in {:.2} s",
        t.elapsed().as_secs_f64()
    );
    let split = SplitSpec::paper().apply(&ds)?;
    let t = Instant::now();
    let set = build_windows(&ds, &split, &WindowConfig::default())?;
    let build_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let stats = NormalizationStats::compute(&set.train)?;
    let norm_s = t.elapsed().as_secs_f64();
    let floats: usize = [&set.train, &set.validation, &set.test]
        .iter()
        .flat_map(|v| v.iter())
        .map(|w| w.imu.len() + w.velocities_m_s.len())
        .sum();
    println!(
        "build_windows (paper split, T = {}): train {}, validation {}, test {} windows in {build_s:.2} s ({:.0} MB of f32)",
        set.samples,
        set.train.len(),
        set.validation.len(),
        set.test.len(),
        floats as f64 * 4.0 / 1e6
    );
    println!(
        "NormalizationStats::compute over the training windows: {norm_s:.3} s (acc_z mean {:.3})",
        stats.mean[2]
    );
    Ok(())
}
