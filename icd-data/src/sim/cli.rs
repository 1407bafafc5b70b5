//! `icd-data synth`, `identify-drag` and `identify-laps`: arguments and entry points.

use super::identify::{
    DragIdentification, DragIdentificationConfig, LapConfig, LapIdentification, LapSpread,
    LinearFit, SIDESLIP_MIN_SPEED_M_S, SequenceSignature, Sideslip, identify_drag, identify_laps,
    simulated_drag_signature,
};
use super::spline::SplineConfig;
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
    /// `--blackout` with `START < 0`, `END <= START` or a non-finite number.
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
    use crate::interval::{IntervalError, parse_seconds_interval};
    let arg = s.to_string();
    parse_seconds_interval(s).map_err(|e| match e {
        IntervalError::Format => SynthCliError::BlackoutFormat { arg },
        IntervalError::Number { which, source } => {
            SynthCliError::BlackoutNumber { arg, which, source }
        }
        IntervalError::Range => SynthCliError::BlackoutRange { arg },
    })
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

/// Arguments of `icd-data identify-drag`.
#[derive(Debug, Clone, clap::Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["trajectories", "data"])))]
pub struct IdentifyDragArgs {
    /// Directory of `<sequence>/groundtruth.txt` files (e.g. ../shared/data/uzh-fpv-gt): fit
    /// the specific force implied by the real ground truth.
    #[arg(long)]
    pub trajectories: Option<PathBuf>,
    /// A simulated dataset: measure its accelerometer (21-sample mean minus the true bias) on
    /// the true body velocity, per sequence (`--sequences` does not apply).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Only these sequences (comma-separated names).
    #[arg(long, value_delimiter = ',')]
    pub sequences: Option<Vec<String>>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Worker threads (default: available cores).
    #[arg(long)]
    pub jobs: Option<usize>,
}

/// Arguments of `icd-data identify-laps`.
#[derive(Debug, Clone, clap::Args)]
pub struct IdentifyLapsArgs {
    /// Directory of `<sequence>/groundtruth.txt` files (e.g. ../shared/data/uzh-fpv-gt).
    #[arg(long)]
    pub trajectories: PathBuf,
    /// Only these sequences (comma-separated names).
    #[arg(long, value_delimiter = ',')]
    pub sequences: Option<Vec<String>>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Worker threads (default: available cores).
    #[arg(long)]
    pub jobs: Option<usize>,
}

fn jobs_or_cores(jobs: Option<usize>) -> usize {
    jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()))
}

/// The text form of a drag identification.
pub fn render_drag(r: &DragIdentification) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "rotor drag from {} (real ground truth; body specific force Rᵀ(a + g e_z) on body velocity, least squares per axis)",
        r.source.display()
    );
    let _ = writeln!(
        s,
        "{:<20} {:>7}  {:>7} {:>6} {:>6}  {:>7} {:>6} {:>6}  {:>7} {:>6}",
        "sequence", "span s", "d_x 1/s", "corr", "R²", "d_y 1/s", "corr", "R²", "z slope", "corr"
    );
    let row = |s: &mut String, name: &str, span: f64, a: &[LinearFit; 3]| {
        let _ = writeln!(
            s,
            "{:<20} {:>7.1}  {:>7.3} {:>6.2} {:>6.2}  {:>7.3} {:>6.2} {:>6.2}  {:>7.3} {:>6.2}",
            name,
            span,
            -a[0].slope,
            a[0].corr,
            a[0].r2,
            -a[1].slope,
            a[1].corr,
            a[1].r2,
            a[2].slope,
            a[2].corr
        );
    };
    for q in &r.sequences {
        row(&mut s, &q.name, q.duration_s, &q.axes);
    }
    for e in &r.by_environment {
        let name = format!("{:?} (pooled)", e.environment).to_lowercase();
        row(&mut s, &name, e.duration_s, &e.axes);
    }
    let total: f64 = r.sequences.iter().map(|q| q.duration_s).sum();
    row(&mut s, "all (pooled)", total, &r.overall);
    for (axis, sp) in ["d_x", "d_y"].iter().zip(&r.spread) {
        let _ = writeln!(
            s,
            "per-sequence {axis}: mean {:.3}, std {:.3}, min {:.3} ({}), max {:.3} ({}) 1/s",
            sp.mean_1_s, sp.std_1_s, sp.min_1_s, sp.min_sequence, sp.max_1_s, sp.max_sequence
        );
    }
    let _ = writeln!(
        s,
        "identified D = diag({:.3}, {:.3}, {:.3}) 1/s (overall fit; d_z = 0: not identifiable, the collective thrust along z is unknown — the z column is the thrust's correlation with v_z, not drag)",
        r.drag_1_s[0], r.drag_1_s[1], r.drag_1_s[2]
    );
    s
}

