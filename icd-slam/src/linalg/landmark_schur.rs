//! The landmark column of the normal equations and its elimination by the Schur complement:
//! `H_xx − Σ_l h_xl·h_xlᵀ/h_ll`, `g_x − Σ_l h_xl·g_l/h_ll` (every inverse depth is a scalar block
//! that touches only the 6 pose rows of the frames observing it; Ceres `SchurEliminator`, VINS
//! `marginalization_factor.cpp`).
//!
//! Owns [`LandmarkBlock`] and the two forms of the landmark Schur term:
//! - [`LandmarkSchurTerm`] for the solver: columns `h_xl/√h_ll` gathered into `W` on the pose
//!   rows, `W·Wᵀ` by chunked GEMMs on the lower triangle, undamped, so that every trial step of
//!   one linearisation rescales it by `1/(1+λ)` instead of recomputing it;
//! - [`eliminate_landmarks`] for marginalization: `h_xl·(h_xlᵀ/h_ll)` summed per frame pair in
//!   6×6 blocks and subtracted from both triangles of the frame system, landmarks at or below the
//!   pseudo-inverse threshold skipped.
//!
//! Why two: both compute the same complement, but with different operations (square-root
//! scaling and GEMM summation order against scalar inverse and per-pair sums), so their
//! round-off differs; the prior's round-off is carried into every later window, and replacing
//! one form by the other would change the estimator's trajectories in the last digits. Each keeps
//! the arithmetic of its caller. This module must not damp, factorise or back-substitute: that
//! is the solver's (`solver::schur`) and marginalization's job.

use crate::state::FRAME_DIM;
use nalgebra::{DMatrix, DVector, Matrix6, Vector6};

/// Landmarks per GEMM of the Schur complement. Keeps each product below matrixmultiply's
/// threading threshold (`m·k + k·n < 2¹⁵`), so the solver stays on one thread.
const SCHUR_CHUNK: usize = 96;

/// The landmark column of the normal equations: `H_ll`, `g_l` and the non-zero `H_xl` blocks
/// (pose part of each observing frame).
#[derive(Debug, Clone, Default)]
pub struct LandmarkBlock {
    pub hll: f64,
    pub gl: f64,
    pub hxl: Vec<(usize, Vector6<f64>)>,
}

impl LandmarkBlock {
    /// Adds `v` to the block of `frame` (a new block on its first observation).
    pub(crate) fn add_hxl(&mut self, frame: usize, v: Vector6<f64>) {
        match self.hxl.iter_mut().find(|(f, _)| *f == frame) {
            Some((_, acc)) => *acc += v,
            None => self.hxl.push((frame, v)),
        }
    }
}

/// The solver's undamped landmark Schur term on the pose rows (6 per frame), with the buffers
/// it reuses from one linearisation to the next.
#[derive(Debug, Clone, Default)]
pub struct LandmarkSchurTerm {
    /// Pose rows only (6 per frame) of the landmark columns `h_xl/√h_ll` (one chunk).
    w: DMatrix<f64>,
    gl: DVector<f64>,
    /// `Σ_l h_xl·h_xlᵀ / h_ll` on the pose rows (lower triangle), undamped: for every landmark
    /// with `h_ll ∈ [1e-6, 1e32]` the damped term is this `/ (1 + λ)`.
    pub u: DMatrix<f64>,
    /// `Σ_l h_xl·g_l / h_ll` on the pose rows (same landmarks, same scaling).
    pub up: DVector<f64>,
    /// Active landmarks for which `scalable(h_ll)` is false (their damped term is not a
    /// rescaling of the undamped one; the caller adds them per trial step). Empty in practice.
    pub irregular: Vec<usize>,
}

