//! The inputs of the report subcommands: [`RunInputs`] (dataset, weights, output directory,
//! sequences, APE settings, blackouts, estimator settings, studies) and the
//! `--blackout SEQ=START:END` parser.
//!
//! Owns only the description of what was asked for and where its default paths are; locating
//! and reading the artefacts is [`crate::locate`]'s, computing anything is the evaluation's.

use crate::error::{ExpError, Result};
use crate::evaluation::ape::{Alignment, ApeOptions};
use crate::paper;
use crate::runs::EstimatorSettings;
use std::path::{Path, PathBuf};

/// Which of the paper's two estimator experiments: Table II (camera images throughout) or
/// Table III (a camera blackout). Names the trajectory files and the tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    /// Table II / Fig. 4: no blackout.
    NoBlackout,
    /// Table III / Fig. 5: every feature of the frames in the blackout interval dropped.
    Blackout,
}

impl Protocol {
    /// Both, in report order (Table II first).
    pub const BOTH: [Protocol; 2] = [Protocol::NoBlackout, Protocol::Blackout];

    pub fn is_blackout(self) -> bool {
        self == Protocol::Blackout
    }
}

/// Common inputs of the report subcommands.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInputs {
    pub data: PathBuf,
    pub weights: PathBuf,
    pub out: PathBuf,
    /// Sequences to evaluate (default: the paper's test sequences, in its order).
    pub sequences: Vec<String>,
    /// Estimator trajectories; `None` = `weights/trajectories`.
    pub trajectories: Option<PathBuf>,
    /// APE settings for Tables II/III.
    pub ape: ApeOptions,
    /// Blackout interval per sequence [s after the first IMU sample, as `icd-slam --blackout`],
    /// for shading Fig. 5; when absent, read from the icd-slam summary.
    pub blackouts: Vec<(String, (f64, f64))>,
    /// Training metrics CSV; `None` = `weights/metrics.csv`.
    pub metrics_csv: Option<PathBuf>,
    /// Directory of `<sequence>.predictions.csv` from ICD-Net inference, if available.
    pub predictions: Option<PathBuf>,
    /// Run icd-slam (library) for trajectories that are missing or were made with other
    /// settings ([`crate::runs`]); `None` = only read existing trajectories.
    pub estimator: Option<EstimatorSettings>,
    /// Reader options for the sequences (the opt-in repairs of damaged real logs; default
    /// strict).
    pub read: icd_data::dataset::ReadOptions,
    /// A hand-written markdown discussion to include in the report (`--notes FILE`).
    pub notes: Option<PathBuf>,
    /// Training done by this invocation before the report (`--train`): its wall time \[s\] and
    /// what was run. Reported, but not counted in the report's own runtime.
    pub training: Option<(f64, String)>,
    /// The ablation and the blackout-length sweep of `all` (off by default).
    pub studies: StudyOptions,
    /// `--allow-other-data`: evaluate weights whose recorded training data differ from the
    /// evaluated dataset (refused by default, [`crate::locate::check_training_data`]).
    pub allow_other_data: bool,
}

impl RunInputs {
    /// Defaults: the paper's sequences, SE(3)-aligned APE with evo's association settings.
    pub fn new(data: &Path, weights: &Path, out: &Path) -> Self {
        RunInputs {
            data: data.into(),
            weights: weights.into(),
            out: out.into(),
            sequences: paper::TEST_SEQUENCES
                .iter()
                .map(|(s, _)| s.to_string())
                .collect(),
            trajectories: None,
            ape: ApeOptions {
                alignment: Alignment::Se3,
                ..Default::default()
            },
            blackouts: Vec::new(),
            metrics_csv: None,
            predictions: None,
            estimator: None,
            read: Default::default(),
            notes: None,
            training: None,
            studies: Default::default(),
            allow_other_data: false,
        }
    }

    /// `--trajectories DIR`, else the report's own `OUT/trajectories` (the estimator runs are
    /// part of the report; nothing is written into the dataset or run directories).
    pub fn trajectories_dir(&self) -> PathBuf {
        self.trajectories
            .clone()
            .unwrap_or_else(|| self.out.join("trajectories"))
    }

    pub fn metrics_path(&self) -> PathBuf {
        self.metrics_csv
            .clone()
            .unwrap_or_else(|| self.weights.join("metrics.csv"))
    }
}

/// The studies of `all` (off by default) and the body weights their body rows need.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StudyOptions {
    /// `--ablation`.
    pub ablation: bool,
    /// `--blackout-sweep`.
    pub blackout_sweep: bool,
    /// `--body-weights RUN_DIR`: the body network of the ablation / sweep rows.
    pub body_weights: Option<PathBuf>,
}

/// Parses `SEQ=START:END` (seconds).
pub fn parse_blackout(s: &str) -> Result<(String, (f64, f64))> {
    let err = || {
        ExpError::Input(format!(
            "--blackout {s:?}: expected SEQUENCE=START:END in seconds, e.g. indoor_forward_3=20.5:26.5"
        ))
    };
    let (seq, iv) = s.split_once('=').ok_or_else(err)?;
    // One rule for every command's blackout (icd-data's interval parser): 0 <= START < END.
    let interval = icd_data::interval::parse_seconds_interval(iv).map_err(|_| err())?;
    if seq.is_empty() {
        return Err(err());
    }
    Ok((seq.to_string(), interval))
}
