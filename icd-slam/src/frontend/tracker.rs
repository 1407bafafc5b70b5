//! The feature tracker: one camera's (or a stereo pair's) images in, VINS observations out.
//!
//! The steps and their order are VINS-Fusion's `FeatureTracker::trackImage`
//! (`feature_tracker.cpp`): equalise (VINS's `equalize`: CLAHE 3.0, 8×8), track the previous
//! frame's points with pyramidal LK (from a rotation-aided prediction when one is given, at one
//! pyramid level, falling back to three levels when fewer than 10 points survive), drop points
//! that fail the forward–backward check (≤ 0.5 px) or leave the 1-px border, optionally reject
//! outliers with a fundamental-matrix RANSAC (`rejectWithF`, off in VINS-Fusion), keep long
//! tracks first under a `min_dist` mask (`setMask`), top up with Shi–Tomasi corners, lift every
//! point to the normalised plane and difference it with the previous frame (`ptsVelocity`).
//! With a right image, the current points are tracked left → right with the reverse check.
//!
//! It owns the track state between frames; it must not read files or know about the estimator.

use super::camera::CameraModel;
use super::clahe::Clahe;
use super::corners::{CornerParams, good_features_to_track};
use super::epipolar::{VINS_F_CONFIDENCE, VINS_FOCAL_LENGTH_PX, fundamental_ransac};
use super::lk::{LkParams, track};
use super::pyramid::{self, Pyramid};
use icd_data::image::GrayImage;
use icd_data::{CameraFrame, FeatureObservation};
use nalgebra::{Rotation3, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// The tracker's settings; the defaults are VINS-Fusion's (`euroc_config.yaml`,
/// `feature_tracker.cpp`), with the equalisation of VINS's `equalize: 1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerConfig {
    /// `max_cnt`: features kept per frame.
    pub max_features: usize,
    /// `min_dist` at a 752-px-wide image \[px\]; scaled by width / 752 for other resolutions
    /// ([`TrackerConfig::min_distance_px`]), so a 346-px Davis frame gets the same coverage.
    pub min_distance_px_at_752: f64,
    /// Shi–Tomasi quality level (VINS passes 0.01 to `goodFeaturesToTrack`).
    pub quality_level: f64,
    /// CLAHE before tracking and detection (`equalize`).
    pub equalize: bool,
    /// CLAHE clip limit and tile grid.
    pub clahe: Clahe,
    /// Forward–backward check (`flow_back`) and its tolerance \[px\].
    pub flow_back: bool,
    pub flow_back_max_px: f32,
    /// Pyramidal LK parameters of the temporal and stereo tracking (`max_level` = 3).
    pub lk: LkParams,
    /// `rejectWithF`: RANSAC on the fundamental matrix (VINS-Fusion leaves it commented out).
    /// Both frames' points are lifted and re-projected on VINS's virtual 460-px pinhole, so one
    /// pixel threshold fits every camera. A degenerate frame pair (pure rotation, no motion)
    /// determines no F: then every track is kept.
    pub reject_with_f: bool,
    /// Its threshold on the virtual 460-px pinhole (`F_THRESHOLD`) \[px\].
    pub f_threshold_px: f64,
    /// Predict each point's next position from the gyroscope's rotation between the frames
    /// (bearing rotated, then projected). Used when the caller passes a rotation.
    pub rotation_prediction: bool,
    /// Track the current points into the right image (stereo) when one is given.
    pub stereo: bool,
}

/// VINS's `inBorder`: `BORDER_SIZE`.
const BORDER_PX: i64 = 1;
/// VINS falls back to the full pyramid when fewer predicted points than this survive.
const MIN_PREDICTED_SURVIVORS: usize = 10;

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            max_features: 150,
            min_distance_px_at_752: 30.0,
            quality_level: 0.01,
            equalize: true,
            clahe: Clahe::default(),
            flow_back: true,
            flow_back_max_px: 0.5,
            lk: LkParams::default(),
            reject_with_f: false,
            f_threshold_px: 1.0,
            rotation_prediction: true,
            stereo: false,
        }
    }
}

