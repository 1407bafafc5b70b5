//! Feature-track statistics of one sequence's camera observations (from `features.txt` or
//! from the front-end on rendered images), against the scene's true geometry.
//!
//! The reprojection residual against the true landmark: a track's landmark is the point of the
//! rendered scene its first observation's pixel sees at the true camera pose (a ray cast,
//! `icd_data::sim::render::RoomScene::cast`); every later observation is compared with that
//! point projected by the calibrated lens at the frame's true pose. The first observation is
//! left out (zero by construction). So the residual measures how far a track drifts from the
//! 3-D point it started on, the error the estimator's reprojection factors see.
//!
//! Must not run the estimator or write files.

use crate::error::{ExpError, Result};
use icd_data::camera::CameraModel;
use icd_data::sim::render::RoomScene;
use icd_data::{CameraFrame, PoseSample, interpolate_pose};
use nalgebra::{Isometry3, Vector2, Vector3};
use serde::Serialize;
use std::collections::HashMap;

/// Frames with fewer features than this count as starved (VINS needs ~20 for a stable
/// solution; the threshold).
pub const STARVED_FEATURES: usize = 20;

/// What the tracks of one sequence look like.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrackStats {
    pub frames: usize,
    pub mean_features_per_frame: f64,
    /// Fraction of frames with fewer than [`STARVED_FEATURES`] features.
    pub starved_fraction: f64,
    pub tracks: usize,
    /// Frames a track lasts: median and 90th percentile.
    pub track_length_median: f64,
    pub track_length_p90: f64,
    /// Reprojection residual against the true landmark \[px\] (module docs): median, 90th
    /// percentile, and how many observations it is over.
    pub residual_median_px: f64,
    pub residual_p90_px: f64,
    pub residual_observations: usize,
    /// Median residual one frame after detection, and 10 or more frames after it \[px\]:
    /// an offset already at one frame is the detection's (or the geometry's), growth with age
    /// is the tracker's drift.
    pub residual_age1_median_px: f64,
    pub residual_age10_median_px: f64,
}

