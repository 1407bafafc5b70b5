//! Renders every figure type from synthetic data and checks each PNG exists, is a PNG and is
//! far from blank (a white 1600×1300 image compresses to a few kB; a drawn figure is tens of
//! kB). Set `EXP_FIGURE_DIR` to keep the images for inspection.

use experiments::figures::*;
use experiments::metrics::{calibration_curve, integrate_displacements, integrate_variances};
use nalgebra::Vector3;
use std::path::PathBuf;

fn out_dir(name: &str) -> PathBuf {
    let d = match std::env::var_os("EXP_FIGURE_DIR") {
        Some(base) => PathBuf::from(base).join(name),
        None => {
            std::env::temp_dir().join(format!("experiments-figures-{}-{name}", std::process::id()))
        }
    };
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn lap(t: f64) -> Vector3<f64> {
    Vector3::new(
        6.0 * (0.45 * t).sin() + 0.3 * t,
        3.0 * (0.9 * t).sin(),
        1.2 + 0.4 * (0.6 * t).sin(),
    )
}

/// A deterministic pseudo-random walk (no RNG crate needed): a fixed sum of sines.
fn wobble(t: f64, k: usize) -> f64 {
    let k = k as f64;
    0.6 * (1.7 * t + k).sin() + 0.3 * (3.1 * t + 2.0 * k).sin()
}

fn assert_png(p: &std::path::Path) {
    let size = std::fs::metadata(p).unwrap().len();
    assert!(
        is_nontrivial_png(p, 20_000),
        "{} is not a non-trivial PNG ({size} bytes)",
        p.display()
    );
    // No temporary left behind.
    let dir = p.parent().unwrap();
    assert!(std::fs::read_dir(dir).unwrap().all(|e| {
        !e.unwrap()
            .file_name()
            .to_string_lossy()
            .ends_with(".tmp.png")
    }));
}

#[test]
fn renders_every_figure_type() {
    let dir = out_dir("all");
    // (a) Fig. 3: GT at 50 Hz over 30 s; network at 1 Hz, displacements with an error.
    let gt_t: Vec<f64> = (0..1500).map(|i| i as f64 / 50.0).collect();
    let gt: Vec<_> = gt_t.iter().map(|&t| lap(t)).collect();
    let d: Vec<Vector3<f64>> = (1..=30)
        .map(|k| {
            lap(k as f64) - lap(k as f64 - 1.0)
                + 0.15
                    * Vector3::new(
                        wobble(k as f64, 0),
                        wobble(k as f64, 1),
                        0.3 * wobble(k as f64, 2),
                    )
        })
        .collect();
    let pred = integrate_displacements(lap(0.0), &d);
    let var = integrate_variances(&vec![Vector3::new(0.04, 0.02, 0.005); 30]);
    let sigma: Vec<_> = var.iter().map(|v| v.map(f64::sqrt)).collect();
    let pred_t: Vec<f64> = (0..=30).map(|k| k as f64).collect();
    let p = dir.join("xyz_bands.png");
    plot_xyz_bands(
        &p,
        &XyzBandsFigure {
            title: "indoor_forward_6 — ICD-Net positions from IMU only (1 Hz)",
            gt_t_s: &gt_t,
            gt: &gt,
            pred_t_s: &pred_t,
            pred: &pred,
            pred_sigma: &sigma,
            band_label: "±1σ calibrated",
            second_band: Some(("±1σ raw", &sigma)),
            simulated: true,
        },
    )
    .unwrap();
    assert_png(&p);

    // (b) and (c): baseline and ICD estimates at 10 Hz.
    let ref_tr = NamedTrajectory {
        name: "ground truth".into(),
        t_s: gt_t.clone(),
        positions: gt.clone(),
    };
    let est_t: Vec<f64> = (0..300).map(|i| i as f64 / 10.0).collect();
    let base = NamedTrajectory {
        name: "baseline (VINS-Fusion)".into(),
        t_s: est_t.clone(),
        positions: est_t
            .iter()
            .map(|&t| lap(t) + Vector3::new(0.05 * t * wobble(t, 3).abs(), 0.04 * t, 0.01 * t))
            .collect(),
    };
    let icd = NamedTrajectory {
        name: "ICD-Net".into(),
        t_s: est_t.clone(),
        positions: est_t
            .iter()
            .map(|&t| lap(t) + 0.1 * Vector3::new(wobble(t, 4), wobble(t, 5), 0.2 * wobble(t, 6)))
            .collect(),
    };
    let p = dir.join("trajectories.png");
    let fig = TrajectoryFigure {
        title: "indoor_forward_6 — baseline vs ICD-Net",
        ground_truth: &ref_tr,
        estimates: vec![(&base, BASELINE_COLOR), (&icd, ICD_COLOR)],
        blackout_s: None,
        nn_active_end_s: Some(10.0),
        simulated: true,
    };
    plot_trajectories(&p, &fig).unwrap();
    assert_png(&p);
    let p = dir.join("blackout.png");
    plot_trajectories(
        &p,
        &TrajectoryFigure {
            title: "indoor_forward_3 — camera blackout",
            blackout_s: Some((12.0, 18.5)),
            ..fig.clone()
        },
    )
    .unwrap();
    assert_png(&p);

    // (d) training curves: losses falling, NLL going negative in phase 2, lr halving.
    let mut rows = Vec::new();
    let mut lr = 0.002;
    for e in 1..=300 {
        let ef = e as f64;
        if e % 60 == 0 {
            lr *= 0.5;
        }
        let phase = if e <= 100 { 1 } else { 2 };
        let l1 = 0.2 + 1.5 * (-ef / 40.0).exp();
        let nll = if phase == 2 {
            2.0 * (-(ef - 100.0) / 30.0).exp() - 1.5
        } else {
            f64::NAN
        };
        rows.push(icd_train::metrics::EpochMetrics {
            epoch: e,
            phase,
            lr,
            train: [l1 * 1.1, l1, l1 * 1.3, nll, 0.01 * (-ef / 80.0).exp()],
            val: [
                l1 * 1.2,
                l1 * 1.05,
                l1 * 1.35,
                nll + 0.1,
                0.01 * (-ef / 80.0).exp(),
            ],
            val_cal_nll: nll + 0.05,
            seconds: 2.5,
        });
    }
    let csv = icd_train::metrics::to_csv(&rows);
    let mpath = dir.join("metrics.csv");
    std::fs::write(&mpath, csv).unwrap();
    let m = TrainingMetrics::read_csv(&mpath).unwrap();
    let p = dir.join("training.png");
    plot_training_curves(
        &p,
        "ICD-Net training (paper schedule)",
        &m,
        &TrainingCurvesOptions {
            simulated: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert_png(&p);

    // (e) calibration: σ too small by 2× on x, right on y, too large on z.
    let e: Vec<Vector3<f64>> = (0..400)
        .map(|i| {
            Vector3::new(
                wobble(i as f64 * 0.37, 7) * 2.0,
                wobble(i as f64 * 0.53, 8),
                0.3 * wobble(i as f64 * 0.71, 9),
            )
        })
        .collect();
    let lv = vec![Vector3::new(0.0, (0.45f64).ln(), 0.0); 400];
    let levels: Vec<f64> = (0..20)
        .map(|i| i as f64 / 20.0)
        .chain([0.975, 0.99])
        .collect();
    let c = calibration_curve(&e, &lv, &levels).unwrap();
    // The same errors against σ twice as large: the raw curve lies above the calibrated one.
    let wide: Vec<Vector3<f64>> = lv.iter().map(|l| l.add_scalar(4f64.ln())).collect();
    let raw = calibration_curve(&e, &wide, &levels).unwrap();
    let p = dir.join("calibration.png");
    plot_calibration_panels(
        &p,
        "Calibration of the predicted σ (test windows)",
        &[CalibrationPanel {
            name: "a network".into(),
            raw,
            calibrated: c,
        }],
        true,
    )
    .unwrap();
    assert_png(&p);
    if std::env::var_os("EXP_FIGURE_DIR").is_none() {
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn bad_figure_input_is_an_error_and_leaves_no_file() {
    let dir = out_dir("bad");
    let p = dir.join("bad.png");
    let t = [0.0, 1.0];
    let g = [Vector3::zeros(), Vector3::new(f64::NAN, 0.0, 0.0)];
    let e = plot_xyz_bands(
        &p,
        &XyzBandsFigure {
            title: "x",
            gt_t_s: &t,
            gt: &g,
            pred_t_s: &t,
            pred: &g,
            pred_sigma: &g,
            band_label: "±1σ",
            second_band: None,
            simulated: false,
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("non-finite"), "{e}");
    assert!(!p.exists());
    if std::env::var_os("EXP_FIGURE_DIR").is_none() {
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn tracks_figure_over_an_image_and_without_one() {
    let dir = out_dir("tracks");
    // A 346×260 frame with a gradient and a few bright squares, and points of every length class.
    let (w, h) = (346usize, 260usize);
    let mut data = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let square = (x / 40 + y / 40) % 2 == 0;
            data[y * w + x] = if square { 200 } else { (40 + x / 3) as u8 };
        }
    }
    let image = icd_data::image::GrayImage::from_vec(w, h, data).unwrap();
    let points: Vec<TrackPoint> = (0..60)
        .map(|k| {
            let (u, v) = (10.0 + (k % 10) as f64 * 33.0, 15.0 + (k / 10) as f64 * 40.0);
            TrackPoint {
                u_px: u,
                v_px: v,
                previous_px: (k % 7 != 0).then_some((u - 4.0, v + 2.0)),
                length: [1, 3, 7, 15, 40][k % 5],
            }
        })
        .collect();
    let fig = TracksFigure {
        title: "test: frame 10 of 20 with its tracks".into(),
        subtitle: "60 points; lines: motion since the previous frame".into(),
        simulated: true,
        width_px: w as u32,
        height_px: h as u32,
        image: Some(&image),
        points: points.clone(),
    };
    let with_image = dir.join("tracks_image.png");
    plot_frame_tracks(&with_image, &fig).unwrap();
    assert_png(&with_image);
    let without = dir.join("tracks_no_image.png");
    plot_frame_tracks(
        &without,
        &TracksFigure {
            image: None,
            ..fig.clone()
        },
    )
    .unwrap();
    assert_png(&without);
    // An image of another size than the frame is refused, and nothing is written.
    let small = icd_data::image::GrayImage::new(10, 10);
    let bad = dir.join("tracks_bad.png");
    assert!(
        plot_frame_tracks(
            &bad,
            &TracksFigure {
                image: Some(&small),
                ..fig
            }
        )
        .is_err()
    );
    assert!(!bad.exists());
}
