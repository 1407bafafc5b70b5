//! The visual front-end against independent truth.
//!
//! * Real EuRoC V1_01 images (a drone standing on its legs, rocking by ~0.2°): features per
//!   frame, track survival over the 4.75 s, the last frame's tracks against one homography
//!   (a static scene seen under a small rotation), stereo matches against the calibrated
//!   epipolar geometry, and the estimator binary end to end from the images.
//! * A rendered rotation-only sequence (an analytic texture on the sphere of directions seen
//!   by a known camera, exact truth for every track): tracking accuracy, and the gyroscope
//!   prediction at a racing rotation rate.
//! * Bad input: an all-black frame, a truncated PNG, an image of the wrong size.

use icd_data::image::GrayImage;
use icd_data::{CameraCalibration, CameraImages, DistortionModel, ImuSample};
use icd_slam::frontend::camera::CameraModel;
use icd_slam::frontend::epipolar::{essential_from_relative, fit_homography};
use icd_slam::frontend::stream::integrate_gyro;
use icd_slam::frontend::{FeatureTracker, TrackerConfig, track_stream};
use nalgebra::{Rotation3, Vector2, Vector3};
use std::collections::HashMap;
use std::path::PathBuf;
use std::process::Command;

fn euroc_images_dir() -> Option<PathBuf> {
    let dir = icd_data::dataset::shared_data_dir()?.join("euroc/V1_01_easy_first5s_images");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("skipped: {} not found", dir.display());
        None
    }
}

fn euroc_images() -> Option<CameraImages> {
    let dir = euroc_images_dir()?;
    Some(
        icd_data::dataset::find_camera_images(&dir)
            .expect("the real EuRoC images load")
            .expect("mav0/cam0 is found"),
    )
}

fn median(mut v: Vec<f64>) -> f64 {
    icd_data::stats::median(&mut v).expect("non-empty")
}

/// Undistorted pixel coordinates (the pinhole image of the normalised point) of a pixel.
fn undistorted_px(cam: &CameraModel, u: f64, v: f64) -> Vector2<f64> {
    cam.undistort_pixel(&Vector2::new(u, v))
        .expect("inside the lens field")
}

#[test]
fn euroc_static_scene_tracks_stay_put_and_fit_one_homography() {
    let Some(images) = euroc_images() else { return };
    let out = track_stream(&images, &[], &TrackerConfig::default()).unwrap();
    assert_eq!(out.frames.len(), 95);
    let counts: Vec<usize> = out.frames.iter().map(|f| f.features.len()).collect();
    let min = *counts.iter().min().unwrap();
    eprintln!(
        "features per frame: min {min}, first {}, last {}",
        counts[0], counts[94]
    );
    assert!(
        min >= 140,
        "at least 140 features per frame, got {counts:?}"
    );

    let first = &out.frames[0];
    let last = &out.frames[94];
    let last_by_id: HashMap<u64, (f64, f64)> = last
        .features
        .iter()
        .map(|o| (o.id, (o.u_px, o.v_px)))
        .collect();
    let alive: Vec<_> = first
        .features
        .iter()
        .filter_map(|o| last_by_id.get(&o.id).map(|&p| ((o.u_px, o.v_px), p)))
        .collect();
    let survival = alive.len() as f64 / first.features.len() as f64;
    eprintln!(
        "first-frame tracks alive at the last frame: {:.1} %",
        100.0 * survival
    );
    assert!(
        survival >= 0.9,
        "{:.3} of the first frame's tracks alive",
        survival
    );

    // A static scene under a small rotation: undistorted first → last positions are related by
    // one homography (K R K⁻¹).
    let c = &images.cam0.calibration;
    let cam = CameraModel::from_calibration(c);
    let x0: Vec<Vector2<f64>> = alive
        .iter()
        .map(|(a, _)| undistorted_px(&cam, a.0, a.1))
        .collect();
    let x1: Vec<Vector2<f64>> = alive
        .iter()
        .map(|(_, b)| undistorted_px(&cam, b.0, b.1))
        .collect();
    let h = fit_homography(&x0, &x1).expect("a homography fits");
    let residuals: Vec<f64> = x0
        .iter()
        .zip(&x1)
        .map(|(a, b)| {
            let p = h * Vector3::new(a.x, a.y, 1.0);
            (Vector2::new(p.x / p.z, p.y / p.z) - b).norm()
        })
        .collect();
    let med = median(residuals.clone());
    let moved = median(x0.iter().zip(&x1).map(|(a, b)| (a - b).norm()).collect());
    eprintln!(
        "last frame vs one homography: median {med:.3} px (median displacement {moved:.3} px)"
    );
    assert!(med <= 0.25, "median homography residual {med} px");
}

