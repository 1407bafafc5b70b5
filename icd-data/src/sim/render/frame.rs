//! One rendered frame (SIMULATED): the camera's sub-pixel rays, lifted once per calibration
//! ([`CameraRays`]), rotated into the world, intersected with the room and averaged per pixel.
//!
//! Pixel convention: pixel `(x, y)` is centred at integer coordinates (OpenCV's); with `n × n`
//! supersampling its rays pass through `x + (i + ½)/n − ½`, `y + (j + ½)/n − ½`, `i, j < n`
//! (a box filter over the pixel). Each ray samples its face's texture pre-filtered to the ray's
//! footprint on the face, `t · δθ / √|cos ι|` (`t` the distance, `δθ` the ray's angular
//! spacing, `ι` the incidence angle: the geometric mean of the footprint's two axes, which
//! stretch by `1/|cos ι|` along one of them).
//!
//! A camera that is not strictly inside the room, or a non-finite pose, sees a uniform
//! [`MID_GREY`] image: the room is only defined from inside. Rays the lens model cannot lift
//! (beyond its valid range) are [`MID_GREY`] too.

use super::scene::{Face, RoomScene};
use crate::camera::CameraModel;
use crate::error::{DataError, Result};
use crate::image::GrayImage;
use crate::sim::camera::EquidistantCamera;
use crate::types::{CameraCalibration, DistortionModel};
use nalgebra::{Isometry3, Vector2, Vector3};

/// Grey level of what the camera cannot see (outside the room, or beyond the lens model).
pub const MID_GREY: u8 = 128;

/// Largest image side accepted \[px\].
const MAX_SIDE_PX: u32 = 16_384;

/// Unit bearing (camera frame: x right, y down, z optical axis) of the distorted pixel
/// `(u, v)`; `None` where the lens model has no inverse (an equidistant angle past 90°, a
/// radial-tangential fold) or the calibration is not finite. Equidistant: Newton on
/// `θ_d(θ) = r_d` ([`EquidistantCamera::undistort`], the simulator's own model, so rendered
/// rays and the simulated tracks share their lens), checked by distorting back (within 1e-3
/// px); radtan: [`CameraModel::undistort`].
pub fn lift_pixel(camera: &CameraCalibration, u: f64, v: f64) -> Option<Vector3<f64>> {
    let (fx, fy, cx, cy) = (camera.fx, camera.fy, camera.cx, camera.cy);
    let xy = match camera.distortion_model {
        DistortionModel::None => Vector2::new((u - cx) / fx, (v - cy) / fy),
        DistortionModel::Equidistant => {
            let cam = EquidistantCamera::from_calibration(camera);
            let xy = cam.undistort(u, v);
            let back = cam.distort(xy.x, xy.y);
            if !((back - Vector2::new(u, v)).norm() < 1e-3) {
                return None;
            }
            xy
        }
        // The shared camera model's lift (Newton to machine accuracy, never past the lens's
        // fold).
        DistortionModel::Radtan => {
            CameraModel::from_calibration(camera).undistort(&Vector2::new(u, v))?
        }
    };
    let b = Vector3::new(xy.x, xy.y, 1.0);
    let n = b.norm();
    (n.is_finite() && n > 0.0).then(|| b / n)
}

/// The sub-pixel rays of one camera, lifted once: bearings in the camera frame and their
/// angular spacing. They do not change between frames; a frame only rotates them.
#[derive(Debug, Clone)]
pub struct CameraRays {
    width: usize,
    height: usize,
    supersampling: usize,
    /// Per pixel (row-major) its `n²` rays: `[x, y, z, δθ]`; `δθ < 0` marks a ray the lens
    /// model cannot lift.
    rays: Vec<[f32; 4]>,
    /// The smallest angle one pixel spans \[rad\] (the exposure model's motion bound).
    min_pixel_angle_rad: f64,
}

