//! The subcommands behind `experiments table1|table2|table3|uncertainty|figures|all`: they
//! locate the upstream artefacts (dataset, run dir, estimator trajectories), compute the
//! tables and figures with the rest of this crate and write a report.
//!
//! Inputs, by layout:
//! * `--data DIR`: UZH-FPV layout, `DIR/<sequence>/groundtruth.txt` (read with
//!   `icd_data::formats::uzh::read_groundtruth`); simulated when `DIR/sim.json` or
//!   `DIR/<sequence>/sim.json` exists (unless it says `"simulated": false`).
//! * Estimator trajectories are read with this crate's evo-rule TUM reader ([`crate::tum`]),
//!   so anything `evo_ape` accepts is accepted here too.
//! * `--weights RUN_DIR`: the training run (weights, metadata, `metrics.csv`).
//! * `--trajectories DIR` (default `RUN_DIR/trajectories`): the estimator's TUM outputs,
//!   `<sequence>.baseline.tum` and `<sequence>.icd.tum`, and for the blackout experiment
//!   `<sequence>.baseline.blackout.tum` and `<sequence>.icd.blackout.tum`, as written by
//!   `icd-slam --out`.
//!
//! * `--predictions DIR` (optional): the network's per-window predictions,
//!   `<sequence>.predictions.csv` (format: [`crate::network::read_predictions_csv`]).
//!
//! Products that need the network's predictions (Table I, uncertainty quality, Fig. 3, the
//! calibration plot) run `icd_model::IcdNetPredictor` from `--weights` on the paper split's
//! test stretch of each sequence (or read `--predictions`); Tables II/III and the trajectory
//! figures are computed as soon as the estimator's trajectories exist. Whatever is missing
//! fails with [`ExpError::Missing`] naming it.

use crate::ape::{Alignment, ApeOptions, ApeResult, ape};
use crate::error::{ExpError, Result};
use crate::figures::{self, NamedTrajectory, TrajectoryFigure, XyzBandsFigure};
use crate::network::{self, NetworkEvaluation};
use crate::paper;
use crate::report::{Provenance, Report};
use crate::tables::{self, ApeComparisonRow, ApeTableKind, MaxMean, Table};
use crate::tum::read_tum;
use icd_data::PoseSample;
use std::path::{Path, PathBuf};

/// Common inputs of the report subcommands.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInputs {
    pub data: PathBuf,
    pub weights: PathBuf,
    pub out: PathBuf,
    /// Sequences to evaluate (default: the paper's test sequences, in its order).
    pub sequences: Vec<String>,
    /// Estimator trajectories; `None` = `weights/trajectories`.
    pub trajectories: Option<PathBuf>,
    /// APE settings for Tables II/III.
    pub ape: ApeOptions,
    /// Blackout interval per sequence [s after the first IMU sample, as `icd-slam --blackout`],
    /// for shading Fig. 5; when absent, read from the icd-slam summary.
    pub blackouts: Vec<(String, (f64, f64))>,
    /// Training metrics CSV; `None` = `weights/metrics.csv`.
    pub metrics_csv: Option<PathBuf>,
    /// Directory of `<sequence>.predictions.csv` from ICD-Net inference, if available.
    pub predictions: Option<PathBuf>,
}

impl RunInputs {
    /// Defaults: the paper's sequences, SE(3)-aligned APE with evo's association settings.
    pub fn new(data: &Path, weights: &Path, out: &Path) -> Self {
        RunInputs {
            data: data.into(),
            weights: weights.into(),
            out: out.into(),
            sequences: paper::TEST_SEQUENCES
                .iter()
                .map(|(s, _)| s.to_string())
                .collect(),
            trajectories: None,
            ape: ApeOptions {
                alignment: Alignment::Se3,
                ..Default::default()
            },
            blackouts: Vec::new(),
            metrics_csv: None,
            predictions: None,
        }
    }

    pub fn trajectories_dir(&self) -> PathBuf {
        self.trajectories
            .clone()
            .unwrap_or_else(|| self.weights.join("trajectories"))
    }

