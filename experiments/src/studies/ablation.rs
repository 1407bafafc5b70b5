//! The ablation: which part of the paper's recipe fails and what each new piece buys
//! ([`super::ablation_rows`]): per row the network-only figures, the Table II / III mean APE
//! and improvement over the baseline, estimator failures and whether the runs read ground
//! truth; one table and one figure.
//!
//! Runs go through [`crate::runs`]; must not add rows of its own (the rows are the module's).

use super::{
    GATE_CHI2, ORACLE_SEED, ORACLE_SIGMA_M, RowNetwork, StudyOptions, StudyRow, ablation_rows,
    blackout_request, ensure, failed_runs_text, ground_truths, mean, mean_ape, summary_facts,
};
use crate::error::Result;
use crate::evaluation::network::NetworkEvaluation;
use crate::evaluation::predictions::{Evaluated, predict_and_evaluate};
use crate::figures::{self, LogRowsFigure, LogRowsSeries, RowValues};
use crate::inputs::{Protocol, RunInputs};
use crate::report::tables::{Column, Table};
use crate::report::writer::Report;
use crate::runs::{RunRecord, Variant, count_ran};
use icd_data::PoseSample;
use std::collections::HashMap;
use std::path::Path;

/// Per-sequence mean APE of `row` and of the baseline, with or without the Table III blackout.
struct ApeColumn {
    /// Per sequence: `(row, baseline)`.
    per_sequence: Vec<(String, Option<f64>, Option<f64>)>,
}

impl ApeColumn {
    /// Mean over sequences of the row's mean APE (only when every sequence has one).
    fn mean(&self) -> Option<f64> {
        let v: Option<Vec<f64>> = self.per_sequence.iter().map(|(_, r, _)| *r).collect();
        mean(&v?)
    }

    /// The row's mean over the baseline's mean.
    fn mean_ratio(&self) -> Option<f64> {
        let b: Option<Vec<f64>> = self.per_sequence.iter().map(|(_, _, b)| *b).collect();
        super::ratio(self.mean(), mean(&b?))
    }

    /// Largest per-sequence ratio row / baseline (the "every sequence" goals).
    fn worst_ratio(&self) -> Option<f64> {
        let v: Option<Vec<f64>> = self
            .per_sequence
            .iter()
            .map(|(_, r, b)| Some(r.as_ref()? / b.as_ref()?))
            .collect();
        v?.into_iter().reduce(f64::max)
    }

    /// Mean of the per-sequence improvements over the baseline \[%\] (the paper's convention).
    fn improvement_pct(&self) -> Option<f64> {
        let v: Option<Vec<f64>> = self
            .per_sequence
            .iter()
            .map(|(_, r, b)| Some(100.0 * (b.as_ref()? - r.as_ref()?) / b.as_ref()?))
            .collect();
        mean(&v?)
    }
}

/// Network-only figures of one network for the ablation.
struct NetworkFigures {
    table1_mae_3d: f64,
    window_mae_3d: f64,
    zero_window_mae_3d: f64,
    raw: [f64; 4],
    calibrated: [f64; 4],
}

/// Each sequence's share of the pooled test windows (the windows of all test stretches
/// counted once each, as icd-train's `summary.json` and the real-IMU reports' "all test
/// windows": one definition of the test-window figures everywhere).
fn window_weights(evals: &[&NetworkEvaluation]) -> Vec<f64> {
    let total: usize = evals.iter().map(|e| e.displacement_errors.len()).sum();
    evals
        .iter()
        .map(|e| e.displacement_errors.len() as f64 / total.max(1) as f64)
        .collect()
}

/// `[±1σ x, y, z, mean d²]` over the pooled test windows.
fn coverage(evals: &[&NetworkEvaluation], scale: [f64; 3]) -> Result<[f64; 4]> {
    let mut out = [0.0; 4];
    for (e, share) in evals.iter().zip(window_weights(evals)) {
        let u = e.uncertainty_scaled(scale)?;
        for (o, w) in out.iter_mut().zip(u.within_1sigma) {
            *o += w * share;
        }
        out[3] += u.mean_mahalanobis_sq * share;
    }
    Ok(out)
}

