//! Camera images for simulated sequences (SIMULATED): a renderer of the simulator's landmark
//! map made visible, with the image formation of the DAVIS346 (motion blur over the exposure,
//! shot and read noise, 8-bit quantisation), so the image front-end (icd-slam's VINS-style KLT
//! tracker) runs on a moving simulated sequence end to end and blur decides what it can track.
//!
//! ```sh
//! cargo run --release -p icd-data -- render --data DIR [--sequences a,b] [--exposure-ms E]
//!     [--no-pixel-noise | --ideal] [--seed N] [--jobs N]
//! ```
//!
//! What is rendered ([`layout`], [`scene`], [`texture`]):
//! * the room of the landmark map `synth` drew the emulated tracks from (its `camera.map`
//!   settings in `sim.json`): indoors the hangar's floor, walls and ceiling; outdoors the
//!   ground, the tree line with the sky above it, and the map's poles and trees as boxes;
//! * racing gates the trajectory flies through (square frames on posts, placed from the
//!   ground truth so no pose touches them);
//! * procedural textures with natural-image statistics: a 1/f amplitude spectrum over 6.6
//!   octaves, a contrast envelope that leaves texture-poor areas, rectangles (strong edges)
//!   and blobs, mip-mapped so distant surfaces do not alias;
//! * a frame is the scene seen through the calibrated camera ([`frame`]): per pixel `n × n`
//!   sub-pixel rays (a box filter over the pixel), each meeting the room or a solid and
//!   sampling its texture pre-filtered to the ray's footprint;
//! * image formation ([`exposure`]): the shutter open for the simulator's exposure (8 ms
//!   indoors, 2 ms outdoors, from `sim.json` with its source; `--exposure-ms` overrides),
//!   integrated over sub-frame instants along the true trajectory; the DAVIS346 APS pixel's
//!   shot and read noise; optional vignetting; quantised once. `--ideal` is one instant and no
//!   noise (the images of the front-end's first tests).
//!
//! On disk ([`sequence::render_sequence_images`]): one 8-bit gray PNG per frame of
//! `images.txt`, `img/frame_NNNNNN.png`, rendered at the frame's camera time plus the
//! calibration's `timeshift_cam_imu` (the ground-truth IMU pose, interpolated, times
//! `T_imu_cam`); `images.txt` rewritten to name them (still labelled SIMULATED, and saying how
//! the images were formed); `render.json` beside `sim.json` with every setting, the exposure's
//! source, the seed, the layout and each surface's texture. `features.txt` is kept: the
//! estimator's `--frontend images` tracks the images, `--frontend tracks` reads the emulated
//! tracks. Frames inside a blackout are rendered too (blackouts are applied by the estimator).
//!
//! Randomness: ChaCha8 streams seeded with `seed XOR FNV-1a(sequence name)` (as `synth`'s
//! streams): `16 + face index` for the room's textures, `24 + solid kind` for the solids',
//! 40 for the outdoor structures, `32 + frame index` for the pixel noise; so the same seed gives
//! byte-identical images, independent of frame order and of the number of threads.

use crate::sim::camera::LandmarkMapConfig;
use serde::{Deserialize, Serialize};

pub mod exposure;
pub mod frame;
pub mod layout;
pub mod scene;
#[cfg(test)]
mod scene_tests;
pub mod sequence;
#[cfg(test)]
mod tests;
pub mod texture;

pub use exposure::{
    Exposure, ExposureConfig, PixelNoise, add_pixel_noise, expose_frame, subframes_needed,
};
pub use frame::{
    CameraRays, MID_GREY, RaySelection, accumulate_frame, accumulate_frame_with, finish_frame,
    lift_pixel, render_frame, render_frame_with,
};
pub use scene::{Face, Room, RoomScene, SceneLayout, Solid, SolidKind};
pub use sequence::{
    RENDER_JSON, RenderSummary, read_render_config, render_sequence_images, scene_for_sequence,
};
pub use texture::{Blob, FaceTexture, Patch, PlaneWave, SurfaceLook};

