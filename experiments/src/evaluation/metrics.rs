//! The arithmetic behind the tables: network-only position errors (Table I), improvement
//! percentages (Tables II/III) and uncertainty-quality metrics of the predicted variances.
//!
//! Conventions, from the paper's §IV-C:
//! * Table I integrates the network's 1-s displacements from the true start pose into positions
//!   (`p_0 = p_GT,0`, `p_k = p_{k−1} + d_k`) and compares them with the ground truth at the
//!   window ends: per-axis MAE/MedAE of `|p̂_k − p_k|` and MAE/MedAE of the 3-D distance.
//!   Its "Average" row is the mean of the per-sequence values (checked against the paper's
//!   numbers in the tests of [`crate::report::tables`]).
//! * Improvement is `(baseline − icd) / baseline × 100`; positive means ICD is better.
//! * Uncertainty quality compares the per-axis errors `e = d̂ − d` with the predicted
//!   `σ² = exp(log σ²)`: the Gaussian NLL (the loss' `L_NLL` term,
//!   `½ Σ_k [log σ²_k + e²_k/σ²_k + log 2π]`, averaged over samples), the fraction of `|e_k| ≤ σ_k` and `≤ 2σ_k` per axis
//!   (ideal 68.27 % and 95.45 %), and the mean squared Mahalanobis distance `Σ_k e²_k/σ²_k`
//!   (ideal 3, the mean of χ²₃).

use crate::error::{ExpError, Result};
use nalgebra::Vector3;
use serde::Serialize;

/// Median with numpy's convention (mean of the two middle values for an even count,
/// [`icd_data::stats::median`]); an error for an empty set or one containing NaN.
pub fn median(values: &[f64]) -> Result<f64> {
    if values.is_empty() {
        return Err(ExpError::Input("median of an empty set".into()));
    }
    if values.iter().any(|v| v.is_nan()) {
        return Err(ExpError::Input("median of a set containing NaN".into()));
    }
    icd_data::stats::median(&mut values.to_vec())
        .ok_or_else(|| ExpError::Input("median of an empty set".into()))
}

/// Arithmetic mean of a non-empty set.
pub fn mean(values: &[f64]) -> Result<f64> {
    if values.is_empty() {
        return Err(ExpError::Input("mean of an empty set".into()));
    }
    Ok(values.iter().sum::<f64>() / values.len() as f64)
}

/// Network-only positions: `[start, start + d_1, start + d_1 + d_2, …]` (length `n + 1`).
pub fn integrate_displacements(
    start: Vector3<f64>,
    displacements: &[Vector3<f64>],
) -> Vec<Vector3<f64>> {
    let mut out = Vec::with_capacity(displacements.len() + 1);
    let mut p = start;
    out.push(p);
    for d in displacements {
        p += d;
        out.push(p);
    }
    out
}

/// Per-axis variance of the integrated positions when the window errors are independent:
/// `[0, σ²_1, σ²_1 + σ²_2, …]` (length `n + 1`, the start pose is exact). Used for the ±1σ
/// bands of the paper's Fig. 3.
pub fn integrate_variances(variances: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    integrate_displacements(Vector3::zeros(), variances)
}

/// Table I metrics of one sequence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PositionErrorSummary {
    /// Mean absolute error per axis x, y, z \[m\].
    pub mae: [f64; 3],
    /// Median absolute error per axis \[m\].
    pub medae: [f64; 3],
    /// Mean of the 3-D Euclidean error \[m\].
    pub mae_3d: f64,
    /// Median of the 3-D Euclidean error \[m\].
    pub medae_3d: f64,
    /// Number of compared positions.
    pub n: usize,
}

/// Table I metrics of predicted positions against ground truth (same length, same times).
/// Pass the positions *after* the start pose if the exact start should not count (the paper
/// does not say; [`crate::report::tables`] documents the choice made by the caller).
pub fn position_errors(
    predicted: &[Vector3<f64>],
    ground_truth: &[Vector3<f64>],
) -> Result<PositionErrorSummary> {
    if predicted.len() != ground_truth.len() {
        return Err(ExpError::Input(format!(
            "position errors: {} predicted vs {} ground-truth positions",
            predicted.len(),
            ground_truth.len()
        )));
    }
    if predicted.is_empty() {
        return Err(ExpError::Input("position errors: no positions".into()));
    }
    let diffs: Vec<Vector3<f64>> = predicted
        .iter()
        .zip(ground_truth)
        .map(|(p, g)| p - g)
        .collect();
    if diffs.iter().any(|d| !d.iter().all(|x| x.is_finite())) {
        return Err(ExpError::Input(
            "position errors: non-finite position".into(),
        ));
    }
    let mut mae = [0.0; 3];
    let mut medae = [0.0; 3];
    for k in 0..3 {
        let abs: Vec<f64> = diffs.iter().map(|d| d[k].abs()).collect();
        mae[k] = mean(&abs)?;
        medae[k] = median(&abs)?;
    }
    let norms: Vec<f64> = diffs.iter().map(|d| d.norm()).collect();
    Ok(PositionErrorSummary {
        mae,
        medae,
        mae_3d: mean(&norms)?,
        medae_3d: median(&norms)?,
        n: diffs.len(),
    })
}

