//! Factorisation of the reduced camera system (the frame-variable system left after the
//! solver's landmark Schur complement), exploiting the window's block structure.
//!
//! Owns: a Cholesky factorisation `P·S·Pᵀ = L·Lᵀ` of the damped reduced system `S` (15 variables
//! per frame) under the permutation `P` that puts every frame's velocity + bias block (9
//! variables) first and every pose block (6 variables) last, and the solve with that factor.
//! It must not build the normal equations or the landmark Schur complement (that is
//! [`crate::solver`]'s job: it hands in `H_xx`, the damping and the landmark term of the pose
//! rows), and it does not depend on the solver: its kernels are those of [`crate::linalg`].
//!
//! Why this order: landmarks couple only pose blocks, so the pose part of `S` is dense, while the
//! velocity/bias blocks are coupled only by IMU factors (frame `i` ↔ `i+1`), the NN velocity and
//! smoothness factors (`i`, `i ↔ i+1`) and the marginalization prior, which covers the speed and
//! biases of the oldest kept frame only (VINS MARGIN_OLD keeps the blocks the marginalized
//! factors touch: the poses of frames observing marginalized landmarks and frame 1's
//! speed/bias). The velocity/bias–velocity/bias part `A` is therefore block tridiagonal (measured
//! on indoor_forward_3: every window), and eliminating it first causes no fill inside `A`:
//!
//! ```text
//! P·S·Pᵀ = [A  Bᵀ]   L = [L_A  0  ]   L_A·L_Aᵀ = A,   X = B·L_A⁻ᵀ,
//!          [B  C ]       [X   L_C ]   L_C·L_Cᵀ = C − X·Xᵀ
//! ```
//!
//! `A` is factorised in 9×9 blocks, skipping the blocks that are zero in `H_xx` and stay zero in
//! `L_A` (symbolic fill computed from the exact zero pattern, so any structure is handled; a
//! dense `A` just costs more), `X` in 9-column panels, `X·Xᵀ` is one GEMM (lower block triangle
//! only) and `L_C` the blocked [`crate::linalg::cholesky_in_place`] of the 66×66 pose part.
//! For the estimator's 11-frame windows this is ~3.5× fewer flops than the dense 165×165
//! Cholesky. The factor is that of the same matrix, so the step equals the dense
//! factorisation's to round-off (tests in `solver`).

use crate::linalg::block::{backward_block, chol_block, forward_block, right_solve_lt};
use crate::linalg::{any_nonzero, cholesky_in_place, cholesky_solve_in_place, syrk_lower_prefix};
use crate::state::FRAME_DIM;
use nalgebra::{DMatrix, DVector, SMatrix, SVector};

/// Pose variables per frame (position, rotation): the rows a landmark can touch.
pub const POSE_DIM: usize = 6;
/// Velocity + bias variables per frame.
pub const SB_DIM: usize = FRAME_DIM - POSE_DIM;

type SbBlock = SMatrix<f64, SB_DIM, SB_DIM>;
type SbVector = SVector<f64, SB_DIM>;

/// Row of `H_xx` of pose variable `r` (`6·frame + offset`).
#[inline]
pub fn pose_index(r: usize) -> usize {
    (r / POSE_DIM) * FRAME_DIM + r % POSE_DIM
}