impl TrackerConfig {
    /// `min_dist` for an image `width_px` wide (30 px at 752 px, EuRoC's width).
    pub fn min_distance_px(&self, width_px: usize) -> f64 {
        self.min_distance_px_at_752 * width_px as f64 / 752.0
    }
}

/// One tracked frame: the left camera's observations (the estimator's input) and, with
/// stereo, the right camera's (same ids, a subset).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrackedFrame {
    pub left: CameraFrame,
    pub right: Option<CameraFrame>,
    /// Points carried over from the previous frame (the rest are new corners).
    pub tracked: usize,
}

/// The tracker's state between frames (VINS `FeatureTracker`'s `prev_*` members).
pub struct FeatureTracker {
    config: TrackerConfig,
    left: CameraModel,
    right: Option<CameraModel>,
    prev: Option<PreviousFrame>,
    next_id: u64,
}

struct PreviousFrame {
    t_s: f64,
    pyramid: Pyramid,
    points: Vec<[f32; 2]>,
    ids: Vec<u64>,
    track_count: Vec<u32>,
    normalized: HashMap<u64, Vector2<f64>>,
    right_normalized: HashMap<u64, Vector2<f64>>,
}

impl FeatureTracker {
    /// A tracker for `left` (and `right` for stereo; ignored unless `config.stereo`).
    pub fn new(config: TrackerConfig, left: CameraModel, right: Option<CameraModel>) -> Self {
        let right = if config.stereo { right } else { None };
        Self {
            config,
            left,
            right,
            prev: None,
            next_id: 0,
        }
    }

    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// Tracks one frame at `t_s`. `rotation_cur_prev` is the rotation taking bearings of the
    /// previous frame's camera into the current one (`p_cur = R · p_prev` for points at
    /// infinity), when the caller has one from the gyroscope.
    pub fn track(
        &mut self,
        t_s: f64,
        image: &GrayImage,
        right: Option<&GrayImage>,
        rotation_cur_prev: Option<&Rotation3<f64>>,
    ) -> TrackedFrame {
        let cfg = &self.config;
        let equalized = cfg.equalize.then(|| cfg.clahe.apply(image));
        let cur_image = equalized.as_ref().unwrap_or(image);
        let pyramid = pyramid::build(cur_image, cfg.lk.max_level);

        let (mut points, mut ids, mut track_count) = match &self.prev {
            Some(prev) if !prev.points.is_empty() => {
                let prediction = rotation_cur_prev
                    .filter(|_| cfg.rotation_prediction)
                    .map(|r| self.predict(&prev.points, r));
                self.track_previous(prev, &pyramid, prediction.as_deref())
            }
            _ => (Vec::new(), Vec::new(), Vec::new()),
        };
        let tracked = points.len();
        for n in &mut track_count {
            *n += 1;
        }
        if self.config.reject_with_f
            && let Some(prev) = &self.prev
        {
            self.reject_with_f(prev, &mut points, &mut ids, &mut track_count);
        }
        let mask = self.set_mask(cur_image, &mut points, &mut ids, &mut track_count);
        let wanted = self.config.max_features.saturating_sub(points.len());
        if wanted > 0 {
            let params = CornerParams {
                max_corners: wanted,
                quality_level: self.config.quality_level,
                min_distance_px: self.config.min_distance_px(image.width),
                ..CornerParams::default()
            };
            for p in good_features_to_track(cur_image, &params, Some(&mask)) {
                points.push(p);
                ids.push(self.next_id);
                self.next_id += 1;
                track_count.push(1);
            }
        }

        let dt = self.prev.as_ref().map(|p| t_s - p.t_s);
        let prev_normalized = self.prev.as_ref().map(|p| &p.normalized);
        let (left, normalized) = observations(&self.left, t_s, &points, &ids, prev_normalized, dt);
        let mut right_normalized = HashMap::new();
        let right_frame = match (&self.right, right) {
            (Some(cam), Some(img)) => {
                let (r_points, r_ids) = self.track_stereo(&pyramid, img, &points, &ids);
                let prev_right = self.prev.as_ref().map(|p| &p.right_normalized);
                let (frame, map) = observations(cam, t_s, &r_points, &r_ids, prev_right, dt);
                right_normalized = map;
                Some(frame)
            }
            _ => None,
        };
        // `observations` drops a point that cannot be lifted (outside the lens's valid
        // field); the kept state follows the published frame.
        let keep: Vec<bool> = ids.iter().map(|id| normalized.contains_key(id)).collect();
        retain(&mut points, &keep);
        retain(&mut track_count, &keep);
        retain(&mut ids, &keep);
        self.prev = Some(PreviousFrame {
            t_s,
            pyramid,
            points,
            ids,
            track_count,
            normalized,
            right_normalized,
        });
        TrackedFrame {
            left,
            right: right_frame,
            tracked,
        }
    }

