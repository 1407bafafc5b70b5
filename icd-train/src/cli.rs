//! The `icd-train` command line (the binary's `main` only calls [`run`]).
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
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{Args, Parser, Subcommand};
use icd_data::dataset::{ReadArgs, ReadOptions};
use icd_data::formats::{Problem, write_atomic};
use icd_model::BackendKind;
use serde::{Deserialize, Serialize};

use crate::bench::{self, BenchSettings};
use crate::config::{Profile, TrainConfig};
use crate::dataset::{self, SplitChoice};
use crate::progress::ProgressMode;
use crate::trainer::{self, CONFIG_FILE, TrainOptions};

/// Where the embedded default dataset lives, relative to the current directory.
pub const DEFAULT_DATA_DIR: &str = "datasets/builtin-sim";
/// Records which data a run was trained on, so `--resume` can find it again.
pub const DATA_SOURCE_FILE: &str = "data_source.json";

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
    /// Run directory. Default: runs/<profile>-seed<seed>/.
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

/// Dataset path and split of a run (`data_source.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct DataSource {
    data: PathBuf,
    test_sequences: Option<Vec<String>>,
    split: Option<PathBuf>,
    /// Reader options (all `false`: strict); absent in runs made before they existed.
    #[serde(default)]
    read_options: ReadOptions,
    /// The repairs those options made (file, line, what), so a run says what was changed.
    #[serde(default)]
    repairs: Vec<Problem>,
}

