//! Symmetric rank-k updates `C += α·M·Mᵀ` on the lower block triangle, as one GEMM per block
//! column (matrixmultiply through nalgebra): the landmark Schur term of the solver and the
//! `X·Xᵀ` of the reduced camera system.
//!
//! Owns the blocking of the symmetric product and the skipping of columns the caller declares
//! zero. It must not choose which columns are zero (the caller's ordering does) or read the
//! upper triangle.

use nalgebra::DMatrix;

/// Block-column width of the GEMMs of [`syrk_lower_prefix`] (lower block triangle only).
const PRODUCT_BLOCK: usize = 12;

/// `C[c.., c..] += alpha · M[c.., :k]·M[c.., :k]ᵀ` on the lower block triangle of `C` (block
/// columns of `PRODUCT_BLOCK`; the upper part of each diagonal block is written too and is
/// scratch), where block column `[c, c+cb)` uses only the first `k = leading(c + cb)` columns of
/// `M`: the caller orders `M`'s columns so that the later ones are zero in rows `< c + cb`
/// (their contribution to this block column would be exactly zero). One GEMM per block column:
/// the symmetric product costs about half the full one, less with the prefix.
pub fn syrk_lower_prefix(
    c: &mut DMatrix<f64>,
    alpha: f64,
    m: &DMatrix<f64>,
    leading: impl Fn(usize) -> usize,
) {
    let n = m.nrows();
    let mut col = 0;
    while col < n {
        let cb = PRODUCT_BLOCK.min(n - col);
        let k = leading(col + cb).min(m.ncols());
        if k > 0 {
            let rows = m.view((col, 0), (n - col, k));
            let cols_t = m.view((col, 0), (cb, k)).transpose();
            let mut target = c.view_mut((col, col), (n - col, cb));
            target.gemm(alpha, &rows, &cols_t, 1.0);
        }
        col += cb;
    }
}
