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

use crate::factors::FrameFactor;
use crate::factors::projection::{Extrinsics, FramePose, PairPose, ProjectionFactor};
use crate::state::{FRAME_DIM, FrameState};
use nalgebra::{DMatrix, DVector, Matrix6, Vector6};
use std::sync::atomic::{AtomicU64, Ordering};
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
    /// Stop when a computed step is negligible: `‖δ‖ ≤ tol·(‖x‖ + tol)` over all variables
    /// (Ceres `parameter_tolerance` 1e-8, the value VINS inherits). Without it, a window already at
    /// its optimum (IMU-only windows) spends every remaining iteration on rejected ~1e-13 steps.
    #[serde(default = "default_parameter_tolerance")]
    pub parameter_tolerance: f64,
    /// How the step is controlled: VINS sets Ceres's `DOGLEG`; LM is this crate's older loop.
    #[serde(default)]
    pub strategy: TrustRegionStrategy,
}

/// Trust-region strategy of [`solve`].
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
    /// Which linearisation this is: unique in the process, renewed by every
    /// [`linearize_into`]. [`solve_schur_cached`] keys its landmark term on it, so code that
    /// edits the public fields afterwards must call [`Self::mark_changed`].
    generation: u64,
}

/// Source of [`NormalEquations::generation`] (0 is never handed out: an empty system).
static NEXT_GENERATION: AtomicU64 = AtomicU64::new(1);

impl NormalEquations {
    fn empty() -> Self {
        Self {
            n_frames: 0,
            hxx: DMatrix::zeros(0, 0),
            gx: DVector::zeros(0),
            landmarks: Vec::new(),
            cost: 0.0,
            generation: 0,
        }
    }

    /// Gives these equations a new generation after their fields were edited, so no cached
    /// Schur term of the old contents is used.
    pub fn mark_changed(&mut self) {
        self.generation = NEXT_GENERATION.fetch_add(1, Ordering::Relaxed);
    }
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

/// The frame poses every projection reads, computed once per evaluation into `ws.poses` (a
/// buffer the trust-region loop reuses), and the frame-pair cache `ws.pairs` emptied for it.
fn frame_poses(vars: &Variables, ext: &Extrinsics, ws: &mut LinearizeWorkspace) {
    ws.poses.clear();
    ws.poses
        .extend(vars.frames.iter().map(|x| FramePose::new(x, ext)));
    let n = vars.frames.len();
    ws.pairs.clear();
    ws.pairs.resize(n * n, None);
}

/// The [`PairPose`] of anchor `i` and target `j`, computed on first use in this evaluation.
#[inline]
fn pair_pose<'w>(
    pairs: &'w mut [Option<PairPose>],
    poses: &[FramePose],
    i: usize,
    j: usize,
    ext: &Extrinsics,
) -> &'w PairPose {
    pairs[i * poses.len() + j].get_or_insert_with(|| PairPose::new(&poses[i], &poses[j], ext))
}

/// Total cost `½ Σ ρ(‖r‖²)` of `vars`; `None` if any term is non-finite.
pub fn evaluate_cost(problem: &Problem, vars: &Variables) -> Option<f64> {
    evaluate_cost_with(problem, vars, &mut LinearizeWorkspace::default())
}

/// [`evaluate_cost`] with the frame poses in `ws` (no allocation per trial step).
fn evaluate_cost_with(
    problem: &Problem,
    vars: &Variables,
    ws: &mut LinearizeWorkspace,
) -> Option<f64> {
    let mut cost = 0.0;
    for f in &problem.frame_factors {
        if let Some(c) = f.cost(&vars.frames) {
            cost += c;
        }
    }
    frame_poses(vars, &problem.extrinsics, ws);
    let (poses, pairs) = (&ws.poses, &mut ws.pairs);
    for p in &problem.projections {
        let pair = pair_pose(pairs, poses, p.i, p.j, &problem.extrinsics);
        cost += match p.residual_pair(pair, vars.inv_depths[p.landmark]) {
            Some(r) => 0.5 * huber(r.norm_squared(), problem.huber).0,
            None => invalid_projection_cost(p, problem.huber),
        };
    }
    cost.is_finite().then_some(cost)
}

/// Adds `blk` to the 6×6 pose block `(a, b)` of `hxx` (rows/columns `a·15..a·15+6`).
fn add_pose_block(hxx: &mut DMatrix<f64>, a: usize, b: usize, blk: &Matrix6<f64>) {
    let mut v = hxx.fixed_view_mut::<6, 6>(a * FRAME_DIM, b * FRAME_DIM);
    v += blk;
}

/// Builds the normal equations at `vars`. Factors that cannot be evaluated are left out (and
/// charged as in `evaluate_cost`).
pub fn linearize(problem: &Problem, vars: &Variables) -> NormalEquations {
    let mut ne = NormalEquations::empty();
    linearize_into(problem, vars, &mut ne, &mut LinearizeWorkspace::default());
    ne
}

