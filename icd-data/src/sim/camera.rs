//! The camera model: Davis 346×260 equidistant projection, a landmark map of the scene, and a
//! KLT-like tracker emulation that outputs VINS-Fusion front-end feature tracks.
//!
//! Per frame: project every landmark (a frustum test over a few thousand points), continue
//! existing tracks whose landmark stays in the image, end tracks by chance (KLT failures) with
//! a probability that grows with the feature's motion blur, start new tracks on visible
//! untracked landmarks in free cells of a `min_dist` grid (VINS' mask) up to `max_features`,
//! add pixel noise and a small rate of outliers, and compute the normalised-plane velocity from
//! the previous observation of the same id. Frames inside a blackout interval have no
//! features and every track ends.

use super::racing::{CameraRig, Environment};
use super::trajectory::Trajectory;
use crate::types::{CameraCalibration, CameraFrame, DistortionModel, FeatureObservation};
use nalgebra::{Isometry3, Rotation3, UnitQuaternion, Vector2, Vector3};
use rand::RngExt;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::TAU;

/// Camera simulation parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraSimConfig {
    /// Frame rate \[Hz\].
    pub rate_hz: f64,
    /// Exposure time indoors / outdoors \[s\] (motion blur = image speed × exposure).
    pub exposure_indoor_s: f64,
    pub exposure_outdoor_s: f64,
    /// Pixel noise std of a tracked feature \[px\] (each of u, v).
    pub pixel_noise_px: f64,
    /// Most features per frame (VINS `max_cnt`).
    pub max_features: usize,
    /// Minimum distance between features \[px\] (VINS `min_dist`, scaled to the sensor width).
    pub min_dist_px: f64,
    /// Per-frame probability that a track is lost without blur (KLT / forward-backward check
    /// failures, occlusion, specularities).
    pub track_loss_per_frame: f64,
    /// Blur length \[px\] at which a corner has lost 1 − 1/e of its chance to be detected or
    /// tracked: `p_keep = exp(−(blur / blur_scale)²)`.
    pub blur_scale_px: f64,
    /// Longest track \[frames\]; 0 = unlimited.
    pub max_track_frames: usize,
    /// Fraction of observations that are outliers (mistracks).
    pub outlier_rate: f64,
    /// Outlier displacement range \[px\].
    pub outlier_min_px: f64,
    pub outlier_max_px: f64,
    /// Kalibr `timeshift_cam_imu` applied to the written frame times \[s\]
    /// (t_imu = t_cam + shift). 0 = synchronised.
    pub time_offset_s: f64,
    /// Intervals without features, seconds from the sequence start, `[start, end)`.
    pub blackouts_s: Vec<(f64, f64)>,
    /// Border \[px\]: projections closer to the image edge are not tracked (VINS uses 1 px).
    pub border_px: f64,
    /// Depth range of trackable landmarks \[m\].
    pub min_depth_m: f64,
    pub max_depth_m: f64,
    pub map: LandmarkMapConfig,
}

impl Default for CameraSimConfig {
    fn default() -> Self {
        CameraSimConfig {
            rate_hz: 30.0,
            exposure_indoor_s: 0.008,
            exposure_outdoor_s: 0.002,
            pixel_noise_px: 0.5,
            max_features: 150,
            min_dist_px: 15.0,
            track_loss_per_frame: 0.01,
            blur_scale_px: 10.0,
            max_track_frames: 120,
            outlier_rate: 0.01,
            outlier_min_px: 3.0,
            outlier_max_px: 20.0,
            time_offset_s: 0.0,
            blackouts_s: Vec::new(),
            border_px: 1.0,
            min_depth_m: 0.2,
            max_depth_m: 100.0,
            map: LandmarkMapConfig::default(),
        }
    }
}

