//! Studies beyond the paper's tables (issue 15), behind `experiments all --ablation` and
//! `--blackout-sweep`:
//!
//! * **Ablation** ([`ablation_rows`]): which part of the paper's recipe fails and what each new
//!   piece buys — the paper's factor with the paper's network, the unbiased displacement
//!   factor with the same network (raw, then validation-calibrated σ), the `body` network
//!   (calibrated σ, with and without icd-slam's χ² innovation gate), and the displacement
//!   oracle at σ = [`ORACLE_SIGMA_M`] as the ceiling. Each row: network-only figures (Table I,
//!   window error against predicting zero, ±1σ coverage, mean d²), Table II / III mean APE and
//!   improvement over the baseline, estimator failures, and whether the run read ground truth
//!   (from the run summaries' `groundtruth_at_run_time`, measured, not declared).
//! * **Blackout-length sweep** ([`SWEEP_LENGTHS_S`]): camera blackouts of 0–16 s starting where
//!   Table III's start, for the baseline, the oracle, the paper and the body network: where a
//!   learned factor starts to pay.
//!
//! Runs go through [`crate::slam_runs`] (same deterministic settings and re-use rule as Tables
//! II/III); nothing here reaches upstream of the estimator.

use crate::ape::ape;
use crate::error::{ExpError, Result};
use crate::figures::{self, LogLineSeries, LogLinesFigure};
use crate::network::NetworkEvaluation;
use crate::pipeline::{self, Evaluated, RunInputs};
use crate::report::Report;
use crate::slam_runs::{self, RunRecord, RunRequest, Variant};
use crate::tables::{Cell, Column, Table};
use icd_data::PoseSample;
use icd_slam::estimator::NnFactorKind;
use icd_slam::network::NnVariance;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// σ of the displacement oracle row [m] (issue 15: "the ceiling").
pub const ORACLE_SIGMA_M: f64 = 0.3;
/// Seed of the oracle's noise.
pub const ORACLE_SEED: u64 = 0;
/// χ²(3) at 95 %: the NN innovation gate of the gated row (icd-slam `--nn-gate-chi2`).
pub const GATE_CHI2: f64 = 7.81;
/// Blackout lengths of the sweep [s]; 0 = the run without blackout.
pub const SWEEP_LENGTHS_S: [f64; 5] = [0.0, 2.0, 4.0, 8.0, 16.0];

/// Which network a row's measurements come from (and so which network-only figures it has).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RowNetwork {
    /// The paper's formulation (`--weights`).
    Paper,
    /// The body formulation (`--body-weights`).
    Body,
    /// No network (baseline, oracle).
    None,
}

/// One configuration of the ablation / sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyRow {
    /// File-name tag of its trajectories (`<seq>.<tag>[...].tum`).
    pub tag: &'static str,
    pub label: &'static str,
    pub variant: Variant,
    pub network: RowNetwork,
    /// Whether the row's network-only σ figures use the validation-fitted scale.
    pub calibrated_sigma: bool,
}

/// The ablation's rows (issue 15 item 1), baseline first. Body rows need `body_weights`.
pub fn ablation_rows(paper_weights: &Path, body_weights: Option<&Path>) -> Vec<StudyRow> {
    let net = |w: &Path, factor, variance, gate_chi2| Variant::Network {
        weights: w.to_path_buf(),
        factor,
        variance,
        gate_chi2,
    };
    let mut rows = vec![
        StudyRow {
            tag: "baseline",
            label: "baseline (no network)",
            variant: Variant::Baseline,
            network: RowNetwork::None,
            calibrated_sigma: false,
        },
        StudyRow {
            tag: "paper",
            label: "paper factor + paper network (the paper)",
            variant: net(
                paper_weights,
                NnFactorKind::PaperVelocity,
                NnVariance::Raw,
                None,
            ),
            network: RowNetwork::Paper,
            calibrated_sigma: false,
        },
        StudyRow {
            tag: "disp-paper-raw",
            label: "displacement factor + paper network, raw σ",
            variant: net(
                paper_weights,
                NnFactorKind::Displacement,
                NnVariance::Raw,
                None,
            ),
            network: RowNetwork::Paper,
            calibrated_sigma: false,
        },
        StudyRow {
            tag: "disp-paper-cal",
            label: "displacement factor + paper network, calibrated σ",
            variant: net(
                paper_weights,
                NnFactorKind::Displacement,
                NnVariance::Fitted,
                None,
            ),
            network: RowNetwork::Paper,
            calibrated_sigma: true,
        },
    ];
    if let Some(b) = body_weights {
        rows.push(StudyRow {
            tag: "body-cal",
            label: "displacement factor + body network, calibrated σ",
            variant: net(b, NnFactorKind::Displacement, NnVariance::Calibrated, None),
            network: RowNetwork::Body,
            calibrated_sigma: true,
        });
        rows.push(StudyRow {
            tag: "body-cal-gate",
            label: "same + χ² gate (7.81)",
            variant: net(
                b,
                NnFactorKind::Displacement,
                NnVariance::Calibrated,
                Some(GATE_CHI2),
            ),
            network: RowNetwork::Body,
            calibrated_sigma: true,
        });
    }
    rows.push(StudyRow {
        tag: "oracle-0.3",
        label: "displacement oracle, σ 0.3 m (ceiling)",
        variant: Variant::Oracle {
            sigma_m: ORACLE_SIGMA_M,
            seed: ORACLE_SEED,
        },
        network: RowNetwork::None,
        calibrated_sigma: false,
    });
    rows
}

