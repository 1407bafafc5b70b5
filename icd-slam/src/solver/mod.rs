//! Levenberg–Marquardt on the dense normal equations of the window, with the inverse depths
//! eliminated by the Schur complement (Ceres `DENSE_SCHUR` as VINS configures it in
//! `Estimator::optimization`).
//!
//! Layout (one concern per file, as basalt keeps one linearisation strategy per file):
//! [`problem`] (variables, factors, options, summary, step and retraction), [`linearize`](mod@linearize)
//! (normal equations and costs), [`schur`] (the damped step with landmarks eliminated, and the
//! dense reference), [`trust_region`] (bookkeeping both minimizers share),
//! [`levenberg_marquardt`] (the default loop) and [`dogleg`]. The dense kernels are
//! [`crate::linalg`]'s, the reduced camera system's factorisation [`crate::reduced_system`]'s.
//!
//! Owns: accumulation of `H = Σ JᵀJ`, `g = Σ Jᵀr` over frame factors and projection factors
//! (Huber-robustified), the landmark Schur complement, the damped solve, the LM trust-region
//! loop with iteration and time caps, and a dense (no Schur) reference solve used by tests.
//! It must not decide which factors exist or touch the window bookkeeping.
//!
//! Conventions: cost `= ½ Σ ρ(‖r‖²)` with `ρ(s) = s` for frame factors and Ceres's
//! `HuberLoss(δ)` (`ρ(s) = s` for `s ≤ δ²`, `2δ√s − δ²` otherwise) for projections. The
//! Gauss–Newton Hessian of a robust term uses Ceres's corrector; for Huber `ρ'' ≤ 0` so the
//! corrector reduces to scaling `r` and `J` by `√ρ'`.
//!
//! Deviation from VINS: VINS uses Ceres's DOGLEG strategy; this is LM with Nielsen's damping
//! update and Ceres's diagonal scaling (`D = clamp(diag H, 1e-6, 1e32)`, initial `λ = 1e-4`,
//! i.e. Ceres's initial trust radius 1e4). Both are trust-region Gauss–Newton methods; the caps
//! are VINS's (8 iterations, 0.04 s, ×0.8 when marginalizing the oldest frame; the caller sets
//! the time budget). Each attempted step counts as an iteration, as in Ceres. Termination uses
//! Ceres's defaults as VINS does: `function_tolerance` 1e-6 (relative cost decrease of an
//! accepted step) and `parameter_tolerance` 1e-8 (negligible step); the gradient tolerance is not
//! checked.
//!
//! Speed (BENCHMARKS.md, icd-slam): projection pose blocks accumulate in fixed-size 6×6 blocks
//! per frame pair; the Schur product uses only the 6 pose rows a landmark can touch and only its
//! lower triangle, once per linearisation (LM's trial steps and dogleg's μ retries rescale it by
//! `1/(1+λ)`); the reduced
//! system is factorised with the velocity/bias blocks first ([`crate::reduced_system`]: block
//! tridiagonal there, so the work is one GEMM and a 66×66 blocked Cholesky of the pose part);
//! trial steps are costed without Jacobians (`FrameFactor::cost`). Tests compare each against the straightforward
//! version (reference accumulation, nalgebra's Cholesky, dense LU with explicit landmarks, and a
//! reference LM run to the same solution).

pub mod dogleg;
pub mod levenberg_marquardt;
pub mod linearize;
pub mod problem;
pub mod schur;
#[cfg(any(test, feature = "test-support"))]
pub mod testbed;
#[cfg(test)]
mod tests;
pub mod trust_region;

// The solver's public surface under its historical paths (`crate::solver::X`).
pub use crate::linalg::{LandmarkBlock, cholesky_in_place, cholesky_solve_in_place};
pub(crate) use linearize::huber;
pub use linearize::{
    LinearizeWorkspace, NormalEquations, evaluate_cost, linearize, linearize_into,
};
pub use problem::{
    Problem, SolveSummary, SolverOptions, Step, Termination, TrustRegionStrategy, Variables,
    apply_step, apply_step_into,
};
pub use schur::{SchurWorkspace, solve_schur, solve_schur_cached, solve_schur_with};

/// Runs the trust-region loop of `opts.strategy` from `vars` (updated in place to the best
/// accepted estimate).
pub fn solve(problem: &Problem, vars: &mut Variables, opts: &SolverOptions) -> SolveSummary {
    match opts.strategy {
        TrustRegionStrategy::LevenbergMarquardt => {
            levenberg_marquardt::solve_lm(problem, vars, opts)
        }
        TrustRegionStrategy::Dogleg => dogleg::solve_dogleg(problem, vars, opts),
    }
}
