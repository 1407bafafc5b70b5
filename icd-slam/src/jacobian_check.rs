//! Reusable analytic-vs-finite-difference Jacobian check on the tangent space.
//!
//! Owns only the comparison: central differences of a residual function of a tangent
//! perturbation, and a per-column relative error. Every factor's tests call it; it must not
//! know any factor. Unlike basalt's `test_jacobian` (which only prints), the macro asserts.

use nalgebra::{DMatrix, DVector};

/// Central finite-difference Jacobian of `f` at `δ = 0`, with step `h` on each of `dim`
/// tangent coordinates.
pub fn numeric_jacobian(
    f: &dyn Fn(&DVector<f64>) -> DVector<f64>,
    dim: usize,
    h: f64,
) -> DMatrix<f64> {
    let r0 = f(&DVector::zeros(dim));
    let mut j = DMatrix::zeros(r0.len(), dim);
    for c in 0..dim {
        let mut d = DVector::zeros(dim);
        d[c] = h;
        let plus = f(&d);
        d[c] = -h;
        let minus = f(&d);
        j.set_column(c, &((plus - minus) / (2.0 * h)));
    }
    j
}

/// Largest per-column relative error `‖fd_c − J_c‖ / max(‖J_c‖, 1e-3·max_c‖J_c‖, 1e-12)`.
/// The floor keeps columns that are (correctly) almost zero from dominating through rounding,
/// while a wrong non-zero column still shows up against the matrix scale.
pub fn max_relative_error(analytic: &DMatrix<f64>, numeric: &DMatrix<f64>) -> f64 {
    assert_eq!(analytic.shape(), numeric.shape(), "Jacobian shapes differ");
    let max_col = (0..analytic.ncols())
        .map(|c| analytic.column(c).norm())
        .fold(0.0, f64::max);
    (0..analytic.ncols())
        .map(|c| {
            let denom = analytic.column(c).norm().max(1e-3 * max_col).max(1e-12);
            (numeric.column(c) - analytic.column(c)).norm() / denom
        })
        .fold(0.0, f64::max)
}

/// Asserts that `analytic` matches central differences of `f` (a residual of a tangent
/// perturbation) to relative error `tol` (default 1e-5), printing both on failure.
#[macro_export]
macro_rules! assert_jacobian {
    ($name:expr, $f:expr, $analytic:expr) => {
        $crate::assert_jacobian!($name, $f, $analytic, 1e-5)
    };
    ($name:expr, $f:expr, $analytic:expr, $tol:expr) => {{
        let analytic: &nalgebra::DMatrix<f64> = &$analytic;
        let numeric = $crate::jacobian_check::numeric_jacobian(&$f, analytic.ncols(), 1e-6);
        let err = $crate::jacobian_check::max_relative_error(analytic, &numeric);
        assert!(
            err < $tol,
            "{}: Jacobian relative error {:.3e} ≥ {:.1e}\nanalytic {}\nnumeric {}",
            $name,
            err,
            $tol,
            analytic,
            numeric
        );
    }};
}

#[cfg(test)]
mod tests {
    use nalgebra::{DMatrix, DVector};

    fn f(d: &DVector<f64>) -> DVector<f64> {
        DVector::from_vec(vec![
            (1.0 + d[0]).sin() * d[1].exp(),
            d[0] * d[0] + 3.0 * d[1],
        ])
    }

    #[test]
    fn accepts_the_right_jacobian() {
        let j = DMatrix::from_row_slice(2, 2, &[1f64.cos(), 1f64.sin(), 0.0, 3.0]);
        assert_jacobian!("toy", f, j);
    }

    /// The check itself can fail: a wrong entry is detected.
    #[test]
    fn rejects_a_wrong_jacobian() {
        let j = DMatrix::from_row_slice(2, 2, &[1f64.cos(), 1f64.sin(), 0.0, 3.0001]);
        let num = super::numeric_jacobian(&f, 2, 1e-6);
        assert!(super::max_relative_error(&j, &num) > 1e-5);
    }
}
