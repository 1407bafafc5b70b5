//! The settings every estimator run of a report shares ([`EstimatorSettings`]), the
//! network-active fraction and the fixed camera-blackout intervals of Table III.
//!
//! Only constants and plain data: nothing here runs the estimator or touches a file.

use crate::error::{ExpError, Result};
use icd_slam::estimator::NnFactorKind;

/// The fixed camera-blackout intervals of Table III, `[start, end)` in seconds after the first
/// IMU sample (as `icd-slam --blackout`). The paper removes "between 4 to 7 seconds" of camera
/// data per sequence without saying where; these were chosen once from the ground truth of
/// both datasets (same sequence names and durations), not from any estimator result:
/// each interval starts ≥ 8 s into the sequence (initialization, the R_W→SLAM alignment from
/// the first frames and the first NN windows are done), ends ≥ 6 s before the end of the
/// network-active first two thirds (so the recovery with the network still active is part of
/// the measurement), and covers more than 90° of heading change at 3–11 m/s (the hardest
/// motion for a visual-inertial estimator without vision). Durations 6, 5 and 4 s span the
/// paper's range.
pub const PAPER_BLACKOUTS_S: [(&str, (f64, f64)); 3] = [
    // 49.5 s; NN active until 33.0 s; two turns (builtin laps: ≈ 300° of heading change).
    ("indoor_forward_3", (15.0, 21.0)),
    // 30.2 s; NN active until 20.1 s; the fastest stretch (up to ≈ 12 m/s) with two turns.
    ("indoor_forward_6", (9.0, 14.0)),
    // 28.8 s; NN active until 19.2 s; one sustained turn at 3–5 m/s.
    ("indoor_forward_9", (9.0, 13.0)),
];

/// The network-active fraction of each sequence: the paper evaluates the network on the first
/// two thirds of each test sequence (its test chunks). Same value as `icd-slam --mode icd`.
pub const NN_ACTIVE_FRACTION: f64 = 0.6667;

/// The fixed blackout of `sequence`, if it is one of the paper's test sequences.
pub fn paper_blackout(sequence: &str) -> Option<(f64, f64)> {
    PAPER_BLACKOUTS_S
        .iter()
        .find(|(s, _)| *s == sequence)
        .map(|(_, iv)| *iv)
}

/// How the estimator is run for the tables.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimatorSettings {
    /// Start every run from the ground-truth pose and velocity (biases zero) instead of the
    /// estimator's own initialization.
    pub init_from_groundtruth: bool,
    /// See [`NN_ACTIVE_FRACTION`].
    pub nn_active_fraction: f64,
    /// The residual of the network's measurements (default: the unbiased displacement factor;
    /// `PaperVelocity`: the paper's velocity and smoothness factors, with their own defaults).
    pub nn_factor: NnFactorKind,
    /// Runs in parallel (each run is single-threaded apart from the network's forward passes).
    pub threads: usize,
    /// Run again even when a trajectory with the same settings exists.
    pub rerun: bool,
    /// Reader options for the sequences (the opt-in repairs of damaged real logs).
    pub read: icd_data::dataset::ReadOptions,
    /// Where the estimator's IMU noise comes from (icd-slam `--imu-noise`): the simulator's
    /// sensor model by default, the calibration's (Kalibr) figures for the paper's factor.
    pub imu_noise: icd_slam::runner::ImuNoiseChoice,
    /// Multiplies the chosen IMU noise densities (icd-slam `--imu-noise-scale`; 1 = as given).
    pub imu_noise_scale: f64,
    /// Where the camera observations come from (icd-slam `--frontend`: `features.txt`, or the
    /// sequence's images through the tracker).
    pub frontend: icd_slam::frontend::FrontendChoice,
    /// The tracker's settings when images are tracked.
    pub tracker: icd_slam::frontend::TrackerConfig,
}

impl Default for EstimatorSettings {
    fn default() -> Self {
        EstimatorSettings {
            init_from_groundtruth: false,
            nn_active_fraction: NN_ACTIVE_FRACTION,
            nn_factor: NnFactorKind::Displacement,
            threads: std::thread::available_parallelism().map_or(2, |n| n.get()),
            rerun: false,
            read: Default::default(),
            imu_noise: icd_slam::runner::ImuNoiseChoice::SensorModel,
            imu_noise_scale: 1.0,
            frontend: icd_slam::frontend::FrontendChoice::Auto,
            tracker: Default::default(),
        }
    }
}

/// The blackout of `sequence`: from `blackouts` (per sequence), else [`paper_blackout`], else
/// an error naming the option.
pub fn blackout_of(sequence: &str, blackouts: &[(String, (f64, f64))]) -> Result<(f64, f64)> {
    blackouts
        .iter()
        .find(|(s, _)| s == sequence)
        .map(|(_, iv)| *iv)
        .or_else(|| paper_blackout(sequence))
        .ok_or_else(|| {
            ExpError::Input(format!(
                "no blackout interval for {sequence}: pass --blackout {sequence}=START:END (seconds after the first IMU sample)"
            ))
        })
}
