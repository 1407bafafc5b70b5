//! A whole `icd-data synth` run: the sequences to simulate (built-in laps or ground-truth
//! files), the worker threads, the staging directory that makes the output appear all at once,
//! and the dataset's `normalization.json`.
//!
//! Orchestration only; it must not change how one sequence is simulated (see the parent module).

use super::*;

/// One sequence to simulate.
enum Job {
    Builtin(&'static SequenceSpec),
    Poses {
        name: String,
        file: PathBuf,
        poses: Vec<PoseSample>,
    },
}

impl Job {
    fn name(&self) -> &str {
        match self {
            Job::Builtin(s) => s.name,
            Job::Poses { name, .. } => name,
        }
    }
}

/// What `synthesize` did.
#[derive(Debug, Clone, Serialize)]
pub struct SynthSummary {
    pub sequences: Vec<SequenceSummary>,
    pub total_duration_s: f64,
    /// `Ok(path)` of `normalization.json`, or why it was not written.
    pub normalization: std::result::Result<PathBuf, String>,
}

/// File name of the training-window normalisation statistics written beside the sequences.
pub const NORMALIZATION_FILE: &str = "normalization.json";

/// Writes `out/normalization.json`: per-channel statistics of the training windows of the
/// dataset in `out` under the paper split with the default window settings (what icd-train
/// normalises with). Fails when the dataset does not hold the paper's sequences.
pub fn write_normalization(out: &Path) -> Result<PathBuf> {
    use crate::split::SplitSpec;
    use crate::windows::{WindowConfig, training_normalization};
    let dataset = crate::dataset::load_dataset(out)?;
    let stats = training_normalization(&dataset, &SplitSpec::paper(), &WindowConfig::default())?;
    let path = out.join(NORMALIZATION_FILE);
    stats.save_json(&path)?;
    Ok(path)
}

#[derive(Debug, Clone, Serialize)]
pub struct SequenceSummary {
    pub name: String,
    pub duration_s: f64,
    pub imu_samples: usize,
    pub frames: usize,
    pub observations: usize,
}

/// Options of [`synthesize`].
#[derive(Debug, Clone)]
pub struct SynthOptions {
    pub source: TrajectorySource,
    pub seed: u64,
    pub ideal: bool,
    pub config: SimConfig,
    /// Only these sequences (all when `None`).
    pub sequences: Option<Vec<String>>,
    /// Worker threads.
    pub jobs: usize,
    /// Print one progress line per sequence to stderr.
    pub progress: bool,
}

impl Default for SynthOptions {
    /// The embedded default dataset: built-in laps, [`DEFAULT_SEED`], realistic sensors, all 16
    /// sequences, one worker per core, progress lines on.
    fn default() -> Self {
        SynthOptions {
            source: TrajectorySource::Builtin,
            seed: DEFAULT_SEED,
            ideal: false,
            config: SimConfig::default(),
            sequences: None,
            jobs: std::thread::available_parallelism().map_or(2, |n| n.get()),
            progress: true,
        }
    }
}

fn load_jobs(opts: &SynthOptions) -> Result<Vec<Job>> {
    let wanted = |n: &str| {
        opts.sequences
            .as_ref()
            .is_none_or(|s| s.iter().any(|w| w == n))
    };
    let jobs: Vec<Job> = match &opts.source {
        TrajectorySource::Builtin => {
            if let Some(s) = &opts.sequences {
                for n in s {
                    if !UZH_FPV_SEQUENCES.iter().any(|sp| sp.name == n) {
                        let names: Vec<_> = UZH_FPV_SEQUENCES.iter().map(|s| s.name).collect();
                        return Err(DataError::Config(format!(
                            "unknown built-in sequence {n:?}; known: {}",
                            names.join(", ")
                        )));
                    }
                }
            }
            UZH_FPV_SEQUENCES
                .iter()
                .filter(|s| wanted(s.name))
                .map(Job::Builtin)
                .collect()
        }
        TrajectorySource::GroundTruthDir(dir) => {
            let entries = fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
            let mut found = Vec::new();
            for e in entries {
                let e = e.map_err(|e| DataError::io(dir, e))?;
                let file = e.path().join("groundtruth.txt");
                if e.path().is_dir() && file.is_file() {
                    found.push((e.file_name().to_string_lossy().into_owned(), file));
                }
            }
            found.sort();
            if found.is_empty() {
                return Err(DataError::Layout {
                    path: dir.clone(),
                    message: "no <sequence>/groundtruth.txt found".into(),
                });
            }
            let mut jobs = Vec::new();
            for (name, file) in found.into_iter().filter(|(n, _)| wanted(n)) {
                let poses = crate::dataset::read_groundtruth(&file)?;
                jobs.push(Job::Poses { name, file, poses });
            }
            if let Some(s) = &opts.sequences {
                for n in s {
                    if !jobs.iter().any(|j| j.name() == n) {
                        return Err(DataError::Layout {
                            path: dir.clone(),
                            message: format!("no sequence {n:?} with groundtruth.txt"),
                        });
                    }
                }
            }
            jobs
        }
    };
    Ok(jobs)
}

/// Simulates the requested sequences and writes them under `out`. Nothing appears under
/// `out/<sequence>` unless every sequence succeeded: sequences are staged in a hidden
/// directory and moved into place at the end. An existing `out/<sequence>` is replaced only
/// if it is itself simulated (has sim.json).
pub fn synthesize(out: &Path, opts: &SynthOptions) -> Result<SynthSummary> {
    opts.config.validate()?;
    let config = if opts.ideal {
        opts.config.clone().into_ideal()
    } else {
        opts.config.clone()
    };
    let jobs = load_jobs(opts)?;
    for j in &jobs {
        let target = out.join(j.name());
        if target.exists() && !target.join("sim.json").is_file() {
            return Err(DataError::Layout {
                path: target,
                message:
                    "exists and is not a simulated sequence (no sim.json); refusing to overwrite"
                        .into(),
            });
        }
    }
    fs::create_dir_all(out).map_err(|e| DataError::io(out, e))?;
    let staging = out.join(format!(".synth-staging-{}", std::process::id()));
    let result = run_jobs(&staging, &jobs, &config, opts);
    let result = result.and_then(|summary| {
        for j in &jobs {
            let target = out.join(j.name());
            if target.exists() {
                fs::remove_dir_all(&target).map_err(|e| DataError::io(&target, e))?;
            }
            fs::rename(staging.join(j.name()), &target).map_err(|e| DataError::io(&target, e))?;
        }
        Ok(summary)
    });
    let _ = fs::remove_dir_all(&staging);
    let mut summary = result?;
    // Statistics of the dataset now in `out` (only meaningful for the paper's sequences; a
    // partial `--sequences` run skips it and says why).
    summary.normalization = write_normalization(out).map_err(|e| e.to_string());
    Ok(summary)
}

fn run_jobs(
    staging: &Path,
    jobs: &[Job],
    config: &SimConfig,
    opts: &SynthOptions,
) -> Result<SynthSummary> {
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let run = SimRun {
        seed: opts.seed,
        config,
        sensors: if opts.ideal {
            Sensors::Ideal
        } else {
            Sensors::Modelled
        },
    };
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<SequenceSummary>>>> =
        Mutex::new((0..jobs.len()).map(|_| None).collect());
    let workers = opts.jobs.clamp(1, jobs.len().max(1));
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    if i >= jobs.len() {
                        break;
                    }
                    let job = &jobs[i];
                    let r = (|| {
                        let seq = match job {
                            Job::Builtin(spec) => simulate_builtin(spec, &run)?,
                            Job::Poses { name, file, poses } => simulate_from_poses(name, poses, file, &run)?,
                        };
                        write_sequence(&staging.join(&seq.name), &seq)?;
                        Ok(SequenceSummary {
                            name: seq.name.clone(),
                            duration_s: seq.meta.duration_s,
                            imu_samples: seq.imu.len(),
                            frames: seq.frames.len(),
                            observations: seq.meta.camera_stats.observations,
                        })
                    })();
                    if opts.progress {
                        let d = done.fetch_add(1, Ordering::SeqCst) + 1;
                        match &r {
                            Ok(s) => eprintln!(
                                "synth [{d}/{}] {}: {:.3} s, {} IMU samples, {} frames, {} feature observations",
                                jobs.len(),
                                s.name,
                                s.duration_s,
                                s.imu_samples,
                                s.frames,
                                s.observations
                            ),
                            Err(e) => eprintln!("synth [{d}/{}] {}: failed: {e}", jobs.len(), job.name()),
                        }
                    }
                    results.lock().expect("no panics while holding the lock")[i] = Some(r);
                }
            });
        }
    });
    let mut sequences = Vec::new();
    for r in results.into_inner().expect("threads joined") {
        sequences.push(r.expect("every job ran")?);
    }
    let total_duration_s = sequences.iter().map(|s| s.duration_s).sum();
    Ok(SynthSummary {
        sequences,
        total_duration_s,
        normalization: Err("not computed".into()),
    })
}
