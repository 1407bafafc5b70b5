//! What one estimator run is: its [`Variant`] (what feeds the learned-factor slot), its
//! [`RunRequest`] (sequence, file-name tag, blackout) and the file it writes; and the
//! requests of Tables II and III ([`requests`]).
//!
//! Plain descriptions: running them is [`super::execute`]'s.

use super::settings::blackout_of;
use crate::error::Result;
use crate::inputs::Protocol;
use icd_slam::estimator::NnFactorKind;
use icd_slam::measurement::{MeasurementFrame, WorldAlignment};
use icd_slam::network::NnVariance;
use icd_slam::runner::{ImuNoiseChoice, Mode};
use std::path::{Path, PathBuf};

/// What feeds the estimator's learned-factor slot in one run (the rows of Tables II/III, the
/// ablation and the blackout sweep).
#[derive(Debug, Clone, PartialEq)]
pub enum Variant {
    /// No learned factor: the VINS-style visual-inertial baseline.
    Baseline,
    /// ICD-Net from an exported run directory: its measurements become `factor`, with the
    /// σ² `variance` selects and, optionally, icd-slam's χ² innovation gate.
    Network {
        weights: PathBuf,
        factor: NnFactorKind,
        variance: NnVariance,
        gate_chi2: Option<f64>,
    },
    /// icd-slam's oracle: the ground-truth displacement over each 1-s window (in `frame`)
    /// plus Gaussian noise of `sigma_m` per axis, reported with that σ, through the
    /// displacement factor. The ceiling a network could reach at that accuracy.
    Oracle {
        sigma_m: f64,
        seed: u64,
        frame: MeasurementFrame,
    },
}

impl Variant {
    /// The ICD-Net run of Tables II/III: `weights` through `factor`, the export's calibrated
    /// σ² (raw for a `paper` export, which does not apply its scale), no gate.
    pub fn table_icd(weights: &Path, factor: NnFactorKind) -> Self {
        Variant::Network {
            weights: weights.to_path_buf(),
            factor,
            variance: NnVariance::Calibrated,
            gate_chi2: None,
        }
    }

    /// The icd-slam mode it runs in.
    pub fn mode(&self) -> Mode {
        match self {
            Variant::Baseline => Mode::Baseline,
            Variant::Network { .. } => Mode::Icd,
            Variant::Oracle { .. } => Mode::Oracle,
        }
    }
}

/// Per-run departures from the report's estimator settings (the ablation's rows switch one
/// piece off at a time). `None` everywhere = the settings' own choice.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunOverrides {
    /// The estimator's IMU noise (icd-slam `--imu-noise`).
    pub imu_noise: Option<ImuNoiseChoice>,
    /// Displacement factor anchored (`--nn-span anchored`) or over the whole second.
    pub anchored: Option<bool>,
    /// Re-attach the measurements of MARGIN_SECOND_NEW-dropped frames (`--nn-reattach`).
    pub reattach: Option<bool>,
    /// Huber threshold of the displacement factor (`Some(None)`: plain least squares).
    pub huber: Option<Option<f64>>,
    /// Variance inflation for correlated windows (`--nn-correlation-inflation`).
    pub correlation_inflation: Option<f64>,
    /// Rate of NN measurements \[Hz\] (10 = the paper's).
    pub nn_rate_hz: Option<f64>,
    /// Rotation fitted between the ground-truth world and the SLAM world (world-frame rows).
    pub world_alignment: Option<WorldAlignment>,
}

/// One estimator run to make (or re-use).
#[derive(Debug, Clone, PartialEq)]
pub struct RunRequest {
    pub sequence: String,
    /// The file-name part: `"baseline"` / `"icd"` for Tables II and III (as `icd-slam --mode`),
    /// the row's tag for the ablation and the sweep.
    pub mode: String,
    pub variant: Variant,
    /// Blackout `[start, end)` [s after the first IMU sample].
    pub blackout_s: Option<(f64, f64)>,
    /// The file-name part of the blackout when it is not Table III's `"blackout"` (the sweep's
    /// `"bo4s"`, …).
    pub blackout_tag: Option<String>,
    /// Departures from the report's settings (the ablation's).
    pub overrides: RunOverrides,
}

