//! The outcome of one requested run: [`RunStatus`] and the [`RunRecord`] a report's
//! estimator table shows.
//!
//! Plain data read from run summaries; nothing here runs or reads anything.

use serde::Serialize;
use std::path::PathBuf;

/// How a requested run was satisfied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum RunStatus {
    /// Run in this invocation.
    Ran,
    /// Same recorded settings, produced by an earlier invocation.
    Reused,
    /// A file without recorded settings (e.g. from the icd-slam CLI): used as given.
    External,
    /// No trajectory: the run failed (the record's `error` says why).
    Failed,
}

impl RunStatus {
    /// The word the report's estimator table shows.
    pub fn as_str(self) -> &'static str {
        match self {
            RunStatus::Ran => "ran",
            RunStatus::Reused => "reused",
            RunStatus::External => "external",
            RunStatus::Failed => "failed",
        }
    }
}

/// What happened to one requested run (a row of the report's estimator table).
#[derive(Debug, Clone, Serialize)]
pub struct RunRecord {
    pub sequence: String,
    pub mode: String,
    pub blackout_s: Option<(f64, f64)>,
    pub trajectory: PathBuf,
    pub status: RunStatus,
    /// The failure, when the run did not produce a trajectory.
    pub error: Option<String>,
    pub frames: Option<u64>,
    pub keyframes: Option<u64>,
    pub failures: Option<u64>,
    /// Estimator wall time of the run (from its summary) \[s\].
    pub wall_s: Option<f64>,
    /// Sequence time covered by the trajectory \[s\].
    pub duration_s: Option<f64>,
    pub optimize_ms_median: Option<f64>,
    pub nn_measurements: Option<u64>,
    /// Time of the first estimate after the start of the IMU log \[s\] (initialization delay).
    pub first_estimate_after_s: Option<f64>,
    /// Mean χ² per degree of freedom of the IMU factors at marginalization (icd-slam summary
    /// `imu_chi2_per_dof`).
    pub imu_chi2_per_dof: Option<f64>,
}

/// How many of `records` ran in this invocation (the rest were re-used or failed).
pub fn count_ran(records: &[RunRecord]) -> usize {
    records
        .iter()
        .filter(|r| r.status == RunStatus::Ran)
        .count()
}
