//! Unit tests of the solver: each optimised path against its straightforward reference.

use super::dogleg::{DOGLEG_MIN_MU, DoglegCache};
use super::linearize::{huber, invalid_projection_cost};
use super::testbed::{Gauge, Window, solve_dense, synthetic_window, window_problem};
use super::*;
use crate::factors::projection::Extrinsics;
use crate::state::FrameTangent;
use crate::state::{FRAME_DIM, FrameState};
use nalgebra::{DMatrix, DVector};
use rand::{RngExt, SeedableRng};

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
    let inv_depths = w
        .true_inv_depths
        .iter()
        .map(|r| r * rng.random_range(0.8..1.25))
        .collect();
    Variables { frames, inv_depths }
}

/// Noise-free window, perturbed start: LM recovers the truth exactly.
#[test]
fn noise_free_window_is_recovered_exactly() {
    let w = synthetic_window(11, 400, 1);
    assert!(
        w.true_inv_depths.len() > 50,
        "{} landmarks",
        w.true_inv_depths.len()
    );
    let problem = window_problem(&w, Gauge::AnchorFirstFrame);
    let mut vars = perturbed_start(&w, 2);
    let opts = SolverOptions {
        max_iterations: 30,
        max_time_s: 10.0,
        function_tolerance: 1e-14,
        ..Default::default()
    };
    let summary = solve(&problem, &mut vars, &opts);
    assert!(
        summary.final_cost < 1e-6 * summary.initial_cost,
        "{summary:?}"
    );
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
    let w = synthetic_window(6, 400, 3);
    let problem = window_problem(&w, Gauge::AnchorFirstFrame);
    let vars = perturbed_start(&w, 4);
    let ne = linearize(&problem, &vars);
    for &lambda in &[0.0, 1e-4, 1e-1] {
        let a = solve_schur(&ne, lambda).unwrap();
        let b = solve_dense(&ne, lambda).unwrap();
        let ex = (&a.dx - &b.dx).norm() / b.dx.norm();
        let el = (&a.dl - &b.dl).norm() / b.dl.norm();
        assert!(ex < 1e-7 && el < 1e-7, "λ={lambda}: {ex} {el}");
        assert!(
            (a.model_decrease - b.model_decrease).abs() < 1e-6 * b.model_decrease.abs(),
            "{} {}",
            a.model_decrease,
            b.model_decrease
        );
    }
}

/// The normal equations are those of the stacked residual: g equals the gradient of the
/// cost by finite differences.
#[test]
fn gradient_matches_cost_finite_differences() {
    let w = synthetic_window(4, 400, 5);
    let problem = window_problem(&w, Gauge::AnchorFirstFrame);
    let vars = perturbed_start(&w, 6);
    let ne = linearize(&problem, &vars);
    let h = 1e-6;
    for k in (0..ne.gx.len()).step_by(7) {
        let mut s = Step {
            dx: DVector::zeros(ne.gx.len()),
            dl: DVector::zeros(vars.inv_depths.len()),
            model_decrease: 0.0,
        };
        s.dx[k] = h;
        let cp = evaluate_cost(&problem, &apply_step(&vars, &s)).unwrap();
        s.dx[k] = -h;
        let cm = evaluate_cost(&problem, &apply_step(&vars, &s)).unwrap();
        let fd = (cp - cm) / (2.0 * h);
        assert!(
            (fd - ne.gx[k]).abs() < 1e-4 * ne.gx[k].abs().max(1.0),
            "g[{k}] {fd} vs {}",
            ne.gx[k]
        );
    }
}

#[test]
fn degenerate_problems_do_not_panic() {
    // No factors at all: singular system, reported, state unchanged.
    let problem = Problem {
        frame_factors: vec![],
        projections: vec![],
        extrinsics: Extrinsics::from_isometry(&crate::synthetic::forward_camera()),
        huber: Some(1.0),
    };
    let mut vars = Variables {
        frames: vec![FrameState::identity(0.0); 3],
        inv_depths: vec![],
    };
    let s = solve(&problem, &mut vars, &SolverOptions::default());
    assert!(vars.frames.iter().all(|f| f.is_finite()));
    assert!(s.final_cost == 0.0);
}

