//! # icd-slam — sliding-window visual-inertial estimator with ICD-Net factors
//!
//! Owns IMU preintegration, factors, the sliding-window solver, marginalization,
//! initialization, the learned velocity factors and the runner. Reads data through `icd-data`
//! and the network through `icd-model`'s inference API; never reaches into training.
//!
//! Reading order (dependencies point upwards):
//! 1. [`geometry`] — SO(3) exp/log, right Jacobians, skew.
//! 2. [`state`] — the per-frame state `[p, q, v, ba, bg]` and its 15-dim right retraction.
//! 3. [`preintegration`] — VINS midpoint preintegration with covariance and bias Jacobians.
//! 4. [`factors`] — IMU, projection (inverse depth), marginalization prior, the NN
//!    displacement factor (on [`window_preintegration`], the IMU over the network's window),
//!    the paper's NN velocity and smoothness residuals, each with analytic Jacobians checked by
//!    [`jacobian_check`].
//! 5. [`linalg`] — the dense kernels (Cholesky, SYRK, triangular solves, pivoted Cholesky) and
//!    the landmark Schur block; [`reduced_system`] factorises the reduced camera system
//!    (velocity/bias blocks first) with them; [`solver`] — problem types, linearisation, the
//!    Schur step, Levenberg–Marquardt and dogleg, one file each.
//! 6. [`marginalization`] — Schur complement onto the remaining states, prior with a frozen
//!    linearisation point.
//! 7. [`measurement`] — the NN displacement measurement, the source trait, the oracle, ICD-Net
//!    over the IMU log ([`measurement::network`], also at [`network`]) and the Procrustes
//!    alignment of world-frame measurements.
//! 8. [`estimator`] — the sliding window: configs, feature manager (tracks, keyframes,
//!    triangulation, outliers), NN bookkeeping, the flow per frame and the slide.
//! 9. [`frontend`] — camera images to the observations the estimator reads: camera models,
//!    CLAHE, Shi–Tomasi corners, pyramidal LK and VINS's feature-tracker state machine (the
//!    same `[id, x, y, u, v, vx, vy]` as `features.txt`, so one code path serves both).
//! 10. [`runner`] — one sequence through the estimator: time alignment, IMU handling,
//!     blackouts, NN schedule, re-initialization, summary, the measurement source of a mode and
//!     the run's output files; [`ape`] is its quick accuracy self-check.
//!
//! 11. [`anchoring`] — the paper's bootstrap anchoring: NN displacements chained into NN
//!     positions (recorded beside the estimate).
//!
//! [`synthetic`] holds closed-form motion and landmark scenes used as independent truth.

// `!(x > 0.0)` is deliberate throughout: it is true for NaN, which must be rejected too.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod anchoring;
pub mod ape;
pub mod estimator;
pub mod factors;
pub mod frontend;
pub mod geometry;
pub mod initialization;
pub mod jacobian_check;
pub mod linalg;
pub mod marginalization;
pub mod measurement;
pub mod preintegration;
pub mod reduced_system;
pub mod runner;
pub mod solver;
pub mod state;
pub mod synthetic;
pub mod window_preintegration;

/// ICD-Net as a measurement source, at its former path.
pub use measurement::network;

/// Errors of the estimator library. None of these is a panic: a degenerate window is reported
/// and the estimator keeps propagating with the IMU.
#[derive(Debug, thiserror::Error)]
pub enum SlamError {
    /// An IMU sample or interval that cannot be integrated (non-finite, non-positive dt).
    #[error("bad IMU input: {0}")]
    BadImu(String),
    /// A linear system that could not be solved (not positive definite even with damping).
    #[error("linear solve failed: {0}")]
    LinearSolve(String),
    /// The optimisation produced non-finite values; the window is restored to its last state.
    #[error("optimisation diverged: {0}")]
    Diverged(String),
    /// The input data is inconsistent (no IMU, times out of order, missing calibration).
    #[error("invalid input: {0}")]
    Input(String),
    /// The visual-inertial initializer never succeeded before the frames or the IMU ended
    /// (e.g. a sequence without motion: no parallax, no observable scale). The binary exits
    /// with code 3 for it.
    #[error("{0}")]
    NotInitialized(String),
    /// ICD-Net weights that could not be loaded (missing directory, bad metadata or weights).
    #[error("cannot load ICD-Net weights from {}: {source}", path.display())]
    Weights {
        path: std::path::PathBuf,
        source: icd_model::ModelError,
    },
}
