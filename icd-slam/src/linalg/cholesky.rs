//! Dense Cholesky factorisation `A = L·Lᵀ` of a symmetric positive-definite matrix and the
//! solve with its factor: the kernel of the reduced camera system's pose part (and of any other
//! dense SPD system of the estimator).
//!
//! Owns the blocked right-looking factorisation, the two triangular solves and the four-lane dot
//! product they use. It must not know what the matrix means (no frames, no landmarks, no
//! damping): callers hand in the assembled matrix.

use nalgebra::{DMatrix, DVector};

/// Block size of [`cholesky_in_place`]: the trailing updates are GEMMs of this inner dimension.
const CHOLESKY_BLOCK: usize = 24;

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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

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
