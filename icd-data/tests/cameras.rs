//! Camera images: PNG decoding (written here with the png encoder, so the expected pixels are
//! known), the calibration readers on the real EuRoC and Kalibr files and on broken copies,
//! and image streams in sequence directories (EuRoC and UZH-FPV layouts, stereo, every
//! validation error with its file and line). Tests on `shared/data` skip with a message when
//! it is absent.

use icd_data::dataset::{
    ReadOptions, find_camera_images, load_sequence, load_sequence_report, shared_data_dir,
};
use icd_data::formats::camera_yaml::{
    read_euroc_camera, read_euroc_sensor_yaml, read_kalibr_camchain,
};
use icd_data::formats::{ProblemKind, uzh};
use icd_data::image::{GrayImage, png_dimensions, read_png_gray};
use icd_data::{DataError, DistortionModel, ImuSample, PoseSample};
use nalgebra::{Isometry3, Matrix3, Matrix4, UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};

struct TempDir(PathBuf);
impl TempDir {
    fn new(tag: &str) -> TempDir {
        let d = std::env::temp_dir().join(format!("icd-cameras-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TempDir(d)
    }
}
impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn shared(sub: &str) -> Option<PathBuf> {
    match shared_data_dir() {
        Some(d) if d.join(sub).exists() => Some(d.join(sub)),
        _ => {
            eprintln!("SKIPPED: shared data {sub} not found (set ICD_SHARED_DATA)");
            None
        }
    }
}

/// Writes a PNG of `color` / `depth` with the given raw sample bytes.
fn write_png(
    path: &Path,
    w: u32,
    h: u32,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).unwrap();
    }
    let file = std::fs::File::create(path).unwrap();
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(color);
    enc.set_depth(depth);
    let mut writer = enc.write_header().unwrap();
    writer.write_image_data(data).unwrap();
    writer.finish().unwrap();
}

fn write_gray8(path: &Path, w: usize, h: usize) -> GrayImage {
    let data: Vec<u8> = (0..w * h)
        .map(|i| ((i * 37 + i / w * 11) % 256) as u8)
        .collect();
    write_png(
        path,
        w as u32,
        h as u32,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        &data,
    );
    GrayImage::from_vec(w, h, data).unwrap()
}

fn parse_error(e: DataError) -> (PathBuf, usize, String) {
    match e {
        DataError::Parse {
            path,
            line,
            message,
        }
        | DataError::Invalid {
            path,
            line,
            message,
        } => (path, line, message),
        e => panic!("expected an error with a line, got {e:?}"),
    }
}

// ---------------------------------------------------------------- PNG

#[test]
fn png_8_bit_gray_round_trips() {
    let dir = TempDir::new("png8");
    let p = dir.0.join("a.png");
    let want = write_gray8(&p, 37, 23);
    let got = read_png_gray(&p).unwrap();
    assert_eq!(got.bit_depth, 8);
    assert_eq!(got.image, want);
    assert_eq!(got.image.get(5, 3), want.data[3 * 37 + 5]);
    assert_eq!(png_dimensions(&p).unwrap(), (37, 23));
}

#[test]
fn png_16_bit_gray_is_rounded_to_8_bits() {
    let dir = TempDir::new("png16");
    let p = dir.0.join("a.png");
    // Exact levels k·257, the midpoints around them, and the ends.
    let samples: Vec<u16> = vec![
        0,
        65535,
        257 * 100,
        257 * 100 + 128,
        257 * 100 + 129,
        128,
        129,
        40000,
    ];
    let bytes: Vec<u8> = samples.iter().flat_map(|v| v.to_be_bytes()).collect();
    write_png(
        &p,
        4,
        2,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &bytes,
    );
    let got = read_png_gray(&p).unwrap();
    assert_eq!(got.bit_depth, 16);
    let want: Vec<u8> = samples
        .iter()
        .map(|&v| (f64::from(v) / 257.0).round() as u8)
        .collect();
    assert_eq!(got.image.data, want);
    assert_eq!(want[..5], [0, 255, 100, 100, 101]);
}

