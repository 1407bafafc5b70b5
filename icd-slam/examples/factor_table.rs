//! The NN-factor comparison table of the icd-slam README ("Displacement factor"): for each
//! sequence × start (ground truth / visual-inertial initializer) × blackout (none / START:END),
//! the baseline and the displacement oracle (`p(t) − p(t − 1 s)` + Gaussian noise of σ: what a
//! perfect network would output) through each configured NN factor and frame, at each σ.
//! Every run is one deterministic run of the whole sequence (solver time cap lifted); APE is
//! icd-slam's quick SE(3)-aligned self-check. Writes `table.md` and `table.csv` to `--out`.
//!
//! ```sh
//! cargo run --release -p icd-slam --example factor_table -- --data datasets/builtin-sim \
//!     --sequences indoor_forward_3,indoor_forward_6,indoor_forward_9 --blackout 20:25 \
//!     --sigmas 0.1,0.3,1,3 --out /tmp/factor-table [--jobs 2]
//! ```
//!
//! `--variants` picks the factor configurations (comma-separated): `displacement-world`,
//! `displacement-body`, `paper-velocity` (the paper's factor fed by the same displacement
//! oracle), `displacement-world-noimucov` (displacement factor weighted by σ² alone),
//! `velocity-oracle` (the paper's factor fed by `v(t)·1 s`, not what a network measures).
//! `--omegas` overrides Ω_accel of the smoothness factor for every variant (0 = off; default:
//! each factor's own default).

use anyhow::{Context, Result, bail};
use clap::Parser;
use icd_slam::estimator::NnFactorConfig;
use icd_slam::measurement::{MeasurementFrame, OracleKind};
use icd_slam::runner::{
    Mode, ModeSource, NnAnchoring, OracleSpec, RunConfig, SourceSpec, deterministic,
    parse_blackout, run_sequence,
};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Mutex;

#[derive(Debug, Parser)]
struct Args {
    #[arg(long)]
    data: PathBuf,
    /// Sequences (comma-separated sub-directories of --data).
    #[arg(long)]
    sequences: String,
    /// The blackout runs: drop all features in START:END seconds after the first IMU sample.
    #[arg(long)]
    blackout: Option<String>,
    /// Oracle σ values \[m\] (comma-separated).
    #[arg(long, default_value = "0.1,0.3,1,3")]
    sigmas: String,
    /// Factor configurations (module docs).
    #[arg(long, default_value = "displacement-world,displacement-body")]
    variants: String,
    /// Smoothness-factor Ω_accel values [s⁴/m²] (comma-separated, 0 = off); default: the
    /// factor's own.
    #[arg(long)]
    omegas: Option<String>,
    /// Starts: `gt` (--init-from-groundtruth), `vi` (the initializer), comma-separated.
    #[arg(long, default_value = "gt,vi")]
    starts: String,
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value_t = 4)]
    seed: u64,
    /// Runs in parallel.
    #[arg(long, default_value_t = 1)]
    jobs: usize,
}

fn list(s: &str) -> Result<Vec<f64>> {
    s.split(',')
        .map(|x| {
            x.trim()
                .parse::<f64>()
                .with_context(|| format!("{x:?} is not a number"))
        })
        .collect()
}

#[derive(Clone)]
struct Job {
    seq: usize,
    start_gt: bool,
    blackout: Option<(f64, f64)>,
    variant: Option<&'static str>,
    sigma: Option<f64>,
    omega: Option<f64>,
}

struct Row {
    job: Job,
    mean: f64,
    max: f64,
    failures: usize,
    nn: usize,
    median_step_ms: f64,
}

const VARIANTS: [&str; 5] = [
    "displacement-world",
    "displacement-body",
    "paper-velocity",
    "displacement-world-noimucov",
    "velocity-oracle",
];

