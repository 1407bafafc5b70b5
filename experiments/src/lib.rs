//! # experiments — the paper's tables and figures
//!
//! Owns APE (evo-compatible), table arithmetic, figures and report generation. It sits at the
//! end of the data flow (dataset → icd-train → icd-slam → experiments → reports) and only
//! consumes the other crates.
//!
//! * [`tum`]: strict TUM trajectory reader with evo's acceptance rules.
//! * [`ape`]: association, Umeyama alignment and statistics exactly as `evo_ape`.
//! * [`metrics`]: Table I position errors, improvement percentages, uncertainty quality.
//! * [`network`]: network-only evaluation from per-window predictions (Table I, uncertainty,
//!   Fig. 3 series, calibration) and the predictions CSV hand-over format.
//! * [`network_report`]: `experiments network` — network-only report of one or more networks
//!   on a split's test flights (real recordings, ground-truth alignment from the runs).
//! * [`paper`]: the numbers printed in the paper, shown beside ours.
//! * [`tables`]: table model, Tables I–III and the uncertainty table; markdown/CSV/JSON.
//! * [`pipeline`]: the report subcommands (locate upstream artefacts, compute, write reports).
//! * [`slam_runs`]: the estimator runs of Tables II/III (icd-slam as a library, fixed blackout
//!   intervals, deterministic solver settings, parallel runs, re-use by recorded settings).
//! * [`studies`]: beyond the paper's tables — the ablation and the blackout-length sweep
//!   (`all --ablation --blackout-sweep`).
//! * [`context`]: what a report states about its inputs (dataset, simulator parameters,
//!   weights) and the commands that regenerate it.
//! * [`report`]: report directory writer (README with provenance, tables, figure links).
//! * [`figures`]: PNG figures (plotters + embedded DejaVu): Fig. 3 bands, trajectories, blackout,
//!   training curves, calibration.

pub mod ape;
pub mod context;
pub mod error;
pub mod figures;
pub mod metrics;
pub mod network;
pub mod network_report;
pub mod paper;
pub mod pipeline;
pub mod report;
pub mod slam_runs;
pub mod studies;
pub mod tables;
pub mod tum;

pub use error::{ExpError, Result};