/// Cholesky factor of the permuted reduced system, with the buffers it reuses.
///
/// The velocity/bias blocks are eliminated newest frame first (elimination position `p` is frame
/// `n − 1 − p`). With the estimator's structure the panel of frame `f` in `X` is then non-zero
/// only from pose row `6·(f − 1)` down (frame `f`'s IMU factors touch poses `f − 1 … f + 1`, and
/// fill only spreads towards newer frames), except the oldest frame's, which the prior couples
/// to every pose: `X` is about half zero, and the rows above each panel's first non-zero row
/// are skipped (exactly: they are structural zeros found in [`Self::analyse`]).
#[derive(Debug, Clone, Default)]
pub struct ReducedFactor {
    n_frames: usize,
    /// `nz[p·n + q]` (`p ≥ q`, elimination positions): block `(p, q)` of `L_A` is structurally
    /// non-zero (fill included).
    nz: Vec<bool>,
    /// Per elimination position `p`, the positions `q < p` with `nz[p·n + q]`, ascending.
    row_nz: Vec<Vec<usize>>,
    /// Blocks of `L_A` (`l[p·n + q]`, `p ≥ q`; only the non-zero ones are meaningful).
    l: Vec<SbBlock>,
    /// Per frame, the first pose row of its (9-column) panel of `X` that can be non-zero
    /// (`6n`: the panel is zero).
    first_row: Vec<usize>,
    /// `X = B·L_A⁻ᵀ` (6n × 9n; frame `f`'s panel is columns `9f..9f+9`).
    x: DMatrix<f64>,
    /// `C − X·Xᵀ`, then `L_C` in its lower triangle (6n × 6n).
    c: DMatrix<f64>,
    panel: Vec<f64>,
}

impl ReducedFactor {
    /// Frame eliminated at position `p`.
    #[inline]
    fn frame(&self, p: usize) -> usize {
        self.n_frames - 1 - p
    }

    /// Block structure of `A` and `B` from the exact zeros of `hxx` (15n × 15n, frame order),
    /// with the fill of the factor. Damping only adds to the diagonal, so one analysis serves
    /// every trial step of a linearisation.
    pub fn analyse(&mut self, hxx: &DMatrix<f64>) {
        let n = hxx.nrows() / FRAME_DIM;
        let np = POSE_DIM * n;
        self.n_frames = n;
        let (d, hs) = (hxx.nrows(), hxx.as_slice());
        // Any non-zero in rows r0..r0+rows of the 9 velocity/bias columns of frame f.
        let block_nonzero = |r0: usize, rows: usize, f: usize| {
            (0..SB_DIM).any(|c| {
                let col = (f * FRAME_DIM + POSE_DIM + c) * d;
                any_nonzero(&hs[col + r0..col + r0 + rows])
            })
        };
        self.nz.clear();
        self.nz.resize(n * n, false);
        for q in 0..n {
            self.nz[q * n + q] = true;
            for p in q + 1..n {
                let nonzero = block_nonzero(self.frame(p) * FRAME_DIM + POSE_DIM, SB_DIM, {
                    self.frame(q)
                });
                // Fill: L_pk·L_qkᵀ with k < q reaches block (p, q).
                self.nz[p * n + q] =
                    nonzero || (0..q).any(|k| self.nz[p * n + k] && self.nz[q * n + k]);
            }
        }
        self.row_nz.resize_with(n, Vec::new);
        for (p, row) in self.row_nz.iter_mut().enumerate() {
            row.clear();
            row.extend((0..p).filter(|&q| self.nz[p * n + q]));
        }
        self.first_row.clear();
        self.first_row.resize(n, np);
        for q in 0..n {
            let f = self.frame(q);
            let own = (0..n)
                .find(|&g| block_nonzero(g * FRAME_DIM, POSE_DIM, f))
                .map_or(np, |g| g * POSE_DIM);
            // X_q = (B_q − Σ_k X_k·L_qkᵀ)·L_qq⁻ᵀ: its rows are those of B_q and of every X_k.
            let fill = self.row_nz[q]
                .iter()
                .map(|&k| self.first_row[self.frame(k)])
                .min()
                .unwrap_or(np);
            self.first_row[f] = own.min(fill);
        }
        self.l.resize(n * n, SbBlock::zeros());
        // Rows above each panel's first row are never written: they must be zero.
        if self.x.shape() != (np, SB_DIM * n) {
            self.x = DMatrix::zeros(np, SB_DIM * n);
        } else {
            self.x.fill(0.0);
        }
        if self.c.shape() != (np, np) {
            self.c = DMatrix::zeros(np, np);
        }
    }

    /// Number of structurally non-zero 9×9 blocks of `L_A` (lower triangle, fill included) in
    /// the last analysis: `2n − 1` for a block-tridiagonal `A`, `n(n+1)/2` for a dense one.
    pub fn structural_blocks(&self) -> usize {
        self.nz.iter().filter(|b| **b).count()
    }

