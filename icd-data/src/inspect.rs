//! `icd-data inspect`: load a dataset, validate it, report sequences, rates, gaps, problems and,
//! where one applies, the split.
//!
//! Read-only: it writes nothing. Sequences, rates, gaps and problems (including every repair
//! the opt-in reader options made, with file and line) come first. The split section follows
//! only where a split applies: the one given by `--test-sequences` or `--split FILE.toml`, else
//! the paper's when the dataset holds its three test sequences; any other dataset is reported
//! without a split, with a note saying why. A directory of ground-truth files without IMU
//! (`../shared/data/uzh-fpv-gt`) is reported as trajectories (a `synth --trajectories` source).
//! `--json` prints one JSON object ([`InspectReport`]); without it, a text summary. Window
//! counts are those of `WindowConfig::default()` (what `icd-train` uses by default). Camera
//! image streams (count, rate, resolution, lens model) are listed under the sequence table.

use crate::dataset::{
    DatasetContent, DatasetReport, ImageStreamReport, ReadArgs, ReadOptions, SequenceLayout,
    TrajectoryReport, dataset_content, load_dataset_report, load_trajectories_report,
};
use crate::error::{DataError, Result};
use crate::formats::{Problem, ProblemKind};
use crate::split::{SequenceSplit, SplitDurations, SplitSpec};
use crate::windows::{WindowConfig, build_windows, effective_durations};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::PathBuf;

/// What can go wrong in `icd-data inspect`.
#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    /// Loading, validating or splitting the dataset failed (the error names file and line).
    #[error(transparent)]
    Data(#[from] DataError),
    /// The report could not be written as JSON.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

/// Arguments of `icd-data inspect`.
#[derive(Debug, Clone, clap::Args)]
pub struct InspectArgs {
    /// Dataset directory (a sequence directory, or a directory of sequence directories).
    #[arg(long)]
    pub data: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Test sequences (comma-separated): chunks 1–2 of each are test, everything else train.
    #[arg(long, value_delimiter = ',', conflicts_with = "split")]
    pub test_sequences: Vec<String>,
    /// TOML split file (schema: `icd_data::split` documentation).
    #[arg(long)]
    pub split: Option<PathBuf>,
    #[command(flatten)]
    pub read: ReadArgs,
}

/// One sequence in the report.
#[derive(Debug, Clone, Serialize)]
pub struct SequenceSummary {
    pub name: String,
    pub dir: PathBuf,
    /// `None` for a ground-truth-only trajectory.
    pub layout: Option<SequenceLayout>,
    pub simulated: bool,
    /// Length of the span covered by both IMU and ground truth \[s\] (what the split cuts).
    pub duration_s: f64,
    pub imu_duration_s: f64,
    pub groundtruth_duration_s: f64,
    pub imu_rate_hz: f64,
    pub gt_rate_hz: f64,
    pub imu_samples: usize,
    pub groundtruth_samples: usize,
    pub imu_gaps: usize,
    pub groundtruth_gaps: usize,
    /// Camera frames, when `images.txt` + `features.txt` were loaded.
    pub frames: Option<usize>,
    pub camera_rate_hz: Option<f64>,
    pub feature_observations: usize,
    /// Camera image streams (cam0, cam1), when the sequence has images and no features.
    pub image_streams: Vec<ImageStreamReport>,
}

/// The split part of the report.
#[derive(Debug, Clone, Serialize)]
pub struct SplitSummary {
    /// How the split was chosen: `paper`, `test-sequences: …` or `file: …`.
    pub rule: String,
    pub durations: SplitDurations,
    /// Per sequence: the span that was cut and its role ranges (absolute times \[s\]).
    pub sequences: Vec<SequenceSplit>,
}

/// Everything `inspect --json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct InspectReport {
    pub root: PathBuf,
    pub content: DatasetContent,
    /// True when any sequence is simulated.
    pub simulated: bool,
    /// The reader options used (all `false`: strict).
    pub read_options: ReadOptions,
    pub sequences: Vec<SequenceSummary>,
    /// Every problem found, repairs included.
    pub problems: Vec<Problem>,
    /// The repairs among them (dropped samples, skipped lines, repaired timestamps).
    pub repairs: usize,
    /// `None` when no split applies (`split_note` says why).
    pub split: Option<SplitSummary>,
    pub split_note: Option<String>,
    /// Window counts under `WindowConfig::default()`; `None` without a split or when windows
    /// cannot be cut (the reason is in `problems`).
    pub windows: Option<WindowSummary>,
}

