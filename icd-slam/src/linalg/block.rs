//! Kernels on small fixed-size blocks (`N × N`, in the estimator `N = 9`: a frame's velocity
//! and biases): Cholesky of a block, the triangular solves with it, and the right solve of a
//! tall panel. These are the per-block steps of the block-sparse factorisation in
//! [`crate::reduced_system`].
//!
//! Owns the scalar loops only. It must not know the block structure of any system (which blocks
//! are zero, the elimination order): callers walk their structure and call these per block.

use nalgebra::{SMatrix, SVector};

/// `y += a·x` on equal-length slices.
#[inline]
pub fn axpy(y: &mut [f64], a: f64, x: &[f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

/// In-place Cholesky of a N×N block (lower triangle read and written; the strict upper
/// triangle is zeroed so the block can be used as `L` in products). `false` on a pivot that is
/// not positive and finite.
pub fn chol_block<const N: usize>(a: &mut SMatrix<f64, N, N>) -> bool {
    for j in 0..N {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        a[(j, j)] = d;
        for i in j + 1..N {
            let mut v = a[(i, j)];
            for k in 0..j {
                v -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = v / d;
        }
        for i in 0..j {
            a[(i, j)] = 0.0;
        }
    }
    true
}

/// `M ← M·L⁻ᵀ` on rows `r0..rows` of a column-major `M` with `rows` rows and N columns
/// (`m.len() = N·rows`) and the N×N lower-triangular `l`: column `c` of the result is
/// `(M[:, c] − Σ_{d<c} L[c, d]·result[:, d]) / L[c, c]` (contiguous axpys).
pub fn right_solve_lt<const N: usize>(
    l: &SMatrix<f64, N, N>,
    m: &mut [f64],
    rows: usize,
    r0: usize,
) {
    for c in 0..N {
        let (done, rest) = m.split_at_mut(c * rows);
        let col = &mut rest[r0..rows];
        for d in 0..c {
            let f = l[(c, d)];
            if f != 0.0 {
                axpy(col, -f, &done[d * rows + r0..(d + 1) * rows]);
            }
        }
        let inv = 1.0 / l[(c, c)];
        for v in col.iter_mut() {
            *v *= inv;
        }
    }
}

/// `v ← L⁻¹·v` for an N×N lower-triangular `L`.
pub fn forward_block<const N: usize>(l: &SMatrix<f64, N, N>, v: &mut SVector<f64, N>) {
    for i in 0..N {
        let mut s = v[i];
        for k in 0..i {
            s -= l[(i, k)] * v[k];
        }
        v[i] = s / l[(i, i)];
    }
}

/// `v ← L⁻ᵀ·v` for an N×N lower-triangular `L`.
pub fn backward_block<const N: usize>(l: &SMatrix<f64, N, N>, v: &mut SVector<f64, N>) {
    for i in (0..N).rev() {
        let mut s = v[i];
        for k in i + 1..N {
            s -= l[(k, i)] * v[k];
        }
        v[i] = s / l[(i, i)];
    }
}
