//! The rendered scene (SIMULATED): the room box, its six faces, and each face's procedural
//! texture, both as an exact function ([`FaceTexture::value`]) and as the mip-mapped raster the
//! renderer samples ([`FaceTexture::sample`]).
//!
//! Texture of a face, in grey levels, at face coordinates `(u, v)` \[m\]:
//!
//! `clamp(mean + Σ_w a_w cos(2π/λ_w (u cos α_w + v sin α_w) + φ_w) + Σ_p c_p S_p(u, v), 0, 255)`
//!
//! with `S_p` a rectangle whose four edges are smoothsteps `3s² − 2s³` of width `edge_m`
//! (`S = e(u − u0) e(u1 − u) e(v − v0) e(v1 − v)`, `e(x) = smoothstep(x / edge + ½)`).
//!
//! The raster: level 0 samples that function at texel centres `u = i h` (`h` =
//! [`super::RenderConfig::texel_m`], coarser on very large faces), 8.8 fixed point in `u16`;
//! waves shorter than 3 texels are left out of the raster (they would alias in it; only on a
//! face enlarged past `max_texels_per_face`). Level `L + 1` averages 2 × 2 texels of level `L`
//! (a mip pyramid, as OpenGL's `glGenerateMipmap`). A sample is trilinear: bilinear in the two
//! levels around `log2(footprint / h)`, blended linearly.

use super::RenderConfig;
use crate::error::{DataError, Result};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// One face of the room. Its 2-D coordinates `(u, v)` are metres from the room's low corner
/// along two world axes ([`Face::tangent_axes`]): `x` walls `(y, z)`, `y` walls `(x, z)`, floor
/// and ceiling `(x, y)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Face {
    /// The wall at `x = lo.x`.
    XMin,
    /// The wall at `x = hi.x`.
    XMax,
    YMin,
    YMax,
    /// `z = lo.z`.
    Floor,
    /// `z = hi.z`.
    Ceiling,
}

impl Face {
    /// The six faces in index order (`2 × normal axis + (1 on the high side)`).
    pub const ALL: [Face; 6] = [
        Face::XMin,
        Face::XMax,
        Face::YMin,
        Face::YMax,
        Face::Floor,
        Face::Ceiling,
    ];

    pub fn index(self) -> usize {
        self as usize
    }

    /// The world axis normal to the face (0 = x, 1 = y, 2 = z).
    pub fn normal_axis(self) -> usize {
        self.index() / 2
    }

    /// True for the face on the high side of its axis.
    pub fn is_high(self) -> bool {
        self.index() % 2 == 1
    }

    /// The world axes of the face's `u` and `v`.
    pub fn tangent_axes(self) -> (usize, usize) {
        match self.normal_axis() {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        }
    }

    /// The face a ray leaving the box along `axis` in direction `positive` exits through.
    pub fn exit(axis: usize, positive: bool) -> Face {
        Face::ALL[2 * axis + usize::from(positive)]
    }
}

/// The room: an axis-aligned box in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Room {
    pub lo_m: [f64; 3],
    pub hi_m: [f64; 3],
}

impl Room {
    /// The room around the bounding box `[lo, hi]` of a trajectory (see [`RenderConfig`]).
    pub fn around(lo: &Vector3<f64>, hi: &Vector3<f64>, config: &RenderConfig) -> Result<Room> {
        if !(lo.iter().chain(hi.iter()).all(|x| x.is_finite()) && (0..3).all(|a| lo[a] <= hi[a])) {
            return Err(DataError::Config(format!(
                "render: trajectory bounds {lo:?} .. {hi:?} are not a finite box"
            )));
        }
        let m = config.wall_margin_m;
        Ok(Room {
            lo_m: [lo.x - m, lo.y - m, lo.z - config.floor_below_lowest_m],
            hi_m: [hi.x + m, hi.y + m, hi.z + config.ceiling_above_highest_m],
        })
    }

    /// Strictly inside (a point on a face or outside is not).
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|a| p[a] > self.lo_m[a] && p[a] < self.hi_m[a])
    }

    /// Extent of a face along its `u` and `v` \[m\].
    pub fn face_size_m(&self, face: Face) -> (f64, f64) {
        let (a, b) = face.tangent_axes();
        (self.hi_m[a] - self.lo_m[a], self.hi_m[b] - self.lo_m[b])
    }

    /// Face coordinates `(u, v)` of a world point on `face`.
    pub fn face_coordinates(&self, face: Face, p: &Vector3<f64>) -> (f64, f64) {
        let (a, b) = face.tangent_axes();
        (p[a] - self.lo_m[a], p[b] - self.lo_m[b])
    }
}

