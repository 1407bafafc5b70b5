//! `icd-slam` command line: runs the estimator on one sequence of a dataset directory and writes
//! the newest-frame trajectory (TUM, evo-compatible) and a JSON summary next to it.
//!
//! Thin by design: parses arguments into a `RunConfig` and a `SourceSpec`, loads the sequence,
//! and calls the library: `runner::ModeSource` (the oracle, or ICD-Net from `--weights`),
//! `runner::run_sequence`, `runner::write_run_outputs` (atomic writes). Exit codes: 0 ok, 2
//! error (including missing / unreadable weights and a network trained at another IMU rate), 3
//! the initializer never succeeded (e.g. a sequence without motion; nothing is written).

use anyhow::{Context, Result, bail};
use clap::{Parser, ValueEnum};
use icd_slam::SlamError;
use icd_slam::estimator::{NnFactorConfig, NnFactorKind};
use icd_slam::factors::nn_velocity::VarianceScaling;
use icd_slam::measurement::network::NnVariance;
use icd_slam::measurement::{MeasurementFrame, OracleKind};
use icd_slam::runner::{
    ImuNoiseChoice, Mode, ModeSource, NnAnchoring, OracleSpec, OutputOptions, RunConfig, RunOutput,
    SourceSpec, deterministic, parse_blackout, run_sequence, summary_json, write_run_outputs,
};
use icd_slam::solver::TrustRegionStrategy;
use std::path::PathBuf;
use std::process::ExitCode;

