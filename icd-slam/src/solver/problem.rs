//! What the solver works on and reports: the variables, the factors of one problem, the
//! options (VINS's caps and Ceres's tolerances as defaults), the summary of a solve, and a step
//! with its retraction `x ⊞ δ`.
//!
//! Owns these types and the retraction of all variables. It must not linearise, solve or run a
//! trust-region loop.

use crate::factors::FrameFactor;
use crate::factors::projection::{Extrinsics, ProjectionFactor};
use crate::state::{FRAME_DIM, FrameState};
use nalgebra::DVector;

/// Everything the solver optimises.
#[derive(Debug, Clone)]
pub struct Variables {
    pub frames: Vec<FrameState>,
    /// Inverse depths of the landmarks, indexed by `ProjectionFactor::landmark`.
    pub inv_depths: Vec<f64>,
}

/// The factors of one optimisation.
pub struct Problem<'a> {
    pub frame_factors: Vec<Box<dyn FrameFactor + 'a>>,
    pub projections: Vec<ProjectionFactor>,
    pub extrinsics: Extrinsics,
    /// Huber threshold on the whitened projection residual norm (VINS: 1.0); `None` = no loss.
    pub huber: Option<f64>,
}

/// Solver settings (VINS config values as defaults).
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct SolverOptions {
    pub max_iterations: usize,
    pub max_time_s: f64,
    pub initial_lambda: f64,
    /// Stop when the relative cost decrease of an accepted step falls below this
    /// (Ceres `function_tolerance` 1e-6).
    pub function_tolerance: f64,
    /// Stop when a computed step is negligible: `‖δ‖ ≤ tol·(‖x‖ + tol)` over all variables
    /// (Ceres `parameter_tolerance` 1e-8, the value VINS inherits). Without it, a window already at
    /// its optimum (IMU-only windows) spends every remaining iteration on rejected ~1e-13 steps.
    #[serde(default = "default_parameter_tolerance")]
    pub parameter_tolerance: f64,
    /// How the step is controlled: VINS sets Ceres's `DOGLEG`; LM is this crate's older loop.
    #[serde(default)]
    pub strategy: TrustRegionStrategy,
}

/// Trust-region strategy of [`super::solve`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrustRegionStrategy {
    /// Levenberg–Marquardt with Ceres's diagonal `clamp(diag H, 1e-6, 1e32)`: every step,
    /// accepted or rejected, solves a new damped system (one Schur complement + Cholesky).
    #[default]
    LevenbergMarquardt,
    /// Ceres's traditional dogleg (`DOGLEG` + `TRADITIONAL_DOGLEG`, VINS's setting,
    /// `estimator.cpp` `optimization()`): one factorisation per linearisation gives the
    /// Gauss–Newton step; a rejected step halves the radius and re-interpolates between the
    /// cached Gauss–Newton step and the Cauchy point (no new factorisation).
    Dogleg,
}

fn default_parameter_tolerance() -> f64 {
    1e-8
}

impl Default for SolverOptions {
    fn default() -> Self {
        Self {
            max_iterations: 8,
            max_time_s: 0.04,
            initial_lambda: 1e-4,
            function_tolerance: 1e-6,
            parameter_tolerance: default_parameter_tolerance(),
            strategy: TrustRegionStrategy::default(),
        }
    }
}

/// Why the loop stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    Converged,
    MaxIterations,
    MaxTime,
    /// No step could be computed or accepted (singular or non-finite system).
    Failed,
}

/// What happened in one `solve`.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct SolveSummary {
    pub iterations: usize,
    pub accepted: usize,
    pub initial_cost: f64,
    pub final_cost: f64,
    pub time_s: f64,
    pub termination: Termination,
    /// Schur complements + Cholesky factorisations of the reduced system (each LM trial step
    /// costs one; dogleg needs one per accepted linearisation).
    pub factorizations: usize,
}

/// A step of the damped system `(H + λD)·δ = −g`.
#[derive(Debug, Clone)]
pub struct Step {
    pub dx: DVector<f64>,
    /// One entry per landmark (0 for landmarks without observations).
    pub dl: DVector<f64>,
    /// `½(λ·δᵀDδ − gᵀδ)`: the decrease the quadratic model predicts.
    pub model_decrease: f64,
}

/// `vars ⊞ step`.
pub fn apply_step(vars: &Variables, step: &Step) -> Variables {
    let mut out = Variables {
        frames: Vec::new(),
        inv_depths: Vec::new(),
    };
    apply_step_into(vars, step, &mut out);
    out
}

/// [`apply_step`] into `out`, reusing its allocations (the trust-region loops keep one trial
/// point for the whole solve instead of allocating a new one per attempted step).
pub fn apply_step_into(vars: &Variables, step: &Step, out: &mut Variables) {
    out.frames.clear();
    out.frames.extend(
        vars.frames
            .iter()
            .enumerate()
            .map(|(k, f)| f.retract(&step.dx.fixed_rows::<FRAME_DIM>(k * FRAME_DIM).into_owned())),
    );
    out.inv_depths.clear();
    out.inv_depths.extend(
        vars.inv_depths
            .iter()
            .zip(step.dl.iter())
            .map(|(r, d)| r + d),
    );
}
