//! # experiments — the paper's tables and figures
//!
//! Owns APE (evo-compatible), table arithmetic, figures and report generation. It sits at the
//! end of the data flow (dataset → icd-train → icd-slam → experiments → reports) and only
//! consumes the other crates.
//!
//! Modules, from inputs to reports:
//!
//! * [`inputs`]: what a report subcommand was asked for ([`inputs::RunInputs`]).
//! * [`locate`]: finding and reading the upstream artefacts (dataset, run directory, ground
//!   truth, estimator trajectories and their summaries).
//! * [`evaluation`]: TUM reader, APE exactly as `evo_ape`, the table arithmetic, network-only
//!   scoring, and the APE and network evaluations of a report's sequences.
//! * [`runs`]: the estimator runs (icd-slam as a library): settings, requests and variants,
//!   a typed run status, execution in parallel with re-use by recorded settings.
//! * [`report`]: the report writer, its context (dataset, weights, regeneration commands),
//!   the table model and Tables I–III, the sections and the runtime measurements.
//! * [`figures`]: PNG figures (plotters + embedded DejaVu): one plot toolkit, one file per
//!   figure family (Fig. 3 bands, trajectories, training curves, calibration, log lines).
//! * [`studies`]: beyond the paper's tables — the ablation and the blackout-length sweep
//!   (`all --ablation --blackout-sweep`).
//! * [`commands`]: the report subcommands (`table1`, `uncertainty`, `table2`/`table3`,
//!   `figures`/`all`, `network`).
//! * [`paper`]: the numbers printed in the paper, shown beside ours.
//! * [`pipeline`]: the subcommands' entry points and helpers in one import.
//!
//! The older module paths (`experiments::ape`, `tables`, `slam_runs`, `network_report`, …)
//! are re-exported below.

pub mod commands;
pub mod error;
pub mod evaluation;
pub mod figures;
pub mod inputs;
pub mod locate;
pub mod paper;
pub mod pipeline;
pub mod report;
pub mod runs;
pub mod studies;

pub use commands::network as network_report;
pub use error::{ExpError, Result};
pub use evaluation::{ape, metrics, network, tum};
pub use report::{context, tables};
pub use runs as slam_runs;
