//! The blur sweep of `experiments rendered`: the estimator on rendered images (the front-end
//! tracking them) at several exposure times, for the baseline, the body network (calibrated σ)
//! and the displacement oracle at σ = [`super::ORACLE_SIGMA_M`], without and with each test
//! sequence's Table III blackout. One table, two figures and the findings computed from the
//! table's numbers.
//!
//! Each exposure is its own dataset directory (rendered by the caller); its runs live in that
//! directory's `trajectories/`. Runs go through [`crate::runs`]; must not render.

use super::{
    StudyRow, ablation_rows, avg, blackout_request, ensure, failed_runs_text, ground_truths,
    mean_ape, ratio,
};
use crate::error::Result;
use crate::figures::{self, LogLineSeries, LogLinesFigure};
use crate::inputs::{Protocol, RunInputs};
use crate::report::tables::{Cell, Column, Table};
use crate::report::writer::Report;
use crate::runs::{Variant, count_ran};
use std::path::{Path, PathBuf};

/// One exposure's rendered dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct BlurDataset {
    pub exposure_ms: f64,
    pub dir: PathBuf,
}

/// The sweep's rows: baseline, body network calibrated (with body weights), oracle σ 0.3.
pub fn blur_rows(paper_weights: &Path, body_weights: Option<&Path>) -> Vec<StudyRow> {
    ablation_rows(paper_weights, body_weights)
        .into_iter()
        .filter(|r| matches!(r.tag, "baseline" | "body-cal" | "oracle-0.3"))
        .collect()
}

/// Mean APE over the sequences, `[dataset][row][protocol]`, `None` where a run failed.
pub type BlurGrid = Vec<Vec<[Option<f64>; 2]>>;

/// `inputs` pointed at one exposure's dataset and its trajectories.
fn inputs_for(inputs: &RunInputs, d: &BlurDataset) -> RunInputs {
    let mut i = inputs.clone();
    i.data = d.dir.clone();
    i.trajectories = Some(d.dir.join("trajectories"));
    i
}

/// Runs (or re-uses) every cell, then adds the table, the figures and the findings.
pub fn add_blur_sweep(
    report: &mut Report,
    inputs: &RunInputs,
    datasets: &[BlurDataset],
) -> Result<BlurGrid> {
    let rows = blur_rows(&inputs.weights, inputs.studies.body_weights.as_deref());
    let (mut total, mut ran, mut failed) = (0, 0, String::new());
    let mut grid: BlurGrid = Vec::new();
    for d in datasets {
        let di = inputs_for(inputs, d);
        let mut reqs = Vec::new();
        for row in &rows {
            for seq in &di.sequences {
                for p in Protocol::BOTH {
                    reqs.push(blackout_request(&di, row, seq, p)?);
                }
            }
        }
        if let Some(r) = ensure(&di, &reqs)? {
            total += r.len();
            ran += count_ran(&r);
            failed.push_str(&failed_runs_text(&r));
        }
        let gt = ground_truths(&di)?;
        let mut per_row = Vec::new();
        for row in &rows {
            let mut cell = [None, None];
            for (k, p) in Protocol::BOTH.iter().enumerate() {
                let mut v = Vec::new();
                for seq in &di.sequences {
                    v.push(mean_ape(&di, &gt, &blackout_request(&di, row, seq, *p)?)?);
                }
                cell[k] = avg(&v);
            }
            per_row.push(cell);
        }
        grid.push(per_row);
    }
    if total > 0 {
        report.text(&format!(
            "{total} estimator runs on the rendered images ({ran} ran here, {} re-used): {} exposures × {} modes × {} sequences × without / with the Table III blackout; every run tracks the images with icd-slam's front-end (`--frontend images`).{failed}",
            total - ran,
            datasets.len(),
            rows.len(),
            inputs.sequences.len()
        ));
    }
    let t = blur_table(&rows, datasets, &grid, report.is_simulated())?;
    report.add_table(&t)?;
    for (k, p) in Protocol::BOTH.iter().enumerate() {
        plot_blur(report, &rows, datasets, &grid, k, *p)?;
    }
    report.text(&findings(&rows, datasets, &grid));
    Ok(grid)
}

