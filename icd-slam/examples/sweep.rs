//! Sensitivity sweep of the ICD-Net factor weighting: the variance scale of the velocity
//! factor's information (`Ω = diag(1/(scale·σ²))`, the paper's diag(1/σ²) at scale 1) against
//! diag(Ω_accel) of the smoothness factor (0 = factor off), in oracle mode (ground-truth
//! velocity + Gaussian noise of a stated σ) and, with `--weights`, icd mode. Each grid point is
//! one deterministic run of the whole sequence (solver time cap lifted); the baseline is run
//! once for reference. Prints a markdown table and writes `sweep.md` and `sweep.csv` to `--out`.
//!
//! APE is icd-slam's quick SE(3)-aligned self-check (`icd_slam::ape`: ground truth
//! interpolated at the estimate's stamps), not `experiments ape`; it is for comparing grid
//! points with each other.
//!
//! ```sh
//! cargo run --release -p icd-slam --example sweep -- --data datasets/builtin-sim \
//!     --sequence indoor_forward_3 --init-from-groundtruth --out /tmp/sweep [--weights RUN_DIR] \
//!     [--nn-factor displacement|paper-velocity] [--oracle-kind displacement|velocity] \
//!     [--oracle-frame world|body]
//! ```
//!
//! Defaults: the displacement factor with the displacement oracle in the world frame. The
//! README's tables of the paper's factor were made with `--nn-factor paper-velocity
//! --oracle-kind velocity`.

use anyhow::{Context, Result, bail};
use clap::Parser;
use icd_slam::estimator::NnFactorConfig;
use icd_slam::measurement::{MeasurementFrame, OracleKind, VelocityMeasurementSource};
use icd_slam::runner::{
    Mode, ModeSource, NnAnchoring, OracleSpec, RunConfig, SourceSpec, deterministic,
    parse_blackout, run_sequence,
};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Parser)]
struct Args {
    #[arg(long)]
    data: PathBuf,
    #[arg(long)]
    sequence: String,
    /// Trained run directory (adds the icd-mode grid).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Output directory for sweep.md and sweep.csv.
    #[arg(long)]
    out: PathBuf,
    /// Variance scales (comma-separated); the information is diag(1/(scale·σ²)).
    #[arg(long, default_value = "0.25,1,4,16")]
    scales: String,
    /// diag(Ω_accel) values [s⁴/m²] (comma-separated); 0 disables the smoothness factor.
    #[arg(long, default_value = "0,0.01,1,100")]
    omegas: String,
    /// Oracle displacement noise σ \[m\] over the 1-s window (the oracle also reports it).
    #[arg(long, default_value_t = 0.1)]
    oracle_sigma: f64,
    /// Modes to sweep (comma-separated from oracle, icd; icd needs --weights).
    #[arg(long, default_value = "oracle,icd")]
    modes: String,
    /// Fraction of the IMU span with NN factors in icd mode (the paper: first two thirds).
    #[arg(long, default_value_t = 0.6667)]
    icd_active_fraction: f64,
    /// Drop all features in START:END seconds after the first IMU sample.
    #[arg(long)]
    blackout: Option<String>,
    #[arg(long)]
    init_from_groundtruth: bool,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// `displacement` or `paper-velocity`.
    #[arg(long, default_value = "displacement")]
    nn_factor: String,
    /// `displacement` (p(t) − p(t − 1 s)) or `velocity` (v(t)·1 s).
    #[arg(long, default_value = "displacement")]
    oracle_kind: String,
    /// `world` or `body`.
    #[arg(long, default_value = "world")]
    oracle_frame: String,
}

fn list(s: &str, what: &str) -> Result<Vec<f64>> {
    s.split(',')
        .map(|x| {
            let v: f64 = x
                .trim()
                .parse()
                .with_context(|| format!("--{what}: {x:?} is not a number"))?;
            if !(v.is_finite() && v >= 0.0) {
                bail!("--{what}: {v} must be finite and >= 0");
            }
            Ok(v)
        })
        .collect()
}