/// Percentile `p` (0–1) of `v` by the nearest-rank rule on the sorted values; NaN if empty.
fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// The statistics of `frames` (camera times), seen by `camera` (with its `T_imu_cam` and clock
/// offset) along `groundtruth` in `scene`.
pub fn track_stats(
    frames: &[CameraFrame],
    camera: &icd_data::CameraCalibration,
    groundtruth: &[PoseSample],
    scene: &RoomScene,
) -> Result<TrackStats> {
    if frames.is_empty() {
        return Err(ExpError::Input("track statistics: no camera frames".into()));
    }
    let lens = CameraModel::from_calibration(camera);
    let t_imu_cam = camera.imu_from_cam();
    let shift = camera.timeshift_cam_imu_s;
    let pose_at = |t: f64| -> Option<Isometry3<f64>> {
        interpolate_pose(groundtruth, t + shift).map(|p| p.isometry() * t_imu_cam)
    };
    let mut landmark: HashMap<u64, Option<Vector3<f64>>> = HashMap::new();
    let mut length: HashMap<u64, usize> = HashMap::new();
    let mut residuals = Vec::new();
    let (mut age1, mut age10) = (Vec::new(), Vec::new());
    let mut starved = 0usize;
    let mut features = 0usize;
    for f in frames {
        features += f.features.len();
        starved += usize::from(f.features.len() < STARVED_FEATURES);
        let Some(pose) = pose_at(f.t_s) else {
            continue;
        };
        let inverse = pose.inverse();
        for o in &f.features {
            let age = *length.get(&o.id).unwrap_or(&0);
            *length.entry(o.id).or_insert(0) += 1;
            let seen = Vector2::new(o.u_px, o.v_px);
            match landmark.get(&o.id) {
                None => {
                    let point = lens.undistort(&seen).and_then(|xy| {
                        let d = pose.rotation * Vector3::new(xy.x, xy.y, 1.0);
                        scene.cast(&pose.translation.vector, &d)
                    });
                    landmark.insert(o.id, point);
                }
                Some(Some(p)) => {
                    let in_cam = inverse.transform_point(&(*p).into()).coords;
                    if let Some(q) = lens.project(&in_cam) {
                        let r = (q - seen).norm();
                        residuals.push(r);
                        match age {
                            1 => age1.push(r),
                            a if a >= 10 => age10.push(r),
                            _ => {}
                        }
                    }
                }
                Some(None) => {}
            }
        }
    }
    let mut lengths: Vec<f64> = length.values().map(|&n| n as f64).collect();
    let n = frames.len();
    Ok(TrackStats {
        frames: n,
        mean_features_per_frame: features as f64 / n as f64,
        starved_fraction: starved as f64 / n as f64,
        tracks: lengths.len(),
        track_length_median: percentile(&mut lengths, 0.5),
        track_length_p90: percentile(&mut lengths, 0.9),
        residual_observations: residuals.len(),
        residual_median_px: percentile(&mut residuals, 0.5),
        residual_p90_px: percentile(&mut residuals, 0.9),
        residual_age1_median_px: percentile(&mut age1, 0.5),
        residual_age10_median_px: percentile(&mut age10, 0.5),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use icd_data::FeatureObservation;
    use icd_data::sim::render::{RenderConfig, Room, RoomScene};
    use nalgebra::{Translation3, UnitQuaternion};

    /// A camera sliding along a room's wall, observing three wall points exactly (and one
    /// 2 px off in its second frame): residuals 0 except that one, lengths counted.
    #[test]
    fn residuals_are_zero_for_exact_tracks_and_measure_a_displaced_one() {
        let scene = RoomScene::with_room(
            Room {
                lo_m: [0.0, 0.0, 0.0],
                hi_m: [10.0, 8.0, 4.0],
            },
            &RenderConfig::default(),
            1,
        )
        .unwrap();
        let mut cam = icd_data::sim::camera::davis_calibration(
            icd_data::sim::racing::CameraRig::Forward,
            &Default::default(),
        );
        cam.timeshift_cam_imu_s = 0.0;
        let lens = CameraModel::from_calibration(&cam);
        // Body x along +x toward the wall x = 10, moving along y.
        let gt: Vec<PoseSample> = (0..=100)
            .map(|k| PoseSample {
                t_s: k as f64 * 0.01,
                position_m: Vector3::new(6.0, 3.0 + k as f64 * 0.01, 2.0),
                orientation: UnitQuaternion::identity(),
            })
            .collect();
        let points = [
            Vector3::new(10.0, 3.5, 2.2),
            Vector3::new(10.0, 2.5, 1.5),
            Vector3::new(10.0, 4.0, 2.6),
        ];
        let frames: Vec<CameraFrame> = [0.0, 0.5, 1.0]
            .iter()
            .enumerate()
            .map(|(k, &t)| {
                let pose = Isometry3::from_parts(
                    Translation3::from(interpolate_pose(&gt, t).unwrap().position_m),
                    UnitQuaternion::identity(),
                ) * cam.imu_from_cam();
                let features = points
                    .iter()
                    .enumerate()
                    .map(|(id, p)| {
                        let mut q = lens
                            .project(&pose.inverse().transform_point(&(*p).into()).coords)
                            .unwrap();
                        if id == 2 && k == 1 {
                            q.x += 2.0;
                        }
                        FeatureObservation {
                            id: id as u64,
                            x: 0.0,
                            y: 0.0,
                            u_px: q.x,
                            v_px: q.y,
                            vx_per_s: 0.0,
                            vy_per_s: 0.0,
                        }
                    })
                    .collect();
                CameraFrame { t_s: t, features }
            })
            .collect();
        let s = track_stats(&frames, &cam, &gt, &scene).unwrap();
        assert_eq!((s.frames, s.tracks), (3, 3));
        assert_eq!(s.residual_observations, 6);
        assert!(s.residual_median_px < 1e-6, "{s:?}");
        // Nearest-rank 90th percentile of six values: the fifth (index round(4.5) = 5 → the
        // largest), the displaced observation's 2 px.
        assert!((s.residual_p90_px - 2.0).abs() < 1e-6, "{s:?}");
        assert_eq!(s.track_length_median, 3.0);
        assert_eq!(s.starved_fraction, 1.0);
    }
}
