//! A sequence's image stream through the tracker: decode each PNG, predict the rotation from
//! the gyroscope, track, and collect the frames the estimator reads.
//!
//! Owns the order of frames, the pairing of stereo images, the gyro integration between
//! frames, and timing. Frame times stay on the camera clock, as `features.txt` stores them (the
//! runner applies `timeshift_cam_imu`); the gyro is read at `t + timeshift` for the prediction.

use super::camera::CameraModel;
use super::tracker::{FeatureTracker, TrackerConfig};
use icd_data::image::{GrayImage, read_png_gray};
use icd_data::{CameraCalibration, CameraFrame, CameraImages, ImageEntry, ImuSample};
use nalgebra::{Rotation3, UnitQuaternion};
use std::path::PathBuf;
use std::time::Instant;

/// Two images closer than this [s] are one stereo pair (EuRoC's cameras are triggered together;
/// their timestamps are equal to the nanosecond).
const STEREO_PAIR_TOLERANCE_S: f64 = 1e-3;

/// Errors of the image front-end: each names the file at fault.
#[derive(Debug, thiserror::Error)]
pub enum FrontendError {
    #[error(transparent)]
    Data(#[from] icd_data::DataError),
    #[error("{path}: image is {width}×{height} px, the calibration says {cal_width}×{cal_height}")]
    Size {
        path: PathBuf,
        width: usize,
        height: usize,
        cal_width: u32,
        cal_height: u32,
    },
    #[error("{0}")]
    Input(String),
}

/// What the front-end produced for a stream, with its cost.
#[derive(Debug, Clone, Default)]
pub struct FrontendOutput {
    /// One frame per image of cam0, in time order (camera clock), empty where nothing could be
    /// tracked (an all-black frame).
    pub frames: Vec<CameraFrame>,
    /// cam1's observations of the same ids, with stereo.
    pub right_frames: Option<Vec<CameraFrame>>,
    pub timing: FrontendTiming,
}

/// Wall-clock cost of the stream [s].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FrontendTiming {
    /// PNG decoding.
    pub decode_s: f64,
    /// Equalisation, pyramids, LK, detection, lifting (everything in the tracker).
    pub track_s: f64,
    pub frames: usize,
}

/// Tracks every image of `images.cam0` (and `cam1` with `config.stereo`). `imu` feeds the
/// rotation-aided prediction when `config.rotation_prediction` is on and the IMU covers the
/// frame interval; pass an empty slice to track without it.
pub fn track_stream(
    images: &CameraImages,
    imu: &[ImuSample],
    config: &TrackerConfig,
) -> Result<FrontendOutput, FrontendError> {
    let cam0 = &images.cam0;
    let left = CameraModel::from_calibration(&cam0.calibration);
    let cam1 = images.cam1.as_ref().filter(|_| config.stereo);
    let right = cam1.map(|s| CameraModel::from_calibration(&s.calibration));
    let mut tracker = FeatureTracker::new(config.clone(), left, right);
    let gyro = GyroRotation::new(&cam0.calibration, imu);
    let mut out = FrontendOutput {
        right_frames: cam1.map(|_| Vec::new()),
        ..FrontendOutput::default()
    };
    let mut right_index = 0usize;
    let mut prev_t: Option<f64> = None;
    for entry in &cam0.frames {
        let start = Instant::now();
        let image = decode(entry, &cam0.calibration)?;
        let right_image = match cam1 {
            Some(s) => pair(&s.frames, &mut right_index, entry.t_s)
                .map(|e| decode(e, &s.calibration))
                .transpose()?,
            None => None,
        };
        let decoded = Instant::now();
        let rotation = prev_t.and_then(|t0| gyro.camera_rotation(t0, entry.t_s));
        let frame = tracker.track(entry.t_s, &image, right_image.as_ref(), rotation.as_ref());
        out.timing.decode_s += (decoded - start).as_secs_f64();
        out.timing.track_s += decoded.elapsed().as_secs_f64();
        out.timing.frames += 1;
        out.frames.push(frame.left);
        if let Some(r) = out.right_frames.as_mut() {
            r.push(frame.right.unwrap_or(CameraFrame {
                t_s: entry.t_s,
                features: Vec::new(),
            }));
        }
        prev_t = Some(entry.t_s);
    }
    Ok(out)
}