    pub fn metrics_path(&self) -> PathBuf {
        self.metrics_csv
            .clone()
            .unwrap_or_else(|| self.weights.join("metrics.csv"))
    }
}

fn missing(what: impl Into<String>, hint: impl Into<String>) -> ExpError {
    ExpError::Missing {
        what: what.into(),
        hint: hint.into(),
    }
}

/// The dataset directory must exist; returns whether it is simulated: a `sim.json` at its root
/// or in a sequence directory marks it, unless its top-level `"simulated"` is `false` (the
/// data crate's rule).
pub fn dataset_is_simulated(data: &Path) -> Result<bool> {
    if !data.is_dir() {
        return Err(missing(
            format!("dataset directory {}", data.display()),
            "pass --data DIR with a UZH-FPV-layout dataset (make one with `cargo run --release -p icd-data -- synth --out DIR`)",
        ));
    }
    let mut candidates = vec![data.join("sim.json")];
    let entries = std::fs::read_dir(data).map_err(|e| ExpError::io(data, e))?;
    for e in entries {
        candidates.push(
            e.map_err(|e| ExpError::io(data, e))?
                .path()
                .join("sim.json"),
        );
    }
    for p in candidates.iter().filter(|p| p.is_file()) {
        let text = std::fs::read_to_string(p).map_err(|e| ExpError::io(p, e))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| ExpError::parse(p, e.line(), format!("not valid JSON: {e}")))?;
        match v.get("simulated") {
            None | Some(serde_json::Value::Bool(true)) => return Ok(true),
            Some(serde_json::Value::Bool(false)) => {}
            Some(other) => {
                return Err(ExpError::File {
                    path: p.clone(),
                    message: format!(
                        "top-level \"simulated\" must be true or false, found {other}"
                    ),
                });
            }
        }
    }
    Ok(false)
}

fn require_weights(weights: &Path) -> Result<()> {
    if weights.is_dir() {
        Ok(())
    } else {
        Err(missing(
            format!("training run directory {}", weights.display()),
            "pass --weights RUN_DIR as exported by `cargo run --release -p icd-train -- --out RUN_DIR`",
        ))
    }
}

/// Ground truth of one sequence, `DATA/SEQ/groundtruth.txt`, read with the data crate's
/// UZH-FPV reader (v3 and older `id` layouts, CRLF; strict: increasing stamps, unit quaternions).
pub fn load_ground_truth(data: &Path, sequence: &str) -> Result<Vec<PoseSample>> {
    let p = data.join(sequence).join("groundtruth.txt");
    if !p.is_file() {
        return Err(missing(
            format!("ground truth {}", p.display()),
            format!("the dataset has no sequence {sequence:?} with a groundtruth.txt"),
        ));
    }
    Ok(icd_data::formats::uzh::read_groundtruth(&p)?)
}

/// `DIR/<sequence>.<mode>[.blackout].tum`.
pub fn trajectory_path(dir: &Path, sequence: &str, mode: &str, blackout: bool) -> PathBuf {
    dir.join(format!(
        "{sequence}.{mode}{}.tum",
        if blackout { ".blackout" } else { "" }
    ))
}

fn load_estimate(
    inputs: &RunInputs,
    sequence: &str,
    mode: &str,
    blackout: bool,
) -> Result<Vec<PoseSample>> {
    let dir = inputs.trajectories_dir();
    let p = trajectory_path(&dir, sequence, mode, blackout);
    if !p.is_file() {
        let weights = if mode == "icd" {
            format!(" --weights {}", inputs.weights.display())
        } else {
            String::new()
        };
        let bo = if blackout {
            " --blackout START:END"
        } else {
            ""
        };
        return Err(missing(
            format!("estimator trajectory {}", p.display()),
            format!(
                "produce it with `cargo run --release -p icd-slam -- --data {} --sequence {sequence}{weights} --mode {mode}{bo} --out {}`",
                inputs.data.display(),
                p.display()
            ),
        ));
    }
    read_tum(&p)
}