/// One plane wave of a face's texture.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlaneWave {
    pub wavelength_m: f64,
    /// Direction of the wave vector in the face's `(u, v)` plane \[rad from u\].
    pub direction_rad: f64,
    pub phase_rad: f64,
    /// Peak offset \[grey levels\].
    pub amplitude: f64,
}

impl PlaneWave {
    #[inline]
    fn value(&self, u: f64, v: f64) -> f64 {
        let k = TAU / self.wavelength_m;
        let (s, c) = self.direction_rad.sin_cos();
        self.amplitude * (k * (u * c + v * s) + self.phase_rad).cos()
    }
}

/// One soft-edged rectangle of a face's texture: `[u0, u1] × [v0, v1]` \[m\].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Patch {
    pub u0_m: f64,
    pub u1_m: f64,
    pub v0_m: f64,
    pub v1_m: f64,
    /// Grey-level offset inside (negative: darker).
    pub contrast: f64,
}

/// Smooth edge profile: 0 below `−edge/2`, 1 above `+edge/2`, `3s² − 2s³` between.
#[inline]
fn edge_profile(x: f64, edge_m: f64) -> f64 {
    let s = (x / edge_m + 0.5).clamp(0.0, 1.0);
    s * s * (3.0 - 2.0 * s)
}

impl Patch {
    /// `S_p(u, v)` in [0, 1].
    pub fn weight(&self, u: f64, v: f64, edge_m: f64) -> f64 {
        edge_profile(u - self.u0_m, edge_m)
            * edge_profile(self.u1_m - u, edge_m)
            * edge_profile(v - self.v0_m, edge_m)
            * edge_profile(self.v1_m - v, edge_m)
    }
}

/// One raster level: `nu × nv` texels of `texel_m`, the first texel's centre at
/// `(origin_m, origin_m)` in face coordinates; values in grey levels × 256.
#[derive(Debug, Clone)]
struct MipLevel {
    nu: usize,
    nv: usize,
    texel_m: f32,
    inv_texel: f32,
    origin_m: f32,
    data: Vec<u16>,
}

impl MipLevel {
    /// Bilinear sample at face coordinates (clamped to the raster), grey levels × 256.
    #[inline]
    fn bilinear(&self, u: f32, v: f32) -> f32 {
        let fu = ((u - self.origin_m) * self.inv_texel).clamp(0.0, (self.nu - 1) as f32);
        let fv = ((v - self.origin_m) * self.inv_texel).clamp(0.0, (self.nv - 1) as f32);
        let (iu, iv) = (fu as usize, fv as usize);
        let (au, av) = (fu - iu as f32, fv - iv as f32);
        let iu1 = (iu + 1).min(self.nu - 1);
        let iv1 = (iv + 1).min(self.nv - 1);
        let (r0, r1) = (iv * self.nu, iv1 * self.nu);
        let d = &self.data;
        let top = f32::from(d[r0 + iu]) * (1.0 - au) + f32::from(d[r0 + iu1]) * au;
        let bottom = f32::from(d[r1 + iu]) * (1.0 - au) + f32::from(d[r1 + iu1]) * au;
        top * (1.0 - av) + bottom * av
    }

    /// The next coarser level: 2 × 2 box average (the last odd row or column pairs with
    /// itself).
    fn coarser(&self) -> MipLevel {
        let (nu, nv) = (self.nu.div_ceil(2), self.nv.div_ceil(2));
        let mut data = Vec::with_capacity(nu * nv);
        for j in 0..nv {
            let (j0, j1) = (2 * j, (2 * j + 1).min(self.nv - 1));
            for i in 0..nu {
                let (i0, i1) = (2 * i, (2 * i + 1).min(self.nu - 1));
                let s = u32::from(self.data[j0 * self.nu + i0])
                    + u32::from(self.data[j0 * self.nu + i1])
                    + u32::from(self.data[j1 * self.nu + i0])
                    + u32::from(self.data[j1 * self.nu + i1]);
                data.push(((s + 2) / 4) as u16);
            }
        }
        let texel_m = 2.0 * self.texel_m;
        MipLevel {
            nu,
            nv,
            texel_m,
            inv_texel: 1.0 / texel_m,
            // The centre of texels 0 and 1 of the finer level.
            origin_m: self.origin_m + 0.5 * self.texel_m,
            data,
        }
    }
}

/// The texture of one face: its exact definition and its mip-mapped raster.
#[derive(Debug, Clone)]
pub struct FaceTexture {
    pub face: Face,
    pub size_m: (f64, f64),
    pub mean_grey: f64,
    pub waves: Vec<PlaneWave>,
    pub patches: Vec<Patch>,
    pub patch_edge_m: f64,
    levels: Vec<MipLevel>,
}