/// Settings of the scene, its textures and the sampling (saved in `render.json`). Sources of
/// the figures: see each field; the textures' numbers are choices of a plausible look (grey
/// levels of an 8-bit frame), not measurements.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderConfig {
    /// Seed of the textures (with the sequence name, see the module documentation).
    pub seed: u64,
    /// The landmark map's geometry; `None` = the sequence's `sim.json` (`config.camera.map`),
    /// so the rendered room is the room the emulated tracks were drawn from.
    pub map: Option<LandmarkMapConfig>,
    /// Outdoors: the sky (the room's ceiling) this far above the ground \[m\].
    pub sky_height_m: f64,
    /// Grey level of the sky (uniform: a bright overcast sky has no texture).
    pub sky_grey: f64,
    /// Racing gates per sequence ([`layout`]); 0 = none.
    pub gates: usize,
    /// Inner side of a gate's square opening \[m\] (MultiGP-style racing gates are 5 ft,
    /// 1.52 m).
    pub gate_opening_m: f64,
    /// Square cross-section of a gate's bars and posts \[m\].
    pub gate_bar_m: f64,
    /// A gate is placed only where the trajectory never comes closer to a bar \[m\].
    pub gate_clearance_m: f64,
    /// Plane waves per surface, log-stratified over the band below.
    pub waves_per_face: usize,
    /// Shortest and longest wavelength of the waves \[m\] (0.06–6 m: 6.6 octaves).
    pub wavelength_min_m: f64,
    pub wavelength_max_m: f64,
    /// Waves of the contrast envelope and their band \[m\] (texture-rich and texture-poor
    /// areas metres across).
    pub envelope_waves: usize,
    pub envelope_wavelength_min_m: f64,
    pub envelope_wavelength_max_m: f64,
    /// Where the envelope field (unit variance) is below this, the waves fade to
    /// `texture_poor_contrast` of their contrast (−0.5: about 30 % of each surface).
    pub texture_poor_below_std: f64,
    pub texture_poor_contrast: f64,
    /// At least this many rectangles per textured surface.
    pub min_patches_per_face: usize,
    /// Side lengths of the rectangles \[m\] (log-uniform between them, each side on its own).
    pub patch_size_min_m: f64,
    pub patch_size_max_m: f64,
    /// Radii of the blobs \[m\] (log-uniform).
    pub blob_radius_min_m: f64,
    pub blob_radius_max_m: f64,
    /// Width of every soft edge (rectangles, blobs, skyline) \[m\]: the texture stays
    /// band-limited.
    pub edge_m: f64,
    /// How each kind of surface looks.
    pub hangar: SurfaceLook,
    pub ground: SurfaceLook,
    pub treeline: SurfaceLook,
    pub gate: SurfaceLook,
    pub structure: SurfaceLook,
    /// Texel of the finest raster level \[m\] (coarser on a face that would exceed
    /// [`RenderConfig::max_texels_per_face`]).
    pub texel_m: f64,
    pub max_texels_per_face: usize,
    /// Sub-pixel rays per pixel side (`n × n` rays, averaged: a box filter over the pixel).
    pub supersampling: usize,
    /// Exposure (motion blur) and pixel noise ([`exposure`]).
    pub exposure: ExposureConfig,
    /// Optional vignetting: gain `cos^k θ` of the ray's angle θ from the optical axis (k = 4
    /// is a thin lens's natural fall-off; the DAVIS346 lens's is not published); `None` = off.
    pub vignetting_exponent: Option<f64>,
}

impl Default for RenderConfig {
    fn default() -> Self {
        RenderConfig {
            seed: super::DEFAULT_SEED,
            map: None,
            sky_height_m: 60.0,
            sky_grey: 215.0,
            gates: 4,
            gate_opening_m: 1.52,
            gate_bar_m: 0.1,
            gate_clearance_m: 0.3,
            waves_per_face: 40,
            wavelength_min_m: 0.06,
            wavelength_max_m: 6.0,
            envelope_waves: 6,
            envelope_wavelength_min_m: 3.0,
            envelope_wavelength_max_m: 15.0,
            texture_poor_below_std: -0.5,
            texture_poor_contrast: 0.15,
            min_patches_per_face: 4,
            patch_size_min_m: 0.2,
            patch_size_max_m: 2.5,
            blob_radius_min_m: 0.03,
            blob_radius_max_m: 0.3,
            edge_m: 0.05,
            hangar: SurfaceLook::default(),
            ground: SurfaceLook {
                mean_grey: 105.0,
                wave_std_grey: 22.0,
                patches_per_m2: 0.05,
                patch_contrast_grey: 25.0,
                blobs_per_m2: 1.0,
                blob_contrast_grey: 35.0,
            },
            treeline: SurfaceLook {
                mean_grey: 75.0,
                wave_std_grey: 25.0,
                patches_per_m2: 0.0,
                patch_contrast_grey: 0.0,
                blobs_per_m2: 0.3,
                blob_contrast_grey: 30.0,
            },
            gate: SurfaceLook {
                mean_grey: 150.0,
                wave_std_grey: 20.0,
                patches_per_m2: 3.0,
                patch_contrast_grey: 70.0,
                blobs_per_m2: 0.0,
                blob_contrast_grey: 0.0,
            },
            structure: SurfaceLook {
                mean_grey: 85.0,
                wave_std_grey: 20.0,
                patches_per_m2: 0.3,
                patch_contrast_grey: 30.0,
                blobs_per_m2: 0.5,
                blob_contrast_grey: 30.0,
            },
            texel_m: 0.01,
            max_texels_per_face: 8_000_000,
            supersampling: 2,
            exposure: ExposureConfig::default(),
            vignetting_exponent: None,
        }
    }
}