/// `(baseline − ours) / baseline × 100`. The baseline must be positive and finite.
pub fn improvement_pct(baseline: f64, ours: f64) -> Result<f64> {
    if !(baseline > 0.0 && baseline.is_finite() && ours.is_finite()) {
        return Err(ExpError::Input(format!(
            "improvement needs a positive finite baseline and a finite value (baseline {baseline}, ours {ours})"
        )));
    }
    Ok((baseline - ours) / baseline * 100.0)
}

/// Error function, |error| < 1e-13 on the range used here (Taylor series up to |x| = 3,
/// a continued fraction for erfc beyond). No crate in the tree provides it.
pub fn erf(x: f64) -> f64 {
    if x < 0.0 {
        return -erf(-x);
    }
    if x <= 3.0 {
        // erf x = 2/√π Σ (−1)ⁿ x^{2n+1} / (n! (2n+1)); terms peak near n ≈ x² and then fall fast.
        let mut term = x; // (−1)ⁿ x^{2n+1} / n!
        let mut sum = x;
        let x2 = x * x;
        for n in 1..200 {
            term *= -x2 / n as f64;
            let add = term / (2 * n + 1) as f64;
            sum += add;
            if add.abs() < 1e-17 * sum.abs() {
                break;
            }
        }
        sum * std::f64::consts::FRAC_2_SQRT_PI
    } else {
        // erfc x = exp(−x²)/√π · 1/(x + (1/2)/(x + 1/(x + (3/2)/(x + 2/(x + …))))), evaluated
        // bottom-up; 60 levels are far more than enough for x > 3.
        let mut f = x;
        for k in (1..=60).rev() {
            f = x + (k as f64 / 2.0) / f;
        }
        1.0 - (-x * x).exp() / (std::f64::consts::PI.sqrt() * f)
    }
}

/// Probability that a standard normal variable lies in `[−z, z]`: `erf(z/√2)`.
pub fn normal_coverage(z: f64) -> f64 {
    erf(z / std::f64::consts::SQRT_2)
}

/// The `z` with `normal_coverage(z) = p`, for `0 ≤ p < 1` (bisection; 1e-14 in z).
pub fn normal_quantile_two_sided(p: f64) -> Result<f64> {
    if !(0.0..1.0).contains(&p) {
        return Err(ExpError::Input(format!(
            "coverage level {p} is not in [0, 1)"
        )));
    }
    let (mut lo, mut hi) = (0.0f64, 40.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if normal_coverage(mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-14 {
            break;
        }
    }
    Ok(0.5 * (lo + hi))
}

/// Uncertainty-quality metrics of predicted Gaussian errors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct UncertaintyQuality {
    pub n: usize,
    /// Mean over samples of `½ Σ_k [log σ²_k + e²_k/σ²_k + log 2π]` (nats per sample).
    pub nll: f64,
    /// Fraction of samples with `|e_k| ≤ σ_k`, per axis (ideal 0.6827).
    pub within_1sigma: [f64; 3],
    /// Fraction with `|e_k| ≤ 2σ_k`, per axis (ideal 0.9545).
    pub within_2sigma: [f64; 3],
    /// Mean of `Σ_k e²_k/σ²_k` (ideal 3).
    pub mean_mahalanobis_sq: f64,
}

/// Ideal values of [`UncertaintyQuality`] for perfectly calibrated Gaussians.
pub fn ideal_within_1sigma() -> f64 {
    normal_coverage(1.0)
}
pub fn ideal_within_2sigma() -> f64 {
    normal_coverage(2.0)
}
pub const IDEAL_MEAN_MAHALANOBIS_SQ: f64 = 3.0;

