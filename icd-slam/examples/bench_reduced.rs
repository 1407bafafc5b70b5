//! Benchmark (not a test): one LM trial step's reduced-system solve on an 11-frame synthetic
//! window shaped like the estimator's (IMU, ~160 landmarks, a MARGIN_OLD-shaped prior over the
//! poses of frames 0–9 and the speed/biases of frame 0, NN velocity and smoothness factors).
//! Compares a dense reduced solve (reduced matrix `H_xx + λD − W·Wᵀ` with the full `W·Wᵀ`,
//! 165×165 blocked Cholesky of all 15n variables; the path the solver took before the
//! structured factorisation of `reduced_system`, re-implemented here on the public
//! `NormalEquations` and the `linalg` kernels) against `solve_schur_with` (new linearisation)
//! and `solve_schur_cached` (a retry after a rejected step: same linearisation, larger λ).
//! `cargo run --release -p icd-slam --features test-support --example bench_reduced`.
use icd_slam::factors::FrameFactor;
use icd_slam::factors::nn_velocity::VelocityFactor;
use icd_slam::factors::prior::MarginalizationPrior;
use icd_slam::factors::smoothness::SmoothnessFactor;
use icd_slam::linalg::{LandmarkBlock, cholesky_in_place, cholesky_solve_in_place};
use icd_slam::solver::testbed::{Gauge, synthetic_window, window_problem};
use icd_slam::solver::{
    NormalEquations, SchurWorkspace, Variables, linearize, solve_schur_cached, solve_schur_with,
};
use icd_slam::state::{FRAME_DIM, FrameTangent};
use nalgebra::{DMatrix, DVector, Vector3};

/// CPU time of the calling thread \[s\] (Linux `/proc/thread-self/schedstat`, first field in ns).
fn thread_cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    Some(s.split_whitespace().next()?.parse::<f64>().ok()? * 1e-9)
}

/// The dense solve: damped reduced matrix with the full `W·Wᵀ` on the pose rows, blocked
/// Cholesky of all 15n variables.
fn dense_reduced_solve(ne: &NormalEquations, lambda: f64, panel: &mut Vec<f64>) -> DVector<f64> {
    let dd = |x: f64| x.clamp(1e-6, 1e32);
    let (dim, n) = (ne.hxx.nrows(), ne.n_frames);
    let np = 6 * n;
    let mut s = ne.hxx.clone();
    for k in 0..dim {
        s[(k, k)] += lambda * dd(ne.hxx[(k, k)]);
    }
    let mut g = ne.gx.clone();
    let active: Vec<&LandmarkBlock> = ne.landmarks.iter().filter(|l| l.hll > 0.0).collect();
    let mut w = DMatrix::zeros(np, active.len());
    let mut gl = DVector::zeros(active.len());
    for (c, lm) in active.iter().enumerate() {
        let inv_sqrt = 1.0 / (lm.hll + lambda * dd(lm.hll)).sqrt();
        for (a, va) in &lm.hxl {
            let mut col = w.fixed_view_mut::<6, 1>(a * 6, c);
            col += va * inv_sqrt;
        }
        gl[c] = lm.gl * inv_sqrt;
    }
    let wwt = &w * w.transpose();
    let gp = &w * &gl;
    for a in 0..n {
        let mut gs = g.fixed_rows_mut::<6>(a * FRAME_DIM);
        gs -= gp.fixed_rows::<6>(a * 6);
        for b in 0..n {
            let mut blk = s.fixed_view_mut::<6, 6>(a * FRAME_DIM, b * FRAME_DIM);
            blk -= wwt.fixed_view::<6, 6>(a * 6, b * 6);
        }
    }
    assert!(cholesky_in_place(&mut s, panel));
    let mut dx = -g;
    cholesky_solve_in_place(&s, &mut dx);
    dx
}

fn main() {
    let w = synthetic_window(11, 3000, 1);
    let n = w.truth.len();
    let mut problem = window_problem(&w, Gauge::Free);
    let k = n - 1;
    let m = k * FRAME_DIM;
    // Non-zero columns: poses of frames 0..9 and the speed/biases of frame 0.
    let jac = DMatrix::from_fn(m, m, |r, c| {
        if !(c % FRAME_DIM < 6 || c < FRAME_DIM) {
            0.0
        } else if r == c {
            10.0
        } else {
            0.01 * ((r * 7 + c * 3) % 11) as f64
        }
    });
    problem
        .frame_factors
        .push(Box::new(MarginalizationPrior::new(
            (0..k).collect(),
            w.truth[..k].to_vec(),
            jac,
            DVector::zeros(m),
        )) as Box<dyn FrameFactor>);
    for (slot, s) in w.truth.iter().enumerate() {
        problem.frame_factors.push(Box::new(VelocityFactor {
            slot,
            v_meas: s.v,
            sqrt_info: Vector3::new(5.0, 5.0, 5.0),
        }));
    }
    for j in 1..n {
        problem.frame_factors.push(Box::new(
            SmoothnessFactor::new(j - 1, j, 0.1, Vector3::new(0.01, 0.01, 0.01)).unwrap(),
        ));
    }
    let vars = Variables {
        frames: w
            .truth
            .iter()
            .map(|s| s.retract(&FrameTangent::from_fn(|i, _| 1e-3 * (i as f64 - 7.0))))
            .collect(),
        inv_depths: vec![0.2; w.true_inv_depths.len()],
    };
    let ne = linearize(&problem, &vars);
    println!(
        "{} landmarks, {} projections",
        vars.inv_depths.len(),
        problem.projections.len()
    );
    let lambda = 1e-4;
    let mut panel = Vec::new();
    let mut ws = SchurWorkspace::default();
    let old = dense_reduced_solve(&ne, lambda, &mut panel);
    let new = solve_schur_with(&ne, lambda, &mut ws).unwrap().dx;
    println!(
        "step difference dense vs structured: {:.1e} (relative)",
        (&old - &new).norm() / old.norm()
    );
    let reps = 400;
    let time = |label: &str, f: &mut dyn FnMut(usize)| {
        let c0 = thread_cpu_s().unwrap_or(0.0);
        for r in 0..reps {
            f(r);
        }
        let c1 = thread_cpu_s().unwrap_or(0.0);
        println!("{label:<34} {:.4} ms CPU", (c1 - c0) * 1e3 / reps as f64);
    };
    for _ in 0..3 {
        time("dense 165² (before)", &mut |_| {
            std::hint::black_box(dense_reduced_solve(&ne, lambda, &mut panel));
        });
        time("structured, new linearisation", &mut |_| {
            std::hint::black_box(solve_schur_with(&ne, lambda, &mut ws));
        });
        // The first call computes the landmark term of `ne`; the others reuse it.
        time("structured, retry (same lin.)", &mut |_| {
            std::hint::black_box(solve_schur_cached(&ne, lambda * 2.0, &mut ws));
        });
    }
}