impl RenderConfig {
    /// Rejects settings that would make the scene or the sampling meaningless.
    pub fn validate(&self) -> crate::error::Result<()> {
        use crate::error::DataError;
        let bad = |m: String| Err(DataError::Config(format!("render: {m}")));
        let positive = |x: f64, what: &str| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                bad(format!("{what} must be a positive number, got {x}"))
            }
        };
        let finite = |x: f64, what: &str| {
            if x.is_finite() {
                Ok(())
            } else {
                bad(format!("{what} must be a finite number, got {x}"))
            }
        };
        for (x, what) in [
            (self.sky_height_m, "sky_height_m"),
            (self.gate_opening_m, "gate_opening_m"),
            (self.gate_bar_m, "gate_bar_m"),
            (self.wavelength_min_m, "wavelength_min_m"),
            (self.wavelength_max_m, "wavelength_max_m"),
            (self.envelope_wavelength_min_m, "envelope_wavelength_min_m"),
            (self.envelope_wavelength_max_m, "envelope_wavelength_max_m"),
            (self.patch_size_min_m, "patch_size_min_m"),
            (self.patch_size_max_m, "patch_size_max_m"),
            (self.blob_radius_min_m, "blob_radius_min_m"),
            (self.blob_radius_max_m, "blob_radius_max_m"),
            (self.edge_m, "edge_m"),
            (self.texel_m, "texel_m"),
        ] {
            positive(x, what)?;
        }
        for (x, what) in [
            (self.sky_grey, "sky_grey"),
            (self.gate_clearance_m, "gate_clearance_m"),
            (self.texture_poor_below_std, "texture_poor_below_std"),
            (self.texture_poor_contrast, "texture_poor_contrast"),
        ] {
            finite(x, what)?;
        }
        for (look, name) in [
            (&self.hangar, "hangar"),
            (&self.ground, "ground"),
            (&self.treeline, "treeline"),
            (&self.gate, "gate"),
            (&self.structure, "structure"),
        ] {
            let all = [
                look.mean_grey,
                look.wave_std_grey,
                look.patches_per_m2,
                look.patch_contrast_grey,
                look.blobs_per_m2,
                look.blob_contrast_grey,
            ];
            if !all.iter().all(|x| x.is_finite() && *x >= 0.0) {
                return bad(format!(
                    "every figure of the {name} look must be a finite number >= 0, got {look:?}"
                ));
            }
        }
        if self.wavelength_max_m < self.wavelength_min_m
            || self.envelope_wavelength_max_m < self.envelope_wavelength_min_m
            || self.patch_size_max_m < self.patch_size_min_m
            || self.blob_radius_max_m < self.blob_radius_min_m
        {
            return bad(
                "each maximum (wavelength, patch size, blob radius) must be at least its minimum"
                    .into(),
            );
        }
        if !(0.0..=1.0).contains(&self.texture_poor_contrast) {
            return bad(format!(
                "texture_poor_contrast must be in [0, 1], got {}",
                self.texture_poor_contrast
            ));
        }
        if !(1..=8).contains(&self.supersampling) {
            return bad(format!(
                "supersampling must be 1..=8 rays per pixel side, got {}",
                self.supersampling
            ));
        }
        if self.gates > 64 {
            return bad(format!("gates must be at most 64, got {}", self.gates));
        }
        if let Some(k) = self.vignetting_exponent
            && !(k.is_finite() && k >= 0.0)
        {
            return bad(format!("vignetting_exponent must be >= 0, got {k}"));
        }
        self.exposure.validate()?;
        if self.max_texels_per_face < 16 {
            return bad("max_texels_per_face must be at least 16".into());
        }
        Ok(())
    }
}
