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
//! * `--trajectories DIR` (default `OUT/trajectories`): the estimator's TUM outputs,
//!   `<sequence>.baseline.tum` and `<sequence>.icd.tum`, and for the blackout experiment
//!   `<sequence>.baseline.blackout.tum` and `<sequence>.icd.blackout.tum`, as written by
//!   `icd-slam --out`. With [`RunInputs::estimator`] set (the CLI default for `table2`,
//!   `table3`, `figures` and `all`) the missing ones, and those made with other settings, are
//!   produced by running icd-slam as a library ([`crate::slam_runs`]).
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
use crate::context;
use crate::error::{ExpError, Result};
use crate::figures::{self, NamedTrajectory, TrajectoryFigure, XyzBandsFigure};
use crate::network::{self, NetworkEvaluation};
use crate::paper;
use crate::report::{Provenance, Report};
use crate::slam_runs::{self, EstimatorSettings, RunRecord};
use crate::tables::Column;
use crate::tables::{self, ApeComparisonRow, ApeTableKind, MaxMean, Table};
use crate::tum::read_tum;
use icd_data::PoseSample;
use std::path::{Path, PathBuf};
use std::time::Instant;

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
    /// Run icd-slam (library) for trajectories that are missing or were made with other
    /// settings ([`crate::slam_runs`]); `None` = only read existing trajectories.
    pub estimator: Option<EstimatorSettings>,
    /// Reader options for the sequences (the opt-in repairs of damaged real logs; default
    /// strict).
    pub read: icd_data::dataset::ReadOptions,
    /// A hand-written markdown discussion to include in the report (`--notes FILE`).
    pub notes: Option<PathBuf>,
    /// Training done by this invocation before the report (`--train`): its wall time [s] and
    /// what was run. Reported, but not counted in the report's own runtime.
    pub training: Option<(f64, String)>,
    /// The ablation and the blackout-length sweep of `all` (off by default).
    pub studies: crate::studies::StudyOptions,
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
            estimator: None,
            read: Default::default(),
            notes: None,
            training: None,
            studies: Default::default(),
        }
    }

    /// `--trajectories DIR`, else the report's own `OUT/trajectories` (the estimator runs are
    /// part of the report; nothing is written into the dataset or run directories).
    pub fn trajectories_dir(&self) -> PathBuf {
        self.trajectories
            .clone()
            .unwrap_or_else(|| self.out.join("trajectories"))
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
fn add_ape_section(
    report: &mut Report,
    inputs: &RunInputs,
    blackout: bool,
) -> Result<Vec<ApeComparisonRow>> {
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
        // Figures count time from the first IMU sample (the origin of the blackout intervals;
        // real ground truth carries Unix stamps).
        let t0 = imu_start_s(inputs, &r.sequence)
            .or(r.ground_truth.first().map(|p| p.t_s))
            .unwrap_or(0.0);
        let shift = |mut t: NamedTrajectory| {
            t.t_s.iter_mut().for_each(|x| *x -= t0);
            t
        };
        let gt = shift(NamedTrajectory::from_poses("ground truth", &r.ground_truth));
        let mut base = shift(aligned_positions(&r.baseline.0, &r.baseline.1));
        base.name = "baseline".into();
        let mut icd = shift(aligned_positions(&r.icd.0, &r.icd.1));
        icd.name = "ICD-Net".into();
        let (blackout_s, blackout_note) = if blackout {
            match blackout_interval(inputs, &r.sequence) {
                Ok(Some((a, b))) => (Some((a - t0, b - t0)), None),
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
        let caption = match (blackout, blackout_note, blackout_s) {
            (true, Some(note), _) => {
                format!("{}: trajectories with camera blackout ({note})", r.sequence)
            }
            (true, None, Some((a, b))) => format!(
                "{}: top view and per-axis positions (time after the first IMU sample) with the camera blackout {a:.1}–{b:.1} s shaded (grey trace in the top view), estimates aligned as for APE",
                r.sequence
            ),
            _ => format!(
                "{}: top view and per-axis positions (time after the first IMU sample), estimates aligned as for APE",
                r.sequence
            ),
        };
        report.add_figure(&name, &caption)?;
    }
    Ok(rows)
}

/// The icd-slam run summary beside the ICD blackout trajectory (`<out>.json`).
fn summary_path(dir: &Path, sequence: &str) -> PathBuf {
    trajectory_path(dir, sequence, "icd", true).with_extension("json")
}

/// The `"blackout"` field (`[start, end]`, seconds after the first IMU sample) of the icd-slam
/// summary beside the ICD blackout trajectory; `None` when there is no summary or no field.
fn summary_blackout(inputs: &RunInputs, sequence: &str) -> Result<Option<(f64, f64)>> {
    let p = summary_path(&inputs.trajectories_dir(), sequence);
    if !p.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&p).map_err(|e| ExpError::io(&p, e))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| ExpError::parse(&p, e.line(), format!("not valid JSON: {e}")))?;
    match v.get("blackout").and_then(|b| b.as_array()) {
        Some(a) if a.len() == 2 => match (a[0].as_f64(), a[1].as_f64()) {
            (Some(x), Some(y)) => Ok(Some((x, y))),
            _ => Err(ExpError::File {
                path: p,
                message: "\"blackout\" must be [start, end] in seconds".into(),
            }),
        },
        _ => Ok(None),
    }
}