    /// Ids and track lengths (frames seen) of the current points, for drawing.
    pub fn track_lengths(&self) -> HashMap<u64, u32> {
        self.prev
            .as_ref()
            .map(|p| {
                p.ids
                    .iter()
                    .copied()
                    .zip(p.track_count.iter().copied())
                    .collect()
            })
            .unwrap_or_default()
    }

    /// Each previous point's bearing rotated into the current camera and projected. A point
    /// that cannot be lifted or projected keeps its previous position as its guess.
    fn predict(&self, points: &[[f32; 2]], r_cur_prev: &Rotation3<f64>) -> Vec<[f32; 2]> {
        points
            .iter()
            .map(|p| {
                let uv = Vector2::new(p[0] as f64, p[1] as f64);
                self.left
                    .undistort(&uv)
                    .and_then(|xy| {
                        self.left
                            .project(&(r_cur_prev * Vector3::new(xy.x, xy.y, 1.0)))
                    })
                    .map_or(*p, |q| [q.x as f32, q.y as f32])
            })
            .collect()
    }

    /// Temporal tracking with VINS's forward–backward check and border test.
    fn track_previous(
        &self,
        prev: &PreviousFrame,
        pyramid: &Pyramid,
        prediction: Option<&[[f32; 2]]>,
    ) -> (Vec<[f32; 2]>, Vec<u64>, Vec<u32>) {
        let cfg = &self.config;
        let one_level = LkParams {
            max_level: 1,
            ..cfg.lk
        };
        let mut forward = match prediction {
            Some(guess) => {
                let f = track(
                    &prev.pyramid,
                    pyramid,
                    &prev.points,
                    Some(guess),
                    &one_level,
                );
                if f.iter().flatten().count() < MIN_PREDICTED_SURVIVORS {
                    track(&prev.pyramid, pyramid, &prev.points, None, &cfg.lk)
                } else {
                    f
                }
            }
            None => track(&prev.pyramid, pyramid, &prev.points, None, &cfg.lk),
        };
        if cfg.flow_back {
            let cur: Vec<[f32; 2]> = forward
                .iter()
                .zip(&prev.points)
                .map(|(f, p)| f.unwrap_or(*p))
                .collect();
            let back = track(pyramid, &prev.pyramid, &cur, Some(&prev.points), &one_level);
            for ((f, b), p) in forward.iter_mut().zip(&back).zip(&prev.points) {
                let consistent = b.is_some_and(|b| distance(&b, p) <= cfg.flow_back_max_px);
                if !consistent {
                    *f = None;
                }
            }
        }
        let (w, h) = (pyramid.width(), pyramid.height());
        let mut out = (Vec::new(), Vec::new(), Vec::new());
        for (i, f) in forward.iter().enumerate() {
            if let Some(q) = f
                && in_border(q, w, h)
            {
                out.0.push(*q);
                out.1.push(prev.ids[i]);
                out.2.push(prev.track_count[i]);
            }
        }
        out
    }

