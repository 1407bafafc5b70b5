//! Camera calibration files: EuRoC ASL `sensor.yaml` and Kalibr's `camchain-imucam-*.yaml`,
//! read into [`CameraCalibration`] (intrinsics, distortion, `T_imu_cam`, clock offset, rate).
//!
//! * EuRoC `mav0/camN/sensor.yaml` (OpenCV `%YAML:1.0` style): `T_BS` as
//!   `{cols: 4, rows: 4, data: [16 numbers]}` is the sensor's pose in the body frame
//!   (body ← sensor); `rate_hz`, `resolution: [w, h]`, `camera_model: pinhole`,
//!   `intrinsics: [fu, fv, cu, cv]`, `distortion_model: radial-tangential | equidistant`,
//!   `distortion_coefficients: [4 numbers]`. EuRoC's body frame is the IMU's (`imu0`'s `T_BS`
//!   is the identity), so `T_imu_cam = T_BS`; where `mav0/imu0/sensor.yaml` is at hand,
//!   [`read_euroc_camera`] composes `T_BS_imu⁻¹ · T_BS_cam` instead of assuming it. The
//!   VI-sensor triggers camera and IMU on one clock: the time shift is 0.
//! * Kalibr `camchain-imucam-*.yaml` (UZH-FPV): per camera `cam0:`, `cam1:` with `T_cam_imu`
//!   (4x4, IMU → camera, so `T_imu_cam` is its inverse), `intrinsics`, `distortion_model:
//!   equidistant | radtan`, `distortion_coeffs`, `resolution`, `timeshift_cam_imu`, and for
//!   `cam1` the stereo extrinsic `T_cn_cnm1` (`T_cam1_cam0`). Kalibr does not store a frame
//!   rate: the caller gives it (the sequence loader derives it from the image timestamps,
//!   [`crate::formats::validate::nominal_rate_hz`], the mean of the frame intervals near the
//!   median one). A camera-only `camchain-*.yaml` (no `T_cam_imu`) is an error saying the
//!   imu-camera chain is needed.
//!
//! Both are read with this crate's strict YAML-subset reader (the private `formats::yaml`); every error
//! names file and line (a missing key names the line of the block it is missing from).
//! Transforms are validated: bottom row `0 0 0 1`, rotation orthonormal with determinant +1.

use super::yaml::{Node, YamlFile};
use crate::error::Result;
use crate::types::{CameraCalibration, DistortionModel};
use nalgebra::{Isometry3, Matrix3, Matrix4, Translation3, UnitQuaternion, Vector3};
use std::path::Path;

/// Largest accepted deviation of `RᵀR` from the identity and of the bottom row from
/// `0 0 0 1`. Kalibr prints 16–17 digits and EuRoC 12, orthonormal to ~1e-9; a larger error
/// means a mistyped or transposed matrix.
const ROTATION_TOLERANCE: f64 = 1e-5;

/// What a Kalibr imu-camera chain holds for the first two cameras.
#[derive(Debug, Clone, PartialEq)]
pub struct KalibrCamchain {
    pub cam0: CameraCalibration,
    pub cam1: Option<CameraCalibration>,
    /// `T_cam1_cam0` (points in cam0 → cam1): cam1's `T_cn_cnm1` as printed, or, without it,
    /// `T_cam1_imu · T_cam0_imu⁻¹`. `Some` exactly when `cam1` is.
    pub t_cam1_cam0: Option<Isometry3<f64>>,
}

/// Reads an EuRoC camera `sensor.yaml`, taking the body frame for the IMU frame (true of
/// every EuRoC sequence: `imu0`'s `T_BS` is the identity).
pub fn read_euroc_sensor_yaml(path: &Path) -> Result<CameraCalibration> {
    read_euroc_camera(path, None)
}

/// Reads an EuRoC camera `sensor.yaml`; with the IMU's `sensor.yaml`, `T_imu_cam` is
/// `T_BS_imu⁻¹ · T_BS_cam` (otherwise `T_BS_cam`, see [`read_euroc_sensor_yaml`]).
pub fn read_euroc_camera(path: &Path, imu_sensor_yaml: Option<&Path>) -> Result<CameraCalibration> {
    let y = YamlFile::read(path)?;
    let root = &y.root;
    if let Some(t) = y.get(root, "sensor_type") {
        let kind = y.str(t, "sensor_type")?;
        if kind != "camera" {
            return Err(y.error(
                t.line,
                format!("sensor_type is `{kind}`: this is not a camera's sensor.yaml"),
            ));
        }
    }
    let what = "sensor.yaml";
    let body_cam = opencv_matrix(&y, y.require(root, "T_BS", what)?, "T_BS")?;
    let rate = y.require(root, "rate_hz", what)?;
    let rate_hz = y.f64(rate, "rate_hz")?;
    if rate_hz <= 0.0 {
        return Err(y.error(
            rate.line,
            format!("rate_hz must be positive, found {rate_hz}"),
        ));
    }
    let model = y.require(root, "distortion_model", what)?;
    let distortion_model = match y.str(model, "distortion_model")? {
        "radial-tangential" | "radtan" => DistortionModel::Radtan,
        "equidistant" => DistortionModel::Equidistant,
        "none" => DistortionModel::None,
        other => {
            return Err(y.error(
                model.line,
                format!(
                    "distortion_model `{other}` is not supported (radial-tangential, equidistant or none)"
                ),
            ));
        }
    };
    let intrinsics = Intrinsics::read(&y, root, what, "distortion_coefficients", distortion_model)?;
    let imu_from_cam = match imu_sensor_yaml {
        None => body_cam,
        Some(p) => read_euroc_t_bs(p)?.inverse() * body_cam,
    };
    Ok(intrinsics.calibration(imu_from_cam, 0.0, rate_hz))
}

