//! # icd-data — everything that turns files into IMU windows
//!
//! This crate owns the data side of the ICD-Net workspace. Its modules:
//!
//! * [`types`]: the in-memory data model every crate shares (IMU samples, poses, camera frames
//!   and calibration, camera image lists, [`Sequence`]) and its frame and unit conventions.
//! * [`formats`]: strict, line-validated readers and atomic writers for the real formats
//!   (UZH-FPV `imu.txt` / `groundtruth.txt` / `images.txt`, EuRoC ASL `imu0/data.csv` and
//!   state ground truth and camera lists, TUM trajectories, camera calibration YAML: EuRoC
//!   `sensor.yaml` and Kalibr `camchain-imucam-*.yaml`), the simulator's `features.txt`, and the
//!   "problems found" that are reported rather than rejected. Strict by default; two opt-in
//!   repairs of damaged real logs ([`formats::ReadOptions`]: `--clean-spreadsheet-damage`,
//!   `--drop-nonincreasing-samples`, the flags [`formats::ReadArgs`] gives every command that
//!   loads data) report each change with file and line, and a loaded sequence keeps them as
//!   provenance ([`types::SequenceSource::repairs`]).
//! * [`image`]: the shared 8-bit [`image::GrayImage`] of the visual front-end and the PNG reader
//!   ([`image::read_png_gray`]) that decodes a camera frame on demand.
//! * [`dataset`]: the on-disk layout of a sequence directory and a dataset (a directory of
//!   them), layout detection, `calibration.json`, camera image streams
//!   ([`dataset::cameras`]), and the shared default data directory.
//! * [`split`]: the paper's three-chunk protocol, test sequences by name, and TOML split files.
//! * [`windows`]: one-second IMU windows with ground-truth displacement and velocities, and
//!   per-channel normalisation statistics computed on training windows only.
//! * [`sim`]: the simulator that writes datasets in the UZH-FPV layout (built-in racing laps
//!   with linear rotor drag and lap-to-lap variation, or splines fitted to real ground truth;
//!   IMU and camera sensor models), and the identification of its drag and lap-variation
//!   parameters from the real ground truth ([`sim::identify`]), and an idealised renderer of
//!   camera images for simulated sequences ([`sim::render`]: a textured room, no blur or
//!   noise). Everything it writes is labelled simulated.
//! * [`inspect`]: the read-only `icd-data inspect` report (sequences, rates, gaps, problems and
//!   repairs; the split only where one applies).
//! * [`mounting`]: the constant IMU-to-ground-truth-body rotation estimated from the data
//!   (for ground truth of another frame than the IMU's, as ansfl-quadrotor's airframe attitude).
//! * [`align`]: Umeyama SE(3)/Sim(3) alignment of matched positions (evo semantics), shared by
//!   the estimator's self-check and the evo-compatible APE.
//! * [`camera`]: the pinhole + radial–tangential / equidistant camera models (projection,
//!   lift to machine accuracy, Jacobians), shared by the renderer and icd-slam's front-end.
//! * [`so3`]: SO(3) skew, vee, exponential and logarithm, one implementation for every
//!   crate (the estimator's quaternion maps and the simulator's Rodrigues matrix).
//! * [`stats`]: median and percentile with one rule for empty samples (`None`) and one
//!   percentile rank, shared by every crate.
//! * [`error`]: [`DataError`], whose file errors name the file and, where a line is at fault,
//!   the line.
//!
//! The `icd-data` binary (`synth`, `render`, `inspect`, `mounting`, `identify-drag`,
//! `identify-laps`) only parses
//! arguments and calls [`sim`] and [`inspect`].
//!
//! It must not know about networks, training or estimation: those crates depend on this one,
//! never the other way round.

pub mod align;
pub mod camera;
pub mod dataset;
pub mod error;
pub mod fingerprint;
pub mod formats;
pub mod image;
pub mod inspect;
pub mod interval;
pub mod mounting;
pub mod sim;
pub mod so3;
pub mod split;
pub mod stats;
pub mod types;
pub mod windows;

pub use error::DataError;
pub use types::*;