    /// VINS's `rejectWithF`: both frames' points lifted and re-projected on a virtual 460-px
    /// pinhole centred in the image, then RANSAC on the fundamental matrix.
    fn reject_with_f(
        &self,
        prev: &PreviousFrame,
        points: &mut Vec<[f32; 2]>,
        ids: &mut Vec<u64>,
        track_count: &mut Vec<u32>,
    ) {
        if points.len() < 8 {
            return;
        }
        let index: HashMap<u64, usize> = prev
            .ids
            .iter()
            .enumerate()
            .map(|(i, id)| (*id, i))
            .collect();
        let virtual_px = |p: &[f32; 2]| {
            self.left.to_virtual_pinhole(
                &Vector2::new(p[0] as f64, p[1] as f64),
                VINS_FOCAL_LENGTH_PX,
            )
        };
        let mut x0 = Vec::with_capacity(points.len());
        let mut x1 = Vec::with_capacity(points.len());
        for (p, id) in points.iter().zip(ids.iter()) {
            let before = index.get(id).and_then(|&i| virtual_px(&prev.points[i]));
            match (before, virtual_px(p)) {
                (Some(a), Some(b)) => {
                    x0.push(a);
                    x1.push(b);
                }
                // Unliftable points cannot be checked; they are dropped with the outliers.
                _ => {
                    x0.push(Vector2::new(f64::NAN, f64::NAN));
                    x1.push(Vector2::new(f64::NAN, f64::NAN));
                }
            }
        }
        let finite: Vec<usize> = (0..x0.len()).filter(|&i| x0[i].x.is_finite()).collect();
        let a: Vec<Vector2<f64>> = finite.iter().map(|&i| x0[i]).collect();
        let b: Vec<Vector2<f64>> = finite.iter().map(|&i| x1[i]).collect();
        let Some((_, inliers)) =
            fundamental_ransac(&a, &b, self.config.f_threshold_px, VINS_F_CONFIDENCE, 0)
        else {
            return;
        };
        let mut keep = vec![false; points.len()];
        for (k, &i) in finite.iter().enumerate() {
            keep[i] = inliers[k];
        }
        retain(points, &keep);
        retain(ids, &keep);
        retain(track_count, &keep);
    }

    /// VINS's `setMask`: points sorted by track length (longest first, stable), each kept only
    /// where no longer track's `min_dist` disc already lies; returns the mask for detection.
    fn set_mask(
        &self,
        image: &GrayImage,
        points: &mut Vec<[f32; 2]>,
        ids: &mut Vec<u64>,
        track_count: &mut Vec<u32>,
    ) -> GrayImage {
        let mut mask = GrayImage::new(image.width, image.height);
        mask.data.fill(255);
        let mut order: Vec<usize> = (0..points.len()).collect();
        order.sort_by(|&a, &b| track_count[b].cmp(&track_count[a]));
        let radius = self.config.min_distance_px(image.width).round() as i64;
        let (mut p2, mut i2, mut c2) = (Vec::new(), Vec::new(), Vec::new());
        for i in order {
            let (x, y) = (cv_round(points[i][0]), cv_round(points[i][1]));
            let inside =
                x >= 0 && y >= 0 && (x as usize) < image.width && (y as usize) < image.height;
            if inside && mask.get(x as usize, y as usize) == 255 {
                p2.push(points[i]);
                i2.push(ids[i]);
                c2.push(track_count[i]);
                fill_disc(&mut mask, x, y, radius);
            }
        }
        *points = p2;
        *ids = i2;
        *track_count = c2;
        mask
    }

