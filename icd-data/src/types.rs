//! In-memory data model shared by every crate of the workspace.
//!
//! Conventions (the same as UZH-FPV, EuRoC and VINS-Fusion):
//! * times are seconds (`f64`) on the sensor clock of the sequence; only differences matter;
//! * the world frame is z-up with gravity `(0, 0, -9.81)` m/s², so a resting accelerometer reads
//!   `+9.81` on its up axis (specific force, gravity included);
//! * `orientation` is the Hamilton quaternion of the body (IMU) frame in the world frame
//!   (`R_world_body`), `position_m` is the body origin in the world frame;
//! * IMU measurements are in the body frame.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Magnitude of gravity used by the simulator and the estimator \[m/s²\].
pub const GRAVITY_M_S2: f64 = 9.81;

/// One IMU measurement: angular rate and specific force in the body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    pub t_s: f64,
    /// Angular rate \[rad/s\], body frame.
    pub gyro_rad_s: Vector3<f64>,
    /// Specific force (gravity included) \[m/s²\], body frame.
    pub acc_m_s2: Vector3<f64>,
}

/// One ground-truth pose: the body (IMU) frame in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    pub t_s: f64,
    pub position_m: Vector3<f64>,
    /// `R_world_body` as a unit quaternion (Hamilton convention).
    pub orientation: UnitQuaternion<f64>,
}

impl PoseSample {
    /// The pose as an isometry `T_world_body`.
    pub fn isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(self.position_m.into(), self.orientation)
    }
}

/// One feature observation in one camera frame, in the form VINS-Fusion's front-end publishes
/// (`[x, y, 1, u, v, vx, vy]`, see `feature_tracker.cpp`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureObservation {
    /// Persistent track id: the same landmark keeps its id while it is tracked.
    pub id: u64,
    /// Undistorted normalized image-plane coordinates (z = 1).
    pub x: f64,
    pub y: f64,
    /// Distorted pixel coordinates.
    pub u_px: f64,
    pub v_px: f64,
    /// Normalized-plane velocity from the previous frame of the same track \[1/s\] (0 for a new track).
    pub vx_per_s: f64,
    pub vy_per_s: f64,
}

/// All feature observations of one camera frame. A frame with no features (a blackout, or a
/// frame where tracking failed) is still a frame: the estimator sees that time passes.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CameraFrame {
    pub t_s: f64,
    pub features: Vec<FeatureObservation>,
}

/// Lens model of a camera. UZH-FPV's Davis and Snapdragon cameras use the equidistant
/// (Kannala–Brandt) model as calibrated by Kalibr.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistortionModel {
    /// Kalibr `equidistant`: θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸).
    Equidistant,
    /// Kalibr `radtan` (k1, k2, p1, p2), as EuRoC.
    Radtan,
    /// No distortion.
    None,
}

/// Intrinsics and extrinsics of one camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraCalibration {
    pub width_px: u32,
    pub height_px: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion_model: DistortionModel,
    pub distortion: [f64; 4],
    /// Pose of the camera in the IMU (body) frame, `T_imu_cam` (translation \[m\], quaternion
    /// `[x, y, z, w]`). Kalibr stores `T_cam_imu`, its inverse.
    pub t_imu_cam_translation_m: [f64; 3],
    pub t_imu_cam_quaternion_xyzw: [f64; 4],
    /// Camera-to-IMU clock offset \[s\] as Kalibr's `timeshift_cam_imu`: t_imu = t_cam + shift.
    pub timeshift_cam_imu_s: f64,
    /// Nominal frame rate \[Hz\].
    pub rate_hz: f64,
}

impl CameraCalibration {
    /// `T_imu_cam` as an isometry.
    pub fn imu_from_cam(&self) -> Isometry3<f64> {
        let [qx, qy, qz, qw] = self.t_imu_cam_quaternion_xyzw;
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(qw, qx, qy, qz));
        let t = Vector3::from(self.t_imu_cam_translation_m);
        Isometry3::from_parts(t.into(), q)
    }
}

/// One camera image of a stream: its time and its file. Pixels are not loaded; the front-end
/// decodes a frame when it needs it ([`crate::image::read_png_gray`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ImageEntry {
    /// Capture time \[s\] on the camera clock as the image list gives it (EuRoC: the shared
    /// sensor clock; UZH-FPV: add the calibration's `timeshift_cam_imu_s` for the IMU clock).
    pub t_s: f64,
    /// The image file (the list's name joined to the directory it is relative to).
    pub path: PathBuf,
}