impl CameraSimConfig {
    /// `--ideal`: exact projections, no loss except leaving the view, no outliers.
    pub fn ideal() -> Self {
        CameraSimConfig {
            pixel_noise_px: 0.0,
            track_loss_per_frame: 0.0,
            blur_scale_px: f64::INFINITY,
            max_track_frames: 0,
            outlier_rate: 0.0,
            ..CameraSimConfig::default()
        }
    }

    /// Where each default comes from (written to sim.json).
    pub fn parameter_sources() -> BTreeMap<&'static str, &'static str> {
        BTreeMap::from([
            (
                "camera.rate_hz",
                "30 Hz: the rate suggested for UZH-FPV-like simulation (vio-digest §4.4); the real Davis frames of indoor_forward_9 run at ~38 Hz",
            ),
            (
                "camera.intrinsics",
                "Davis 346×260 equidistant, fx fy cx cy and distortion from the UZH-FPV Kalibr calibration (data README); indoor_45 intrinsics for the 45° rig",
            ),
            (
                "camera.extrinsics",
                "rotation: optical axis along body x (forward rig) or pitched 45° down (45 rig), measured from the real Davis-vs-Snapdragon ground truth; lever arm: Kalibr Davis T_cam_imu translation (0.00018, −0.00432, −0.02755) m",
            ),
            (
                "camera.exposure_indoor_s",
                "8 ms: auto-exposure of a Davis APS frame in an artificially lit hangar (assumption, order of magnitude)",
            ),
            (
                "camera.exposure_outdoor_s",
                "2 ms: daylight auto-exposure (assumption, order of magnitude)",
            ),
            (
                "camera.pixel_noise_px",
                "0.5 px: sub-pixel KLT accuracy on a low-resolution, noisy APS frame (0.5–1 px range of VIO simulators)",
            ),
            ("camera.max_features", "150: VINS-Fusion max_cnt"),
            (
                "camera.min_dist_px",
                "15 px: VINS min_dist 30 px at 752 px width, scaled to the 346 px Davis width",
            ),
            (
                "camera.track_loss_per_frame",
                "1 %: KLT forward-backward check failures without blur (mean track life ~3 s at 30 Hz when the landmark stays in view)",
            ),
            (
                "camera.blur_scale_px",
                "10 px: half the 21×21 KLT window; blur length per feature = image speed (rotation and translation) × exposure",
            ),
            (
                "camera.max_track_frames",
                "120 frames (4 s): appearance change ends long KLT tracks",
            ),
            (
                "camera.outlier_rate",
                "1 %: mistracks to neighbouring texture, displaced 3–20 px (within the 21-px window and its pyramid)",
            ),
            (
                "camera.time_offset_s",
                "0 by default (synchronised); Kalibr's Davis timeshift_cam_imu is 0.0055 s and can be set here",
            ),
            (
                "camera.map",
                "indoor: points on floor, walls and ceiling of a hangar around the flight volume; outdoor: ground plane, sparse poles and a tree line; densities chosen so 150+ points are visible at typical depths",
            ),
        ])
    }
}

/// Landmark map parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LandmarkMapConfig {
    /// Hangar walls stand this far outside the flight volume's bounding box \[m\].
    pub indoor_wall_margin_m: f64,
    /// Floor below the lowest point of the flight \[m\].
    pub floor_below_lowest_m: f64,
    /// Ceiling height above the floor \[m\] (at least 2 m above the highest point).
    pub indoor_ceiling_height_m: f64,
    /// Landmarks per m² of floor, wall and ceiling.
    pub indoor_density_per_m2: f64,
    /// Outdoor ground extends this far beyond the flight area \[m\], where the tree line stands.
    pub outdoor_margin_m: f64,
    pub outdoor_ground_density_per_m2: f64,
    pub outdoor_treeline_height_m: f64,
    pub outdoor_treeline_density_per_m2: f64,
    /// Poles / trees / gates near the flight area.
    pub outdoor_structures: usize,
    pub outdoor_structure_density_per_m2: f64,
}