/// One sequence's APE results and trajectories, for a table row and a figure.
#[derive(Debug, Clone)]
pub struct SequenceApe {
    pub sequence: String,
    pub ground_truth: Vec<PoseSample>,
    pub baseline: (Vec<PoseSample>, ApeResult),
    pub icd: (Vec<PoseSample>, ApeResult),
}

impl SequenceApe {
    pub fn row(&self) -> ApeComparisonRow {
        ApeComparisonRow {
            sequence: self.sequence.clone(),
            baseline: MaxMean::from(&self.baseline.1.stats),
            icd: MaxMean::from(&self.icd.1.stats),
        }
    }
}

/// APE of baseline and ICD trajectories of every sequence (Table II, or III with `blackout`).
pub fn evaluate_ape(inputs: &RunInputs, blackout: bool) -> Result<Vec<SequenceApe>> {
    dataset_is_simulated(&inputs.data)?;
    inputs
        .sequences
        .iter()
        .map(|seq| {
            let gt = load_ground_truth(&inputs.data, seq)?;
            let eval = |mode: &str| -> Result<(Vec<PoseSample>, ApeResult)> {
                let est = load_estimate(inputs, seq, mode, blackout)?;
                let r = ape(&gt, &est, &inputs.ape)
                    .map_err(|e| ExpError::Ape(format!("{seq} {mode}: {e}")))?;
                Ok((est, r))
            };
            let baseline = eval("baseline")?;
            let icd = eval("icd")?;
            Ok(SequenceApe {
                sequence: seq.clone(),
                ground_truth: gt,
                baseline,
                icd,
            })
        })
        .collect()
}

/// Human-readable APE settings for table notes and provenance.
pub fn describe_ape(o: &ApeOptions) -> String {
    let a = match o.alignment {
        Alignment::None => "no alignment",
        Alignment::Se3 => "SE(3) Umeyama alignment (evo -a)",
        Alignment::Sim3 => "Sim(3) Umeyama alignment (evo -as)",
        Alignment::ScaleOnly => "scale correction only (evo -s)",
    };
    format!(
        "{a}, t_max_diff {} s, t_offset {} s",
        o.max_diff_s, o.offset_s
    )
}

/// Positions of `est` after the alignment APE used (so a figure shows what the table measured).
pub fn aligned_positions(est: &[PoseSample], r: &ApeResult) -> NamedTrajectory {
    let positions = est
        .iter()
        .map(|p| match (r.options.alignment, &r.alignment) {
            (Alignment::ScaleOnly, Some(s)) => s.scale * p.position_m,
            (_, Some(s)) => s.transform_point(&p.position_m),
            (_, None) => p.position_m,
        })
        .collect();
    NamedTrajectory {
        name: String::new(),
        t_s: est.iter().map(|p| p.t_s).collect(),
        positions,
    }
}

fn report_for(inputs: &RunInputs, title: &str, command: &str) -> Result<Report> {
    let simulated = dataset_is_simulated(&inputs.data)?;
    let mut prov = Provenance::current(command);
    prov.data_dir = Some(inputs.data.clone());
    prov.data_simulated = Some(simulated);
    prov.weights_dir = Some(inputs.weights.clone());
    prov.extra
        .push(("sequences".into(), inputs.sequences.join(", ")));
    prov.extra.push(("APE".into(), describe_ape(&inputs.ape)));
    prov.extra.push((
        "trajectories".into(),
        format!("`{}`", inputs.trajectories_dir().display()),
    ));
    Ok(Report::new(&inputs.out, title, prov, simulated))
}