impl FaceTexture {
    /// The exact texture at face coordinates `(u, v)` \[grey levels, 0–255\].
    pub fn value(&self, u: f64, v: f64) -> f64 {
        let waves: f64 = self.waves.iter().map(|w| w.value(u, v)).sum();
        let patches: f64 = self
            .patches
            .iter()
            .map(|p| p.contrast * p.weight(u, v, self.patch_edge_m))
            .sum();
        (self.mean_grey + waves + patches).clamp(0.0, 255.0)
    }

    /// Texel of the finest raster level \[m\].
    pub fn texel_m(&self) -> f64 {
        f64::from(self.levels[0].texel_m)
    }

    /// Number of raster levels.
    pub fn levels(&self) -> usize {
        self.levels.len()
    }

    /// The raster texel count of the finest level.
    pub fn texels(&self) -> usize {
        self.levels[0].nu * self.levels[0].nv
    }

    /// The raster's value at `(u, v)` pre-filtered to a footprint of `footprint_m` (trilinear
    /// mip sampling), in grey levels × 256.
    #[inline]
    pub fn sample(&self, u: f32, v: f32, footprint_m: f32) -> f32 {
        let base = &self.levels[0];
        let lod = (footprint_m * base.inv_texel).log2();
        // `!(lod > 0)` also takes NaN (a zero footprint) to the finest level.
        if !(lod > 0.0) {
            return base.bilinear(u, v);
        }
        let last = self.levels.len() - 1;
        let l = lod as usize;
        if l >= last {
            return self.levels[last].bilinear(u, v);
        }
        let a = lod - l as f32;
        let fine = self.levels[l].bilinear(u, v);
        let coarse = self.levels[l + 1].bilinear(u, v);
        fine + a * (coarse - fine)
    }

    /// Draws a face's texture and rasterises it.
    fn generate(face: Face, size_m: (f64, f64), config: &RenderConfig, seed: u64) -> FaceTexture {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(16 + face.index() as u64);
        let n = config.waves_per_face;
        let (l0, l1) = (config.wavelength_min_m.ln(), config.wavelength_max_m.ln());
        let mut waves: Vec<PlaneWave> = (0..n)
            .map(|i| {
                // Stratified in log-wavelength: every scale of the band is represented.
                let s: f64 = (i as f64 + rng.random::<f64>()) / n as f64;
                PlaneWave {
                    wavelength_m: (l0 + s * (l1 - l0)).exp(),
                    direction_rad: rng.random_range(0.0..TAU),
                    phase_rad: rng.random_range(0.0..TAU),
                    amplitude: rng.random_range(0.5..1.0),
                }
            })
            .collect();
        // The sum of waves with independent phases has variance Σ a²/2.
        let var: f64 = waves.iter().map(|w| w.amplitude * w.amplitude / 2.0).sum();
        if var > 0.0 {
            let scale = config.wave_std_grey / var.sqrt();
            waves.iter_mut().for_each(|w| w.amplitude *= scale);
        }
        let area = size_m.0 * size_m.1;
        let count = ((area * config.patches_per_m2).round() as usize)
            .max(config.min_patches_per_face)
            .min(100_000);
        let (s0, s1) = (config.patch_size_min_m.ln(), config.patch_size_max_m.ln());
        let patches = (0..count)
            .map(|_| {
                let mut side = |extent: f64| -> (f64, f64) {
                    let len = rng.random_range(s0..=s1).exp().min(extent);
                    let start = rng.random_range(0.0..=(extent - len));
                    (start, start + len)
                };
                let (u0_m, u1_m) = side(size_m.0);
                let (v0_m, v1_m) = side(size_m.1);
                let magnitude = rng.random_range(0.5..=1.0) * config.patch_contrast_grey;
                let contrast = if rng.random::<bool>() {
                    magnitude
                } else {
                    -magnitude
                };
                Patch {
                    u0_m,
                    u1_m,
                    v0_m,
                    v1_m,
                    contrast,
                }
            })
            .collect();
        let mut texture = FaceTexture {
            face,
            size_m,
            mean_grey: config.mean_grey,
            waves,
            patches,
            patch_edge_m: config.patch_edge_m,
            levels: Vec::new(),
        };
        texture.rasterise(config);
        texture
    }

