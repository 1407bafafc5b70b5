//! `experiments` command line: evo-compatible APE and the paper's tables, figures and reports.
//! Thin: parsing and printing only; the work is in the library (`experiments::pipeline`,
//! `experiments::commands`).

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use experiments::ape::{Alignment, ApeOptions, DEFAULT_MAX_DIFF_S, ape};
use experiments::pipeline::{self, FullReport, Protocol, RunInputs};
use experiments::slam_runs::EstimatorSettings;
use experiments::tum::read_tum;
use icd_slam::estimator::NnFactorKind;
use icd_slam::runner::ImuNoiseChoice;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "experiments",
    version,
    about = "ICD-Net paper tables, figures and evo-compatible APE"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// APE (translation part) exactly as `evo_ape tum REF EST [-a] [-s]`.
    Ape(ApeArgs),
    /// Table I and Fig. 3: network-only position errors (runs the network of --weights, or reads --predictions).
    Table1(RunArgs),
    /// Table II: estimator APE, baseline vs ICD-Net, with trajectory figures.
    Table2(RunArgs),
    /// Table III: estimator APE with a camera blackout, with trajectory figures.
    Table3(RunArgs),
    /// Uncertainty quality and calibration plot (runs the network of --weights, or reads --predictions).
    Uncertainty(RunArgs),
    /// Every figure whose inputs exist; lists the rest and fails if any is missing.
    Figures(RunArgs),
    /// Network only, on the test flights of a split (real recordings too): Table I, window
    /// errors against zero, uncertainty raw and calibrated, calibration plots, x/y/z ±1σ per flight.
    Network(NetworkArgs),
    /// Network only, on its validation windows every --stride-s: autocorrelation of the
    /// normalised errors between overlapping windows and the variance inflation of treating
    /// them as independent (OUT/nn_correlation.{md,csv,json}).
    NnCorrelation(NnCorrelationArgs),
    /// One camera frame with the front-end's tracks (points coloured by track length, lines
    /// from their previous positions), over its image: what the tracker does.
    Tracks(TracksArgs),
    /// Everything: runs the estimator for missing trajectories and the network, writes every table and figure; lists what could not be made and fails if anything is missing.
    All(RunArgs),
    /// The test sequences rendered with motion blur at several exposures, tracked from their images: track statistics, the blur sweep (baseline / body network / oracle), frames with tracks, and Tables II/III on the images (OUT/tables-ii-iii)
    Rendered(RenderedArgs),
    /// Sensor faults (a gyro bit flip, a gyro burst, a 5-s IMU gap, 2 s of frames dropped, a 50-ms camera clock jump, a saturated accelerometer) injected into copies of the test sequences: what a strict load refuses, and the estimator's APE, failures and recovery (baseline / body network)
    Faults(FaultsArgs),
}

#[derive(Args)]
struct ApeArgs {
    /// Reference trajectory (TUM).
    reference: PathBuf,
    /// Estimated trajectory (TUM).
    estimate: PathBuf,
    /// Umeyama SE(3) alignment (evo -a).
    #[arg(short = 'a', long)]
    align: bool,
    /// Scale correction (evo -s; with --align: Sim(3)).
    #[arg(short = 's', long, alias = "correct_scale")]
    scale: bool,
    /// Max. time difference for associating poses \[s\] (evo --t_max_diff).
    #[arg(long, alias = "t_max_diff", default_value_t = DEFAULT_MAX_DIFF_S)]
    t_max_diff: f64,
    /// Time offset added to the estimate's stamps \[s\] (evo --t_offset).
    #[arg(
        long,
        alias = "t_offset",
        default_value_t = 0.0,
        allow_hyphen_values = true
    )]
    t_offset: f64,
    /// Align using only the first N associated poses (evo --n_to_align).
    #[arg(long, alias = "n_to_align")]
    n_to_align: Option<usize>,
    /// Print machine-readable JSON (full precision) instead of evo's text.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct NetworkArgs {
    /// Dataset directory (UZH-FPV or EuRoC layout).
    #[arg(long)]
    data: PathBuf,
    /// Split file whose test ranges are evaluated (the one the networks were trained with); default: the paper split.
    #[arg(long)]
    split: Option<PathBuf>,
    /// A network to evaluate, LABEL=RUN_DIR (repeatable; e.g. paper=runs/ansfl-paper).
    #[arg(long = "weights", value_name = "LABEL=RUN_DIR", required = true)]
    weights: Vec<String>,
    /// Report directory.
    #[arg(long)]
    out: PathBuf,
    /// Hand-written markdown placed at the top of the report (data sources, licences).
    #[arg(long)]
    notes: Option<PathBuf>,
    #[command(flatten)]
    read: icd_data::dataset::ReadArgs,
}