/// Adds Table II or III and its trajectory figures to `report`.
fn add_ape_section(report: &mut Report, inputs: &RunInputs, blackout: bool) -> Result<Table> {
    let results = evaluate_ape(inputs, blackout)?;
    let rows: Vec<ApeComparisonRow> = results.iter().map(SequenceApe::row).collect();
    let kind = if blackout {
        ApeTableKind::Blackout
    } else {
        ApeTableKind::Normal
    };
    let table = tables::ape_table(kind, &rows, &describe_ape(&inputs.ape))?;
    report.add_table(&table)?;
    for r in &results {
        let gt = NamedTrajectory::from_poses("ground truth", &r.ground_truth);
        let mut base = aligned_positions(&r.baseline.0, &r.baseline.1);
        base.name = "baseline".into();
        let mut icd = aligned_positions(&r.icd.0, &r.icd.1);
        icd.name = "ICD-Net".into();
        let (blackout_s, blackout_note) = if blackout {
            match blackout_interval(inputs, &r.sequence) {
                Ok(Some(iv)) => (Some(iv), None),
                Ok(None) => (
                    None,
                    Some(format!(
                        "interval unknown: no --blackout {}=START:END and no \"blackout\" in the icd-slam summary {}",
                        r.sequence,
                        summary_path(&inputs.trajectories_dir(), &r.sequence).display()
                    )),
                ),
                Err(e) => (None, Some(format!("interval not shaded: {e}"))),
            }
        } else {
            (None, None)
        };
        let stem = if blackout {
            "fig5_blackout"
        } else {
            "fig4_trajectory"
        };
        let name = format!("{stem}_{}.png", r.sequence);
        let title = format!(
            "{}{} — baseline vs ICD-Net (APE mean {:.2} m vs {:.2} m)",
            r.sequence,
            if blackout {
                " with camera blackout"
            } else {
                ""
            },
            r.baseline.1.stats.mean,
            r.icd.1.stats.mean
        );
        figures::plot_trajectories(
            &report.figure_path(&name),
            &TrajectoryFigure {
                title: &title,
                ground_truth: &gt,
                estimates: vec![(&base, figures::BASELINE_COLOR), (&icd, figures::ICD_COLOR)],
                blackout_s,
                simulated: report.is_simulated(),
            },
        )?;
        let caption = if let Some(note) = blackout_note {
            format!("{}: trajectories with camera blackout ({note})", r.sequence)
        } else {
            format!(
                "{}: top view and per-axis positions, estimates aligned as for APE",
                r.sequence
            )
        };
        report.add_figure(&name, &caption)?;
    }
    Ok(table)
}

/// The icd-slam run summary beside the ICD blackout trajectory (`<out>.json`).
fn summary_path(dir: &Path, sequence: &str) -> PathBuf {
    trajectory_path(dir, sequence, "icd", true).with_extension("json")
}

/// The blackout interval of a sequence on the estimator's (IMU) clock. Given as seconds after
/// the first IMU sample, like `icd-slam --blackout`: from `--blackout SEQ=START:END`, else from
/// the `"blackout"` field of the icd-slam summary; the first IMU stamp comes from
/// `DATA/SEQ/imu.txt`. `Ok(None)` when no interval is known.
pub fn blackout_interval(inputs: &RunInputs, sequence: &str) -> Result<Option<(f64, f64)>> {
    let relative = match inputs.blackouts.iter().find(|(s, _)| s == sequence) {
        Some((_, iv)) => Some(*iv),
        None => {
            let p = summary_path(&inputs.trajectories_dir(), sequence);
            if p.is_file() {
                let text = std::fs::read_to_string(&p).map_err(|e| ExpError::io(&p, e))?;
                let v: serde_json::Value = serde_json::from_str(&text)
                    .map_err(|e| ExpError::parse(&p, e.line(), format!("not valid JSON: {e}")))?;
                match v.get("blackout").and_then(|b| b.as_array()) {
                    Some(a) if a.len() == 2 => match (a[0].as_f64(), a[1].as_f64()) {
                        (Some(x), Some(y)) => Some((x, y)),
                        _ => {
                            return Err(ExpError::File {
                                path: p,
                                message: "\"blackout\" must be [start, end] in seconds".into(),
                            });
                        }
                    },
                    _ => None,
                }
            } else {
                None
            }
        }
    };
    let Some((a, b)) = relative else {
        return Ok(None);
    };
    let imu_path = inputs.data.join(sequence).join("imu.txt");
    if !imu_path.is_file() {
        return Err(missing(
            format!("IMU log {}", imu_path.display()),
            "the blackout interval counts from the first IMU sample",
        ));
    }
    let imu = icd_data::formats::uzh::read_imu(&imu_path)?;
    let t0 = imu.first().map(|s| s.t_s).ok_or_else(|| ExpError::File {
        path: imu_path.clone(),
        message: "no IMU samples".into(),
    })?;
    Ok(Some((t0 + a, t0 + b)))
}