    /// Level 0 from the exact function (waves separably: `cos(a + b) = cos a cos b −
    /// sin a sin b` with `a` along a row and `b` along a column, so no trigonometry per
    /// texel), then the pyramid.
    fn rasterise(&mut self, config: &RenderConfig) {
        let (su, sv) = self.size_m;
        let max = config.max_texels_per_face as f64;
        let h = config.texel_m.max((su * sv / max).sqrt() * 1.001);
        let nu = ((su / h).ceil() as usize + 2).max(2);
        let nv = ((sv / h).ceil() as usize + 2).max(2);
        struct Separable {
            amplitude: f64,
            cos_u: Vec<f64>,
            sin_u: Vec<f64>,
            cos_v: Vec<f64>,
            sin_v: Vec<f64>,
        }
        let waves: Vec<Separable> = self
            .waves
            .iter()
            .filter(|w| w.wavelength_m >= 3.0 * h)
            .map(|w| {
                let k = TAU / w.wavelength_m;
                let (s, c) = w.direction_rad.sin_cos();
                let (ku, kv) = (k * c, k * s);
                let (sin_u, cos_u) = (0..nu)
                    .map(|i| (ku * i as f64 * h + w.phase_rad).sin_cos())
                    .unzip();
                let (sin_v, cos_v) = (0..nv).map(|j| (kv * j as f64 * h).sin_cos()).unzip();
                Separable {
                    amplitude: w.amplitude,
                    cos_u,
                    sin_u,
                    cos_v,
                    sin_v,
                }
            })
            .collect();
        let edge = self.patch_edge_m;
        let mut data = Vec::with_capacity(nu * nv);
        let mut row = vec![0.0f64; nu];
        for j in 0..nv {
            let v = j as f64 * h;
            row.iter_mut().for_each(|x| *x = self.mean_grey);
            for w in &waves {
                let (cv, sv) = (w.amplitude * w.cos_v[j], w.amplitude * w.sin_v[j]);
                for ((x, cu), su) in row.iter_mut().zip(&w.cos_u).zip(&w.sin_u) {
                    *x += cu * cv - su * sv;
                }
            }
            for p in &self.patches {
                if v < p.v0_m - edge || v > p.v1_m + edge {
                    continue;
                }
                let wv = edge_profile(v - p.v0_m, edge) * edge_profile(p.v1_m - v, edge);
                let i0 = ((p.u0_m - edge) / h).floor().max(0.0) as usize;
                let i1 = (((p.u1_m + edge) / h).ceil() as usize).min(nu - 1);
                for i in i0..=i1 {
                    let u = i as f64 * h;
                    row[i] += p.contrast
                        * wv
                        * edge_profile(u - p.u0_m, edge)
                        * edge_profile(p.u1_m - u, edge);
                }
            }
            data.extend(
                row.iter()
                    .map(|x| (x.clamp(0.0, 255.0) * 256.0).round().min(65535.0) as u16),
            );
        }
        let texel_m = h as f32;
        let mut levels = vec![MipLevel {
            nu,
            nv,
            texel_m,
            inv_texel: 1.0 / texel_m,
            origin_m: 0.0,
            data,
        }];
        while levels.len() < 16 {
            let last = &levels[levels.len() - 1];
            if last.nu < 4 || last.nv < 4 {
                break;
            }
            let next = last.coarser();
            levels.push(next);
        }
        self.levels = levels;
    }
}

/// The whole scene: the room and its six textures.
#[derive(Debug, Clone)]
pub struct RoomScene {
    pub room: Room,
    /// Indexed by [`Face::index`].
    pub faces: Vec<FaceTexture>,
    /// The seed the textures were drawn from.
    pub seed: u64,
    /// The settings the scene was made with (its supersampling is the renderer's).
    pub config: RenderConfig,
}

impl RoomScene {
    /// The room around the trajectory bounds `[lo, hi]`, textured from `seed`.
    pub fn new(
        lo: &Vector3<f64>,
        hi: &Vector3<f64>,
        config: &RenderConfig,
        seed: u64,
    ) -> Result<RoomScene> {
        config.validate()?;
        let room = Room::around(lo, hi, config)?;
        Self::with_room(room, config, seed)
    }

    /// A given room, textured from `seed`.
    pub fn with_room(room: Room, config: &RenderConfig, seed: u64) -> Result<RoomScene> {
        config.validate()?;
        let ok = (0..3).all(|a| {
            room.lo_m[a].is_finite() && room.hi_m[a].is_finite() && room.hi_m[a] > room.lo_m[a]
        });
        if !ok {
            return Err(DataError::Config(format!(
                "render: room {:?} .. {:?} is not a finite box",
                room.lo_m, room.hi_m
            )));
        }
        let faces = Face::ALL
            .iter()
            .map(|&f| FaceTexture::generate(f, room.face_size_m(f), config, seed))
            .collect();
        Ok(RoomScene {
            room,
            faces,
            seed,
            config: config.clone(),
        })
    }

    pub fn texture(&self, face: Face) -> &FaceTexture {
        &self.faces[face.index()]
    }
}