/// The blackout interval of a sequence on the estimator's (IMU) clock. Given as seconds after
/// the first IMU sample, like `icd-slam --blackout`: from `--blackout SEQ=START:END`, else from
/// the `"blackout"` field of the icd-slam summary; the first IMU stamp comes from
/// `DATA/SEQ/imu.txt`. `Ok(None)` when no interval is known.
pub fn blackout_interval(inputs: &RunInputs, sequence: &str) -> Result<Option<(f64, f64)>> {
    let relative = match inputs.blackouts.iter().find(|(s, _)| s == sequence) {
        Some((_, iv)) => Some(*iv),
        None => summary_blackout(inputs, sequence)?,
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

/// The first IMU stamp of a sequence (the origin of blackout intervals), if readable.
fn imu_start_s(inputs: &RunInputs, sequence: &str) -> Option<f64> {
    let p = inputs.data.join(sequence).join("imu.txt");
    icd_data::formats::uzh::read_imu(&p)
        .ok()?
        .first()
        .map(|s| s.t_s)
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
pub fn evaluate_network(inputs: &RunInputs, product: &str) -> Result<Vec<Evaluated>> {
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
    predict_and_evaluate(
        inputs,
        &inputs.weights,
        &inputs.out.join("predictions"),
        product,
    )
}

/// Runs the network of `weights` on the paper split's test stretch of every sequence (a
/// `body` network with the ground-truth attitude as its gravity input, [`network`]), saves
/// the predictions to `pred_dir/<seq>.predictions.csv` and evaluates them.
pub fn predict_and_evaluate(
    inputs: &RunInputs,
    weights: &Path,
    pred_dir: &Path,
    product: &str,
) -> Result<Vec<Evaluated>> {
    let predictor = icd_model::IcdNetPredictor::load(weights).map_err(|e| {
        missing(
            format!("ICD-Net inference: no usable trained export in {}", weights.display()),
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
            let sequence = icd_data::dataset::load_sequence_with(&dir, &inputs.read)?;
            for r in &sequence.source.repairs {
                eprintln!("repaired: {r}");
            }
            let stretch = network::paper_test_stretch(&sequence)?;
            let ev = network::predict_save_evaluate(
                &sequence,
                stretch,
                &predictor,
                &pred_dir.join(format!("{seq}.predictions.csv")),
                seq,
            )?;
            Ok((seq.clone(), sequence.groundtruth, ev))
        })
        .collect()
}

/// A sequence's network evaluation: name, ground truth, evaluation.
pub type Evaluated = (String, Vec<PoseSample>, NetworkEvaluation);

/// Table I and one Fig. 3 per sequence into `report`.
fn add_table1_section(report: &mut Report, evals: &[Evaluated]) -> Result<Table> {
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
    for (seq, gt, ev) in evals {
        let (t0, t1) = (ev.t_s[0], ev.t_s[ev.t_s.len() - 1]);
        let gt_part: Vec<&PoseSample> = gt.iter().filter(|p| p.t_s >= t0 && p.t_s <= t1).collect();
        // Time from the start of the sequence's ground truth (real ground truth carries Unix stamps).
        let origin = gt.first().map_or(0.0, |p| p.t_s);
        let gt_t: Vec<f64> = gt_part.iter().map(|p| p.t_s - origin).collect();
        let pred_t: Vec<f64> = ev.t_s.iter().map(|t| t - origin).collect();
        let gt_p: Vec<_> = gt_part.iter().map(|p| p.position_m).collect();
        let name = format!("fig3_xyz_{seq}.png");
        let title = format!("{seq} — ICD-Net positions from IMU only (1 Hz, ±1σ)");
        figures::plot_xyz_bands(
            &report.figure_path(&name),
            &XyzBandsFigure {
                title: &title,
                gt_t_s: &gt_t,
                gt: &gt_p,
                pred_t_s: &pred_t,
                pred: &ev.positions,
                pred_sigma: &ev.sigma,
                simulated: report.is_simulated(),
            },
        )?;
        report.add_figure(
            &name,
            &format!(
                "{seq}: ground truth vs network-only positions with ±1σ (accumulated variances) on the test stretch; time after the start of the sequence"
            ),
        )?;
    }
    Ok(table)
}

/// The uncertainty table and a pooled calibration plot into `report`.
fn add_uncertainty_section(report: &mut Report, evals: &[Evaluated]) -> Result<Table> {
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
    let evals = evaluate_network(inputs, "Table I (network-only position errors)")?;
    add_table1_section(&mut report, &evals)?;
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
    let evals = evaluate_network(inputs, "the uncertainty-quality table and calibration plot")?;
    add_uncertainty_section(&mut report, &evals)?;
    Ok(Outcome {
        readme: report.write()?,
        missing: Vec::new(),
    })
}

/// `table2` / `table3`: writes the report with the APE table and trajectory figures, running
/// the estimator first for missing trajectories when [`RunInputs::estimator`] is set.
pub fn ape_report(inputs: &RunInputs, blackout: bool, command: &str) -> Result<Outcome> {
    require_weights(&inputs.weights)?;
    let title = if blackout {
        "ICD-Net reproduction — Table III (camera blackout)"
    } else {
        "ICD-Net reproduction — Table II (APE)"
    };
    let mut report = report_for(inputs, title, command)?;
    let started = Instant::now();
    if let Some(records) = run_estimator(inputs, blackout, !blackout)? {
        add_estimator_runs(&mut report, inputs, &records)?;
    }
    add_ape_section(&mut report, inputs, blackout)?;
    report.heading("Runtime");
    report.text(&format!(
        "This command took {:.1} s (wall clock) on {} logical CPUs.",
        started.elapsed().as_secs_f64(),
        cpus()
    ));
    let readme = report.write()?;
    Ok(Outcome {
        readme,
        missing: Vec::new(),
    })
}

/// Runs the estimator for the requested Table II (`without_blackout`) / III (`with_blackout`)
/// runs when [`RunInputs::estimator`] is set; `None` otherwise.
pub fn run_estimator(
    inputs: &RunInputs,
    with_blackout: bool,
    without_blackout: bool,
) -> Result<Option<Vec<RunRecord>>> {
    let Some(settings) = &inputs.estimator else {
        return Ok(None);
    };
    let reqs = slam_runs::requests(
        &inputs.sequences,
        &inputs.blackouts,
        with_blackout,
        without_blackout,
        &inputs.weights,
        settings.nn_factor,
    )?;
    slam_runs::ensure_runs(&inputs.data, &inputs.trajectories_dir(), &reqs, settings).map(Some)
}

fn interval_text(iv: Option<(f64, f64)>) -> String {
    iv.map_or_else(|| "—".into(), |(a, b)| format!("{a}–{b}"))
}

/// The estimator settings and the table of runs (status, frames, timing) into `report`.
fn add_estimator_runs(
    report: &mut Report,
    inputs: &RunInputs,
    records: &[RunRecord],
) -> Result<()> {
    let Some(settings) = &inputs.estimator else {
        return Ok(());
    };
    report.text(&format!(
        "icd-slam was run as a library (`icd_slam::runner::run_sequence`) by this command. Settings of every run: \
         **initialization {}; solver time cap lifted (`deterministic`: only VINS's 8-iteration cap ends an \
         optimisation, so the numbers do not depend on machine speed or load); ICD-Net factors at 10 Hz on 1-s \
         windows over the first {:.2} % of each sequence (the paper's test chunks), baseline after it, entering as \
         **{}**; camera \
         blackouts drop every feature of the frames in `[start, end)` seconds after the first IMU sample; IMU noise \
         {}; {} runs in parallel. Trajectories and run summaries: [`{}`]({}).",
        if settings.init_from_groundtruth {
            "from ground truth** (`--init-from-groundtruth`: pose and velocity at the first frame from the ground truth, biases zero)"
        } else {
            "without ground truth** (the estimator's own visual-inertial initialization)"
        },
        100.0 * settings.nn_active_fraction,
        match settings.nn_factor {
            icd_slam::estimator::NnFactorKind::PaperVelocity =>
                "the paper's velocity and smoothness factors (`--nn-factor paper-velocity`)",
            icd_slam::estimator::NnFactorKind::Displacement =>
                "the unbiased displacement factor (`--nn-factor displacement`, icd-slam README; the paper's velocity factor is `--nn-factor paper-velocity`)",
        },
        if settings.imu_noise_scale == 1.0 {
            "the calibration's (Kalibr) densities, as VINS configs use them".to_string()
        } else {
            format!(
                "**{} × the calibration's densities** (`--imu-noise-scale {}`)",
                settings.imu_noise_scale, settings.imu_noise_scale
            )
        },
        settings.threads,
        rel_to_out(inputs, &inputs.trajectories_dir()),
        rel_to_out(inputs, &inputs.trajectories_dir()),
    ));
    let mut t = Table::new(
        "estimator_runs",
        "Estimator runs",
        vec![
            Column::text("sequence", "Sequence"),
            Column::text("mode", "Mode"),
            Column::text("blackout_s", "Blackout [s]"),
            Column::text("status", "Status"),
            Column::number("frames", "Frames", "", 0),
            Column::number("keyframes", "Keyframes", "", 0),
            Column::number("failures", "Failures", "", 0),
            Column::number("first_estimate_s", "First estimate after", "s", 2),
            Column::number("nn_measurements", "NN factors", "", 0),
            Column::number("median_step_ms", "Median step", "ms", 2),
            Column::number("wall_s", "Wall", "s", 1),
            Column::number("realtime_factor", "× real time", "", 1),
        ],
    );
    let u = |v: Option<u64>| v.map(|x| x as f64);
    for r in records {
        t.push_row(vec![
            r.sequence.as_str().into(),
            r.mode.as_str().into(),
            interval_text(r.blackout_s).as_str().into(),
            r.status.as_str().into(),
            u(r.frames).into(),
            u(r.keyframes).into(),
            u(r.failures).into(),
            r.first_estimate_after_s.into(),
            u(r.nn_measurements).into(),
            r.optimize_ms_median.into(),
            r.wall_s.into(),
            match (r.duration_s, r.wall_s) {
                (Some(d), Some(w)) if w > 0.0 => Some(d / w),
                _ => None,
            }
            .into(),
        ])?;
    }
    t.note("Status: ran = in this invocation; reused = same settings, produced by an earlier invocation (its wall time is from then); external = a file without recorded settings, used as given; failed = no trajectory (error below).");
    t.note("Wall = the estimator's own wall time for the run (network inference included, sequence loading excluded); × real time = sequence time covered / wall time, with the runs sharing the machine's cores.");
    report.add_table(&t)?;
    for r in records.iter().filter(|r| r.error.is_some()) {
        report.text(&format!(
            "**{} {} (blackout {}) failed:** {}",
            r.sequence,
            r.mode,
            interval_text(r.blackout_s),
            r.error.as_deref().unwrap_or_default()
        ));
    }
    Ok(())
}

fn rel_to_out(inputs: &RunInputs, p: &Path) -> String {
    p.strip_prefix(&inputs.out)
        .unwrap_or(p)
        .display()
        .to_string()
}

fn cpu_diff(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    Some(b? - a?)
}

fn cpus() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// CPU time (user + system, all threads) of this process so far [s], from Linux
/// `/proc/self/stat` (fields 14 and 15, in clock ticks of 1/100 s, the kernel's `USER_HZ` on
/// every mainstream architecture). On a shared machine it measures the work independently of
/// the other jobs: on an idle 2-core machine the wall time is about CPU time / 2.
pub fn process_cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name (field 2) is in parentheses and may contain spaces.
    let rest = &s[s.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let (utime, stime): (f64, f64) = (f.get(11)?.parse().ok()?, f.get(12)?.parse().ok()?);
    Some((utime + stime) / 100.0)
}

/// The 1-, 5- and 15-minute load averages (Linux `/proc/loadavg`), to judge measured times.
pub fn load_average() -> Option<String> {
    let s = std::fs::read_to_string("/proc/loadavg").ok()?;
    Some(s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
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

/// Missing-input error parts, kept to be reported in more than one place.
type MissingParts = (String, String);

fn missing_or_err<T>(r: Result<T>) -> Result<std::result::Result<T, MissingParts>> {
    match r {
        Ok(v) => Ok(Ok(v)),
        Err(ExpError::Missing { what, hint }) => Ok(Err((what, hint))),
        Err(e) => Err(e),
    }
}

/// `figures` (`tables = false`) or `all` (`tables = true`): runs the estimator where
/// trajectories are missing ([`RunInputs::estimator`]), the network on the test stretches,
/// and writes every table and figure whose inputs exist, with the report's data, weights,
/// settings, runtimes and the regeneration commands; the rest is listed in the report's
/// "Not produced" section and in the returned [`Outcome`].
pub fn full_report(inputs: &RunInputs, tables: bool, command: &str) -> Result<Outcome> {
    let started = Instant::now();
    let cpu_at_start = process_cpu_s();
    let load_at_start = load_average();
    require_weights(&inputs.weights)?;
    let title = if tables {
        "ICD-Net reproduction — tables and figures"
    } else {
        "ICD-Net reproduction — figures"
    };
    let mut report = report_for(inputs, title, command)?;
    let mut times: Vec<(String, f64, Option<f64>)> = Vec::new();
    let ds = context::dataset_info(&inputs.data, &inputs.sequences, &inputs.out)?;
    let w = context::weights_info(&inputs.weights, &inputs.out)?;
    let body_w = match &inputs.studies.body_weights {
        Some(b) => Some(context::weights_info_into(
            b,
            &inputs.out,
            "inputs/body-weights",
        )?),
        None => None,
    };
    let gt_init = inputs.estimator.as_ref().map(|e| e.init_from_groundtruth);
    report.provenance_row(
        "estimator initialization",
        match gt_init {
            Some(true) => "from ground truth (`--init-from-groundtruth`)",
            Some(false) => "without ground truth (visual-inertial initialization)",
            None => "not run by this command (`--no-estimator`): see the trajectories' JSON",
        },
    );

    report.heading("Data");
    report.text(&ds.describe(&inputs.data));
    if let Some(t) = ds.parameter_table()? {
        report.add_table(&t)?;
    }
    report.heading("Weights");
    report.text(&w.describe(&inputs.weights));
    if let Some(cfg) = &w.config_toml {
        report.text(&format!(
            "<details><summary>Training config (<code>config.toml</code> of the run)</summary>\n\n```toml\n{}\n```\n\n</details>",
            cfg.trim_end()
        ));
    }
    if let (Some(b), Some(bw)) = (&inputs.studies.body_weights, &body_w) {
        report.text(&format!(
            "Body network of the ablation / sweep rows (`--body-weights`): {}",
            bw.describe(b)
        ));
    }
    if let Some((secs, what)) = &inputs.training {
        report.text(&format!(
            "The weights were trained by this invocation (`--train`): {what}, {secs:.0} s wall clock (not counted in the runtime below)."
        ));
    }

    report.heading("Estimator runs and camera blackouts");
    let (t0, c0) = (Instant::now(), process_cpu_s());
    let records = missing_or_err(run_estimator(inputs, true, true))?;
    let estimator_s = t0.elapsed().as_secs_f64();
    let estimator_cpu_s = cpu_diff(c0, process_cpu_s());
    add_blackout_table(&mut report, inputs)?;
    match &records {
        Ok(Some(r)) => {
            times.push((
                format!(
                    "estimator: {} runs ({} ran, {} reused), {} in parallel",
                    r.len(),
                    r.iter().filter(|x| x.status == "ran").count(),
                    r.iter().filter(|x| x.status != "ran").count(),
                    inputs.estimator.as_ref().map_or(1, |e| e.threads)
                ),
                estimator_s,
                estimator_cpu_s,
            ));
            add_estimator_runs(&mut report, inputs, r)?;
        }
        Ok(None) => report.text(&format!(
            "The estimator was not run by this command (`--no-estimator`); trajectories read from `{}`.",
            inputs.trajectories_dir().display()
        )),
        Err((what, hint)) => {
            report.text(&format!("*Not produced* — missing {what}: {hint}."));
            report.add_missing("estimator runs", &format!("missing {what}: {hint}"));
        }
    }

    let (t0, c0) = (Instant::now(), process_cpu_s());
    let evals = missing_or_err(evaluate_network(
        inputs,
        "Table I, Fig. 3, the uncertainty table and the calibration plot",
    ))?;
    times.push((
        "network inference on the test stretches (Table I, uncertainty)".into(),
        t0.elapsed().as_secs_f64(),
        cpu_diff(c0, process_cpu_s()),
    ));
    let with_evals =
        |r: &mut Report, f: &dyn Fn(&mut Report, &[Evaluated]) -> Result<()>| match &evals {
            Ok(e) => f(r, e),
            Err((what, hint)) => Err(missing(what.clone(), hint.clone())),
        };
    let (t0, c0) = (Instant::now(), process_cpu_s());
    if tables {
        report.heading("Table I and Fig. 3 — network only");
        attempt(&mut report, "Table I and Fig. 3", |r| {
            with_evals(r, &|r, e| add_table1_section(r, e).map(|_| ()))
        })?;
    } else {
        report.heading("Fig. 3 — positions from the network with ±1σ");
        attempt(&mut report, "Fig. 3 (x/y/z with ±1σ bands)", |r| {
            with_evals(r, &|r, e| add_table1_section(r, e).map(|_| ()))
        })?;
    }
    let mut ape_rows: [Option<Vec<ApeComparisonRow>>; 2] = [None, None];
    for (k, blackout) in [false, true].into_iter().enumerate() {
        report.heading(if blackout {
            "Table III / Fig. 5 — camera blackout"
        } else {
            "Table II / Fig. 4 — estimator APE"
        });
        let what = match (blackout, tables) {
            (false, true) => "Table II and Fig. 4",
            (false, false) => "Fig. 4",
            (true, true) => "Table III and Fig. 5",
            (true, false) => "Fig. 5",
        };
        attempt(&mut report, what, |r| {
            ape_rows[k] = Some(add_ape_section(r, inputs, blackout)?);
            Ok(())
        })?;
    }
    report.heading("Uncertainty quality");
    attempt(&mut report, "uncertainty table and calibration plot", |r| {
        with_evals(r, &|r, e| add_uncertainty_section(r, e).map(|_| ()))
    })?;
    // The studies get rows of their own; the row below holds the rest, so the rows add up.
    let (mut studies_s, mut studies_cpu_s) = (0.0, Some(0.0));
    if tables && inputs.studies.ablation {
        report.heading("Ablation");
        let (t0, c0) = (Instant::now(), process_cpu_s());
        attempt(&mut report, "ablation table and figure", |r| {
            crate::studies::add_ablation(r, inputs, &inputs.studies)
        })?;
        let (wall, cpu) = (t0.elapsed().as_secs_f64(), cpu_diff(c0, process_cpu_s()));
        studies_s += wall;
        studies_cpu_s = studies_cpu_s.zip(cpu).map(|(a, b)| a + b);
        times.push((
            "ablation (--ablation): estimator runs, network, table, figure".into(),
            wall,
            cpu,
        ));
    }
    if tables && inputs.studies.blackout_sweep {
        report.heading("Blackout-length sweep");
        let (t0, c0) = (Instant::now(), process_cpu_s());
        attempt(&mut report, "blackout-length sweep table and figure", |r| {
            crate::studies::add_blackout_sweep(r, inputs, &inputs.studies)
        })?;
        let (wall, cpu) = (t0.elapsed().as_secs_f64(), cpu_diff(c0, process_cpu_s()));
        studies_s += wall;
        studies_cpu_s = studies_cpu_s.zip(cpu).map(|(a, b)| a + b);
        times.push((
            "blackout sweep (--blackout-sweep): estimator runs, table, figure".into(),
            wall,
            cpu,
        ));
    }
    report.heading("Training");
    attempt(&mut report, "training curves", |r| {
        add_training_curves(r, inputs)
    })?;
    times.push((
        "APE, tables and figures (Tables I–III, Figs. 3–5, uncertainty, training curves)".into(),
        t0.elapsed().as_secs_f64() - studies_s,
        cpu_diff(c0, process_cpu_s())
            .zip(studies_cpu_s)
            .map(|(all, studies)| all - studies),
    ));

    report.heading("Agreement with the paper (computed from the tables above)");
    let findings = findings(evals.as_ref().ok().map(|e| e.as_slice()), &ape_rows);
    report.text(&if findings.is_empty() {
        "Nothing to compare: the tables were not produced.".to_string()
    } else {
        findings.join("\n")
    });
    report.heading("Discussion");
    match &inputs.notes {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| ExpError::io(p, e))?;
            report.text(text.trim_end());
        }
        None => {
            report.text("*No discussion supplied* (`--notes FILE` includes a hand-written one).")
        }
    }

    let total_s = started.elapsed().as_secs_f64();
    let total_cpu_s = cpu_diff(cpu_at_start, process_cpu_s());
    report.heading("Runtimes");
    let mut rt = Table::new(
        "runtimes",
        "Runtimes of this report",
        vec![
            Column::text("step", "Step"),
            Column::number("wall_s", "Wall clock", "s", 1),
            Column::number("cpu_s", "CPU time", "s", 1),
        ],
    );
    for (step, secs, cpu) in &times {
        rt.push_row(vec![step.as_str().into(), (*secs).into(), (*cpu).into()])?;
    }
    rt.push_row(vec![
        "total (training excluded)".into(),
        total_s.into(),
        total_cpu_s.into(),
    ])?;
    if let Some((secs, _)) = &inputs.training {
        rt.push_row(vec![
            "training (--train; not in the total)".into(),
            (*secs).into(),
            None.into(),
        ])?;
    }
    rt.note("CPU time = user + system time of this process over all its threads (Linux /proc/self/stat); on an idle machine with N cores the wall time is about CPU time / N for the parallel estimator runs.");
    rt.note(format!(
        "{} logical CPUs; load average (1/5/15 min) at start {}, at end {} — a load above the CPU count means other jobs shared the machine and the wall times are longer than on an idle one.",
        cpus(),
        load_at_start.as_deref().unwrap_or("unknown"),
        load_average().as_deref().unwrap_or("unknown"),
    ));
    report.add_table(&rt)?;

    let args = command.strip_prefix("experiments ").unwrap_or(command);
    report.set_preamble(&format!(
        "Regenerate from a fresh clone (simulate the dataset, train the weights, run every experiment):\n\n{}\n\n\
         `experiments {}` took **{:.0} s** wall clock and {} CPU time here (training excluded; {} logical CPUs, load average {} at the start); \
         details under [Runtimes](#runtimes). Estimator initialization: **{}**.",
        context::regeneration_commands(
            &inputs.data,
            &std::iter::once((inputs.weights.as_path(), &w))
                .chain(
                    inputs
                        .studies
                        .body_weights
                        .as_deref()
                        .zip(body_w.as_ref()),
                )
                .collect::<Vec<_>>(),
            &ds,
            args
        ),
        if tables { "all" } else { "figures" },
        total_s,
        total_cpu_s.map_or("unknown".into(), |c| format!("{c:.0} s")),
        cpus(),
        load_at_start.as_deref().unwrap_or("unknown"),
        match gt_init {
            Some(true) => "from ground truth",
            Some(false) => "without ground truth",
            None => "not run here",
        }
    ));
    let readme = report.write()?;
    Ok(Outcome {
        readme,
        missing: report.missing().to_vec(),
    })
}

/// The blackout interval of each sequence: what the estimator ran with (or will use).
fn add_blackout_table(report: &mut Report, inputs: &RunInputs) -> Result<()> {
    let mut t = Table::new(
        "blackouts",
        "Camera blackouts (Table III)",
        vec![
            Column::text("sequence", "Sequence"),
            Column::number("start_s", "Start", "s", 1),
            Column::number("end_s", "End", "s", 1),
            Column::number("duration_s", "Duration", "s", 1),
            Column::text("origin", "Chosen by"),
        ],
    );
    for seq in &inputs.sequences {
        let given = inputs
            .blackouts
            .iter()
            .find(|(s, _)| s == seq)
            .map(|(_, iv)| *iv);
        let (iv, origin) = match (
            given,
            summary_blackout(inputs, seq)?,
            slam_runs::paper_blackout(seq),
        ) {
            (Some(iv), _, _) => (Some(iv), "--blackout option"),
            (None, Some(iv), _) => (Some(iv), "run summary"),
            (None, None, Some(iv)) => (
                Some(iv),
                "fixed (experiments::slam_runs::PAPER_BLACKOUTS_S)",
            ),
            (None, None, None) => (None, "none"),
        };
        t.push_row(vec![
            seq.as_str().into(),
            iv.map(|v| v.0).into(),
            iv.map(|v| v.1).into(),
            iv.map(|v| v.1 - v.0).into(),
            origin.into(),
        ])?;
    }
    t.note("Seconds after the first IMU sample; every feature of the frames in [start, end) is dropped (the frames still arrive, as the paper's black frames).");
    t.note("Fixed intervals: chosen once from the ground truth, not from estimator results — each starts >= 8 s in (initialization and R_W→SLAM alignment done), ends >= 6 s before the end of the network-active first two thirds, and covers > 90° of heading change; 4–7 s long as in the paper.");
    report.add_table(&t).map(|_| ())
}

/// One-line comparisons with the paper, computed from our rows.
fn findings(evals: Option<&[Evaluated]>, ape: &[Option<Vec<ApeComparisonRow>>; 2]) -> Vec<String> {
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
            "- **Uncertainty** (the paper claims calibrated σ but reports no measure): on average {:.0} % of the per-window errors lie within ±1σ (calibrated: 68 %) and the mean squared Mahalanobis distance is {d2:.2} (calibrated: 3) — the predicted σ is {}.",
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
        let better = rows.iter().filter(|r| r.icd.mean < r.baseline.mean).count();
        let paper_better = rows
            .iter()
            .filter(|r| {
                paper_rows
                    .iter()
                    .any(|p| p.sequence == r.sequence && p.icd_mean < p.baseline_mean)
            })
            .count();
        let avg = tables::ape_average(rows).ok();
        out.push(format!(
            "- **{name}**: ICD-Net lowers the mean APE on {better} of {} sequences (paper: {paper_better} of them){}.",
            rows.len(),
            avg.map(|(b, i, imp)| format!(
                "; average mean APE {:.2} m → {:.2} m, average improvement {:.1} % (max) / {:.1} % (mean) against the paper's {:.1} % / {:.1} % ({:.2} m → {:.2} m)",
                b.mean, i.mean, imp[0], imp[1], paper_avg.improvement_max_pct, paper_avg.improvement_mean_pct, paper_avg.baseline_mean, paper_avg.icd_mean
            ))
            .unwrap_or_default()
        ));
    }
    if let (Some(normal), Some(black)) = (&ape[0], &ape[1]) {
        let ratios: Vec<String> = normal
            .iter()
            .filter_map(|n| {
                let b = black.iter().find(|b| b.sequence == n.sequence)?;
                Some(format!(
                    "{} ×{:.1} baseline / ×{:.1} ICD-Net",
                    n.sequence,
                    b.baseline.mean / n.baseline.mean,
                    b.icd.mean / n.icd.mean
                ))
            })
            .collect();
        if !ratios.is_empty() {
            out.push(format!(
                "- **Blackout effect** (mean APE with blackout / without): {}. The paper's baseline grows ×1.8 (ind_frw_6) to ×61 (ind_frw_3).",
                ratios.join("; ")
            ));
        }
    }
    out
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
