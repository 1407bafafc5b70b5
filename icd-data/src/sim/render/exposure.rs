//! Image formation over an exposure (SIMULATED): motion blur by integrating sub-frame renders
//! along the true trajectory, and the shot and read noise of an APS pixel.
//!
//! Owns [`ExposureConfig`], [`PixelNoise`], the sub-frame count ([`subframes_needed`]), the
//! exposure integral ([`expose_frame`]) and the noise ([`add_pixel_noise`]). It must not read
//! files or decide when frames are taken (that is `sequence`).
//!
//! Blur: the shutter is open over `[t − e/2, t + e/2]` around the frame's time `t` (the
//! frame's timestamp is taken as mid-exposure), and the image is the mean of `n` instants at
//! the midpoints of `n` equal sub-intervals. `n` is chosen per frame so that no scene point
//! moves more than `blur_step_px` between two instants: a rotation by `θ` moves a point by at
//! most `θ / δ_min` pixels (`δ_min` = the smallest angle a pixel spans), a translation by `Δp`
//! at most `|Δp| / d_min / δ_min` with `d_min` the camera's distance to the nearest surface
//! (room face or solid). With more than one instant, instant `k` traces only sub-pixel ray
//! `k mod n²` of each pixel and `n` is rounded up to a multiple of `n²`: a stratified Monte
//! Carlo integral over the pixel's area and the exposure together, `n²` times cheaper than
//! tracing every ray at every instant. At exposure 0 (or a motion under one step) the frame is
//! the single instant `t` with all rays, bit for bit the idealised render.
//!
//! Noise (optional): the accumulated grey level `g` (0–255 = 0 to the full well) becomes
//! `N_e = g/255·FW` electrons; shot noise `√N_e` (the Gaussian limit of Poisson, exact enough
//! above a few electrons) and read noise `σ_r` are added, and the sum scaled back and
//! quantised once to 8 bits.

use super::frame::{CameraRays, RaySelection, accumulate_frame, accumulate_frame_with};
use super::scene::RoomScene;
use nalgebra::Isometry3;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// The shot and read noise of a pixel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PixelNoise {
    /// Electrons at grey level 255 (the full well the 8-bit range spans).
    pub full_well_e: f64,
    /// Read noise \[e⁻ rms\].
    pub read_noise_e: f64,
}

impl PixelNoise {
    /// The DAVIS346 APS: 55 dB dynamic range (iniVation DAVIS346 specifications), taken as
    /// `FW / σ_r` with an assumed full well of 10 000 e⁻ (a typical 18.5-µm APS pixel; the
    /// datasheet gives the ratio, not the two), so σ_r = 10 000 / 10^(55/20) ≈ 17.8 e⁻.
    pub fn davis346() -> Self {
        let full_well_e = 10_000.0;
        PixelNoise {
            full_well_e,
            read_noise_e: full_well_e / 10f64.powf(55.0 / 20.0),
        }
    }
}

/// How a frame is exposed (part of `RenderConfig`; saved in `render.json`). The default is
/// physical: the simulator's exposure time and the DAVIS346's pixel noise; exposure 0 and no
/// noise is the idealised render.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExposureConfig {
    /// Exposure time \[s\]; 0 = one instant (no blur); `None` = the simulator's for the
    /// sequence's environment (`sim.json`: `config.camera.exposure_indoor_s` /
    /// `exposure_outdoor_s`, with their source), resolved when the sequence is rendered.
    pub exposure_s: Option<f64>,
    /// Largest image motion between two sub-frame instants \[px\] (the blur streak is a
    /// continuous smear when this is below a pixel).
    pub blur_step_px: f64,
    /// Most sub-frame instants per frame (a frame whose motion would need more is rendered
    /// with this many, and counted in `render.json`).
    pub max_subframes: usize,
    /// Shot and read noise; `None` = noise-free. Default: the DAVIS346's.
    pub noise: Option<PixelNoise>,
}

impl Default for ExposureConfig {
    fn default() -> Self {
        ExposureConfig {
            exposure_s: None,
            blur_step_px: 0.5,
            max_subframes: 64,
            noise: Some(PixelNoise::davis346()),
        }
    }
}