/// The `T_BS` (body ← sensor) of any EuRoC `sensor.yaml` (camera, IMU, Vicon, …).
pub fn read_euroc_t_bs(path: &Path) -> Result<Isometry3<f64>> {
    let y = YamlFile::read(path)?;
    opencv_matrix(&y, y.require(&y.root, "T_BS", "sensor.yaml")?, "T_BS")
}

/// Reads a Kalibr imu-camera chain (`camchain-imucam-*.yaml`): `cam0` and, when present,
/// `cam1` (further cameras are not read). `rate_hz` is given to every camera: Kalibr does not
/// store it.
pub fn read_kalibr_camchain(path: &Path, rate_hz: f64) -> Result<KalibrCamchain> {
    let y = YamlFile::read(path)?;
    let root = &y.root;
    let cam0_node = y.get(root, "cam0").ok_or_else(|| {
        y.error(
            0,
            "no `cam0:` block: not a Kalibr camera chain (camchain-imucam-*.yaml)",
        )
    })?;
    let cam0 = kalibr_camera(&y, cam0_node, "cam0", rate_hz)?;
    let Some(cam1_node) = y.get(root, "cam1") else {
        return Ok(KalibrCamchain {
            cam0: cam0.0,
            cam1: None,
            t_cam1_cam0: None,
        });
    };
    let cam1 = kalibr_camera(&y, cam1_node, "cam1", rate_hz)?;
    let t_cam1_cam0 = match y.get(cam1_node, "T_cn_cnm1") {
        Some(m) => block_matrix(&y, m, "cam1 T_cn_cnm1")?,
        None => cam1.1 * cam0.1.inverse(),
    };
    Ok(KalibrCamchain {
        cam0: cam0.0,
        cam1: Some(cam1.0),
        t_cam1_cam0: Some(t_cam1_cam0),
    })
}

/// One `camN:` block: its calibration and its `T_cam_imu`.
fn kalibr_camera(
    y: &YamlFile,
    cam: &Node,
    name: &str,
    rate_hz: f64,
) -> Result<(CameraCalibration, Isometry3<f64>)> {
    let Some(t) = y.get(cam, "T_cam_imu") else {
        return Err(y.error(
            cam.line,
            format!(
                "{name} has no `T_cam_imu`: this is a camera-only chain (Kalibr's camchain-*.yaml); the imu-camera chain camchain-imucam-*.yaml is needed, it holds the camera-IMU extrinsics and time shift"
            ),
        ));
    };
    let cam_imu = block_matrix(y, t, &format!("{name} T_cam_imu"))?;
    let model = y.require(cam, "distortion_model", name)?;
    let distortion_model = match y.str(model, "distortion_model")? {
        "equidistant" => DistortionModel::Equidistant,
        "radtan" => DistortionModel::Radtan,
        "none" => DistortionModel::None,
        other => {
            return Err(y.error(
                model.line,
                format!(
                    "{name} distortion_model `{other}` is not supported (equidistant, radtan or none)"
                ),
            ));
        }
    };
    let intrinsics = Intrinsics::read(y, cam, name, "distortion_coeffs", distortion_model)?;
    let shift = y.require(cam, "timeshift_cam_imu", name)?;
    let timeshift = y.f64(shift, &format!("{name} timeshift_cam_imu"))?;
    Ok((
        intrinsics.calibration(cam_imu.inverse(), timeshift, rate_hz),
        cam_imu,
    ))
}

/// What both formats share: resolution, pinhole intrinsics and four distortion coefficients.
struct Intrinsics {
    width_px: u32,
    height_px: u32,
    fx_fy_cx_cy: [f64; 4],
    distortion_model: DistortionModel,
    distortion: [f64; 4],
}