/// The sweep's modes: baseline, oracle, the paper, body calibrated (when body weights exist).
pub fn sweep_rows(paper_weights: &Path, body_weights: Option<&Path>) -> Vec<StudyRow> {
    ablation_rows(paper_weights, body_weights)
        .into_iter()
        .filter(|r| matches!(r.tag, "baseline" | "oracle-0.3" | "paper" | "body-cal"))
        .collect()
}

/// A request for `row` on `seq` with a blackout of `length_s` from `start_s` (0 = none).
fn request(row: &StudyRow, seq: &str, blackout: Option<(f64, f64, &str)>) -> RunRequest {
    RunRequest {
        sequence: seq.into(),
        mode: row.tag.into(),
        variant: row.variant.clone(),
        blackout_s: blackout.map(|(a, b, _)| (a, b)),
        blackout_tag: blackout.map(|(_, _, t)| t.to_string()),
    }
}

/// The file-name tag of a sweep blackout: `bo4s`, `bo16s`.
pub fn sweep_tag(length_s: f64) -> String {
    format!("bo{length_s}s")
}

/// Runs (or re-uses) `reqs` when the estimator is enabled; records, or `None` with
/// `--no-estimator` (then only existing trajectories are read).
fn ensure(inputs: &RunInputs, reqs: &[RunRequest]) -> Result<Option<Vec<RunRecord>>> {
    match &inputs.estimator {
        Some(s) => {
            slam_runs::ensure_runs(&inputs.data, &inputs.trajectories_dir(), reqs, s).map(Some)
        }
        None => Ok(None),
    }
}

/// The ground truth of every sequence of the report, loaded once.
fn ground_truths(inputs: &RunInputs) -> Result<HashMap<String, Vec<PoseSample>>> {
    inputs
        .sequences
        .iter()
        .map(|s| Ok((s.clone(), pipeline::load_ground_truth(&inputs.data, s)?)))
        .collect()
}

/// Mean APE [m] of one request's trajectory, `None` when it does not exist (a failed run).
fn mean_ape(
    inputs: &RunInputs,
    gt: &HashMap<String, Vec<PoseSample>>,
    req: &RunRequest,
) -> Result<Option<f64>> {
    let p = req.trajectory_path(&inputs.trajectories_dir());
    if !p.is_file() {
        return Ok(None);
    }
    let est = crate::tum::read_tum(&p)?;
    let r = ape(&gt[&req.sequence], &est, &inputs.ape)
        .map_err(|e| ExpError::Ape(format!("{}: {e}", p.display())))?;
    Ok(Some(r.stats.mean))
}

/// What a run's JSON summary says: estimator failures and the ground truth it read.
fn summary_facts(req: &RunRequest, dir: &Path) -> Result<Option<(u64, Vec<String>)>> {
    let p = req.trajectory_path(dir).with_extension("json");
    if !p.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&p).map_err(|e| ExpError::io(&p, e))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| ExpError::parse(&p, e.line(), format!("not valid JSON: {e}")))?;
    let failures = v.get("failures").and_then(|x| x.as_u64()).unwrap_or(0);
    let gt = v
        .get("groundtruth_at_run_time")
        .and_then(|x| x.as_array())
        .map(|a| {
            a.iter()
                .filter_map(|s| s.as_str().map(String::from))
                .collect()
        })
        .unwrap_or_default();
    Ok(Some((failures, gt)))
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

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

    /// Mean of the per-sequence improvements over the baseline [%] (the paper's convention).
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