/// The text form of a lap identification.
pub fn render_laps(r: &LapIdentification) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "successive-lap spread at matched phase from {} (real ground truth)",
        r.source.display()
    );
    let _ = writeln!(
        s,
        "{:<20} {:>6} {:>6} {:>5} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6}  slip mean°/std°, lead s (corr)",
        "sequence",
        "span s",
        "lap s",
        "match",
        "rms m",
        "med m",
        "hor m",
        "ver m",
        "dv m/s",
        "dv/v"
    );
    let slip = |q: &Option<Sideslip>| {
        q.map_or("-".to_string(), |q| {
            format!(
                "{:.0}/{:.0}, {:.2} ({:.2})",
                q.mean_deg, q.std_deg, q.on_course_rate.slope, q.on_course_rate.corr
            )
        })
    };
    let row =
        |s: &mut String, name: &str, span: f64, l: &Option<LapSpread>, q: &Option<Sideslip>| {
            let laps = match l {
                Some(l) => format!(
                    "{:>6.2} {:>4.0}% {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>6.3}",
                    l.lap_time_s,
                    100.0 * l.matched_fraction,
                    l.position_rms_m,
                    l.position_median_m,
                    l.horizontal_rms_m,
                    l.vertical_rms_m,
                    l.speed_diff_rms_m_s,
                    l.relative_speed_diff_rms
                ),
                None => format!("{:<61}", "no repeated lap found"),
            };
            let _ = writeln!(s, "{name:<20} {span:>6.1} {laps}  {}", slip(q));
        };
    for q in &r.sequences {
        row(&mut s, &q.name, q.duration_s, &q.spread, &q.sideslip);
    }
    let total: f64 = r
        .sequences
        .iter()
        .filter(|q| r.pooled_sequences.contains(&q.name))
        .map(|q| q.duration_s)
        .sum();
    row(
        &mut s,
        "lap flights (pooled)",
        total,
        &r.pooled,
        &r.pooled_sideslip,
    );
    let _ = writeln!(
        s,
        "lap flights (≥ {:.0} % of the samples after the first lap matched one lap on): {}",
        100.0 * r.config.min_matched_fraction,
        if r.pooled_sequences.is_empty() {
            "none".to_string()
        } else {
            r.pooled_sequences.join(", ")
        }
    );
    if let Some(p) = &r.pooled {
        let _ = writeln!(
            s,
            "pooled: lap time {:.2} s (relative std {:.3}), mean speed {:.2} m/s",
            p.lap_time_s, p.lap_time_rel_std, p.mean_speed_m_s
        );
    }
    let _ = writeln!(
        s,
        "slip = heading − course where the horizontal speed is at least {SIDESLIP_MIN_SPEED_M_S} m/s; lead = slope of its line on the course rate"
    );
    s
}

/// The text form of a simulated dataset's drag signature.
pub fn render_signature(dir: &std::path::Path, r: &[SequenceSignature]) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "drag signature of {} (SIMULATED data: 21-sample accelerometer mean minus the true bias, on the true body velocity, 100 Hz)",
        dir.display()
    );
    let _ = writeln!(
        s,
        "{:<20} {:>7}  {:>9} {:>6}  {:>9} {:>6}",
        "sequence", "span s", "slope x", "corr", "slope y", "corr"
    );
    for q in r {
        let _ = writeln!(
            s,
            "{:<20} {:>7.1}  {:>9.3} {:>6.2}  {:>9.3} {:>6.2}",
            q.name,
            q.duration_s,
            -q.axes[0].slope,
            q.axes[0].corr,
            -q.axes[1].slope,
            q.axes[1].corr
        );
    }
    let _ = writeln!(
        s,
        "(slope = −(fitted slope) [1/s], the drag coefficient a linear model would read)"
    );
    s
}