/// How many windows the split gives with the default window settings.
#[derive(Debug, Clone, Serialize)]
pub struct WindowSummary {
    pub window_s: f64,
    pub stride_s: f64,
    pub test_stride_s: f64,
    /// Fraction of each training range held out at its end for validation windows (0 when the
    /// split has explicit validation ranges, which are used instead).
    pub validation_holdout_fraction: f64,
    /// Durations after the hold-out (what the windows use): `split.durations` with
    /// `validation_holdout_fraction` of the training time moved to validation.
    pub durations: SplitDurations,
    /// `T`, samples per window.
    pub samples: usize,
    pub train: usize,
    pub validation: usize,
    pub test: usize,
}

/// Loads and validates the dataset and splits it where a split applies, returning the report
/// `inspect` prints.
pub fn inspect(args: &InspectArgs) -> Result<InspectReport> {
    let opts = args.read.options();
    let explicit_split = args.split.is_some() || !args.test_sequences.is_empty();
    if dataset_content(&args.data)? == DatasetContent::GroundTruthOnly {
        let trajectories = load_trajectories_report(&args.data, &opts)?;
        if explicit_split {
            return Err(DataError::Layout {
                path: args.data.clone(),
                message: "holds ground truth only (no IMU file): there is nothing to split into IMU windows".into(),
            });
        }
        return Ok(trajectory_report(&args.data, opts, &trajectories));
    }
    let (dataset, report) = load_dataset_report(&args.data, &opts)?;
    let resolved = if explicit_split {
        Some(SplitSpec::resolve(
            args.split.as_deref(),
            &args.test_sequences,
            &dataset.names(),
        )?)
    } else {
        // The paper split where its sequences are present; otherwise no split, and why.
        SplitSpec::resolve(None, &[], &dataset.names()).ok()
    };
    let mut r = build_report(&report, opts);
    let Some((spec, rule)) = resolved else {
        r.split_note = Some(format!(
            "no split applies: the paper split needs {}; give --test-sequences a,b or --split FILE.toml to see one",
            crate::split::PAPER_TEST_SEQUENCES.join(", ")
        ));
        return Ok(r);
    };
    let split = spec.apply(&dataset)?;
    let cfg = WindowConfig::default();
    let windows = build_windows(&dataset, &split, &cfg);
    let split_has_validation = split.has_validation();
    let durations = effective_durations(&split, &cfg);
    r.split = Some(SplitSummary {
        rule,
        durations: split.durations(),
        sequences: split.sequences,
    });
    match windows {
        Ok(w) => {
            r.windows = Some(WindowSummary {
                window_s: cfg.window_s,
                stride_s: cfg.stride_s,
                test_stride_s: cfg.test_stride_s,
                validation_holdout_fraction: if split_has_validation {
                    0.0
                } else {
                    cfg.validation_fraction
                },
                durations,
                samples: w.samples,
                train: w.train.len(),
                validation: w.validation.len(),
                test: w.test.len(),
            })
        }
        Err(e) => r.problems.push(Problem {
            file: args.data.clone(),
            line: None,
            kind: ProblemKind::Note,
            message: format!("no training windows can be cut: {e}"),
        }),
    }
    Ok(r)
}