impl Default for LandmarkMapConfig {
    fn default() -> Self {
        LandmarkMapConfig {
            indoor_wall_margin_m: 4.0,
            floor_below_lowest_m: 0.5,
            indoor_ceiling_height_m: 8.0,
            indoor_density_per_m2: 1.0,
            outdoor_margin_m: 40.0,
            outdoor_ground_density_per_m2: 0.15,
            outdoor_treeline_height_m: 15.0,
            outdoor_treeline_density_per_m2: 0.15,
            outdoor_structures: 10,
            outdoor_structure_density_per_m2: 2.0,
        }
    }
}

/// Davis 346×260 calibration for a rig: intrinsics and distortion from the UZH-FPV Kalibr
/// files, `T_imu_cam` from the rig's mounting rotation and the Kalibr lever arm.
pub fn davis_calibration(rig: CameraRig, config: &CameraSimConfig) -> CameraCalibration {
    let (fx, fy, cx, cy) = match rig {
        CameraRig::Forward => (172.990, 172.983, 163.336, 134.995),
        CameraRig::Down45 => (173.080, 173.073, 163.310, 134.999),
    };
    let r = mount_rotation(rig);
    // Kalibr T_cam_imu translation: the IMU origin in camera coordinates. The camera origin in
    // camera-aligned IMU axes is its negative; rotate into the body frame.
    let t_cam_imu = Vector3::new(0.00018, -0.00432, -0.02755);
    let t_imu_cam = r * (-t_cam_imu);
    let q = UnitQuaternion::from_rotation_matrix(&r);
    CameraCalibration {
        width_px: 346,
        height_px: 260,
        fx,
        fy,
        cx,
        cy,
        distortion_model: DistortionModel::Equidistant,
        distortion: [-0.02758, -0.00659, 0.00086, -0.00031],
        t_imu_cam_translation_m: t_imu_cam.into(),
        t_imu_cam_quaternion_xyzw: [q.i, q.j, q.k, q.w],
        timeshift_cam_imu_s: config.time_offset_s,
        rate_hz: config.rate_hz,
    }
}

/// `R_body_cam`: columns are the camera axes (x right, y down, z optical) in the body frame
/// (x forward, y left, z up).
pub fn mount_rotation(rig: CameraRig) -> Rotation3<f64> {
    let (c, s) = match rig {
        CameraRig::Forward => (1.0, 0.0),
        CameraRig::Down45 => (
            std::f64::consts::FRAC_1_SQRT_2,
            std::f64::consts::FRAC_1_SQRT_2,
        ),
    };
    let x = Vector3::new(0.0, -1.0, 0.0);
    let y = Vector3::new(-s, 0.0, -c);
    let z = Vector3::new(c, 0.0, -s);
    Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]))
}

/// Equidistant (Kannala–Brandt, Kalibr `equidistant`) pinhole camera.
#[derive(Debug, Clone, Copy)]
pub struct EquidistantCamera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub k: [f64; 4],
    pub width: f64,
    pub height: f64,
}

impl EquidistantCamera {
    pub fn from_calibration(c: &CameraCalibration) -> Self {
        EquidistantCamera {
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            k: c.distortion,
            width: c.width_px as f64,
            height: c.height_px as f64,
        }
    }

    fn theta_d(&self, th: f64) -> f64 {
        let t2 = th * th;
        th * (1.0 + t2 * (self.k[0] + t2 * (self.k[1] + t2 * (self.k[2] + t2 * self.k[3]))))
    }

    /// Normalised undistorted (x, y) (z = 1) → distorted pixel.
    pub fn distort(&self, x: f64, y: f64) -> Vector2<f64> {
        let r = (x * x + y * y).sqrt();
        let s = if r > 1e-12 {
            self.theta_d(r.atan()) / r
        } else {
            1.0
        };
        Vector2::new(self.fx * x * s + self.cx, self.fy * y * s + self.cy)
    }