#[derive(Args)]
struct NnCorrelationArgs {
    /// Dataset directory (UZH-FPV or EuRoC layout) the run was trained on.
    #[arg(long)]
    data: PathBuf,
    /// Training run directory (export, config.toml, data_source.json).
    #[arg(long)]
    weights: PathBuf,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Split file whose validation ranges are used; default: the split the run records (data_source.json).
    #[arg(long)]
    split: Option<PathBuf>,
    /// Step between window ends \[s\] (the estimator's 10 Hz).
    #[arg(long, default_value_t = experiments::commands::correlation::DEFAULT_STRIDE_S)]
    stride_s: f64,
    /// Largest lag \[s\].
    #[arg(long, default_value_t = experiments::commands::correlation::DEFAULT_MAX_LAG_S)]
    max_lag_s: f64,
    #[command(flatten)]
    read: icd_data::dataset::ReadArgs,
}

#[derive(Args)]
struct RenderedArgs {
    #[command(flatten)]
    run: RunArgs,
    /// Where the rendered datasets go (one directory per exposure).
    #[arg(long, default_value = "runs/rendered")]
    work: PathBuf,
    /// Exposure times of the blur sweep \[ms\].
    #[arg(long, value_delimiter = ',', default_values_t = experiments::commands::rendered::DEFAULT_EXPOSURES_MS)]
    exposures_ms: Vec<f64>,
    /// Rendering threads (default: available cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Render again even when the render settings are unchanged.
    #[arg(long)]
    rerender: bool,
}

#[derive(Args)]
struct FaultsArgs {
    #[command(flatten)]
    run: RunArgs,
    /// Where the faulted copies of the test sequences go (one directory per fault).
    #[arg(long, default_value = "runs/faults")]
    work: PathBuf,
}

#[derive(Args)]
struct TracksArgs {
    /// Dataset directory (one sub-directory per sequence).
    #[arg(long)]
    data: PathBuf,
    /// Sequence name (sub-directory of --data).
    #[arg(long)]
    sequence: String,
    /// Frame index to draw (default: the last frame).
    #[arg(long)]
    frame: Option<usize>,
    /// Camera observations, as icd-slam --frontend.
    #[arg(long, value_enum, default_value = "auto")]
    frontend: icd_slam::frontend::FrontendChoice,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    read: icd_data::dataset::ReadArgs,
}