#[test]
fn euroc_stereo_matches_satisfy_the_calibrated_epipolar_geometry() {
    let Some(images) = euroc_images() else { return };
    let config = TrackerConfig {
        stereo: true,
        ..TrackerConfig::default()
    };
    let out = track_stream(&images, &[], &config).unwrap();
    let right = out.right_frames.as_ref().expect("stereo frames");
    let (c0, c1) = (
        &images.cam0.calibration,
        &images.cam1.as_ref().unwrap().calibration,
    );
    // T_c1_c0 = T_c1_imu · T_imu_c0, from the two sensor.yaml's T_BS.
    let t_c1_c0 = c1.imu_from_cam().inverse() * c0.imu_from_cam();
    let e = essential_from_relative(
        &t_c1_c0.rotation.to_rotation_matrix(),
        &t_c1_c0.translation.vector,
    );
    let mut distances = Vec::new();
    let mut matched = 0usize;
    for (l, r) in out.frames.iter().zip(right) {
        let left_by_id: HashMap<u64, (f64, f64)> =
            l.features.iter().map(|o| (o.id, (o.x, o.y))).collect();
        for o in &r.features {
            let (x, y) = left_by_id[&o.id];
            // Distance of the right point to the epipolar line of the left one, in cam1's
            // undistorted pixels.
            let line = e * Vector3::new(x, y, 1.0);
            let d = (line.dot(&Vector3::new(o.x, o.y, 1.0))) / line.xy().norm();
            distances.push(d.abs() * c1.fx);
            matched += 1;
        }
    }
    let med = median(distances.clone());
    let per_frame = matched as f64 / right.len() as f64;
    eprintln!("stereo: {per_frame:.1} matches per frame, median epipolar distance {med:.3} px");
    assert!(per_frame >= 50.0, "{per_frame} stereo matches per frame");
    assert!(med <= 1.0, "median epipolar distance {med} px");
}

/// A EuRoC sequence directory in a fresh temporary dataset: the real images (cam0, and cam1
/// with `stereo`) and their calibration, with the IMU log and ground truth of the same flight,
/// all linked from the shared data. Returns the dataset directory (`None` without the data).
fn euroc_dataset(name: &str, stereo: bool) -> Option<PathBuf> {
    let images_dir = euroc_images_dir()?;
    let shared = icd_data::dataset::shared_data_dir()?;
    let tmp = tempdir(name);
    let seq = tmp.join("V1_01_easy");
    std::fs::create_dir_all(seq.join("mav0/imu0")).unwrap();
    let cameras: &[&str] = if stereo { &["cam0", "cam1"] } else { &["cam0"] };
    for cam in cameras {
        std::os::unix::fs::symlink(
            images_dir.join("mav0").join(cam),
            seq.join("mav0").join(cam),
        )
        .unwrap();
    }
    std::os::unix::fs::symlink(
        shared.join("euroc/V1_01_easy/imu0.csv"),
        seq.join("mav0/imu0/data.csv"),
    )
    .unwrap();
    std::os::unix::fs::symlink(
        shared.join("euroc/V1_01_easy/groundtruth.txt"),
        seq.join("groundtruth.txt"),
    )
    .unwrap();
    Some(tmp)
}

