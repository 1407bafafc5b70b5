//! The "Agreement with the paper" lines: one comparison per table, computed from our rows
//! and the paper's numbers ([`crate::paper`]).
//!
//! Text only; must not compute a table's numbers again.

use crate::evaluation::predictions::Evaluated;
use crate::paper;
use crate::report::tables::{self, ApeComparisonRow};

/// One-line comparisons with the paper, computed from our rows.
pub(crate) fn findings(
    evals: Option<&[Evaluated]>,
    ape: &[Option<Vec<ApeComparisonRow>>; 2],
) -> Vec<String> {
    let mut out = Vec::new();
    if let Some(evals) = evals.filter(|e| !e.is_empty()) {
        let n = evals.len() as f64;
        let mae: f64 = evals
            .iter()
            .map(|(_, _, e)| e.position_errors.mae_3d)
            .sum::<f64>()
            / n;
        let axes: [f64; 3] = std::array::from_fn(|k| {
            evals
                .iter()
                .map(|(_, _, e)| e.position_errors.mae[k])
                .sum::<f64>()
                / n
        });
        let p = paper::TABLE1_AVERAGE;
        out.push(format!(
            "- **Table I**: average 3-D MAE of the network-only positions {mae:.2} m (paper {:.2} m, ratio {:.2}); per axis x/y/z {:.2} / {:.2} / {:.2} m (paper {:.2} / {:.2} / {:.2} m).",
            p.mae_3d,
            mae / p.mae_3d,
            axes[0], axes[1], axes[2], p.mae[0], p.mae[1], p.mae[2]
        ));
        let w1: f64 = evals
            .iter()
            .map(|(_, _, e)| e.uncertainty.within_1sigma.iter().sum::<f64>() / 3.0)
            .sum::<f64>()
            / n;
        let d2: f64 = evals
            .iter()
            .map(|(_, _, e)| e.uncertainty.mean_mahalanobis_sq)
            .sum::<f64>()
            / n;
        out.push(format!(
            "- **Uncertainty** (the paper claims calibrated σ but reports no measure): on average {:.0} % of the per-window errors lie within ±1σ (ideal: 68 %) and the mean squared Mahalanobis distance is {d2:.2} (ideal: 3) — the predicted σ is {}.",
            100.0 * w1,
            if d2 > 4.5 { "too small (over-confident)" } else if d2 < 2.0 { "too large (under-confident)" } else { "roughly calibrated" }
        ));
    }
    for (k, rows) in ape.iter().enumerate() {
        let Some(rows) = rows.as_ref().filter(|r| !r.is_empty()) else {
            continue;
        };
        let (name, paper_rows, paper_avg) = if k == 0 {
            ("Table II", &paper::TABLE2, &paper::TABLE2_AVERAGE)
        } else {
            ("Table III", &paper::TABLE3, &paper::TABLE3_AVERAGE)
        };
        for method in tables::ape_methods(rows) {
            let rows: Vec<ApeComparisonRow> = rows
                .iter()
                .filter(|r| r.method == method)
                .cloned()
                .collect();
            let better = rows.iter().filter(|r| r.icd.mean < r.baseline.mean).count();
            let paper_better = rows
                .iter()
                .filter(|r| {
                    paper_rows
                        .iter()
                        .any(|p| p.sequence == r.sequence && p.icd_mean < p.baseline_mean)
                })
                .count();
            let avg = tables::ape_average(&rows).ok();
            out.push(format!(
                "- **{name}**, {method}: lowers the mean APE on {better} of {} sequences (the paper's ICD-Net: {paper_better} of them){}.",
                rows.len(),
                avg.map(|(b, i, imp)| format!(
                    "; average mean APE {:.2} m → {:.2} m, average improvement {:.1} % (max) / {:.1} % (mean) against the paper's {:.1} % / {:.1} % ({:.2} m → {:.2} m)",
                    b.mean, i.mean, imp[0], imp[1], paper_avg.improvement_max_pct, paper_avg.improvement_mean_pct, paper_avg.baseline_mean, paper_avg.icd_mean
                ))
                .unwrap_or_default()
            ));
        }
    }
    if let (Some(normal), Some(black)) = (&ape[0], &ape[1]) {
        let ratios: Vec<String> = normal
            .iter()
            .filter_map(|n| {
                let b = black
                    .iter()
                    .find(|b| b.sequence == n.sequence && b.method == n.method)?;
                Some(format!(
                    "{} ×{:.1} baseline / ×{:.1} {}",
                    n.sequence,
                    b.baseline.mean / n.baseline.mean,
                    b.icd.mean / n.icd.mean,
                    n.method.split(':').next().unwrap_or(&n.method)
                ))
            })
            .collect();
        if !ratios.is_empty() {
            out.push(format!(
                "- **Blackout effect** (mean APE with blackout / without, each method against its own baseline): {}. The paper's baseline grows ×1.8 (ind_frw_6) to ×61 (ind_frw_3).",
                ratios.join("; ")
            ));
        }
    }
    out
}