/// What a report subcommand produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub readme: PathBuf,
    /// Pieces that could not be produced (`(what, why)`); the command fails when non-empty.
    pub missing: Vec<(String, String)>,
}

/// Network predictions of every sequence evaluated against its ground truth: read from
/// `--predictions DIR` when given, else computed by running the trained network of
/// `--weights` on the paper split's test stretch (then saved to `OUT/predictions/` for re-use).
pub fn evaluate_network(
    inputs: &RunInputs,
    product: &str,
) -> Result<Vec<(String, Vec<PoseSample>, NetworkEvaluation)>> {
    dataset_is_simulated(&inputs.data)?;
    require_weights(&inputs.weights)?;
    if let Some(dir) = &inputs.predictions {
        return inputs
            .sequences
            .iter()
            .map(|seq| {
                let p = dir.join(format!("{seq}.predictions.csv"));
                if !p.is_file() {
                    return Err(missing(
                        format!("network predictions {}", p.display()),
                        format!("{product} needs the predictions of sequence {seq}"),
                    ));
                }
                let gt = load_ground_truth(&inputs.data, seq)?;
                let ev = network::evaluate(&gt, &network::read_predictions_csv(&p)?)
                    .map_err(|e| ExpError::Input(format!("{}: {e}", p.display())))?;
                Ok((seq.clone(), gt, ev))
            })
            .collect();
    }
    let predictor = icd_model::IcdNetPredictor::load(&inputs.weights).map_err(|e| {
        missing(
            format!("ICD-Net inference: no usable trained export in {}", inputs.weights.display()),
            format!(
                "{product} runs the trained network: {e}. Train with `cargo run --release -p icd-train -- --out RUN_DIR`, \
                 or pass --predictions DIR with <sequence>.predictions.csv"
            ),
        )
    })?;
    inputs
        .sequences
        .iter()
        .map(|seq| {
            let dir = inputs.data.join(seq);
            if !dir.is_dir() {
                return Err(missing(
                    format!("sequence directory {}", dir.display()),
                    format!("{product} needs sequence {seq}"),
                ));
            }
            let sequence = icd_data::dataset::load_sequence(&dir)?;
            let stretch = network::paper_test_stretch(&sequence)?;
            let preds = network::predict_test_stretch(&sequence, stretch, &predictor)?;
            network::write_predictions_csv(
                &inputs
                    .out
                    .join("predictions")
                    .join(format!("{seq}.predictions.csv")),
                &preds,
            )?;
            let ev = network::evaluate(&sequence.groundtruth, &preds)
                .map_err(|e| ExpError::Input(format!("{seq}: {e}")))?;
            Ok((seq.clone(), sequence.groundtruth, ev))
        })
        .collect()
}

/// Table I and one Fig. 3 per sequence into `report`.
fn add_table1_section(report: &mut Report, inputs: &RunInputs) -> Result<Table> {
    let evals = evaluate_network(inputs, "Table I (network-only position errors)")?;
    let rows: Vec<tables::Table1Row> = evals
        .iter()
        .map(|(s, _, e)| tables::Table1Row {
            sequence: s.clone(),
            summary: e.position_errors,
        })
        .collect();
    let mut table = tables::table1(&rows)?;
    table.note("Ours: positions integrated from the true position at the first window's start; errors at the window ends (the start itself is not counted).");
    report.add_table(&table)?;
    for (seq, gt, ev) in &evals {
        let (t0, t1) = (ev.t_s[0], ev.t_s[ev.t_s.len() - 1]);
        let gt_part: Vec<&PoseSample> = gt.iter().filter(|p| p.t_s >= t0 && p.t_s <= t1).collect();
        let gt_t: Vec<f64> = gt_part.iter().map(|p| p.t_s).collect();
        let gt_p: Vec<_> = gt_part.iter().map(|p| p.position_m).collect();
        let name = format!("fig3_xyz_{seq}.png");
        let title = format!("{seq} — ICD-Net positions from IMU only (1 Hz, ±1σ)");
        figures::plot_xyz_bands(
            &report.figure_path(&name),
            &XyzBandsFigure {
                title: &title,
                gt_t_s: &gt_t,
                gt: &gt_p,
                pred_t_s: &ev.t_s,
                pred: &ev.positions,
                pred_sigma: &ev.sigma,
                simulated: report.is_simulated(),
            },
        )?;
        report.add_figure(
            &name,
            &format!(
                "{seq}: ground truth vs network-only positions with ±1σ (accumulated variances)"
            ),
        )?;
    }
    Ok(table)
}