/// `[±1σ x, y, z, mean d²]` averaged over sequences.
fn coverage(evals: &[&NetworkEvaluation], scale: [f64; 3]) -> Result<[f64; 4]> {
    let mut out = [0.0; 4];
    for e in evals {
        let u = e.uncertainty_scaled(scale)?;
        for (o, w) in out.iter_mut().zip(u.within_1sigma) {
            *o += w / evals.len() as f64;
        }
        out[3] += u.mean_mahalanobis_sq / evals.len() as f64;
    }
    Ok(out)
}

fn network_figures(evals: &[Evaluated], weights: &Path) -> Result<NetworkFigures> {
    let ev: Vec<&NetworkEvaluation> = evals.iter().map(|(_, _, e)| e).collect();
    let n = ev.len().max(1) as f64;
    let avg = |f: &dyn Fn(&NetworkEvaluation) -> f64| ev.iter().map(|e| f(e)).sum::<f64>() / n;
    // Only the metadata is needed (the weights were loaded for the predictions).
    let meta_path = icd_model::export::resolve_export_dir(weights)
        .map_err(|e| ExpError::Input(format!("{}: {e}", weights.display())))?
        .join(icd_model::export::METADATA_FILE);
    let meta = icd_model::ExportMetadata::read(&meta_path)
        .map_err(|e| ExpError::Input(format!("{}: {e}", meta_path.display())))?;
    // The predictions hold what the export says to use (calibrated for `body`, raw for
    // `paper`); undo / apply the recorded scale for the other view.
    let (recorded, applied) = (
        meta.recorded_variance_scale(),
        meta.applied_variance_scale(),
    );
    let to_raw: [f64; 3] = std::array::from_fn(|k| 1.0 / applied[k]);
    let to_cal: [f64; 3] = std::array::from_fn(|k| recorded[k] / applied[k]);
    Ok(NetworkFigures {
        table1_mae_3d: avg(&|e| e.position_errors.mae_3d),
        window_mae_3d: avg(&|e| e.window_mae_3d()),
        zero_window_mae_3d: avg(&|e| e.zero_window_mae_3d()),
        raw: coverage(&ev, to_raw)?,
        calibrated: coverage(&ev, to_cal)?,
    })
}

/// What the ablation needs from the report: the body weights and whether to run.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StudyOptions {
    /// `--ablation`.
    pub ablation: bool,
    /// `--blackout-sweep`.
    pub blackout_sweep: bool,
    /// `--body-weights RUN_DIR`: the body network of the ablation / sweep rows.
    pub body_weights: Option<PathBuf>,
}