mod frontend_cli;
use frontend_cli::{FrontendCommand, TrackerArgs};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum ModeArg {
    Baseline,
    Icd,
    Oracle,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum TrustRegionArg {
    /// Levenberg–Marquardt: every trial step solves a new damped system.
    Lm,
    /// Ceres's traditional dogleg (VINS's `DOGLEG`): rejected steps reuse the factorisation.
    Dogleg,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum AnchoringArg {
    Off,
    Record,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum ScalingArg {
    Paper,
    Propagated,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum OracleKindArg {
    Velocity,
    Displacement,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum NnFactorArg {
    /// The paper's velocity factor v_i − R·d/Δt with its smoothness factor (reproduction).
    PaperVelocity,
    /// The unbiased displacement factor: p(t_i) − p(t_i − 1 s) from frame i's state and the
    /// window's IMU.
    Displacement,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum NnVarianceArg {
    /// The export's calibrated variance (validation-fitted scale, when it carries one).
    Calibrated,
    /// The network's own variance.
    Raw,
    /// The raw variance × the export's recorded validation-fitted scale, applied even where
    /// the export does not apply it (a `paper` export).
    Fitted,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum FrameArg {
    /// Ground-truth world (needs the Procrustes alignment on ground-truth rotations).
    World,
    /// Body frame at the window's end (no ground truth at run time).
    Body,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum OnOff {
    On,
    Off,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum ImuNoiseArg {
    SensorModel,
    Calibration,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum NnSpanArg {
    Anchored,
    WholeSecond,
}

/// Sliding-window visual-inertial estimator (VINS-Fusion style) with ICD-Net factors.
#[derive(Debug, Parser)]
#[command(
    version,
    after_help = "Images to tracks only: icd-slam frontend --data DIR --sequence NAME --out DIR (see icd-slam frontend --help)."
)]
struct Args {
    /// Dataset directory (one sub-directory per sequence).
    #[arg(long)]
    data: PathBuf,
    /// Sequence name (sub-directory of --data).
    #[arg(long)]
    sequence: String,
    /// Opt-in repairs of damaged real logs (each printed on stderr).
    #[command(flatten)]
    read: icd_data::dataset::ReadArgs,
    /// Trained run directory, or its export/ directory (needed for --mode icd).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// NN / oracle factors only for frames in the first FRACTION of the IMU span, baseline
    /// after it. The paper activates the network over the first two thirds of each test
    /// sequence (its test chunks). Default: 0.6667 for --mode icd, 1 for --mode oracle.
    #[arg(long, value_name = "FRACTION")]
    nn_active_fraction: Option<f64>,
    #[arg(long, value_enum, default_value = "baseline")]
    mode: ModeArg,
    /// Drop all features in START:END seconds after the first IMU sample.
    #[arg(long)]
    blackout: Option<String>,
    /// Output trajectory (TUM); the summary goes to the same path with extension .json.
    #[arg(long)]
    out: PathBuf,
    /// Camera observations: `tracks` reads features.txt, `images` tracks the camera images
    /// (VINS-Fusion's feature tracker), `auto` takes features.txt when it exists, else images.
    #[arg(long, value_enum, default_value = "auto")]
    frontend: icd_slam::frontend::FrontendChoice,
    #[command(flatten)]
    tracker: TrackerArgs,
    /// Start from the ground-truth pose and velocity (controlled experiments).
    #[arg(long)]
    init_from_groundtruth: bool,
    /// Oracle displacement noise σ \[m\] over the 1-s window.
    #[arg(long, default_value_t = 0.1)]
    oracle_sigma: f64,
    /// What the oracle reports: `velocity` = v(t)·1 s (not what a network measures),
    /// `displacement` = p(t) − p(t − 1 s) (a perfect network).
    #[arg(long, value_enum, default_value = "displacement")]
    oracle_kind: OracleKindArg,
    /// Frame of the oracle's displacement: the ground-truth world (the paper's network) or the
    /// body frame at the window's end.
    #[arg(long, value_enum, default_value = "world")]
    oracle_frame: FrameArg,
    /// The residual NN / oracle measurements become (icd-slam README, "Displacement factor").
    #[arg(long, value_enum, default_value = "displacement")]
    nn_factor: NnFactorArg,
    /// Displacement factor: add the IMU-noise covariance of the window's backward integration
    /// to the network's variance.
    #[arg(long, value_enum, default_value = "on")]
    nn_imu_covariance: OnOff,
    /// icd mode: the export's calibrated σ² (default) or the network's raw one. The frame of
    /// the network's displacement follows its export (`paper`: ground-truth world, mapped by
    /// Procrustes; `body`: body frame at the window's end, gravity from the estimator's own
    /// attitude, no ground truth).
    #[arg(long, value_enum, default_value = "calibrated")]
    nn_variance: NnVarianceArg,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Lift the solver's 40-ms time cap so results do not depend on machine speed.
    #[arg(long)]
    deterministic: bool,
    /// The estimator's IMU noise: `sensor-model` = a simulated sequence's own sensor model
    /// (calibration.json `imu_sensor_model`; real data: its calibration), `calibration` = the
    /// calibration's figures (Kalibr's on UZH-FPV and EuRoC, and on the simulation).
    /// Default: `sensor-model`, and `calibration` with `--nn-factor paper-velocity` (the
    /// paper's configuration, as it would be set up on the real dataset; that factor also
    /// keeps VINS's failure recovery, icd_slam::runner::RunConfig::configure_for).
    #[arg(long, value_enum)]
    imu_noise: Option<ImuNoiseArg>,
    /// Multiply the chosen IMU noise densities (white noise and random walks) by this factor.
    #[arg(long, default_value_t = 1.0)]
    imu_noise_scale: f64,
    /// The paper's NN position track (bootstrap anchoring: SLAM 1 s earlier for the first 10
    /// samples, then the track 1 s earlier), written to OUT with extension .nn.tum (icd /
    /// oracle modes). It does not enter the optimisation (see icd_slam::anchoring).
    #[arg(long, value_enum, default_value = "record")]
    nn_anchoring: AnchoringArg,
    /// NN velocity information: `paper` = diag(1/σ²_d) as in the paper, `propagated` =
    /// diag(Δt²/σ²_d), the variance of d/Δt (equal at Δt = 1 s).
    #[arg(long, value_enum, default_value = "paper")]
    nn_variance_scaling: ScalingArg,
    /// Multiplies the network's (or oracle's) variance before it becomes the information
    /// (1 = the paper; 4 = half the weight per residual component).
    #[arg(long, default_value_t = 1.0)]
    nn_variance_scale: f64,
    /// diag(Ω_accel) of the smoothness factor [s⁴/m²], the same on each axis; 0 disables the
    /// factor. The paper gives no value; default 0.01 (σ_accel 10 m/s²) with
    /// `--nn-factor paper-velocity`, and the measured choice with `displacement` (off).
    #[arg(long)]
    omega_accel: Option<f64>,
    /// Drop an NN / oracle measurement whose squared Mahalanobis distance to the IMU-predicted
    /// velocity (under the measurement's own variance) exceeds this; e.g. 7.81 = χ²(3) at 95 %.
    /// Default: no gate (the paper).
    #[arg(long)]
    nn_gate_chi2: Option<f64>,
    /// Displacement factor: `anchored` ties each measurement to the first window state after its
    /// window's start (the IMU before that state is counted once); `whole-second` to its frame
    /// alone, through the whole second of IMU (double-counted; for comparison).
    #[arg(long, value_enum, default_value = "anchored")]
    nn_span: NnSpanArg,
    /// Displacement factor: re-attach the measurement of a frame that MARGIN_SECOND_NEW drops
    /// to the next frame (`off`: lost with its frame, as in VINS).
    #[arg(long, value_enum, default_value = "on")]
    nn_reattach: OnOff,
    /// Displacement factor: Huber threshold on the whitened residual's norm; 0 = plain least
    /// squares. Default √χ²(3, 95 %) ≈ 2.80.
    #[arg(long, default_value_t = icd_slam::estimator::NN_HUBER)]
    nn_huber: f64,
    /// Displacement factor: multiplies the network's variance for the correlation of
    /// overlapping windows (1 = independent measurements). Default: the measured 6.29 for the
    /// network (`icd_slam::estimator::NN_CORRELATION_INFLATION`), 1 for the oracle (its noise
    /// is drawn independently per measurement).
    #[arg(long)]
    nn_correlation_inflation: Option<f64>,
    /// Use VINS's thresholds as coded (pixels at a hard-coded 460-px focal length) instead of
    /// at the camera's fx.
    #[arg(long)]
    vins_460_thresholds: bool,
    /// LM stops when an accepted step lowers the cost by less than this fraction (Ceres's
    /// `function_tolerance`; VINS keeps Ceres's default 1e-6). Looser values trade iterations
    /// for accuracy: measured in the icd-slam section of BENCHMARKS.md.
    #[arg(long, default_value_t = 1e-6)]
    function_tolerance: f64,
    /// Trust-region strategy of the sliding-window solver (measured in BENCHMARKS.md).
    #[arg(long, value_enum, default_value_t = TrustRegionArg::Lm)]
    trust_region: TrustRegionArg,
}

fn run(args: Args) -> Result<()> {
    let dir = args.data.join(&args.sequence);
    let mut seq = icd_data::dataset::load_sequence_with(&dir, &args.read.options())
        .with_context(|| format!("loading {}", dir.display()))?;
    for r in &seq.source.repairs {
        eprintln!("repaired: {r}");
    }
    if let Some(w) = seq.gap_warning() {
        eprintln!("{w}");
    }
    let frontend =
        icd_slam::frontend::prepare_frames(&mut seq, args.frontend, &args.tracker.config(false)?)
            .with_context(|| format!("camera input of {}", args.sequence))?;
    let cfg = run_config(&args)?;
    if cfg.mode == Mode::Icd && args.weights.is_none() {
        bail!("--mode icd needs --weights RUN_DIR (a trained run directory or its export/)");
    }
    let mut source = ModeSource::new(cfg.mode, &seq, cfg.nn_rate_hz, &source_spec(&args))?;
    let out = run_sequence(&seq, &cfg, source.as_source())
        .with_context(|| format!("running {}", args.sequence))?;
    let network = source.network();
    let mut summary = summary_json(&out, network.map(|n| (n, args.weights.as_deref())))?;
    summary["frontend"] = serde_json::to_value(&frontend)?;
    if let Some(n) = network
        && !n.errors.is_empty()
    {
        eprintln!(
            "warning: {} ICD-Net prediction batches failed; first: {}",
            n.errors.len(),
            n.errors[0]
        );
    }
    write_run_outputs(&args.out, &seq, &out, &summary, &OutputOptions::default())?;
    print_summary(&out);
    println!("{}", args.out.display());
    Ok(())
}

/// The run's settings from the arguments, each range-checked.
fn run_config(args: &Args) -> Result<RunConfig> {
    let mode = match args.mode {
        ModeArg::Baseline => Mode::Baseline,
        ModeArg::Icd => Mode::Icd,
        ModeArg::Oracle => Mode::Oracle,
    };
    let mut cfg = RunConfig::new(mode);
    cfg.init_from_groundtruth = args.init_from_groundtruth;
    cfg.blackout = args.blackout.as_deref().map(parse_blackout).transpose()?;
    if !(args.imu_noise_scale > 0.0 && args.imu_noise_scale.is_finite()) {
        bail!("--imu-noise-scale must be positive");
    }
    cfg.imu_noise_scale = args.imu_noise_scale;
    // The paper's velocity factor comes with its configuration (Kalibr IMU noise, VINS's
    // recovery), the displacement factor with the project's; the baseline takes the one of
    // the factor it is compared with.
    cfg.configure_for(match args.nn_factor {
        NnFactorArg::PaperVelocity => NnFactorKind::PaperVelocity,
        NnFactorArg::Displacement => NnFactorKind::Displacement,
    });
    match args.imu_noise {
        Some(ImuNoiseArg::SensorModel) => cfg.imu_noise = ImuNoiseChoice::SensorModel,
        Some(ImuNoiseArg::Calibration) => cfg.imu_noise = ImuNoiseChoice::Calibration,
        None => {}
    }
    if args.vins_460_thresholds {
        cfg.focal_for_thresholds = None;
    }
    if !(args.function_tolerance >= 0.0 && args.function_tolerance < 1.0) {
        bail!("--function-tolerance must be in [0, 1)");
    }
    cfg.estimator.solver.function_tolerance = args.function_tolerance;
    cfg.estimator.solver.strategy = match args.trust_region {
        TrustRegionArg::Lm => TrustRegionStrategy::LevenbergMarquardt,
        TrustRegionArg::Dogleg => TrustRegionStrategy::Dogleg,
    };
    if args.deterministic {
        cfg = deterministic(cfg);
    }
    cfg.nn_active_fraction =
        args.nn_active_fraction
            .unwrap_or(if mode == Mode::Icd { 0.6667 } else { 1.0 });
    if !(cfg.nn_active_fraction > 0.0 && cfg.nn_active_fraction <= 1.0) {
        bail!(
            "--nn-active-fraction {} must be in (0, 1]",
            cfg.nn_active_fraction
        );
    }
    if !(args.nn_variance_scale > 0.0 && args.nn_variance_scale.is_finite()) {
        bail!(
            "--nn-variance-scale {} must be positive",
            args.nn_variance_scale
        );
    }
    if let Some(w) = args.omega_accel
        && !(w >= 0.0 && w.is_finite())
    {
        bail!("--omega-accel {w} must be >= 0 (0 disables the smoothness factor)");
    }
    if let Some(nn) = cfg.estimator.nn.as_mut() {
        *nn = match args.nn_factor {
            NnFactorArg::PaperVelocity => NnFactorConfig::paper(),
            NnFactorArg::Displacement => NnFactorConfig::displacement(),
        };
        nn.window_imu_covariance =
            nn.factor == NnFactorKind::Displacement && matches!(args.nn_imu_covariance, OnOff::On);
        nn.scaling = match args.nn_variance_scaling {
            ScalingArg::Paper => VarianceScaling::Paper,
            ScalingArg::Propagated => VarianceScaling::Propagated,
        };
        nn.variance_scale = args.nn_variance_scale;
        if let Some(w) = args.omega_accel {
            nn.omega_accel = (w > 0.0).then_some([w; 3]);
        }
        nn.gate_chi2 = args.nn_gate_chi2;
        if nn.factor == NnFactorKind::Displacement {
            nn.anchored = matches!(args.nn_span, NnSpanArg::Anchored);
            nn.reattach_dropped = matches!(args.nn_reattach, OnOff::On);
            nn.huber = (args.nn_huber > 0.0).then_some(args.nn_huber);
            nn.correlation_inflation = args.nn_correlation_inflation.unwrap_or(match mode {
                Mode::Oracle => 1.0,
                _ => icd_slam::estimator::NN_CORRELATION_INFLATION,
            });
        }
    }
    if !(args.nn_huber >= 0.0 && args.nn_huber.is_finite()) {
        bail!("--nn-huber {} must be >= 0 (0 disables it)", args.nn_huber);
    }
    if let Some(f) = args.nn_correlation_inflation
        && !(f >= 1.0 && f.is_finite())
    {
        bail!("--nn-correlation-inflation {f} must be >= 1");
    }
    if let Some(g) = args.nn_gate_chi2
        && !(g > 0.0 && g.is_finite())
    {
        bail!("--nn-gate-chi2 {g} must be positive");
    }
    cfg.nn_anchoring = match args.nn_anchoring {
        AnchoringArg::Off => NnAnchoring::Off,
        AnchoringArg::Record => NnAnchoring::Record,
    };
    Ok(cfg)
}

/// What the measurement source of `--mode icd` / `--mode oracle` is built from.
fn source_spec(args: &Args) -> SourceSpec<'_> {
    SourceSpec {
        weights: args.weights.as_deref(),
        variance: match args.nn_variance {
            NnVarianceArg::Calibrated => NnVariance::Calibrated,
            NnVarianceArg::Raw => NnVariance::Raw,
            NnVarianceArg::Fitted => NnVariance::Fitted,
        },
        oracle: OracleSpec {
            sigma_m: args.oracle_sigma,
            seed: args.seed,
            kind: match args.oracle_kind {
                OracleKindArg::Velocity => OracleKind::Velocity,
                OracleKindArg::Displacement => OracleKind::Displacement,
            },
            frame: match args.oracle_frame {
                FrameArg::World => MeasurementFrame::World,
                FrameArg::Body => MeasurementFrame::Body,
            },
        },
    }
}

/// The run's numbers on stderr (the files hold them all).
fn print_summary(out: &RunOutput) {
    let s = &out.summary;
    eprintln!(
        "{}: {} frames, {} keyframes, {} failures ({} re-initializations), median step {:.2} ms, {:.1}× real time{}",
        s.sequence,
        s.frames,
        s.keyframes,
        s.failures,
        s.reinitialized_at_s.len(),
        s.optimize_ms_median,
        s.realtime_factor,
        s.ape
            .map(|a| format!(", APE mean {:.3} m (quick check)", a.mean))
            .unwrap_or_default()
    );
    for f in &s.faults {
        eprintln!(
            "warning: {} at t = {:.3} s: {}; {}",
            f.kind.replace('_', " "),
            f.t_s,
            f.detail,
            match f.recovered_after_s {
                Some(r) => format!("tracking again {r:.2} s later"),
                None => "not recovered before the end: the trajectory stops there".into(),
            }
        );
    }
    if s.frames_withheld > 0 {
        eprintln!(
            "warning: {} frames' estimates were not written (after a fault, until the re-initialization)",
            s.frames_withheld
        );
    }
    if !s.groundtruth_at_run_time.is_empty() {
        eprintln!(
            "ground truth used at run time: {}",
            s.groundtruth_at_run_time.join("; ")
        );
    }
    if let Some(a) = s.nn_track_ape {
        eprintln!(
            "NN position track: {} samples ({} SLAM-anchored), APE mean {:.3} m (quick check)",
            out.nn_trajectory.len(),
            s.nn_track_slam_anchored,
            a.mean
        );
    }
}

fn main() -> ExitCode {
    // `frontend` is the one subcommand; the estimator keeps its flat command line.
    let result = if std::env::args_os().nth(1).is_some_and(|a| a == "frontend") {
        FrontendCommand::parse_from(std::env::args_os().skip(1)).run()
    } else {
        run(Args::parse())
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            let not_initialized = e
                .chain()
                .any(|c| matches!(c.downcast_ref(), Some(SlamError::NotInitialized(_))));
            ExitCode::from(if not_initialized { 3 } else { 2 })
        }
    }
}