/// The normal equations as the solver built them before the fixed-size accumulation: every
/// factor's blocks added through dynamic views, projections through the quaternion path,
/// frame factors through their stacked Jacobians (no `normal_equations` shortcut except the
/// prior's, whose explicit residual has `m` rows). The reference for the optimised builder.
fn reference_linearize(problem: &Problem, vars: &Variables) -> NormalEquations {
    let n = vars.frames.len();
    let dim = n * FRAME_DIM;
    let mut hxx = DMatrix::zeros(dim, dim);
    let mut gx = DVector::zeros(dim);
    let mut landmarks = vec![LandmarkBlock::default(); vars.inv_depths.len()];
    let mut cost = 0.0;
    for f in &problem.frame_factors {
        let Some(lin) = f.linearize(&vars.frames) else {
            continue;
        };
        cost += 0.5 * lin.residual.norm_squared();
        let frames = f.frames();
        for (a, ja) in frames.iter().zip(&lin.jacobians) {
            let mut gseg = gx.rows_mut(a * FRAME_DIM, FRAME_DIM);
            gseg += ja.transpose() * &lin.residual;
            for (b, jb) in frames.iter().zip(&lin.jacobians) {
                let mut blk = hxx.view_mut((a * FRAME_DIM, b * FRAME_DIM), (FRAME_DIM, FRAME_DIM));
                blk += ja.transpose() * jb;
            }
        }
    }
    for p in &problem.projections {
        let (xi, xj) = (&vars.frames[p.i], &vars.frames[p.j]);
        // Independent of `FramePose`: the chain of the projection module doc on quaternions.
        let rho = vars.inv_depths[p.landmark];
        let p_bj = xj.q.inverse()
            * (xi.q * (problem.extrinsics.ric * (p.pts_i / rho) + problem.extrinsics.tic) + xi.p
                - xj.p);
        assert!(
            (problem.extrinsics.ric.transpose() * (p_bj - problem.extrinsics.tic)
                - p.point_in_target(xi, xj, rho, &problem.extrinsics).unwrap())
            .norm()
                < 1e-9
        );
        let Some(lin) = p.linearize(xi, xj, rho, &problem.extrinsics) else {
            cost += invalid_projection_cost(p, problem.huber);
            continue;
        };
        let (rh, rho1) = huber(lin.residual.norm_squared(), problem.huber);
        cost += 0.5 * rh;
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
    let mut ne = NormalEquations {
        n_frames: n,
        hxx,
        gx,
        landmarks,
        cost,
        generation: 0,
    };
    ne.mark_changed();
    ne
}

/// A dense prior over all frames but the newest, as marginalization leaves it (so the
/// reduced system is dense like the estimator's).
fn dense_prior(w: &Window) -> crate::factors::prior::MarginalizationPrior {
    let k = w.truth.len() - 1;
    let m = k * FRAME_DIM;
    let mut g = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let jac = DMatrix::from_fn(m, m, |r, c| {
        if r == c {
            30.0
        } else {
            g.random_range(-1.0..1.0)
        }
    });
    let res = DVector::from_fn(m, |_, _| g.random_range(-1.0..1.0));
    let lin = w.truth[..k]
        .iter()
        .map(|s| s.retract(&FrameTangent::from_fn(|i, _| 1e-3 * (i as f64 - 7.0))))
        .collect();
    crate::factors::prior::MarginalizationPrior::new((0..k).collect(), lin, jac, res)
}

/// The optimised normal-equation builder equals the reference accumulation, on a window
/// with IMU factors, a dense prior and ~1000 Huber-weighted projections (some in the Huber
/// region: the start is perturbed).
#[test]
fn normal_equations_match_the_reference_accumulation() {
    let w = synthetic_window(11, 400, 12);
    let mut problem = window_problem(&w, Gauge::AnchorFirstFrame);
    problem.frame_factors.push(Box::new(dense_prior(&w)));
    let vars = perturbed_start(&w, 13);
    let a = linearize(&problem, &vars);
    let b = reference_linearize(&problem, &vars);
    assert!(
        problem.projections.len() > 500,
        "{} projections",
        problem.projections.len()
    );
    let eh = (&a.hxx - &b.hxx).norm() / b.hxx.norm();
    let eg = (&a.gx - &b.gx).norm() / b.gx.norm();
    assert!(eh < 1e-12 && eg < 1e-12, "H {eh} g {eg}");
    assert!(
        (a.cost - b.cost).abs() < 1e-12 * b.cost,
        "{} {}",
        a.cost,
        b.cost
    );
    // The cost of a trial point (`FrameFactor::cost`, cached poses) is the builder's cost.
    let c = evaluate_cost(&problem, &vars).unwrap();
    assert!((c - b.cost).abs() < 1e-11 * b.cost, "{c} {}", b.cost);
    for (la, lb) in a.landmarks.iter().zip(&b.landmarks) {
        assert!(
            (la.hll - lb.hll).abs() <= 1e-12 * lb.hll
                && (la.gl - lb.gl).abs() <= 1e-10 * lb.hll.sqrt().max(lb.gl.abs())
        );
        assert_eq!(la.hxl.len(), lb.hxl.len());
        for ((fa, va), (fb, vb)) in la.hxl.iter().zip(&lb.hxl) {
            assert_eq!(fa, fb);
            assert!((va - vb).norm() <= 1e-12 * vb.norm().max(1e-300));
        }
    }
}

/// LM as it was before the optimised linear algebra: reference normal equations, the dense
/// LU solve with every landmark explicit and the explicit-residual cost, same damping logic.
fn reference_lm(problem: &Problem, vars: &mut Variables, iterations: usize) {
    let explicit_cost = |v: &Variables| -> f64 { reference_linearize(problem, v).cost };
    let mut ne = reference_linearize(problem, vars);
    let mut cost = ne.cost;
    let (mut lambda, mut nu) = (SolverOptions::default().initial_lambda, 2.0);
    for _ in 0..iterations {
        let step = solve_dense(&ne, lambda).unwrap();
        let trial = apply_step(vars, &step);
        let c = explicit_cost(&trial);
        if step.model_decrease > 0.0 && c < cost {
            let rho = (cost - c) / step.model_decrease;
            lambda = (lambda * (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3))).max(1e-12);
            nu = 2.0;
            *vars = trial;
            cost = c;
            ne = reference_linearize(problem, vars);
        } else {
            lambda *= nu;
            nu *= 2.0;
        }
    }
}

