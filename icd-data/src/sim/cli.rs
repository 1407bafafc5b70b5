//! `icd-data synth` arguments and entry point.

use super::synth::{DEFAULT_SEED, SimConfig, SynthOptions, TrajectorySource, synthesize};
use crate::error::DataError;
use std::path::PathBuf;

/// What can go wrong in `icd-data synth` before and around [`synthesize`].
///
/// Each variant's message is the context the command line prints first; the cause (parse,
/// I/O, TOML or data error) is its [`source`](std::error::Error::source), so a caller that
/// prints the whole chain (the binary does, through `anyhow`'s `{:#}`) shows file, line and
/// problem: e.g. `synth into out/: out/indoor_forward_5/imu.txt: Permission denied`.
#[derive(Debug, thiserror::Error)]
pub enum SynthCliError {
    /// `--blackout` without a `:`.
    #[error("--blackout {arg:?}: expected START:END")]
    BlackoutFormat { arg: String },
    /// `--blackout` with a start or end that is not a number.
    #[error("--blackout {arg:?}: bad {which}")]
    BlackoutNumber {
        arg: String,
        /// `start` or `end`.
        which: &'static str,
        #[source]
        source: std::num::ParseFloatError,
    },
    /// `--blackout` with `START < 0` or `END <= START`.
    #[error("--blackout {arg:?}: need 0 <= START < END")]
    BlackoutRange { arg: String },
    /// The `--config` file could not be read.
    #[error("reading {}", path.display())]
    ReadConfig {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The `--config` file is not a valid simulator configuration (its TOML error gives the
    /// line and column).
    #[error("{}: invalid simulator config", path.display())]
    ParseConfig {
        path: PathBuf,
        #[source]
        source: toml::de::Error,
    },
    /// `--trajectories` is neither `builtin` nor a directory.
    #[error("--trajectories {}: not `builtin` and not a directory", path.display())]
    Trajectories { path: PathBuf },
    /// Simulating or writing the dataset failed.
    #[error("synth into {}", out.display())]
    Synth {
        out: PathBuf,
        #[source]
        source: DataError,
    },
    /// An inconsistent option (e.g. a negative `--degradation`).
    #[error(transparent)]
    Data(#[from] DataError),
}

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

fn parse_blackout(s: &str) -> Result<(f64, f64), SynthCliError> {
    let (a, b) = s
        .split_once(':')
        .ok_or_else(|| SynthCliError::BlackoutFormat { arg: s.to_string() })?;
    let number = |x: &str, which| {
        x.trim()
            .parse::<f64>()
            .map_err(|source| SynthCliError::BlackoutNumber {
                arg: s.to_string(),
                which,
                source,
            })
    };
    let (a, b) = (number(a, "start")?, number(b, "end")?);
    if !(b > a && a >= 0.0) {
        return Err(SynthCliError::BlackoutRange { arg: s.to_string() });
    }
    Ok((a, b))
}

/// Runs `icd-data synth`.
pub fn run(args: SynthArgs) -> Result<(), SynthCliError> {
    let mut config = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|source| SynthCliError::ReadConfig {
                path: p.clone(),
                source,
            })?;
            toml::from_str::<SimConfig>(&text).map_err(|source| SynthCliError::ParseConfig {
                path: p.clone(),
                source,
            })?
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
            return Err(SynthCliError::Trajectories { path: dir });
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
    let summary = synthesize(&args.out, &opts).map_err(|source| SynthCliError::Synth {
        out: args.out.clone(),
        source,
    })?;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The message and cause chain, as the binary prints it (`anyhow`'s `{:#}`).
    fn chain(e: &dyn std::error::Error) -> String {
        let mut s = e.to_string();
        let mut cur = e.source();
        while let Some(c) = cur {
            s.push_str(": ");
            s.push_str(&c.to_string());
            cur = c.source();
        }
        s
    }

    #[test]
    fn blackouts_parse_or_name_the_argument_and_the_fault() {
        assert_eq!(parse_blackout(" 1.5 : 2").unwrap(), (1.5, 2.0));
        assert_eq!(parse_blackout("0:0.25").unwrap(), (0.0, 0.25));
        let cases = [
            ("12", "--blackout \"12\": expected START:END"),
            (
                "x:2",
                "--blackout \"x:2\": bad start: invalid float literal",
            ),
            ("1:y", "--blackout \"1:y\": bad end: invalid float literal"),
            ("5:2", "--blackout \"5:2\": need 0 <= START < END"),
            ("2:2", "--blackout \"2:2\": need 0 <= START < END"),
            ("-1:2", "--blackout \"-1:2\": need 0 <= START < END"),
        ];
        for (arg, want) in cases {
            let e = parse_blackout(arg).unwrap_err();
            assert_eq!(chain(&e), want);
        }
    }

    #[test]
    fn config_errors_name_the_file_and_keep_the_toml_position() {
        let dir = std::env::temp_dir().join(format!("icd-synth-cli-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let args = |config: PathBuf| SynthArgs {
            out: dir.join("out"),
            trajectories: "builtin".into(),
            seed: 1,
            ideal: false,
            config: Some(config),
            sequences: None,
            blackouts: vec![],
            degradation: 1.0,
            jobs: Some(1),
        };
        let missing = dir.join("missing.toml");
        let e = run(args(missing.clone())).unwrap_err();
        assert!(matches!(&e, SynthCliError::ReadConfig { path, .. } if *path == missing));
        assert!(
            chain(&e).starts_with(&format!("reading {}: ", missing.display())),
            "{}",
            chain(&e)
        );
        let bad = dir.join("bad.toml");
        std::fs::write(&bad, "[camera]\nrate = 20.0\n").unwrap();
        let e = chain(&run(args(bad.clone())).unwrap_err());
        assert!(
            e.starts_with(&format!("{}: invalid simulator config: ", bad.display()))
                && e.contains("line 2")
                && e.contains("unknown field `rate`"),
            "{e}"
        );
        assert!(!dir.join("out").exists());
        std::fs::remove_dir_all(dir).unwrap();
    }
}
