//! Camera images for simulated sequences (SIMULATED): an idealised renderer of a textured
//! room, so the image front-end (icd-slam's VINS-style KLT tracker) can run on a moving
//! simulated sequence end to end.
//!
//! ```sh
//! cargo run --release -p icd-data -- render --data DIR [--sequences a,b] [--seed N] [--jobs N]
//! ```
//!
//! What is rendered:
//! * the scene is a box (axis-aligned in the z-up world frame) around the sequence's ground
//!   truth: walls [`RenderConfig::wall_margin_m`] outside the trajectory's horizontal extent,
//!   the floor [`RenderConfig::floor_below_lowest_m`] below its lowest point, the ceiling
//!   [`RenderConfig::ceiling_above_highest_m`] above its highest (indoor_forward_9: a
//!   26 × 18 × 4.2 m hangar; the real UZH-FPV hangar is about 20 × 10 m);
//! * each of the six faces carries its own band-limited procedural texture in its 2-D metric
//!   coordinates ([`scene::Face`], [`scene::FaceTexture`]): a sum of plane waves (wavelengths
//!   log-stratified over 0.15–1.5 m, random directions, phases and amplitudes) plus soft-edged
//!   darker and brighter rectangles of 0.2–2.5 m, so corners exist at several scales; grey
//!   levels mostly within 30–225 (nothing clips);
//! * a frame is the box seen through the calibrated camera ([`frame`]): per pixel, `n × n`
//!   sub-pixel rays (a box filter over the pixel), each intersected with the box and sampled
//!   from a mip-mapped raster of the face's texture at the level of the ray's footprint
//!   (pre-filtering, so the far walls do not alias);
//! * by default idealised: one instant per frame, no noise, no vignetting. Opt-in
//!   ([`RenderConfig::exposure`], `icd-data render --exposure-ms E [--pixel-noise]`): motion
//!   blur by integrating sub-frame instants over the exposure along the true trajectory, and
//!   the shot and read noise of the DAVIS346's APS pixel ([`exposure`]), quantised once.
//!
//! On disk ([`sequence::render_sequence_images`]): one 8-bit gray PNG per frame of
//! `images.txt`, `img/frame_NNNNNN.png`, rendered at the frame's camera time plus the
//! calibration's `timeshift_cam_imu` (the ground-truth IMU pose, interpolated, times
//! `T_imu_cam`); `images.txt` rewritten to name them (still labelled SIMULATED, and saying the
//! images are rendered, without blur or noise); `render.json` beside `sim.json` with every
//! setting, the seed, the room and each face's texture. `features.txt` is kept: the estimator's
//! `--frontend images` tracks the images, `--frontend tracks` reads the emulated tracks.
//! Frames inside a blackout are rendered too (blackouts are applied by the estimator).
//!
//! Randomness: each face's texture comes from a ChaCha8 stream seeded with
//! `seed XOR FNV-1a(sequence name)` (as `synth`'s streams) on stream `16 + face index`, so the
//! same seed gives byte-identical images, and textures are independent of frame order and of
//! the number of threads.

use serde::{Deserialize, Serialize};

pub mod exposure;
pub mod frame;
pub mod scene;
pub mod sequence;
#[cfg(test)]
mod tests;

pub use exposure::{
    Exposure, ExposureConfig, PixelNoise, add_pixel_noise, expose_frame, subframes_needed,
};
pub use frame::{
    CameraRays, MID_GREY, accumulate_frame, finish_frame, lift_pixel, render_frame,
    render_frame_with,
};
pub use scene::{Face, FaceTexture, Patch, PlaneWave, Room, RoomScene};
pub use sequence::{RENDER_JSON, RenderSummary, render_sequence_images};