/// Scratch of [`linearize_into`] (and of the trial costs): the per-frame-pair pose blocks of the
/// projections, the frame poses and the frame-pair transforms of the current evaluation.
#[derive(Debug, Clone, Default)]
pub struct LinearizeWorkspace {
    pose_h: Vec<Matrix6<f64>>,
    pose_g: Vec<Vector6<f64>>,
    poses: Vec<FramePose>,
    /// `pairs[i·n + j]`: [`PairPose`] of anchor `i`, target `j`, filled on first use.
    pairs: Vec<Option<PairPose>>,
}

/// [`linearize`] into caller-owned buffers (`ne`'s matrices and landmark blocks keep their
/// allocations from one LM iteration to the next).
///
/// The projections' pose–pose blocks are summed in fixed-size 6×6 accumulators, one per frame
/// pair, and written into `hxx` once at the end: a dynamic-matrix view per projection and block
/// cost more than the block product itself. Each projection reads its frame pair's
/// [`PairPose`] (computed on first use), and its 2-row products are written out on plain arrays
/// (`add_tr_mul`), with the same values as nalgebra's `tr_mul` + `+=`.
pub fn linearize_into(
    problem: &Problem,
    vars: &Variables,
    ne: &mut NormalEquations,
    ws: &mut LinearizeWorkspace,
) {
    let n = vars.frames.len();
    let dim = n * FRAME_DIM;
    ne.mark_changed();
    ne.n_frames = n;
    if ne.hxx.shape() != (dim, dim) {
        ne.hxx = DMatrix::zeros(dim, dim);
        ne.gx = DVector::zeros(dim);
    } else {
        // On the slices: nalgebra's `fill` walks a dynamic matrix element by element through
        // its 2-D iterator (3 % of a run for the 165×165 `hxx`); this is one memset.
        ne.hxx.as_mut_slice().fill(0.0);
        ne.gx.as_mut_slice().fill(0.0);
    }
    ne.landmarks
        .resize_with(vars.inv_depths.len(), LandmarkBlock::default);
    for lm in &mut ne.landmarks {
        lm.hll = 0.0;
        lm.gl = 0.0;
        lm.hxl.clear();
    }
    let (hxx, gx, landmarks) = (&mut ne.hxx, &mut ne.gx, &mut ne.landmarks);
    let mut cost = 0.0;

    for f in &problem.frame_factors {
        if let Some(c) = f.accumulate(&vars.frames, hxx, gx) {
            cost += c;
        }
    }

    // Pose blocks of the projections: `pose_h[a·n + b]` for a ≤ b (the lower half is its
    // transpose), `pose_g[a]`.
    ws.pose_h.clear();
    ws.pose_h.resize(n * n, Matrix6::zeros());
    ws.pose_g.clear();
    ws.pose_g.resize(n, Vector6::zeros());
    frame_poses(vars, &problem.extrinsics, ws);
    let (pose_h, pose_g, poses, pairs) = (&mut ws.pose_h, &mut ws.pose_g, &ws.poses, &mut ws.pairs);
    for p in &problem.projections {
        let pair = pair_pose(pairs, poses, p.i, p.j, &problem.extrinsics);
        let Some(lin) = p.linearize_pair(
            pair,
            &poses[p.j],
            vars.inv_depths[p.landmark],
            &problem.extrinsics,
        ) else {
            cost += invalid_projection_cost(p, problem.huber);
            continue;
        };
        let (rho, rho1) = huber(lin.residual.norm_squared(), problem.huber);
        cost += 0.5 * rho;
        // Inliers (ρ' = 1, most terms) keep their Jacobians as they are: √1·x = x exactly.
        let (r, ji, jj, jl) = if rho1 == 1.0 {
            (lin.residual, lin.j_i, lin.j_j, lin.j_rho)
        } else {
            let w = rho1.sqrt();
            (lin.residual * w, lin.j_i * w, lin.j_j * w, lin.j_rho * w)
        };
        let lm = &mut landmarks[p.landmark];
        lm.hll += jl.norm_squared();
        lm.gl += jl.dot(&r);
        if p.i == p.j {
            // Both Jacobians act on the same frame: its block sees their sum.
            let jc = ji + jj;
            add_tr_mul(&mut pose_h[p.i * n + p.i], &jc, &jc);
            add_tr_mul_vec(&mut pose_g[p.i], &jc, &r);
            lm.add_hxl(p.i, tr_mul_vec(&jc, &jl));
            continue;
        }
        add_tr_mul(&mut pose_h[p.i * n + p.i], &ji, &ji);
        add_tr_mul(&mut pose_h[p.j * n + p.j], &jj, &jj);
        if p.i < p.j {
            add_tr_mul(&mut pose_h[p.i * n + p.j], &ji, &jj);
        } else {
            add_tr_mul(&mut pose_h[p.j * n + p.i], &jj, &ji);
        }
        add_tr_mul_vec(&mut pose_g[p.i], &ji, &r);
        add_tr_mul_vec(&mut pose_g[p.j], &jj, &r);
        lm.add_hxl(p.i, tr_mul_vec(&ji, &jl));
        lm.add_hxl(p.j, tr_mul_vec(&jj, &jl));
    }
    for a in 0..n {
        let mut gseg = gx.fixed_rows_mut::<6>(a * FRAME_DIM);
        gseg += pose_g[a];
        add_pose_block(hxx, a, a, &pose_h[a * n + a]);
        for b in a + 1..n {
            let blk = &pose_h[a * n + b];
            add_pose_block(hxx, a, b, blk);
            add_pose_block(hxx, b, a, &blk.transpose());
        }
    }
    ne.cost = cost;
}