    /// Left → right LK at full depth, with the right → left reverse check (VINS's stereo
    /// branch); returns the right points that pass and their ids.
    fn track_stereo(
        &self,
        left: &Pyramid,
        right_image: &GrayImage,
        points: &[[f32; 2]],
        ids: &[u64],
    ) -> (Vec<[f32; 2]>, Vec<u64>) {
        let cfg = &self.config;
        let right_eq = cfg.equalize.then(|| cfg.clahe.apply(right_image));
        let right = pyramid::build(right_eq.as_ref().unwrap_or(right_image), cfg.lk.max_level);
        let forward = track(left, &right, points, None, &cfg.lk);
        let guess: Vec<[f32; 2]> = forward
            .iter()
            .zip(points)
            .map(|(f, p)| f.unwrap_or(*p))
            .collect();
        let back = if cfg.flow_back {
            track(&right, left, &guess, None, &cfg.lk)
        } else {
            points.iter().map(|p| Some(*p)).collect()
        };
        let mut out = (Vec::new(), Vec::new());
        for i in 0..points.len() {
            let Some(q) = forward[i] else { continue };
            let ok = back[i].is_some_and(|b| distance(&b, &points[i]) <= cfg.flow_back_max_px)
                && in_border(&q, right.width(), right.height());
            if ok {
                out.0.push(q);
                out.1.push(ids[i]);
            }
        }
        out
    }
}

/// The frame's observations (`undistortedPts` + `ptsVelocity`) and the id → normalised
/// point map the next frame differences against. Velocity is 0 for a new track or the first
/// frame, as in VINS.
fn observations(
    camera: &CameraModel,
    t_s: f64,
    points: &[[f32; 2]],
    ids: &[u64],
    prev: Option<&HashMap<u64, Vector2<f64>>>,
    dt_s: Option<f64>,
) -> (CameraFrame, HashMap<u64, Vector2<f64>>) {
    let mut features = Vec::with_capacity(points.len());
    let mut map = HashMap::with_capacity(points.len());
    for (p, &id) in points.iter().zip(ids) {
        let uv = Vector2::new(p[0] as f64, p[1] as f64);
        let Some(xy) = camera.undistort(&uv) else {
            continue;
        };
        let velocity = match (prev.and_then(|m| m.get(&id)), dt_s) {
            (Some(before), Some(dt)) if dt > 0.0 => (xy - before) / dt,
            _ => Vector2::zeros(),
        };
        features.push(FeatureObservation {
            id,
            x: xy.x,
            y: xy.y,
            u_px: uv.x,
            v_px: uv.y,
            vx_per_s: velocity.x,
            vy_per_s: velocity.y,
        });
        map.insert(id, xy);
    }
    (CameraFrame { t_s, features }, map)
}