#[test]
fn estimator_binary_runs_from_the_euroc_images() {
    let Some(tmp) = euroc_dataset("frontend-e2e", true) else {
        return;
    };
    let out = tmp.join("run/V1_01_easy.tum");
    let run = Command::new(env!("CARGO_BIN_EXE_icd-slam"))
        .args([
            "--data",
            tmp.to_str().unwrap(),
            "--sequence",
            "V1_01_easy",
            "--frontend",
            "images",
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    eprintln!("{stderr}");
    match run.status.code() {
        Some(0) => {
            let summary: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
                    .unwrap();
            assert_eq!(summary["frontend"]["input"], "images");
        }
        // Documented: 3 = the initializer never succeeded (a drone standing still has no
        // parallax); the message says so, and nothing is written.
        Some(3) => {
            assert!(
                stderr.contains("initialization never succeeded"),
                "{stderr}"
            );
            assert!(!out.exists());
        }
        code => panic!("icd-slam exited with {code:?}: {stderr}"),
    }

    // `icd-slam frontend` writes the tracks; a run from them is the same input.
    let tracks = tmp.join("tracked/V1_01_easy");
    let fe = Command::new(env!("CARGO_BIN_EXE_icd-slam"))
        .args([
            "frontend",
            "--data",
            tmp.to_str().unwrap(),
            "--sequence",
            "V1_01_easy",
            "--stereo",
        ])
        .arg("--out")
        .arg(&tracks)
        .output()
        .unwrap();
    assert!(
        fe.status.success(),
        "{}",
        String::from_utf8_lossy(&fe.stderr)
    );
    for f in [
        "images.txt",
        "features.txt",
        "features_cam1.txt",
        "imu.txt",
        "groundtruth.txt",
        "calibration.json",
        "frontend.json",
    ] {
        assert!(tracks.join(f).is_file(), "{f} written");
    }
    let reloaded = icd_data::dataset::load_sequence(&tracks).unwrap();
    let frames = reloaded.frames.unwrap();
    assert_eq!(frames.len(), 95);
    assert!(frames.iter().all(|f| f.features.len() >= 140));
}

#[test]
fn frontend_command_reports_bad_images_by_file() {
    let Some(images_dir) = euroc_images_dir() else {
        return;
    };
    let tmp = tempdir("frontend-bad");
    let seq = tmp.join("bad");
    let cam0 = seq.join("mav0/cam0");
    std::fs::create_dir_all(cam0.join("data")).unwrap();
    std::fs::copy(
        images_dir.join("mav0/cam0/sensor.yaml"),
        cam0.join("sensor.yaml"),
    )
    .unwrap();
    let src = images_dir.join("mav0/cam0");
    let csv = std::fs::read_to_string(src.join("data.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().take(4).collect();
    std::fs::write(cam0.join("data.csv"), lines.join("\n") + "\n").unwrap();
    for l in &lines[1..] {
        let name = l.split(',').nth(1).unwrap().trim();
        std::fs::copy(src.join("data").join(name), cam0.join("data").join(name)).unwrap();
    }
    // The third image truncated to half its bytes.
    let victim = cam0
        .join("data")
        .join(lines[3].split(',').nth(1).unwrap().trim());
    let bytes = std::fs::read(&victim).unwrap();
    std::fs::write(&victim, &bytes[..bytes.len() / 2]).unwrap();
    let shared = icd_data::dataset::shared_data_dir().unwrap();
    std::fs::create_dir_all(seq.join("mav0/imu0")).unwrap();
    std::fs::copy(
        shared.join("euroc/V1_01_easy/imu0.csv"),
        seq.join("mav0/imu0/data.csv"),
    )
    .unwrap();
    std::fs::copy(
        shared.join("euroc/V1_01_easy/groundtruth.txt"),
        seq.join("groundtruth.txt"),
    )
    .unwrap();
    let out = tmp.join("out");
    let run = Command::new(env!("CARGO_BIN_EXE_icd-slam"))
        .args([
            "frontend",
            "--data",
            tmp.to_str().unwrap(),
            "--sequence",
            "bad",
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(victim.file_name().unwrap().to_str().unwrap()),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!out.join("features.txt").exists(), "no partial output");
}

// ---------------------------------------------------------------------------------------------
// A rendered rotation-only sequence with exact truth.

/// A band-limited texture on the sphere of directions: a sum of plane waves in 3-D evaluated
/// on unit vectors (wave numbers 15–45 rad per unit: ≥ 20 px wavelength at a 173-px focal
/// length, so bilinear rendering does not alias), fixed by a seed.
struct SphereTexture {
    waves: Vec<(Vector3<f64>, f64, f64)>,
}

impl SphereTexture {
    fn new(seed: u64) -> Self {
        let mut s = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut next = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64) / ((1u64 << 53) as f64)
        };
        let waves = (0..40)
            .map(|_| {
                let d = Vector3::new(next() - 0.5, next() - 0.5, next() - 0.5).normalize();
                let k = 15.0 + 30.0 * next();
                (d * k, 2.0 * std::f64::consts::PI * next(), 0.5 + next())
            })
            .collect();
        Self { waves }
    }

    fn value(&self, d: &Vector3<f64>) -> f64 {
        let s: f64 = self
            .waves
            .iter()
            .map(|(k, phi, a)| a * (k.dot(d) + phi).cos())
            .sum();
        (128.0 + 14.0 * s).clamp(0.0, 255.0)
    }
}

/// A Davis-like camera (346×260, equidistant, UZH-FPV indoor_forward's calibration).
fn davis() -> CameraCalibration {
    CameraCalibration {
        width_px: 346,
        height_px: 260,
        fx: 172.990,
        fy: 172.983,
        cx: 163.336,
        cy: 134.995,
        distortion_model: DistortionModel::Equidistant,
        distortion: [-0.02758, -0.00659, 0.00086, -0.00031],
        t_imu_cam_translation_m: [0.0; 3],
        t_imu_cam_quaternion_xyzw: [0.0, 0.0, 0.0, 1.0],
        timeshift_cam_imu_s: 0.0,
        rate_hz: 30.0,
    }
}

/// The image of the texture seen by `cam` with orientation `r_world_cam`, each pixel the mean of
/// 2×2 sub-samples (a box pre-filter, as a sensor integrates over its pixel).
fn render(
    tex: &SphereTexture,
    cam: &CameraModel,
    c: &CameraCalibration,
    r_world_cam: &Rotation3<f64>,
) -> GrayImage {
    let (w, h) = (c.width_px as usize, c.height_px as usize);
    let mut data = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (dx, dy) in [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)] {
                let xy = cam
                    .undistort(&Vector2::new(x as f64 + dx, y as f64 + dy))
                    .expect("every pixel lifts");
                let d = r_world_cam * Vector3::new(xy.x, xy.y, 1.0).normalize();
                acc += tex.value(&d);
            }
            data[y * w + x] = (acc / 4.0).round() as u8;
        }
    }
    GrayImage::from_vec(w, h, data).unwrap()
}

