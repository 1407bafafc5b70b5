//! `icd-data synth` arguments and entry point.

use super::synth::{DEFAULT_SEED, SimConfig, SynthOptions, TrajectorySource, synthesize};
use anyhow::{Context, bail};
use std::path::PathBuf;

/// Arguments of `icd-data synth`.
#[derive(Debug, Clone, clap::Args)]
pub struct SynthArgs {
    /// Output directory (one sub-directory per sequence).
    #[arg(long)]
    pub out: PathBuf,
    /// `builtin` (racing laps with the 16 UZH-FPV names and durations, no external files) or a
    /// directory of `<sequence>/groundtruth.txt` files to fit splines to
    /// (e.g. ../shared/data/uzh-fpv-gt).
    #[arg(long, default_value = "builtin")]
    pub trajectories: String,
    /// Seed of every random process; the same seed gives byte-identical files.
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
    /// Noise-free, bias-free, vibration-free IMU and a perfect camera.
    #[arg(long)]
    pub ideal: bool,
    /// TOML file with simulator parameters (any subset of the sim.json `config` object);
    /// unspecified values keep their documented defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Only these sequences (comma-separated names).
    #[arg(long, value_delimiter = ',')]
    pub sequences: Option<Vec<String>>,
    /// Camera blackout `START:END`, seconds from the sequence start (repeatable): frames are
    /// still listed but carry no features.
    #[arg(long = "blackout", value_name = "START:END")]
    pub blackouts: Vec<String>,
    /// Scale every sensor degradation (IMU noise, biases, vibration; pixel noise, outliers,
    /// track loss, blur) by this factor, for sensitivity sweeps. 1 = the documented model.
    #[arg(long, default_value_t = 1.0)]
    pub degradation: f64,
    /// Worker threads (default: available cores).
    #[arg(long)]
    pub jobs: Option<usize>,
}

fn parse_blackout(s: &str) -> anyhow::Result<(f64, f64)> {
    let (a, b) = s
        .split_once(':')
        .with_context(|| format!("--blackout {s:?}: expected START:END"))?;
    let a: f64 = a
        .trim()
        .parse()
        .with_context(|| format!("--blackout {s:?}: bad start"))?;
    let b: f64 = b
        .trim()
        .parse()
        .with_context(|| format!("--blackout {s:?}: bad end"))?;
    if !(b > a && a >= 0.0) {
        bail!("--blackout {s:?}: need 0 <= START < END");
    }
    Ok((a, b))
}

/// Runs `icd-data synth`.
pub fn run(args: SynthArgs) -> anyhow::Result<()> {
    let mut config = match &args.config {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str::<SimConfig>(&text)
                .with_context(|| format!("{}: invalid simulator config", p.display()))?
        }
        None => SimConfig::default(),
    };
    if args.degradation != 1.0 {
        config = config.with_degradation(args.degradation)?;
    }
    for b in &args.blackouts {
        config.camera.blackouts_s.push(parse_blackout(b)?);
    }
    let source = if args.trajectories == "builtin" {
        TrajectorySource::Builtin
    } else {
        let dir = PathBuf::from(&args.trajectories);
        if !dir.is_dir() {
            bail!(
                "--trajectories {}: not `builtin` and not a directory",
                dir.display()
            );
        }
        TrajectorySource::GroundTruthDir(dir)
    };
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()));
    let opts = SynthOptions {
        source,
        seed: args.seed,
        ideal: args.ideal,
        config,
        sequences: args.sequences,
        jobs,
        progress: true,
    };
    let started = std::time::Instant::now();
    let summary = synthesize(&args.out, &opts)
        .with_context(|| format!("synth into {}", args.out.display()))?;
    eprintln!(
        "synth: wrote {} simulated sequences ({:.3} s in all) to {} in {:.1} s",
        summary.sequences.len(),
        summary.total_duration_s,
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    match &summary.normalization {
        Ok(p) => eprintln!(
            "synth: training-window normalisation statistics (paper split) in {}",
            p.display()
        ),
        Err(why) => eprintln!("synth: normalization.json not written: {why}"),
    }
    Ok(())
}
