//! Ceres's traditional dogleg (`DOGLEG` + `TRADITIONAL_DOGLEG`, VINS's setting in
//! `estimator.cpp` `optimization()`; `dogleg_strategy.cc`, `trust_region_minimizer.cc`): one
//! factorisation per linearisation gives the Gauss–Newton step, a rejected step shrinks the
//! radius and re-interpolates between the cached Gauss–Newton step and the Cauchy point. Not the
//! default strategy (`--solver dogleg` selects it).
//!
//! Owns the scaled Cauchy point, the dogleg interpolation and the radius control. It must not
//! linearise or factorise itself (that is [`super::linearize`](mod@super::linearize) and [`super::schur`]).

use super::linearize::{NormalEquations, evaluate_cost_with};
use super::schur::{SchurWorkspace, damping_diag, solve_schur_cached};
use super::trust_region::TrustRegionRun;
use super::{Problem, SolveSummary, SolverOptions, Step, Termination, Variables, apply_step_into};
use crate::state::FRAME_DIM;
use nalgebra::DVector;

/// `δᵀ·H·δ` of the full (undamped) normal equations, landmarks included, with `δ = (dx, dl)`.
fn quadratic_form(ne: &NormalEquations, dx: &DVector<f64>, dl: &DVector<f64>) -> f64 {
    let mut q = dx.dot(&(&ne.hxx * dx));
    for (k, lm) in ne.landmarks.iter().enumerate() {
        if !(lm.hll > 0.0) {
            continue;
        }
        let coupling: f64 = lm
            .hxl
            .iter()
            .map(|(a, va)| va.dot(&dx.fixed_rows::<6>(a * FRAME_DIM)))
            .sum();
        q += 2.0 * dl[k] * coupling + lm.hll * dl[k] * dl[k];
    }
    q
}

/// Ceres's dogleg constants (`solver.h` / `dogleg_strategy.cc` defaults).
const DOGLEG_INITIAL_RADIUS: f64 = 1e4;
const DOGLEG_MAX_RADIUS: f64 = 1e16;
const DOGLEG_MIN_RADIUS: f64 = 1e-32;
pub(super) const DOGLEG_MIN_MU: f64 = 1e-8;
const DOGLEG_MAX_MU: f64 = 1.0;
const DOGLEG_MU_INCREASE: f64 = 10.0;
/// Ceres `min_relative_decrease`: a step is accepted when `ρ` exceeds this.
const MIN_RELATIVE_DECREASE: f64 = 1e-3;

/// What dogleg caches per linearisation, in the scaled variables `y = D·δ` with
/// `D = √clamp(diag H, 1e-6, 1e32)` (Ceres's `diagonal_`; Ceres's Jacobi column scaling cancels
/// out of this choice of `D`, so it is not applied separately).
pub(super) struct DoglegCache {
    /// `D` over the pose variables, then over the landmarks (1 for unobserved landmarks).
    pub(super) d: DVector<f64>,
    /// Scaled gradient `D⁻¹·g`.
    pub(super) g: DVector<f64>,
    /// Scaled Gauss–Newton step `D·δ_GN`.
    pub(super) gn: DVector<f64>,
    /// Cauchy step length `α = ‖D⁻¹g‖² / (gᵀD⁻¹·H·D⁻¹g)`.
    pub(super) alpha: f64,
}

impl DoglegCache {
    /// Gradient, Cauchy point and Gauss–Newton step of `ne`. The Gauss–Newton system gets
    /// Ceres's small regulariser `μ·D²` (`μ` starts at `*mu`, ×10 per failed factorisation up
    /// to 1); returns `None` if no factorisation succeeded.
    pub(super) fn new(
        ne: &NormalEquations,
        mu: &mut f64,
        ws: &mut SchurWorkspace,
        factorizations: &mut usize,
    ) -> Option<Self> {
        let dim = ne.hxx.nrows();
        let nl = ne.landmarks.len();
        let mut d = DVector::zeros(dim + nl);
        let mut grad = DVector::zeros(dim + nl);
        for k in 0..dim {
            d[k] = damping_diag(ne.hxx[(k, k)]).sqrt();
            grad[k] = ne.gx[k];
        }
        for (k, lm) in ne.landmarks.iter().enumerate() {
            d[dim + k] = if lm.hll > 0.0 {
                damping_diag(lm.hll).sqrt()
            } else {
                1.0
            };
            grad[dim + k] = if lm.hll > 0.0 { lm.gl } else { 0.0 };
        }
        let g = grad.component_div(&d);
        // Cauchy point: minimiser of the model along −D⁻¹g in the scaled space.
        let u = g.component_div(&d);
        let curvature = quadratic_form(
            ne,
            &u.rows(0, dim).into_owned(),
            &u.rows(dim, nl).into_owned(),
        );
        let alpha = if curvature > 0.0 {
            g.norm_squared() / curvature
        } else {
            0.0
        };
        // A retry with a larger μ (failed factorisation) keeps the landmark term of `ne`.
        let step = loop {
            if *mu >= DOGLEG_MAX_MU {
                return None;
            }
            *factorizations += 1;
            if let Some(step) = solve_schur_cached(ne, *mu, ws) {
                break step;
            }
            *mu *= DOGLEG_MU_INCREASE;
        };
        let mut gn = DVector::zeros(dim + nl);
        gn.rows_mut(0, dim).copy_from(&step.dx);
        gn.rows_mut(dim, nl).copy_from(&step.dl);
        let gn = gn.component_mul(&d);
        Some(Self { d, g, gn, alpha })
    }