impl NetworkArgs {
    fn inputs(&self) -> Result<experiments::network_report::NetworkReportInputs> {
        let mut networks = Vec::new();
        for w in &self.weights {
            let (label, dir) = w
                .split_once('=')
                .with_context(|| format!("--weights {w}: expected LABEL=RUN_DIR"))?;
            if label.is_empty()
                || !label
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
            {
                bail!(
                    "--weights {w}: the label must be letters, digits, '-' or '_' (it names files)"
                );
            }
            networks.push((label.to_string(), PathBuf::from(dir)));
        }
        if let Some(n) = &self.notes
            && !n.is_file()
        {
            bail!("--notes {}: no such file", n.display());
        }
        Ok(experiments::network_report::NetworkReportInputs {
            data: self.data.clone(),
            split: self.split.clone(),
            networks,
            out: self.out.clone(),
            read: self.read.options(),
            notes: self.notes.clone(),
        })
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum AlignArg {
    None,
    Se3,
    Sim3,
}

#[derive(Args)]
struct RunArgs {
    /// Dataset directory (UZH-FPV layout).
    #[arg(long)]
    data: PathBuf,
    /// Training run directory (weights, metadata, metrics.csv).
    #[arg(long)]
    weights: PathBuf,
    /// Report directory, e.g. reports/NAME.
    #[arg(long)]
    out: PathBuf,
    /// Estimator trajectories (<seq>.baseline.tum, <seq>.icd.tum, ...); default OUT/trajectories.
    #[arg(long)]
    trajectories: Option<PathBuf>,
    /// Sequences (comma separated); default: the paper's test sequences.
    #[arg(long, value_delimiter = ',')]
    sequences: Option<Vec<String>>,
    /// APE alignment for Tables II/III.
    #[arg(long, value_enum, default_value = "se3")]
    align: AlignArg,
    /// Camera blackout of SEQ for Table III, SEQ=START:END [s after the first IMU sample, as icd-slam --blackout]; repeatable. Default: the fixed intervals (experiments::slam_runs::PAPER_BLACKOUTS_S); for shading, the icd-slam summary.
    #[arg(long)]
    blackout: Vec<String>,
    /// Training metrics CSV; default RUN_DIR/metrics.csv.
    #[arg(long)]
    metrics: Option<PathBuf>,
    /// Directory of <seq>.predictions.csv from ICD-Net inference (t_start_s,t_end_s,dx,dy,dz,logvar_x,logvar_y,logvar_z).
    #[arg(long)]
    predictions: Option<PathBuf>,
    #[command(flatten)]
    estimator: EstimatorArgs,
    /// Opt-in repairs of damaged real logs (each printed on stderr; passed on to --train).
    #[command(flatten)]
    read: icd_data::dataset::ReadArgs,
    /// Hand-written markdown to include as the report's discussion.
    #[arg(long)]
    notes: Option<PathBuf>,
    /// Train the weights first (icd-train library) when RUN_DIR has no exported weights.
    #[arg(long)]
    train: bool,
    /// Training profile for --train.
    #[arg(long, default_value = "paper", value_parser = ["paper", "quick", "smoke"])]
    train_profile: String,
    /// Training seed for --train.
    #[arg(long, default_value_t = 0)]
    train_seed: u64,
    /// `all`: add the ablation (paper factor / displacement factor × paper / body network ×
    /// raw / calibrated σ, χ² gate, oracle; experiments::studies).
    #[arg(long)]
    ablation: bool,
    /// `all`: add the blackout-length sweep (0, 2, 4, 8, 16 s × baseline, oracle, paper, body).
    #[arg(long)]
    blackout_sweep: bool,
    /// The body-formulation run directory for the ablation's and the sweep's body rows
    /// (without it those rows are left out).
    #[arg(long)]
    body_weights: Option<PathBuf>,
    /// Evaluate weights whose recorded training data (the content fingerprints in their
    /// export) differ from the evaluated dataset; refused without it. The report says so.
    #[arg(long)]
    allow_other_data: bool,
}

/// How table2/table3/figures/all run the estimator (icd-slam library) for missing trajectories.
#[derive(Args)]
struct EstimatorArgs {
    /// Start the estimator from the ground-truth pose and velocity (controlled experiment; stated in the report). Default: the estimator's own initialization.
    #[arg(long)]
    init_from_groundtruth: bool,
    /// Only read existing trajectories; never run the estimator.
    #[arg(long)]
    no_estimator: bool,
    /// Run the estimator again even where a trajectory with the same settings exists.
    #[arg(long, conflicts_with = "no_estimator")]
    rerun_estimator: bool,
    /// Estimator runs in parallel (default: the number of logical CPUs).
    #[arg(long)]
    threads: Option<usize>,
    /// ICD-Net factors only over the first FRACTION of each sequence (the paper's first two thirds).
    #[arg(long, default_value_t = experiments::slam_runs::NN_ACTIVE_FRACTION)]
    nn_active_fraction: f64,
    /// The residual the network's measurements become (icd-slam README, "The displacement
    /// factor"): `displacement` (default, unbiased) or `paper-velocity` (the paper's velocity +
    /// smoothness factors, for the reproduction). Stated in the report and part of the
    /// settings a trajectory is re-used under.
    #[arg(long, value_enum, default_value = "displacement")]
    nn_factor: NnFactorArg,
    /// The estimator's IMU noise (icd-slam --imu-noise): `sensor-model` = a simulated
    /// sequence's own sensor model (calibration.json `imu_sensor_model`; real data: its
    /// calibration), `calibration` = the calibration's (Kalibr) figures. Default: the sensor
    /// model, the calibration with `--nn-factor paper-velocity` (the paper's configuration).
    /// Stated in the report and part of the re-use settings.
    #[arg(long, value_enum)]
    imu_noise: Option<ImuNoiseArg>,
    /// Multiply the chosen IMU noise densities (icd-slam --imu-noise-scale; 1 = as given).
    /// Stated in the report and part of the re-use settings.
    #[arg(long, default_value_t = 1.0)]
    imu_noise_scale: f64,
    /// Camera observations of every run (icd-slam --frontend): `tracks` = features.txt,
    /// `images` = the sequence's images through the VINS-style tracker, `auto` = features.txt
    /// when it exists, else images. Stated in the report and part of the re-use settings.
    #[arg(long, value_enum, default_value = "auto")]
    frontend: icd_slam::frontend::FrontendChoice,
}

#[derive(Clone, Copy, ValueEnum)]
enum ImuNoiseArg {
    SensorModel,
    Calibration,
}

#[derive(Clone, Copy, ValueEnum)]
enum NnFactorArg {
    Displacement,
    PaperVelocity,
}

impl RunArgs {
    fn inputs(&self) -> Result<RunInputs> {
        let mut i = RunInputs::new(&self.data, &self.weights, &self.out);
        i.allow_other_data = self.allow_other_data;
        if let Some(s) = &self.sequences {
            i.sequences = s.clone();
        }
        i.trajectories = self.trajectories.clone();
        i.metrics_csv = self.metrics.clone();
        i.predictions = self.predictions.clone();
        i.ape.alignment = match self.align {
            AlignArg::None => Alignment::None,
            AlignArg::Se3 => Alignment::Se3,
            AlignArg::Sim3 => Alignment::Sim3,
        };
        for b in &self.blackout {
            i.blackouts.push(pipeline::parse_blackout(b)?);
        }
        i.read = self.read.options();
        i.notes = self.notes.clone();
        i.studies = experiments::studies::StudyOptions {
            ablation: self.ablation,
            blackout_sweep: self.blackout_sweep,
            body_weights: self.body_weights.clone(),
        };
        if let Some(b) = &self.body_weights {
            let p = icd_model::IcdNetPredictor::load(b)
                .with_context(|| format!("--body-weights {}", b.display()))?;
            if p.formulation() != icd_model::Formulation::Body {
                bail!(
                    "--body-weights {}: a {:?} export; the body rows need a `body` one (icd-train --profile body)",
                    b.display(),
                    p.formulation()
                );
            }
        }
        if let Some(n) = &self.notes
            && !n.is_file()
        {
            bail!("--notes {}: no such file", n.display());
        }
        let e = &self.estimator;
        if !(e.nn_active_fraction > 0.0 && e.nn_active_fraction <= 1.0) {
            bail!(
                "--nn-active-fraction {} must be in (0, 1]",
                e.nn_active_fraction
            );
        }
        if !(e.imu_noise_scale > 0.0 && e.imu_noise_scale.is_finite()) {
            bail!("--imu-noise-scale {} must be positive", e.imu_noise_scale);
        }
        if !e.no_estimator {
            let nn_factor = match e.nn_factor {
                NnFactorArg::Displacement => NnFactorKind::Displacement,
                NnFactorArg::PaperVelocity => NnFactorKind::PaperVelocity,
            };
            let mut s = EstimatorSettings {
                imu_noise: match e.imu_noise {
                    Some(ImuNoiseArg::SensorModel) => ImuNoiseChoice::SensorModel,
                    Some(ImuNoiseArg::Calibration) => ImuNoiseChoice::Calibration,
                    None => ImuNoiseChoice::default_for(nn_factor),
                },
                imu_noise_scale: e.imu_noise_scale,
                init_from_groundtruth: e.init_from_groundtruth,
                nn_active_fraction: e.nn_active_fraction,
                nn_factor,
                rerun: e.rerun_estimator,
                read: i.read,
                frontend: e.frontend,
                ..Default::default()
            };
            if let Some(t) = e.threads {
                if t == 0 {
                    bail!("--threads must be at least 1");
                }
                s.threads = t;
            }
            i.estimator = Some(s);
        }
        Ok(i)
    }
}

/// `--train`: trains RUN_DIR with the icd-train library (the same entry point as the
/// `icd-train` binary) when it has no exported weights. Returns the wall time and a
/// description for the report, or `None` when nothing had to be trained.
fn train_if_needed(r: &RunArgs) -> Result<Option<(f64, String)>> {
    if !r.train || icd_model::IcdNetPredictor::load(&r.weights).is_ok() {
        return Ok(None);
    }
    // `--train-profile` accepts only profile names, so this parse cannot fail on user input.
    let profile = <icd_train::config::Profile as ValueEnum>::from_str(&r.train_profile, false)
        .map_err(|e| anyhow::anyhow!("--train-profile {}: {e}", r.train_profile))?;
    let request = icd_train::request::TrainRequest {
        data: Some(r.data.clone()),
        out: Some(r.weights.clone()),
        profile,
        seed: r.train_seed,
        read: r.read.options(),
        ..icd_train::request::TrainRequest::default()
    };
    let what = format!(
        "`icd-train --data {} --out {} --profile {} --seed {}`",
        r.data.display(),
        r.weights.display(),
        r.train_profile,
        r.train_seed
    );
    eprintln!(
        "--train: {} has no exported weights; training ({what})",
        r.weights.display()
    );
    let t = std::time::Instant::now();
    request
        .run()
        .with_context(|| format!("--train: training {}", r.weights.display()))?;
    Ok(Some((t.elapsed().as_secs_f64(), what)))
}

fn report_inputs(r: &RunArgs) -> Result<RunInputs> {
    let training = train_if_needed(r)?;
    let mut i = r.inputs()?;
    i.training = training;
    Ok(i)
}

/// Writes to stdout; a closed pipe (`experiments ape … | head`) ends output quietly instead of
/// panicking as `println!` would.
fn print_out(text: &str) -> Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match writeln!(out, "{text}").and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}

fn command_line() -> String {
    let mut args = std::env::args();
    let _ = args.next();
    std::iter::once("experiments".to_string())
        .chain(args)
        .collect::<Vec<_>>()
        .join(" ")
}

fn run_ape(a: &ApeArgs) -> Result<()> {
    let reference = read_tum(&a.reference)?;
    let estimate = read_tum(&a.estimate)?;
    let opts = ApeOptions {
        alignment: Alignment::from_flags(a.align, a.scale),
        max_diff_s: a.t_max_diff,
        offset_s: a.t_offset,
        n_to_align: a.n_to_align,
    };
    let r = ape(&reference, &estimate, &opts)
        .with_context(|| format!("{} vs {}", a.reference.display(), a.estimate.display()))?;
    for w in &r.warnings {
        eprintln!("warning: {w}");
    }
    if a.json {
        let j = serde_json::json!({
            "reference": a.reference,
            "estimate": a.estimate,
            "title": r.title(),
            "options": r.options,
            "stats": r.stats,
            "n_ref": r.n_ref,
            "n_est": r.n_est,
            "n_matched": r.errors.len(),
            "alignment": r.alignment.map(|s| serde_json::json!({
                "rotation": [s.rotation.row(0).iter().collect::<Vec<_>>(), s.rotation.row(1).iter().collect::<Vec<_>>(), s.rotation.row(2).iter().collect::<Vec<_>>()],
                "translation": [s.translation.x, s.translation.y, s.translation.z],
                "scale": s.scale,
            })),
            "warnings": r.warnings,
        });
        print_out(&serde_json::to_string_pretty(&j)?)?;
    } else {
        print_out(&r.evo_text())?;
    }
    Ok(())
}

fn finish(outcome: pipeline::Outcome) -> Result<()> {
    print_out(&format!("report: {}", outcome.readme.display()))?;
    if outcome.missing.is_empty() {
        return Ok(());
    }
    eprintln!("not produced ({}):", outcome.missing.len());
    for (what, why) in &outcome.missing {
        eprintln!("  - {what}: {why}");
    }
    bail!(
        "{} of the requested outputs could not be produced because upstream inputs are missing (listed above and in the report)",
        outcome.missing.len()
    )
}

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // The message and its causes, each once (our errors already embed their I/O cause),
            // without anyhow's debug backtrace.
            let mut msg = e.to_string();
            for cause in e.chain().skip(1) {
                let c = cause.to_string();
                if !msg.contains(&c) {
                    msg.push_str(&format!(": {c}"));
                }
            }
            eprintln!("error: {msg}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    let cmd = command_line();
    match &cli.command {
        Command::Ape(a) => run_ape(a),
        Command::Table1(r) => finish(pipeline::table1_report(&r.inputs()?, &cmd)?),
        Command::Uncertainty(r) => finish(pipeline::uncertainty_report(&r.inputs()?, &cmd)?),
        Command::Table2(r) => finish(pipeline::ape_report(
            &report_inputs(r)?,
            Protocol::NoBlackout,
            &cmd,
        )?),
        Command::Table3(r) => finish(pipeline::ape_report(
            &report_inputs(r)?,
            Protocol::Blackout,
            &cmd,
        )?),
        Command::Figures(r) => finish(pipeline::full_report(
            &report_inputs(r)?,
            FullReport::Figures,
            &cmd,
        )?),
        Command::All(r) => finish(pipeline::full_report(
            &report_inputs(r)?,
            FullReport::All,
            &cmd,
        )?),
        Command::Rendered(r) => {
            for &e in &r.exposures_ms {
                if !(e.is_finite() && e >= 0.0) {
                    bail!("--exposures-ms: {e} is not an exposure time >= 0");
                }
            }
            let req = experiments::commands::rendered::RenderedRequest {
                inputs: report_inputs(&r.run)?,
                work: r.work.clone(),
                exposures_ms: r.exposures_ms.clone(),
                jobs: r
                    .jobs
                    .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get())),
                rerender: r.rerender,
            };
            finish(experiments::commands::rendered::rendered_report(
                &req, &cmd,
            )?)
        }
        Command::Faults(f) => finish(experiments::commands::faults::fault_report(
            &report_inputs(&f.run)?,
            &f.work,
            &cmd,
        )?),
        Command::Network(n) => {
            let readme = experiments::network_report::network_report(&n.inputs()?, &cmd)?;
            print_out(&format!("report: {}", readme.display()))
        }
        Command::NnCorrelation(a) => {
            let inputs = experiments::commands::correlation::CorrelationInputs {
                data: a.data.clone(),
                weights: a.weights.clone(),
                out: a.out.clone(),
                split: a.split.clone(),
                stride_s: a.stride_s,
                max_lag_s: a.max_lag_s,
                read: a.read.options(),
            };
            let o = experiments::commands::correlation::nn_correlation(&inputs, &cmd)?;
            print_out(&o.table.to_markdown())?;
            print_out(&format!(
                "{} ({} windows in {} validation ranges)",
                o.files.markdown.display(),
                o.windows,
                o.ranges
            ))
        }
        Command::Tracks(t) => {
            let req = experiments::commands::tracks::TracksRequest {
                data: &t.data,
                sequence: &t.sequence,
                frame: t.frame,
                frontend: t.frontend,
                tracker: Default::default(),
                read: t.read.options(),
                out: &t.out,
            };
            let n = experiments::commands::tracks::draw_tracks(&req)?;
            print_out(&format!("{} ({n} tracks)", t.out.display()))
        }
    }
}