impl ExposureConfig {
    /// Rejects settings without meaning (negative exposure, no sub-frames, a noise model
    /// without a full well).
    pub fn validate(&self) -> crate::error::Result<()> {
        use crate::error::DataError;
        let bad = |m: String| Err(DataError::Config(format!("render: {m}")));
        if let Some(e) = self.exposure_s
            && !(e.is_finite() && e >= 0.0)
        {
            return bad(format!("exposure_s must be >= 0, got {e}"));
        }
        if !(self.blur_step_px.is_finite() && self.blur_step_px > 0.0) {
            return bad(format!(
                "blur_step_px must be > 0, got {}",
                self.blur_step_px
            ));
        }
        if !(1..=1024).contains(&self.max_subframes) {
            return bad(format!(
                "max_subframes must be 1..=1024, got {}",
                self.max_subframes
            ));
        }
        if let Some(n) = self.noise
            && !(n.full_well_e.is_finite()
                && n.full_well_e > 0.0
                && n.read_noise_e.is_finite()
                && n.read_noise_e >= 0.0)
        {
            return bad(format!(
                "noise needs full_well_e > 0 and read_noise_e >= 0, got {} / {}",
                n.full_well_e, n.read_noise_e
            ));
        }
        Ok(())
    }
}

/// Sub-frame instants an exposure from pose `a` to pose `b` needs (module docs): the bound on
/// the image motion between the two poses over `blur_step_px`, rounded up, at least 1 (not
/// capped: [`expose_frame`] caps it at `max_subframes`). The bound reads the exposure's two end poses only:
/// over the 2–20 ms of an exposure the motion is close to uniform.
pub fn subframes_needed(
    rays: &CameraRays,
    scene: &RoomScene,
    a: &Isometry3<f64>,
    b: &Isometry3<f64>,
    blur_step_px: f64,
) -> usize {
    let rotation = a.rotation.angle_to(&b.rotation);
    let d = scene
        .clearance_m(&a.translation.vector)
        .min(scene.clearance_m(&b.translation.vector));
    let shift = (b.translation.vector - a.translation.vector).norm();
    let translation = if d.is_finite() && d > 0.0 {
        shift / d
    } else {
        0.0
    };
    let motion_px = (rotation + translation) / rays.min_pixel_angle_rad();
    let n = (motion_px / blur_step_px).ceil();
    if n.is_finite() {
        (n as usize).max(1)
    } else {
        usize::MAX
    }
}

/// What exposing one frame did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exposure {
    pub subframes: usize,
    /// The motion bound asked for more than `max_subframes` instants.
    pub capped: bool,
    /// Every instant had the camera inside the room.
    pub inside_room: bool,
}

/// Adds the frame exposed around `t_s` into `acc` (which must be zero or hold what the caller
/// wants added to): `pose_at(t)` gives `T_world_cam` at any time of the exposure. At exposure 0
/// (or `None`: not resolved), exactly [`accumulate_frame`] at `t_s` with weight 1.
pub fn expose_frame(
    scene: &RoomScene,
    rays: &CameraRays,
    pose_at: &dyn Fn(f64) -> Isometry3<f64>,
    t_s: f64,
    config: &ExposureConfig,
    acc: &mut [f32],
) -> Exposure {
    let exposure_s = config.exposure_s.unwrap_or(0.0);
    if exposure_s <= 0.0 {
        let inside = accumulate_frame(scene, rays, &pose_at(t_s), 1.0, acc);
        return Exposure {
            subframes: 1,
            capped: false,
            inside_room: inside,
        };
    }
    let (t0, t1) = (t_s - 0.5 * exposure_s, t_s + 0.5 * exposure_s);
    let wanted = subframes_needed(rays, scene, &pose_at(t0), &pose_at(t1), config.blur_step_px);
    let capped = wanted.min(config.max_subframes);
    let mut inside = true;
    let n = if capped <= 1 {
        inside &= accumulate_frame(scene, rays, &pose_at(t_s), 1.0, acc);
        1
    } else {
        // Each instant traces one of the pixel's n² rays in turn, and the count is a multiple
        // of n², so every sub-pixel position has the same weight.
        let n2 = rays.supersampling() * rays.supersampling();
        let n = capped.div_ceil(n2) * n2;
        let weight = 1.0 / n as f32;
        for k in 0..n {
            let t = t0 + (k as f64 + 0.5) / n as f64 * (t1 - t0);
            let which = RaySelection::One(k);
            inside &= accumulate_frame_with(scene, rays, &pose_at(t), weight, which, acc);
        }
        n
    };
    Exposure {
        subframes: n,
        capped: wanted > n,
        inside_room: inside,
    }
}

/// Shot and read noise on an accumulated frame (module docs), in place.
pub fn add_pixel_noise(acc: &mut [f32], noise: &PixelNoise, rng: &mut ChaCha8Rng) {
    let to_e = noise.full_well_e / 255.0;
    for g in acc.iter_mut() {
        let e = (f64::from(*g) * to_e).max(0.0);
        let shot: f64 = StandardNormal.sample(rng);
        let read: f64 = StandardNormal.sample(rng);
        let noisy = e + e.sqrt() * shot + noise.read_noise_e * read;
        *g = (noisy / to_e) as f32;
    }
}