#[test]
fn colour_png_becomes_bt601_luma_and_alpha_is_dropped() {
    let dir = TempDir::new("pngrgb");
    let rgb = dir.0.join("rgb.png");
    let px = [[255u8, 0, 0], [0, 255, 0], [0, 0, 255], [200, 100, 50]];
    let data: Vec<u8> = px.iter().flatten().copied().collect();
    write_png(&rgb, 2, 2, png::ColorType::Rgb, png::BitDepth::Eight, &data);
    let got = read_png_gray(&rgb).unwrap();
    for (k, [r, g, b]) in px.iter().enumerate() {
        let y = 0.299 * f64::from(*r) + 0.587 * f64::from(*g) + 0.114 * f64::from(*b);
        assert!(
            (f64::from(got.image.data[k]) - y).abs() <= 0.5 + 1e-9,
            "pixel {k}"
        );
    }
    let rgba = dir.0.join("rgba.png");
    let data: Vec<u8> = px.iter().flat_map(|p| [p[0], p[1], p[2], 7]).collect();
    write_png(
        &rgba,
        2,
        2,
        png::ColorType::Rgba,
        png::BitDepth::Eight,
        &data,
    );
    assert_eq!(read_png_gray(&rgba).unwrap().image, got.image);
    let ga = dir.0.join("ga.png");
    write_png(
        &ga,
        3,
        1,
        png::ColorType::GrayscaleAlpha,
        png::BitDepth::Eight,
        &[10, 0, 20, 255, 30, 9],
    );
    assert_eq!(read_png_gray(&ga).unwrap().image.data, [10, 20, 30]);
}

#[test]
fn palette_and_low_bit_depth_pngs_are_expanded() {
    let dir = TempDir::new("pngpal");
    let p = dir.0.join("palette.png");
    let file = std::fs::File::create(&p).unwrap();
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), 3, 1);
    enc.set_color(png::ColorType::Indexed);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_palette(vec![0, 0, 0, 255, 255, 255, 255, 0, 0]);
    let mut w = enc.write_header().unwrap();
    w.write_image_data(&[0, 1, 2]).unwrap();
    w.finish().unwrap();
    // Black, white, and pure red's luma 0.299 · 255 = 76.2.
    assert_eq!(read_png_gray(&p).unwrap().image.data, [0, 255, 76]);
    let p = dir.0.join("one_bit.png");
    write_png(
        &p,
        3,
        1,
        png::ColorType::Grayscale,
        png::BitDepth::One,
        &[0b1010_0000],
    );
    let got = read_png_gray(&p).unwrap();
    assert_eq!(
        (got.image.data.as_slice(), got.bit_depth),
        ([255, 0, 255].as_slice(), 1)
    );
}

#[test]
fn missing_truncated_and_non_png_files_are_errors_naming_the_file() {
    let dir = TempDir::new("pngbad");
    let missing = dir.0.join("missing.png");
    match read_png_gray(&missing).unwrap_err() {
        DataError::Io { path, .. } => assert_eq!(path, missing),
        e => panic!("{e:?}"),
    }
    let good = dir.0.join("good.png");
    write_gray8(&good, 64, 64);
    let bytes = std::fs::read(&good).unwrap();
    for (name, cut) in [
        ("half.png", bytes.len() / 2),
        ("header.png", 30),
        ("tail.png", bytes.len() - 20),
    ] {
        let p = dir.0.join(name);
        std::fs::write(&p, &bytes[..cut]).unwrap();
        let e = read_png_gray(&p).unwrap_err();
        let text = e.to_string();
        assert!(text.starts_with(&p.display().to_string()), "{text}");
        assert!(matches!(e, DataError::Layout { .. }), "{e:?}");
    }
    let text = dir.0.join("text.png");
    std::fs::write(&text, "not an image\n").unwrap();
    let e = read_png_gray(&text).unwrap_err().to_string();
    assert!(
        e.contains("text.png") && e.contains("not a valid PNG"),
        "{e}"
    );
    assert!(png_dimensions(&text).is_err());
    // A corrupted byte inside the image data: a CRC or inflate error, not a panic.
    let mut bad = bytes.clone();
    let mid = bad.len() / 2;
    bad[mid] ^= 0xff;
    let p = dir.0.join("flipped.png");
    std::fs::write(&p, &bad).unwrap();
    let e = read_png_gray(&p).unwrap_err().to_string();
    assert!(e.contains("flipped.png"), "{e}");
}

// ---------------------------------------------------------------- calibration files

fn rotation_of(c: &icd_data::CameraCalibration) -> Matrix3<f64> {
    c.imu_from_cam().rotation.to_rotation_matrix().into_inner()
}