/// The ablation section: runs, table and figure.
pub fn add_ablation(report: &mut Report, inputs: &RunInputs, opts: &StudyOptions) -> Result<()> {
    let rows = ablation_rows(&inputs.weights, opts.body_weights.as_deref());
    let mut reqs = Vec::new();
    for row in &rows {
        for seq in &inputs.sequences {
            let (a, b) = slam_runs::blackout_of(seq, &inputs.blackouts)?;
            reqs.push(request(row, seq, None));
            reqs.push(request(row, seq, Some((a, b, "blackout"))));
        }
    }
    let records = ensure(inputs, &reqs)?;
    if let Some(r) = &records {
        let ran = r.iter().filter(|x| x.status == "ran").count();
        let failed: Vec<String> = r
            .iter()
            .filter(|x| x.error.is_some())
            .map(|x| {
                format!(
                    "{} {} ({})",
                    x.sequence,
                    x.mode,
                    x.error.as_deref().unwrap_or("")
                )
            })
            .collect();
        report.text(&format!(
            "{} estimator runs ({ran} ran here, {} re-used), under the settings of the estimator section above.{}",
            r.len(),
            r.len() - ran,
            if failed.is_empty() {
                String::new()
            } else {
                format!(" Failed (no trajectory): {}.", failed.join("; "))
            }
        ));
    }
    let paper_evals = pipeline::predict_and_evaluate(
        inputs,
        &inputs.weights,
        &inputs.out.join("predictions"),
        "the ablation's paper-network columns",
    )?;
    let paper_fig = network_figures(&paper_evals, &inputs.weights)?;
    let body_fig = match &opts.body_weights {
        Some(b) => {
            let ev = pipeline::predict_and_evaluate(
                inputs,
                b,
                &inputs.out.join("predictions").join("body"),
                "the ablation's body-network columns",
            )?;
            Some(network_figures(&ev, b)?)
        }
        None => None,
    };
    let dir = inputs.trajectories_dir();
    let gt = ground_truths(inputs)?;
    let ape_of = |row: &StudyRow, blackout: bool| -> Result<Vec<Option<f64>>> {
        inputs
            .sequences
            .iter()
            .map(|seq| {
                let bo = if blackout {
                    let (a, b) = slam_runs::blackout_of(seq, &inputs.blackouts)?;
                    Some((a, b, "blackout"))
                } else {
                    None
                };
                mean_ape(inputs, &gt, &request(row, seq, bo))
            })
            .collect()
    };
    // The baseline's APE, per sequence, without and with the blackout: computed once.
    let baseline = [ape_of(&rows[0], false)?, ape_of(&rows[0], true)?];
    let ape_col = |row: &StudyRow, blackout: bool| -> Result<ApeColumn> {
        let base = &baseline[blackout as usize];
        Ok(ApeColumn {
            per_sequence: inputs
                .sequences
                .iter()
                .zip(ape_of(row, blackout)?)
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
            Column::number("table3_mean_ape_m", "Table III mean APE", "m", 3),
            Column::number("table3_improvement_pct", "Table III impr.", "%", 1),
            Column::number("failures", "Estimator failures", "", 0),
            Column::text("groundtruth_at_run_time", "Ground truth at run time"),
        ],
    );
    let mut plot_rows: Vec<(String, Option<f64>, Option<f64>)> = Vec::new();
    for row in &rows {
        let fig = match row.network {
            RowNetwork::Paper => Some(&paper_fig),
            RowNetwork::Body => body_fig.as_ref(),
            RowNetwork::None => None,
        };
        let sigma = fig.map(|f| {
            if row.calibrated_sigma {
                f.calibrated
            } else {
                f.raw
            }
        });
        let (normal, black) = (ape_col(row, false)?, ape_col(row, true)?);
        let mut failures = 0u64;
        let mut gt_used: Vec<String> = Vec::new();
        let mut complete = true;
        for seq in &inputs.sequences {
            let (a, b) = slam_runs::blackout_of(seq, &inputs.blackouts)?;
            for bo in [None, Some((a, b, "blackout"))] {
                match summary_facts(&request(row, seq, bo), &dir)? {
                    Some((f, gt)) => {
                        failures += f;
                        for g in gt {
                            if !gt_used.contains(&g) {
                                gt_used.push(g);
                            }
                        }
                    }
                    None => complete = false,
                }
            }
        }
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
            black.mean().into(),
            (!is_baseline)
                .then(|| black.improvement_pct())
                .flatten()
                .into(),
            complete.then_some(failures as f64).into(),
            if gt_used.is_empty() {
                if complete { "no" } else { "—" }.to_string()
            } else {
                format!("yes: {}", gt_used.join("; "))
            }
            .as_str()
            .into(),
        ])?;
        plot_rows.push((row.tag.to_string(), normal.mean(), black.mean()));
    }
    if report.is_simulated() {
        t.mark_simulated();
    }
    t.note("Network-only columns (Table I, test-window MAE, ±1σ, d²) are the network's, on the test stretches; the paper network's rows share them, with the σ the row uses (raw, or × the scale fitted on the validation windows and recorded in the export). The body network there gets the ground-truth attitude as gravity input (network-only evaluation); in the estimator it gets the estimator's own.");
    t.note("Test-window 3-D MAE = mean ‖d − d_GT‖ over the 1-s test windows (frame-independent); predicting zero = mean ‖d_GT‖.");
    t.note("Table II / III: mean over the sequences of each run's mean APE (SE(3)-aligned, as Tables II/III); improvement = mean of the per-sequence (baseline − row) / baseline. Table III uses the fixed blackouts of the blackout table.");
    t.note("Ground truth at run time: what the runs' summaries record (`groundtruth_at_run_time`): the paper network's world-frame output needs the Procrustes alignment to ground truth, the oracle reads the ground-truth trajectory; — = a run missing.");
    t.note(format!(
        "Oracle: icd-slam's displacement oracle (ground-truth displacement over each 1-s window, world frame, Gaussian noise σ = {ORACLE_SIGMA_M} m per axis, seed {ORACLE_SEED}), through the displacement factor. Gate: χ²(3) 95 % = {GATE_CHI2} on the NN innovation (icd-slam `--nn-gate-chi2`)."
    ));
    report.add_table(&t)?;
    let cats: Vec<String> = plot_rows.iter().map(|r| r.0.clone()).collect();
    let series = vec![
        LogLineSeries {
            name: "Table II (no blackout)".into(),
            points: plot_rows
                .iter()
                .enumerate()
                .map(|(k, r)| (k as f64, r.1.unwrap_or(f64::NAN)))
                .collect(),
            connect: false,
            dashed: false,
        },
        LogLineSeries {
            name: "Table III (camera blackout)".into(),
            points: plot_rows
                .iter()
                .enumerate()
                .map(|(k, r)| (k as f64, r.2.unwrap_or(f64::NAN)))
                .collect(),
            connect: false,
            dashed: false,
        },
    ];
    let name = "ablation.png";
    figures::plot_log_lines(
        &report.figure_path(name),
        &LogLinesFigure {
            title: "Ablation: mean APE over the test sequences",
            subtitle: Some("lower is better; the rows of the ablation table"),
            x_desc: "estimator configuration",
            y_desc: "mean APE [m] (log scale)",
            x_categories: Some(&cats),
            series: &series,
            simulated: report.is_simulated(),
        },
    )?;
    report.add_figure(
        name,
        "mean APE (mean over the test sequences) of each ablation row, without and with the camera blackout",
    )?;
    Ok(())
}

