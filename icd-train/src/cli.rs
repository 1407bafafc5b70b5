//! The `icd-train` command line (the binary's `main` only calls [`run`]). Training flags
//! become a [`TrainRequest`] ([`TrainArgs::request`]), which library callers build directly.
//!
//! ```text
//! icd-train [--data DIR] [--out RUN_DIR] [--profile paper|quick|smoke|body|body-quick]
//!           [--resume] [--seed N] [--test-sequences a,b | --split FILE]
//!           [--backend flex|ndarray] [--config FILE] [--gt-alignment FILE]
//! icd-train bench [--backend flex|ndarray] [--steps N]
//! ```
//!
//! With no arguments: the embedded default dataset (`datasets/builtin-sim/`, simulated; made
//! first if absent), the `paper` profile, seed 0, run directory `runs/paper-seed0/`.

use std::ffi::OsString;
use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use icd_data::dataset::ReadArgs;
use icd_model::BackendKind;

use crate::bench::{self, BenchSettings};
use crate::config::Profile;
use crate::request::TrainRequest;

pub use crate::request::{DATA_SOURCE_FILE, DEFAULT_DATA_DIR};

#[derive(Debug, Parser)]
#[command(
    name = "icd-train",
    about = "Train ICD-Net (paper two-phase schedule) and export weights",
    version
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    #[command(flatten)]
    pub train: TrainArgs,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Training samples/s (batch 64, T = 1000, full loss) and batch-1 inference latency per backend.
    Bench(BenchArgs),
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Dataset directory (UZH-FPV layout, EuRoC ASL, or the simulator's output). Default: the
    /// embedded simulated dataset in datasets/builtin-sim/ (made if absent).
    #[arg(long, global = true)]
    pub data: Option<PathBuf>,
    /// Run directory. Default: runs/{profile}-seed{seed}/.
    #[arg(long, global = true)]
    pub out: Option<PathBuf>,
    /// Training profile.
    #[arg(long, value_enum, default_value = "paper", global = true)]
    pub profile: Profile,
    /// Continue the run in the run directory (its config.toml and data source are reused).
    #[arg(long, global = true)]
    pub resume: bool,
    /// Seed of weight initialisation, shuffling and dropout.
    #[arg(long, default_value_t = 0, global = true)]
    pub seed: u64,
    /// Comma-separated test sequences: their first two chunks are test data (paper protocol).
    #[arg(long, value_delimiter = ',', conflicts_with = "split", global = true)]
    pub test_sequences: Option<Vec<String>>,
    /// Split file (TOML, see icd-data's split module).
    #[arg(long, global = true)]
    pub split: Option<PathBuf>,
    /// Backend among those compiled in (default: flex, the faster one).
    #[arg(long, global = true)]
    pub backend: Option<String>,
    /// A TrainConfig TOML file (e.g. a run's config.toml, edited) instead of a profile.
    #[arg(long, conflicts_with = "profile", global = true)]
    pub config: Option<PathBuf>,
    /// A ground-truth alignment TOML (`icd-data mounting --write FILE`: the IMU's rotation in
    /// the ground truth's body frame and per-sequence clock offsets), stored in the run's
    /// config.toml (`windows.gt_alignment`).
    #[arg(long, global = true)]
    pub gt_alignment: Option<PathBuf>,
    /// Opt-in repairs of damaged real logs (each listed in data_source.json).
    #[command(flatten)]
    pub read: ReadArgs,
}

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Timed training steps per backend (after 3 warm-up steps).
    #[arg(long, default_value_t = 20)]
    pub steps: usize,
    /// Instead: training-step time and batch-1 inference of the paper and body formulations
    /// (each gravity input), interleaved.
    #[arg(long)]
    pub formulations: bool,
}

fn backends(arg: &Option<String>) -> anyhow::Result<Vec<BackendKind>> {
    match arg {
        Some(name) => {
            let b: BackendKind = name.parse()?;
            b.device()?;
            Ok(vec![b])
        }
        None => Ok(BackendKind::compiled()),
    }
}

/// Parses `args` and runs the command.
pub fn run<I, T>(args: I) -> anyhow::Result<()>
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = Cli::parse_from(args);
    match cli.command {
        Some(Command::Bench(b)) => run_bench(&cli.train, &b),
        None => cli.train.request().run().map(|_| ()),
    }
}

fn run_bench(args: &TrainArgs, b: &BenchArgs) -> anyhow::Result<()> {
    if b.formulations {
        for backend in backends(&args.backend)? {
            print!("{}", bench::formulations(backend, b.steps.max(1), 200)?);
        }
        return Ok(());
    }
    let settings = BenchSettings {
        steps: b.steps.max(1),
        ..BenchSettings::default()
    };
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "unset (all cores)".into());
    println!(
        "icd-train bench: batch {}, T = {}, default network, full loss (phase 2), {} timed steps after {} warm-up; RAYON_NUM_THREADS {threads}; {} CPUs",
        settings.batch,
        settings.samples,
        settings.steps,
        settings.warmup_steps,
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    );
    for backend in backends(&args.backend)? {
        let r =
            bench::run(backend, &settings).with_context(|| format!("benchmark on {backend}"))?;
        println!("{}", r.report(&settings));
    }
    Ok(())
}

impl TrainArgs {
    /// The typed request these flags describe (what [`run`] trains without a subcommand).
    pub fn request(&self) -> TrainRequest {
        TrainRequest {
            data: self.data.clone(),
            out: self.out.clone(),
            profile: self.profile,
            resume: self.resume,
            seed: self.seed,
            test_sequences: self.test_sequences.clone(),
            split: self.split.clone(),
            backend: self.backend.clone(),
            config: self.config.clone(),
            gt_alignment: self.gt_alignment.clone(),
            read: self.read.options(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_become_the_typed_request() {
        let cli = Cli::parse_from(["icd-train"]);
        assert_eq!(cli.train.request(), TrainRequest::default());

        let cli = Cli::parse_from([
            "icd-train",
            "--data",
            "d",
            "--out",
            "o",
            "--profile",
            "body-quick",
            "--seed",
            "3",
            "--test-sequences",
            "a,b",
            "--drop-nonincreasing-samples",
        ]);
        let r = cli.train.request();
        assert_eq!(r.data, Some(PathBuf::from("d")));
        assert_eq!(r.out, Some(PathBuf::from("o")));
        assert_eq!(r.profile, Profile::BodyQuick);
        assert_eq!(r.seed, 3);
        assert_eq!(r.test_sequences, Some(vec!["a".into(), "b".into()]));
        assert!(r.read.drop_nonincreasing_samples && !r.read.clean_spreadsheet_damage);
        assert!(!r.resume && r.config.is_none() && r.backend.is_none());
    }
}