/// The optimised solver reaches the same solution as the reference LM on a synthetic window
/// with a dense prior and a perturbed start (8 iterations each, no early stop): states within
/// 1e-9 m / rad / m/s, inverse depths within 1e-9 relative. Both run the same damping
/// logic, so only round-off separates them.
#[test]
fn optimised_solver_gives_the_reference_solution() {
    let w = synthetic_window(11, 400, 14);
    let mut problem = window_problem(&w, Gauge::AnchorFirstFrame);
    problem.frame_factors.push(Box::new(dense_prior(&w)));
    let start = perturbed_start(&w, 15);
    let mut a = start.clone();
    let opts = SolverOptions {
        max_time_s: f64::INFINITY,
        function_tolerance: 0.0,
        parameter_tolerance: 0.0,
        strategy: TrustRegionStrategy::LevenbergMarquardt,
        ..Default::default()
    };
    let s = solve(&problem, &mut a, &opts);
    assert_eq!(s.iterations, 8, "{s:?}");
    // LM factorises once per trial step, accepted or not.
    assert_eq!(s.factorizations, 8, "{s:?}");
    let mut b = start;
    reference_lm(&problem, &mut b, 8);
    for (x, y) in a.frames.iter().zip(&b.frames) {
        let d = x.local(y);
        assert!(d.norm() < 1e-9, "{}", d.norm());
    }
    for (x, y) in a.inv_depths.iter().zip(&b.inv_depths) {
        assert!((x - y).abs() < 1e-9 * y.abs(), "{x} {y}");
    }
}

/// Dogleg converges to the minimum the reference LM finds (same window with a dense prior,
/// so the minimum is not the noise-free truth), and its rejected steps cost no
/// factorisation: at most one per linearisation, i.e. `accepted + 1`.
#[test]
fn dogleg_reaches_the_reference_minimum_without_refactorising_rejected_steps() {
    let w = synthetic_window(11, 400, 14);
    let mut problem = window_problem(&w, Gauge::AnchorFirstFrame);
    problem.frame_factors.push(Box::new(dense_prior(&w)));
    let mut rejected = 0;
    for seed in [15, 16, 17] {
        let start = perturbed_start(&w, seed);
        let mut a = start.clone();
        let opts = SolverOptions {
            max_iterations: 60,
            max_time_s: f64::INFINITY,
            function_tolerance: 0.0,
            parameter_tolerance: 0.0,
            strategy: TrustRegionStrategy::Dogleg,
            ..Default::default()
        };
        let s = solve(&problem, &mut a, &opts);
        assert!(s.factorizations <= s.accepted + 1, "{s:?}");
        rejected += s.iterations - s.accepted;
        let mut b = start;
        reference_lm(&problem, &mut b, 60);
        let cost_b = evaluate_cost(&problem, &b).unwrap();
        assert!(
            (s.final_cost - cost_b).abs() <= 1e-9 * cost_b.max(1e-12),
            "{} {cost_b}",
            s.final_cost
        );
        for (x, y) in a.frames.iter().zip(&b.frames) {
            let d = x.local(y);
            assert!(d.norm() < 1e-6, "{}", d.norm());
        }
        for (x, y) in a.inv_depths.iter().zip(&b.inv_depths) {
            assert!((x - y).abs() < 1e-6 * y.abs(), "{x} {y}");
        }
    }
    // The runs must exercise the rejected-step path the bound above is about.
    assert!(rejected > 0, "no rejected step");
}