/// The images of one camera and its calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageStream {
    pub calibration: CameraCalibration,
    /// Strictly increasing in time; every file existed when the sequence was loaded.
    pub frames: Vec<ImageEntry>,
    /// The image list the frames came from (`cam0/data.csv`, `images.txt`, `left_images.txt`).
    pub list_file: PathBuf,
    /// The file the calibration came from (`sensor.yaml`, `camchain-imucam-*.yaml`, or
    /// `calibration.json`).
    pub calibration_file: PathBuf,
}

/// The camera images of a sequence: cam0 (the left camera of a stereo pair) and, for stereo,
/// cam1 with the extrinsic between the two.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraImages {
    pub cam0: ImageStream,
    pub cam1: Option<ImageStream>,
    /// `T_cam1_cam0`, mapping points from cam0's frame into cam1's; `Some` exactly when `cam1`
    /// is.
    pub t_cam1_cam0: Option<Isometry3<f64>>,
}

/// Nominal noise figures of an IMU in Kalibr's continuous-time units, as an estimator would be
/// configured with them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuNoiseDensities {
    /// Accelerometer white noise \[m/s²/√Hz\].
    pub accelerometer_noise_density: f64,
    /// Accelerometer bias random walk \[m/s³/√Hz\].
    pub accelerometer_random_walk: f64,
    /// Gyroscope white noise \[rad/s/√Hz\].
    pub gyroscope_noise_density: f64,
    /// Gyroscope bias random walk \[rad/s²/√Hz\].
    pub gyroscope_random_walk: f64,
    /// Nominal IMU rate \[Hz\].
    pub rate_hz: f64,
}

/// The noise of a simulated IMU as the simulator derives it from its own sensor model
/// (`calibration.json` → `imu_sensor_model`): white-noise densities that include the motor
/// vibration and quantisation as an equivalent white density at the sample rate, and the
/// random walks, each with its derivation. Real datasets have none (their calibration's
/// [`ImuNoiseDensities`] is all there is).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuSensorNoise {
    pub densities: ImuNoiseDensities,
    /// How each figure follows from the sensor model, keyed by the field name.
    pub derivation: std::collections::BTreeMap<String, String>,
}

/// Which files a sequence directory provided, and where it lives.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SequenceSource {
    pub dir: PathBuf,
    /// True when the data was written by this workspace's simulator (`sim.json` present).
    pub simulated: bool,
    /// Every change the opt-in reader repairs made while loading (dropped samples, skipped
    /// lines, repaired timestamps), each with file and line; empty for a strict load. A run's
    /// data source lists them.
    pub repairs: Vec<crate::formats::Problem>,
    /// Stretches without IMU samples longer than `GAP_FACTOR` nominal periods, in time order
    /// (a warning, printed once per sequence by every command: see [`Sequence::gap_warning`]).
    pub imu_gaps: Vec<ImuGap>,
}

/// A stretch of an IMU log without samples.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuGap {
    /// Time of the last sample before the gap \[s\].
    pub t_s: f64,
    /// Time to the next sample \[s\].
    pub duration_s: f64,
}

/// The gaps of an IMU log: steps longer than `GAP_FACTOR` times its median period, the
/// criterion (and the period) of the reader's stream statistics, so the gaps listed are the
/// ones `inspect` counts.
pub fn find_imu_gaps(imu: &[ImuSample], median_period_s: f64) -> Vec<ImuGap> {
    let limit = crate::formats::validate::GAP_FACTOR * median_period_s;
    imu.windows(2)
        .filter(|w| median_period_s > 0.0 && w[1].t_s - w[0].t_s > limit)
        .map(|w| ImuGap {
            t_s: w[0].t_s,
            duration_s: w[1].t_s - w[0].t_s,
        })
        .collect()
}

impl Sequence {
    /// The one-line warning about the IMU log's gaps (count, longest with its time), `None`
    /// without gaps. Every command that loads data prints it once per sequence.
    pub fn gap_warning(&self) -> Option<String> {
        let gaps = &self.source.imu_gaps;
        let longest = gaps
            .iter()
            .copied()
            .reduce(|a, b| if b.duration_s > a.duration_s { b } else { a })?;
        let t0 = self.imu.first().map_or(0.0, |s| s.t_s);
        Some(format!(
            "warning: {}: the IMU log has {} gap{} (steps over {} sample periods), the longest {:.3} s from t = {:.3} s ({:.3} s after the first sample)",
            self.name,
            gaps.len(),
            if gaps.len() == 1 { "" } else { "s" },
            crate::formats::validate::GAP_FACTOR,
            longest.duration_s,
            longest.t_s,
            longest.t_s - t0
        ))
    }
}