fn distance(a: &[f32; 2], b: &[f32; 2]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// OpenCV's `cvRound`: to the nearest integer, ties to even (what `cv::Point2f` → `cv::Point`
/// and VINS's `inBorder` do).
fn cv_round(v: f32) -> i64 {
    v.round_ties_even() as i64
}

/// VINS's `inBorder`: the rounded point at least `BORDER_SIZE` inside the image.
fn in_border(p: &[f32; 2], width: usize, height: usize) -> bool {
    let (x, y) = (cv_round(p[0]), cv_round(p[1]));
    BORDER_PX <= x
        && x < width as i64 - BORDER_PX
        && BORDER_PX <= y
        && y < height as i64 - BORDER_PX
}

/// `cv::circle(mask, p, r, 0, -1)`: every pixel within `r` of the centre set to 0.
fn fill_disc(mask: &mut GrayImage, cx: i64, cy: i64, r: i64) {
    let (w, h) = (mask.width as i64, mask.height as i64);
    for dy in -r..=r {
        let y = cy + dy;
        if y < 0 || y >= h {
            continue;
        }
        let half = ((r * r - dy * dy) as f64).sqrt() as i64;
        let (x0, x1) = ((cx - half).max(0), (cx + half).min(w - 1));
        if x0 > x1 {
            continue;
        }
        let row = y as usize * mask.width;
        mask.data[row + x0 as usize..=row + x1 as usize].fill(0);
    }
}

fn retain<T>(v: &mut Vec<T>, keep: &[bool]) {
    let mut k = keep.iter();
    v.retain(|_| *k.next().unwrap_or(&false));
}

#[cfg(test)]
mod tests {
    use super::*;
    use icd_data::DistortionModel;

    fn pinhole(width: u32, height: u32) -> CameraModel {
        CameraModel::from_calibration(&icd_data::CameraCalibration {
            width_px: width,
            height_px: height,
            fx: 200.0,
            fy: 200.0,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
            distortion_model: DistortionModel::None,
            distortion: [0.0; 4],
            t_imu_cam_translation_m: [0.0; 3],
            t_imu_cam_quaternion_xyzw: [0.0, 0.0, 0.0, 1.0],
            timeshift_cam_imu_s: 0.0,
            rate_hz: 30.0,
        })
    }

    #[test]
    fn a_filled_disc_covers_the_lattice_points_within_its_radius() {
        let mut mask = GrayImage::new(11, 11);
        mask.data.fill(255);
        fill_disc(&mut mask, 5, 5, 3);
        // The lattice points with dx² + dy² ≤ 9, counted directly.
        let expected = (-3i64..=3)
            .flat_map(|dy| (-3i64..=3).map(move |dx| (dx, dy)))
            .filter(|(dx, dy)| dx * dx + dy * dy <= 9)
            .count();
        assert_eq!(mask.data.iter().filter(|&&v| v == 0).count(), expected);
        // Clipped at the image's edge without a panic.
        fill_disc(&mut mask, 0, 10, 4);
        assert_eq!(mask.get(0, 10), 0);
    }

    #[test]
    fn in_border_is_vins_one_pixel_rule_on_rounded_positions() {
        assert!(in_border(&[1.0, 1.0], 10, 8));
        assert!(!in_border(&[0.49, 3.0], 10, 8));
        assert!(in_border(&[0.51, 3.0], 10, 8));
        assert!(in_border(&[8.49, 6.0], 10, 8));
        assert!(!in_border(&[8.51, 3.0], 10, 8));
        assert!(!in_border(&[3.0, 6.6], 10, 8));
        // cvRound ties to even: 0.5 → 0 (out), 1.5 → 2 (in).
        assert!(!in_border(&[0.5, 3.0], 10, 8));
        assert!(in_border(&[1.5, 3.0], 10, 8));
    }

    #[test]
    fn the_mask_keeps_the_longest_track_of_two_close_points() {
        let tracker = FeatureTracker::new(TrackerConfig::default(), pinhole(752, 480), None);
        let image = GrayImage::new(752, 480);
        // Two points 10 px apart (min_dist 30 px): the 7-frame track wins over the 2-frame one,
        // whatever their order; a far point stays.
        let mut points = vec![[100.0, 100.0], [110.0, 100.0], [400.0, 300.0]];
        let mut ids = vec![1, 2, 3];
        let mut counts = vec![2, 7, 1];
        let mask = tracker.set_mask(&image, &mut points, &mut ids, &mut counts);
        assert_eq!(ids, vec![2, 3]);
        assert_eq!(counts, vec![7, 1]);
        assert_eq!(points, vec![[110.0, 100.0], [400.0, 300.0]]);
        // The detection mask is closed around the kept points only.
        assert_eq!(mask.get(110, 100), 0);
        assert_eq!(mask.get(110 + 29, 100), 0);
        assert_eq!(mask.get(110 + 31, 100), 255);
        assert_eq!(mask.get(600, 50), 255);
    }

    #[test]
    fn min_distance_scales_with_the_image_width() {
        let c = TrackerConfig::default();
        assert_eq!(c.min_distance_px(752), 30.0);
        assert!((c.min_distance_px(346) - 30.0 * 346.0 / 752.0).abs() < 1e-12);
    }
}
