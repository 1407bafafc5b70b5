//! APE of the estimator's trajectories against the ground truth, per sequence, as Tables II
//! and III use it, and the aligned positions a trajectory figure shows.
//!
//! Reads trajectories through [`crate::locate`]; must not run the estimator or write files.

use crate::error::{ExpError, Result};
use crate::evaluation::ape::{Alignment, ApeOptions, ApeResult, ape};
use crate::figures::NamedTrajectory;
use crate::inputs::{Protocol, RunInputs};
use crate::locate::{dataset_is_simulated, load_estimate, load_ground_truth};
use crate::report::tables::{ApeComparisonRow, MaxMean};
use icd_data::PoseSample;

/// One sequence's APE results and trajectories, for a table row and a figure.
#[derive(Debug, Clone)]
pub struct SequenceApe {
    pub sequence: String,
    pub ground_truth: Vec<PoseSample>,
    pub baseline: (Vec<PoseSample>, ApeResult),
    pub icd: (Vec<PoseSample>, ApeResult),
}

impl SequenceApe {
    pub fn row(&self) -> ApeComparisonRow {
        ApeComparisonRow {
            sequence: self.sequence.clone(),
            baseline: MaxMean::from(&self.baseline.1.stats),
            icd: MaxMean::from(&self.icd.1.stats),
        }
    }
}

/// APE of baseline and ICD trajectories of every sequence (Table II, or III with [`Protocol::Blackout`]).
pub fn evaluate_ape(inputs: &RunInputs, protocol: Protocol) -> Result<Vec<SequenceApe>> {
    dataset_is_simulated(&inputs.data)?;
    inputs
        .sequences
        .iter()
        .map(|seq| {
            let gt = load_ground_truth(&inputs.data, seq)?;
            let eval = |mode: &str| -> Result<(Vec<PoseSample>, ApeResult)> {
                let est = load_estimate(inputs, seq, mode, protocol)?;
                let r = ape(&gt, &est, &inputs.ape)
                    .map_err(|e| ExpError::Ape(format!("{seq} {mode}: {e}")))?;
                Ok((est, r))
            };
            let baseline = eval("baseline")?;
            let icd = eval("icd")?;
            Ok(SequenceApe {
                sequence: seq.clone(),
                ground_truth: gt,
                baseline,
                icd,
            })
        })
        .collect()
}

/// Human-readable APE settings for table notes and provenance.
pub fn describe_ape(o: &ApeOptions) -> String {
    let a = match o.alignment {
        Alignment::None => "no alignment",
        Alignment::Se3 => "SE(3) Umeyama alignment (evo -a)",
        Alignment::Sim3 => "Sim(3) Umeyama alignment (evo -as)",
        Alignment::ScaleOnly => "scale correction only (evo -s)",
    };
    format!(
        "{a}, t_max_diff {} s, t_offset {} s",
        o.max_diff_s, o.offset_s
    )
}

/// Positions of `est` after the alignment APE used (so a figure shows what the table measured).
pub fn aligned_positions(est: &[PoseSample], r: &ApeResult) -> NamedTrajectory {
    let positions = est
        .iter()
        .map(|p| match (r.options.alignment, &r.alignment) {
            (Alignment::ScaleOnly, Some(s)) => s.scale * p.position_m,
            (_, Some(s)) => s.transform_point(&p.position_m),
            (_, None) => p.position_m,
        })
        .collect();
    NamedTrajectory {
        name: String::new(),
        t_s: est.iter().map(|p| p.t_s).collect(),
        positions,
    }
}
