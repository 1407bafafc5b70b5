//! Benchmark (not a test): times the pieces of one LM iteration on an 11-frame window from the
//! estimator's noise-free loop.
//! `cargo run --release -p icd-slam --features test-support --example bench_solver`.
use icd_slam::factors::prior::MarginalizationPrior;
use icd_slam::linalg::cholesky_in_place;
use icd_slam::solver::testbed::{Gauge, synthetic_window, window_problem};
use icd_slam::solver::{
    SchurWorkspace, SolverOptions, Variables, evaluate_cost, linearize, solve, solve_schur_with,
};
use nalgebra::{DMatrix, DVector};
use std::time::Instant;

/// CPU time of the calling thread \[s\] (Linux `/proc/thread-self/schedstat`, first field in ns).
fn thread_cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    Some(s.split_whitespace().next()?.parse::<f64>().ok()? * 1e-9)
}

fn main() {
    // 3000 shell points (≈ the estimator's 150 landmarks per window after the ≥ 4
    // observations rule), all at inverse depth 0.2 as a mid-optimisation linearisation point.
    let w = synthetic_window(11, 3000, 1);
    let mut problem = window_problem(&w, Gauge::Free);
    // A dense prior over frames 0..9 as after marginalization.
    let m = 150;
    let jac = DMatrix::from_fn(m, 150, |r, c| {
        if r == c {
            10.0
        } else {
            0.01 * ((r * 7 + c * 3) % 11) as f64
        }
    });
    problem
        .frame_factors
        .push(Box::new(MarginalizationPrior::new(
            (0..10).collect(),
            w.truth[..10].to_vec(),
            jac,
            DVector::zeros(m),
        )));
    let vars = Variables {
        frames: w.truth.clone(),
        inv_depths: vec![0.2; w.true_inv_depths.len()],
    };
    println!(
        "{} landmarks, {} projections",
        vars.inv_depths.len(),
        problem.projections.len()
    );
    let reps = 200;
    // CPU time of this thread as well as wall time: the machine is shared, and wall time
    // under load overstates the cost by the number of runnable jobs per core.
    let time = |label: &str, f: &mut dyn FnMut()| {
        let (t, c) = (Instant::now(), thread_cpu_s());
        for _ in 0..reps {
            f();
        }
        let cpu = thread_cpu_s()
            .map(|c1| format!("{:.3} ms CPU", (c1 - c.unwrap_or(c1)) * 1e3 / reps as f64))
            .unwrap_or_default();
        println!(
            "{label:<16} {:.3} ms wall, {cpu}",
            t.elapsed().as_secs_f64() * 1e3 / reps as f64
        );
    };
    let ne = linearize(&problem, &vars);
    time("linearize", &mut || {
        std::hint::black_box(linearize(&problem, &vars));
    });
    let mut ws = SchurWorkspace::default();
    time("solve_schur", &mut || {
        std::hint::black_box(solve_schur_with(&ne, 1e-4, &mut ws));
    });
    let mut panel = Vec::new();
    let mut a = ne.hxx.clone();
    time("cholesky 165²", &mut || {
        a.copy_from(&ne.hxx);
        std::hint::black_box(cholesky_in_place(&mut a, &mut panel));
    });
    time("nalgebra chol", &mut || {
        std::hint::black_box(ne.hxx.clone().cholesky());
    });
    time("evaluate_cost", &mut || {
        std::hint::black_box(evaluate_cost(&problem, &vars));
    });
    time("solve (8 it)", &mut || {
        let mut v = vars.clone();
        std::hint::black_box(solve(
            &problem,
            &mut v,
            &SolverOptions {
                max_time_s: f64::INFINITY,
                function_tolerance: 0.0,
                parameter_tolerance: 0.0,
                ..Default::default()
            },
        ));
    });
}
