//! Evaluation: everything that turns trajectories and predictions into numbers.
//!
//! * [`tum`]: strict TUM trajectory reader with evo's acceptance rules.
//! * [`ape`]: association, Umeyama alignment and statistics exactly as `evo_ape`.
//! * [`metrics`]: Table I position errors, improvement percentages, uncertainty quality.
//! * [`network`]: network-only evaluation from per-window predictions (Table I, uncertainty,
//!   Fig. 3 series, calibration) and the predictions CSV hand-over format.
//! * [`correlation`]: autocorrelation of normalised window errors between overlapping windows
//!   and the variance inflation of treating them as independent.
//! * [`estimates`]: APE of a report's estimator trajectories (Tables II and III).
//! * [`predictions`]: the network's predictions of a report's sequences, run or read, scored.
//! * [`track_stats`]: feature-track statistics against the rendered scene's true landmarks.
//!
//! Nothing here writes a report, draws a figure or runs the estimator.

pub mod ape;
pub mod correlation;
pub mod estimates;
pub mod metrics;
pub mod network;
pub mod predictions;
pub mod track_stats;
pub mod tum;
