//! Levenberg–Marquardt with Nielsen's damping update and Ceres's diagonal scaling
//! (`D = clamp(diag H, 1e-6, 1e32)`, initial `λ = 1e-4`, i.e. Ceres's initial trust radius 1e4):
//! the solver's default strategy. Every attempted step, accepted or rejected, solves a new
//! damped system (one cached-landmark Schur complement and Cholesky).
//!
//! Owns the damping schedule and the accept/reject decision of LM. It must not linearise or
//! factorise itself (that is [`super::linearize`](mod@super::linearize) and [`super::schur`]).

use super::linearize::evaluate_cost_with;
use super::schur::{SchurWorkspace, solve_schur_cached};
use super::trust_region::TrustRegionRun;
use super::{Problem, SolveSummary, SolverOptions, Termination, Variables, apply_step_into};

/// Levenberg–Marquardt (see [`super::TrustRegionStrategy::LevenbergMarquardt`]).
pub(super) fn solve_lm(
    problem: &Problem,
    vars: &mut Variables,
    opts: &SolverOptions,
) -> SolveSummary {
    let mut run = TrustRegionRun::start(problem, vars, opts);
    if !run.cost.is_finite() {
        return SolveSummary {
            time_s: 0.0,
            ..run.summary(Termination::Failed)
        };
    }
    let mut lambda = opts.initial_lambda;
    let mut nu = 2.0;
    let mut termination = Termination::MaxIterations;
    let mut failures = 0;
    let mut ws = SchurWorkspace::default();
    let mut trial = vars.clone();
    while run.begin_iteration(&mut termination) {
        run.factorizations += 1;
        let Some(step) = solve_schur_cached(&run.ne, lambda, &mut ws) else {
            lambda *= nu;
            nu *= 2.0;
            failures += 1;
            if failures > 10 {
                termination = Termination::Failed;
                break;
            }
            continue;
        };
        let step_norm = (step.dx.norm_squared() + step.dl.norm_squared()).sqrt();
        if run.step_is_negligible(step_norm, vars) {
            termination = Termination::Converged;
            break;
        }
        apply_step_into(vars, &step, &mut trial);
        let new_cost = evaluate_cost_with(problem, &trial, &mut run.lws);
        let (ok, new_cost) = match new_cost {
            Some(c) if step.model_decrease > 0.0 && c < run.cost => (true, c),
            _ => (false, f64::INFINITY),
        };
        if ok {
            let rho = (run.cost - new_cost) / step.model_decrease;
            lambda *= (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3));
            lambda = lambda.max(1e-12);
            nu = 2.0;
            if run.accept(vars, &mut trial, new_cost) {
                termination = Termination::Converged;
                break;
            }
        } else {
            lambda *= nu;
            nu *= 2.0;
            if lambda > 1e16 {
                termination = Termination::Converged;
                break;
            }
        }
    }
    run.summary(termination)
}