fn build_report(report: &DatasetReport, read_options: ReadOptions) -> InspectReport {
    let sequences = report
        .sequences
        .iter()
        .map(|s| SequenceSummary {
            name: s.name.clone(),
            dir: s.dir.clone(),
            layout: Some(s.layout),
            simulated: s.simulated,
            duration_s: s.overlap_s.map_or(0.0, |(a, b)| b - a),
            imu_duration_s: s.imu.duration_s,
            groundtruth_duration_s: s.groundtruth.duration_s,
            imu_rate_hz: s.imu.rate_hz,
            gt_rate_hz: s.groundtruth.rate_hz,
            imu_samples: s.imu.samples,
            groundtruth_samples: s.groundtruth.samples,
            imu_gaps: s.imu.gaps,
            groundtruth_gaps: s.groundtruth.gaps,
            frames: s.frames.map(|f| f.samples),
            camera_rate_hz: s.frames.map(|f| f.rate_hz),
            feature_observations: s.feature_observations,
            image_streams: s.camera_images.clone(),
        })
        .collect::<Vec<_>>();
    let problems: Vec<Problem> = report.problems().cloned().collect();
    InspectReport {
        root: report.root.clone(),
        content: DatasetContent::ImuAndGroundTruth,
        simulated: sequences.iter().any(|s| s.simulated),
        read_options,
        sequences,
        repairs: problems.iter().filter(|p| p.kind.is_repair()).count(),
        problems,
        split: None,
        split_note: None,
        windows: None,
    }
}

fn trajectory_report(
    root: &std::path::Path,
    read_options: ReadOptions,
    trajectories: &[TrajectoryReport],
) -> InspectReport {
    let sequences = trajectories
        .iter()
        .map(|t| SequenceSummary {
            name: t.name.clone(),
            dir: t.dir.clone(),
            layout: None,
            simulated: false,
            duration_s: t.groundtruth.duration_s,
            imu_duration_s: 0.0,
            groundtruth_duration_s: t.groundtruth.duration_s,
            imu_rate_hz: 0.0,
            gt_rate_hz: t.groundtruth.rate_hz,
            imu_samples: 0,
            groundtruth_samples: t.groundtruth.samples,
            imu_gaps: 0,
            groundtruth_gaps: t.groundtruth.gaps,
            frames: None,
            camera_rate_hz: None,
            feature_observations: 0,
            image_streams: Vec::new(),
        })
        .collect();
    let problems: Vec<Problem> = trajectories
        .iter()
        .flat_map(|t| t.problems.iter().cloned())
        .collect();
    InspectReport {
        root: root.to_path_buf(),
        content: DatasetContent::GroundTruthOnly,
        simulated: false,
        read_options,
        sequences,
        repairs: problems.iter().filter(|p| p.kind.is_repair()).count(),
        problems,
        split: None,
        split_note: Some(
            "ground truth only (no IMU files): a trajectory source for `icd-data synth --trajectories`, no IMU windows or split".into(),
        ),
        windows: None,
    }
}