fn check_errors_and_log_var(errors: &[Vector3<f64>], log_var: &[Vector3<f64>]) -> Result<()> {
    if errors.len() != log_var.len() {
        return Err(ExpError::Input(format!(
            "uncertainty: {} errors vs {} log-variances",
            errors.len(),
            log_var.len()
        )));
    }
    if errors.is_empty() {
        return Err(ExpError::Input("uncertainty: no samples".into()));
    }
    if errors
        .iter()
        .chain(log_var)
        .any(|v| !v.iter().all(|x| x.is_finite()))
    {
        return Err(ExpError::Input(
            "uncertainty: non-finite error or log-variance".into(),
        ));
    }
    Ok(())
}

/// Uncertainty quality of errors `e = predicted − true` given predicted `log σ²` per axis.
pub fn uncertainty_quality(
    errors: &[Vector3<f64>],
    log_var: &[Vector3<f64>],
) -> Result<UncertaintyQuality> {
    check_errors_and_log_var(errors, log_var)?;
    let n = errors.len() as f64;
    let ln_2pi = (2.0 * std::f64::consts::PI).ln();
    let (mut nll, mut maha) = (0.0, 0.0);
    let mut w1 = [0usize; 3];
    let mut w2 = [0usize; 3];
    for (e, lv) in errors.iter().zip(log_var) {
        for k in 0..3 {
            let var = lv[k].exp();
            let r2 = e[k] * e[k] / var;
            nll += 0.5 * (lv[k] + r2 + ln_2pi);
            maha += r2;
            let sigma = var.sqrt();
            w1[k] += usize::from(e[k].abs() <= sigma);
            w2[k] += usize::from(e[k].abs() <= 2.0 * sigma);
        }
    }
    Ok(UncertaintyQuality {
        n: errors.len(),
        nll: nll / n,
        within_1sigma: w1.map(|c| c as f64 / n),
        within_2sigma: w2.map(|c| c as f64 / n),
        mean_mahalanobis_sq: maha / n,
    })
}

/// One point of a calibration curve: at nominal two-sided coverage `expected`, the observed
/// fraction of `|e_k| ≤ z·σ_k` per axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CalibrationPoint {
    pub expected: f64,
    pub observed: [f64; 3],
}