    /// Factorises `P·(H_xx + diag(damping) − [pose_sub·scale on the pose block])·Pᵀ` with the
    /// structure of the last [`Self::analyse`] (which must have seen a matrix of the same zero
    /// pattern). `damping` has one entry per variable in frame order; `pose_sub` is 6n × 6n
    /// (lower triangle read): the landmark Schur term of the pose rows. Returns `false` when the
    /// matrix is not positive definite (a non-positive or non-finite pivot).
    pub fn factor(
        &mut self,
        hxx: &DMatrix<f64>,
        damping: &[f64],
        pose_sub: &DMatrix<f64>,
        scale: f64,
    ) -> bool {
        let n = self.n_frames;
        let np = POSE_DIM * n;
        debug_assert_eq!(hxx.nrows(), FRAME_DIM * n);

        // L_A, block column by block column (left-looking), with the panel X_q of B beside it.
        for q in 0..n {
            let fq = self.frame(q);
            let oq = fq * FRAME_DIM + POSE_DIM;
            let mut d: SbBlock = hxx.fixed_view::<SB_DIM, SB_DIM>(oq, oq).into_owned();
            for k in 0..SB_DIM {
                d[(k, k)] += damping[oq + k];
            }
            for &k in &self.row_nz[q] {
                let lqk = &self.l[q * n + k];
                d -= lqk * lqk.transpose();
            }
            if !chol_block(&mut d) {
                return false;
            }
            for p in q + 1..n {
                if !self.nz[p * n + q] {
                    continue;
                }
                let mut t: SbBlock = hxx
                    .fixed_view::<SB_DIM, SB_DIM>(self.frame(p) * FRAME_DIM + POSE_DIM, oq)
                    .into_owned();
                for &k in &self.row_nz[q] {
                    if self.nz[p * n + k] {
                        t -= self.l[p * n + k] * self.l[q * n + k].transpose();
                    }
                }
                right_solve_lt(&d, t.as_mut_slice(), SB_DIM, 0);
                self.l[p * n + q] = t;
            }
            // X_q = (B_q − Σ_k X_k·L_qkᵀ)·L_qq⁻ᵀ on rows r0.. (the rows above are zero).
            let r0 = self.first_row[fq];
            if r0 < np {
                let rows = np - r0;
                for c in 0..SB_DIM {
                    let src = hxx.column(oq + c);
                    let dst = &mut self.x.as_mut_slice()[(fq * SB_DIM + c) * np..][..np];
                    for g in r0 / POSE_DIM..n {
                        dst[g * POSE_DIM..][..POSE_DIM]
                            .copy_from_slice(src.rows(g * FRAME_DIM, POSE_DIM).as_slice());
                    }
                }
                for &k in &self.row_nz[q] {
                    let fk = self.frame(k);
                    let lqk_t = self.l[q * n + k].transpose();
                    // Panels of two different frames: disjoint column ranges.
                    let (mut xq, xk) = if fk < fq {
                        let (xk, xq) = self.x.columns_range_pair_mut(
                            fk * SB_DIM..(fk + 1) * SB_DIM,
                            fq * SB_DIM..(fq + 1) * SB_DIM,
                        );
                        (xq, xk)
                    } else {
                        self.x.columns_range_pair_mut(
                            fq * SB_DIM..(fq + 1) * SB_DIM,
                            fk * SB_DIM..(fk + 1) * SB_DIM,
                        )
                    };
                    xq.rows_mut(r0, rows)
                        .gemm(-1.0, &xk.rows(r0, rows), &lqk_t, 1.0);
                }
                let xq = &mut self.x.as_mut_slice()[fq * SB_DIM * np..][..SB_DIM * np];
                right_solve_lt(&d, xq, np, r0);
            }
            self.l[q * n + q] = d;
        }

        // C − scale·pose_sub + damping − X·Xᵀ on the lower triangle, then its Cholesky.
        let (d, hs) = (hxx.nrows(), hxx.as_slice());
        let us = pose_sub.as_slice();
        let cs = self.c.as_mut_slice();
        for c in 0..np {
            let pc = pose_index(c);
            let src = &hs[pc * d..(pc + 1) * d];
            let sub = &us[c * np..(c + 1) * np];
            let dst = &mut cs[c * np..(c + 1) * np];
            // Whole 6-row frame pieces from the diagonal block down (the part above the diagonal
            // in the first piece is scratch: only the lower triangle is read).
            for f in c / POSE_DIM..n {
                let (s6, u6) = (
                    &src[f * FRAME_DIM..][..POSE_DIM],
                    &sub[f * POSE_DIM..][..POSE_DIM],
                );
                for ((t, a), b) in dst[f * POSE_DIM..][..POSE_DIM].iter_mut().zip(s6).zip(u6) {
                    *t = a - scale * b;
                }
            }
            dst[c] += damping[pc];
        }
        // Lower block triangle of X·Xᵀ; block column [c, c+cb) only needs the panels whose
        // first non-zero row is above c+cb (a prefix of the frames for the estimator's
        // structure; panels inside the prefix that are zero there contribute exact zeros).
        let first_row = &self.first_row;
        syrk_lower_prefix(&mut self.c, -1.0, &self.x, |end| {
            (0..n)
                .rev()
                .find(|&f| first_row[f] < end)
                .map_or(0, |f| (f + 1) * SB_DIM)
        });
        cholesky_in_place(&mut self.c, &mut self.panel)
    }