/// The text form of the report: sequences, rates, gaps, problems, then the split where one
/// applies.
pub fn render_text(r: &InspectReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "dataset {}{}{}",
        r.root.display(),
        if r.simulated { "  [SIMULATED]" } else { "" },
        match r.content {
            DatasetContent::ImuAndGroundTruth => "",
            DatasetContent::GroundTruthOnly => "  [ground truth only]",
        }
    );
    let o = &r.read_options;
    if !o.is_strict() {
        let mut on = Vec::new();
        if o.clean_spreadsheet_damage {
            on.push("--clean-spreadsheet-damage");
        }
        if o.drop_nonincreasing_samples {
            on.push("--drop-nonincreasing-samples");
        }
        let _ = writeln!(s, "read with repairs: {}", on.join(" "));
    }
    let _ = writeln!(
        s,
        "{:<22} {:>9} {:>10} {:>9} {:>9} {:>9} {:>9} {:>8} {:>5}",
        "sequence", "span [s]", "IMU [Hz]", "GT [Hz]", "IMU n", "GT n", "gaps I/G", "frames", "sim"
    );
    for q in &r.sequences {
        let imu_rate = if q.imu_samples > 0 {
            format!("{:.2}", q.imu_rate_hz)
        } else {
            "-".to_string()
        };
        let _ = writeln!(
            s,
            "{:<22} {:>9.3} {:>10} {:>9.2} {:>9} {:>9} {:>9} {:>8} {:>5}",
            q.name,
            q.duration_s,
            imu_rate,
            q.gt_rate_hz,
            q.imu_samples,
            q.groundtruth_samples,
            format!("{}/{}", q.imu_gaps, q.groundtruth_gaps),
            q.frames.map_or("-".to_string(), |f| f.to_string()),
            if q.simulated { "yes" } else { "no" }
        );
    }
    for q in &r.sequences {
        for c in &q.image_streams {
            let _ = writeln!(
                s,
                "  {} {}: {} images over {:.3} s, {:.2} Hz, {}x{}, pinhole {}, from {} (calibration {})",
                q.name,
                c.camera,
                c.frames.samples,
                c.frames.duration_s,
                c.rate_hz,
                c.width_px,
                c.height_px,
                match c.distortion_model {
                    crate::types::DistortionModel::Equidistant => "equidistant",
                    crate::types::DistortionModel::Radtan => "radtan",
                    crate::types::DistortionModel::None => "undistorted",
                },
                c.list_file.display(),
                c.calibration_file.display()
            );
        }
    }
    if r.problems.is_empty() {
        let _ = writeln!(s, "problems found: none");
    } else {
        let _ = writeln!(
            s,
            "problems found: {} ({} repair{})",
            r.problems.len(),
            r.repairs,
            if r.repairs == 1 { "" } else { "s" }
        );
        for p in &r.problems {
            let _ = writeln!(s, "  {p}");
        }
    }
    if let Some(note) = &r.split_note {
        let _ = writeln!(s, "split: {note}");
    }
    if let Some(split) = &r.split {
        let d = &split.durations;
        let _ = writeln!(
            s,
            "split ({}): total {:.2} s, train {:.2} s, validation {:.2} s, test {:.2} s, excluded {:.2} s",
            split.rule, d.total_s, d.train_s, d.validation_s, d.test_s, d.excluded_s
        );
        for q in &split.sequences {
            let ranges: Vec<String> = q
                .ranges
                .iter()
                .map(|x| {
                    format!(
                        "{:?} {:.3}–{:.3}",
                        x.role,
                        x.start_s - q.span_s.0,
                        x.end_s - q.span_s.0
                    )
                    .to_lowercase()
                })
                .collect();
            let _ = writeln!(s, "  {:<20} {}", q.name, ranges.join(", "));
        }
    }
    if let Some(w) = &r.windows {
        let validation = if w.validation_holdout_fraction > 0.0 {
            format!(
                "last {:.0} % of each train range",
                100.0 * w.validation_holdout_fraction
            )
        } else {
            "the split's validation ranges".to_string()
        };
        let e = &w.durations;
        let _ = writeln!(
            s,
            "after the validation hold-out: train {:.2} s, validation {:.2} s, test {:.2} s",
            e.train_s, e.validation_s, e.test_s
        );
        let _ = writeln!(
            s,
            "windows ({} s, T = {}, stride {} s, test stride {} s, validation = {validation}): train {}, validation {}, test {}",
            w.window_s, w.samples, w.stride_s, w.test_stride_s, w.train, w.validation, w.test
        );
    }
    s
}

/// Runs `icd-data inspect`.
pub fn run(args: InspectArgs) -> Result<(), InspectError> {
    let report = inspect(&args)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", render_text(&report));
    }
    Ok(())
}
