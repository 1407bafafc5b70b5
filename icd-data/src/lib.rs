//! # icd-data — everything that turns files into IMU windows
//!
//! This crate owns the data side of the ICD-Net workspace:
//!
//! * [`formats`]: strict, line-validated readers and atomic writers for the real formats
//!   (UZH-FPV `imu.txt` / `groundtruth.txt` / `images.txt`, EuRoC ASL `imu0/data.csv`,
//!   TUM trajectories) and for the simulator's feature-track file.
//! * [`sim`]: the simulator that writes datasets in the UZH-FPV layout (IMU from a trajectory,
//!   camera feature tracks from a landmark map). Everything it writes is labelled simulated.
//! * [`split`]: the paper's three-chunk protocol and user split files.
//! * [`windows`]: one-second IMU windows with ground-truth displacement and velocities, and
//!   per-channel normalisation statistics computed on training windows only.
//!
//! It must not know about networks, training or estimation: those crates depend on this one,
//! never the other way round.

pub mod dataset;
pub mod error;
pub mod formats;
pub mod inspect;
pub mod sim;
pub mod split;
pub mod types;
pub mod windows;

pub use error::DataError;
pub use types::*;