#[test]
fn real_euroc_sensor_yaml() {
    let Some(dir) = shared("euroc/V1_01_easy_first5s_images/mav0") else {
        return;
    };
    let c = read_euroc_sensor_yaml(&dir.join("cam0/sensor.yaml")).unwrap();
    assert_eq!((c.width_px, c.height_px), (752, 480));
    assert_eq!(
        (c.fx, c.fy, c.cx, c.cy),
        (458.654, 457.296, 367.215, 248.375)
    );
    assert_eq!(c.distortion_model, DistortionModel::Radtan);
    assert_eq!(
        c.distortion,
        [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
    );
    assert_eq!(c.rate_hz, 20.0);
    assert_eq!(c.timeshift_cam_imu_s, 0.0);
    let t = c.t_imu_cam_translation_m;
    let want_t = [-0.0216401454975, -0.064676986768, 0.00981073058949];
    for k in 0..3 {
        assert!((t[k] - want_t[k]).abs() < 1e-12, "{t:?}");
    }
    let want_r = Matrix3::new(
        0.0148655429818,
        -0.999880929698,
        0.00414029679422,
        0.999557249008,
        0.0149672133247,
        0.025715529948,
        -0.0257744366974,
        0.00375618835797,
        0.999660727178,
    );
    assert!((rotation_of(&c) - want_r).abs().max() < 1e-9);
    // imu0's T_BS is the identity: composing with it changes nothing.
    let with_imu = read_euroc_camera(
        &dir.join("cam0/sensor.yaml"),
        Some(&dir.join("imu0/sensor.yaml")),
    )
    .unwrap();
    assert!(
        (with_imu.imu_from_cam().to_homogeneous() - c.imu_from_cam().to_homogeneous())
            .abs()
            .max()
            < 1e-12
    );
    // cam1: the other intrinsics, 11 cm to the side.
    let c1 = read_euroc_sensor_yaml(&dir.join("cam1/sensor.yaml")).unwrap();
    assert_eq!((c1.fx, c1.cx), (457.587, 379.999));
    assert_eq!(c1.t_imu_cam_translation_m[1], 0.0453689425024);
    // The IMU's sensor.yaml is not a camera's.
    let e = read_euroc_sensor_yaml(&dir.join("imu0/sensor.yaml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("sensor_type is `imu`"), "{e}");
}

#[test]
fn real_kalibr_imu_camera_chain() {
    let Some(dir) = shared("calib/indoor_forward_snapdragon") else {
        return;
    };
    let path = dir.join("camchain-imucam-..indoor_forward_calib_snapdragon_imu.yaml");
    let k = read_kalibr_camchain(&path, 30.0).unwrap();
    let c0 = &k.cam0;
    assert_eq!(c0.timeshift_cam_imu_s, -0.016684572091862235);
    assert_eq!((c0.width_px, c0.height_px), (640, 480));
    assert_eq!(c0.fx, 278.66723066149086);
    assert_eq!(c0.cy, 241.96858910358173);
    assert_eq!(c0.distortion_model, DistortionModel::Equidistant);
    assert_eq!(c0.distortion[0], -0.013721808247486035);
    assert_eq!(
        c0.distortion[3], 0.0025242267320687625,
        "the wrapped second line"
    );
    assert_eq!(c0.rate_hz, 30.0);
    // T_imu_cam is the inverse of the printed T_cam_imu.
    let t_cam_imu = Matrix4::new(
        -0.028228787368606456,
        -0.999601488301944,
        1.2175294828553618e-05,
        0.02172388268966517,
        0.014401251861751119,
        -0.00041887083271471837,
        -0.9998962088597202,
        -6.605455433829172e-05,
        0.999497743623523,
        -0.028225682131089447,
        0.014407337010089172,
        -0.00048817563004522853,
        0.0,
        0.0,
        0.0,
        1.0,
    );
    let product = c0.imu_from_cam().to_homogeneous() * t_cam_imu;
    assert!(
        (product - Matrix4::identity()).abs().max() < 1e-9,
        "{product}"
    );
    let r = rotation_of(c0);
    assert!((r.transpose() * r - Matrix3::identity()).abs().max() < 1e-12);
    assert!((r.determinant() - 1.0).abs() < 1e-12);
    // cam1 and the stereo extrinsic: the printed T_cn_cnm1 agrees with the two T_cam_imu.
    let c1 = k.cam1.as_ref().unwrap();
    assert_eq!(c1.timeshift_cam_imu_s, -0.016591431247074982);
    let t10 = k.t_cam1_cam0.unwrap();
    assert!((t10.translation.vector.x - -0.07961594300469246).abs() < 1e-15);
    let derived = c1.imu_from_cam().inverse() * c0.imu_from_cam();
    assert!(
        (derived.to_homogeneous() - t10.to_homogeneous())
            .abs()
            .max()
            < 1e-6
    );
    // The camera-only chain has no T_cam_imu.
    let cam_only = dir.join("camchain-..indoor_forward_calib_snapdragon_cam.yaml");
    let (p, line, message) = parse_error(read_kalibr_camchain(&cam_only, 30.0).unwrap_err());
    assert_eq!((p, line), (cam_only, 1));
    assert!(message.contains("camchain-imucam"), "{message}");
}

const SENSOR_YAML: &str = "%YAML:1.0
# General sensor definitions.
sensor_type: camera
comment: VI-Sensor cam0 (MT9M034)

T_BS:
  cols: 4
  rows: 4
  data: [0.0, -1.0, 0.0, 0.1,
         1.0, 0.0, 0.0, 0.2,
         0.0, 0.0, 1.0, 0.3,
         0.0, 0.0, 0.0, 1.0]

rate_hz: 20
resolution: [32, 24]
camera_model: pinhole
intrinsics: [40.0, 41.0, 16.0, 12.0] #fu, fv, cu, cv
distortion_model: radial-tangential
distortion_coefficients: [-0.28, 0.07,
    0.0002, 1.7e-05]
";

const CAMCHAIN: &str = "cam0:
  T_cam_imu:
  - [0.0, 1.0, 0.0, 0.01]
  - [-1.0, 0.0, 0.0, 0.02]
  - [0.0, 0.0, 1.0, 0.03]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: [1]
  camera_model: pinhole
  distortion_coeffs: [-0.01, 0.02, -0.01,
    0.002]
  distortion_model: equidistant
  intrinsics: [30.0, 30.5, 16.0, 12.0]
  resolution: [32, 24]
  rostopic: /snappy_cam/stereo_l
  timeshift_cam_imu: -0.0167
cam1:
  T_cam_imu:
  - [0.0, 1.0, 0.0, -0.07]
  - [-1.0, 0.0, 0.0, 0.02]
  - [0.0, 0.0, 1.0, 0.03]
  - [0.0, 0.0, 0.0, 1.0]
  T_cn_cnm1:
  - [1.0, 0.0, 0.0, -0.08]
  - [0.0, 1.0, 0.0, 0.0]
  - [0.0, 0.0, 1.0, 0.0]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: [0]
  camera_model: pinhole
  distortion_coeffs: [-0.01, 0.02, -0.01, 0.002]
  distortion_model: equidistant
  intrinsics: [30.0, 30.5, 16.0, 12.0]
  resolution: [32, 24]
  rostopic: /snappy_cam/stereo_r
  timeshift_cam_imu: -0.0166
";

/// Writes `text` with line `no` (1-based) replaced by `with` (`None` removes it).
fn edited(dir: &Path, name: &str, text: &str, no: usize, with: Option<&str>) -> PathBuf {
    let mut lines: Vec<&str> = text.lines().collect();
    match with {
        Some(w) => lines[no - 1] = w,
        None => {
            lines.remove(no - 1);
        }
    }
    let p = dir.join(name);
    std::fs::write(&p, lines.join("\n") + "\n").unwrap();
    p
}

#[test]
fn malformed_calibration_files_name_the_line() {
    let dir = TempDir::new("yaml");
    let ok = edited(&dir.0, "ok.yaml", SENSOR_YAML, 2, Some("# ok"));
    let c = read_euroc_sensor_yaml(&ok).unwrap();
    assert_eq!(c.t_imu_cam_translation_m, [0.1, 0.2, 0.3]);
    assert_eq!(c.distortion[3], 1.7e-05);
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        c.t_imu_cam_quaternion_xyzw[3],
        c.t_imu_cam_quaternion_xyzw[0],
        c.t_imu_cam_quaternion_xyzw[1],
        c.t_imu_cam_quaternion_xyzw[2],
    ));
    assert!(
        (q.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12,
        "a 90° yaw"
    );

    // (file text, line, replacement, expected line, expected message part)
    let cases: [(&str, usize, Option<&str>, usize, &str); 9] = [
        (
            SENSOR_YAML,
            17,
            Some("intrinsics: [40.0, 41.0, 16.0]"),
            17,
            "must have 4 numbers, found 3",
        ),
        (
            SENSOR_YAML,
            20,
            Some("    0.0002, abc]"),
            20,
            "`abc` is not a number",
        ),
        (
            SENSOR_YAML,
            11,
            Some("         0.0, 0.0, 2.0, 0.3,"),
            6,
            "not a rotation",
        ),
        (
            SENSOR_YAML,
            9,
            Some("  data: [0.0, -1.0, 0.0,"),
            9,
            "must have 16 numbers, found 15",
        ),
        (
            SENSOR_YAML,
            16,
            Some("camera_model: omni"),
            16,
            "pinhole only",
        ),
        (
            SENSOR_YAML,
            15,
            Some("resolution: [32.5, 24]"),
            15,
            "positive integers",
        ),
        (CAMCHAIN, 11, None, 1, "cam0 has no `distortion_model:`"),
        (
            CAMCHAIN,
            5,
            Some("  - [0.0, 0.0, 1.0]"),
            5,
            "row 3 must have 4 numbers, found 3",
        ),
        (
            CAMCHAIN,
            15,
            Some("  timeshift_cam_imu: soon"),
            15,
            "`soon` is not a number",
        ),
    ];
    for (k, (text, no, with, line, part)) in cases.into_iter().enumerate() {
        let p = edited(&dir.0, &format!("case{k}.yaml"), text, no, with);
        let result = if text == CAMCHAIN {
            read_kalibr_camchain(&p, 30.0).map(|_| ())
        } else {
            read_euroc_sensor_yaml(&p).map(|_| ())
        };
        let (path, got_line, message) = parse_error(result.unwrap_err());
        assert_eq!(path, p);
        assert_eq!(got_line, line, "case {k}: {message}");
        assert!(message.contains(part), "case {k}: {message}");
    }
    // A missing top-level key names the file (no line is at fault).
    let p = edited(&dir.0, "norate.yaml", SENSOR_YAML, 14, None);
    match read_euroc_sensor_yaml(&p).unwrap_err() {
        DataError::Layout { path, message } => {
            assert_eq!(path, p);
            assert!(message.contains("no `rate_hz:`"), "{message}");
        }
        e => panic!("{e:?}"),
    }
}

// ---------------------------------------------------------------- image streams

#[test]
fn real_euroc_image_directory() {
    let Some(dir) = shared("euroc/V1_01_easy_first5s_images") else {
        return;
    };
    let images = find_camera_images(&dir).unwrap().expect("camera images");
    let (c0, c1) = (&images.cam0, images.cam1.as_ref().expect("stereo"));
    for s in [c0, c1] {
        assert_eq!(s.frames.len(), 95);
        assert_eq!(s.calibration.rate_hz, 20.0);
        assert_eq!(
            (s.calibration.width_px, s.calibration.height_px),
            (752, 480)
        );
        assert!(s.frames.windows(2).all(|w| w[1].t_s > w[0].t_s));
        let span = s.frames.last().unwrap().t_s - s.frames[0].t_s;
        assert!((span - 94.0 / 20.0).abs() < 1e-3, "{span}");
    }
    assert_eq!(
        c0.frames[0].path,
        dir.join("mav0/cam0/data/1403715273262142976.png")
    );
    assert!((c0.frames[0].t_s - 1_403_715_273.262_143).abs() < 1e-6);
    assert_eq!(c0.calibration.fx, 458.654);
    let t1 = c1.calibration.t_imu_cam_translation_m;
    let want = [-0.0198435579556, 0.0453689425024, 0.00786212447038];
    for k in 0..3 {
        assert!((t1[k] - want[k]).abs() < 1e-12, "{t1:?}");
    }
    // The stereo baseline of the VI-sensor: 11 cm, mostly along cam0's x.
    let t10 = images.t_cam1_cam0.unwrap();
    let b = t10.translation.vector;
    assert!((b.norm() - 0.110).abs() < 0.002 && b.x < -0.10, "{b}");
    let frame = read_png_gray(&c0.frames[10].path).unwrap();
    assert_eq!(
        (frame.image.width, frame.image.height, frame.bit_depth),
        (752, 480, 8)
    );
    // Real texture: not a flat image.
    let mean =
        frame.image.data.iter().map(|&v| f64::from(v)).sum::<f64>() / frame.image.data.len() as f64;
    assert!(mean > 20.0 && mean < 235.0, "{mean}");
}

/// A 2 s UZH-layout sequence (IMU at 200 Hz, ground truth at 100 Hz) with no camera files.
fn write_imu_and_gt(dir: &Path, t0: f64) {
    std::fs::create_dir_all(dir).unwrap();
    let imu: Vec<ImuSample> = (0..=400)
        .map(|i| ImuSample {
            t_s: t0 + i as f64 * 5e-3,
            gyro_rad_s: Vector3::zeros(),
            acc_m_s2: Vector3::new(0.0, 0.0, 9.81),
        })
        .collect();
    let gt: Vec<PoseSample> = (0..=200)
        .map(|i| PoseSample {
            t_s: t0 + i as f64 * 1e-2,
            position_m: Vector3::zeros(),
            orientation: UnitQuaternion::identity(),
        })
        .collect();
    uzh::write_imu(&dir.join("imu.txt"), &imu, &[]).unwrap();
    uzh::write_groundtruth(&dir.join("groundtruth.txt"), &gt, &[]).unwrap();
}

/// `n` images at 25 Hz in `dir/img/`, listed in `list` (`# id timestamp image_name`).
fn write_uzh_images(dir: &Path, list: &str, cam: usize, n: usize, t0: f64) {
    let mut s = String::from("# id timestamp image_name\n");
    for i in 0..n {
        let name = format!("img/image_{cam}_{i}.png");
        write_gray8(&dir.join(&name), 32, 24);
        s.push_str(&format!("{i} {:.6} {name} \n", t0 + i as f64 * 0.04));
    }
    std::fs::write(dir.join(list), s).unwrap();
}

#[test]
fn uzh_stereo_sequence_with_a_kalibr_chain_in_the_parent() {
    let root = TempDir::new("uzh");
    let dir = root.0.join("indoor_forward_3_snapdragon_with_gt");
    write_imu_and_gt(&dir, 100.0);
    write_uzh_images(&dir, "left_images.txt", 0, 12, 100.1);
    write_uzh_images(&dir, "right_images.txt", 1, 12, 100.1);
    // No calibration yet: IMU and ground truth load, the images are reported.
    let (seq, report) = load_sequence_report(&dir, &ReadOptions::default()).unwrap();
    assert!(seq.images.is_none() && seq.camera.is_none());
    assert!(
        report
            .problems
            .iter()
            .any(|p| p.kind == ProblemKind::ImagesWithoutCalibration)
    );
    assert!(
        find_camera_images(&dir)
            .unwrap_err()
            .to_string()
            .contains("camchain-imucam")
    );

    std::fs::write(
        root.0.join("camchain-imucam-indoor_forward_calib.yaml"),
        CAMCHAIN,
    )
    .unwrap();
    let (seq, report) = load_sequence_report(&dir, &ReadOptions::default()).unwrap();
    assert_eq!(seq.name, "indoor_forward_3");
    let images = seq.images.as_ref().unwrap();
    assert_eq!(images.cam0.frames.len(), 12);
    assert_eq!(images.cam0.frames[3].path, dir.join("img/image_0_3.png"));
    assert_eq!(
        images.cam1.as_ref().unwrap().frames[3].path,
        dir.join("img/image_1_3.png")
    );
    // Kalibr stores no rate: it comes from the 40 ms frame interval.
    assert!((images.cam0.calibration.rate_hz - 25.0).abs() < 1e-6);
    assert_eq!(images.cam0.calibration.timeshift_cam_imu_s, -0.0167);
    assert_eq!(
        images
            .cam1
            .as_ref()
            .unwrap()
            .calibration
            .timeshift_cam_imu_s,
        -0.0166
    );
    let t10 = images.t_cam1_cam0.unwrap();
    assert!((t10.translation.vector - Vector3::new(-0.08, 0.0, 0.0)).norm() < 1e-12);
    // T_imu_cam = inverse of T_cam_imu: the camera origin sits at -R^T t in the IMU frame.
    let t_cam_imu = Isometry3::from_parts(
        Vector3::new(0.01, 0.02, 0.03).into(),
        UnitQuaternion::from_matrix(&Matrix3::new(0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0)),
    );
    let want = t_cam_imu.inverse();
    assert!(
        (images.cam0.calibration.imu_from_cam().to_homogeneous() - want.to_homogeneous())
            .abs()
            .max()
            < 1e-12
    );
    // No calibration.json: the sequence's camera is cam0's.
    assert_eq!(seq.camera.as_ref(), Some(&images.cam0.calibration));
    assert_eq!(report.camera_images.len(), 2);
    assert_eq!(report.camera_images[1].camera, "cam1");
    // The one note: the sequence is named after its release directory.
    assert!(
        report.problems.iter().all(|p| p.kind == ProblemKind::Note),
        "{:?}",
        report.problems
    );

    // inspect lists the streams.
    let args = icd_data::inspect::InspectArgs {
        data: dir.clone(),
        json: false,
        test_sequences: vec![],
        split: None,
        read: Default::default(),
    };
    let text = icd_data::inspect::render_text(&icd_data::inspect::inspect(&args).unwrap());
    assert!(
        text.contains("indoor_forward_3 cam0: 12 images")
            && text.contains("32x24, pinhole equidistant"),
        "{text}"
    );

    // Two chains beside the sequence are ambiguous.
    std::fs::write(dir.join("camchain-imucam-a.yaml"), CAMCHAIN).unwrap();
    std::fs::write(dir.join("camchain-imucam-b.yaml"), CAMCHAIN).unwrap();
    let e = load_sequence(&dir).unwrap_err().to_string();
    assert!(e.contains("2 Kalibr camera chains"), "{e}");
}

#[test]
fn image_list_errors_name_the_list_file_and_line() {
    let root = TempDir::new("uzherr");
    let dir = root.0.join("seq");
    write_imu_and_gt(&dir, 100.0);
    write_uzh_images(&dir, "images.txt", 0, 8, 100.1);
    std::fs::write(dir.join("camchain-imucam-x.yaml"), CAMCHAIN).unwrap();
    let mono = load_sequence(&dir).unwrap();
    let images = mono.images.unwrap();
    assert!(
        images.cam1.is_none() && images.t_cam1_cam0.is_none(),
        "images.txt is one camera"
    );
    let list = dir.join("images.txt");

    // A missing image: the list's line (header is line 1, image 5 is line 7) and the path.
    std::fs::remove_file(dir.join("img/image_0_5.png")).unwrap();
    let (path, line, message) = parse_error(load_sequence(&dir).unwrap_err());
    assert_eq!((path, line), (list.clone(), 7));
    assert!(
        message.contains("img/image_0_5.png") && message.contains("does not exist"),
        "{message}"
    );
    write_gray8(&dir.join("img/image_0_5.png"), 32, 24);

    // Missing at the end of the list only (a trimmed copy): cut and reported.
    for i in [6, 7] {
        std::fs::remove_file(dir.join(format!("img/image_0_{i}.png"))).unwrap();
    }
    let (seq, report) = load_sequence_report(&dir, &ReadOptions::default()).unwrap();
    assert_eq!(seq.images.unwrap().cam0.frames.len(), 6);
    let p = &report.problems[0];
    assert_eq!((p.kind, p.line), (ProblemKind::ImagesMissingAtEnd, Some(8)));
    for i in [6, 7] {
        write_gray8(&dir.join(format!("img/image_0_{i}.png")), 32, 24);
    }

    // The first image disagrees with the calibration's 32x24.
    write_gray8(&dir.join("img/image_0_0.png"), 30, 24);
    let (path, line, message) = parse_error(load_sequence(&dir).unwrap_err());
    assert_eq!((path, line), (list.clone(), 2));
    assert!(
        message.contains("30x24") && message.contains("32x24"),
        "{message}"
    );
    write_gray8(&dir.join("img/image_0_0.png"), 32, 24);

    // Timestamps that do not increase.
    let text = std::fs::read_to_string(&list).unwrap();
    let broken = text.replace("4 100.260000", "4 100.200000");
    assert_ne!(text, broken);
    std::fs::write(&list, broken).unwrap();
    let (path, line, message) = parse_error(load_sequence(&dir).unwrap_err());
    assert_eq!((path, line), (list.clone(), 6));
    assert!(message.contains("strictly increase"), "{message}");
    std::fs::write(&list, &text).unwrap();

    // A truncated first image is a PNG error naming the image.
    let first = dir.join("img/image_0_0.png");
    let bytes = std::fs::read(&first).unwrap();
    std::fs::write(&first, &bytes[..20]).unwrap();
    let e = load_sequence(&dir).unwrap_err().to_string();
    assert!(e.contains("image_0_0.png"), "{e}");
}

#[test]
fn simulated_placeholder_images_and_features_load_and_images_beside_features_too() {
    let root = TempDir::new("placeholder");
    let dir = root.0.join("seq");
    write_imu_and_gt(&dir, 100.0);
    // An images.txt naming files that do not exist, as the simulator writes it.
    let mut s = String::from("# id timestamp image_name\n");
    for i in 0..10 {
        s.push_str(&format!(
            "{i} {:.6} sim/frame_{i:06}\n",
            100.1 + i as f64 * 0.04
        ));
    }
    std::fs::write(dir.join("images.txt"), &s).unwrap();
    std::fs::write(dir.join("camchain-imucam-x.yaml"), CAMCHAIN).unwrap();
    let (seq, report) = load_sequence_report(&dir, &ReadOptions::default()).unwrap();
    assert!(seq.images.is_none() && seq.frames.is_none());
    assert_eq!(report.problems[0].kind, ProblemKind::ImagesWithoutFeatures);
    assert_eq!(find_camera_images(&dir).unwrap(), None);
    // With features.txt the frames come from it, and the placeholders are no problem.
    std::fs::write(
        dir.join("features.txt"),
        "# timestamp feature_id x y u v vx vy\n",
    )
    .unwrap();
    let (seq, report) = load_sequence_report(&dir, &ReadOptions::default()).unwrap();
    assert_eq!(seq.frames.as_ref().unwrap().len(), 10);
    assert!(seq.images.is_none() && seq.camera.is_none());
    assert!(report.problems.is_empty(), "{:?}", report.problems);
    // Images that exist beside features.txt (a rendered simulated sequence) are loaded too,
    // and validated as strictly as without it.
    write_uzh_images(&dir, "images.txt", 0, 10, 100.1);
    let seq = load_sequence(&dir).unwrap();
    assert_eq!(seq.frames.as_ref().unwrap().len(), 10);
    let images = seq.images.as_ref().expect("images beside features.txt");
    assert_eq!(images.cam0.frames.len(), 10);
    assert_eq!(seq.camera.as_ref(), Some(&images.cam0.calibration));
    std::fs::remove_file(dir.join("img/image_0_3.png")).unwrap();
    let e = load_sequence(&dir).unwrap_err().to_string();
    assert!(
        e.contains("image_0_3.png") && e.contains("does not exist"),
        "{e}"
    );
}

#[test]
fn euroc_sequence_with_stereo_images() {
    let root = TempDir::new("euroc");
    let dir = root.0.join("V1_01_easy");
    let mav0 = dir.join("mav0");
    std::fs::create_dir_all(mav0.join("imu0")).unwrap();
    let t0_ns: u64 = 1_403_715_273_000_000_000;
    let mut imu =
        String::from("#timestamp [ns],w_RS_S_x,w_RS_S_y,w_RS_S_z,a_RS_S_x,a_RS_S_y,a_RS_S_z\n");
    for i in 0..=400u64 {
        imu.push_str(&format!("{},0,0,0,0,0,9.81\n", t0_ns + i * 5_000_000));
    }
    std::fs::write(mav0.join("imu0/data.csv"), imu).unwrap();
    let gt: Vec<PoseSample> = (0..=200)
        .map(|i| PoseSample {
            t_s: 1_403_715_273.0 + i as f64 * 1e-2,
            position_m: Vector3::zeros(),
            orientation: UnitQuaternion::identity(),
        })
        .collect();
    icd_data::formats::tum::write_tum(&dir.join("groundtruth.txt"), &gt, &[]).unwrap();
    for cam in ["cam0", "cam1"] {
        let cam_dir = mav0.join(cam);
        let mut list = String::from("#timestamp [ns],filename\r\n");
        for i in 0..20u64 {
            let t = t0_ns + 100_000_000 + i * 50_000_000;
            write_gray8(&cam_dir.join(format!("data/{t}.png")), 32, 24);
            list.push_str(&format!("{t},{t}.png\r\n"));
        }
        std::fs::write(cam_dir.join("data.csv"), list).unwrap();
        let yaml = if cam == "cam0" {
            SENSOR_YAML.to_string()
        } else {
            SENSOR_YAML.replace("0.1,\n", "0.21,\n")
        };
        std::fs::write(cam_dir.join("sensor.yaml"), yaml).unwrap();
    }
    let (seq, report) = load_sequence_report(&dir, &ReadOptions::default()).unwrap();
    let images = seq.images.as_ref().unwrap();
    assert_eq!(images.cam0.frames.len(), 20);
    assert_eq!(images.cam0.calibration.rate_hz, 20.0);
    assert_eq!(images.cam0.calibration_file, mav0.join("cam0/sensor.yaml"));
    // cam1 sits 11 cm from cam0 along the body's x; cam0's origin, seen from cam1, is cam0's
    // T_BS translation mapped by cam1's inverse T_BS.
    let t10 = images.t_cam1_cam0.unwrap();
    let origin0_in_cam1 = t10 * nalgebra::Point3::origin();
    let direct = images
        .cam1
        .as_ref()
        .unwrap()
        .calibration
        .imu_from_cam()
        .inverse()
        * nalgebra::Point3::from(Vector3::new(0.1, 0.2, 0.3));
    assert!((origin0_in_cam1 - direct).norm() < 1e-12);
    assert!((t10.translation.vector.norm() - 0.11).abs() < 1e-12);
    assert!(report.problems.is_empty(), "{:?}", report.problems);
    assert_eq!(seq.camera.as_ref().unwrap().fx, 40.0);

    // Non-increasing nanosecond timestamps in cam1's list.
    let list = mav0.join("cam1/data.csv");
    let text = std::fs::read_to_string(&list).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines.swap(3, 4);
    std::fs::write(&list, lines.join("\n")).unwrap();
    let (path, line, message) = parse_error(load_sequence(&dir).unwrap_err());
    assert_eq!((path, line), (list.clone(), 5));
    assert!(message.contains("goes backwards"), "{message}");
}