impl RunRequest {
    /// A Table II/III request (`mode` `"baseline"` or `"icd"`).
    pub fn table(sequence: &str, variant: Variant, blackout_s: Option<(f64, f64)>) -> Self {
        let mode = match variant {
            Variant::Baseline => "baseline",
            _ => "icd",
        };
        RunRequest {
            sequence: sequence.into(),
            mode: mode.into(),
            variant,
            blackout_s,
            blackout_tag: None,
            overrides: RunOverrides::default(),
        }
    }

    /// `DIR/<seq>.<mode>[.blackout].tum` (`.<blackout_tag>` instead of `.blackout` when set).
    pub fn trajectory_path(&self, dir: &Path) -> PathBuf {
        match (&self.blackout_tag, self.blackout_s) {
            (Some(tag), Some(_)) => dir.join(format!("{}.{}.{tag}.tum", self.sequence, self.mode)),
            (_, blackout) => trajectory_path(
                dir,
                &self.sequence,
                &self.mode,
                if blackout.is_some() {
                    Protocol::Blackout
                } else {
                    Protocol::NoBlackout
                },
            ),
        }
    }
}

/// `DIR/<sequence>.<mode>[.blackout].tum`, the layout `icd-slam --out` writes and the table
/// subcommands read.
pub fn trajectory_path(dir: &Path, sequence: &str, mode: &str, protocol: Protocol) -> PathBuf {
    dir.join(format!(
        "{sequence}.{mode}{}.tum",
        if protocol.is_blackout() {
            ".blackout"
        } else {
            ""
        }
    ))
}

/// Which runs of Tables II and III to request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TableRuns {
    /// Table II only: no blackout.
    TableII,
    /// Table III only: with each sequence's blackout.
    TableIII,
    /// Both tables (`figures`, `all`).
    Both,
}

impl TableRuns {
    /// The runs of one table.
    pub fn of(protocol: Protocol) -> Self {
        match protocol {
            Protocol::NoBlackout => TableRuns::TableII,
            Protocol::Blackout => TableRuns::TableIII,
        }
    }

    /// The protocols of the tables it covers.
    pub fn protocols(self) -> Vec<Protocol> {
        Protocol::BOTH
            .into_iter()
            .filter(|p| match p {
                Protocol::NoBlackout => self.without_blackout(),
                Protocol::Blackout => self.with_blackout(),
            })
            .collect()
    }

    fn without_blackout(self) -> bool {
        matches!(self, TableRuns::TableII | TableRuns::Both)
    }

    fn with_blackout(self) -> bool {
        matches!(self, TableRuns::TableIII | TableRuns::Both)
    }
}

/// The runs of Tables II and III for `sequences` (twelve for both tables on the paper's three
/// sequences): per sequence the baseline then ICD-Net, each without and then with the
/// blackout as `which` asks; blackouts from `blackouts` (per sequence), else
/// [`super::paper_blackout`]. A sequence without either cannot have its blackout runs.
pub fn requests(
    sequences: &[String],
    blackouts: &[(String, (f64, f64))],
    which: TableRuns,
    weights: &Path,
    nn_factor: NnFactorKind,
) -> Result<Vec<RunRequest>> {
    let mut out = Vec::new();
    for seq in sequences {
        for variant in [Variant::Baseline, Variant::table_icd(weights, nn_factor)] {
            if which.without_blackout() {
                out.push(RunRequest::table(seq, variant.clone(), None));
            }
            if which.with_blackout() {
                let iv = blackout_of(seq, blackouts)?;
                out.push(RunRequest::table(seq, variant, Some(iv)));
            }
        }
    }
    Ok(out)
}
