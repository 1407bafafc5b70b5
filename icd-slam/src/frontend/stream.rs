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

/// Two images closer than this \[s\] are one stereo pair (EuRoC's cameras are triggered together;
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

/// Wall-clock cost of the stream \[s\].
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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn samples(rate_hz: f64, t1: f64, omega: impl Fn(f64) -> Vector3<f64>) -> Vec<ImuSample> {
        (0..=(t1 * rate_hz) as usize)
            .map(|k| {
                let t = k as f64 / rate_hz;
                ImuSample {
                    t_s: t,
                    gyro_rad_s: omega(t),
                    acc_m_s2: Vector3::zeros(),
                }
            })
            .collect()
    }

    /// The rotation angle between two rotations, from the matrix difference (‖R − T‖_F = 2√2
    /// sin(θ/2)): accurate at tiny angles, where the trace-based `angle_to` is not.
    fn angle_between(r: &Rotation3<f64>, t: &Rotation3<f64>) -> f64 {
        let d = (r.matrix() - t.matrix()).norm();
        2.0 * (d / (2.0 * 2f64.sqrt())).asin()
    }

    #[test]
    fn a_constant_rate_integrates_to_its_exponential() {
        let w = Vector3::new(0.4, -1.3, 2.2);
        let imu = samples(200.0, 1.0, |_| w);
        // Interval ends between samples: clipped, not rounded to the samples.
        let r = integrate_gyro(&imu, 0.1234, 0.1567).unwrap();
        let truth = Rotation3::from_scaled_axis(w * (0.1567 - 0.1234));
        let e = angle_between(&r, &truth);
        assert!(e < 1e-13, "{e}");
    }

    #[test]
    fn a_varying_rate_matches_the_analytic_rotation_about_a_fixed_axis() {
        // ω(t) = a (1 + t) about a fixed axis: angle = a (Δt + (t1² − t0²)/2), exact for the
        // piecewise-linear signal the midpoint rule integrates.
        let axis = Vector3::new(0.0, 0.6, 0.8);
        let imu = samples(1000.0, 2.0, |t| axis * (1.0 + t));
        let (t0, t1) = (0.3, 0.9);
        let r = integrate_gyro(&imu, t0, t1).unwrap();
        let angle = (t1 - t0) + (t1 * t1 - t0 * t0) / 2.0;
        let truth = Rotation3::from_scaled_axis(axis * angle);
        let e = angle_between(&r, &truth);
        assert!(e < 1e-12, "{e}");
    }

    #[test]
    fn intervals_outside_the_log_give_no_rotation() {
        let imu = samples(100.0, 1.0, |_| Vector3::new(0.0, 0.0, 1.0));
        assert!(integrate_gyro(&imu, -0.1, 0.5).is_none());
        assert!(integrate_gyro(&imu, 0.5, 1.5).is_none());
        assert!(integrate_gyro(&imu, 0.5, 0.5).is_none());
        assert!(integrate_gyro(&[], 0.0, 0.1).is_none());
    }
}