/// Settings of the room, its textures and the sampling (saved in `render.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderConfig {
    /// Seed of the textures (with the sequence name, see the module documentation).
    pub seed: u64,
    /// Walls stand this far outside the trajectory's x and y extent \[m\].
    pub wall_margin_m: f64,
    /// The floor lies this far below the trajectory's lowest point \[m\].
    pub floor_below_lowest_m: f64,
    /// The ceiling lies this far above the trajectory's highest point \[m\].
    pub ceiling_above_highest_m: f64,
    /// Plane waves per face.
    pub waves_per_face: usize,
    /// Shortest and longest wavelength \[m\] (log-stratified between them).
    pub wavelength_min_m: f64,
    pub wavelength_max_m: f64,
    /// Mean grey level of every face.
    pub mean_grey: f64,
    /// Standard deviation of the wave sum \[grey levels\].
    pub wave_std_grey: f64,
    /// Darker/brighter rectangles per m² of face (at least [`RenderConfig::min_patches_per_face`]).
    pub patches_per_m2: f64,
    pub min_patches_per_face: usize,
    /// Side lengths of the rectangles \[m\] (log-uniform between them, each side on its own).
    pub patch_size_min_m: f64,
    pub patch_size_max_m: f64,
    /// Largest grey-level offset of a rectangle (each draws ±[0.5, 1] × this).
    pub patch_contrast_grey: f64,
    /// Width of a rectangle's soft edge \[m\] (a smoothstep: the texture stays band-limited).
    pub patch_edge_m: f64,
    /// Texel of the finest raster level \[m\] (coarser on a face that would exceed
    /// [`RenderConfig::max_texels_per_face`]).
    pub texel_m: f64,
    pub max_texels_per_face: usize,
    /// Sub-pixel rays per pixel side (`n × n` rays, averaged: a box filter over the pixel).
    pub supersampling: usize,
    /// Exposure (motion blur) and pixel noise ([`exposure`]); default: the idealised render.
    pub exposure: ExposureConfig,
}

impl Default for RenderConfig {
    fn default() -> Self {
        RenderConfig {
            seed: super::DEFAULT_SEED,
            wall_margin_m: 3.0,
            floor_below_lowest_m: 0.5,
            ceiling_above_highest_m: 1.5,
            waves_per_face: 16,
            wavelength_min_m: 0.15,
            wavelength_max_m: 1.5,
            mean_grey: 128.0,
            wave_std_grey: 18.0,
            patches_per_m2: 0.25,
            min_patches_per_face: 4,
            patch_size_min_m: 0.2,
            patch_size_max_m: 2.5,
            patch_contrast_grey: 35.0,
            patch_edge_m: 0.05,
            texel_m: 0.01,
            max_texels_per_face: 8_000_000,
            supersampling: 2,
            exposure: ExposureConfig::default(),
        }
    }
}

impl RenderConfig {
    /// Rejects settings that would make the room or the sampling meaningless.
    pub fn validate(&self) -> crate::error::Result<()> {
        use crate::error::DataError;
        let positive = |x: f64, what: &str| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(DataError::Config(format!(
                    "render: {what} must be a positive number, got {x}"
                )))
            }
        };
        let non_negative = |x: f64, what: &str| {
            if x.is_finite() && x >= 0.0 {
                Ok(())
            } else {
                Err(DataError::Config(format!(
                    "render: {what} must be a finite number >= 0, got {x}"
                )))
            }
        };
        positive(self.wall_margin_m, "wall_margin_m")?;
        positive(self.floor_below_lowest_m, "floor_below_lowest_m")?;
        positive(self.ceiling_above_highest_m, "ceiling_above_highest_m")?;
        positive(self.wavelength_min_m, "wavelength_min_m")?;
        positive(self.wavelength_max_m, "wavelength_max_m")?;
        positive(self.patch_size_min_m, "patch_size_min_m")?;
        positive(self.patch_size_max_m, "patch_size_max_m")?;
        positive(self.patch_edge_m, "patch_edge_m")?;
        positive(self.texel_m, "texel_m")?;
        non_negative(self.mean_grey, "mean_grey")?;
        non_negative(self.wave_std_grey, "wave_std_grey")?;
        non_negative(self.patches_per_m2, "patches_per_m2")?;
        non_negative(self.patch_contrast_grey, "patch_contrast_grey")?;
        if self.wavelength_max_m < self.wavelength_min_m
            || self.patch_size_max_m < self.patch_size_min_m
        {
            return Err(DataError::Config(
                "render: each maximum (wavelength, patch size) must be at least its minimum".into(),
            ));
        }
        if !(1..=8).contains(&self.supersampling) {
            return Err(DataError::Config(format!(
                "render: supersampling must be 1..=8 rays per pixel side, got {}",
                self.supersampling
            )));
        }
        self.exposure.validate()?;
        if self.max_texels_per_face < 16 {
            return Err(DataError::Config(
                "render: max_texels_per_face must be at least 16".into(),
            ));
        }
        Ok(())
    }
}