fn network_figures(evals: &[Evaluated], weights: &Path) -> Result<NetworkFigures> {
    let ev: Vec<&NetworkEvaluation> = evals.iter().map(|(_, _, e)| e).collect();
    let n = ev.len().max(1) as f64;
    // Table I is the paper's mean over sequences; the window figures pool the windows.
    let avg = |f: &dyn Fn(&NetworkEvaluation) -> f64| ev.iter().map(|e| f(e)).sum::<f64>() / n;
    let shares = window_weights(&ev);
    let pooled = |f: &dyn Fn(&NetworkEvaluation) -> f64| {
        ev.iter().zip(&shares).map(|(e, w)| f(e) * w).sum::<f64>()
    };
    // The predictions hold what the export says to use (calibrated for `body`, raw for
    // `paper`); undo / apply the recorded scale for the other view.
    let views = crate::evaluation::network::variance_views(weights)?;
    let (to_raw, to_cal) = (views.to_raw, views.to_calibrated);
    Ok(NetworkFigures {
        table1_mae_3d: avg(&|e| e.position_errors.mae_3d),
        window_mae_3d: pooled(&|e| e.window_mae_3d()),
        zero_window_mae_3d: pooled(&|e| e.zero_window_mae_3d()),
        raw: coverage(&ev, to_raw)?,
        calibrated: coverage(&ev, to_cal)?,
    })
}

/// The ablation section: runs, table and figure.
pub fn add_ablation(report: &mut Report, inputs: &RunInputs, opts: &StudyOptions) -> Result<()> {
    let rows = ablation_rows(&inputs.weights, opts.body_weights.as_deref());
    let mut reqs = Vec::new();
    for row in &rows {
        for seq in &inputs.sequences {
            for protocol in Protocol::BOTH {
                reqs.push(blackout_request(inputs, row, seq, protocol)?);
            }
        }
    }
    if let Some(r) = ensure(inputs, &reqs)? {
        describe_runs(report, &r);
    }
    let paper_evals = predict_and_evaluate(
        inputs,
        &inputs.weights,
        &inputs.out.join("predictions"),
        "the ablation's paper-network columns",
    )?;
    let paper_fig = network_figures(&paper_evals, &inputs.weights)?;
    let body_fig = match &opts.body_weights {
        Some(b) => {
            let ev = predict_and_evaluate(
                inputs,
                b,
                &inputs.out.join("predictions").join("body"),
                "the ablation's body-network columns",
            )?;
            Some(network_figures(&ev, b)?)
        }
        None => None,
    };
    let gt = ground_truths(inputs)?;
    let figs = RowFigures {
        paper: &paper_fig,
        body: body_fig.as_ref(),
    };
    let (t, plot_rows) = ablation_table(inputs, &gt, &rows, &figs, report.is_simulated())?;
    report.add_table(&t)?;
    report.add_table(&per_sequence_table(&plot_rows, report.is_simulated())?)?;
    plot_ablation(report, &inputs.sequences, &plot_rows)
}

/// The ablation per sequence: each row's and its baseline's mean APE on every sequence,
/// without and with the blackout (the means of the ablation table hide a dominating one).
fn per_sequence_table(plot_rows: &RowMeans, simulated: bool) -> Result<Table> {
    let mut t = Table::new(
        "ablation_per_sequence",
        "Ablation per sequence — mean APE of each row and of its baseline",
        vec![
            Column::text("row", "Row"),
            Column::text("sequence", "Sequence"),
            Column::number("table2_ape_m", "Table II APE", "m", 3),
            Column::number("table2_baseline_ape_m", "… its baseline", "m", 3),
            Column::number("table2_ratio", "Table II ×", "", 2),
            Column::number("table3_ape_m", "Table III APE", "m", 3),
            Column::number("table3_baseline_ape_m", "… its baseline", "m", 3),
            Column::number("table3_ratio", "Table III ×", "", 2),
        ],
    );
    for (label, normal, black) in plot_rows {
        for ((seq, r2, b2), (_, r3, b3)) in normal.per_sequence.iter().zip(&black.per_sequence) {
            t.push_row(vec![
                label.as_str().into(),
                seq.as_str().into(),
                (*r2).into(),
                (*b2).into(),
                super::ratio(*r2, *b2).into(),
                (*r3).into(),
                (*b3).into(),
                super::ratio(*r3, *b3).into(),
            ])?;
        }
    }
    if simulated {
        t.mark_simulated();
    }
    t.note("Mean APE of each run (SE(3)-aligned); × = row / its baseline (the baseline of the row's IMU noise); — = a failed run.");
    Ok(t)
}