fn blur_table(
    rows: &[StudyRow],
    datasets: &[BlurDataset],
    grid: &BlurGrid,
    simulated: bool,
) -> Result<Table> {
    let mut t = Table::new(
        "blur_sweep",
        "Blur sweep — mean APE on rendered images against the exposure time",
        vec![
            Column::number("exposure_ms", "Exposure", "ms", 0),
            Column::text("mode", "Mode"),
            Column::number("mean_ape_m", "Mean APE, no blackout", "m", 3),
            Column::number("ratio_to_baseline", "× baseline", "", 2),
            Column::number("mean_ape_blackout_m", "Mean APE, blackout", "m", 3),
            Column::number("ratio_to_baseline_blackout", "× baseline (blackout)", "", 2),
        ],
    );
    for (d, ds) in datasets.iter().enumerate() {
        for (r, row) in rows.iter().enumerate() {
            let [a, b] = grid[d][r];
            t.push_row(vec![
                Cell::from(ds.exposure_ms),
                row.label.into(),
                a.into(),
                ratio(a, grid[d][0][0]).into(),
                b.into(),
                ratio(b, grid[d][0][1]).into(),
            ])?;
        }
    }
    if simulated {
        t.mark_simulated();
    }
    t.note("Mean over the three test sequences of each run's mean APE (SE(3)-aligned); × baseline = the mode's mean / the baseline's at the same exposure and protocol; — = a run failed (listed above).");
    Ok(t)
}

fn plot_blur(
    report: &mut Report,
    rows: &[StudyRow],
    datasets: &[BlurDataset],
    grid: &BlurGrid,
    k: usize,
    protocol: Protocol,
) -> Result<()> {
    let series: Vec<LogLineSeries> = rows
        .iter()
        .enumerate()
        .map(|(r, row)| LogLineSeries {
            name: row.label.to_string(),
            points: datasets
                .iter()
                .enumerate()
                .map(|(d, ds)| (ds.exposure_ms, grid[d][r][k].unwrap_or(f64::NAN)))
                .collect(),
            connect: true,
            dashed: row.variant == Variant::Baseline,
            members: Vec::new(),
            no_markers: false,
            color: None,
        })
        .collect();
    let (name, title, what) = match protocol {
        Protocol::NoBlackout => (
            "blur_sweep.png",
            "Exposure time against mean APE (rendered images)",
            "no blackout",
        ),
        Protocol::Blackout => (
            "blur_sweep_blackout.png",
            "Exposure time against mean APE, with the camera blackout",
            "each sequence's Table III blackout",
        ),
    };
    let subtitle = format!("mean over the three test sequences; {what}; front-end on the images");
    figures::plot_log_lines(
        &report.figure_path(name),
        &LogLinesFigure {
            title,
            subtitle: Some(&subtitle),
            x_desc: "exposure time [ms] (motion blur over the exposure)",
            y_desc: "mean APE [m] (log scale)",
            x_categories: None,
            series: &series,
            member_names: &[],
            value_labels: false,
            shade_x: None,
            mark_x: None,
            simulated: report.is_simulated(),
        },
    )?;
    report.add_figure(
        name,
        &format!(
            "mean APE over the test sequences against the exposure time, {what}, one line per mode (baseline dashed)"
        ),
    )
}

