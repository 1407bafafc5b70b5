//! Levenberg–Marquardt on the dense normal equations of the window, with the inverse depths
//! eliminated by the Schur complement (Ceres `DENSE_SCHUR` as VINS configures it in
//! `Estimator::optimization`).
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
//! the time budget). Each attempted step counts as an iteration, as in Ceres.

use crate::factors::projection::{Extrinsics, ProjectionFactor};
use crate::factors::FrameFactor;
use crate::state::{FrameState, FrameTangent, FRAME_DIM};
use nalgebra::{DMatrix, DVector, Vector6};
use std::time::Instant;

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
}

impl Default for SolverOptions {
    fn default() -> Self {
        Self { max_iterations: 8, max_time_s: 0.04, initial_lambda: 1e-4, function_tolerance: 1e-6 }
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
}

/// The landmark column of the normal equations: `H_ll`, `g_l` and the non-zero `H_xl` blocks
/// (pose part of each observing frame).
#[derive(Debug, Clone, Default)]
pub struct LandmarkBlock {
    pub hll: f64,
    pub gl: f64,
    pub hxl: Vec<(usize, Vector6<f64>)>,
}

impl LandmarkBlock {
    fn add_hxl(&mut self, frame: usize, v: Vector6<f64>) {
        match self.hxl.iter_mut().find(|(f, _)| *f == frame) {
            Some((_, acc)) => *acc += v,
            None => self.hxl.push((frame, v)),
        }
    }
}

/// `H`, `g` at one linearisation point, landmarks kept separate for the Schur complement.
#[derive(Debug, Clone)]
pub struct NormalEquations {
    pub n_frames: usize,
    pub hxx: DMatrix<f64>,
    pub gx: DVector<f64>,
    pub landmarks: Vec<LandmarkBlock>,
    pub cost: f64,
}

/// Huber `(ρ(s), ρ'(s))` of a squared norm `s` (Ceres `HuberLoss`).
fn huber(s: f64, delta: Option<f64>) -> (f64, f64) {
    match delta {
        Some(d) if s > d * d => {
            let r = s.sqrt();
            (2.0 * d * r - d * d, d / r)
        }
        _ => (s, 1.0),
    }
}

/// Cost charged for a projection that cannot be evaluated (point behind the camera or
/// non-positive inverse depth): that of a whitened error of `sqrt_info` (one normalised unit,
/// about 45°). Without it a step that flips a point behind the camera would *lower* the cost by
/// dropping its term, and LM would accept it.
fn invalid_projection_cost(f: &ProjectionFactor, delta: Option<f64>) -> f64 {
    0.5 * huber(f.sqrt_info * f.sqrt_info, delta).0
}

/// Total cost `½ Σ ρ(‖r‖²)` of `vars`; `None` if any term is non-finite.
pub fn evaluate_cost(problem: &Problem, vars: &Variables) -> Option<f64> {
    let mut cost = 0.0;
    for f in &problem.frame_factors {
        if let Some(l) = f.linearize(&vars.frames) {
            cost += 0.5 * l.residual.norm_squared();
        }
    }
    for p in &problem.projections {
        cost += match p.residual(&vars.frames[p.i], &vars.frames[p.j], vars.inv_depths[p.landmark], &problem.extrinsics) {
            Some(r) => 0.5 * huber(r.norm_squared(), problem.huber).0,
            None => invalid_projection_cost(p, problem.huber),
        };
    }
    cost.is_finite().then_some(cost)
}

/// Builds the normal equations at `vars`. Factors that cannot be evaluated are left out (and
/// charged as in `evaluate_cost`).
pub fn linearize(problem: &Problem, vars: &Variables) -> NormalEquations {
    let n = vars.frames.len();
    let dim = n * FRAME_DIM;
    let mut hxx = DMatrix::zeros(dim, dim);
    let mut gx = DVector::zeros(dim);
    let mut landmarks = vec![LandmarkBlock::default(); vars.inv_depths.len()];
    let mut cost = 0.0;

    for f in &problem.frame_factors {
        if let Some(dn) = f.normal_equations(&vars.frames) {
            cost += dn.cost;
            for (ka, a) in f.frames().iter().enumerate() {
                let mut gseg = gx.rows_mut(a * FRAME_DIM, FRAME_DIM);
                gseg += dn.g.rows(ka * FRAME_DIM, FRAME_DIM);
                for (kb, b) in f.frames().iter().enumerate() {
                    let mut blk = hxx.view_mut((a * FRAME_DIM, b * FRAME_DIM), (FRAME_DIM, FRAME_DIM));
                    blk += dn.h.view((ka * FRAME_DIM, kb * FRAME_DIM), (FRAME_DIM, FRAME_DIM));
                }
            }
            continue;
        }
        let Some(lin) = f.linearize(&vars.frames) else { continue };
        cost += 0.5 * lin.residual.norm_squared();
        let frames = f.frames();
        for (a, ja) in frames.iter().zip(&lin.jacobians) {
            let ga = ja.transpose() * &lin.residual;
            let mut gseg = gx.rows_mut(a * FRAME_DIM, FRAME_DIM);
            gseg += ga;
            for (b, jb) in frames.iter().zip(&lin.jacobians) {
                let hab = ja.transpose() * jb;
                let mut blk = hxx.view_mut((a * FRAME_DIM, b * FRAME_DIM), (FRAME_DIM, FRAME_DIM));
                blk += hab;
            }
        }
    }

    for p in &problem.projections {
        let (xi, xj) = (&vars.frames[p.i], &vars.frames[p.j]);
        let Some(lin) = p.linearize(xi, xj, vars.inv_depths[p.landmark], &problem.extrinsics) else {
            cost += invalid_projection_cost(p, problem.huber);
            continue;
        };
        let (rho, rho1) = huber(lin.residual.norm_squared(), problem.huber);
        cost += 0.5 * rho;
        let w = rho1.sqrt();
        let r = lin.residual * w;
        let (ji, jj, jl) = (lin.j_i * w, lin.j_j * w, lin.j_rho * w);
        let blocks = [(p.i, ji), (p.j, jj)];
        for (a, ja) in &blocks {
            let mut gseg = gx.rows_mut(a * FRAME_DIM, 6);
            gseg += ja.transpose() * r;
            for (b, jb) in &blocks {
                let mut blk = hxx.view_mut((a * FRAME_DIM, b * FRAME_DIM), (6, 6));
                blk += ja.transpose() * jb;
            }
        }
        let lm = &mut landmarks[p.landmark];
        lm.hll += jl.norm_squared();
        lm.gl += jl.dot(&r);
        lm.add_hxl(p.i, ji.transpose() * jl);
        lm.add_hxl(p.j, jj.transpose() * jl);
    }
    NormalEquations { n_frames: n, hxx, gx, landmarks, cost }
}

/// Ceres's LM diagonal: `clamp(diag, 1e-6, 1e32)`.
fn damping_diag(x: f64) -> f64 {
    x.clamp(1e-6, 1e32)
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

/// Solves the damped system with the landmarks eliminated by the Schur complement.
pub fn solve_schur(ne: &NormalEquations, lambda: f64) -> Option<Step> {
    let dim = ne.hxx.nrows();
    let mut s = ne.hxx.clone();
    for k in 0..dim {
        s[(k, k)] += lambda * damping_diag(ne.hxx[(k, k)]);
    }
    let mut g = ne.gx.clone();
    for lm in &ne.landmarks {
        if lm.hll <= 0.0 {
            continue;
        }
        let hd = lm.hll + lambda * damping_diag(lm.hll);
        for (a, va) in &lm.hxl {
            let mut gseg = g.rows_mut(a * FRAME_DIM, 6);
            gseg -= va * (lm.gl / hd);
            for (b, vb) in &lm.hxl {
                let mut blk = s.view_mut((a * FRAME_DIM, b * FRAME_DIM), (6, 6));
                blk -= va * vb.transpose() / hd;
            }
        }
    }
    let chol = s.cholesky()?;
    let dx = -chol.solve(&g);
    if !dx.iter().all(|x| x.is_finite()) {
        return None;
    }
    let mut dl = DVector::zeros(ne.landmarks.len());
    let mut model = 0.0;
    for (k, lm) in ne.landmarks.iter().enumerate() {
        if lm.hll <= 0.0 {
            continue;
        }
        let d = damping_diag(lm.hll);
        let hd = lm.hll + lambda * d;
        let coupling: f64 = lm.hxl.iter().map(|(a, va)| va.dot(&dx.rows(a * FRAME_DIM, 6))).sum();
        dl[k] = -(lm.gl + coupling) / hd;
        model += lambda * d * dl[k] * dl[k] - lm.gl * dl[k];
    }
    for k in 0..dim {
        model += lambda * damping_diag(ne.hxx[(k, k)]) * dx[k] * dx[k] - ne.gx[k] * dx[k];
    }
    Some(Step { dx, dl, model_decrease: 0.5 * model })
}

/// Reference solve of the same damped system with every landmark as an explicit variable
/// (dense LU on the full matrix). Used by tests to check the Schur path.
pub fn solve_dense(ne: &NormalEquations, lambda: f64) -> Option<Step> {
    let dim = ne.hxx.nrows();
    let nl = ne.landmarks.len();
    let mut h = DMatrix::zeros(dim + nl, dim + nl);
    let mut g = DVector::zeros(dim + nl);
    h.view_mut((0, 0), (dim, dim)).copy_from(&ne.hxx);
    g.rows_mut(0, dim).copy_from(&ne.gx);
    for (k, lm) in ne.landmarks.iter().enumerate() {
        // Landmarks without observations get a unit diagonal so the system stays regular.
        h[(dim + k, dim + k)] = if lm.hll > 0.0 { lm.hll } else { 1.0 };
        g[dim + k] = lm.gl;
        for (a, va) in &lm.hxl {
            for r in 0..6 {
                h[(a * FRAME_DIM + r, dim + k)] = va[r];
                h[(dim + k, a * FRAME_DIM + r)] = va[r];
            }
        }
    }
    let mut hd = h.clone();
    for k in 0..dim + nl {
        let base = if k < dim { ne.hxx[(k, k)] } else { ne.landmarks[k - dim].hll };
        if k >= dim && ne.landmarks[k - dim].hll <= 0.0 {
            continue;
        }
        hd[(k, k)] += lambda * damping_diag(base);
    }
    let d = -hd.lu().solve(&g)?;
    let dx = d.rows(0, dim).into_owned();
    let dl = d.rows(dim, nl).into_owned();
    let model = -(g.dot(&d) + 0.5 * d.dot(&(&h * &d)));
    Some(Step { dx, dl, model_decrease: model })
}

/// `vars ⊞ step`.
pub fn apply_step(vars: &Variables, step: &Step) -> Variables {
    let frames = vars
        .frames
        .iter()
        .enumerate()
        .map(|(k, f)| f.retract(&FrameTangent::from_iterator(step.dx.rows(k * FRAME_DIM, FRAME_DIM).iter().cloned())))
        .collect();
    let inv_depths = vars.inv_depths.iter().zip(step.dl.iter()).map(|(r, d)| r + d).collect();
    Variables { frames, inv_depths }
}

/// Runs LM from `vars` (updated in place to the best accepted estimate).
pub fn solve(problem: &Problem, vars: &mut Variables, opts: &SolverOptions) -> SolveSummary {
    let start = Instant::now();
    let mut ne = linearize(problem, vars);
    let initial_cost = ne.cost;
    let mut cost = ne.cost;
    let mut lambda = opts.initial_lambda;
    let mut nu = 2.0;
    let mut accepted = 0;
    let mut iterations = 0;
    let mut termination = Termination::MaxIterations;
    if !cost.is_finite() {
        return SolveSummary { iterations, accepted, initial_cost, final_cost: cost, time_s: 0.0, termination: Termination::Failed };
    }
    let mut failures = 0;
    while iterations < opts.max_iterations {
        if start.elapsed().as_secs_f64() > opts.max_time_s {
            termination = Termination::MaxTime;
            break;
        }
        iterations += 1;
        let Some(step) = solve_schur(&ne, lambda) else {
            lambda *= nu;
            nu *= 2.0;
            failures += 1;
            if failures > 10 {
                termination = Termination::Failed;
                break;
            }
            continue;
        };
        let trial = apply_step(vars, &step);
        let new_cost = evaluate_cost(problem, &trial);
        let (ok, new_cost) = match new_cost {
            Some(c) if step.model_decrease > 0.0 && c < cost => (true, c),
            _ => (false, f64::INFINITY),
        };
        if ok {
            let rho = (cost - new_cost) / step.model_decrease;
            lambda *= (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3));
            lambda = lambda.max(1e-12);
            nu = 2.0;
            let rel = (cost - new_cost) / cost.max(1e-300);
            *vars = trial;
            cost = new_cost;
            accepted += 1;
            if rel < opts.function_tolerance {
                termination = Termination::Converged;
                break;
            }
            if iterations < opts.max_iterations {
                ne = linearize(problem, vars);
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
    SolveSummary { iterations, accepted, initial_cost, final_cost: cost, time_s: start.elapsed().as_secs_f64(), termination }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::factors::imu::ImuFactor;
    use crate::factors::prior::MarginalizationPrior;
    use crate::preintegration::{ImuNoise, Preintegration};
    use crate::synthetic::{LandmarkScene, LissajousTrajectory};
    use nalgebra::Vector3;
    use rand::{RngExt, SeedableRng};

    /// A synthetic window: true states at 10 Hz, preintegrations from noise-free 1 kHz IMU,
    /// exact projections of a landmark shell, inverse depths from the truth.
    pub struct Window {
        pub truth: Vec<FrameState>,
        pub pre: Vec<Preintegration>,
        pub projections: Vec<ProjectionFactor>,
        pub true_inv_depths: Vec<f64>,
        pub extrinsics: Extrinsics,
    }

    pub fn synthetic_window(n_frames: usize, seed: u64) -> Window {
        let tr = LissajousTrajectory::gentle();
        let t0 = 1.0;
        let dt = 0.1;
        let times: Vec<f64> = (0..n_frames).map(|k| t0 + k as f64 * dt).collect();
        let truth: Vec<FrameState> = times
            .iter()
            .map(|&t| {
                let s = tr.state(t);
                FrameState { t, p: s.p, q: s.q, v: s.v, ba: Vector3::zeros(), bg: Vector3::zeros() }
            })
            .collect();
        let noise = ImuNoise { acc_n: 0.08, gyr_n: 0.004, acc_w: 0.02, gyr_w: 5e-4 };
        let pre = times
            .windows(2)
            .map(|w| {
                let s = tr.imu(w[0], w[1], 1000.0);
                let mut p = Preintegration::new(s[0].acc_m_s2, s[0].gyro_rad_s, Vector3::zeros(), Vector3::zeros(), noise);
                for k in s.windows(2) {
                    p.push(k[1].t_s - k[0].t_s, k[1].acc_m_s2, k[1].gyro_rad_s).unwrap();
                }
                p
            })
            .collect();
        let scene = LandmarkScene::random_shell(400, truth[0].p, 3.0, 8.0, seed);
        let ext = Extrinsics::from_isometry(&scene.imu_from_cam);
        let obs: Vec<_> = truth.iter().map(|s| scene.observe(s.t, &s.p, &s.q)).collect();
        let mut projections = Vec::new();
        let mut true_inv_depths = Vec::new();
        for (id, l) in scene.landmarks.iter().enumerate() {
            let seen: Vec<(usize, Vector3<f64>)> = obs
                .iter()
                .enumerate()
                .filter_map(|(k, f)| f.features.iter().find(|o| o.id == id as u64).map(|o| (k, Vector3::new(o.x, o.y, 1.0))))
                .collect();
            if seen.len() < 4 {
                continue;
            }
            let (a, pts_a) = seen[0];
            let pc = (nalgebra::Isometry3::from_parts(truth[a].p.into(), truth[a].q) * scene.imu_from_cam).inverse() * nalgebra::Point3::from(*l);
            let lm = true_inv_depths.len();
            true_inv_depths.push(1.0 / pc.z);
            for &(k, pts) in &seen[1..] {
                projections.push(ProjectionFactor { i: a, j: k, landmark: lm, pts_i: pts_a, pts_j: pts, sqrt_info: 460.0 / 1.5 });
            }
        }
        Window { truth, pre, projections, true_inv_depths, extrinsics: ext }
    }

    pub fn window_problem<'a>(w: &'a Window, anchor: bool) -> Problem<'a> {
        let mut frame_factors: Vec<Box<dyn FrameFactor + 'a>> = Vec::new();
        for (k, p) in w.pre.iter().enumerate() {
            frame_factors.push(Box::new(ImuFactor::new(k, k + 1, p).unwrap()));
        }
        if anchor {
            // Gauge: the first frame's pose, plus the biases (unobservable in 1 s otherwise).
            let mut sig = [1e-3; 15];
            for s in sig.iter_mut().skip(6).take(3) {
                *s = f64::INFINITY;
            }
            frame_factors.push(Box::new(MarginalizationPrior::from_state_prior(0, w.truth[0], &sig)));
        }
        Problem { frame_factors, projections: w.projections.clone(), extrinsics: w.extrinsics, huber: Some(1.0) }
    }

    fn perturbed_start(w: &Window, seed: u64) -> Variables {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let frames = w
            .truth
            .iter()
            .enumerate()
            .map(|(k, s)| {
                if k == 0 {
                    return *s;
                }
                let d = FrameTangent::from_fn(|i, _| {
                    let scale = [0.05, 0.02, 0.05, 0.0, 0.0][i / 3];
                    scale * rng.random_range(-1.0..1.0)
                });
                s.retract(&d)
            })
            .collect();
        let inv_depths = w.true_inv_depths.iter().map(|r| r * rng.random_range(0.8..1.25)).collect();
        Variables { frames, inv_depths }
    }

    /// Noise-free window, perturbed start: LM recovers the truth exactly.
    #[test]
    fn noise_free_window_is_recovered_exactly() {
        let w = synthetic_window(11, 1);
        assert!(w.true_inv_depths.len() > 50, "{} landmarks", w.true_inv_depths.len());
        let problem = window_problem(&w, true);
        let mut vars = perturbed_start(&w, 2);
        let opts = SolverOptions { max_iterations: 30, max_time_s: 10.0, function_tolerance: 1e-14, ..Default::default() };
        let summary = solve(&problem, &mut vars, &opts);
        assert!(summary.final_cost < 1e-6 * summary.initial_cost, "{summary:?}");
        for (e, t) in vars.frames.iter().zip(&w.truth) {
            assert!((e.p - t.p).norm() < 1e-5, "p {}", (e.p - t.p).norm());
            assert!(e.q.angle_to(&t.q) < 1e-6);
            assert!((e.v - t.v).norm() < 1e-4, "v {}", (e.v - t.v).norm());
        }
        for (e, t) in vars.inv_depths.iter().zip(&w.true_inv_depths) {
            assert!((e - t).abs() < 1e-5 * t.max(0.1), "rho {e} vs {t}");
        }
    }

    /// The Schur path and the dense path solve the same damped system.
    #[test]
    fn schur_and_dense_steps_agree() {
        let w = synthetic_window(6, 3);
        let problem = window_problem(&w, true);
        let vars = perturbed_start(&w, 4);
        let ne = linearize(&problem, &vars);
        for &lambda in &[0.0, 1e-4, 1e-1] {
            let a = solve_schur(&ne, lambda).unwrap();
            let b = solve_dense(&ne, lambda).unwrap();
            let ex = (&a.dx - &b.dx).norm() / b.dx.norm();
            let el = (&a.dl - &b.dl).norm() / b.dl.norm();
            assert!(ex < 1e-7 && el < 1e-7, "λ={lambda}: {ex} {el}");
            assert!((a.model_decrease - b.model_decrease).abs() < 1e-6 * b.model_decrease.abs(), "{} {}", a.model_decrease, b.model_decrease);
        }
    }

    /// The normal equations are those of the stacked residual: g equals the gradient of the
    /// cost by finite differences.
    #[test]
    fn gradient_matches_cost_finite_differences() {
        let w = synthetic_window(4, 5);
        let problem = window_problem(&w, true);
        let vars = perturbed_start(&w, 6);
        let ne = linearize(&problem, &vars);
        let h = 1e-6;
        for k in (0..ne.gx.len()).step_by(7) {
            let mut s = Step { dx: DVector::zeros(ne.gx.len()), dl: DVector::zeros(vars.inv_depths.len()), model_decrease: 0.0 };
            s.dx[k] = h;
            let cp = evaluate_cost(&problem, &apply_step(&vars, &s)).unwrap();
            s.dx[k] = -h;
            let cm = evaluate_cost(&problem, &apply_step(&vars, &s)).unwrap();
            let fd = (cp - cm) / (2.0 * h);
            assert!((fd - ne.gx[k]).abs() < 1e-4 * ne.gx[k].abs().max(1.0), "g[{k}] {fd} vs {}", ne.gx[k]);
        }
    }

    #[test]
    fn degenerate_problems_do_not_panic() {
        // No factors at all: singular system, reported, state unchanged.
        let problem = Problem { frame_factors: vec![], projections: vec![], extrinsics: Extrinsics::from_isometry(&crate::synthetic::forward_camera()), huber: Some(1.0) };
        let mut vars = Variables { frames: vec![FrameState::identity(0.0); 3], inv_depths: vec![] };
        let s = solve(&problem, &mut vars, &SolverOptions::default());
        assert!(vars.frames.iter().all(|f| f.is_finite()));
        assert!(s.final_cost == 0.0);
    }
}

/// Timing of the solver's parts on a synthetic 11-frame window (used by
/// `examples/bench_solver.rs`; a benchmark, not a test).
#[doc(hidden)]
pub mod bench {
    use super::*;
    use crate::factors::imu::ImuFactor;
    use crate::factors::prior::MarginalizationPrior;
    use crate::preintegration::{ImuNoise, Preintegration};
    use crate::synthetic::{LandmarkScene, LissajousTrajectory};
    use nalgebra::Vector3;

    pub fn run() {
        let tr = LissajousTrajectory::gentle();
        let times: Vec<f64> = (0..11).map(|k| 1.0 + k as f64 * 0.1).collect();
        let truth: Vec<FrameState> = times
            .iter()
            .map(|&t| {
                let s = tr.state(t);
                FrameState { t, p: s.p, q: s.q, v: s.v, ba: Vector3::zeros(), bg: Vector3::zeros() }
            })
            .collect();
        let noise = ImuNoise { acc_n: 0.08, gyr_n: 0.004, acc_w: 0.02, gyr_w: 5e-4 };
        let pre: Vec<Preintegration> = times
            .windows(2)
            .map(|w| {
                let s = tr.imu(w[0], w[1], 1000.0);
                let mut p = Preintegration::new(s[0].acc_m_s2, s[0].gyro_rad_s, Vector3::zeros(), Vector3::zeros(), noise);
                for k in s.windows(2) {
                    p.push(k[1].t_s - k[0].t_s, k[1].acc_m_s2, k[1].gyro_rad_s).unwrap();
                }
                p
            })
            .collect();
        let scene = LandmarkScene::random_shell(3000, truth[0].p, 3.0, 8.0, 1);
        let ext = Extrinsics::from_isometry(&scene.imu_from_cam);
        let obs: Vec<_> = truth.iter().map(|s| scene.observe(s.t, &s.p, &s.q)).collect();
        let mut projections = Vec::new();
        let mut rhos = Vec::new();
        for id in 0..scene.landmarks.len() {
            let seen: Vec<_> = obs.iter().enumerate().filter_map(|(k, f)| f.features.iter().find(|o| o.id == id as u64).map(|o| (k, Vector3::new(o.x, o.y, 1.0)))).collect();
            if seen.len() < 4 {
                continue;
            }
            let lm = rhos.len();
            rhos.push(0.2);
            for &(k, p) in &seen[1..] {
                projections.push(ProjectionFactor { i: seen[0].0, j: k, landmark: lm, pts_i: seen[0].1, pts_j: p, sqrt_info: 306.7 });
            }
        }
        let mut ff: Vec<Box<dyn FrameFactor>> = Vec::new();
        for (k, p) in pre.iter().enumerate() {
            ff.push(Box::new(ImuFactor::new(k, k + 1, p).unwrap()));
        }
        // A dense prior over frames 0..9 as after marginalization.
        let m = 150;
        let jac = DMatrix::from_fn(m, 150, |r, c| if r == c { 10.0 } else { 0.01 * ((r * 7 + c * 3) % 11) as f64 });
        ff.push(Box::new(MarginalizationPrior::new((0..10).collect(), truth[..10].to_vec(), jac, DVector::zeros(m))));
        let problem = Problem { frame_factors: ff, projections, extrinsics: ext, huber: Some(1.0) };
        let vars = Variables { frames: truth.clone(), inv_depths: rhos };
        println!("{} landmarks, {} projections", vars.inv_depths.len(), problem.projections.len());
        let reps = 50;
        let t = Instant::now();
        let mut ne = linearize(&problem, &vars);
        for _ in 1..reps {
            ne = linearize(&problem, &vars);
        }
        println!("linearize      {:.3} ms", t.elapsed().as_secs_f64() * 1e3 / reps as f64);
        let t = Instant::now();
        for _ in 0..reps {
            std::hint::black_box(solve_schur(&ne, 1e-4));
        }
        println!("solve_schur    {:.3} ms", t.elapsed().as_secs_f64() * 1e3 / reps as f64);
        let t = Instant::now();
        for _ in 0..reps {
            std::hint::black_box(evaluate_cost(&problem, &vars));
        }
        println!("evaluate_cost  {:.3} ms", t.elapsed().as_secs_f64() * 1e3 / reps as f64);
        let t = Instant::now();
        let mut v = vars.clone();
        let s = solve(&problem, &mut v, &SolverOptions { max_time_s: f64::INFINITY, function_tolerance: 0.0, ..Default::default() });
        println!("solve (8 it)   {:.3} ms, {s:?}", t.elapsed().as_secs_f64() * 1e3);
    }
}