/// How many runs there are, ran and re-used, and which failed.
fn describe_runs(report: &mut Report, r: &[RunRecord]) {
    let ran = count_ran(r);
    report.text(&format!(
        "{} estimator runs ({ran} ran here, {} re-used), under the settings of the estimator section above.{}",
        r.len(),
        r.len() - ran,
        failed_runs_text(r)
    ));
}

/// The network-only figures of the paper network and, with body weights, the body network.
struct RowFigures<'a> {
    paper: &'a NetworkFigures,
    body: Option<&'a NetworkFigures>,
}

/// Mean APE of one row on every sequence under `protocol`.
fn ape_of(
    inputs: &RunInputs,
    gt: &HashMap<String, Vec<PoseSample>>,
    row: &StudyRow,
    protocol: Protocol,
) -> Result<Vec<Option<f64>>> {
    inputs
        .sequences
        .iter()
        .map(|seq| mean_ape(inputs, gt, &blackout_request(inputs, row, seq, protocol)?))
        .collect()
}

/// Per ablation row, `(label, Table II APE, Table III APE)` per sequence, for the figure and
/// the per-sequence table.
type RowMeans = Vec<(String, ApeColumn, ApeColumn)>;

/// The ablation table and, per row, its [`RowMeans`] entry.
fn ablation_table(
    inputs: &RunInputs,
    gt: &HashMap<String, Vec<PoseSample>>,
    rows: &[StudyRow],
    figs: &RowFigures,
    simulated: bool,
) -> Result<(Table, RowMeans)> {
    // The baselines' APE (one per IMU noise among the rows), per sequence, without and with
    // the blackout: computed once. A row is compared with the baseline of its own IMU noise.
    let mut baselines = Vec::new();
    for b in rows.iter().filter(|r| r.variant == Variant::Baseline) {
        baselines.push((
            b.overrides.imu_noise,
            [
                ape_of(inputs, gt, b, Protocol::NoBlackout)?,
                ape_of(inputs, gt, b, Protocol::Blackout)?,
            ],
        ));
    }
    let ape_col = |row: &StudyRow, protocol: Protocol| -> Result<ApeColumn> {
        let base = &baselines
            .iter()
            .find(|(n, _)| *n == row.overrides.imu_noise)
            .unwrap_or(&baselines[0])
            .1[protocol.is_blackout() as usize];
        Ok(ApeColumn {
            per_sequence: inputs
                .sequences
                .iter()
                .zip(ape_of(inputs, gt, row, protocol)?)
                .zip(base)
                .map(|((seq, r), b)| (seq.clone(), r, *b))
                .collect(),
        })
    };
    let mut t = Table::new(
        "ablation",
        "Ablation — which part fails, what each piece buys",
        vec![
            Column::text("row", "Row"),
            Column::number("table1_mae_3d_m", "Table I avg overall MAE", "m", 2),
            Column::number("window_mae_3d_m", "Test-window 3-D MAE", "m", 3),
            Column::number("zero_window_mae_3d_m", "… predicting zero", "m", 3),
            Column::number("within_1sigma_x_pct", "±1σ x", "%", 0),
            Column::number("within_1sigma_y_pct", "±1σ y", "%", 0),
            Column::number("within_1sigma_z_pct", "±1σ z", "%", 0),
            Column::number("mean_d2", "Mean d²", "", 2),
            Column::number("table2_mean_ape_m", "Table II mean APE", "m", 3),
            Column::number("table2_improvement_pct", "Table II impr.", "%", 1),
            Column::number("table2_mean_ratio", "Table II mean ×", "", 2),
            Column::number("table2_worst_ratio", "Table II worst ×", "", 2),
            Column::number("table3_mean_ape_m", "Table III mean APE", "m", 3),
            Column::number("table3_improvement_pct", "Table III impr.", "%", 1),
            Column::number("table3_mean_ratio", "Table III mean ×", "", 2),
            Column::number("table3_worst_ratio", "Table III worst ×", "", 2),
            Column::number("failures", "Estimator failures", "", 0),
            Column::text("groundtruth_at_run_time", "Ground truth at run time"),
        ],
    );
    let mut plot_rows: RowMeans = Vec::new();
    for row in rows {
        let fig = match row.network {
            RowNetwork::Paper => Some(figs.paper),
            RowNetwork::Body => figs.body,
            RowNetwork::None => None,
        };
        let sigma = fig.map(|f| {
            if row.calibrated_sigma {
                f.calibrated
            } else {
                f.raw
            }
        });
        let (normal, black) = (
            ape_col(row, Protocol::NoBlackout)?,
            ape_col(row, Protocol::Blackout)?,
        );
        let (failures, gt_used, complete) = run_facts(inputs, row)?;
        let is_baseline = row.variant == Variant::Baseline;
        t.push_row(vec![
            row.label.into(),
            fig.map(|f| f.table1_mae_3d).into(),
            fig.map(|f| f.window_mae_3d).into(),
            fig.map(|f| f.zero_window_mae_3d).into(),
            sigma.map(|s| 100.0 * s[0]).into(),
            sigma.map(|s| 100.0 * s[1]).into(),
            sigma.map(|s| 100.0 * s[2]).into(),
            sigma.map(|s| s[3]).into(),
            normal.mean().into(),
            (!is_baseline)
                .then(|| normal.improvement_pct())
                .flatten()
                .into(),
            (!is_baseline).then(|| normal.mean_ratio()).flatten().into(),
            (!is_baseline)
                .then(|| normal.worst_ratio())
                .flatten()
                .into(),
            black.mean().into(),
            (!is_baseline)
                .then(|| black.improvement_pct())
                .flatten()
                .into(),
            (!is_baseline).then(|| black.mean_ratio()).flatten().into(),
            (!is_baseline).then(|| black.worst_ratio()).flatten().into(),
            complete.then_some(failures as f64).into(),
            if gt_used.is_empty() {
                if complete { "no" } else { "—" }.to_string()
            } else {
                format!("yes: {}", gt_used.join("; "))
            }
            .as_str()
            .into(),
        ])?;
        plot_rows.push((row.label.to_string(), normal, black));
    }
    if simulated {
        t.mark_simulated();
    }
    t.note("Network-only columns (Table I, test-window MAE, ±1σ, d²) are the network's, on the test stretches; the paper network's rows share them, with the σ the row uses (raw, or × the scale fitted on the validation windows and recorded in the export). The body network there gets the ground-truth attitude as gravity input (network-only evaluation); in the estimator it gets the estimator's own.");
    t.note("Test windows (one definition everywhere: this table, icd-train's summary.json, the real-IMU reports' \"all test windows\"): the consecutive 1-s windows of every test stretch, pooled (each window counts once); Table I alone is the paper's mean over sequences. Test-window 3-D MAE = mean ‖d − d_GT‖ over them (frame-independent); predicting zero = mean ‖d_GT‖; ±1σ and d² over the same windows.");
    t.note("Table II / III: mean over the sequences of each run's mean APE (SE(3)-aligned, as Tables II/III); improvement = mean of the per-sequence (baseline − row) / baseline; mean × = the row's mean / its baseline's mean; worst × = the largest per-sequence row / baseline. Each row is compared with the baseline of its own IMU noise (the Kalibr rows with the Kalibr baseline). Table III uses the fixed blackouts of the blackout table.");
    t.note("Ground truth at run time: what the runs' summaries record (`groundtruth_at_run_time`): the paper network's world-frame output needs the Procrustes alignment to ground truth, the oracle reads the ground-truth trajectory; — = a run missing.");
    t.note(format!(
        "Oracle: icd-slam's displacement oracle (ground-truth displacement over each 1-s window, in the row's frame, Gaussian noise σ = {ORACLE_SIGMA_M} m per axis drawn independently per measurement (so no correlation inflation), seed {ORACLE_SEED}), through the displacement factor; world-frame rows align the ground-truth world by a yaw about gravity unless marked (the paper's full rotation). Gate: χ²(3) 95 % = {GATE_CHI2} on the NN innovation (icd-slam `--nn-gate-chi2`)."
    ));
    t.note(format!(
        "The body rows switch one piece of the default off at a time: the anchoring (factor over the whole second of IMU before its frame), the re-attachment of MARGIN_SECOND_NEW-dropped measurements, the simulated sensor's IMU noise model (Kalibr's instead, against the Kalibr baseline), the Huber loss (k = {:.2}), the correlation inflation (F = {} → 1), or the 10-Hz rate (1 Hz, disjoint windows, F = 1).",
        icd_slam::estimator::NN_HUBER,
        icd_slam::estimator::NN_CORRELATION_INFLATION
    ));
    Ok((t, plot_rows))
}

