//! The front-end's per-frame cost on a list of PNG frames: CLAHE + LK (forward and backward) +
//! mask + Shi–Tomasi top-up + lifting, one core, decoding outside the timed part. Prints JSON
//! (`frame_ms`, `features` per frame) for `frontend_vs_opencv.py`, which runs it alternately
//! with OpenCV on the same frames.
//!
//! ```text
//! cargo build --release -p icd-slam --example bench_frontend
//! target/release/examples/bench_frontend --list frames.txt [--json]
//! ```
//! The camera model only lifts points (not timed separately): EuRoC cam0's calibration for
//! 752-px frames, a Davis-like pinhole otherwise.

use anyhow::{Context, Result, bail};
use icd_data::image::read_png_gray;
use icd_data::{CameraCalibration, DistortionModel};
use icd_slam::frontend::camera::CameraModel;
use icd_slam::frontend::{FeatureTracker, TrackerConfig};
use std::time::Instant;

fn calibration(width: usize, height: usize) -> CameraCalibration {
    let (fx, fy, cx, cy, model, k) = if width == 752 {
        // EuRoC cam0 (mav0/cam0/sensor.yaml).
        let k = [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05];
        (
            458.654,
            457.296,
            367.215,
            248.375,
            DistortionModel::Radtan,
            k,
        )
    } else {
        let (w, h) = (width as f64, height as f64);
        (
            0.5 * w,
            0.5 * w,
            0.5 * w,
            0.5 * h,
            DistortionModel::None,
            [0.0; 4],
        )
    };
    CameraCalibration {
        width_px: width as u32,
        height_px: height as u32,
        fx,
        fy,
        cx,
        cy,
        distortion_model: model,
        distortion: k,
        t_imu_cam_translation_m: [0.0; 3],
        t_imu_cam_quaternion_xyzw: [0.0, 0.0, 0.0, 1.0],
        timeshift_cam_imu_s: 0.0,
        rate_hz: 30.0,
    }
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let list = match args.iter().position(|a| a == "--list") {
        Some(i) => args.get(i + 1).context("--list needs a file")?,
        None => bail!("usage: bench_frontend --list FRAMES.txt [--json]"),
    };
    let json = args.iter().any(|a| a == "--json");
    let text = std::fs::read_to_string(list).with_context(|| format!("reading {list}"))?;
    let mut images = Vec::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        images.push(read_png_gray(std::path::Path::new(line.trim()))?.image);
    }
    let first = images.first().context("no frames")?;
    let camera = CameraModel::from_calibration(&calibration(first.width, first.height));
    let config = TrackerConfig {
        rotation_prediction: false,
        ..TrackerConfig::default()
    };
    let mut tracker = FeatureTracker::new(config, camera, None);
    let (mut frame_ms, mut features) = (Vec::new(), Vec::new());
    for (i, img) in images.iter().enumerate() {
        let start = Instant::now();
        let frame = tracker.track(i as f64 / 30.0, img, None, None);
        frame_ms.push(start.elapsed().as_secs_f64() * 1e3);
        features.push(frame.left.features.len());
    }
    if json {
        println!(
            "{}",
            serde_json::json!({ "frame_ms": frame_ms, "features": features })
        );
    } else {
        let mut sorted = frame_ms[1..].to_vec();
        sorted.sort_by(f64::total_cmp);
        let n = features.iter().sum::<usize>() as f64 / features.len() as f64;
        println!(
            "{} frames, median {:.3} ms per frame (tracking frames), {n:.1} features per frame",
            images.len(),
            sorted.get(sorted.len() / 2).copied().unwrap_or(f64::NAN)
        );
    }
    Ok(())
}