/// One recorded (or simulated) flight.
#[derive(Debug, Clone, Default)]
pub struct Sequence {
    /// Sequence name, e.g. `indoor_forward_3`.
    pub name: String,
    pub imu: Vec<ImuSample>,
    pub groundtruth: Vec<PoseSample>,
    /// Camera frames with feature tracks, when the sequence has them (`features.txt`).
    pub frames: Option<Vec<CameraFrame>>,
    /// The camera the frames (or cam0's images) come from.
    pub camera: Option<CameraCalibration>,
    /// Camera image files with their calibration, when the sequence has real images (EuRoC
    /// `mav0/cam0/data.csv`, UZH-FPV `images.txt` / `left_images.txt` with a Kalibr chain, or a
    /// simulated sequence's rendered `img/` with `calibration.json`'s camera). Set beside
    /// `frames` too when the sequence has both feature tracks and images.
    pub images: Option<CameraImages>,
    /// The calibration's IMU noise figures (Kalibr's, for UZH-FPV and EuRoC).
    pub imu_noise: Option<ImuNoiseDensities>,
    /// A simulated sequence's own IMU noise model ([`ImuSensorNoise`]); `None` on real data.
    pub imu_sensor_noise: Option<ImuSensorNoise>,
    pub source: SequenceSource,
}

impl Sequence {
    /// Time span covered by both IMU and ground truth `[start, end]` \[s\], the part of a sequence
    /// that windows and splits use. `None` when the two do not overlap.
    pub fn overlap_s(&self) -> Option<(f64, f64)> {
        self.overlap_with_offset_s(0.0)
    }

    /// [`Sequence::overlap_s`] when the ground truth is read at IMU time + `gt_offset_s` (a
    /// ground-truth alignment's clock offset): the IMU times whose ground truth exists, on the
    /// IMU's clock.
    pub fn overlap_with_offset_s(&self, gt_offset_s: f64) -> Option<(f64, f64)> {
        let (imu0, imu1) = (self.imu.first()?.t_s, self.imu.last()?.t_s);
        let (gt0, gt1) = (self.groundtruth.first()?.t_s, self.groundtruth.last()?.t_s);
        let (a, b) = (imu0.max(gt0 - gt_offset_s), imu1.min(gt1 - gt_offset_s));
        (b > a).then_some((a, b))
    }
}

/// Interpolates the ground-truth pose at `t_s`: linear in position, slerp in orientation.
/// Returns `None` outside the covered time span. `poses` must be sorted by time.
pub fn interpolate_pose(poses: &[PoseSample], t_s: f64) -> Option<PoseSample> {
    let first = poses.first()?;
    let last = poses.last()?;
    if !(t_s >= first.t_s && t_s <= last.t_s) {
        return None;
    }
    // partition_point gives the first pose strictly after t; its predecessor brackets t.
    let hi = poses.partition_point(|p| p.t_s <= t_s);
    if hi == poses.len() {
        return Some(*last);
    }
    // `hi ≥ 1` for sorted poses (the first is at or before t); unsorted ones give `None`
    // rather than an index panic.
    let (a, b) = (poses.get(hi.checked_sub(1)?)?, &poses[hi]);
    let s = (t_s - a.t_s) / (b.t_s - a.t_s);
    Some(PoseSample {
        t_s,
        position_m: a.position_m.lerp(&b.position_m, s),
        orientation: a.orientation.slerp(&b.orientation, s),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(t: f64, x: f64, yaw: f64) -> PoseSample {
        PoseSample {
            t_s: t,
            position_m: Vector3::new(x, 0.0, 0.0),
            orientation: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        }
    }

    #[test]
    fn interpolation_is_linear_in_position_and_geodesic_in_rotation() {
        let poses = [
            pose(0.0, 0.0, 0.0),
            pose(1.0, 2.0, 0.4),
            pose(2.0, 2.0, 0.4),
        ];
        let p = interpolate_pose(&poses, 0.25).unwrap();
        assert!((p.position_m.x - 0.5).abs() < 1e-12);
        assert!((p.orientation.euler_angles().2 - 0.1).abs() < 1e-12);
        assert_eq!(interpolate_pose(&poses, 2.0).unwrap().position_m.x, 2.0);
        assert!(interpolate_pose(&poses, -0.1).is_none());
        assert!(interpolate_pose(&poses, 2.1).is_none());
    }
}
