//! The estimator runs behind Tables II and III: icd-slam, called as a library
//! (`icd_slam::runner::run_sequence`), over each test sequence × {baseline, ICD-Net} ×
//! {no blackout, blackout}. Each run writes its newest-frame trajectory (TUM, what
//! `evo_ape tum` reads) and a JSON run summary into the trajectories directory, in the layout
//! the table subcommands read (`<seq>.<mode>[.blackout].{tum,json}`), exactly as
//! `icd-slam --out` would; the JSON also records the settings under `"experiments"`, so a later
//! invocation re-uses a run only when its settings are the ones asked for.
//!
//! Settings shared by every run (stated in the report):
//! * the solver's time cap is lifted (`icd_slam::runner::deterministic`, the library form of
//!   `icd-slam --deterministic`): only the iteration cap ends an optimisation, so the numbers do
//!   not depend on machine speed or load, and runs in parallel threads give the same bytes as
//!   runs one after the other;
//! * ICD-Net factors only over the first two thirds of each sequence ([`NN_ACTIVE_FRACTION`],
//!   the paper's test chunks; `icd-slam --mode icd`'s default), baseline after it;
//! * initialization from ground truth only when asked (`--init-from-groundtruth`); otherwise
//!   the estimator's own visual-inertial initialization.
//!
//! Files: [`settings`] (shared settings, fixed blackouts), [`request`] (variant, request, file
//! names, the Table II / III requests), [`status`] (typed run status, the report's record) and
//! [`execute`] (re-use rule, worker pool, one run). Must not evaluate trajectories or write a
//! report.

pub mod execute;
pub mod request;
pub mod settings;
pub mod status;

pub use execute::ensure_runs;
pub use request::{RunOverrides, RunRequest, TableRuns, Variant, requests, trajectory_path};
pub use settings::{
    EstimatorSettings, NN_ACTIVE_FRACTION, PAPER_BLACKOUTS_S, blackout_of, paper_blackout,
};
pub use status::{RunRecord, RunStatus, count_ran};