    /// Distorted pixel → normalised undistorted (x, y), Newton on θ_d(θ) = r_d.
    pub fn undistort(&self, u: f64, v: f64) -> Vector2<f64> {
        let (xd, yd) = ((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        let rd = (xd * xd + yd * yd).sqrt();
        if rd < 1e-12 {
            return Vector2::new(xd, yd);
        }
        let mut th = rd;
        for _ in 0..20 {
            let t2 = th * th;
            let k = &self.k;
            let f = self.theta_d(th) - rd;
            let df =
                1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])));
            let step = f / df;
            th -= step;
            if step.abs() < 1e-14 {
                break;
            }
        }
        let s = th.tan() / rd;
        Vector2::new(xd * s, yd * s)
    }
}

/// World points that can be tracked.
#[derive(Debug, Clone)]
pub struct LandmarkMap {
    pub points: Vec<Vector3<f64>>,
}

fn uniform_rect(
    rng: &mut ChaCha8Rng,
    n: usize,
    origin: Vector3<f64>,
    e1: Vector3<f64>,
    e2: Vector3<f64>,
    out: &mut Vec<Vector3<f64>>,
) {
    for _ in 0..n {
        let (a, b): (f64, f64) = (rng.random(), rng.random());
        out.push(origin + e1 * a + e2 * b);
    }
}

impl LandmarkMap {
    /// Builds the scene around the flight volume `[lo, hi]` (bounding box of the trajectory).
    pub fn build(
        env: Environment,
        lo: Vector3<f64>,
        hi: Vector3<f64>,
        cfg: &LandmarkMapConfig,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let mut pts = Vec::new();
        let count = |area: f64, density: f64| (area * density).round() as usize;
        match env {
            Environment::Indoor => {
                let m = cfg.indoor_wall_margin_m;
                let floor = lo.z - cfg.floor_below_lowest_m;
                let ceil = floor + cfg.indoor_ceiling_height_m.max(hi.z - floor + 2.0);
                let o = Vector3::new(lo.x - m, lo.y - m, floor);
                let (dx, dy, dz) = (hi.x - lo.x + 2.0 * m, hi.y - lo.y + 2.0 * m, ceil - floor);
                let (ex, ey, ez) = (Vector3::x() * dx, Vector3::y() * dy, Vector3::z() * dz);
                let d = cfg.indoor_density_per_m2;
                uniform_rect(rng, count(dx * dy, d), o, ex, ey, &mut pts); // floor
                uniform_rect(rng, count(dx * dy, d), o + ez, ex, ey, &mut pts); // ceiling
                uniform_rect(rng, count(dx * dz, d), o, ex, ez, &mut pts); // walls
                uniform_rect(rng, count(dx * dz, d), o + ey, ex, ez, &mut pts);
                uniform_rect(rng, count(dy * dz, d), o, ey, ez, &mut pts);
                uniform_rect(rng, count(dy * dz, d), o + ex, ey, ez, &mut pts);
            }
            Environment::Outdoor => {
                let m = cfg.outdoor_margin_m;
                let ground = lo.z - cfg.floor_below_lowest_m;
                let o = Vector3::new(lo.x - m, lo.y - m, ground);
                let (dx, dy, h) = (
                    hi.x - lo.x + 2.0 * m,
                    hi.y - lo.y + 2.0 * m,
                    cfg.outdoor_treeline_height_m,
                );
                let (ex, ey, ez) = (Vector3::x() * dx, Vector3::y() * dy, Vector3::z() * h);
                uniform_rect(
                    rng,
                    count(dx * dy, cfg.outdoor_ground_density_per_m2),
                    o,
                    ex,
                    ey,
                    &mut pts,
                );
                let dt = cfg.outdoor_treeline_density_per_m2;
                uniform_rect(rng, count(dx * h, dt), o, ex, ez, &mut pts);
                uniform_rect(rng, count(dx * h, dt), o + ey, ex, ez, &mut pts);
                uniform_rect(rng, count(dy * h, dt), o, ey, ez, &mut pts);
                uniform_rect(rng, count(dy * h, dt), o + ex, ey, ez, &mut pts);
                // Poles / trees in a ring 3–25 m outside the flight area (not in the flight path).
                for _ in 0..cfg.outdoor_structures {
                    let radius: f64 = rng.random_range(0.3..1.5);
                    let height: f64 = rng.random_range(3.0..10.0);
                    let off: f64 = rng.random_range(3.0..25.0);
                    let side: u32 = rng.random_range(0..4);
                    let a: f64 = rng.random();
                    let c = match side {
                        0 => Vector3::new(lo.x + a * (hi.x - lo.x), lo.y - off, ground),
                        1 => Vector3::new(lo.x + a * (hi.x - lo.x), hi.y + off, ground),
                        2 => Vector3::new(lo.x - off, lo.y + a * (hi.y - lo.y), ground),
                        _ => Vector3::new(hi.x + off, lo.y + a * (hi.y - lo.y), ground),
                    };
                    let n = count(TAU * radius * height, cfg.outdoor_structure_density_per_m2);
                    for _ in 0..n {
                        let (phi, z): (f64, f64) =
                            (rng.random_range(0.0..TAU), rng.random_range(0.0..height));
                        pts.push(c + Vector3::new(radius * phi.cos(), radius * phi.sin(), z));
                    }
                }
            }
        }
        LandmarkMap { points: pts }
    }
}