/// The uncertainty table and a pooled calibration plot into `report`.
fn add_uncertainty_section(report: &mut Report, inputs: &RunInputs) -> Result<Table> {
    let evals = evaluate_network(inputs, "the uncertainty-quality table and calibration plot")?;
    let rows: Vec<(String, crate::metrics::UncertaintyQuality)> = evals
        .iter()
        .map(|(s, _, e)| (s.clone(), e.uncertainty))
        .collect();
    let table = tables::uncertainty_table(&rows)?;
    report.add_table(&table)?;
    let pooled = NetworkEvaluation {
        displacement_errors: evals
            .iter()
            .flat_map(|(_, _, e)| e.displacement_errors.iter().copied())
            .collect(),
        log_var: evals
            .iter()
            .flat_map(|(_, _, e)| e.log_var.iter().copied())
            .collect(),
        ..evals[0].2.clone()
    };
    let name = "calibration.png";
    figures::plot_calibration(
        &report.figure_path(name),
        "Calibration of the predicted σ (all test windows)",
        &network::calibration(&pooled)?,
        report.is_simulated(),
    )?;
    report.add_figure(
        name,
        "expected vs observed coverage of ±zσ intervals of the per-window displacement, per axis",
    )?;
    Ok(table)
}

/// `table1`: Table I and Fig. 3 (needs network predictions).
pub fn table1_report(inputs: &RunInputs, command: &str) -> Result<Outcome> {
    let mut report = report_for(
        inputs,
        "ICD-Net reproduction — Table I (network only)",
        command,
    )?;
    add_table1_section(&mut report, inputs)?;
    Ok(Outcome {
        readme: report.write()?,
        missing: Vec::new(),
    })
}

/// `uncertainty`: uncertainty table and calibration plot (needs network predictions).
pub fn uncertainty_report(inputs: &RunInputs, command: &str) -> Result<Outcome> {
    let mut report = report_for(
        inputs,
        "ICD-Net reproduction — uncertainty quality",
        command,
    )?;
    add_uncertainty_section(&mut report, inputs)?;
    Ok(Outcome {
        readme: report.write()?,
        missing: Vec::new(),
    })
}

/// `table2` / `table3`: writes the report with the APE table and trajectory figures.
pub fn ape_report(inputs: &RunInputs, blackout: bool, command: &str) -> Result<Outcome> {
    require_weights(&inputs.weights)?;
    let title = if blackout {
        "ICD-Net reproduction — Table III (camera blackout)"
    } else {
        "ICD-Net reproduction — Table II (APE)"
    };
    let mut report = report_for(inputs, title, command)?;
    add_ape_section(&mut report, inputs, blackout)?;
    let readme = report.write()?;
    Ok(Outcome {
        readme,
        missing: Vec::new(),
    })
}