    /// Solves `S·x = b` in place (`b` in frame order, 15n) with the last successful
    /// [`Self::factor`].
    pub fn solve(&self, b: &mut DVector<f64>) {
        let n = self.n_frames;
        let np = POSE_DIM * n;
        // Forward: L_A·y_s = b_s (elimination order), then L_C·y_p = b_p − X·y_s.
        let mut ys = DVector::from_fn(SB_DIM * n, |r, _| {
            b[(r / SB_DIM) * FRAME_DIM + POSE_DIM + r % SB_DIM]
        });
        for q in 0..n {
            let fq = self.frame(q);
            let mut v: SbVector = ys.fixed_rows::<SB_DIM>(fq * SB_DIM).into_owned();
            for &k in &self.row_nz[q] {
                v -= self.l[q * n + k] * ys.fixed_rows::<SB_DIM>(self.frame(k) * SB_DIM);
            }
            forward_block(&self.l[q * n + q], &mut v);
            ys.fixed_rows_mut::<SB_DIM>(fq * SB_DIM).copy_from(&v);
        }
        let mut yp = DVector::from_fn(np, |r, _| b[pose_index(r)]);
        yp.gemv(-1.0, &self.x, &ys, 1.0);
        // Backward: L_Cᵀ·x_p = y_p (the L_C solve above and this one are one call), then
        // L_Aᵀ·x_s = y_s − Xᵀ·x_p in reverse elimination order.
        cholesky_solve_in_place(&self.c, &mut yp);
        ys.gemv_tr(-1.0, &self.x, &yp, 1.0);
        for q in (0..n).rev() {
            let fq = self.frame(q);
            let mut v: SbVector = ys.fixed_rows::<SB_DIM>(fq * SB_DIM).into_owned();
            for p in q + 1..n {
                if self.nz[p * n + q] {
                    v -= self.l[p * n + q].tr_mul(&ys.fixed_rows::<SB_DIM>(self.frame(p) * SB_DIM));
                }
            }
            backward_block(&self.l[q * n + q], &mut v);
            ys.fixed_rows_mut::<SB_DIM>(fq * SB_DIM).copy_from(&v);
        }
        for (r, v) in yp.iter().enumerate() {
            b[pose_index(r)] = *v;
        }
        for f in 0..n {
            b.fixed_rows_mut::<SB_DIM>(f * FRAME_DIM + POSE_DIM)
                .copy_from(&ys.fixed_rows::<SB_DIM>(f * SB_DIM));
        }
    }
}