/// Bounding box of a trajectory's positions, sampled every 0.05 s.
pub fn trajectory_bounds(traj: &dyn Trajectory) -> (Vector3<f64>, Vector3<f64>) {
    let (t0, t1) = (traj.start_s(), traj.end_s());
    let n = ((t1 - t0) / 0.05).ceil() as usize;
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for k in 0..=n {
        let p = traj.state((t0 + k as f64 * 0.05).min(t1)).position_m;
        lo = lo.inf(&p);
        hi = hi.sup(&p);
    }
    (lo, hi)
}

struct Track {
    id: u64,
    landmark: usize,
    frames: usize,
    /// Last observed normalised coordinates and time.
    last: Vector2<f64>,
    last_t: f64,
}

struct Visible {
    landmark: usize,
    px: Vector2<f64>,
    blur_px: f64,
}

/// Statistics of a simulated camera stream (saved in sim.json).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct CameraStats {
    pub frames: usize,
    pub observations: usize,
    pub tracks: u64,
    pub landmarks: usize,
    pub mean_features_per_frame: f64,
    pub blackout_frames: usize,
    pub outliers: usize,
}

/// Free-cell grid of the image, one cell per `min_dist_px`: a new track starts only in a cell
/// no live track occupies.
struct CellGrid {
    cell: f64,
    width: usize,
    height: usize,
    taken: Vec<bool>,
}

impl CellGrid {
    fn new(cam: &EquidistantCamera, min_dist_px: f64) -> Self {
        let cell = min_dist_px.max(1.0);
        let (width, height) = (
            (cam.width / cell).ceil() as usize,
            (cam.height / cell).ceil() as usize,
        );
        CellGrid {
            cell,
            width,
            height,
            taken: vec![false; width * height],
        }
    }

    /// Index of the cell holding pixel `p` (clamped to the image).
    fn of(&self, p: &Vector2<f64>) -> usize {
        let cx = ((p.x / self.cell) as usize).min(self.width - 1);
        let cy = ((p.y / self.cell) as usize).min(self.height - 1);
        cy * self.width + cx
    }
}

/// The camera at one frame: `T_cam_world`, and the angular and linear velocity of the camera
/// origin, both in the camera frame.
struct CameraMotion {
    t_cw: Isometry3<f64>,
    w_c: Vector3<f64>,
    v_c: Vector3<f64>,
}

