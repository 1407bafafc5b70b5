//! What both trust-region minimizers share: the current linearisation and its cost, the
//! counters of the summary, the time cap, Ceres's parameter-tolerance test and the acceptance of
//! a step (with Ceres's function-tolerance test and the relinearisation).
//!
//! Owns that bookkeeping. It must not choose steps or control the damping or radius (that is
//! [`super::levenberg_marquardt`]'s and [`super::dogleg`]'s job).

use super::linearize::{LinearizeWorkspace, NormalEquations, linearize_into};
use super::{Problem, SolveSummary, SolverOptions, Termination, Variables};
use std::time::Instant;

/// `‖x‖` over every variable (Ceres's `x_norm` of the parameter tolerance test).
fn variables_norm(vars: &Variables) -> f64 {
    (vars
        .frames
        .iter()
        .map(|f| {
            f.p.norm_squared()
                + f.q.coords.norm_squared()
                + f.v.norm_squared()
                + f.ba.norm_squared()
                + f.bg.norm_squared()
        })
        .sum::<f64>()
        + vars.inv_depths.iter().map(|r| r * r).sum::<f64>())
    .sqrt()
}

/// What both trust-region minimizers keep between iterations: the current linearisation, its
/// cost and the counters of the summary, with the bookkeeping they share (time cap, step-size
/// test, accepting a step, the summary).
pub(super) struct TrustRegionRun<'a> {
    pub(super) problem: &'a Problem<'a>,
    pub(super) opts: &'a SolverOptions,
    pub(super) start: Instant,
    pub(super) lws: LinearizeWorkspace,
    pub(super) ne: NormalEquations,
    pub(super) initial_cost: f64,
    pub(super) cost: f64,
    pub(super) iterations: usize,
    pub(super) accepted: usize,
    pub(super) factorizations: usize,
}

impl<'a> TrustRegionRun<'a> {
    /// Linearises at `vars` (the caller checks that the starting cost is finite).
    pub(super) fn start(
        problem: &'a Problem<'a>,
        vars: &Variables,
        opts: &'a SolverOptions,
    ) -> Self {
        let mut run = Self {
            problem,
            opts,
            start: Instant::now(),
            lws: LinearizeWorkspace::default(),
            ne: NormalEquations::empty(),
            initial_cost: 0.0,
            cost: 0.0,
            iterations: 0,
            accepted: 0,
            factorizations: 0,
        };
        linearize_into(problem, vars, &mut run.ne, &mut run.lws);
        run.initial_cost = run.ne.cost;
        run.cost = run.ne.cost;
        run
    }

    /// Starts the next iteration (counts it), or `false` when the iteration cap is reached
    /// (`termination` left as it is) or the time budget is spent (`termination` set to
    /// `MaxTime`): the loop head both strategies share (Ceres's `TrustRegionMinimizer` checks
    /// the same two limits before each iteration).
    pub(super) fn begin_iteration(&mut self, termination: &mut Termination) -> bool {
        if self.iterations >= self.opts.max_iterations {
            return false;
        }
        if self.out_of_time() {
            *termination = Termination::MaxTime;
            return false;
        }
        self.iterations += 1;
        true
    }

    pub(super) fn out_of_time(&self) -> bool {
        self.start.elapsed().as_secs_f64() > self.opts.max_time_s
    }

    /// Ceres's parameter tolerance: `‖δ‖ ≤ ε·(‖x‖ + ε)`.
    pub(super) fn step_is_negligible(&self, step_norm: f64, vars: &Variables) -> bool {
        let eps = self.opts.parameter_tolerance;
        step_norm <= eps * (variables_norm(vars) + eps)
    }

    /// Takes the trial point; relinearises there unless the iteration budget is spent.
    /// Returns whether the relative cost decrease met the function tolerance (converged).
    /// `trial` is swapped into `vars` (its old contents become the next trial's buffer).
    pub(super) fn accept(
        &mut self,
        vars: &mut Variables,
        trial: &mut Variables,
        new_cost: f64,
    ) -> bool {
        let rel = (self.cost - new_cost) / self.cost.max(1e-300);
        std::mem::swap(vars, trial);
        self.cost = new_cost;
        self.accepted += 1;
        if rel < self.opts.function_tolerance {
            return true;
        }
        if self.iterations < self.opts.max_iterations {
            linearize_into(self.problem, vars, &mut self.ne, &mut self.lws);
        }
        false
    }

    pub(super) fn summary(&self, termination: Termination) -> SolveSummary {
        SolveSummary {
            iterations: self.iterations,
            accepted: self.accepted,
            initial_cost: self.initial_cost,
            final_cost: self.cost,
            time_s: self.start.elapsed().as_secs_f64(),
            termination,
            factorizations: self.factorizations,
        }
    }
}
