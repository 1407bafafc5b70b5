//! The methods Tables II/III and Figs. 4/5 compare beside the report's own ICD run: the
//! paper's recipe (against the baseline with the same, Kalibr, IMU noise) and, when body
//! weights are given, the working version. They are ablation rows, so a report with
//! `--ablation` runs each once.
//!
//! Requests only; the runs go through [`crate::runs`] like every other.

use super::{StudyRow, ablation_rows, blackout_request};
use crate::error::Result;
use crate::inputs::{Protocol, RunInputs};
use crate::runs::RunRequest;

/// The tag of the paper's recipe among the ablation rows.
pub const PAPER_RECIPE_TAG: &str = "paper";
/// The tag of the working version among the ablation rows.
pub const WORKING_VERSION_TAG: &str = "body-cal";

/// A method of Tables II/III besides the report's own ICD run.
#[derive(Debug, Clone, PartialEq)]
pub struct TableMethod {
    /// The method cell: role, then factor, network and σ (and IMU noise when not the report's).
    pub label: &'static str,
    /// The legend entry of Figs. 4/5.
    pub legend: &'static str,
    pub row: StudyRow,
    /// The run without network under the same IMU noise.
    pub baseline: StudyRow,
}

impl TableMethod {
    /// The method's request and its baseline's on `seq` under `protocol`.
    pub fn requests(
        &self,
        inputs: &RunInputs,
        seq: &str,
        protocol: Protocol,
    ) -> Result<(RunRequest, RunRequest)> {
        Ok((
            blackout_request(inputs, &self.row, seq, protocol)?,
            blackout_request(inputs, &self.baseline, seq, protocol)?,
        ))
    }
}

/// The paper's recipe when `--weights` is a paper-formulation network, then the working version
/// when `inputs` has body weights (and they are not already the report's own run:
/// `--weights` the body network through the displacement factor).
pub fn table_methods(inputs: &RunInputs) -> Vec<TableMethod> {
    let rows = ablation_rows(&inputs.weights, inputs.studies.body_weights.as_deref());
    let find = |tag: &str| rows.iter().find(|r| r.tag == tag).cloned();
    let mut out = Vec::new();
    // The paper's recipe needs the paper network: `--weights` of the paper formulation.
    let paper_network =
        crate::report::context::export_formulation(&inputs.weights).as_deref() == Some("paper");
    if let (Some(row), Some(baseline), true) = (
        find(PAPER_RECIPE_TAG),
        find("baseline-kalibr"),
        paper_network,
    ) {
        out.push(TableMethod {
            label: "the paper's recipe: paper factor + paper network, raw σ, Kalibr IMU noise",
            legend: "paper's recipe (paper factor + paper network, raw σ, Kalibr IMU noise)",
            row,
            baseline,
        });
    }
    let own_is_body = inputs.studies.body_weights.as_deref() == Some(inputs.weights.as_path())
        && inputs.estimator.as_ref().is_none_or(|s| {
            s.nn_factor == icd_slam::estimator::NnFactorKind::Displacement
                && s.imu_noise == icd_slam::runner::ImuNoiseChoice::SensorModel
        });
    if let (Some(row), Some(baseline), false) =
        (find(WORKING_VERSION_TAG), find("baseline"), own_is_body)
    {
        out.push(TableMethod {
            label: "working version: displacement factor + body network, calibrated σ",
            legend: "working version (displacement factor + body network, calibrated σ)",
            row,
            baseline,
        });
    }
    out
}

/// Every request of [`table_methods`] on the report's sequences, under the protocols `which`
/// asks for (a baseline shared by two methods appears once).
pub fn table_method_requests(
    inputs: &RunInputs,
    protocols: &[Protocol],
) -> Result<Vec<RunRequest>> {
    let mut out: Vec<RunRequest> = Vec::new();
    for seq in &inputs.sequences {
        for &protocol in protocols {
            for m in table_methods(inputs) {
                let (a, b) = m.requests(inputs, seq, protocol)?;
                for r in [a, b] {
                    let dir = inputs.trajectories_dir();
                    if !out
                        .iter()
                        .any(|q| q.trajectory_path(&dir) == r.trajectory_path(&dir))
                    {
                        out.push(r);
                    }
                }
            }
        }
    }
    Ok(out)
}

/// The tag of the oracle row drawn in the APE-over-time figures.
pub const ORACLE_TAG: &str = "oracle-0.3";

/// The request of the σ 0.3 m displacement oracle on `seq` under `protocol` (an ablation row:
/// its trajectory exists when the report ran `--ablation`).
pub fn oracle_request(inputs: &RunInputs, seq: &str, protocol: Protocol) -> Result<RunRequest> {
    let rows = ablation_rows(&inputs.weights, None);
    let row = rows
        .iter()
        .find(|r| r.tag == ORACLE_TAG)
        .expect("the ablation has the oracle row");
    blackout_request(inputs, row, seq, protocol)
}
