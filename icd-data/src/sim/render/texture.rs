//! Procedural surface textures (SIMULATED) with the statistics of natural images, as an exact
//! function ([`FaceTexture::value`]) and as the mip-mapped raster the renderer samples
//! ([`FaceTexture::sample`]).
//!
//! Owns [`SurfaceLook`] (what one kind of surface looks like), the texture's parts and its
//! raster. It must not know about rooms, gates or cameras (that is `scene` and `layout`).
//!
//! Texture of a surface, in grey levels, at surface coordinates `(u, v)` \[m\]:
//!
//! `clamp(mean + E(u, v) Σ_w a_w cos(k_w·(u, v) + φ_w) + Σ_p c_p S_p(u, v) + Σ_b c_b D_b(u, v), 0, 255)`,
//! then, on a tree-line wall, blended into the sky above its skyline.
//!
//! * **Waves**: wavelengths log-stratified over [`super::RenderConfig::wavelength_min_m`] …
//!   `wavelength_max_m` (several octaves), random directions and phases, Rayleigh-distributed
//!   amplitudes of equal expected power. Equal power per octave is the scale invariance of
//!   natural images, a 1/f amplitude spectrum (Field, JOSA A 4(12), 1987; van der Schaaf and
//!   van Hateren, Vision Research 36(17), 1996): each log-spaced wave stands for an annulus of
//!   the 2-D spectrum whose area grows as f², so equal power per wave is power ∝ 1/f².
//! * **Contrast envelope** `E`: a smooth field of a few long waves (unit variance); where it
//!   is below `texture_poor_below_std` the waves fade to `texture_poor_contrast` of their
//!   contrast — patches of bare wall or floor, as real surfaces have.
//! * **Rectangles** `S_p` (strong straight edges, posters and floor markings) and **blobs**
//!   `D_b` (discs: stains, bolts, leaves), each edge a smoothstep `3s² − 2s³` of width
//!   `edge_m`, so the texture stays band-limited.
//! * **Skyline** (outdoor walls): below `h(u) = height (1 + Σ ripples)` the texture, above it
//!   the uniform sky, blended over `edge_m`.
//!
//! The raster: level 0 samples that function at texel centres `u = i h`, 8.8 fixed point in
//! `u16`; waves shorter than 3 texels are left out of it (they would alias; only on a surface
//! enlarged past `max_texels_per_face`). Level `L + 1` averages 2 × 2 texels of level `L` (a
//! mip pyramid, as OpenGL's `glGenerateMipmap`). A sample is trilinear: bilinear in the two
//! levels around `log2(footprint / h)`, blended linearly.

use super::RenderConfig;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// What one kind of surface looks like (a material); every figure in grey levels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SurfaceLook {
    /// Mean grey level.
    pub mean_grey: f64,
    /// Standard deviation of the wave sum where the contrast envelope is 1.
    pub wave_std_grey: f64,
    /// Rectangles per m² (at least [`RenderConfig::min_patches_per_face`] per surface).
    pub patches_per_m2: f64,
    /// Largest grey-level offset of a rectangle (each draws ±[0.5, 1] × this).
    pub patch_contrast_grey: f64,
    /// Blobs (soft discs) per m².
    pub blobs_per_m2: f64,
    /// Largest grey-level offset of a blob (each draws ±[0.5, 1] × this).
    pub blob_contrast_grey: f64,
}

impl Default for SurfaceLook {
    fn default() -> Self {
        SurfaceLook {
            mean_grey: 128.0,
            wave_std_grey: 20.0,
            patches_per_m2: 0.2,
            patch_contrast_grey: 35.0,
            blobs_per_m2: 0.5,
            blob_contrast_grey: 40.0,
        }
    }
}

impl SurfaceLook {
    /// A uniform surface (the sky).
    pub fn uniform(grey: f64) -> Self {
        SurfaceLook {
            mean_grey: grey,
            wave_std_grey: 0.0,
            patches_per_m2: 0.0,
            patch_contrast_grey: 0.0,
            blobs_per_m2: 0.0,
            blob_contrast_grey: 0.0,
        }
    }

    fn is_uniform(&self) -> bool {
        self.wave_std_grey == 0.0 && self.patches_per_m2 == 0.0 && self.blobs_per_m2 == 0.0
    }
}

/// One plane wave of a texture.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlaneWave {
    pub wavelength_m: f64,
    /// Direction of the wave vector in the surface's `(u, v)` plane \[rad from u\].
    pub direction_rad: f64,
    pub phase_rad: f64,
    /// Peak offset \[grey levels; unitless in the contrast envelope\].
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