impl CameraMotion {
    fn at(traj: &dyn Trajectory, t_bc: &Isometry3<f64>, t_true: f64) -> Self {
        let s = traj.state(t_true);
        let t_wb = Isometry3::from_parts(s.position_m.into(), s.orientation);
        let t_cw = (t_wb * t_bc).inverse();
        let r_cb = t_bc.rotation.inverse();
        let w_c = r_cb * s.angular_velocity_rad_s;
        // Velocity of the camera origin in the camera frame: v_b + ω × lever arm.
        let v_oc_body = s.orientation.inverse_transform_vector(&s.velocity_m_s)
            + s.angular_velocity_rad_s.cross(&t_bc.translation.vector);
        let v_c = r_cb * v_oc_body;
        CameraMotion { t_cw, w_c, v_c }
    }
}

/// Probability that a feature with motion blur `blur_px` is detected or kept.
fn keep_probability(config: &CameraSimConfig, blur_px: f64) -> f64 {
    if config.blur_scale_px.is_finite() {
        (-(blur_px / config.blur_scale_px).powi(2)).exp()
    } else {
        1.0
    }
}

/// The emulated front-end along one sequence: the landmarks visible in the current frame
/// (`slot[landmark]` indexes `visible`, `u32::MAX` when not visible), the live tracks, the next
/// track id and the running counts. One frame is the steps [`Tracker::find_visible`],
/// [`Tracker::continue_tracks`], [`Tracker::start_tracks`], [`Tracker::observe`], in this order
/// (it is the order of the random draws).
struct Tracker<'a> {
    cam: &'a EquidistantCamera,
    config: &'a CameraSimConfig,
    exposure_s: f64,
    grid: CellGrid,
    slot: Vec<u32>,
    visible: Vec<Visible>,
    tracks: Vec<Track>,
    next_id: u64,
    stats: CameraStats,
}

impl<'a> Tracker<'a> {
    fn new(
        cam: &'a EquidistantCamera,
        config: &'a CameraSimConfig,
        exposure_s: f64,
        landmarks: usize,
    ) -> Self {
        Tracker {
            cam,
            config,
            exposure_s,
            grid: CellGrid::new(cam, config.min_dist_px),
            slot: vec![u32::MAX; landmarks],
            visible: Vec::with_capacity(1024),
            tracks: Vec::new(),
            next_id: 0,
            stats: CameraStats {
                landmarks,
                ..Default::default()
            },
        }
    }

    /// Projects every landmark; keeps those in the depth range, inside the lens model's range
    /// and the image border, with their pixel and motion blur.
    fn find_visible(&mut self, map: &LandmarkMap, motion: &CameraMotion) {
        let (cam, config) = (self.cam, self.config);
        for v in self.visible.drain(..) {
            self.slot[v.landmark] = u32::MAX;
        }
        for (i, pw) in map.points.iter().enumerate() {
            let pc = motion.t_cw.transform_point(&(*pw).into()).coords;
            if !(pc.z > config.min_depth_m && pc.z < config.max_depth_m) {
                continue;
            }
            let (x, y) = (pc.x / pc.z, pc.y / pc.z);
            // Beyond ~80° off-axis the lens model is outside its calibrated range.
            if x * x + y * y > 30.0 {
                continue;
            }
            let px = cam.distort(x, y);
            let b = config.border_px;
            if !(px.x >= b
                && px.x <= cam.width - 1.0 - b
                && px.y >= b
                && px.y <= cam.height - 1.0 - b)
            {
                continue;
            }
            // Image-plane speed of a static point: Ṗ_c = −ω_c × P_c − v_c.
            let dp = -motion.w_c.cross(&pc) - motion.v_c;
            let dx = (dp.x - x * dp.z) / pc.z;
            let dy = (dp.y - y * dp.z) / pc.z;
            let blur_px = (cam.fx * dx).hypot(cam.fy * dy) * self.exposure_s;
            self.slot[i] = self.visible.len() as u32;
            self.visible.push(Visible {
                landmark: i,
                px,
                blur_px,
            });
        }
    }