impl DataSource {
    fn split_choice(&self) -> SplitChoice {
        match (&self.test_sequences, &self.split) {
            (Some(t), _) => SplitChoice::TestSequences(t.clone()),
            (None, Some(f)) => SplitChoice::File(f.clone()),
            (None, None) => SplitChoice::Default,
        }
    }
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
        None => run_train(&cli.train),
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

/// Makes the embedded default dataset if it is absent.
fn ensure_default_dataset(dir: &Path) -> anyhow::Result<()> {
    if dir.is_dir() {
        return Ok(());
    }
    eprintln!(
        "default dataset {} is absent: simulating it (16 sequences, 1 kHz IMU; SIMULATED data)",
        dir.display()
    );
    crate::default_data::synthesize(dir)
        .with_context(|| format!("making the embedded default dataset in {}", dir.display()))
}

fn run_train(args: &TrainArgs) -> anyhow::Result<()> {
    let backend = match &args.backend {
        Some(name) => {
            let b: BackendKind = name.parse()?;
            b.device()?;
            b
        }
        None => BackendKind::default_compiled()?,
    };
    let (config, run_dir) = if let Some(path) = &args.config {
        let cfg = TrainConfig::from_toml_file(path)?;
        let dir = args.out.clone().unwrap_or_else(|| {
            PathBuf::from(format!("runs/{}-seed{}", cfg.profile.name(), cfg.seed))
        });
        (cfg, dir)
    } else {
        let dir = args.out.clone().unwrap_or_else(|| {
            PathBuf::from(format!("runs/{}-seed{}", args.profile.name(), args.seed))
        });
        (TrainConfig::profile(args.profile, args.seed), dir)
    };
    let config = match &args.gt_alignment {
        Some(path) if !args.resume => {
            let a = icd_data::mounting::GroundTruthAlignment::from_toml_file(path).with_context(
                || format!("reading the ground-truth alignment {}", path.display()),
            )?;
            let mut c = config;
            c.windows.gt_alignment = Some(a);
            c
        }
        Some(_) => {
            bail!("--gt-alignment with --resume: the run's config.toml already holds its alignment")
        }
        None => config,
    };
    let (config, mut source) = if args.resume {
        let cfg_path = run_dir.join(CONFIG_FILE);
        if !cfg_path.is_file() {
            bail!(
                "--resume: {} has no {CONFIG_FILE}; nothing to resume (train without --resume first)",
                run_dir.display()
            );
        }
        let saved = TrainConfig::from_toml_file(&cfg_path)?;
        let src_path = run_dir.join(DATA_SOURCE_FILE);
        let saved_src: Option<DataSource> = std::fs::read_to_string(&src_path)
            .ok()
            .map(|t| {
                serde_json::from_str(&t)
                    .with_context(|| format!("{} is malformed", src_path.display()))
            })
            .transpose()?;
        let source = match (&args.data, saved_src) {
            (Some(d), _) => DataSource {
                data: d.clone(),
                test_sequences: args.test_sequences.clone(),
                split: args.split.clone(),
                read_options: args.read.options(),
                repairs: Vec::new(),
            },
            (None, Some(s)) => s,
            (None, None) => DataSource {
                data: DEFAULT_DATA_DIR.into(),
                test_sequences: None,
                split: None,
                read_options: args.read.options(),
                repairs: Vec::new(),
            },
        };
        (saved, source)
    } else {
        let data = args
            .data
            .clone()
            .unwrap_or_else(|| PathBuf::from(DEFAULT_DATA_DIR));
        (
            config,
            DataSource {
                data,
                test_sequences: args.test_sequences.clone(),
                split: args.split.clone(),
                read_options: args.read.options(),
                repairs: Vec::new(),
            },
        )
    };
    if args.data.is_none() && source.data == Path::new(DEFAULT_DATA_DIR) {
        ensure_default_dataset(&source.data)?;
    }
    eprintln!("loading {} ...", source.data.display());
    let (data, repairs) = dataset::load_with(
        &source.data,
        &source.read_options,
        &source.split_choice(),
        &config,
    )
    .with_context(|| format!("loading the dataset {}", source.data.display()))?;
    for r in &repairs {
        eprintln!("repaired: {r}");
    }
    source.repairs = repairs;
    eprintln!(
        "{}\nprofile {} (seed {}), {} epochs, batch {}, backend {backend}; run directory {}",
        data.description,
        config.profile.name(),
        config.seed,
        config.epochs,
        config.batch_size,
        run_dir.display()
    );
    if !args.resume {
        std::fs::create_dir_all(&run_dir)
            .with_context(|| format!("creating {}", run_dir.display()))?;
        if !run_dir.join("checkpoints").exists() {
            let json = serde_json::to_vec_pretty(&source)?;
            write_atomic(&run_dir.join(DATA_SOURCE_FILE), &json)?;
        }
    }
    let opts = TrainOptions {
        backend,
        resume: args.resume,
        progress: ProgressMode::Auto,
        stop_after_epoch: None,
    };
    let out = trainer::train(&config, &data, &run_dir, &opts)?;
    println!("run directory: {}", out.run_dir.display());
    if let Some(export) = &out.export_dir {
        println!(
            "exported weights: {} (selected epoch {})",
            export.display(),
            out.best_epoch.unwrap_or(out.epochs_trained)
        );
    }
    match &out.test {
        Some(t) => {
            println!(
                "test windows: {}; displacement MAE per window x/y/z = {:.4} / {:.4} / {:.4} m (3-D {:.4} m; predicting zero: {:.4} / {:.4} / {:.4} m, 3-D {:.4} m)",
                t.windows,
                t.mae_m[0],
                t.mae_m[1],
                t.mae_m[2],
                t.mae_3d_m,
                t.zero_mae_m[0],
                t.zero_mae_m[1],
                t.zero_mae_m[2],
                t.zero_mae_3d_m
            );
            println!(
                "mean predicted sigma x/y/z = {:.4} / {:.4} / {:.4} m",
                t.mean_sigma_m[0], t.mean_sigma_m[1], t.mean_sigma_m[2]
            );
            for (name, u) in [
                ("raw", &t.uncertainty_raw),
                ("calibrated", &t.uncertainty_calibrated),
            ] {
                if let Some(u) = u {
                    println!(
                        "{name} sigma: ±1σ coverage {:.0} / {:.0} / {:.0} %, ±2σ {:.0} / {:.0} / {:.0} %, mean d² {:.2}, NLL {:.3}",
                        100.0 * u.coverage_1sigma[0],
                        100.0 * u.coverage_1sigma[1],
                        100.0 * u.coverage_1sigma[2],
                        100.0 * u.coverage_2sigma[0],
                        100.0 * u.coverage_2sigma[1],
                        100.0 * u.coverage_2sigma[2],
                        u.mean_d2,
                        u.nll
                    );
                }
            }
        }
        None => println!("no test windows in this split"),
    }
    Ok(())
}