/// The dogleg step of one linearisation: inside the trust region it is the Gauss–Newton
/// step (the Schur solve with μ = 1e-8), on a tiny radius it is the scaled steepest-descent
/// direction of length `radius` (in the scaled variables), and in between its scaled norm
/// equals the radius.
#[test]
fn dogleg_step_cases_match_hand_formulas() {
    let w = synthetic_window(6, 60, 3);
    let problem = window_problem(&w, Gauge::AnchorFirstFrame);
    let vars = perturbed_start(&w, 4);
    let ne = linearize(&problem, &vars);
    let mut mu = DOGLEG_MIN_MU;
    let mut count = 0;
    let c = DoglegCache::new(&ne, &mut mu, &mut SchurWorkspace::default(), &mut count).unwrap();
    assert_eq!(count, 1);
    let gn = solve_dense(&ne, DOGLEG_MIN_MU).unwrap();
    let dim = ne.hxx.nrows();
    let (big, _) = c.step(1e30);
    for k in 0..dim {
        assert!((big[k] - gn.dx[k]).abs() < 1e-8 * (1.0 + gn.dx[k].abs()));
    }
    let r = 1e-9;
    let (small, n) = c.step(r);
    assert!((n - r).abs() < 1e-15);
    let scaled = small.component_mul(&c.d);
    assert!((scaled.norm() - r).abs() < 1e-12 * r);
    let cos = -scaled.dot(&c.g) / (scaled.norm() * c.g.norm());
    assert!((cos - 1.0).abs() < 1e-9, "{cos}");
    let mid = 0.5 * (c.alpha * c.g.norm() + c.gn.norm());
    if c.alpha * c.g.norm() < mid && mid < c.gn.norm() {
        let (s, n) = c.step(mid);
        assert!((s.component_mul(&c.d).norm() - mid).abs() < 1e-9 * mid);
        assert!((n - mid).abs() < 1e-9 * mid);
    }
}

/// A prior shaped like the estimator's after MARGIN_OLD: dense over the poses of frames
/// 0..n−2 and the speed/biases of frame 0, exactly zero on the other speed/bias columns.
fn estimator_like_prior(w: &Window) -> crate::factors::prior::MarginalizationPrior {
    let k = w.truth.len() - 1;
    let m = k * FRAME_DIM;
    let mut g = rand_chacha::ChaCha8Rng::seed_from_u64(21);
    let structural = |c: usize| c % FRAME_DIM < 6 || c < FRAME_DIM;
    let jac = DMatrix::from_fn(m, m, |r, c| match (structural(c), r == c) {
        (false, _) => 0.0,
        (true, true) => 30.0,
        (true, false) => g.random_range(-1.0..1.0),
    });
    let res = DVector::from_fn(m, |_, _| g.random_range(-1.0..1.0));
    let lin = w.truth[..k]
        .iter()
        .map(|s| s.retract(&FrameTangent::from_fn(|i, _| 1e-3 * (i as f64 - 7.0))))
        .collect();
    crate::factors::prior::MarginalizationPrior::new((0..k).collect(), lin, jac, res)
}