    /// Continues the live tracks whose landmark is still visible, not too old, and survives
    /// track loss and blur; marks their cells taken.
    fn continue_tracks(&mut self, rng: &mut ChaCha8Rng) {
        let config = self.config;
        let (slot, visible, grid) = (&self.slot, &self.visible, &mut self.grid);
        grid.taken.iter_mut().for_each(|g| *g = false);
        self.tracks.retain_mut(|tr| {
            let sl = slot[tr.landmark];
            if sl == u32::MAX {
                return false;
            }
            if config.max_track_frames > 0 && tr.frames >= config.max_track_frames {
                return false;
            }
            let v = &visible[sl as usize];
            let p_keep = (1.0 - config.track_loss_per_frame) * keep_probability(config, v.blur_px);
            if p_keep < 1.0 && rng.random::<f64>() >= p_keep {
                return false;
            }
            let c = grid.of(&v.px);
            grid.taken[c] = true;
            true
        });
    }

    /// Starts new tracks in free cells, candidates in random order (corner strength is not
    /// modelled), up to `max_features`.
    fn start_tracks(&mut self, rng: &mut ChaCha8Rng) {
        let config = self.config;
        if self.tracks.len() < config.max_features {
            let mut cand: Vec<u32> = (0..self.visible.len() as u32).collect();
            cand.shuffle(rng);
            for ci in cand {
                if self.tracks.len() >= config.max_features {
                    break;
                }
                let v = &self.visible[ci as usize];
                let c = self.grid.of(&v.px);
                if self.grid.taken[c] || self.tracks.iter().any(|t| t.landmark == v.landmark) {
                    continue;
                }
                let p_det = keep_probability(config, v.blur_px);
                if p_det < 1.0 && rng.random::<f64>() >= p_det {
                    continue;
                }
                self.grid.taken[c] = true;
                self.tracks.push(Track {
                    id: self.next_id,
                    landmark: v.landmark,
                    frames: 0,
                    last: Vector2::zeros(),
                    last_t: f64::NAN,
                });
                self.next_id += 1;
            }
        }
    }

    /// One observation per live track at camera time `t_cam`: pixel noise, outliers, the
    /// undistorted coordinates and their velocity since the track's last observation.
    fn observe(&mut self, t_cam: f64, rng: &mut ChaCha8Rng) -> Vec<FeatureObservation> {
        let (cam, config) = (self.cam, self.config);
        let mut features = Vec::new();
        for tr in &mut self.tracks {
            let v = &self.visible[self.slot[tr.landmark] as usize];
            let mut px = v.px;
            if config.pixel_noise_px > 0.0 {
                let (nu, nv): (f64, f64) = (StandardNormal.sample(rng), StandardNormal.sample(rng));
                px += Vector2::new(nu, nv) * config.pixel_noise_px;
            }
            if config.outlier_rate > 0.0 && rng.random::<f64>() < config.outlier_rate {
                let mag = rng.random_range(config.outlier_min_px..config.outlier_max_px);
                let dir: f64 = rng.random_range(0.0..TAU);
                px += Vector2::new(dir.cos(), dir.sin()) * mag;
                self.stats.outliers += 1;
            }
            let xy = cam.undistort(px.x, px.y);
            let vel = if tr.frames > 0 {
                (xy - tr.last) / (t_cam - tr.last_t)
            } else {
                Vector2::zeros()
            };
            features.push(FeatureObservation {
                id: tr.id,
                x: xy.x,
                y: xy.y,
                u_px: px.x,
                v_px: px.y,
                vx_per_s: vel.x,
                vy_per_s: vel.y,
            });
            tr.last = xy;
            tr.last_t = t_cam;
            tr.frames += 1;
        }
        features
    }
}