/// Where a direction of frame 0 appears in a frame of orientation `r_world_cam`.
fn truth_px(
    cam: &CameraModel,
    r_world_cam: &Rotation3<f64>,
    d_world: &Vector3<f64>,
) -> Option<Vector2<f64>> {
    cam.project(&(r_world_cam.inverse() * d_world))
}

/// The camera's orientation at `t_s` for an angular rate `rate` (rad/s) about a fixed tilted axis.
fn orientation(t_s: f64, rate: f64) -> Rotation3<f64> {
    let axis = Vector3::new(0.3, 1.0, 0.2).normalize();
    Rotation3::from_scaled_axis(axis * (rate * t_s))
}

/// What a rotating run measured.
struct RotatingRun {
    /// Track error against the truth \[px\], median and max over every tracked observation.
    median_px: f64,
    max_px: f64,
    /// Of the tracks of one frame whose true position in the next frame lies ≥ 12 px inside
    /// the image, the fraction still tracked there (all frame pairs pooled).
    continued: f64,
}

/// Tracks `n` frames at 30 Hz of a camera turning at `rate` rad/s, with exact truth for every
/// track.
fn rotating_run(rate: f64, n: usize, gyro: bool, equalize: bool) -> RotatingRun {
    let c = davis();
    let cam = CameraModel::from_calibration(&c);
    let tex = SphereTexture::new(7);
    let dt = 1.0 / 30.0;
    let config = TrackerConfig {
        rotation_prediction: gyro,
        equalize,
        ..TrackerConfig::default()
    };
    let mut tracker = FeatureTracker::new(config, cam, None);
    let axis_rate = Vector3::new(0.3, 1.0, 0.2).normalize() * rate;
    let imu: Vec<ImuSample> = (0..=(n * 40))
        .map(|k| ImuSample {
            t_s: k as f64 * dt / 40.0,
            gyro_rad_s: axis_rate,
            acc_m_s2: Vector3::zeros(),
        })
        .collect();
    // Each track's direction in the world, from its first observation.
    let mut direction: HashMap<u64, Vector3<f64>> = HashMap::new();
    let mut errors = Vec::new();
    let (mut expected, mut continued) = (0usize, 0usize);
    let mut previous_ids: Vec<u64> = Vec::new();
    for k in 0..n {
        let t = k as f64 * dt;
        let r = orientation(t, rate);
        let img = render(&tex, &cam, &c, &r);
        // The body (= camera here) rotation between the frames, from the gyro: R_cur_prev.
        let rot = (k > 0).then(|| integrate_gyro(&imu, t - dt, t).unwrap().inverse());
        let frame = tracker.track(t, &img, None, rot.as_ref());
        let ids: std::collections::HashSet<u64> =
            frame.left.features.iter().map(|o| o.id).collect();
        for id in &previous_ids {
            let inside = truth_px(&cam, &r, &direction[id]).is_some_and(|p| {
                p.x >= 12.0
                    && p.y >= 12.0
                    && p.x <= c.width_px as f64 - 13.0
                    && p.y <= c.height_px as f64 - 13.0
            });
            if inside {
                expected += 1;
                continued += ids.contains(id) as usize;
            }
        }
        for o in &frame.left.features {
            match direction.get(&o.id) {
                Some(d) => {
                    let truth = truth_px(&cam, &r, d).unwrap();
                    errors.push((Vector2::new(o.u_px, o.v_px) - truth).norm());
                }
                None => {
                    let xy = cam.undistort(&Vector2::new(o.u_px, o.v_px)).unwrap();
                    direction.insert(o.id, r * Vector3::new(xy.x, xy.y, 1.0));
                }
            }
        }
        previous_ids = ids.into_iter().collect();
    }
    let max_px = errors.iter().cloned().fold(0.0, f64::max);
    RotatingRun {
        median_px: median(errors),
        max_px,
        continued: continued as f64 / expected.max(1) as f64,
    }
}