impl CameraRays {
    /// Lifts the `n × n` rays of every pixel of `camera` (`n` = `supersampling`, 1..=8).
    pub fn new(camera: &CameraCalibration, supersampling: usize) -> Result<CameraRays> {
        let finite = [camera.fx, camera.fy, camera.cx, camera.cy]
            .iter()
            .chain(camera.distortion.iter())
            .all(|x| x.is_finite());
        if !(finite && camera.fx > 0.0 && camera.fy > 0.0) {
            return Err(DataError::Config(format!(
                "render: camera intrinsics fx {} fy {} cx {} cy {} / distortion {:?} are not usable",
                camera.fx, camera.fy, camera.cx, camera.cy, camera.distortion
            )));
        }
        let (w, h) = (camera.width_px, camera.height_px);
        if !(1..=MAX_SIDE_PX).contains(&w) || !(1..=MAX_SIDE_PX).contains(&h) {
            return Err(DataError::Config(format!(
                "render: camera of {w}x{h} px (each side must be 1..={MAX_SIDE_PX})"
            )));
        }
        if !(1..=8).contains(&supersampling) {
            return Err(DataError::Config(format!(
                "render: supersampling must be 1..=8, got {supersampling}"
            )));
        }
        let (w, h, n) = (w as usize, h as usize, supersampling);
        // The sample grid (W n × H n), row-major, then regrouped per pixel.
        let (gw, gh) = (w * n, h * n);
        let grid: Vec<Option<Vector3<f64>>> = (0..gh)
            .flat_map(|gy| (0..gw).map(move |gx| (gx, gy)))
            .map(|(gx, gy)| {
                let u = (gx as f64 + 0.5) / n as f64 - 0.5;
                let v = (gy as f64 + 0.5) / n as f64 - 0.5;
                lift_pixel(camera, u, v)
            })
            .collect();
        let fallback = 1.0 / (0.5 * (camera.fx + camera.fy) * n as f64);
        let angle = |a: &Option<Vector3<f64>>, b: &Option<Vector3<f64>>| match (a, b) {
            (Some(a), Some(b)) => Some(a.cross(b).norm().atan2(a.dot(b))),
            _ => None,
        };
        let mut rays = vec![[0.0f32, 0.0, 1.0, -1.0]; gw * gh];
        for gy in 0..gh {
            for gx in 0..gw {
                let Some(b) = grid[gy * gw + gx] else {
                    continue;
                };
                let nx = if gx + 1 < gw {
                    gx + 1
                } else {
                    gx.saturating_sub(1)
                };
                let ny = if gy + 1 < gh {
                    gy + 1
                } else {
                    gy.saturating_sub(1)
                };
                let here = &grid[gy * gw + gx];
                let ax = angle(here, &grid[gy * gw + nx]).unwrap_or(fallback);
                let ay = angle(here, &grid[ny * gw + gx]).unwrap_or(fallback);
                let spacing = (ax * ay).sqrt();
                let spacing = if spacing > 0.0 { spacing } else { fallback };
                let (px, py) = (gx / n, gy / n);
                let k = ((py * w + px) * n + gy % n) * n + gx % n;
                rays[k] = [b.x as f32, b.y as f32, b.z as f32, spacing as f32];
            }
        }
        let min_pixel_angle_rad = rays
            .iter()
            .filter(|r| r[3] > 0.0)
            .map(|r| f64::from(r[3]) * n as f64)
            .fold(f64::INFINITY, f64::min);
        Ok(CameraRays {
            width: w,
            height: h,
            supersampling: n,
            rays,
            min_pixel_angle_rad: if min_pixel_angle_rad.is_finite() {
                min_pixel_angle_rad
            } else {
                fallback * n as f64
            },
        })
    }

