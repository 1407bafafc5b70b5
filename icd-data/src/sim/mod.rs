//! The simulator: trajectories (built-in racing laps or splines fitted to real ground truth),
//! the IMU and camera sensor models, and `synth`, which writes UZH-FPV-layout directories.
//! Everything it writes is labelled simulated: [`crate::formats::SIMULATED_BANNER`] is the
//! first line of every text file, and each sequence has a `sim.json` with `"simulated": true`,
//! every parameter, its source, the seed and the trajectory source.
//!
//! ```sh
//! cargo run --release -p icd-data -- synth --out DIR                       # built-in laps
//! cargo run --release -p icd-data -- synth --out DIR --trajectories ../shared/data/uzh-fpv-gt
//! #   [--seed N] [--ideal] [--config sim.toml] [--sequences a,b] [--blackout 10:15]
//! #   [--degradation K] [--jobs N]
//! cargo run --release -p icd-data -- render --data DIR [--sequences a,b] [--seed N]  # camera images
//! ```
//!
//! Files per sequence (see [`synth`]): `imu.txt` (1000 Hz), `groundtruth.txt` (500 Hz, v3),
//! `groundtruth_state.txt` (true velocity and IMU biases), `images.txt` (frame times; no image
//! files exist until `render` draws them, see [`render`]), `features.txt` (VINS front-end
//! tracks), `calibration.json` (camera; `imu`: the Kalibr figures shipped with UZH-FPV, what
//! a user of the real data configures; `imu_sensor_model`: the simulated sensor's own noise,
//! derived term by term, [`imu_model::sensor_noise`]), `sim.json`; and
//! `DIR/normalization.json` (training-window statistics of the paper split).
//!
//! Frames and conventions:
//! * world z up; the accelerometer reads +g at rest; orientation = `R_world_body`;
//! * body = IMU frame, x forward, y left, z up at hover, the frame of the published v3 ground
//!   truth (Snapdragon IMU), so real ground truth drives the simulator unchanged;
//! * camera: Davis 346×260 equidistant, mounted looking along body x (`forward`) or pitched
//!   45° down (`_45` sequences; measured from the real Davis-frame ground truth), with the
//!   Kalibr Davis lever arm; `calibration.json` stores `T_imu_cam`;
//! * each sequence spans exactly its real duration: IMU at `t0 + k/1000` through
//!   `t0 + duration`, ground truth at `t0 + k/500`, frames at `t0 + k/30`.
//!
//! What the built-in laps model, and from what (values in `sim.json`, each with its source):
//! * linear rotor drag, `a = −g e_z + c R e_z − R D Rᵀ v` with attitude and thrust from the
//!   flatness result with drag (Faessler et al., RA-L 2018, §IV), D identified by least squares
//!   on the real ground truth (`icd-data identify-drag`): indoor d_x 0.252 (R² 0.77), d_y 0.383
//!   (R² 0.78) 1/s, outdoor 0.372 (R² 0.86) / 0.315 (R² 0.95); d_z = 0 (not identifiable:
//!   the collective thrust along z is unknown);
//! * lap-to-lap variation (shape and pace) sized to the successive-lap spread of the real lap
//!   flights at matched phase (`icd-data identify-laps`), and a heading that leads the course
//!   as the real pilots' does.
//!
//! Ground-truth-driven datasets (`--trajectories`) need neither: the real motion carries its
//! own drag and lap variation.
//!
//! Modules: [`trajectory`] (the kinematic interface), [`racing`] (built-in laps, differential
//! flatness with rotor drag, lap variation), [`identify`] (drag and lap-spread measurement on
//! real ground truth and on simulated datasets), [`spline`] (C² position and SO(3) cumulative B-splines fitted to ground truth),
//! [`imu_model`], [`camera`] (projection, landmark map, tracker emulation), [`synth`],
//! [`render`] (camera images of a textured room for a simulated sequence), [`cli`].

// `!(x > 0.0)` is deliberate throughout: it also rejects NaN, which `x <= 0.0` would let pass.
// Index loops mirror the formulas (basis index j of control i + j) and read better than zips.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

pub mod camera;
pub mod cli;
pub mod identify;
pub mod imu_model;
pub mod racing;
pub mod render;
pub mod spline;
pub mod synth;
pub mod trajectory;

pub use synth::{
    DEFAULT_SEED, NORMALIZATION_FILE, Sensors, SequenceIdentity, SimConfig, SimRun, SynthOptions,
    SynthSummary, TrajectorySource, synthesize,
};

/// Writes the embedded default dataset (built-in laps, [`DEFAULT_SEED`], documented sensor
/// model, all 16 sequences, `normalization.json`) to `dir`: what `icd-train` runs when no
/// dataset exists. Same as `icd-data synth --out DIR`.
pub fn synthesize_default(dir: &std::path::Path) -> crate::error::Result<SynthSummary> {
    synthesize(dir, &SynthOptions::default())
}