/// Estimator failures summed over a row's runs, the ground truth they read (first-seen
/// order), and whether every run's summary exists.
fn run_facts(inputs: &RunInputs, row: &StudyRow) -> Result<(u64, Vec<String>, bool)> {
    let dir = inputs.trajectories_dir();
    let mut failures = 0u64;
    let mut gt_used: Vec<String> = Vec::new();
    let mut complete = true;
    for seq in &inputs.sequences {
        for protocol in Protocol::BOTH {
            match summary_facts(&blackout_request(inputs, row, seq, protocol)?, &dir)? {
                Some(facts) => {
                    failures += facts.failures;
                    for g in facts.groundtruth {
                        if !gt_used.contains(&g) {
                            gt_used.push(g);
                        }
                    }
                }
                None => complete = false,
            }
        }
    }
    Ok((failures, gt_used, complete))
}

/// The ablation figure: each row's mean APE without and with the blackout, its value
/// written beside it, and the per-sequence values as hollow markers.
fn plot_ablation(report: &mut Report, sequences: &[String], plot_rows: &RowMeans) -> Result<()> {
    let names: Vec<String> = plot_rows.iter().map(|r| r.0.clone()).collect();
    let values = |col: &dyn Fn(&(String, ApeColumn, ApeColumn)) -> &ApeColumn| {
        plot_rows
            .iter()
            .map(|r| RowValues {
                mean: col(r).mean(),
                members: col(r).per_sequence.iter().map(|p| p.1).collect(),
            })
            .collect()
    };
    let series = vec![
        LogRowsSeries {
            name: "Table II (no blackout)".into(),
            values: values(&|r| &r.1),
        },
        LogRowsSeries {
            name: "Table III (camera blackout)".into(),
            values: values(&|r| &r.2),
        },
    ];
    let name = "ablation.png";
    figures::plot_log_rows(
        &report.figure_path(name),
        &LogRowsFigure {
            title: "Ablation: mean APE over the test sequences",
            subtitle: Some(
                "lower is better; filled = mean over the sequences (value beside it), hollow = one sequence",
            ),
            x_desc: "mean APE [m] (log scale)",
            rows: &names,
            member_names: sequences,
            series: &series,
            simulated: report.is_simulated(),
        },
    )?;
    report.add_figure(
        name,
        "mean APE of each ablation row without and with the camera blackout: the mean over the test sequences (filled, value written beside it) and each sequence (hollow markers, one shape per sequence)",
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn improvement_is_the_mean_of_per_sequence_improvements() {
        // Row 0.5 vs baseline 1.0 (+50 %) and row 3.0 vs baseline 2.0 (−50 %): mean 0 %,
        // although the mean APE rises from 1.5 to 1.75 m.
        let c = ApeColumn {
            per_sequence: vec![
                ("a".into(), Some(0.5), Some(1.0)),
                ("b".into(), Some(3.0), Some(2.0)),
            ],
        };
        assert_eq!(c.mean(), Some(1.75));
        assert_eq!(c.improvement_pct(), Some(0.0));
        let gap = ApeColumn {
            per_sequence: vec![("a".into(), None, Some(1.0))],
        };
        assert_eq!(gap.mean(), None);
        assert_eq!(gap.improvement_pct(), None);
    }
}