    /// Ceres `ComputeTraditionalDoglegStep`: the unscaled step and its scaled norm.
    pub(super) fn step(&self, radius: f64) -> (DVector<f64>, f64) {
        let gn_norm = self.gn.norm();
        let g_norm = self.g.norm();
        let (y, norm) = if gn_norm <= radius {
            (self.gn.clone(), gn_norm)
        } else if g_norm * self.alpha >= radius {
            (&self.g * (-radius / g_norm), radius)
        } else {
            // Point on the segment Cauchy point a = −αg → b = GN step with ‖·‖ = radius.
            let b_dot_a = -self.alpha * self.g.dot(&self.gn);
            let a_sq = (self.alpha * g_norm).powi(2);
            let b_minus_a_sq = a_sq - 2.0 * b_dot_a + gn_norm * gn_norm;
            let c = b_dot_a - a_sq;
            let disc = (c * c + b_minus_a_sq * (radius * radius - a_sq)).sqrt();
            let beta = if c <= 0.0 {
                (disc - c) / b_minus_a_sq
            } else {
                (radius * radius - a_sq) / (disc + c)
            };
            let y = &self.g * (-self.alpha * (1.0 - beta)) + &self.gn * beta;
            let n = y.norm();
            (y, n)
        };
        (y.component_div(&self.d), norm)
    }
}

/// Traditional dogleg (see [`super::TrustRegionStrategy::Dogleg`]), following Ceres's
/// `TrustRegionMinimizer` + `DoglegStrategy`: radius `½·min(r, ‖y‖)` on a rejected step (Ceres:
/// `½·r`; see the comment there; the next step reuses the cached Gauss–Newton step and Cauchy
/// point), radius `max(r, 3‖y‖)` when `ρ > 0.75`,
/// ×½ when an accepted step has `ρ < 0.25`; a step is accepted when `ρ > 1e-3`.
pub(super) fn solve_dogleg(
    problem: &Problem,
    vars: &mut Variables,
    opts: &SolverOptions,
) -> SolveSummary {
    let mut run = TrustRegionRun::start(problem, vars, opts);
    if !run.cost.is_finite() {
        return run.summary(Termination::Failed);
    }
    let mut termination = Termination::MaxIterations;
    let dim = run.ne.hxx.nrows();
    let mut radius = DOGLEG_INITIAL_RADIUS;
    let mut mu = DOGLEG_MIN_MU;
    let mut ws = SchurWorkspace::default();
    let mut cache: Option<DoglegCache> = None;
    let mut trial = vars.clone();
    while run.begin_iteration(&mut termination) {
        if cache.is_none() {
            cache = DoglegCache::new(&run.ne, &mut mu, &mut ws, &mut run.factorizations);
            if cache.is_none() {
                termination = Termination::Failed;
                break;
            }
        }
        let Some(c) = cache.as_ref() else { break };
        let (delta, y_norm) = c.step(radius);
        let step_norm = delta.norm();
        if run.step_is_negligible(step_norm, vars) {
            termination = Termination::Converged;
            break;
        }
        let dx = delta.rows(0, dim).into_owned();
        let dl = delta.rows(dim, delta.len() - dim).into_owned();
        let model_decrease = -(run.ne.gx.dot(&dx)
            + run
                .ne
                .landmarks
                .iter()
                .zip(dl.iter())
                .map(|(lm, d)| lm.gl * d)
                .sum::<f64>()
            + 0.5 * quadratic_form(&run.ne, &dx, &dl));
        let step = Step {
            dx,
            dl,
            model_decrease,
        };
        apply_step_into(vars, &step, &mut trial);
        let (rho, new_cost) = match evaluate_cost_with(problem, &trial, &mut run.lws) {
            Some(c) if model_decrease > 0.0 => ((run.cost - c) / model_decrease, c),
            _ => (f64::NEG_INFINITY, f64::INFINITY),
        };
        if rho > MIN_RELATIVE_DECREASE {
            if rho < 0.25 {
                radius *= 0.5;
            }
            if rho > 0.75 {
                radius = radius.max(3.0 * y_norm);
            }
            radius = radius.min(DOGLEG_MAX_RADIUS);
            mu = DOGLEG_MIN_MU.max(2.0 * mu / DOGLEG_MU_INCREASE);
            cache = None;
            if run.accept(vars, &mut trial, new_cost) {
                termination = Termination::Converged;
                break;
            }
        } else {
            // Ceres halves the radius itself; when the rejected step was a Gauss–Newton step
            // well inside the region that repeats the same step (one wasted iteration of the
            // 8 per halving). Shrinking from the rejected step's length (Nocedal & Wright,
            // Alg. 4.1, which uses ¼) makes every retry a new, shorter step.
            radius = 0.5 * radius.min(y_norm);
            if radius < DOGLEG_MIN_RADIUS {
                termination = Termination::Converged;
                break;
            }
        }
    }
    run.summary(termination)
}