impl Intrinsics {
    fn read(
        y: &YamlFile,
        block: &Node,
        what: &str,
        coefficients_key: &str,
        distortion_model: DistortionModel,
    ) -> Result<Intrinsics> {
        let model = y.require(block, "camera_model", what)?;
        let model_name = y.str(model, "camera_model")?;
        if model_name != "pinhole" {
            return Err(y.error(
                model.line,
                format!("camera_model `{model_name}` is not supported (pinhole only)"),
            ));
        }
        let res = y.require(block, "resolution", what)?;
        let wh = y.f64_list(res, "resolution", Some(2))?;
        let size = |v: f64| -> Option<u32> {
            (v >= 1.0 && v <= f64::from(u32::MAX) && v.fract() == 0.0).then_some(v as u32)
        };
        let (Some(width_px), Some(height_px)) = (size(wh[0]), size(wh[1])) else {
            return Err(y.error(
                res.line,
                format!(
                    "resolution must be two positive integers [width, height], found [{}, {}]",
                    wh[0], wh[1]
                ),
            ));
        };
        let k = y.require(block, "intrinsics", what)?;
        let f = y.f64_list(k, "intrinsics [fu, fv, cu, cv]", Some(4))?;
        if f[0] <= 0.0 || f[1] <= 0.0 {
            return Err(y.error(
                k.line,
                format!(
                    "focal lengths must be positive, found fu {} fv {}",
                    f[0], f[1]
                ),
            ));
        }
        let d = y.require(block, coefficients_key, what)?;
        let c = y.f64_list(d, coefficients_key, Some(4))?;
        if distortion_model == DistortionModel::None && c.iter().any(|&x| x != 0.0) {
            return Err(y.error(
                d.line,
                "distortion_model is none but the coefficients are not all zero",
            ));
        }
        Ok(Intrinsics {
            width_px,
            height_px,
            fx_fy_cx_cy: [f[0], f[1], f[2], f[3]],
            distortion_model,
            distortion: [c[0], c[1], c[2], c[3]],
        })
    }

    fn calibration(
        self,
        imu_from_cam: Isometry3<f64>,
        timeshift_cam_imu_s: f64,
        rate_hz: f64,
    ) -> CameraCalibration {
        let q = imu_from_cam.rotation.quaternion();
        let t = imu_from_cam.translation.vector;
        let [fx, fy, cx, cy] = self.fx_fy_cx_cy;
        CameraCalibration {
            width_px: self.width_px,
            height_px: self.height_px,
            fx,
            fy,
            cx,
            cy,
            distortion_model: self.distortion_model,
            distortion: self.distortion,
            t_imu_cam_translation_m: [t.x, t.y, t.z],
            t_imu_cam_quaternion_xyzw: [q.i, q.j, q.k, q.w],
            timeshift_cam_imu_s,
            rate_hz,
        }
    }
}

/// An OpenCV-style matrix map `{rows: 4, cols: 4, data: [16 numbers, row-major]}`.
fn opencv_matrix(y: &YamlFile, node: &Node, what: &str) -> Result<Isometry3<f64>> {
    let rows = y.usize(y.require(node, "rows", what)?, &format!("{what} rows"))?;
    let cols = y.usize(y.require(node, "cols", what)?, &format!("{what} cols"))?;
    if (rows, cols) != (4, 4) {
        return Err(y.error(
            node.line,
            format!("{what} must be a 4x4 transform, found rows {rows} cols {cols}"),
        ));
    }
    let data = y.require(node, "data", what)?;
    let v = y.f64_list(data, &format!("{what} data"), Some(16))?;
    isometry(y, node.line, what, &Matrix4::from_row_slice(&v))
}

/// A Kalibr matrix: a block list of four rows `- [a, b, c, d]`.
fn block_matrix(y: &YamlFile, node: &Node, what: &str) -> Result<Isometry3<f64>> {
    let rows = y.list(node, what)?;
    if rows.len() != 4 {
        return Err(y.error(
            node.line,
            format!(
                "{what} must have 4 rows `- [a, b, c, d]`, found {}",
                rows.len()
            ),
        ));
    }
    let mut m = Matrix4::zeros();
    for (r, row) in rows.iter().enumerate() {
        let v = y.f64_list(row, &format!("{what} row {}", r + 1), Some(4))?;
        for (c, x) in v.into_iter().enumerate() {
            m[(r, c)] = x;
        }
    }
    isometry(y, node.line, what, &m)
}

/// A 4x4 homogeneous transform as an isometry, after checking it is one.
fn isometry(y: &YamlFile, line: usize, what: &str, m: &Matrix4<f64>) -> Result<Isometry3<f64>> {
    let bottom = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
    if bottom
        .iter()
        .zip([0.0, 0.0, 0.0, 1.0])
        .any(|(a, b)| (a - b).abs() > ROTATION_TOLERANCE)
    {
        return Err(y.error(
            line,
            format!("{what}: the last row must be 0 0 0 1, found {bottom:?}"),
        ));
    }
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    if err > ROTATION_TOLERANCE || r.determinant() <= 0.0 {
        return Err(y.error(
            line,
            format!(
                "{what}: the rotation part is not a rotation (|RᵀR − I| = {err:.1e}, det = {:.6}); a mistyped or transposed matrix?",
                r.determinant()
            ),
        ));
    }
    let t = Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    Ok(Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_matrix(&r),
    ))
}