/// One projection's 2-row Jacobian block.
type Jac2x6 = nalgebra::SMatrix<f64, 2, 6>;

/// The two rows of a projection's 2×6 Jacobian block as plain arrays (contiguous, so the
/// products below vectorise and need no bounds checks).
#[inline]
fn rows_of(a: &Jac2x6) -> [[f64; 6]; 2] {
    let s = a.as_slice();
    [
        std::array::from_fn(|r| s[2 * r]),
        std::array::from_fn(|r| s[2 * r + 1]),
    ]
}

/// `acc += aᵀ·b` for 2-row `a`, `b`, written out: each entry adds `a₀ᵣb₀꜀ + a₁ᵣb₁꜀`, the value
/// nalgebra's `a.tr_mul(&b)` gives it, without that call's per-entry column views and the
/// separate 6×6 `+=` (together ~5 % of a run).
#[inline]
fn add_tr_mul(acc: &mut Matrix6<f64>, a: &Jac2x6, b: &Jac2x6) {
    let ([a0, a1], [b0, b1]) = (rows_of(a), rows_of(b));
    let m: &mut [f64; 36] = acc.as_mut_slice().try_into().expect("6×6");
    for c in 0..6 {
        let col: &mut [f64; 6] = (&mut m[6 * c..6 * c + 6]).try_into().expect("6 rows");
        for r in 0..6 {
            col[r] += a0[r] * b0[c] + a1[r] * b1[c];
        }
    }
}

/// `aᵀ·v` for a 2-row `a` (the entries of nalgebra's `a.tr_mul(&v)`).
#[inline]
fn tr_mul_vec(a: &Jac2x6, v: &nalgebra::Vector2<f64>) -> Vector6<f64> {
    let [a0, a1] = rows_of(a);
    Vector6::from_fn(|r, _| a0[r] * v[0] + a1[r] * v[1])
}

