//! From a dataset directory to [`TrainingData`], through `icd-data`: load the sequences, apply
//! the split (the paper's three-chunk protocol, named test sequences, or a split file), cut the
//! windows, compute the normalisation on the training windows.
//!
//! `T` follows the IMU rate of the data (`T = rate · window_s`: 1000 at 1 kHz, 200 for EuRoC's
//! 200 Hz), so training on a user's own logs needs nothing but `--data` and a split.

use std::path::{Path, PathBuf};

use icd_data::dataset::{Dataset, ReadOptions, load_dataset_with};
use icd_data::formats::Problem;
use icd_data::split::SplitSpec;
use icd_data::windows::{NormalizationStats, build_windows};
use icd_model::body::gravity_in_body;
use icd_model::{Formulation, Normalization};

use crate::config::TrainConfig;
use crate::data::{RawSplits, RawWindow, TrainingData, WindowShape};
use crate::error::{Result, TrainError};

/// Which split to apply.
#[derive(Debug, Clone, PartialEq)]
pub enum SplitChoice {
    /// The paper's split when its test sequences are present, else an error asking for one.
    Default,
    /// Chunks 1–2 of these sequences are test, everything else train.
    TestSequences(Vec<String>),
    /// A split TOML file (`icd_data::split::SplitSpec::from_toml_file`).
    File(PathBuf),
}

/// The split `choice` names for `dataset`, as training resolves it: the paper's (or an error
/// asking for one), chunks 1–2 of the named test sequences (each must be in the dataset), or
/// the split file.
pub fn split_spec(dataset: &Dataset, choice: &SplitChoice) -> Result<SplitSpec> {
    Ok(match choice {
        SplitChoice::Default => SplitSpec::default_for(&dataset.names())?,
        SplitChoice::TestSequences(names) => {
            if let Some(missing) = names.iter().find(|n| dataset.get(n).is_none()) {
                return Err(TrainError::Dataset(format!(
                    "test sequence `{missing}` is not in {} (it has: {})",
                    dataset.root.display(),
                    dataset.names().join(", ")
                )));
            }
            SplitSpec::with_test_sequences(names.clone())
        }
        SplitChoice::File(path) => SplitSpec::from_toml_file(path)?,
    })
}

/// Loads `root` (strict reader options) and builds the windows of `config` under `split`.
pub fn load(root: &Path, split: &SplitChoice, config: &TrainConfig) -> Result<TrainingData> {
    Ok(load_with(root, &ReadOptions::default(), split, config)?.0)
}

/// What loading the training data found besides the windows: the repairs the reader options
/// made (file and line each, for the run's data source) and one warning per sequence whose
/// IMU log has gaps.
#[derive(Debug, Clone, Default)]
pub struct LoadFindings {
    pub repairs: Vec<Problem>,
    pub gap_warnings: Vec<String>,
}

/// [`load`] with reader options (the opt-in repairs of real logs); also returns what loading
/// found ([`LoadFindings`]).
pub fn load_with(
    root: &Path,
    read: &ReadOptions,
    split: &SplitChoice,
    config: &TrainConfig,
) -> Result<(TrainingData, LoadFindings)> {
    let dataset = load_dataset_with(root, read)?;
    let findings = LoadFindings {
        repairs: dataset.repairs().cloned().collect(),
        gap_warnings: dataset
            .sequences
            .iter()
            .filter_map(|s| s.gap_warning())
            .collect(),
    };
    let split = split_spec(&dataset, split)?
        .apply_aligned(&dataset, config.windows.gt_alignment.as_ref())?;
    let set = build_windows(&dataset, &split, &config.windows)?;
    if set.train.is_empty() {
        return Err(TrainError::Dataset(format!(
            "{}: the split leaves no training windows",
            root.display()
        )));
    }
    if set.validation.is_empty() {
        return Err(TrainError::Dataset(format!(
            "{}: no validation windows (validation_fraction {} of the training ranges is shorter than one window)",
            root.display(),
            config.windows.validation_fraction
        )));
    }
    let stats = NormalizationStats::compute(&set.train)?;
    let d = split.durations();
    let description = format!(
        "{}{}: {} sequence(s); train {:.1} s{}, test {:.1} s; train / validation / test windows {} / {} / {}; T = {} at {:.1} Hz",
        if dataset.any_simulated() {
            "SIMULATED data "
        } else {
            ""
        },
        root.display(),
        dataset.sequences.len(),
        d.train_s,
        if d.validation_s > 0.0 {
            format!(", validation {:.1} s", d.validation_s)
        } else {
            format!(
                " (last {:.0} % of each training range held out for validation)",
                100.0 * config.windows.validation_fraction
            )
        },
        d.test_s,
        set.train.len(),
        set.validation.len(),
        set.test.len(),
        set.samples,
        set.rate_hz
    );
    let formulation = config.model.formulation;
    // `paper`: the world-frame displacement; `body`: the body-frame one at the window's end and
    // the gravity direction there, from the (aligned) ground-truth orientation.
    let raw = |ws: Vec<icd_data::windows::ImuWindow>| -> Vec<RawWindow> {
        ws.into_iter()
            .map(|w| match formulation {
                Formulation::Paper => RawWindow {
                    imu: w.imu,
                    displacement_m: w.displacement_m,
                    gravity_end: None,
                },
                Formulation::Body => RawWindow {
                    gravity_end: Some(
                        gravity_in_body(w.end_orientation.map(|v| v as f64)).map(|v| v as f32),
                    ),
                    imu: w.imu,
                    displacement_m: w.displacement_body_m,
                },
            })
            .collect()
    };
    let (train, validation, test) = (raw(set.train), raw(set.validation), raw(set.test));
    let mut normalization = Normalization {
        mean: stats.mean.to_vec(),
        std: stats.std.to_vec(),
    };
    if formulation == Formulation::Body {
        let (m, sd) =
            crate::data::compute_gravity_normalization(&train, set.samples, set.window_s)?;
        normalization.mean.extend(m);
        normalization.std.extend(sd);
    }
    let description = format!(
        "{description}; formulation {}{}",
        formulation.name(),
        match &config.windows.gt_alignment {
            Some(_) =>
                "; ground truth aligned to the IMU (rotation and clock offsets from the config)",
            None => "",
        }
    );
    let shape = WindowShape {
        samples: set.samples,
        rate_hz: set.rate_hz,
        window_s: set.window_s,
    };
    let splits = RawSplits {
        train,
        validation,
        test,
    };
    let mut data =
        TrainingData::with_normalization(formulation, shape, normalization, splits, description);
    if let Some(max) = config.max_train_windows {
        data.limit_train(max);
    }
    data.fingerprints = icd_data::fingerprint::fingerprints(
        dataset
            .sequences
            .iter()
            .map(|s| (s.name.as_str(), s.source.dir.as_path())),
    )?;
    Ok((data, findings))
}
