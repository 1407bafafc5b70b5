//! Cost of the displacement factor's window IMU (`WindowPreintegration`): one 1-s, 1-kHz window
//! integrated with the coarse covariance grid (the default 10 ms and other steps), against the
//! VINS full-rate 15×15 `Preintegration` over the same samples. A benchmark (prints figures),
//! not a test.
//!
//! ```sh
//! cargo run --release -p icd-slam --example bench_window
//! ```

use icd_slam::preintegration::{ImuNoise, Preintegration};
use icd_slam::synthetic::LissajousTrajectory;
use icd_slam::window_preintegration::WindowPreintegration;
use nalgebra::Vector3;
use std::time::Instant;

fn main() {
    let traj = LissajousTrajectory::aggressive();
    let samples = traj.imu(2.0, 3.0, 1000.0);
    let noise = ImuNoise {
        acc_n: 4.47,
        gyr_n: 2.24,
        acc_w: 0.063,
        gyr_w: 1.3e-3,
    };
    let (ba, bg) = (
        Vector3::new(0.1, -0.05, 0.2),
        Vector3::new(0.01, 0.0, -0.02),
    );
    let reps = 400;
    let time = |f: &mut dyn FnMut()| {
        // Warm-up, then the median of five batches.
        f();
        let mut per: Vec<f64> = (0..5)
            .map(|_| {
                let t = Instant::now();
                for _ in 0..reps {
                    f();
                }
                t.elapsed().as_secs_f64() / reps as f64 * 1e6
            })
            .collect();
        per.sort_by(f64::total_cmp);
        per[2]
    };
    println!(
        "one 1-s window at 1 kHz ({} samples), median of 5 × {reps} [µs]:",
        samples.len()
    );
    for step in [0.0, 0.005, 0.01, 0.02] {
        let us = time(&mut || {
            let w = WindowPreintegration::new(samples.clone(), ba, bg, noise, step).unwrap();
            std::hint::black_box(w.backward_covariance());
        });
        let label = if step == 0.0 {
            "every sample".to_string()
        } else {
            format!("{:.0} ms blocks", step * 1e3)
        };
        println!("  WindowPreintegration, covariance on {label:>13}: {us:8.1}");
    }
    let us = time(&mut || {
        let mut p = Preintegration::new(samples[0].acc_m_s2, samples[0].gyro_rad_s, ba, bg, noise);
        for k in 1..samples.len() {
            p.push(
                samples[k].t_s - samples[k - 1].t_s,
                samples[k].acc_m_s2,
                samples[k].gyro_rad_s,
            )
            .unwrap();
        }
        std::hint::black_box(&p.covariance);
    });
    println!("  VINS Preintegration (15×15, every sample):        {us:8.1}");
}