/// `acc += aᵀ·v`.
#[inline]
fn add_tr_mul_vec(acc: &mut Vector6<f64>, a: &Jac2x6, v: &nalgebra::Vector2<f64>) {
    let [a0, a1] = rows_of(a);
    for r in 0..6 {
        acc[r] += a0[r] * v[0] + a1[r] * v[1];
    }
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

/// Block size of [`cholesky_in_place`]: the trailing updates are GEMMs of this inner dimension.
const CHOLESKY_BLOCK: usize = 24;

/// Landmarks per GEMM of the Schur complement. Keeps each product below matrixmultiply's
/// threading threshold (`m·k + k·n < 2¹⁵`), so the solver stays on one thread.
const SCHUR_CHUNK: usize = 96;

/// In-place Cholesky factorisation `A = L·Lᵀ` of a symmetric positive-definite matrix: reads the
/// lower triangle, leaves `L` there (the strict upper triangle is overwritten with scratch).
/// Returns `false` when a pivot is not positive and finite (not positive definite).
///
/// Right-looking and blocked: each block column is factorised with scalar loops, and the update
/// of the trailing lower triangle is a GEMM per block (nalgebra → matrixmultiply, which selects
/// AVX/AVX-512 kernels at run time; this crate forbids `unsafe`, so there is no other route to
/// wide SIMD). On the 165×165 reduced camera system this was ~3× faster than nalgebra's
/// column-by-column `cholesky` (measured with `examples/bench_solver`); the estimator now uses it
/// for the 66×66 pose part left by [`crate::reduced_system`].
pub fn cholesky_in_place(a: &mut DMatrix<f64>, panel: &mut Vec<f64>) -> bool {
    let n = a.nrows();
    let mut k = 0;
    while k < n {
        let nb = CHOLESKY_BLOCK.min(n - k);
        let end = k + nb;
        // Diagonal block and the panel below it, column by column (left-looking inside the
        // block column; earlier block columns were already applied by the trailing updates).
        for j in k..end {
            for p in k..j {
                let ljp = a[(j, p)];
                if ljp != 0.0 {
                    // Column j (rows j..n) −= L[j,p]·column p (rows j..n): contiguous axpy.
                    let (cp, cj) = (p * n, j * n);
                    let data = a.as_mut_slice();
                    let (lo, hi) = data.split_at_mut(cj);
                    for (x, y) in hi[j..n].iter_mut().zip(&lo[cp + j..cp + n]) {
                        *x -= ljp * y;
                    }
                }
            }
            let d = a[(j, j)];
            if !(d > 0.0 && d.is_finite()) {
                return false;
            }
            let d = d.sqrt();
            let col = &mut a.as_mut_slice()[j * n + j..j * n + n];
            col[0] = d;
            let inv = 1.0 / d;
            for x in &mut col[1..] {
                *x *= inv;
            }
        }
        let m = n - end;
        if m > 0 {
            // Trailing update A22 −= L21·L21ᵀ, lower block triangle only: for each block column
            // c of A22, rows c..n. L21 is copied out (the GEMM writes into the same matrix).
            panel.clear();
            for p in k..end {
                panel.extend_from_slice(&a.as_slice()[p * n + end..p * n + n]);
            }
            let l21 = nalgebra::DMatrixView::from_slice(panel, m, nb);
            let mut c = 0;
            while c < m {
                let cb = CHOLESKY_BLOCK.min(m - c);
                let rows = l21.rows(c, m - c);
                let cols_t = l21.rows(c, cb).transpose();
                let mut target = a.view_mut((end + c, end + c), (m - c, cb));
                target.gemm(-1.0, &rows, &cols_t, 1.0);
                c += cb;
            }
        }
        k = end;
    }
    true
}

/// Solves `L·Lᵀ·x = b` in place with the factor of [`cholesky_in_place`].
pub fn cholesky_solve_in_place(l: &DMatrix<f64>, b: &mut DVector<f64>) {
    let n = l.nrows();
    let ls = l.as_slice();
    let x = b.as_mut_slice();
    // L·y = b, column-oriented (contiguous axpy down each column).
    for j in 0..n {
        let yj = x[j] / ls[j * n + j];
        x[j] = yj;
        for (xi, lij) in x[j + 1..].iter_mut().zip(&ls[j * n + j + 1..j * n + n]) {
            *xi -= lij * yj;
        }
    }
    // Lᵀ·x = y, row-oriented on Lᵀ = column-oriented dots on L.
    for j in (0..n).rev() {
        let dot = dot4(&x[j + 1..], &ls[j * n + j + 1..j * n + n]);
        x[j] = (x[j] - dot) / ls[j * n + j];
    }
}

/// Dot product with four independent partial sums: a plain `.sum()` over `f64` is one serial
/// chain of dependent adds (the compiler may not reassociate it), four lanes let it vectorise.
/// Round-off differs from the serial sum only in the order of additions.
fn dot4(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// Buffers of [`solve_schur_with`], reused across the iterations of one solve, and the landmark
/// Schur term of the current linearisation (see [`solve_schur_cached`]).
#[derive(Debug, Clone, Default)]
pub struct SchurWorkspace {
    /// Linearisation whose landmark terms `u`, `up` and structure analysis are held here
    /// (`None`: nothing valid).
    key: Option<u64>,
    /// Pose rows only (6 per frame) of the landmark columns `h_xl/√h_ll` (one chunk).
    w: DMatrix<f64>,
    gl: DVector<f64>,
    /// `Σ_l h_xl·h_xlᵀ / h_ll` on the pose rows (lower triangle), undamped: for every landmark
    /// with `h_ll ∈ [1e-6, 1e32]` the damped term is this `/ (1 + λ)`.
    u: DMatrix<f64>,
    /// `Σ_l h_xl·g_l / h_ll` on the pose rows (same landmarks, same scaling).
    up: DVector<f64>,
    /// Active landmarks whose `h_ll` is clamped by the damping diagonal (not scalable; added
    /// per trial step). Empty in practice.
    irregular: Vec<usize>,
    /// `u/(1+λ)` plus the irregular landmarks' terms, when there are any.
    u_trial: DMatrix<f64>,
    damping: Vec<f64>,
    factor: crate::reduced_system::ReducedFactor,
}

/// Solves the damped system with the landmarks eliminated by the Schur complement.
pub fn solve_schur(ne: &NormalEquations, lambda: f64) -> Option<Step> {
    solve_schur_with(ne, lambda, &mut SchurWorkspace::default())
}

/// [`solve_schur`] with caller-owned buffers (nothing cached from an earlier call is used).
pub fn solve_schur_with(
    ne: &NormalEquations,
    lambda: f64,
    ws: &mut SchurWorkspace,
) -> Option<Step> {
    solve_schur_inner(ne, lambda, ws, None)
}

/// [`solve_schur_with`] for the trial steps of one linearisation (LM: a rejected step retries
/// the same normal equations with a larger `λ`; dogleg: a failed factorisation retries with a
/// larger `μ`), keyed on `ne`'s generation. The undamped landmark term `Σ h_xl·h_xlᵀ/h_ll`
/// and the block structure are computed once per linearisation and only rescaled by `1/(1+λ)`:
/// Ceres's damping of a landmark is `λ·h_ll` (unclamped for `h_ll ∈ [1e-6, 1e32]`), so
/// `h_xl·h_xlᵀ/(h_ll + λ·h_ll) = (h_xl·h_xlᵀ/h_ll)/(1+λ)` — the same step up to round-off.
pub fn solve_schur_cached(
    ne: &NormalEquations,
    lambda: f64,
    ws: &mut SchurWorkspace,
) -> Option<Step> {
    solve_schur_inner(ne, lambda, ws, Some(ne.generation))
}

/// Landmark Schur term of `ne` (undamped, pose rows, lower triangle) into `ws.u` / `ws.up`, the
/// list of irregular landmarks, and the structure analysis of the reduced system.
///
/// `Σ_l h_xl·h_xlᵀ/h_ll` is `W·Wᵀ` with `W`'s columns `h_xl/√h_ll`; a landmark only touches the
/// 6 pose rows of its anchor and observing frames, so `W` holds only the pose rows (6n instead
/// of 15n) and only the lower block triangle of the symmetric product is formed (one GEMM per
/// block column, half the flops of the full product).
fn landmark_terms(ne: &NormalEquations, ws: &mut SchurWorkspace) {
    let np = 6 * ne.n_frames;
    if ws.u.shape() != (np, np) {
        ws.u = DMatrix::zeros(np, np);
        ws.up = DVector::zeros(np);
    } else {
        ws.u.fill(0.0);
        ws.up.fill(0.0);
    }
    ws.irregular.clear();
    // Regular landmarks sorted by their oldest observing frame: for the pose block column of
    // frames [f0, f1] only the landmarks seen first at or before f1 can be non-zero (a prefix).
    let mut regular: Vec<(usize, &LandmarkBlock)> = Vec::new();
    for (k, lm) in ne.landmarks.iter().enumerate() {
        if !(lm.hll > 0.0) {
            continue;
        }
        if damping_diag(lm.hll) == lm.hll {
            let first = lm.hxl.iter().map(|(f, _)| *f).min().unwrap_or(0);
            regular.push((first, lm));
        } else {
            ws.irregular.push(k);
        }
    }
    regular.sort_by_key(|(first, _)| *first);
    for chunk in regular.chunks(SCHUR_CHUNK) {
        if ws.w.shape() != (np, chunk.len()) {
            ws.w = DMatrix::zeros(np, chunk.len());
            ws.gl = DVector::zeros(chunk.len());
        } else {
            ws.w.as_mut_slice().fill(0.0);
        }
        for (c, (_, lm)) in chunk.iter().enumerate() {
            let inv_sqrt = 1.0 / lm.hll.sqrt();
            for (a, va) in &lm.hxl {
                let mut col = ws.w.fixed_view_mut::<6, 1>(a * 6, c);
                col += va * inv_sqrt;
            }
            ws.gl[c] = lm.gl * inv_sqrt;
        }
        crate::reduced_system::syrk_lower_prefix(&mut ws.u, 1.0, &ws.w, |end| {
            // Rows < end are pose rows of frames ≤ (end − 1)/6.
            chunk.partition_point(|(first, _)| *first * 6 < end)
        });
        ws.up.gemv(1.0, &ws.w, &ws.gl, 1.0);
    }
    ws.factor.analyse(&ne.hxx);
}

fn solve_schur_inner(
    ne: &NormalEquations,
    lambda: f64,
    ws: &mut SchurWorkspace,
    key: Option<u64>,
) -> Option<Step> {
    let dim = ne.hxx.nrows();
    let np = 6 * ne.n_frames;
    if key.is_none() || ws.key != key {
        landmark_terms(ne, ws);
        ws.key = key;
    }
    let scale = 1.0 / (1.0 + lambda);
    ws.damping.clear();
    ws.damping
        .extend((0..dim).map(|k| lambda * damping_diag(ne.hxx[(k, k)])));
    // Right-hand side −(g_x − Σ_l h_xl·g_l/(h_ll + λD_l)) on the pose rows.
    let mut dx = -&ne.gx;
    for r in 0..np {
        dx[crate::reduced_system::pose_index(r)] += scale * ws.up[r];
    }
    let ok = if ws.irregular.is_empty() {
        ws.factor.factor(&ne.hxx, &ws.damping, &ws.u, scale)
    } else {
        ws.u_trial.clone_from(&ws.u);
        ws.u_trial.scale_mut(scale);
        for &k in &ws.irregular {
            let lm = &ne.landmarks[k];
            let hd = lm.hll + lambda * damping_diag(lm.hll);
            for (a, va) in &lm.hxl {
                let mut gs = dx.fixed_rows_mut::<6>(a * FRAME_DIM);
                gs += va * (lm.gl / hd);
                for (b, vb) in &lm.hxl {
                    if b <= a {
                        let mut blk = ws.u_trial.fixed_view_mut::<6, 6>(a * 6, b * 6);
                        blk += va * (vb.transpose() / hd);
                    }
                }
            }
        }
        ws.factor.factor(&ne.hxx, &ws.damping, &ws.u_trial, 1.0)
    };
    if !ok {
        return None;
    }
    ws.factor.solve(&mut dx);
    if !dx.iter().all(|x| x.is_finite()) {
        return None;
    }
    let mut dl = DVector::zeros(ne.landmarks.len());
    let mut model = 0.0;
    for (k, lm) in ne.landmarks.iter().enumerate() {
        if !(lm.hll > 0.0) {
            continue;
        }
        let d = damping_diag(lm.hll);
        let hd = lm.hll + lambda * d;
        let coupling: f64 = lm
            .hxl
            .iter()
            .map(|(a, va)| va.dot(&dx.fixed_rows::<6>(a * FRAME_DIM)))
            .sum();
        dl[k] = -(lm.gl + coupling) / hd;
        model += lambda * d * dl[k] * dl[k] - lm.gl * dl[k];
    }
    for k in 0..dim {
        model += ws.damping[k] * dx[k] * dx[k] - ne.gx[k] * dx[k];
    }
    Some(Step {
        dx,
        dl,
        model_decrease: 0.5 * model,
    })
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
        let base = if k < dim {
            ne.hxx[(k, k)]
        } else {
            ne.landmarks[k - dim].hll
        };
        if k >= dim && !(ne.landmarks[k - dim].hll > 0.0) {
            continue;
        }
        hd[(k, k)] += lambda * damping_diag(base);
    }
    let d = -hd.lu().solve(&g)?;
    let dx = d.rows(0, dim).into_owned();
    let dl = d.rows(dim, nl).into_owned();
    let model = -(g.dot(&d) + 0.5 * d.dot(&(&h * &d)));
    Some(Step {
        dx,
        dl,
        model_decrease: model,
    })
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

/// Runs the trust-region loop of `opts.strategy` from `vars` (updated in place to the best
/// accepted estimate).
pub fn solve(problem: &Problem, vars: &mut Variables, opts: &SolverOptions) -> SolveSummary {
    match opts.strategy {
        TrustRegionStrategy::LevenbergMarquardt => solve_lm(problem, vars, opts),
        TrustRegionStrategy::Dogleg => solve_dogleg(problem, vars, opts),
    }
}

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
struct TrustRegionRun<'a> {
    problem: &'a Problem<'a>,
    opts: &'a SolverOptions,
    start: Instant,
    lws: LinearizeWorkspace,
    ne: NormalEquations,
    initial_cost: f64,
    cost: f64,
    iterations: usize,
    accepted: usize,
    factorizations: usize,
}

impl<'a> TrustRegionRun<'a> {
    /// Linearises at `vars` (the caller checks that the starting cost is finite).
    fn start(problem: &'a Problem<'a>, vars: &Variables, opts: &'a SolverOptions) -> Self {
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

    fn out_of_time(&self) -> bool {
        self.start.elapsed().as_secs_f64() > self.opts.max_time_s
    }

    /// Ceres's parameter tolerance: `‖δ‖ ≤ ε·(‖x‖ + ε)`.
    fn step_is_negligible(&self, step_norm: f64, vars: &Variables) -> bool {
        let eps = self.opts.parameter_tolerance;
        step_norm <= eps * (variables_norm(vars) + eps)
    }

    /// Takes the trial point; relinearises there unless the iteration budget is spent.
    /// Returns whether the relative cost decrease met the function tolerance (converged).
    /// `trial` is swapped into `vars` (its old contents become the next trial's buffer).
    fn accept(&mut self, vars: &mut Variables, trial: &mut Variables, new_cost: f64) -> bool {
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

    fn summary(&self, termination: Termination) -> SolveSummary {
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

/// Levenberg–Marquardt (see [`TrustRegionStrategy::LevenbergMarquardt`]).
fn solve_lm(problem: &Problem, vars: &mut Variables, opts: &SolverOptions) -> SolveSummary {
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
    while run.iterations < opts.max_iterations {
        if run.out_of_time() {
            termination = Termination::MaxTime;
            break;
        }
        run.iterations += 1;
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
const DOGLEG_MIN_MU: f64 = 1e-8;
const DOGLEG_MAX_MU: f64 = 1.0;
const DOGLEG_MU_INCREASE: f64 = 10.0;
/// Ceres `min_relative_decrease`: a step is accepted when `ρ` exceeds this.
const MIN_RELATIVE_DECREASE: f64 = 1e-3;

/// What dogleg caches per linearisation, in the scaled variables `y = D·δ` with
/// `D = √clamp(diag H, 1e-6, 1e32)` (Ceres's `diagonal_`; Ceres's Jacobi column scaling cancels
/// out of this choice of `D`, so it is not applied separately).
struct DoglegCache {
    /// `D` over the pose variables, then over the landmarks (1 for unobserved landmarks).
    d: DVector<f64>,
    /// Scaled gradient `D⁻¹·g`.
    g: DVector<f64>,
    /// Scaled Gauss–Newton step `D·δ_GN`.
    gn: DVector<f64>,
    /// Cauchy step length `α = ‖D⁻¹g‖² / (gᵀD⁻¹·H·D⁻¹g)`.
    alpha: f64,
}

impl DoglegCache {
    /// Gradient, Cauchy point and Gauss–Newton step of `ne`. The Gauss–Newton system gets
    /// Ceres's small regulariser `μ·D²` (`μ` starts at `*mu`, ×10 per failed factorisation up
    /// to 1); returns `None` if no factorisation succeeded.
    fn new(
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
    fn step(&self, radius: f64) -> (DVector<f64>, f64) {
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

/// Traditional dogleg (see [`TrustRegionStrategy::Dogleg`]), following Ceres's
/// `TrustRegionMinimizer` + `DoglegStrategy`: radius `½·min(r, ‖y‖)` on a rejected step (Ceres:
/// `½·r`; see the comment there; the next step reuses the cached Gauss–Newton step and Cauchy
/// point), radius `max(r, 3‖y‖)` when `ρ > 0.75`,
/// ×½ when an accepted step has `ρ < 0.25`; a step is accepted when `ρ > 1e-3`.
fn solve_dogleg(problem: &Problem, vars: &mut Variables, opts: &SolverOptions) -> SolveSummary {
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
    while run.iterations < opts.max_iterations {
        if run.out_of_time() {
            termination = Termination::MaxTime;
            break;
        }
        run.iterations += 1;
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

/// A synthetic window shared by the solver's tests, the marginalization tests and
/// `examples/bench_solver` (simulated: closed-form motion, noise-free measurements).
#[doc(hidden)]
pub mod testbed {
    use super::*;
    use crate::factors::imu::ImuFactor;
    use crate::factors::prior::MarginalizationPrior;
    use crate::preintegration::{ImuNoise, Preintegration};
    use crate::synthetic::{LandmarkScene, LissajousTrajectory};
    use nalgebra::Vector3;

    /// True states at 10 Hz, preintegrations from noise-free 1 kHz IMU, exact projections of a
    /// landmark shell (3–8 m) seen in at least 4 frames, inverse depths from the truth.
    pub struct Window {
        pub truth: Vec<FrameState>,
        pub pre: Vec<Preintegration>,
        pub projections: Vec<ProjectionFactor>,
        pub true_inv_depths: Vec<f64>,
        pub extrinsics: Extrinsics,
    }

    /// `n_frames` frames from t = 1 s of the gentle Lissajous trajectory, `n_landmarks` points on
    /// the shell drawn with `seed`; projection weight VINS's `460/1.5`.
    pub fn synthetic_window(n_frames: usize, n_landmarks: usize, seed: u64) -> Window {
        let tr = LissajousTrajectory::gentle();
        let t0 = 1.0;
        let dt = 0.1;
        let times: Vec<f64> = (0..n_frames).map(|k| t0 + k as f64 * dt).collect();
        let truth: Vec<FrameState> = times
            .iter()
            .map(|&t| {
                let s = tr.state(t);
                FrameState {
                    t,
                    p: s.p,
                    q: s.q,
                    v: s.v,
                    ba: Vector3::zeros(),
                    bg: Vector3::zeros(),
                }
            })
            .collect();
        let noise = ImuNoise {
            acc_n: 0.08,
            gyr_n: 0.004,
            acc_w: 0.02,
            gyr_w: 5e-4,
        };
        let pre = times
            .windows(2)
            .map(|w| {
                let s = tr.imu(w[0], w[1], 1000.0);
                let mut p = Preintegration::new(
                    s[0].acc_m_s2,
                    s[0].gyro_rad_s,
                    Vector3::zeros(),
                    Vector3::zeros(),
                    noise,
                );
                for k in s.windows(2) {
                    p.push(k[1].t_s - k[0].t_s, k[1].acc_m_s2, k[1].gyro_rad_s)
                        .expect("finite simulated IMU");
                }
                p
            })
            .collect();
        let scene = LandmarkScene::random_shell(n_landmarks, truth[0].p, 3.0, 8.0, seed);
        let ext = Extrinsics::from_isometry(&scene.imu_from_cam);
        let obs: Vec<_> = truth
            .iter()
            .map(|s| scene.observe(s.t, &s.p, &s.q))
            .collect();
        let mut projections = Vec::new();
        let mut true_inv_depths = Vec::new();
        for (id, l) in scene.landmarks.iter().enumerate() {
            let seen: Vec<(usize, Vector3<f64>)> = obs
                .iter()
                .enumerate()
                .filter_map(|(k, f)| {
                    f.features
                        .iter()
                        .find(|o| o.id == id as u64)
                        .map(|o| (k, Vector3::new(o.x, o.y, 1.0)))
                })
                .collect();
            if seen.len() < 4 {
                continue;
            }
            let (a, pts_a) = seen[0];
            let pc = (nalgebra::Isometry3::from_parts(truth[a].p.into(), truth[a].q)
                * scene.imu_from_cam)
                .inverse()
                * nalgebra::Point3::from(*l);
            let lm = true_inv_depths.len();
            true_inv_depths.push(1.0 / pc.z);
            for &(k, pts) in &seen[1..] {
                projections.push(ProjectionFactor {
                    i: a,
                    j: k,
                    landmark: lm,
                    pts_i: pts_a,
                    pts_j: pts,
                    sqrt_info: 460.0 / 1.5,
                });
            }
        }
        Window {
            truth,
            pre,
            projections,
            true_inv_depths,
            extrinsics: ext,
        }
    }

    /// IMU factors between consecutive frames, the window's projections (Huber 1), and with
    /// `anchor` a tight prior on frame 0's pose, velocity and gyro bias (the gauge; the
    /// accelerometer bias is left free).
    pub fn window_problem(w: &Window, anchor: bool) -> Problem<'_> {
        let mut frame_factors: Vec<Box<dyn FrameFactor + '_>> = Vec::new();
        for (k, p) in w.pre.iter().enumerate() {
            frame_factors.push(Box::new(
                ImuFactor::new(k, k + 1, p).expect("positive-definite IMU covariance"),
            ));
        }
        if anchor {
            // Gauge: the first frame's pose, plus the biases (unobservable in 1 s otherwise).
            let mut sig = [1e-3; 15];
            for s in sig.iter_mut().skip(6).take(3) {
                *s = f64::INFINITY;
            }
            frame_factors.push(Box::new(MarginalizationPrior::from_state_prior(
                0, w.truth[0], &sig,
            )));
        }
        Problem {
            frame_factors,
            projections: w.projections.clone(),
            extrinsics: w.extrinsics,
            huber: Some(1.0),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::testbed::{Window, synthetic_window, window_problem};
    use super::*;
    use crate::state::FrameTangent;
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
        let problem = window_problem(&w, true);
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
        let problem = window_problem(&w, true);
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
        let problem = window_problem(&w, true);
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
                    let mut blk =
                        hxx.view_mut((a * FRAME_DIM, b * FRAME_DIM), (FRAME_DIM, FRAME_DIM));
                    blk += ja.transpose() * jb;
                }
            }
        }
        for p in &problem.projections {
            let (xi, xj) = (&vars.frames[p.i], &vars.frames[p.j]);
            // Independent of `FramePose`: the chain of the projection module doc on quaternions.
            let rho = vars.inv_depths[p.landmark];
            let p_bj = xj.q.inverse()
                * (xi.q * (problem.extrinsics.ric * (p.pts_i / rho) + problem.extrinsics.tic)
                    + xi.p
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
        let mut problem = window_problem(&w, true);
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

    /// The blocked Cholesky against nalgebra's on random SPD matrices around the block size and
    /// at the estimator's size, and refusal of indefinite matrices.
    #[test]
    fn blocked_cholesky_matches_nalgebra() {
        let mut g = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut panel = Vec::new();
        for &n in &[1usize, 5, 23, 24, 25, 49, 97, 165] {
            let b = DMatrix::from_fn(n, n + 3, |_, _| g.random_range(-1.0..1.0));
            let a = &b * b.transpose() + DMatrix::identity(n, n) * 1e-3;
            let mut l = a.clone();
            assert!(cholesky_in_place(&mut l, &mut panel), "n={n}");
            let reference = a.clone().cholesky().unwrap().l();
            let ours = l.lower_triangle();
            let e = (&ours - &reference).norm() / reference.norm();
            assert!(e < 1e-12, "n={n}: {e}");
            let rhs = DVector::from_fn(n, |_, _| g.random_range(-1.0..1.0));
            let mut x = rhs.clone();
            cholesky_solve_in_place(&l, &mut x);
            let res = (&a * &x - &rhs).norm() / rhs.norm();
            assert!(res < 1e-8, "n={n}: residual {res}");
        }
        let mut indefinite = DMatrix::<f64>::identity(30, 30);
        indefinite[(27, 27)] = -1.0;
        assert!(!cholesky_in_place(&mut indefinite, &mut panel));
        let mut nan = DMatrix::<f64>::identity(30, 30);
        nan[(3, 3)] = f64::NAN;
        assert!(!cholesky_in_place(&mut nan, &mut panel));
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
        let mut problem = window_problem(&w, true);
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
        let mut problem = window_problem(&w, true);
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
        let problem = window_problem(&w, true);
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
        let mut problem = window_problem(w, false);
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
                SmoothnessFactor::new(k - 1, k, 0.1, nalgebra::Vector3::new(0.01, 0.01, 0.01))
                    .unwrap(),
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
        let mut dense = window_problem(&w, true);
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
            assert_eq!(cached.irregular.len(), 2);
            let b = solve_dense(&ne, lambda).unwrap();
            assert_steps_agree(&a, &b, 1e-7, &format!("irregular λ={lambda}"));
        }
    }

    /// The triangular solves of `cholesky_solve_in_place` (four-lane dot products) against
    /// nalgebra's Cholesky solve.
    #[test]
    fn cholesky_solve_matches_nalgebra() {
        let mut g = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        let mut panel = Vec::new();
        for &n in &[1usize, 3, 4, 5, 66, 165] {
            let b = DMatrix::from_fn(n, n + 2, |_, _| g.random_range(-1.0..1.0));
            let a = &b * b.transpose() + DMatrix::identity(n, n);
            let rhs = DVector::from_fn(n, |_, _| g.random_range(-1.0..1.0));
            let mut l = a.clone();
            assert!(cholesky_in_place(&mut l, &mut panel));
            let mut x = rhs.clone();
            cholesky_solve_in_place(&l, &mut x);
            let reference = a.cholesky().unwrap().solve(&rhs);
            let e = (&x - &reference).norm() / reference.norm();
            assert!(e < 1e-12, "n={n}: {e}");
        }
    }
}

/// Timing of the solver's parts on a synthetic 11-frame window (used by
/// `examples/bench_solver.rs`; a benchmark, not a test).
#[doc(hidden)]
pub mod bench {
    use super::testbed::{synthetic_window, window_problem};
    use super::*;
    use crate::factors::prior::MarginalizationPrior;

    /// CPU time of the calling thread [s] (Linux `/proc/thread-self/schedstat`, first field in ns).
    pub fn thread_cpu_s() -> Option<f64> {
        let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
        Some(s.split_whitespace().next()?.parse::<f64>().ok()? * 1e-9)
    }

    pub fn run() {
        // 3000 shell points (≈ the estimator's 150 landmarks per window after the ≥ 4
        // observations rule), all at inverse depth 0.2 as a mid-optimisation linearisation point.
        let w = synthetic_window(11, 3000, 1);
        let mut problem = window_problem(&w, false);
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
}
