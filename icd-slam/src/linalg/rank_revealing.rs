//! Rank-revealing factorisations of symmetric positive semi-definite matrices: the eigen
//! pseudo-inverse and the symmetrically pivoted Cholesky factorisation that marginalization
//! uses for `A_mm⁺` and for the square root of the prior's information (VINS
//! `factor/marginalization_factor.cpp` does both with an eigen decomposition).
//!
//! Owns the factorisations and their rank threshold handling. It must not decide which
//! coordinates are marginalized or build the prior from the factor.

use nalgebra::DMatrix;

/// Symmetric eigen pseudo-inverse of the symmetrised `a` (eigenvalues ≤ `eps` treated as zero;
/// VINS `marginalization_factor.cpp` uses 1e-8).
pub fn pseudo_inverse(a: &DMatrix<f64>, eps: f64) -> DMatrix<f64> {
    let sym = (a + a.transpose()) * 0.5;
    let eig = sym.symmetric_eigen();
    let inv = eig.eigenvalues.map(|l| if l > eps { 1.0 / l } else { 0.0 });
    &eig.eigenvectors * DMatrix::from_diagonal(&inv) * eig.eigenvectors.transpose()
}

/// Panel width of [`pivoted_cholesky_lower`].
const PIVOT_PANEL: usize = 8;

/// Symmetrically pivoted Cholesky factorisation `Pᵀ·S·P = L·Lᵀ` of a symmetric positive
/// semi-definite `m × m` matrix, in place on its lower triangle, stopping at the first pivot
/// `≤ eps` (the largest remaining diagonal of the Schur complement: no direction with more
/// information is left). Returns the pivot order (`perm[k]` = row of `S` eliminated k-th) and the
/// rank; columns `0..rank` of `s` then hold `L` on and below the diagonal (rows in pivot order).
///
/// Blocked like LAPACK `dpstrf`: inside a panel of `PIVOT_PANEL` columns the pivots are chosen on
/// the diagonal of the Schur complement (kept up to date by `work`, the squares of the panel's
/// columns so far) and each column is computed left-looking from the panel's earlier columns;
/// the trailing lower triangle then gets the whole panel at once, four columns per pass over
/// each target column (contiguous slices of the column-major storage). Same factor as the
/// textbook full-square version up to the summation order. The strict upper triangle is left
/// stale.
pub fn pivoted_cholesky_lower(s: &mut DMatrix<f64>, eps: f64) -> (Vec<usize>, usize) {
    let m = s.nrows();
    debug_assert_eq!(s.ncols(), m);
    let mut perm: Vec<usize> = (0..m).collect();
    let mut work = vec![0.0; m];
    let data = s.as_mut_slice();
    let mut k = 0;
    while k < m {
        let end = (k + PIVOT_PANEL).min(m);
        work[k..].fill(0.0);
        for j in k..end {
            // First largest diagonal of the Schur complement (NaN never wins; all-NaN gives −∞
            // and stops).
            let (p, d) = (j..m).map(|i| (i, data[i * m + i] - work[i])).fold(
                (j, f64::NEG_INFINITY),
                |best, c| if c.1 > best.1 { c } else { best },
            );
            if !(d > eps) {
                return (perm, j);
            }
            if p != j {
                swap_symmetric_lower(data, m, j, p);
                perm.swap(j, p);
                work.swap(j, p);
            }
            // Column j below the diagonal −= the panel's earlier columns (left-looking).
            let (head, tail) = data.split_at_mut(j * m);
            let col_j = &mut tail[j + 1..m];
            for q in k..j {
                let f = head[q * m + j];
                if f != 0.0 {
                    for (x, v) in col_j.iter_mut().zip(&head[q * m + j + 1..(q + 1) * m]) {
                        *x -= v * f;
                    }
                }
            }
            let lkk = d.sqrt();
            tail[j] = lkk;
            for (x, w) in tail[j + 1..m].iter_mut().zip(&mut work[j + 1..]) {
                *x /= lkk;
                *w += *x * *x;
            }
        }
        // Trailing lower triangle −= L21·L21ᵀ with L21 the panel's rows end..m.
        let (head, tail) = data.split_at_mut(end * m);
        let panel = &head[k * m..];
        for t in end..m {
            let col_t = &mut tail[(t - end) * m + t..(t - end + 1) * m];
            let mut q = 0;
            while q + 4 <= end - k {
                let c = |i: usize| &panel[(q + i) * m + t..(q + i + 1) * m];
                let (c0, c1, c2, c3) = (c(0), c(1), c(2), c(3));
                let (f0, f1, f2, f3) = (c0[0], c1[0], c2[0], c3[0]);
                for ((((x, a0), a1), a2), a3) in col_t.iter_mut().zip(c0).zip(c1).zip(c2).zip(c3) {
                    *x -= a0 * f0 + a1 * f1 + a2 * f2 + a3 * f3;
                }
                q += 4;
            }
            for q in q..end - k {
                let cq = &panel[q * m + t..(q + 1) * m];
                let f = cq[0];
                for (x, a) in col_t.iter_mut().zip(cq) {
                    *x -= a * f;
                }
            }
        }
        k = end;
    }
    (perm, m)
}