/// Runs `icd-data identify-drag`.
pub fn run_identify_drag(args: IdentifyDragArgs) -> Result<(), SynthCliError> {
    let jobs = jobs_or_cores(args.jobs);
    let Some(trajectories) = &args.trajectories else {
        let data = args.data.as_ref().expect("clap requires one source");
        let r = simulated_drag_signature(data, jobs)?;
        if args.json {
            println!(
                "{}",
                serde_json::to_string_pretty(&r).map_err(|e| DataError::Config(e.to_string()))?
            );
        } else {
            print!("{}", render_signature(data, &r));
        }
        return Ok(());
    };
    let r = identify_drag(
        trajectories,
        args.sequences.as_deref(),
        &DragIdentificationConfig::default(),
        jobs,
    )?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&r).map_err(|e| DataError::Config(e.to_string()))?
        );
    } else {
        print!("{}", render_drag(&r));
    }
    Ok(())
}

/// Runs `icd-data identify-laps`.
pub fn run_identify_laps(args: IdentifyLapsArgs) -> Result<(), SynthCliError> {
    let r = identify_laps(
        &args.trajectories,
        args.sequences.as_deref(),
        &LapConfig::default(),
        &SplineConfig::default(),
        jobs_or_cores(args.jobs),
    )?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&r).map_err(|e| DataError::Config(e.to_string()))?
        );
    } else {
        print!("{}", render_laps(&r));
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

/// Arguments of `icd-data render`.
#[derive(Debug, Clone, clap::Args)]
pub struct RenderArgs {
    /// A simulated dataset (sequence directories with sim.json, as `synth --out` wrote), or
    /// one simulated sequence directory.
    #[arg(long)]
    pub data: PathBuf,
    /// Only these sequences (comma-separated names).
    #[arg(long, value_delimiter = ',')]
    pub sequences: Option<Vec<String>>,
    /// Texture seed (default: the `--config` file's `seed`, else each sequence's sim.json seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// TOML file with renderer settings (any subset of render.json's `config` object).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Worker threads rendering frames (default: available cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Exposure time \[ms\]: motion blur over the exposure along the true trajectory; 0 = one
    /// instant, no blur (overrides the config file's `exposure.exposure_s`; default: the
    /// simulator's exposure for the sequence's environment in sim.json, 8 ms indoors, 2 ms
    /// outdoors).
    #[arg(long)]
    pub exposure_ms: Option<f64>,
    /// No pixel noise (default: the DAVIS346 APS pixel's shot and read noise).
    #[arg(long)]
    pub no_pixel_noise: bool,
    /// The idealised render: one instant per frame and no noise (`--exposure-ms 0
    /// --no-pixel-noise`).
    #[arg(long, conflicts_with_all = ["exposure_ms", "no_pixel_noise"])]
    pub ideal: bool,
}

/// The simulated sequence directories `--data` names, sorted, filtered by `--sequences`.
fn render_targets(args: &RenderArgs) -> Result<Vec<PathBuf>, DataError> {
    let data = &args.data;
    let mut found: Vec<(String, PathBuf)> = Vec::new();
    if data.join("sim.json").is_file() {
        let name = data
            .canonicalize()
            .ok()
            .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_default();
        found.push((name, data.clone()));
    } else {
        let entries = std::fs::read_dir(data).map_err(|e| DataError::io(data, e))?;
        for e in entries {
            let e = e.map_err(|e| DataError::io(data, e))?;
            if e.path().join("sim.json").is_file() {
                found.push((e.file_name().to_string_lossy().into_owned(), e.path()));
            }
        }
        found.sort();
    }
    if found.is_empty() {
        return Err(DataError::Layout {
            path: data.clone(),
            message: "holds no simulated sequence (no sim.json in it or its sub-directories)"
                .into(),
        });
    }
    if let Some(wanted) = &args.sequences {
        for w in wanted {
            if !found.iter().any(|(n, _)| n == w) {
                let names: Vec<&str> = found.iter().map(|(n, _)| n.as_str()).collect();
                return Err(DataError::Layout {
                    path: data.clone(),
                    message: format!("no simulated sequence {w:?}; found: {}", names.join(", ")),
                });
            }
        }
        found.retain(|(n, _)| wanted.contains(n));
    }
    Ok(found.into_iter().map(|(_, p)| p).collect())
}

/// The `seed` of a sequence's sim.json, if it has one.
fn sim_json_seed(dir: &std::path::Path) -> Option<u64> {
    let text = std::fs::read_to_string(dir.join("sim.json")).ok()?;
    serde_json::from_str::<serde_json::Value>(&text)
        .ok()?
        .get("seed")?
        .as_u64()
}

/// Runs `icd-data render`: renders the camera images of each simulated sequence.
pub fn run_render(args: RenderArgs) -> Result<(), DataError> {
    use super::render::{RenderConfig, render_sequence_images};
    let (config, config_sets_seed) = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| DataError::io(p, e))?;
            let bad = |e: toml::de::Error| {
                DataError::Config(format!("{}: invalid renderer config: {e}", p.display()))
            };
            let table: toml::Table = toml::from_str(&text).map_err(bad)?;
            let sets_seed = table.contains_key("seed");
            (
                toml::from_str::<RenderConfig>(&text).map_err(bad)?,
                sets_seed,
            )
        }
        None => (RenderConfig::default(), false),
    };
    let mut config = config;
    if let Some(ms) = args.exposure_ms {
        config.exposure.exposure_s = Some(ms * 1e-3);
    }
    if args.no_pixel_noise {
        config.exposure.noise = None;
    }
    if args.ideal {
        config.exposure.exposure_s = Some(0.0);
        config.exposure.noise = None;
    }
    config.validate()?;
    let targets = render_targets(&args)?;
    let jobs = jobs_or_cores(args.jobs);
    let started = std::time::Instant::now();
    let mut total_frames = 0usize;
    for (k, dir) in targets.iter().enumerate() {
        let mut cfg = config.clone();
        cfg.seed = match args.seed {
            Some(s) => s,
            None if config_sets_seed => config.seed,
            None => sim_json_seed(dir).unwrap_or(config.seed),
        };
        let bar = indicatif::ProgressBar::new(0);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:40}] {pos}/{len} frames, {per_sec}, eta {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar.set_prefix(format!(
            "render [{}/{}] {}",
            k + 1,
            targets.len(),
            dir.display()
        ));
        let progress = |done: usize, total: usize| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        };
        let summary = render_sequence_images(dir, &cfg, jobs, &progress);
        bar.finish_and_clear();
        let s = summary?;
        total_frames += s.frames;
        eprintln!(
            "render [{}/{}] {}: {} SIMULATED frames (texture seed {}) in {:.1} s + {:.1} s for the room; {:.1} ms render + {:.1} ms PNG write per frame on one core, {} threads{}{}",
            k + 1,
            targets.len(),
            s.name,
            s.frames,
            s.texture_seed,
            s.frames_s,
            s.scene_s,
            s.render_ms_per_frame,
            s.write_ms_per_frame,
            s.jobs,
            if s.frames_outside_groundtruth > 0 {
                format!(
                    "; {} frames outside the ground truth (rendered at its nearest end)",
                    s.frames_outside_groundtruth
                )
            } else {
                String::new()
            },
            if s.frames_outside_room > 0 {
                format!(
                    "; {} frames with the camera outside the room (mid-grey)",
                    s.frames_outside_room
                )
            } else {
                String::new()
            }
        );
    }
    eprintln!(
        "render: {} sequences, {total_frames} frames in {:.1} s",
        targets.len(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