/// Where the baseline degrades (the first exposure whose mean APE is over 1.5 × the unblurred
/// one) and what the network and the oracle do there, from the table's numbers.
fn findings(rows: &[StudyRow], datasets: &[BlurDataset], grid: &BlurGrid) -> String {
    let fmt = |x: Option<f64>| x.map_or("—".to_string(), |v| format!("{v:.3} m"));
    let mut out = Vec::new();
    for (k, p) in Protocol::BOTH.iter().enumerate() {
        let what = if p.is_blackout() {
            "with the blackout"
        } else {
            "without blackout"
        };
        let base0 = grid.first().and_then(|g| g[0][k]);
        let degraded = datasets
            .iter()
            .enumerate()
            .find(|(d, _)| matches!((grid[*d][0][k], base0), (Some(a), Some(b)) if a > 1.5 * b));
        let line = match degraded {
            Some((d, ds)) => {
                let others: Vec<String> = rows
                    .iter()
                    .enumerate()
                    .skip(1)
                    .map(|(r, row)| {
                        format!(
                            "{} {} (× {})",
                            row.label,
                            fmt(grid[d][r][k]),
                            ratio(grid[d][r][k], grid[d][0][k])
                                .map_or("—".into(), |x| format!("{x:.2}"))
                        )
                    })
                    .collect();
                format!(
                    "**{what}**: the baseline first degrades (mean APE over 1.5 × its unblurred {}) at **{} ms**: {}; there {}.",
                    fmt(base0),
                    ds.exposure_ms,
                    fmt(grid[d][0][k]),
                    others.join(", ")
                )
            }
            None => format!(
                "**{what}**: the baseline does not degrade past 1.5 × its unblurred {} at any exposure up to {} ms (largest: {}).",
                fmt(base0),
                datasets.last().map_or(0.0, |d| d.exposure_ms),
                fmt(datasets
                    .iter()
                    .enumerate()
                    .filter_map(|(d, _)| grid[d][0][k])
                    .reduce(f64::max))
            ),
        };
        out.push(line);
        // Every other mode's ratio to the baseline over the exposures.
        for (r, row) in rows.iter().enumerate().skip(1) {
            let ratios: Vec<f64> = (0..datasets.len())
                .filter_map(|d| ratio(grid[d][r][k], grid[d][0][k]))
                .collect();
            if let (Some(lo), Some(hi)) = (
                ratios.iter().copied().reduce(f64::min),
                ratios.iter().copied().reduce(f64::max),
            ) {
                out.push(format!(
                    "{} {what}: × {lo:.2}–{hi:.2} the baseline over the exposures.",
                    row.label
                ));
            }
        }
    }
    format!("Computed from the table: {}", out.join(" "))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn datasets(e: &[f64]) -> Vec<BlurDataset> {
        e.iter()
            .map(|&exposure_ms| BlurDataset {
                exposure_ms,
                dir: PathBuf::new(),
            })
            .collect()
    }

    /// The findings name the first exposure at which the baseline passes 1.5 × its unblurred
    /// APE, with the other modes' values and ratios there, per protocol; and say so when it
    /// never does.
    #[test]
    fn findings_name_the_exposure_where_the_baseline_degrades() {
        let rows = blur_rows(Path::new("paper"), Some(Path::new("body")));
        assert_eq!(
            rows.iter().map(|r| r.tag).collect::<Vec<_>>(),
            ["baseline", "body-cal", "oracle-0.3"]
        );
        let d = datasets(&[0.0, 5.0, 10.0]);
        let cell = |a: f64, b: f64| [Some(a), Some(b)];
        let grid: BlurGrid = vec![
            vec![cell(0.2, 1.0), cell(0.22, 0.9), cell(0.1, 0.5)],
            vec![cell(0.29, 1.2), cell(0.25, 1.0), cell(0.12, 0.6)],
            vec![cell(0.4, 1.4), cell(0.3, 1.1), cell(0.15, 0.7)],
        ];
        let text = findings(&rows, &d, &grid);
        // Without blackout: 0.29 < 0.30, 0.40 > 0.30 → 10 ms, body 0.300 m = × 0.75.
        assert!(text.contains("**without blackout**: the baseline first degrades (mean APE over 1.5 × its unblurred 0.200 m) at **10 ms**: 0.400 m"), "{text}");
        assert!(text.contains("(× 0.75)"), "{text}");
        // With the blackout it never passes 1.5 × 1.0 m.
        assert!(text.contains("**with the blackout**: the baseline does not degrade past 1.5 × its unblurred 1.000 m at any exposure up to 10 ms (largest: 1.400 m)"), "{text}");
        // Body with the blackout: 0.9, 1.0/1.2, 1.1/1.4 → × 0.79–0.90.
        assert!(text.contains("body network, calibrated σ (the default) with the blackout: × 0.79–0.90 the baseline over the exposures."), "{text}");
        let t = blur_table(&rows, &d, &grid, true).unwrap();
        assert_eq!(t.rows.len(), 9);
    }
}