/// Decodes one image and checks it against the calibrated resolution.
pub fn decode(
    entry: &ImageEntry,
    calibration: &CameraCalibration,
) -> Result<GrayImage, FrontendError> {
    let image = read_png_gray(&entry.path)?.image;
    if image.width != calibration.width_px as usize
        || image.height != calibration.height_px as usize
    {
        return Err(FrontendError::Size {
            path: entry.path.clone(),
            width: image.width,
            height: image.height,
            cal_width: calibration.width_px,
            cal_height: calibration.height_px,
        });
    }
    Ok(image)
}

/// The right image taken with the left one at `t_s` (lists are time-ordered; the cursor only
/// moves forward).
fn pair<'a>(frames: &'a [ImageEntry], cursor: &mut usize, t_s: f64) -> Option<&'a ImageEntry> {
    while *cursor < frames.len() && frames[*cursor].t_s < t_s - STEREO_PAIR_TOLERANCE_S {
        *cursor += 1;
    }
    frames
        .get(*cursor)
        .filter(|e| (e.t_s - t_s).abs() <= STEREO_PAIR_TOLERANCE_S)
}

/// The camera's rotation between two frames from the gyroscope (bias not removed: over one
/// frame interval a 0.01 rad/s bias moves a point by a fraction of a pixel).
pub struct GyroRotation<'a> {
    imu: &'a [ImuSample],
    shift_s: f64,
    r_imu_cam: Rotation3<f64>,
}

impl<'a> GyroRotation<'a> {
    pub fn new(calibration: &CameraCalibration, imu: &'a [ImuSample]) -> Self {
        Self {
            imu,
            shift_s: calibration.timeshift_cam_imu_s,
            r_imu_cam: calibration.imu_from_cam().rotation.to_rotation_matrix(),
        }
    }

    /// `R_cur_prev` of the camera between camera-clock times `t0_s < t1_s` (bearings of the
    /// previous frame into the current one), or `None` when the IMU does not cover the
    /// interval.
    pub fn camera_rotation(&self, t0_s: f64, t1_s: f64) -> Option<Rotation3<f64>> {
        let r_b0_b1 = integrate_gyro(self.imu, t0_s + self.shift_s, t1_s + self.shift_s)?;
        let r_c0_c1 = self.r_imu_cam.inverse() * r_b0_b1 * self.r_imu_cam;
        Some(r_c0_c1.inverse())
    }
}

/// Orientation of the body at `t1` in the body at `t0` (`R_b0_b1`), midpoint integration of
/// the piecewise-linear gyro signal clipped to `[t0, t1]`.
pub fn integrate_gyro(imu: &[ImuSample], t0_s: f64, t1_s: f64) -> Option<Rotation3<f64>> {
    if imu.len() < 2 || !(t1_s > t0_s) || t0_s < imu[0].t_s || t1_s > imu[imu.len() - 1].t_s {
        return None;
    }
    let start = imu.partition_point(|s| s.t_s <= t0_s).saturating_sub(1);
    let mut q = UnitQuaternion::identity();
    for w in imu[start..].windows(2) {
        let (a, b) = (&w[0], &w[1]);
        if a.t_s >= t1_s {
            break;
        }
        let (ta, tb) = (a.t_s.max(t0_s), b.t_s.min(t1_s));
        if tb <= ta {
            continue;
        }
        let span = b.t_s - a.t_s;
        let at = |t: f64| a.gyro_rad_s + (b.gyro_rad_s - a.gyro_rad_s) * ((t - a.t_s) / span);
        let omega = (at(ta) + at(tb)) * 0.5;
        q *= UnitQuaternion::from_scaled_axis(omega * (tb - ta));
    }
    Some(q.to_rotation_matrix())
}