/// Training curves from the run's metrics CSV into `report`.
fn add_training_curves(report: &mut Report, inputs: &RunInputs) -> Result<()> {
    let p = inputs.metrics_path();
    if !p.is_file() {
        return Err(missing(
            format!("training metrics {}", p.display()),
            "written by icd-train into the run directory (or pass --metrics FILE)",
        ));
    }
    let m = figures::TrainingMetrics::read_csv(&p)?;
    let name = "training_curves.png";
    let opts = figures::TrainingCurvesOptions {
        extra_phase_boundaries: Vec::new(),
        simulated: report.is_simulated(),
    };
    figures::plot_training_curves(
        &report.figure_path(name),
        "ICD-Net training: loss terms and learning rate",
        &m,
        &opts,
    )?;
    report.add_figure(name, &format!("training curves from {}", p.display()))?;
    if !m.skipped_columns.is_empty() {
        report.text(&format!(
            "Columns of the metrics file not plotted as losses: {}.",
            m.skipped_columns.join(", ")
        ));
    }
    Ok(())
}

/// Runs `f`; an [`ExpError::Missing`] is recorded in the report instead of aborting.
fn attempt(
    report: &mut Report,
    what: &str,
    f: impl FnOnce(&mut Report) -> Result<()>,
) -> Result<()> {
    match f(report) {
        Ok(()) => Ok(()),
        Err(ExpError::Missing { what: w, hint }) => {
            // Said where the piece would have been, and again in the "Not produced" list.
            report.text(&format!("*Not produced* — missing {w}: {hint}."));
            report.add_missing(what, &format!("missing {w}: {hint}"));
            Ok(())
        }
        Err(e) => Err(e),
    }
}

/// `figures` (`tables = false`) or `all` (`tables = true`): everything whose inputs exist; the
/// rest is listed in the report's "Not produced" section and in the returned [`Outcome`].
pub fn full_report(inputs: &RunInputs, tables: bool, command: &str) -> Result<Outcome> {
    require_weights(&inputs.weights)?;
    let title = if tables {
        "ICD-Net reproduction — tables and figures"
    } else {
        "ICD-Net reproduction — figures"
    };
    let mut report = report_for(inputs, title, command)?;
    if tables {
        report.heading("Table I and Fig. 3 — network only");
        attempt(&mut report, "Table I and Fig. 3", |r| {
            add_table1_section(r, inputs).map(|_| ())
        })?;
    } else {
        report.heading("Fig. 3 — positions from the network with ±1σ");
        attempt(&mut report, "Fig. 3 (x/y/z with ±1σ bands)", |r| {
            add_table1_section(r, inputs).map(|_| ())
        })?;
    }
    report.heading("Table II / Fig. 4 — estimator APE");
    attempt(
        &mut report,
        if tables {
            "Table II and Fig. 4"
        } else {
            "Fig. 4"
        },
        |r| add_ape_section(r, inputs, false).map(|_| ()),
    )?;
    report.heading("Table III / Fig. 5 — camera blackout");
    attempt(
        &mut report,
        if tables {
            "Table III and Fig. 5"
        } else {
            "Fig. 5"
        },
        |r| add_ape_section(r, inputs, true).map(|_| ()),
    )?;
    report.heading("Uncertainty quality");
    attempt(&mut report, "uncertainty table and calibration plot", |r| {
        add_uncertainty_section(r, inputs).map(|_| ())
    })?;
    report.heading("Training");
    attempt(&mut report, "training curves", |r| {
        add_training_curves(r, inputs)
    })?;
    let readme = report.write()?;
    Ok(Outcome {
        readme,
        missing: report.missing().to_vec(),
    })
}

/// Parses `SEQ=START:END` (seconds).
pub fn parse_blackout(s: &str) -> Result<(String, (f64, f64))> {
    let err = || {
        ExpError::Input(format!(
            "--blackout {s:?}: expected SEQUENCE=START:END in seconds, e.g. indoor_forward_3=20.5:26.5"
        ))
    };
    let (seq, iv) = s.split_once('=').ok_or_else(err)?;
    let (a, b) = iv.split_once(':').ok_or_else(err)?;
    let (a, b): (f64, f64) = (
        a.trim().parse().map_err(|_| err())?,
        b.trim().parse().map_err(|_| err())?,
    );
    if seq.is_empty() || !(a.is_finite() && b.is_finite() && a < b) {
        return Err(err());
    }
    Ok((seq.to_string(), (a, b)))
}
