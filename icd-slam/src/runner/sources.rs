//! The measurement source of a run's mode: none for the baseline, the oracle, or ICD-Net.
//!
//! Owns the one wiring from a [`Mode`] and its settings ([`SourceSpec`]) to a source
//! ([`ModeSource`]), used by icd-slam's binary, its examples and `experiments`. It must not run the estimator
//! or decide the query schedule (the runner does).

use super::config::Mode;
use crate::SlamError;
use crate::measurement::network::{NetworkVelocitySource, NnVariance};
use crate::measurement::{
    MeasurementFrame, OracleKind, OracleVelocitySource, VelocityMeasurementSource,
};
use icd_data::Sequence;
use std::path::Path;

/// Window of the oracle's displacements \[s\]: the paper's network window.
pub const ORACLE_WINDOW_S: f64 = 1.0;

/// How the oracle of `Mode::Oracle` measures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OracleSpec {
    /// Displacement noise σ \[m\] over the window (also the reported σ).
    pub sigma_m: f64,
    /// Seed of the noise.
    pub seed: u64,
    pub kind: OracleKind,
    pub frame: MeasurementFrame,
}

impl Default for OracleSpec {
    /// `icd-slam`'s defaults: σ 0.1 m, seed 0, the displacement `p(t) − p(t − 1 s)` in the
    /// ground-truth world.
    fn default() -> Self {
        Self {
            sigma_m: 0.1,
            seed: 0,
            kind: OracleKind::Displacement,
            frame: MeasurementFrame::World,
        }
    }
}

/// What a mode's source is built from.
#[derive(Debug, Clone, Copy, Default)]
pub struct SourceSpec<'p> {
    /// Trained run directory or its `export/` (`Mode::Icd`).
    pub weights: Option<&'p Path>,
    /// Which of the export's variances becomes σ² (`Mode::Icd`).
    pub variance: NnVariance,
    /// `Mode::Oracle`.
    pub oracle: OracleSpec,
}

/// The measurement source of one mode.
// One value per run, built once: the network variant's size (weights, normalisation) costs
// nothing here, and boxing it would only add an indirection at every measurement.
#[allow(clippy::large_enum_variant)]
pub enum ModeSource<'a> {
    /// `Mode::Baseline`: no source.
    Baseline,
    Oracle(OracleVelocitySource),
    Network(NetworkVelocitySource<'a>),
}

impl<'a> ModeSource<'a> {
    /// The source a run in `mode` over `seq` reads; `rate_hz` is the runner's measurement
    /// rate (`RunConfig::nn_rate_hz`, the network's batch lookahead). `Mode::Icd` loads the
    /// network from `spec.weights` (an error without weights, for missing or unreadable ones
    /// and for a network trained at another IMU rate).
    pub fn new(
        mode: Mode,
        seq: &'a Sequence,
        rate_hz: f64,
        spec: &SourceSpec<'_>,
    ) -> Result<Self, SlamError> {
        Ok(match mode {
            Mode::Baseline => Self::Baseline,
            Mode::Icd => {
                let w = spec.weights.ok_or_else(|| {
                    SlamError::Input(
                        "mode icd needs weights (a trained run directory or its export/)".into(),
                    )
                })?;
                let mut n = NetworkVelocitySource::from_dir(w, seq, rate_hz)?;
                n.variance = spec.variance;
                Self::Network(n)
            }
            Mode::Oracle => {
                let o = &spec.oracle;
                let mut oracle =
                    OracleVelocitySource::new(&seq.groundtruth, ORACLE_WINDOW_S, o.sigma_m, o.seed);
                oracle.kind = o.kind;
                oracle.frame = o.frame;
                Self::Oracle(oracle)
            }
        })
    }

    /// The source to hand to `run_sequence` (`None` for the baseline).
    pub fn as_source(&mut self) -> Option<&mut dyn VelocityMeasurementSource> {
        match self {
            Self::Baseline => None,
            Self::Oracle(o) => Some(o),
            Self::Network(n) => Some(n),
        }
    }

    /// The network, in icd mode (its summary block and prediction errors).
    pub fn network(&self) -> Option<&NetworkVelocitySource<'a>> {
        match self {
            Self::Network(n) => Some(n),
            _ => None,
        }
    }
}