#[test]
fn rendered_rotation_tracks_match_the_truth() {
    // 0.5 rad/s: ≈ 1.5–3 px per frame at 30 Hz. Without equalisation the image content moves
    // rigidly, and LK's tracks follow the truth.
    let plain = rotating_run(0.5, 12, false, false);
    eprintln!(
        "0.5 rad/s, no CLAHE: median error {:.3} px, max {:.3} px, {:.1} % continued",
        plain.median_px,
        plain.max_px,
        100.0 * plain.continued
    );
    assert!(
        plain.median_px <= 0.15,
        "median track error {} px",
        plain.median_px
    );
    assert!(plain.continued >= 0.95, "{}", plain.continued);
    // With VINS's `equalize`, CLAHE's tile LUTs vary across the image: a patch moving over
    // them changes brightness, which translation-only LK reads as motion. The drift is real
    // (OpenCV's CLAHE and LK behave the same: ours are bit-exact / 1e-4 px from them) and is
    // recorded here, not hidden.
    let clahe = rotating_run(0.5, 12, false, true);
    eprintln!(
        "0.5 rad/s, CLAHE: median error {:.3} px, max {:.3} px, {:.1} % continued",
        clahe.median_px,
        clahe.max_px,
        100.0 * clahe.continued
    );
    assert!(clahe.median_px > plain.median_px);
}

#[test]
fn gyro_prediction_keeps_tracks_at_racing_rates() {
    // 8 rad/s at 30 Hz: 0.27 rad (≈ 45 px) per frame, beyond a 3-level 21×21 pyramid's reach
    // for many points; UZH-FPV's p99 angular rate reaches 5.8 rad/s (indoor_forward_7).
    let with = rotating_run(8.0, 6, true, false);
    let without = rotating_run(8.0, 6, false, false);
    eprintln!(
        "8 rad/s: with the gyro {:.1} % of the tracks that stay in view continue (median error {:.3} px), without {:.1} % ({:.3} px)",
        100.0 * with.continued,
        with.median_px,
        100.0 * without.continued,
        without.median_px
    );
    assert!(
        with.continued >= 0.85,
        "with the prediction: {}",
        with.continued
    );
    assert!(
        with.continued > without.continued + 0.3,
        "{} vs {}",
        with.continued,
        without.continued
    );
    // The prediction only moves LK's start; the error of what is tracked comes from the
    // translation-only 21×21 window under a 45-px, perspective-changing motion per frame
    // (measured 0.18 / 0.32 / 0.47 / 0.57 px at 2 / 4 / 6 / 8 rad/s, with or without the
    // prediction alike), accumulated over up to five frames.
    assert!(
        with.median_px <= 0.75,
        "median error with the prediction {} px",
        with.median_px
    );
}

