//! A training run as a typed library call: [`TrainRequest`] holds what the `icd-train`
//! command line says (dataset, run directory, profile or config file, seed, split, backend,
//! reader repairs, resume), and [`TrainRequest::run`] does what the binary does with it — the
//! same files (`config.toml`, `data_source.json`, checkpoints, `metrics.csv`, export,
//! `summary.json`) and the same lines on stderr and stdout.
//!
//! Owns the resolution of a request into a configuration, a run directory and a data source
//! (`data_source.json`, which `--resume` reads back), and the result lines on stdout. It must
//! not parse arguments (that is [`crate::cli`]) or contain the training loop
//! ([`crate::trainer`]).

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use icd_data::dataset::ReadOptions;
use icd_data::formats::{Problem, write_atomic};
use icd_model::BackendKind;
use serde::{Deserialize, Serialize};

use crate::config::{Profile, TrainConfig};
use crate::dataset::{self, SplitChoice};
use crate::progress::ProgressMode;
use crate::trainer::{self, CONFIG_FILE, TrainOptions, TrainOutcome};

/// Where the embedded default dataset lives, relative to the current directory.
pub const DEFAULT_DATA_DIR: &str = "datasets/builtin-sim";
/// Records which data a run was trained on, so `--resume` can find it again.
pub const DATA_SOURCE_FILE: &str = "data_source.json";

/// One training run, as the command line describes it (see `icd-train --help` for each
/// field's flag). [`Default`] is the command line without arguments.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainRequest {
    /// Dataset directory; `None`: the embedded simulated dataset in [`DEFAULT_DATA_DIR`]
    /// (made if absent), or on resume the run's `data_source.json`.
    pub data: Option<PathBuf>,
    /// Run directory; `None`: `runs/<profile>-seed<seed>/`.
    pub out: Option<PathBuf>,
    /// Training profile (ignored when `config` is given).
    pub profile: Profile,
    /// Continue the run in the run directory (its config.toml and data source are reused).
    pub resume: bool,
    /// Seed of weight initialisation, shuffling and dropout (ignored when `config` is given).
    pub seed: u64,
    /// Test sequences (their first two chunks are test data); takes precedence over `split`.
    pub test_sequences: Option<Vec<String>>,
    /// Split file (TOML, see icd-data's split module).
    pub split: Option<PathBuf>,
    /// Backend name; `None`: the default compiled backend.
    pub backend: Option<String>,
    /// A TrainConfig TOML file instead of `profile` and `seed`.
    pub config: Option<PathBuf>,
    /// A ground-truth alignment TOML stored in the run's config.toml (not with `resume`).
    pub gt_alignment: Option<PathBuf>,
    /// Opt-in repairs of damaged real logs (each listed in data_source.json).
    pub read: ReadOptions,
}

impl Default for TrainRequest {
    fn default() -> Self {
        Self {
            data: None,
            out: None,
            profile: Profile::Paper,
            resume: false,
            seed: 0,
            test_sequences: None,
            split: None,
            backend: None,
            config: None,
            gt_alignment: None,
            read: ReadOptions::default(),
        }
    }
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

/// The split `run_dir` was trained with, as its `data_source.json` records it (named test
/// sequences, a split file, or the default); `None` when the run has no `data_source.json`.
pub fn recorded_split(run_dir: &Path) -> anyhow::Result<Option<SplitChoice>> {
    let path = run_dir.join(DATA_SOURCE_FILE);
    if !path.is_file() {
        return Ok(None);
    }
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let source: DataSource =
        serde_json::from_str(&text).with_context(|| format!("{} is malformed", path.display()))?;
    Ok(Some(source.split_choice()))
}

impl TrainRequest {
    /// The request's own data source (dataset, split and reader options; no repairs yet).
    fn data_source(&self, data: PathBuf) -> DataSource {
        DataSource {
            data,
            test_sequences: self.test_sequences.clone(),
            split: self.split.clone(),
            read_options: self.read,
            repairs: Vec::new(),
        }
    }

    /// The backend to train on: the named one (checked to be usable) or the default.
    fn backend(&self) -> anyhow::Result<BackendKind> {
        Ok(match &self.backend {
            Some(name) => {
                let b: BackendKind = name.parse()?;
                b.device()?;
                b
            }
            None => BackendKind::default_compiled()?,
        })
    }