    /// The smallest angle one pixel spans \[rad\].
    pub fn min_pixel_angle_rad(&self) -> f64 {
        self.min_pixel_angle_rad
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    pub fn supersampling(&self) -> usize {
        self.supersampling
    }
}

/// Adds `weight ×` the image of the room seen from `t_world_cam` (grey levels, one value per
/// pixel, row-major) to `acc`: one time instant. A later exposure model calls it at several
/// instants with weights summing to one, then [`finish_frame`]. Returns false when the camera
/// is not strictly inside the room (or the pose is not finite): then [`MID_GREY`] was added
/// everywhere. Panics if `acc` does not have one value per pixel (a programming error).
pub fn accumulate_frame(
    scene: &RoomScene,
    rays: &CameraRays,
    t_world_cam: &Isometry3<f64>,
    weight: f32,
    acc: &mut [f32],
) -> bool {
    assert_eq!(
        acc.len(),
        rays.width * rays.height,
        "accumulation buffer of {} values for a {}x{} camera",
        acc.len(),
        rays.width,
        rays.height
    );
    let o = t_world_cam.translation.vector;
    let r = t_world_cam.rotation.to_rotation_matrix();
    let m = r.matrix();
    let finite = o.iter().all(|x| x.is_finite()) && m.iter().all(|x| x.is_finite());
    if !(finite && scene.room.contains(&o)) {
        acc.iter_mut()
            .for_each(|a| *a += weight * f32::from(MID_GREY));
        return false;
    }
    // The inner loop in f32, relative to the camera: o is inside, so every ray leaves the box
    // through exactly one face at a positive distance.
    let lo: [f32; 3] = std::array::from_fn(|a| (scene.room.lo_m[a] - o[a]) as f32);
    let hi: [f32; 3] = std::array::from_fn(|a| (scene.room.hi_m[a] - o[a]) as f32);
    // Face coordinates are relative to the room's low corner: the camera's offset from it.
    let off: [f32; 3] = std::array::from_fn(|a| (o[a] - scene.room.lo_m[a]) as f32);
    let m: [[f32; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)] as f32));
    let n2 = rays.supersampling * rays.supersampling;
    let scale = weight / (n2 as f32 * 256.0);
    let mid = f32::from(MID_GREY) * 256.0;
    for (a, pixel) in acc.iter_mut().zip(rays.rays.chunks_exact(n2)) {
        let mut sum = 0.0f32;
        for ray in pixel {
            if ray[3] < 0.0 {
                sum += mid;
                continue;
            }
            let d: [f32; 3] =
                std::array::from_fn(|i| m[i][0] * ray[0] + m[i][1] * ray[1] + m[i][2] * ray[2]);
            // Distance to the exit plane along each axis (∞ for a ray parallel to it).
            let mut best = (f32::INFINITY, 0usize, false);
            for k in 0..3 {
                let t = if d[k] > 0.0 {
                    hi[k] / d[k]
                } else if d[k] < 0.0 {
                    lo[k] / d[k]
                } else {
                    f32::INFINITY
                };
                if t < best.0 {
                    best = (t, k, d[k] > 0.0);
                }
            }
            let (t, axis, positive) = best;
            if !t.is_finite() {
                sum += mid;
                continue;
            }
            let face = Face::exit(axis, positive);
            let (ua, va) = face.tangent_axes();
            let u = off[ua] + t * d[ua];
            let v = off[va] + t * d[va];
            let footprint = t * ray[3] / d[axis].abs().sqrt();
            sum += scene.faces[face.index()].sample(u, v, footprint);
        }
        *a += sum * scale;
    }
    true
}

/// Rounds an accumulated image (grey levels) to 8 bits.
pub fn finish_frame(acc: &[f32], width: usize, height: usize) -> Option<GrayImage> {
    let data = acc
        .iter()
        .map(|x| x.round().clamp(0.0, 255.0) as u8)
        .collect();
    GrayImage::from_vec(width, height, data)
}

/// The image of the room seen from `t_world_cam` (the camera's pose in the world), rays
/// lifted beforehand.
pub fn render_frame_with(
    scene: &RoomScene,
    rays: &CameraRays,
    t_world_cam: &Isometry3<f64>,
) -> GrayImage {
    let (w, h) = (rays.width, rays.height);
    let mut acc = vec![0.0f32; w * h];
    accumulate_frame(scene, rays, t_world_cam, 1.0, &mut acc);
    finish_frame(&acc, w, h).expect("one value per pixel")
}

/// The image of the room seen by `camera` from `t_world_cam`, lifting the camera's rays
/// first (use [`CameraRays`] and [`render_frame_with`] for many frames). An error when the
/// calibration cannot be lifted (non-positive focal length, size 0 or over 16384 px).
pub fn render_frame(
    scene: &RoomScene,
    camera: &CameraCalibration,
    t_world_cam: &Isometry3<f64>,
) -> Result<GrayImage> {
    let rays = CameraRays::new(camera, scene.config.supersampling)?;
    Ok(render_frame_with(scene, &rays, t_world_cam))
}