/// One soft-edged rectangle of a texture: `[u0, u1] × [v0, v1]` \[m\].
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
pub(crate) fn edge_profile(x: f64, edge_m: f64) -> f64 {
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

/// One soft disc of a texture.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Blob {
    pub u_m: f64,
    pub v_m: f64,
    pub radius_m: f64,
    /// Grey-level offset inside (negative: darker).
    pub contrast: f64,
}

impl Blob {
    /// `D_b(u, v)` in [0, 1]: 1 inside, a smoothstep of width `edge_m` across the rim.
    pub fn weight(&self, u: f64, v: f64, edge_m: f64) -> f64 {
        let r = (u - self.u_m).hypot(v - self.v_m);
        edge_profile(self.radius_m - r, edge_m)
    }
}

/// The top edge of a tree line: below it the texture, above it the sky.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Skyline {
    pub height_m: f64,
    /// Relative ripples of the height along `u` (`direction_rad` unused: along u).
    pub ripples: Vec<PlaneWave>,
    pub sky_grey: f64,
}

impl Skyline {
    /// The skyline's height at `u` \[m\].
    pub fn height_at(&self, u: f64) -> f64 {
        let r: f64 = self
            .ripples
            .iter()
            .map(|w| w.amplitude * (TAU / w.wavelength_m * u + w.phase_rad).cos())
            .sum();
        self.height_m * (1.0 + r)
    }
}

/// One raster level: `nu × nv` texels of `texel_m`, the first texel's centre at
/// `(origin_m, origin_m)` in surface coordinates; values in grey levels × 256.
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
    /// Bilinear sample at surface coordinates (clamped to the raster), grey levels × 256.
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

/// The texture of one surface: its exact definition and its mip-mapped raster.
#[derive(Debug, Clone)]
pub struct FaceTexture {
    /// Which surface (`x_min` … `ceiling`, `gate`, `structure`).
    pub name: String,
    pub size_m: (f64, f64),
    pub mean_grey: f64,
    pub waves: Vec<PlaneWave>,
    /// The contrast envelope's waves (unit variance) and its ramp (module docs).
    pub envelope: Vec<PlaneWave>,
    pub poor_below_std: f64,
    pub poor_contrast: f64,
    pub patches: Vec<Patch>,
    pub blobs: Vec<Blob>,
    pub edge_m: f64,
    pub skyline: Option<Skyline>,
    levels: Vec<MipLevel>,
}

/// Where a texture's random numbers come from: `seed` on `stream`.
#[derive(Debug, Clone, Copy)]
pub struct TextureStream {
    pub seed: u64,
    pub stream: u64,
}

impl FaceTexture {
    /// The contrast envelope at `(u, v)`, in `[poor_contrast, 1]`.
    pub fn envelope_at(&self, u: f64, v: f64) -> f64 {
        if self.envelope.is_empty() {
            return 1.0;
        }
        let g: f64 = self.envelope.iter().map(|w| w.value(u, v)).sum();
        self.ramp(g)
    }

    #[inline]
    fn ramp(&self, g: f64) -> f64 {
        // Over one standard deviation of the field, from the poor contrast up to full.
        let s = edge_profile(g - self.poor_below_std, 1.0);
        self.poor_contrast + (1.0 - self.poor_contrast) * s
    }