fn main() -> Result<()> {
    let a = Args::parse();
    let names: Vec<String> = a
        .sequences
        .split(',')
        .map(|s| s.trim().to_string())
        .collect();
    let sigmas = list(&a.sigmas)?;
    let omegas: Vec<Option<f64>> = match &a.omegas {
        None => vec![None],
        Some(s) => list(s)?.into_iter().map(Some).collect(),
    };
    let variants: Vec<&'static str> = a
        .variants
        .split(',')
        .map(|v| {
            VARIANTS
                .iter()
                .find(|k| **k == v.trim())
                .copied()
                .with_context(|| format!("unknown variant {v:?} (one of {VARIANTS:?})"))
        })
        .collect::<Result<_>>()?;
    let blackout = a.blackout.as_deref().map(parse_blackout).transpose()?;
    let starts: Vec<bool> = a
        .starts
        .split(',')
        .map(|s| match s.trim() {
            "gt" => Ok(true),
            "vi" => Ok(false),
            o => bail!("unknown start {o:?} (gt, vi)"),
        })
        .collect::<Result<_>>()?;
    let seqs: Vec<icd_data::Sequence> = names
        .iter()
        .map(|n| {
            let dir = a.data.join(n);
            icd_data::dataset::load_sequence(&dir)
                .with_context(|| format!("loading {}", dir.display()))
        })
        .collect::<Result<_>>()?;
    let mut jobs = Vec::new();
    for seq in 0..seqs.len() {
        for &start_gt in &starts {
            let blackouts: Vec<Option<(f64, f64)>> =
                std::iter::once(None).chain(blackout.map(Some)).collect();
            for bo in blackouts {
                let base = Job {
                    seq,
                    start_gt,
                    blackout: bo,
                    variant: None,
                    sigma: None,
                    omega: None,
                };
                jobs.push(base.clone());
                for &v in &variants {
                    for &s in &sigmas {
                        for &w in &omegas {
                            jobs.push(Job {
                                variant: Some(v),
                                sigma: Some(s),
                                omega: w,
                                ..base.clone()
                            });
                        }
                    }
                }
            }
        }
    }
    let total = jobs.len();
    let queue = Mutex::new(jobs.into_iter().enumerate().collect::<Vec<_>>());
    let rows = Mutex::new(Vec::new());
    std::thread::scope(|sc| {
        for _ in 0..a.jobs.max(1) {
            sc.spawn(|| {
                loop {
                    let Some((k, job)) = queue.lock().unwrap().pop() else {
                        break;
                    };
                    let r = run_job(&seqs[job.seq], &job, a.seed);
                    match r {
                        Ok(row) => {
                            eprintln!(
                                "[{}/{total}] {} {} {:?} {:?} σ {:?} Ω {:?}: APE mean {:.3} m, {} failures",
                                k + 1,
                                names[job.seq],
                                if job.start_gt { "gt" } else { "vi" },
                                job.blackout,
                                job.variant,
                                job.sigma,
                                job.omega,
                                row.mean,
                                row.failures
                            );
                            rows.lock().unwrap().push((k, row));
                        }
                        Err(e) => eprintln!("[{}/{total}] failed: {e:#}", k + 1),
                    }
                }
            });
        }
    });
    let mut rows = rows.into_inner().unwrap();
    rows.sort_by_key(|(k, _)| *k);
    let sim = seqs.iter().any(|s| s.source.simulated);
    let mut md = String::new();
    writeln!(
        md,
        "{} data; displacement oracle seed {}; blackout {:?}; APE = icd-slam's quick SE(3)-aligned check [m]",
        if sim { "SIMULATED" } else { "real" },
        a.seed,
        blackout
    )?;
    writeln!(md)?;
    writeln!(
        md,
        "| sequence | start | blackout | factor | σ [m] | Ω_accel | APE mean | APE max | failures | NN meas. | median step [ms] |"
    )?;
    writeln!(md, "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|")?;
    let mut csv = String::from(
        "sequence,start,blackout,factor,sigma_m,omega_accel,ape_mean_m,ape_max_m,failures,nn_measurements,median_step_ms\n",
    );
    for (_, r) in &rows {
        let j = &r.job;
        let bo = j.blackout.map_or("–".into(), |(x, y)| format!("{x}–{y}"));
        let f = j.variant.unwrap_or("baseline");
        let s = j.sigma.map_or("–".into(), |x| x.to_string());
        let w = j.omega.map_or("default".into(), |x| x.to_string());
        let st = if j.start_gt { "GT" } else { "VI" };
        writeln!(
            md,
            "| {} | {st} | {bo} | {f} | {s} | {w} | {:.3} | {:.3} | {} | {} | {:.2} |",
            names[j.seq], r.mean, r.max, r.failures, r.nn, r.median_step_ms
        )?;
        writeln!(
            csv,
            "{},{st},{bo},{f},{s},{w},{:.6},{:.6},{},{},{:.3}",
            names[j.seq], r.mean, r.max, r.failures, r.nn, r.median_step_ms
        )?;
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    icd_data::formats::write_atomic(&a.out.join("table.md"), md.as_bytes())?;
    icd_data::formats::write_atomic(&a.out.join("table.csv"), csv.as_bytes())?;
    print!("{md}");
    Ok(())
}

fn run_job(seq: &icd_data::Sequence, job: &Job, seed: u64) -> Result<Row> {
    let mode = if job.variant.is_some() {
        Mode::Oracle
    } else {
        Mode::Baseline
    };
    let mut cfg = deterministic(RunConfig::new(mode));
    cfg.init_from_groundtruth = job.start_gt;
    cfg.blackout = job.blackout;
    cfg.nn_anchoring = NnAnchoring::Off;
    let mut oracle = OracleSpec {
        sigma_m: job.sigma.unwrap_or(0.1),
        seed,
        kind: OracleKind::Displacement,
        frame: MeasurementFrame::World,
    };
    if let Some(v) = job.variant {
        let mut nn = match v {
            "paper-velocity" | "velocity-oracle" => NnFactorConfig::paper(),
            _ => NnFactorConfig::displacement(),
        };
        if v == "displacement-world-noimucov" {
            nn.window_imu_covariance = false;
        }
        if v == "velocity-oracle" {
            oracle.kind = OracleKind::Velocity;
        }
        if v == "displacement-body" {
            oracle.frame = MeasurementFrame::Body;
        }
        if let Some(w) = job.omega {
            nn.omega_accel = (w > 0.0).then_some([w; 3]);
        }
        cfg.estimator.nn = Some(nn);
    }
    let spec = SourceSpec {
        oracle,
        ..SourceSpec::default()
    };
    let mut source = ModeSource::new(mode, seq, cfg.nn_rate_hz, &spec)?;
    let out = run_sequence(seq, &cfg, source.as_source())?;
    let ape = out.summary.ape.context("no APE")?;
    Ok(Row {
        job: job.clone(),
        mean: ape.mean,
        max: ape.max,
        failures: out.summary.failures,
        nn: out.summary.nn_measurements,
        median_step_ms: out.summary.optimize_ms_median,
    })
}