/// Simulates the feature tracks of one sequence. Frame times are on the camera clock
/// (`t_imu = t_cam + time_offset_s`); frames whose true time falls outside the trajectory are
/// not produced. A blackout frame is written without features and ends every track.
pub fn simulate_camera(
    traj: &dyn Trajectory,
    calib: &CameraCalibration,
    env: Environment,
    map: &LandmarkMap,
    config: &CameraSimConfig,
    rng: &mut ChaCha8Rng,
) -> (Vec<CameraFrame>, CameraStats) {
    let cam = EquidistantCamera::from_calibration(calib);
    let t_bc: Isometry3<f64> = calib.imu_from_cam();
    let exposure = match env {
        Environment::Indoor => config.exposure_indoor_s,
        Environment::Outdoor => config.exposure_outdoor_s,
    };
    let (t0, t1) = (traj.start_s(), traj.end_s());
    let shift = config.time_offset_s;
    let n_frames = ((t1 - t0) * config.rate_hz).floor() as usize;
    let mut tracker = Tracker::new(&cam, config, exposure, map.points.len());
    let mut frames = Vec::with_capacity(n_frames + 1);
    for k in 0..=n_frames {
        let t_cam = t0 + k as f64 / config.rate_hz;
        let t_true = t_cam + shift;
        if t_true < t0 - 1e-9 || t_true > t1 + 1e-9 {
            continue;
        }
        let rel = t_cam - t0;
        let mut frame = CameraFrame {
            t_s: t_cam,
            features: Vec::new(),
        };
        if config.blackouts_s.iter().any(|&(a, b)| rel >= a && rel < b) {
            tracker.tracks.clear();
            tracker.stats.blackout_frames += 1;
            frames.push(frame);
            continue;
        }
        let motion = CameraMotion::at(traj, &t_bc, t_true);
        tracker.find_visible(map, &motion);
        tracker.continue_tracks(rng);
        tracker.start_tracks(rng);
        frame.features = tracker.observe(t_cam, rng);
        tracker.stats.observations += frame.features.len();
        frames.push(frame);
    }
    let mut stats = tracker.stats;
    stats.frames = frames.len();
    stats.tracks = tracker.next_id;
    stats.mean_features_per_frame = stats.observations as f64 / stats.frames.max(1) as f64;
    (frames, stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistort_inverts_distort_across_the_image() {
        let c = davis_calibration(CameraRig::Forward, &CameraSimConfig::default());
        let cam = EquidistantCamera::from_calibration(&c);
        for i in 0..=20 {
            for j in 0..=20 {
                let (u, v) = (346.0 * i as f64 / 20.0, 260.0 * j as f64 / 20.0);
                let xy = cam.undistort(u, v);
                let back = cam.distort(xy.x, xy.y);
                assert!(
                    (back - Vector2::new(u, v)).norm() < 1e-8,
                    "{u} {v} {back:?}"
                );
            }
        }
        // Principal point maps to the optical axis; θ_d = θ(1 + k1θ² + …) by hand at θ = 0.5.
        assert!(cam.undistort(c.cx, c.cy).norm() < 1e-12);
        let th: f64 = 0.5;
        let td = th
            * (1.0 - 0.02758 * th.powi(2) - 0.00659 * th.powi(4) + 0.00086 * th.powi(6)
                - 0.00031 * th.powi(8));
        let px = cam.distort(th.tan(), 0.0);
        assert!((px.x - (c.cx + c.fx * td)).abs() < 1e-9);
    }

    #[test]
    fn mounts_are_rotations_looking_forward_and_45_down() {
        let f = mount_rotation(CameraRig::Forward);
        let d = mount_rotation(CameraRig::Down45);
        for r in [f, d] {
            assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
            assert!(
                (r.matrix() * r.matrix().transpose() - nalgebra::Matrix3::identity()).norm()
                    < 1e-12
            );
        }
        assert!((f * Vector3::z() - Vector3::x()).norm() < 1e-12);
        let opt = d * Vector3::z();
        assert!((opt.z + std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12 && opt.x > 0.0);
        // Image "down" (camera y) points to the ground for the forward rig.
        assert!((f * Vector3::y() + Vector3::z()).norm() < 1e-12);
    }
}