/// Swaps rows and columns `k < p` of the symmetric matrix whose lower triangle is stored in
/// `data` (column-major, `m × m`), including rows `k`, `p` of the factor columns `0..k`
/// (LAPACK `dsyswapr` on the lower triangle).
fn swap_symmetric_lower(data: &mut [f64], m: usize, k: usize, p: usize) {
    debug_assert!(k < p && p < m);
    for c in 0..k {
        data.swap(c * m + k, c * m + p);
    }
    data.swap(k * m + k, p * m + p);
    // (i, k) ↔ (p, i) for k < i < p; (p, k) maps onto itself.
    for i in k + 1..p {
        data.swap(k * m + i, i * m + p);
    }
    // (i, k) ↔ (i, p) for i > p.
    for i in p + 1..m {
        data.swap(k * m + i, p * m + i);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factors::test_support::rng;
    use rand::RngExt;

    /// The rank threshold of marginalization (VINS `eps`).
    const EPS: f64 = 1e-8;

    /// The textbook version the lower-triangle factorisation replaces: full symmetric square
    /// updated at every pivot, rows and columns swapped with nalgebra.
    fn pivoted_cholesky_full_square(a: &DMatrix<f64>) -> (DMatrix<f64>, Vec<usize>, usize) {
        let n = a.nrows();
        let mut s = (a + a.transpose()) * 0.5;
        let mut perm: Vec<usize> = (0..n).collect();
        let mut rank = 0;
        while rank < n {
            let k = rank;
            let (p, d) = (k..n)
                .map(|i| (i, s[(i, i)]))
                .fold(
                    (k, f64::NEG_INFINITY),
                    |best, c| if c.1 > best.1 { c } else { best },
                );
            if !(d > EPS) {
                break;
            }
            s.swap_rows(k, p);
            s.swap_columns(k, p);
            perm.swap(k, p);
            let lkk = d.sqrt();
            s[(k, k)] = lkk;
            for i in k + 1..n {
                s[(i, k)] /= lkk;
            }
            for j in k + 1..n {
                for i in k + 1..n {
                    let v = s[(i, k)] * s[(j, k)];
                    s[(i, j)] -= v;
                }
            }
            rank += 1;
        }
        (s, perm, rank)
    }

    /// The in-place lower-triangle factorisation against (a) the full-square textbook version
    /// (same pivots, same factor) and (b) nalgebra's Cholesky of the permuted matrix, on a
    /// full-rank and a rank-deficient matrix.
    #[test]
    fn lower_triangle_pivoted_cholesky_matches_references() {
        let mut g = rng(41);
        for &(n, k) in &[(37usize, 60usize), (50, 23)] {
            let bm = DMatrix::from_fn(n, k, |_, _| g.random_range(-1.0..1.0));
            let mut a = &bm * bm.transpose();
            // Spread the diagonal so that pivoting actually reorders.
            for i in 0..n {
                let f = 1.0 + 3.0 * g.random_range(0.0..1.0);
                a.row_mut(i).scale_mut(f);
                a.column_mut(i).scale_mut(f);
            }
            let mut s = (&a + a.transpose()) * 0.5;
            let (perm, rank) = pivoted_cholesky_lower(&mut s, EPS);
            let (s_ref, perm_ref, rank_ref) = pivoted_cholesky_full_square(&a);
            assert_eq!((rank, &perm), (rank_ref, &perm_ref), "n={n} k={k}");
            assert_eq!(rank, n.min(k));
            for c in 0..rank {
                for i in c..n {
                    let (x, y) = (s[(i, c)], s_ref[(i, c)]);
                    assert!(
                        (x - y).abs() <= 1e-13 * y.abs().max(1.0),
                        "L[{i},{c}] {x} {y}"
                    );
                }
            }
            if rank == n {
                let ap = DMatrix::from_fn(n, n, |i, j| a[(perm[i], perm[j])]);
                let l_ref = ap.cholesky().expect("positive definite").l();
                let l = DMatrix::from_fn(n, n, |i, j| if i >= j { s[(i, j)] } else { 0.0 });
                assert!((&l - &l_ref).norm() < 1e-11 * l_ref.norm());
            }
            // Pivots in non-increasing order (each the largest remaining conditional variance).
            for c in 1..rank {
                assert!(s[(c, c)] <= s[(c - 1, c - 1)] * (1.0 + 1e-12));
            }
        }
    }
}