impl LandmarkSchurTerm {
    /// Computes `u`, `up` and `irregular` from `landmarks` of an `n_frames` window: every
    /// landmark with `h_ll > 0` and `scalable(h_ll)` enters `u`, `up`; the other active ones are
    /// listed in `irregular`.
    ///
    /// `Σ_l h_xl·h_xlᵀ/h_ll` is `W·Wᵀ` with `W`'s columns `h_xl/√h_ll`; a landmark only touches
    /// the 6 pose rows of its anchor and observing frames, so `W` holds only the pose rows (6n
    /// instead of 15n) and only the lower block triangle of the symmetric product is formed (one
    /// GEMM per block column, half the flops of the full product).
    pub fn compute(
        &mut self,
        landmarks: &[LandmarkBlock],
        n_frames: usize,
        scalable: impl Fn(f64) -> bool,
    ) {
        let np = 6 * n_frames;
        if self.u.shape() != (np, np) {
            self.u = DMatrix::zeros(np, np);
            self.up = DVector::zeros(np);
        } else {
            self.u.fill(0.0);
            self.up.fill(0.0);
        }
        self.irregular.clear();
        // Regular landmarks sorted by their oldest observing frame: for the pose block column of
        // frames [f0, f1] only the landmarks seen first at or before f1 can be non-zero (a prefix).
        let mut regular: Vec<(usize, &LandmarkBlock)> = Vec::new();
        for (k, lm) in landmarks.iter().enumerate() {
            if !(lm.hll > 0.0) {
                continue;
            }
            if scalable(lm.hll) {
                let first = lm.hxl.iter().map(|(f, _)| *f).min().unwrap_or(0);
                regular.push((first, lm));
            } else {
                self.irregular.push(k);
            }
        }
        regular.sort_by_key(|(first, _)| *first);
        for chunk in regular.chunks(SCHUR_CHUNK) {
            if self.w.shape() != (np, chunk.len()) {
                self.w = DMatrix::zeros(np, chunk.len());
                self.gl = DVector::zeros(chunk.len());
            } else {
                self.w.as_mut_slice().fill(0.0);
            }
            for (c, (_, lm)) in chunk.iter().enumerate() {
                let inv_sqrt = 1.0 / lm.hll.sqrt();
                for (a, va) in &lm.hxl {
                    let mut col = self.w.fixed_view_mut::<6, 1>(a * 6, c);
                    col += va * inv_sqrt;
                }
                self.gl[c] = lm.gl * inv_sqrt;
            }
            super::syrk_lower_prefix(&mut self.u, 1.0, &self.w, |end| {
                // Rows < end are pose rows of frames ≤ (end − 1)/6.
                chunk.partition_point(|(first, _)| *first * 6 < end)
            });
            self.up.gemv(1.0, &self.w, &self.gl, 1.0);
        }
    }
}

/// Eliminates every landmark (scalar Schur complement each; pseudo-inverse: landmarks with
/// `H_ll ≤ eps` carry no information and are skipped) from the frame system `h`, `b`.
///
/// The `H_xl·H_ll⁻¹·H_lx` terms are summed per frame pair in fixed-size 6×6 accumulators (upper
/// pairs only) and subtracted from `h` once: a dynamic-matrix view per landmark and block
/// costs more than the block product itself.
pub fn eliminate_landmarks(
    h: &mut DMatrix<f64>,
    b: &mut DVector<f64>,
    landmarks: &[LandmarkBlock],
    n_frames: usize,
    eps: f64,
) {
    let n = n_frames;
    let mut acc = vec![Matrix6::<f64>::zeros(); n * n];
    let mut used = vec![false; n * n];
    for lm in landmarks {
        if lm.hll <= eps {
            continue;
        }
        let inv = 1.0 / lm.hll;
        for (ka, (a, va)) in lm.hxl.iter().enumerate() {
            let mut bs = b.fixed_rows_mut::<6>(a * FRAME_DIM);
            bs -= va * (lm.gl * inv);
            let wa = va * inv;
            acc[a * n + a] += wa * va.transpose();
            used[a * n + a] = true;
            for (c, vc) in &lm.hxl[ka + 1..] {
                // Block (lo, hi) of W·Vᵀ with lo < hi; (hi, lo) is its transpose.
                let (lo, hi, blk) = if a < c {
                    (*a, *c, wa * vc.transpose())
                } else {
                    (*c, *a, (vc * inv) * va.transpose())
                };
                acc[lo * n + hi] += blk;
                used[lo * n + hi] = true;
            }
        }
    }
    for a in 0..n {
        for c in a..n {
            if !used[a * n + c] {
                continue;
            }
            let blk = &acc[a * n + c];
            let mut v = h.fixed_view_mut::<6, 6>(a * FRAME_DIM, c * FRAME_DIM);
            v -= blk;
            if c != a {
                let mut v = h.fixed_view_mut::<6, 6>(c * FRAME_DIM, a * FRAME_DIM);
                v -= blk.transpose();
            }
        }
    }
}