    /// The exact texture at surface coordinates `(u, v)` \[grey levels, 0–255\].
    pub fn value(&self, u: f64, v: f64) -> f64 {
        let waves: f64 = self.waves.iter().map(|w| w.value(u, v)).sum();
        let patches: f64 = self
            .patches
            .iter()
            .map(|p| p.contrast * p.weight(u, v, self.edge_m))
            .sum();
        let blobs: f64 = self
            .blobs
            .iter()
            .map(|b| b.contrast * b.weight(u, v, self.edge_m))
            .sum();
        let ground =
            (self.mean_grey + self.envelope_at(u, v) * waves + patches + blobs).clamp(0.0, 255.0);
        match &self.skyline {
            Some(s) => {
                let below = edge_profile(s.height_at(u) - v, self.edge_m);
                below * ground + (1.0 - below) * s.sky_grey
            }
            None => ground,
        }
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

    /// Draws a surface's texture (`look`, the shared shape settings of `config`) and
    /// rasterises it. `skyline_height_m`: a tree-line wall whose sky starts there.
    pub fn generate(
        name: &str,
        size_m: (f64, f64),
        look: &SurfaceLook,
        config: &RenderConfig,
        rng_source: TextureStream,
        skyline_height_m: Option<f64>,
    ) -> FaceTexture {
        let mut rng = ChaCha8Rng::seed_from_u64(rng_source.seed);
        rng.set_stream(rng_source.stream);
        let waves = draw_waves(
            &mut rng,
            config.waves_per_face,
            (config.wavelength_min_m, config.wavelength_max_m),
            look.wave_std_grey,
        );
        let envelope = draw_waves(
            &mut rng,
            config.envelope_waves,
            (
                config.envelope_wavelength_min_m,
                config.envelope_wavelength_max_m,
            ),
            1.0,
        );
        let area = size_m.0 * size_m.1;
        let count = |density: f64, min: usize| {
            ((area * density).round() as usize)
                .max(if density > 0.0 { min } else { 0 })
                .min(100_000)
        };
        let n_patches = count(look.patches_per_m2, config.min_patches_per_face);
        let (s0, s1) = (config.patch_size_min_m.ln(), config.patch_size_max_m.ln());
        let patches = (0..n_patches)
            .map(|_| {
                let mut side = |extent: f64| -> (f64, f64) {
                    let len = rng.random_range(s0..=s1).exp().min(extent);
                    let start = rng.random_range(0.0..=(extent - len));
                    (start, start + len)
                };
                let (u0_m, u1_m) = side(size_m.0);
                let (v0_m, v1_m) = side(size_m.1);
                Patch {
                    u0_m,
                    u1_m,
                    v0_m,
                    v1_m,
                    contrast: signed(&mut rng, look.patch_contrast_grey),
                }
            })
            .collect();
        let n_blobs = count(look.blobs_per_m2, 0);
        let (r0, r1) = (config.blob_radius_min_m.ln(), config.blob_radius_max_m.ln());
        let blobs = (0..n_blobs)
            .map(|_| Blob {
                u_m: rng.random_range(0.0..=size_m.0),
                v_m: rng.random_range(0.0..=size_m.1),
                radius_m: rng.random_range(r0..=r1).exp(),
                contrast: signed(&mut rng, look.blob_contrast_grey),
            })
            .collect();
        let skyline = skyline_height_m.map(|height_m| Skyline {
            height_m,
            ripples: (0..6)
                .map(|i| PlaneWave {
                    // Tree crowns of 2–30 m, log-spaced; ±8 % of the height each.
                    wavelength_m: 2.0 * 15f64.powf((i as f64 + rng.random::<f64>()) / 6.0),
                    direction_rad: 0.0,
                    phase_rad: rng.random_range(0.0..TAU),
                    amplitude: rng.random_range(0.03..0.08),
                })
                .collect(),
            sky_grey: config.sky_grey,
        });
        let mut texture = FaceTexture {
            name: name.to_string(),
            size_m,
            mean_grey: look.mean_grey,
            waves,
            envelope,
            poor_below_std: config.texture_poor_below_std,
            poor_contrast: config.texture_poor_contrast,
            patches,
            blobs,
            edge_m: config.edge_m,
            skyline,
            levels: Vec::new(),
        };
        let max_texels = if look.is_uniform() && skyline_height_m.is_none() {
            16
        } else {
            config.max_texels_per_face
        };
        texture.rasterise(config.texel_m, max_texels);
        texture
    }

    /// Level 0 from the exact function (waves separably: `cos(a + b) = cos a cos b −
    /// sin a sin b` with `a` along a row and `b` along a column, so no trigonometry per
    /// texel), then the pyramid.
    fn rasterise(&mut self, texel_m: f64, max_texels: usize) {
        let (su, sv) = self.size_m;
        let h = texel_m.max((su * sv / max_texels as f64).sqrt() * 1.001);
        let nu = ((su / h).ceil() as usize + 2).max(2);
        let nv = ((sv / h).ceil() as usize + 2).max(2);
        let waves: Vec<Separable> = self
            .waves
            .iter()
            .filter(|w| w.wavelength_m >= 3.0 * h)
            .map(|w| Separable::new(w, h, nu, nv))
            .collect();
        let envelope: Vec<Separable> = self
            .envelope
            .iter()
            .map(|w| Separable::new(w, h, nu, nv))
            .collect();
        let skyline: Option<Vec<f64>> = self
            .skyline
            .as_ref()
            .map(|s| (0..nu).map(|i| s.height_at(i as f64 * h)).collect());
        let edge = self.edge_m;
        let mut data = Vec::with_capacity(nu * nv);
        let mut row = vec![0.0f64; nu];
        let mut env = vec![0.0f64; nu];
        for j in 0..nv {
            let v = j as f64 * h;
            row.iter_mut().for_each(|x| *x = 0.0);
            for w in &waves {
                w.add_row(j, &mut row);
            }
            if !envelope.is_empty() {
                env.iter_mut().for_each(|x| *x = 0.0);
                for w in &envelope {
                    w.add_row(j, &mut env);
                }
                for (x, g) in row.iter_mut().zip(&env) {
                    *x *= self.ramp(*g);
                }
            }
            row.iter_mut().for_each(|x| *x += self.mean_grey);
            for p in &self.patches {
                if v < p.v0_m - edge || v > p.v1_m + edge {
                    continue;
                }
                let wv = edge_profile(v - p.v0_m, edge) * edge_profile(p.v1_m - v, edge);
                let (i0, i1) = texel_range(p.u0_m - edge, p.u1_m + edge, h, nu);
                for (i, x) in row.iter_mut().enumerate().take(i1 + 1).skip(i0) {
                    let u = i as f64 * h;
                    *x += p.contrast
                        * wv
                        * edge_profile(u - p.u0_m, edge)
                        * edge_profile(p.u1_m - u, edge);
                }
            }
            for b in &self.blobs {
                let reach = b.radius_m + edge;
                if (v - b.v_m).abs() > reach {
                    continue;
                }
                let (i0, i1) = texel_range(b.u_m - reach, b.u_m + reach, h, nu);
                for (i, x) in row.iter_mut().enumerate().take(i1 + 1).skip(i0) {
                    *x += b.contrast * b.weight(i as f64 * h, v, edge);
                }
            }
            row.iter_mut().for_each(|x| *x = x.clamp(0.0, 255.0));
            if let (Some(line), Some(s)) = (&skyline, &self.skyline) {
                for (x, top) in row.iter_mut().zip(line) {
                    let below = edge_profile(top - v, edge);
                    *x = below * *x + (1.0 - below) * s.sky_grey;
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

/// `n` waves log-stratified over `band` \[m\] with Rayleigh amplitudes of equal expected
/// power, scaled so the sum has standard deviation `std` (module docs).
fn draw_waves(rng: &mut ChaCha8Rng, n: usize, band: (f64, f64), std: f64) -> Vec<PlaneWave> {
    let (l0, l1) = (band.0.ln(), band.1.ln());
    let mut waves: Vec<PlaneWave> = (0..n)
        .map(|i| {
            // Stratified in log-wavelength: every octave of the band is represented.
            let s: f64 = (i as f64 + rng.random::<f64>()) / n as f64;
            // Rayleigh(1): the amplitude of a Gaussian process's Fourier component.
            let e: f64 = rng.random_range(f64::EPSILON..1.0);
            PlaneWave {
                wavelength_m: (l0 + s * (l1 - l0)).exp(),
                direction_rad: rng.random_range(0.0..TAU),
                phase_rad: rng.random_range(0.0..TAU),
                amplitude: (-2.0 * e.ln()).sqrt(),
            }
        })
        .collect();
    // The sum of waves with independent phases has variance Σ a²/2.
    let var: f64 = waves.iter().map(|w| w.amplitude * w.amplitude / 2.0).sum();
    let scale = if var > 0.0 { std / var.sqrt() } else { 0.0 };
    waves.iter_mut().for_each(|w| w.amplitude *= scale);
    waves
}

/// `±[0.5, 1] × magnitude`, either sign equally likely.
fn signed(rng: &mut ChaCha8Rng, magnitude: f64) -> f64 {
    let m = rng.random_range(0.5..=1.0) * magnitude;
    if rng.random::<bool>() { m } else { -m }
}

/// Texel indices `i` with `i h` in `[a, b]`, clamped to the raster.
fn texel_range(a: f64, b: f64, h: f64, nu: usize) -> (usize, usize) {
    let i0 = (a / h).floor().max(0.0) as usize;
    let i1 = ((b / h).ceil().max(0.0) as usize).min(nu - 1);
    (i0, i1)
}

/// One wave precomputed along a raster's rows and columns.
struct Separable {
    amplitude: f64,
    cos_u: Vec<f64>,
    sin_u: Vec<f64>,
    cos_v: Vec<f64>,
    sin_v: Vec<f64>,
}

impl Separable {
    fn new(w: &PlaneWave, h: f64, nu: usize, nv: usize) -> Self {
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
    }

    /// Adds the wave along row `j`.
    #[inline]
    fn add_row(&self, j: usize, row: &mut [f64]) {
        let (cv, sv) = (
            self.amplitude * self.cos_v[j],
            self.amplitude * self.sin_v[j],
        );
        for ((x, cu), su) in row.iter_mut().zip(&self.cos_u).zip(&self.sin_u) {
            *x += cu * cv - su * sv;
        }
    }
}
