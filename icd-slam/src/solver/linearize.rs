//! Linearisation of the window: the normal equations `H = Σ JᵀJ`, `g = Σ Jᵀr` over the frame
//! factors and the Huber-robustified projection factors (Ceres's corrector, `√ρ'` scaling for
//! Huber), landmarks kept apart for the Schur complement, and the cost of a trial point.
//!
//! Owns the accumulation (projection pose blocks in fixed-size 6×6 accumulators per frame pair,
//! each frame pair's transform computed once per evaluation), the cost `½ Σ ρ(‖r‖²)` and the
//! charge of a projection that cannot be evaluated. It must not solve or damp the system.

use super::{Problem, Variables};
use crate::factors::FrameSystem;
use crate::factors::projection::{Extrinsics, FramePose, PairPose, ProjectionFactor};
use crate::linalg::LandmarkBlock;
use crate::state::FRAME_DIM;
use nalgebra::{DMatrix, DVector, Matrix6, Vector6};
use std::sync::atomic::{AtomicU64, Ordering};

/// `H`, `g` at one linearisation point, landmarks kept separate for the Schur complement.
#[derive(Debug, Clone)]
pub struct NormalEquations {
    pub n_frames: usize,
    pub hxx: DMatrix<f64>,
    pub gx: DVector<f64>,
    pub landmarks: Vec<LandmarkBlock>,
    pub cost: f64,
    /// Which linearisation this is: unique in the process, renewed by every
    /// [`linearize_into`]. [`super::solve_schur_cached`] keys its landmark term on it, so code that
    /// edits the public fields afterwards must call [`Self::mark_changed`].
    pub(super) generation: u64,
}

/// Source of [`NormalEquations::generation`] (0 is never handed out: an empty system).
static NEXT_GENERATION: AtomicU64 = AtomicU64::new(1);

impl NormalEquations {
    pub(super) fn empty() -> Self {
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
pub(crate) fn huber(s: f64, delta: Option<f64>) -> (f64, f64) {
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
pub(super) fn invalid_projection_cost(f: &ProjectionFactor, delta: Option<f64>) -> f64 {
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
pub(super) fn evaluate_cost_with(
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
        if let Some(c) = f.accumulate(&vars.frames, FrameSystem { hxx, gx }) {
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
