//! The report pipeline in one import: the entry points of the report subcommands and the
//! input, locating and evaluation helpers they are built from, under the paths the binary and
//! the tests use (`experiments::pipeline::…`).
//!
//! Inputs, by layout:
//! * `--data DIR`: UZH-FPV layout, `DIR/<sequence>/groundtruth.txt` (read with
//!   `icd_data::formats::uzh::read_groundtruth`); simulated when `DIR/sim.json` or
//!   `DIR/<sequence>/sim.json` exists (unless it says `"simulated": false`).
//! * Estimator trajectories are read with this crate's evo-rule TUM reader
//!   ([`crate::evaluation::tum`]), so anything `evo_ape` accepts is accepted here too.
//! * `--weights RUN_DIR`: the training run (weights, metadata, `metrics.csv`).
//! * `--trajectories DIR` (default `OUT/trajectories`): the estimator's TUM outputs,
//!   `<sequence>.baseline.tum` and `<sequence>.icd.tum`, and for the blackout experiment
//!   `<sequence>.baseline.blackout.tum` and `<sequence>.icd.blackout.tum`, as written by
//!   `icd-slam --out`. With [`RunInputs::estimator`] set (the CLI default for `table2`,
//!   `table3`, `figures` and `all`) the missing ones, and those made with other settings, are
//!   produced by running icd-slam as a library ([`crate::runs`]).
//! * `--predictions DIR` (optional): the network's per-window predictions,
//!   `<sequence>.predictions.csv` (format: [`crate::evaluation::network::read_predictions_csv`]).
//!
//! Products that need the network's predictions (Table I, uncertainty quality, Fig. 3, the
//! calibration plot) run `icd_model::IcdNetPredictor` from `--weights` on the paper split's
//! test stretch of each sequence (or read `--predictions`); Tables II/III and the trajectory
//! figures are computed as soon as the estimator's trajectories exist. Whatever is missing
//! fails with [`crate::ExpError::Missing`] naming it.
//!
//! Re-exports only; the code is in [`crate::inputs`], [`crate::locate`],
//! [`crate::evaluation`], [`crate::report`] and [`crate::commands`].

pub use crate::commands::Outcome;
pub use crate::commands::full::{FullReport, full_report};
pub use crate::commands::single::{ape_report, table1_report, uncertainty_report};
pub use crate::evaluation::estimates::{
    SequenceApe, aligned_positions, describe_ape, evaluate_ape,
};
pub use crate::evaluation::predictions::{Evaluated, evaluate_network, predict_and_evaluate};
pub use crate::inputs::{Protocol, RunInputs, parse_blackout};
pub use crate::locate::{
    blackout_interval, dataset_is_simulated, load_ground_truth, trajectory_path,
};
pub use crate::report::runtime::{load_average, process_cpu_s};
pub use crate::report::sections::estimator::run_estimator;