/// The blackout-length sweep section: runs, table, figure and the issue's goals.
pub fn add_blackout_sweep(
    report: &mut Report,
    inputs: &RunInputs,
    opts: &StudyOptions,
) -> Result<()> {
    let rows = sweep_rows(&inputs.weights, opts.body_weights.as_deref());
    let bo = |seq: &str, length_s: f64| -> Result<Option<(f64, f64, String)>> {
        if length_s == 0.0 {
            return Ok(None);
        }
        let (a, _) = slam_runs::blackout_of(seq, &inputs.blackouts)?;
        Ok(Some((a, a + length_s, sweep_tag(length_s))))
    };
    let req = |row: &StudyRow, seq: &str, length_s: f64| -> Result<RunRequest> {
        let b = bo(seq, length_s)?;
        Ok(request(
            row,
            seq,
            b.as_ref().map(|(a, e, t)| (*a, *e, t.as_str())),
        ))
    };
    let mut reqs = Vec::new();
    for row in &rows {
        for seq in &inputs.sequences {
            for &l in &SWEEP_LENGTHS_S {
                reqs.push(req(row, seq, l)?);
            }
        }
    }
    let records = ensure(inputs, &reqs)?;
    if let Some(r) = &records {
        let ran = r.iter().filter(|x| x.status == "ran").count();
        report.text(&format!(
            "{} estimator runs ({ran} ran here, {} re-used). Each blackout starts where the sequence's Table III blackout starts and lasts 0 (none), {} s; a blackout may run past the network-active first two thirds of a sequence (indoor_forward_9: 19.2 s), after which no learned factor helps.",
            r.len(),
            r.len() - ran,
            SWEEP_LENGTHS_S[1..]
                .iter()
                .map(|l| l.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    let mut cols = vec![
        Column::text("mode", "Mode"),
        Column::number("blackout_s", "Blackout", "s", 0),
    ];
    for seq in &inputs.sequences {
        cols.push(Column::number(
            &format!("{seq}_mean_ape_m"),
            &format!("{seq} mean APE"),
            "m",
            3,
        ));
    }
    cols.push(Column::number("mean_ape_m", "Mean", "m", 3));
    cols.push(Column::number("ratio_to_baseline", "× baseline", "", 2));
    let mut t = Table::new(
        "blackout_sweep",
        "Blackout-length sweep — mean APE against blackout length",
        cols,
    );
    // [row][length] → per-sequence APE.
    let gt = ground_truths(inputs)?;
    let mut grid: Vec<Vec<Vec<Option<f64>>>> = Vec::new();
    for row in &rows {
        let mut per_len = Vec::new();
        for &l in &SWEEP_LENGTHS_S {
            let mut v = Vec::new();
            for seq in &inputs.sequences {
                v.push(mean_ape(inputs, &gt, &req(row, seq, l)?)?);
            }
            per_len.push(v);
        }
        grid.push(per_len);
    }
    let avg = |v: &[Option<f64>]| -> Option<f64> {
        let all: Option<Vec<f64>> = v.iter().copied().collect();
        mean(&all?)
    };
    for (r, row) in rows.iter().enumerate() {
        for (k, &l) in SWEEP_LENGTHS_S.iter().enumerate() {
            let mut cells: Vec<Cell> = vec![row.label.into(), l.into()];
            cells.extend(grid[r][k].iter().map(|v| Cell::from(*v)));
            let m = avg(&grid[r][k]);
            cells.push(m.into());
            cells.push(
                match (m, avg(&grid[0][k])) {
                    (Some(a), Some(b)) if b > 0.0 => Some(a / b),
                    _ => None,
                }
                .into(),
            );
            t.push_row(cells)?;
        }
    }
    if report.is_simulated() {
        t.mark_simulated();
    }
    t.note("Mean APE of each run (SE(3)-aligned); Mean = over the sequences; × baseline = Mean / the baseline's Mean at the same length.");
    report.add_table(&t)?;
    let series: Vec<LogLineSeries> = rows
        .iter()
        .enumerate()
        .map(|(r, row)| LogLineSeries {
            name: row.label.to_string(),
            points: SWEEP_LENGTHS_S
                .iter()
                .enumerate()
                .map(|(k, &l)| (l, avg(&grid[r][k]).unwrap_or(f64::NAN)))
                .collect(),
            connect: true,
            dashed: row.variant == Variant::Baseline,
        })
        .collect();
    let name = "blackout_sweep.png";
    figures::plot_log_lines(
        &report.figure_path(name),
        &LogLinesFigure {
            title: "Camera blackout length against mean APE",
            subtitle: Some("mean over the test sequences; blackouts start where Table III's do"),
            x_desc: "blackout length [s]",
            y_desc: "mean APE [m] (log scale)",
            x_categories: None,
            series: &series,
            simulated: report.is_simulated(),
        },
    )?;
    report.add_figure(
        name,
        "mean APE over the test sequences against the camera-blackout length, one line per mode (baseline dashed)",
    )?;
    // The issue's goals for the body network, computed, not tuned for.
    if let Some(b) = rows.iter().position(|r| r.tag == "body-cal") {
        let mut lines = Vec::new();
        let per_seq: Vec<String> = inputs
            .sequences
            .iter()
            .enumerate()
            .map(|(s, seq)| match (grid[b][0][s], grid[0][0][s]) {
                (Some(x), Some(y)) => format!(
                    "{seq} ×{:.2} ({})",
                    x / y,
                    if x <= 1.05 * y { "met" } else { "missed" }
                ),
                _ => format!("{seq} missing"),
            })
            .collect();
        lines.push(format!(
            "- Goal: body calibrated ≤ 1.05 × baseline mean APE on each sequence without blackout — {}.",
            per_seq.join(", ")
        ));
        for (k, &l) in SWEEP_LENGTHS_S
            .iter()
            .enumerate()
            .filter(|(_, l)| **l >= 4.0)
        {
            if let (Some(x), Some(y)) = (avg(&grid[b][k]), avg(&grid[0][k])) {
                lines.push(format!(
                    "- Goal: body calibrated below the baseline on average with a {l} s blackout — {x:.3} m vs {y:.3} m (×{:.2}): {}.",
                    x / y,
                    if x < y { "met" } else { "missed" }
                ));
            }
        }
        report.text(&lines.join("\n"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ablation_rows_are_the_issues_rows_and_tags_are_unique() {
        let p = Path::new("paper");
        let b = Path::new("body");
        let rows = ablation_rows(p, Some(b));
        let tags: Vec<&str> = rows.iter().map(|r| r.tag).collect();
        assert_eq!(
            tags,
            [
                "baseline",
                "paper",
                "disp-paper-raw",
                "disp-paper-cal",
                "body-cal",
                "body-cal-gate",
                "oracle-0.3"
            ]
        );
        assert_eq!(
            rows[1].variant,
            Variant::Network {
                weights: p.into(),
                factor: NnFactorKind::PaperVelocity,
                variance: NnVariance::Raw,
                gate_chi2: None
            }
        );
        assert!(matches!(
            rows[5].variant,
            Variant::Network { gate_chi2: Some(g), .. } if g == GATE_CHI2
        ));
        // Without body weights the body rows are left out, not run with the paper network.
        let rows = ablation_rows(p, None);
        assert!(rows.iter().all(|r| r.network != RowNetwork::Body));
        let sweep: Vec<&str> = sweep_rows(p, Some(b)).iter().map(|r| r.tag).collect();
        assert_eq!(sweep, ["baseline", "paper", "body-cal", "oracle-0.3"]);
        assert_eq!(sweep_tag(4.0), "bo4s");
        assert_eq!(sweep_tag(16.0), "bo16s");
    }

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