#[test]
fn an_all_black_frame_is_a_frame_with_no_features() {
    let c = davis();
    let cam = CameraModel::from_calibration(&c);
    let tex = SphereTexture::new(3);
    let mut tracker = FeatureTracker::new(TrackerConfig::default(), cam, None);
    let lit = render(&tex, &cam, &c, &Rotation3::identity());
    let black = GrayImage::new(346, 260);
    let a = tracker.track(0.0, &lit, None, None);
    assert!(a.left.features.len() >= 100, "{}", a.left.features.len());
    let b = tracker.track(1.0 / 30.0, &black, None, None);
    assert!(
        b.left.features.is_empty(),
        "{} features in a black frame",
        b.left.features.len()
    );
    // Tracking restarts with new ids after the blackout.
    let c2 = tracker.track(2.0 / 30.0, &lit, None, None);
    let old: std::collections::HashSet<u64> = a.left.features.iter().map(|o| o.id).collect();
    assert!(c2.left.features.iter().all(|o| !old.contains(&o.id)));
    assert!(c2.left.features.len() >= 100);
}

fn tempdir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("icd-slam-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn frontend_choice_errors_say_what_is_missing() {
    let Some(tmp) = euroc_dataset("frontend-choice", false) else {
        return;
    };
    // Images but no features.txt: `--frontend tracks` says so and names the alternative.
    let run = Command::new(env!("CARGO_BIN_EXE_icd-slam"))
        .args([
            "--data",
            tmp.to_str().unwrap(),
            "--sequence",
            "V1_01_easy",
            "--frontend",
            "tracks",
        ])
        .arg("--out")
        .arg(tmp.join("est.tum"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("no feature tracks (features.txt)"),
        "{stderr}"
    );
    assert!(stderr.contains("--frontend images"), "{stderr}");
    // `--stereo` without a second camera.
    let fe = Command::new(env!("CARGO_BIN_EXE_icd-slam"))
        .args([
            "frontend",
            "--data",
            tmp.to_str().unwrap(),
            "--sequence",
            "V1_01_easy",
            "--stereo",
        ])
        .arg("--out")
        .arg(tmp.join("tracks"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&fe.stderr);
    assert_eq!(fe.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("--stereo needs a second camera"),
        "{stderr}"
    );
}

/// Pixel → normalised → pixel over the whole image (every 2nd pixel plus the border), for a
/// camera read from its published calibration file; returns the largest error \[px\].
fn worst_round_trip_px(c: &CameraCalibration) -> f64 {
    let cam = CameraModel::from_calibration(c);
    let (w, h) = (c.width_px as usize, c.height_px as usize);
    let mut worst: f64 = 0.0;
    let mut check = |u: f64, v: f64| {
        let uv = Vector2::new(u, v);
        let xy = cam
            .undistort(&uv)
            .unwrap_or_else(|| panic!("({u}, {v}) does not lift"));
        worst = worst.max((cam.distort(&xy) - uv).norm());
    };
    for y in (0..h).step_by(2) {
        for x in (0..w).step_by(2) {
            check(x as f64, y as f64);
        }
    }
    for x in 0..w {
        check(x as f64, 0.0);
        check(x as f64, (h - 1) as f64);
    }
    for y in 0..h {
        check(0.0, y as f64);
        check((w - 1) as f64, y as f64);
    }
    worst
}

#[test]
fn undistortion_round_trips_with_the_published_calibration_files() {
    let Some(shared) = icd_data::dataset::shared_data_dir() else {
        eprintln!("skipped: no shared data");
        return;
    };
    let euroc = shared.join("euroc/V1_01_easy_first5s_images/mav0");
    let kalibr = shared.join(
        "calib/indoor_forward_snapdragon/camchain-imucam-..indoor_forward_calib_snapdragon_imu.yaml",
    );
    if !euroc.is_dir() || !kalibr.is_file() {
        eprintln!("skipped: calibration files not found");
        return;
    }
    let chain = icd_data::formats::camera_yaml::read_kalibr_camchain(&kalibr, 30.0).unwrap();
    let cameras = [
        (
            "EuRoC cam0 (radtan)",
            icd_data::formats::camera_yaml::read_euroc_sensor_yaml(&euroc.join("cam0/sensor.yaml"))
                .unwrap(),
        ),
        (
            "EuRoC cam1 (radtan)",
            icd_data::formats::camera_yaml::read_euroc_sensor_yaml(&euroc.join("cam1/sensor.yaml"))
                .unwrap(),
        ),
        ("Snapdragon cam0 (equidistant)", chain.cam0.clone()),
        ("Snapdragon cam1 (equidistant)", chain.cam1.clone().unwrap()),
    ];
    for (name, c) in &cameras {
        let worst = worst_round_trip_px(c);
        eprintln!("{name}: worst round trip {worst:.2e} px");
        assert!(worst <= 1e-3, "{name}: {worst} px");
    }
}

/// The first 10 s of the built-in racing laps of indoor_forward_9 (SIMULATED: the simulator's
/// IMU and camera model), its images rendered (idealised: one instant per frame, no noise;
/// the blurred, noisy renders are measured in reports/rendered).
fn rendered_sequence(root: &std::path::Path) -> PathBuf {
    use icd_data::sim::racing::sequence_spec;
    use icd_data::sim::synth::{Sensors, SimConfig, SimRun, simulate_builtin, write_sequence};
    let mut spec = *sequence_spec("indoor_forward_9").unwrap();
    spec.duration_s = 10.0;
    let config = SimConfig::default();
    let run = SimRun {
        seed: 11,
        config: &config,
        sensors: Sensors::Modelled,
    };
    let seq = simulate_builtin(&spec, &run).unwrap();
    let dir = root.join("indoor_forward_9");
    write_sequence(&dir, &seq).unwrap();
    let mut render = icd_data::sim::render::RenderConfig::default();
    render.exposure.exposure_s = Some(0.0);
    render.exposure.noise = None;
    // No racing gates: their occluding edges make T-junction corners that move like no 3-D
    // point, which rejectWithF rightly drops (5 % of the continued tracks, measured), and the
    // check below is of a rigid scene.
    render.gates = 0;
    icd_data::sim::render::render_sequence_images(&dir, &render, 2, &|_, _| {}).unwrap();
    dir
}

#[test]
fn the_estimator_runs_from_rendered_images_faster_than_real_time() {
    let root = tempdir("frontend-rendered");
    let dir = rendered_sequence(&root);
    let out = root.join("run/images.tum");
    let started = std::time::Instant::now();
    let run = Command::new(env!("CARGO_BIN_EXE_icd-slam"))
        .args([
            "--data",
            root.to_str().unwrap(),
            "--sequence",
            "indoor_forward_9",
        ])
        .args(["--frontend", "images", "--deterministic", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let wall_s = started.elapsed().as_secs_f64();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(summary["frontend"]["input"], "images");
    let features = summary["frontend"]["mean_features_per_frame"]
        .as_f64()
        .unwrap();
    let ape = summary["ape"]["mean"].as_f64().unwrap();
    let span = {
        let seq = icd_data::dataset::load_sequence(&dir).unwrap();
        seq.imu.last().unwrap().t_s - seq.imu.first().unwrap().t_s
    };
    eprintln!(
        "{stderr}images → tracks → estimator: {span:.1} s of data in {wall_s:.2} s ({:.1}× real time, the binary's start and loading included), {features:.0} features per frame, APE mean {ape:.3} m",
        span / wall_s
    );
    assert!(features >= 100.0, "{features} features per frame");
    // Measured 0.397 m (deterministic solver, fixed seeds); the full 28.8-s sequence gives
    // 0.189 m from the images (BENCHMARKS.md).
    assert!(ape < 0.6, "APE mean {ape} m");
    // A debug or loaded machine may be slower; real time is the requirement.
    assert!(wall_s < span, "{wall_s} s for {span} s of data");

    // VINS's `rejectWithF` on the same images: a static, rigid scene has no outliers to reject,
    // so the RANSAC on F must keep nearly every track (and a frame pair without translation,
    // which determines no F, keeps them all).
    let seq = icd_data::dataset::load_sequence(&dir).unwrap();
    let images = seq.images.as_ref().unwrap();
    let plain = track_stream(images, &seq.imu, &TrackerConfig::default()).unwrap();
    let with_f = TrackerConfig {
        reject_with_f: true,
        ..TrackerConfig::default()
    };
    let ransac = track_stream(images, &seq.imu, &with_f).unwrap();
    let continued = |frames: &[icd_data::CameraFrame]| {
        let mut kept = 0usize;
        for w in frames.windows(2) {
            let before: std::collections::HashSet<u64> =
                w[0].features.iter().map(|o| o.id).collect();
            kept += w[1]
                .features
                .iter()
                .filter(|o| before.contains(&o.id))
                .count();
        }
        kept
    };
    let (a, b) = (continued(&plain.frames), continued(&ransac.frames));
    eprintln!("tracks continued frame to frame: {a} without, {b} with rejectWithF");
    assert!(
        b as f64 >= 0.97 * a as f64,
        "rejectWithF dropped too many: {b} of {a}"
    );
    assert!(b <= a);
}