    /// The configuration of this call (config file or profile, plus the ground-truth
    /// alignment) and the run directory.
    fn config_and_run_dir(&self) -> anyhow::Result<(TrainConfig, PathBuf)> {
        let (config, run_dir) = if let Some(path) = &self.config {
            let cfg = TrainConfig::from_toml_file(path)?;
            let dir = self.out.clone().unwrap_or_else(|| {
                PathBuf::from(format!("runs/{}-seed{}", cfg.profile.name(), cfg.seed))
            });
            (cfg, dir)
        } else {
            let dir = self.out.clone().unwrap_or_else(|| {
                PathBuf::from(format!("runs/{}-seed{}", self.profile.name(), self.seed))
            });
            (TrainConfig::profile(self.profile, self.seed), dir)
        };
        let config = match &self.gt_alignment {
            Some(path) if !self.resume => {
                let a = icd_data::mounting::GroundTruthAlignment::from_toml_file(path)
                    .with_context(|| {
                        format!("reading the ground-truth alignment {}", path.display())
                    })?;
                let mut c = config;
                c.windows.gt_alignment = Some(a);
                c
            }
            Some(_) => {
                bail!(
                    "--gt-alignment with --resume: the run's config.toml already holds its alignment"
                )
            }
            None => config,
        };
        Ok((config, run_dir))
    }

    /// On resume: the saved configuration and data source of `run_dir` (an explicit `data`
    /// replaces the saved source). Otherwise `config` and this request's source.
    fn resolve_source(
        &self,
        config: TrainConfig,
        run_dir: &Path,
    ) -> anyhow::Result<(TrainConfig, DataSource)> {
        if !self.resume {
            let data = self
                .data
                .clone()
                .unwrap_or_else(|| PathBuf::from(DEFAULT_DATA_DIR));
            return Ok((config, self.data_source(data)));
        }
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
        let source = match (&self.data, saved_src) {
            (Some(d), _) => self.data_source(d.clone()),
            (None, Some(s)) => s,
            (None, None) => DataSource {
                data: DEFAULT_DATA_DIR.into(),
                test_sequences: None,
                split: None,
                read_options: self.read,
                repairs: Vec::new(),
            },
        };
        Ok((saved, source))
    }

    /// Runs the training the request describes, as the `icd-train` binary does: progress on
    /// stderr, `data_source.json` written before the first epoch of a new run, and the result
    /// lines ([`print_outcome`]) on stdout.
    pub fn run(&self) -> anyhow::Result<TrainOutcome> {
        let backend = self.backend()?;
        let (config, run_dir) = self.config_and_run_dir()?;
        let (config, mut source) = self.resolve_source(config, &run_dir)?;
        if self.data.is_none() && source.data == Path::new(DEFAULT_DATA_DIR) {
            ensure_default_dataset(&source.data)?;
        }
        eprintln!("loading {} ...", source.data.display());
        let (data, findings) = dataset::load_with(
            &source.data,
            &source.read_options,
            &source.split_choice(),
            &config,
        )
        .with_context(|| format!("loading the dataset {}", source.data.display()))?;
        for r in &findings.repairs {
            eprintln!("repaired: {r}");
        }
        for w in &findings.gap_warnings {
            eprintln!("{w}");
        }
        source.repairs = findings.repairs;
        eprintln!(
            "{}\nprofile {} (seed {}), {} epochs, batch {}, backend {backend}; run directory {}",
            data.description,
            config.profile.name(),
            config.seed,
            config.epochs,
            config.batch_size,
            run_dir.display()
        );
        if !self.resume {
            std::fs::create_dir_all(&run_dir)
                .with_context(|| format!("creating {}", run_dir.display()))?;
            if !run_dir.join("checkpoints").exists() {
                let json = serde_json::to_vec_pretty(&source)?;
                write_atomic(&run_dir.join(DATA_SOURCE_FILE), &json)?;
            }
        }
        let opts = TrainOptions {
            backend,
            resume: self.resume,
            progress: ProgressMode::Auto,
            stop_after_epoch: None,
        };
        let out = trainer::train(&config, &data, &run_dir, &opts)?;
        print_outcome(&out);
        Ok(out)
    }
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

/// The result lines of a run on stdout: run directory, exported weights, test accuracy and
/// raw / calibrated uncertainty.
pub fn print_outcome(out: &TrainOutcome) {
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
}