/// Expected vs observed coverage at the given nominal levels (each in `[0, 1)`).
pub fn calibration_curve(
    errors: &[Vector3<f64>],
    log_var: &[Vector3<f64>],
    levels: &[f64],
) -> Result<Vec<CalibrationPoint>> {
    check_errors_and_log_var(errors, log_var)?;
    let n = errors.len() as f64;
    // |e|/σ per axis, computed once.
    let z: Vec<[f64; 3]> = errors
        .iter()
        .zip(log_var)
        .map(|(e, lv)| [0, 1, 2].map(|k| e[k].abs() / (0.5 * lv[k]).exp()))
        .collect();
    levels
        .iter()
        .map(|&p| {
            let zp = normal_quantile_two_sided(p)?;
            let observed = [0, 1, 2].map(|k| z.iter().filter(|zz| zz[k] <= zp).count() as f64 / n);
            Ok(CalibrationPoint {
                expected: p,
                observed,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    #[test]
    fn median_and_mean_by_hand() {
        assert_eq!(median(&[3.0, 1.0, 2.0]).unwrap(), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]).unwrap(), 2.5);
        assert_eq!(mean(&[1.0, 2.0, 6.0]).unwrap(), 3.0);
        assert!(median(&[]).is_err());
        assert!(median(&[1.0, f64::NAN]).is_err());
    }

    #[test]
    fn integration_sums_displacements_from_the_start() {
        let p = integrate_displacements(v(1.0, 2.0, 3.0), &[v(1.0, 0.0, 0.0), v(0.0, -1.0, 0.5)]);
        assert_eq!(
            p,
            vec![v(1.0, 2.0, 3.0), v(2.0, 2.0, 3.0), v(2.0, 1.0, 3.5)]
        );
        let s = integrate_variances(&[v(0.25, 1.0, 4.0), v(0.75, 1.0, 0.0)]);
        assert_eq!(s[2], v(1.0, 2.0, 4.0));
    }

    #[test]
    fn table1_metrics_by_hand() {
        // errors (pred − gt): (3, 0, 4), (−1, 0, 0), (0, 2, 0), (0, 0, −1)
        let gt = vec![v(0.0, 0.0, 0.0); 4];
        let pred = vec![
            v(3.0, 0.0, 4.0),
            v(-1.0, 0.0, 0.0),
            v(0.0, 2.0, 0.0),
            v(0.0, 0.0, -1.0),
        ];
        let s = position_errors(&pred, &gt).unwrap();
        assert_eq!(s.mae, [1.0, 0.5, 1.25]);
        assert_eq!(s.medae, [0.5, 0.0, 0.5]);
        // 3-D norms 5, 1, 2, 1: mean 2.25, median 1.5
        assert_eq!(s.mae_3d, 2.25);
        assert_eq!(s.medae_3d, 1.5);
        assert_eq!(s.n, 4);
        assert!(position_errors(&pred[..3], &gt).is_err());
    }

    #[test]
    fn improvement_matches_paper_rows() {
        // Table II, ind_frw_6: 10.73 → 3.70 is 65.5 %; 5.30 → 1.70 is 67.9 %.
        assert!((improvement_pct(10.73, 3.70).unwrap() - 65.5).abs() < 0.05);
        assert!((improvement_pct(5.30, 1.70).unwrap() - 67.9).abs() < 0.05);
        assert_eq!(improvement_pct(4.0, 5.0).unwrap(), -25.0);
        assert!(improvement_pct(0.0, 1.0).is_err());
    }

    #[test]
    fn erf_reference_values() {
        // Values from tables of the error function (Abramowitz & Stegun 7.1, 15 digits).
        let table = [
            (0.5, 0.520499877813047),
            (1.0, 0.842700792949715),
            (2.0, 0.995322265018953),
            (3.0, 0.999977909503001),
            (3.5, 0.999999256901628),
        ];
        for (x, want) in table {
            assert!(
                (erf(x) - want).abs() < 1e-13,
                "erf({x}) = {} vs {want}",
                erf(x)
            );
            assert!((erf(-x) + want).abs() < 1e-13);
        }
        assert!((ideal_within_1sigma() - 0.682689492137086).abs() < 1e-13);
        assert!((ideal_within_2sigma() - 0.954499736103642).abs() < 1e-13);
        assert!((normal_quantile_two_sided(0.95).unwrap() - 1.959963984540054).abs() < 1e-12);
    }

    #[test]
    fn uncertainty_quality_by_hand() {
        // σ = 1 on x, 2 on y, 0.5 on z (log σ² = 0, ln 4, ln 0.25).
        let lv = vec![v(0.0, 4f64.ln(), 0.25f64.ln()); 2];
        let e = vec![v(0.5, 3.0, 0.0), v(-1.5, 1.0, 1.0)];
        let q = uncertainty_quality(&e, &lv).unwrap();
        // |e|/σ: x 0.5, 1.5; y 1.5, 0.5; z 0, 2
        assert_eq!(q.within_1sigma, [0.5, 0.5, 0.5]);
        assert_eq!(q.within_2sigma, [1.0, 1.0, 1.0]);
        // Σ r² per sample: 0.25 + 2.25 + 0 = 2.5; 2.25 + 0.25 + 4 = 6.5 → mean 4.5
        assert!((q.mean_mahalanobis_sq - 4.5).abs() < 1e-14);
        // NLL per sample = ½[Σ log σ² + Σ r² + 3 log 2π]; Σ log σ² = ln 4 + ln 0.25 = 0.
        let want = 0.5 * (4.5 + 3.0 * (2.0 * std::f64::consts::PI).ln());
        assert!((q.nll - want).abs() < 1e-14);
        assert!(uncertainty_quality(&e, &lv[..1]).is_err());
    }

    #[test]
    fn calibration_curve_counts_inside_quantiles() {
        let lv = vec![v(0.0, 0.0, 0.0); 4];
        let e = vec![
            v(0.1, 0.5, 3.0),
            v(0.9, 1.2, 3.0),
            v(1.5, 2.5, 3.0),
            v(-2.5, 0.2, 3.0),
        ];
        let c = calibration_curve(&e, &lv, &[0.0, 0.6826894921370859, 0.95]).unwrap();
        assert_eq!(c[0].observed, [0.0, 0.0, 0.0]);
        // within 1σ: x 0.1, 0.9 → 0.5; y 0.5, 0.2 → 0.5; z none.
        assert_eq!(c[1].observed, [0.5, 0.5, 0.0]);
        // within 1.96σ: x 3 of 4; y 3 of 4; z none.
        assert_eq!(c[2].observed, [0.75, 0.75, 0.0]);
    }
}