/// The estimator's factor set on a synthetic window: IMU, projections, the MARGIN_OLD-shaped
/// prior, an NN velocity factor per frame and smoothness factors between neighbours.
fn estimator_like_problem(w: &Window) -> Problem<'_> {
    use crate::factors::nn_velocity::VelocityFactor;
    use crate::factors::smoothness::SmoothnessFactor;
    let mut problem = window_problem(w, Gauge::Free);
    problem
        .frame_factors
        .push(Box::new(estimator_like_prior(w)));
    for (k, s) in w.truth.iter().enumerate() {
        problem.frame_factors.push(Box::new(VelocityFactor {
            slot: k,
            v_meas: s.v + nalgebra::Vector3::new(0.03, -0.02, 0.01),
            sqrt_info: nalgebra::Vector3::new(5.0, 6.0, 7.0),
        }));
    }
    for k in 1..w.truth.len() {
        problem.frame_factors.push(Box::new(
            SmoothnessFactor::new(k - 1, k, 0.1, nalgebra::Vector3::new(0.01, 0.01, 0.01)).unwrap(),
        ));
    }
    problem
}

fn assert_steps_agree(a: &Step, b: &Step, tol: f64, what: &str) {
    let ex = (&a.dx - &b.dx).norm() / b.dx.norm();
    let el = (&a.dl - &b.dl).norm() / b.dl.norm().max(1e-300);
    let em = (a.model_decrease - b.model_decrease).abs() / b.model_decrease.abs();
    assert!(
        ex < tol && el < tol && em < tol,
        "{what}: dx {ex} dl {el} model {em}"
    );
}

/// The structured factorisation (velocity/bias blocks first, zero blocks skipped) on the
/// estimator's structure — block-tridiagonal speed/bias part, dense poses — and on a window
/// whose prior is dense over every variable of all frames but the newest: the Schur step equals the dense LU reference
/// with explicit landmarks, and the structure analysis found the tridiagonal pattern.
#[test]
fn structured_reduced_solve_matches_the_dense_reference() {
    let w = synthetic_window(11, 400, 22);
    let n = w.truth.len();
    let vars = perturbed_start(&w, 23);
    let structured = estimator_like_problem(&w);
    let mut dense = window_problem(&w, Gauge::AnchorFirstFrame);
    dense.frame_factors.push(Box::new(dense_prior(&w)));
    // Dense prior over frames 0..n−2 (all pairs), the newest frame tied to its neighbour by IMU.
    for (problem, blocks) in [(&structured, 2 * n - 1), (&dense, n * (n - 1) / 2 + 2)] {
        let ne = linearize(problem, &vars);
        let mut ws = SchurWorkspace::default();
        for &lambda in &[0.0, 1e-6, 1e-4, 1e-1, 10.0] {
            let a = solve_schur_with(&ne, lambda, &mut ws).unwrap();
            assert_eq!(ws.factor.structural_blocks(), blocks);
            let b = solve_dense(&ne, lambda).unwrap();
            assert_steps_agree(&a, &b, 1e-7, &format!("λ={lambda}"));
        }
    }
}

/// Trial steps of one linearisation reuse the landmark term scaled by `1/(1+λ)`: the same
/// steps as fresh solves to round-off, for a rising λ sequence as LM's rejections produce,
/// also with landmarks whose `h_ll` is below the damping clamp (added per trial); edited
/// equations (a new generation) recompute everything.
#[test]
fn cached_landmark_term_gives_the_fresh_step() {
    let w = synthetic_window(11, 400, 24);
    let problem = estimator_like_problem(&w);
    let vars = perturbed_start(&w, 25);
    let mut ne = linearize(&problem, &vars);
    let mut cached = SchurWorkspace::default();
    let mut fresh = SchurWorkspace::default();
    for &lambda in &[1e-4, 2e-4, 8e-4, 6.4e-3, 1.0] {
        let a = solve_schur_cached(&ne, lambda, &mut cached).unwrap();
        let b = solve_schur_with(&ne, lambda, &mut fresh).unwrap();
        assert_steps_agree(&a, &b, 1e-10, &format!("λ={lambda}"));
    }
    // Two landmarks with tiny information (clamped damping: not scalable).
    let mut irregular = 0;
    for lm in ne.landmarks.iter_mut().filter(|l| l.hll > 0.0).take(2) {
        lm.hll *= 1e-12;
        lm.gl *= 1e-6;
        for (_, v) in &mut lm.hxl {
            *v *= 1e-6;
        }
        irregular += 1;
    }
    assert_eq!(irregular, 2);
    ne.mark_changed();
    for &lambda in &[1e-4, 3e-3] {
        let a = solve_schur_cached(&ne, lambda, &mut cached).unwrap();
        assert_eq!(cached.term.irregular.len(), 2);
        let b = solve_dense(&ne, lambda).unwrap();
        assert_steps_agree(&a, &b, 1e-7, &format!("irregular λ={lambda}"));
    }
}