struct Row {
    mode: &'static str,
    scale: Option<f64>,
    omega: Option<f64>,
    mean: f64,
    rmse: f64,
    max: f64,
    nn: usize,
    nn_track_mean: Option<f64>,
    failures: usize,
    wall_s: f64,
}

fn main() -> Result<()> {
    let a = Args::parse();
    let scales = list(&a.scales, "scales")?;
    if scales.contains(&0.0) {
        bail!("--scales: a variance scale of 0 would be infinite information");
    }
    let omegas = list(&a.omegas, "omegas")?;
    let modes: Vec<&str> = a.modes.split(',').map(str::trim).collect();
    if let Some(m) = modes.iter().find(|m| !matches!(**m, "oracle" | "icd")) {
        bail!("--modes: unknown mode {m:?} (oracle, icd)");
    }
    let dir = a.data.join(&a.sequence);
    let seq = icd_data::dataset::load_sequence(&dir)
        .with_context(|| format!("loading {}", dir.display()))?;
    let blackout = a.blackout.as_deref().map(parse_blackout).transpose()?;
    let nn_base = match a.nn_factor.as_str() {
        "displacement" => NnFactorConfig::displacement(),
        "paper-velocity" => NnFactorConfig::paper(),
        o => bail!("--nn-factor {o:?}: displacement or paper-velocity"),
    };
    let oracle_kind = match a.oracle_kind.as_str() {
        "displacement" => OracleKind::Displacement,
        "velocity" => OracleKind::Velocity,
        o => bail!("--oracle-kind {o:?}: displacement or velocity"),
    };
    let oracle_frame = match a.oracle_frame.as_str() {
        "world" => MeasurementFrame::World,
        "body" => MeasurementFrame::Body,
        o => bail!("--oracle-frame {o:?}: world or body"),
    };
    let base_cfg = |mode: Mode| {
        let mut c = deterministic(RunConfig::new(mode));
        if mode != Mode::Baseline {
            c.estimator.nn = Some(nn_base);
        }
        c.init_from_groundtruth = a.init_from_groundtruth;
        c.blackout = blackout;
        c.nn_anchoring = NnAnchoring::Record;
        c
    };
    let spec = SourceSpec {
        weights: a.weights.as_deref(),
        oracle: OracleSpec {
            sigma_m: a.oracle_sigma,
            seed: a.seed,
            kind: oracle_kind,
            frame: oracle_frame,
        },
        ..SourceSpec::default()
    };
    let mut network = match (&a.weights, modes.contains(&"icd")) {
        (Some(_), true) => Some(ModeSource::new(Mode::Icd, &seq, 10.0, &spec)?),
        _ => None,
    };
    let mut rows = Vec::new();
    let mut run = |mode_name: &'static str,
                   mode: Mode,
                   scale: Option<f64>,
                   omega: Option<f64>,
                   network: &mut Option<ModeSource>|
     -> Result<()> {
        let mut cfg = base_cfg(mode);
        if mode == Mode::Icd {
            cfg.nn_active_fraction = a.icd_active_fraction;
        }
        if let (Some(nn), Some(s), Some(w)) = (cfg.estimator.nn.as_mut(), scale, omega) {
            nn.variance_scale = s;
            nn.omega_accel = (w > 0.0).then_some([w; 3]);
        }
        // The same noise realisation at every grid point: the grid compares weightings only.
        let mut oracle = ModeSource::new(Mode::Oracle, &seq, 10.0, &spec)?;
        let src: Option<&mut dyn VelocityMeasurementSource> = match mode {
            Mode::Baseline => None,
            Mode::Oracle => oracle.as_source(),
            // One source for the whole grid: its cache means the network runs once per window.
            Mode::Icd => network.as_mut().and_then(ModeSource::as_source),
        };
        let t = Instant::now();
        let out = run_sequence(&seq, &cfg, src)
            .with_context(|| format!("{mode_name} scale {scale:?} Ω {omega:?}"))?;
        let ape = out
            .summary
            .ape
            .context("no APE (no ground truth overlap)")?;
        let row = Row {
            mode: mode_name,
            scale,
            omega,
            mean: ape.mean,
            rmse: ape.rmse,
            max: ape.max,
            nn: out.summary.nn_measurements,
            nn_track_mean: out.summary.nn_track_ape.map(|x| x.mean),
            failures: out.summary.failures,
            wall_s: t.elapsed().as_secs_f64(),
        };
        eprintln!(
            "{mode_name:8} scale {:>6} Ω_accel {:>6}: APE mean {:.3} m max {:.3} m ({:.1} s)",
            fmt_opt(scale),
            fmt_opt(omega),
            row.mean,
            row.max,
            row.wall_s
        );
        rows.push(row);
        Ok(())
    };
    run("baseline", Mode::Baseline, None, None, &mut network)?;
    for &mode in &modes {
        let (name, m) = match mode {
            "oracle" => ("oracle", Mode::Oracle),
            _ if network.is_none() => {
                eprintln!("icd: skipped (no --weights)");
                continue;
            }
            _ => ("icd", Mode::Icd),
        };
        for &s in &scales {
            for &w in &omegas {
                run(name, m, Some(s), Some(w), &mut network)?;
            }
        }
    }

    let sim = if seq.source.simulated {
        "SIMULATED data"
    } else {
        "real data"
    };
    let mut md = String::new();
    writeln!(
        md,
        "Sweep on {} ({sim}); NN factor {}; oracle {} kind, {} frame, σ = {} m per 1-s window; init from ground truth: {}; blackout: {:?}",
        seq.name,
        a.nn_factor,
        a.oracle_kind,
        a.oracle_frame,
        a.oracle_sigma,
        a.init_from_groundtruth,
        blackout
    )?;
    writeln!(md)?;
    writeln!(
        md,
        "| mode | σ² scale | Ω_accel [s⁴/m²] | APE mean [m] | APE rmse [m] | APE max [m] | NN meas. | NN-track APE mean [m] | failures |"
    )?;
    writeln!(md, "|---|---:|---:|---:|---:|---:|---:|---:|---:|")?;
    let mut csv = String::from(
        "mode,variance_scale,omega_accel,ape_mean_m,ape_rmse_m,ape_max_m,nn_measurements,nn_track_ape_mean_m,failures,wall_s\n",
    );
    for r in &rows {
        let track = r.nn_track_mean.map_or("–".into(), |x| format!("{x:.3}"));
        writeln!(
            md,
            "| {} | {} | {} | {:.3} | {:.3} | {:.3} | {} | {} | {} |",
            r.mode,
            fmt_opt(r.scale),
            fmt_opt(r.omega),
            r.mean,
            r.rmse,
            r.max,
            r.nn,
            track,
            r.failures
        )?;
        writeln!(
            csv,
            "{},{},{},{:.6},{:.6},{:.6},{},{},{},{:.2}",
            r.mode,
            r.scale.map_or(String::new(), |x| x.to_string()),
            r.omega.map_or(String::new(), |x| x.to_string()),
            r.mean,
            r.rmse,
            r.max,
            r.nn,
            r.nn_track_mean.map_or(String::new(), |x| format!("{x:.6}")),
            r.failures,
            r.wall_s
        )?;
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    icd_data::formats::write_atomic(&a.out.join("sweep.md"), md.as_bytes())?;
    icd_data::formats::write_atomic(&a.out.join("sweep.csv"), csv.as_bytes())?;
    print!("{md}");
    Ok(())
}

fn fmt_opt(x: Option<f64>) -> String {
    x.map_or("–".into(), |v| format!("{v}"))
}
