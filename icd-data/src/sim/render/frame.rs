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
//! Solids (gates, structures) are boxes turned about the vertical, tested per ray by the slab
//! method in their own frame; only those whose bounding cone overlaps a 16 × 16-pixel tile's
//! cone are tested for that tile's rays.
//!
//! A camera that is not strictly inside the room, or a non-finite pose, sees a uniform
//! [`MID_GREY`] image: the room is only defined from inside. Rays the lens model cannot lift
//! (beyond its valid range) are [`MID_GREY`] too.

use super::scene::{Face, RoomScene, SOLID_TEXTURE_SIZE_M, Solid};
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
    /// The image in [`TILE_PX`]-pixel tiles, each with the cone that holds its rays.
    tiles: Vec<Tile>,
}

/// Side of the tiles solids are culled for \[px\].
pub const TILE_PX: usize = 16;

/// A block of pixels `[x0, x1) × [y0, y1)` and the cone (camera frame) around `axis` that
/// holds every ray of them.
#[derive(Debug, Clone)]
struct Tile {
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
    axis: [f32; 3],
    half_angle_rad: f32,
}

/// The tiles of a `w × h` image whose rays are `rays` (`n2` per pixel).
fn tiles_of(rays: &[[f32; 4]], w: usize, h: usize, n2: usize) -> Vec<Tile> {
    let mut tiles = Vec::new();
    for y0 in (0..h).step_by(TILE_PX) {
        for x0 in (0..w).step_by(TILE_PX) {
            let (x1, y1) = ((x0 + TILE_PX).min(w), (y0 + TILE_PX).min(h));
            let members = || {
                (y0..y1)
                    .flat_map(move |y| (x0..x1).map(move |x| y * w + x))
                    .flat_map(|p| &rays[p * n2..(p + 1) * n2])
                    .filter(|r| r[3] >= 0.0)
                    .map(|r| Vector3::new(f64::from(r[0]), f64::from(r[1]), f64::from(r[2])))
            };
            let sum: Vector3<f64> = members().sum();
            let axis = if sum.norm() > 0.0 {
                sum.normalize()
            } else {
                Vector3::z()
            };
            // A small margin for the f32 rounding of the per-frame test.
            let half = members()
                .map(|b| b.dot(&axis).clamp(-1.0, 1.0).acos())
                .fold(0.0f64, f64::max)
                + 1e-3;
            tiles.push(Tile {
                x0,
                x1,
                y0,
                y1,
                axis: [axis.x as f32, axis.y as f32, axis.z as f32],
                half_angle_rad: half as f32,
            });
        }
    }
    tiles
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
        let tiles = tiles_of(&rays, w, h, n * n);
        Ok(CameraRays {
            width: w,
            height: h,
            supersampling: n,
            tiles,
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

    /// Per pixel (row-major) the vignetting gain `cos^k θ` averaged over its rays (θ from the
    /// optical axis; 1 for a pixel the lens model cannot lift).
    pub fn vignetting_gains(&self, exponent: f64) -> Vec<f32> {
        let n2 = self.supersampling * self.supersampling;
        self.rays
            .chunks_exact(n2)
            .map(|pixel| {
                let valid: Vec<f64> = pixel
                    .iter()
                    .filter(|r| r[3] >= 0.0)
                    .map(|r| f64::from(r[2]).max(0.0).powf(exponent))
                    .collect();
                if valid.is_empty() {
                    1.0
                } else {
                    (valid.iter().sum::<f64>() / valid.len() as f64) as f32
                }
            })
            .collect()
    }
}

/// Which of a pixel's sub-pixel rays an instant traces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RaySelection {
    /// All `n × n` (one instant: the box filter over the pixel).
    All,
    /// Only ray `k mod n²` (an exposure's sub-frame instant: the instants of an exposure
    /// cycle through the pixel's rays, so they sample its area and the exposure together).
    One(usize),
}

/// Adds `weight ×` the image of the scene seen from `t_world_cam` (grey levels, one value per
/// pixel, row-major) to `acc`: one time instant, every sub-pixel ray. See
/// [`accumulate_frame_with`].
pub fn accumulate_frame(
    scene: &RoomScene,
    rays: &CameraRays,
    t_world_cam: &Isometry3<f64>,
    weight: f32,
    acc: &mut [f32],
) -> bool {
    accumulate_frame_with(scene, rays, t_world_cam, weight, RaySelection::All, acc)
}

/// A solid as one frame sees it: relative to the camera, in f32.
struct SolidView {
    /// Camera position in the solid's frame.
    p: [f32; 3],
    /// Yaw of the solid: world → solid is `[c s; −s c]` on x, y.
    cos: f32,
    sin: f32,
    half: [f32; 3],
    /// Direction from the camera to the centre (unit), and the half-angle of the cone around
    /// it that holds the bounding sphere (π when the camera is inside the sphere).
    dir: [f32; 3],
    cone_rad: f32,
    texture: usize,
    /// Offsets of the solid's texture coordinates (a different patch of the shared texture).
    offset: [f32; 2],
}

impl SolidView {
    fn new(solid: &Solid, index: usize, o: &Vector3<f64>) -> SolidView {
        let c = Vector3::from(solid.center_m) - o;
        let dist = c.norm();
        let r = solid.bounding_radius_m();
        let cone_rad = if dist <= r * 1.0001 {
            std::f64::consts::PI
        } else {
            (r / dist).asin()
        };
        let dir = if dist > 0.0 { c / dist } else { Vector3::z() };
        SolidView {
            p: solid.to_local(o).map(|x| x as f32),
            cos: solid.yaw_rad.cos() as f32,
            sin: solid.yaw_rad.sin() as f32,
            half: solid.half_extents_m.map(|x| x as f32),
            dir: [dir.x as f32, dir.y as f32, dir.z as f32],
            cone_rad: cone_rad as f32,
            texture: solid.kind.index(),
            offset: [
                ((index * 5) % 8) as f32 * 0.97,
                ((index * 3) % 8) as f32 * 0.61,
            ],
        }
    }

    /// The ray `d` (world, unit) from the camera: entry distance, the entry face's axis and
    /// the ray in the solid's frame; `None` when it misses (or starts inside).
    #[inline]
    fn hit(&self, d: &[f32; 3]) -> Option<(f32, usize, [f32; 3])> {
        let dl = [
            self.cos * d[0] + self.sin * d[1],
            -self.sin * d[0] + self.cos * d[1],
            d[2],
        ];
        let (mut near, mut far, mut axis) = (f32::NEG_INFINITY, f32::INFINITY, 0usize);
        for k in 0..3 {
            if dl[k] == 0.0 {
                if self.p[k].abs() > self.half[k] {
                    return None;
                }
                continue;
            }
            let inv = 1.0 / dl[k];
            let t1 = (-self.half[k] - self.p[k]) * inv;
            let t2 = (self.half[k] - self.p[k]) * inv;
            let (a, b) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
            if a > near {
                near = a;
                axis = k;
            }
            far = far.min(b);
        }
        (near > 0.0 && near <= far).then_some((near, axis, dl))
    }

    /// Texture coordinates of the hit at distance `t` on the face normal to `axis`.
    #[inline]
    fn face_coordinates(&self, t: f32, axis: usize, dl: &[f32; 3]) -> (f32, f32) {
        let (a, b) = match axis {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        let size = SOLID_TEXTURE_SIZE_M as f32;
        let at = |k: usize| self.p[k] + t * dl[k] + self.half[k];
        (
            (at(a) + self.offset[0] + axis as f32 * 1.3).rem_euclid(size),
            (at(b) + self.offset[1] + axis as f32 * 0.7).rem_euclid(size),
        )
    }
}

/// Adds `weight ×` the image of the scene seen from `t_world_cam` to `acc`, tracing the rays
/// `which` selects. A later exposure model calls it at several instants with weights summing
/// to one, then [`finish_frame`]. Returns false when the camera is not strictly inside the
/// room (or the pose is not finite): then [`MID_GREY`] was added everywhere. Panics if `acc`
/// does not have one value per pixel (a programming error).
///
/// A ray meets the nearest of: the room's exit face, and the solids whose bounding cone its
/// tile's cone overlaps (16 × 16-pixel tiles: a solid is tested only where it can be seen).
/// A solid the camera is inside is not seen.
pub fn accumulate_frame_with(
    scene: &RoomScene,
    rays: &CameraRays,
    t_world_cam: &Isometry3<f64>,
    weight: f32,
    which: RaySelection,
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
    let solids: Vec<SolidView> = scene
        .solids
        .iter()
        .enumerate()
        .map(|(i, s)| SolidView::new(s, i, &o))
        .collect();
    let n2 = rays.supersampling * rays.supersampling;
    let (first, count) = match which {
        RaySelection::All => (0, n2),
        RaySelection::One(k) => (k % n2, 1),
    };
    let scale = weight / (count as f32 * 256.0);
    let mid = f32::from(MID_GREY) * 256.0;
    let rotate = |v: &[f32]| -> [f32; 3] {
        std::array::from_fn(|i| m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2])
    };
    let mut candidates: Vec<&SolidView> = Vec::with_capacity(solids.len());
    for tile in &rays.tiles {
        let axis = rotate(&tile.axis);
        candidates.clear();
        candidates.extend(solids.iter().filter(|s| {
            let dot = axis[0] * s.dir[0] + axis[1] * s.dir[1] + axis[2] * s.dir[2];
            dot.clamp(-1.0, 1.0).acos() <= tile.half_angle_rad + s.cone_rad
        }));
        for y in tile.y0..tile.y1 {
            for x in tile.x0..tile.x1 {
                let pixel = y * rays.width + x;
                let base = pixel * n2 + first;
                let mut sum = 0.0f32;
                for ray in &rays.rays[base..base + count] {
                    if ray[3] < 0.0 {
                        sum += mid;
                        continue;
                    }
                    let d = rotate(ray);
                    sum += trace(scene, &lo, &hi, &off, &candidates, &d, ray[3]).unwrap_or(mid);
                }
                acc[pixel] += sum * scale;
            }
        }
    }
    true
}

/// The texture value (grey levels × 256) the world ray `d` from the camera meets, with the
/// ray's angular spacing `spacing_rad`; `None` for a ray parallel to every room axis.
#[inline]
fn trace(
    scene: &RoomScene,
    lo: &[f32; 3],
    hi: &[f32; 3],
    off: &[f32; 3],
    solids: &[&SolidView],
    d: &[f32; 3],
    spacing_rad: f32,
) -> Option<f32> {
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
        return None;
    }
    let mut nearest: Option<(f32, usize, [f32; 3], &SolidView)> = None;
    for s in solids {
        if let Some((ts, a, dl)) = s.hit(d)
            && ts < nearest.map_or(t, |n| n.0)
        {
            nearest = Some((ts, a, dl, s));
        }
    }
    if let Some((ts, a, dl, s)) = nearest {
        let (u, v) = s.face_coordinates(ts, a, &dl);
        let footprint = ts * spacing_rad / dl[a].abs().sqrt();
        return Some(scene.solid_textures[s.texture].sample(u, v, footprint));
    }
    let face = Face::exit(axis, positive);
    let (ua, va) = face.tangent_axes();
    let u = off[ua] + t * d[ua];
    let v = off[va] + t * d[va];
    let footprint = t * spacing_rad / d[axis].abs().sqrt();
    Some(scene.faces[face.index()].sample(u, v, footprint))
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
