//! APE of the estimator's trajectories against the ground truth, per sequence, as Tables II
//! and III use it, and the aligned positions a trajectory figure shows.
//!
//! Reads trajectories through [`crate::locate`]; must not run the estimator or write files.

use crate::error::{ExpError, Result};
use crate::evaluation::ape::{Alignment, ApeOptions, ApeResult, ape};
use crate::evaluation::tum::read_tum;
use crate::figures::NamedTrajectory;
use crate::inputs::{Protocol, RunInputs};
use crate::locate::{dataset_is_simulated, load_estimate, load_ground_truth};
use crate::report::tables::{ApeComparisonRow, MaxMean};
use crate::runs::trajectory_path;
use crate::studies::methods::table_methods;
use icd_data::PoseSample;
use icd_slam::estimator::NnFactorKind;
use icd_slam::runner::ImuNoiseChoice;
use std::path::Path;

/// One method's estimate on one sequence, with its APE and its own baseline's.
#[derive(Debug, Clone)]
pub struct MethodApe {
    /// The table's method cell (factor, network, σ).
    pub method: String,
    /// The figure's legend entry.
    pub legend: String,
    pub estimate: Vec<PoseSample>,
    pub ape: ApeResult,
    /// APE of the baseline under the method's IMU noise.
    pub baseline: MaxMean,
    /// `[start, end]` of the stretch with network factors [s, the sequence's clock], from
    /// the run's summary (`nn_active_s`); `None` without one.
    pub nn_active_s: Option<(f64, f64)>,
}

/// One sequence's APE results and trajectories, for table rows and a figure.
#[derive(Debug, Clone)]
pub struct SequenceApe {
    pub sequence: String,
    pub ground_truth: Vec<PoseSample>,
    /// The report's baseline (the report's IMU noise).
    pub baseline: (Vec<PoseSample>, ApeResult),
    /// The report's own ICD run first, then the compared methods that have a trajectory.
    pub methods: Vec<MethodApe>,
    /// Compared methods without a trajectory, with the reason.
    pub missing: Vec<String>,
}

impl SequenceApe {
    /// One table row per method.
    pub fn rows(&self) -> Vec<ApeComparisonRow> {
        self.methods
            .iter()
            .map(|m| ApeComparisonRow {
                sequence: self.sequence.clone(),
                method: m.method.clone(),
                baseline: m.baseline,
                icd: MaxMean::from(&m.ape.stats),
            })
            .collect()
    }
}

/// The method cell of the report's own ICD run (`--weights` through `--nn-factor`), named
/// from the export's profile and the estimator settings.
pub fn own_method_label(inputs: &RunInputs) -> String {
    let (profile, calibrated) = crate::report::context::export_profile(&inputs.weights);
    let factor = match inputs.estimator.as_ref().map(|s| s.nn_factor) {
        Some(NnFactorKind::PaperVelocity) => "paper factor",
        Some(NnFactorKind::Displacement) => "displacement factor",
        None => "factor as recorded in the run summaries",
    };
    let noise = match inputs.estimator.as_ref().map(|s| s.imu_noise) {
        Some(ImuNoiseChoice::Calibration) => ", Kalibr IMU noise",
        _ => "",
    };
    format!(
        "this report's run (--weights): {factor} + {} network, {} σ{noise}",
        profile.as_deref().unwrap_or("unknown-profile"),
        if calibrated { "calibrated" } else { "raw" }
    )
}

/// `nn_active_s` of the run summary beside `trajectory` (`.json`), `None` without one.
fn nn_active_of(trajectory: &Path) -> Option<(f64, f64)> {
    let text = std::fs::read_to_string(trajectory.with_extension("json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let a = v.get("nn_active_s")?.as_array()?;
    Some((a.first()?.as_f64()?, a.get(1)?.as_f64()?))
}

/// APE of the baseline, the report's ICD run and the compared methods of
/// [`crate::studies::methods`] on every sequence (Table II, or III with
/// [`Protocol::Blackout`]). The report's own runs must exist; a compared method without a
/// trajectory is listed in [`SequenceApe::missing`].
pub fn evaluate_ape(inputs: &RunInputs, protocol: Protocol) -> Result<Vec<SequenceApe>> {
    dataset_is_simulated(&inputs.data)?;
    let own_label = own_method_label(inputs);
    let dir = inputs.trajectories_dir();
    inputs
        .sequences
        .iter()
        .map(|seq| {
            let gt = load_ground_truth(&inputs.data, seq)?;
            let ape_of = |est: &[PoseSample], what: &str| -> Result<ApeResult> {
                ape(&gt, est, &inputs.ape).map_err(|e| ExpError::Ape(format!("{seq} {what}: {e}")))
            };
            let eval = |mode: &str| -> Result<(Vec<PoseSample>, ApeResult)> {
                let est = load_estimate(inputs, seq, mode, protocol)?;
                let r = ape_of(&est, mode)?;
                Ok((est, r))
            };
            let baseline = eval("baseline")?;
            let own = eval("icd")?;
            let mut methods = vec![MethodApe {
                method: own_label.clone(),
                legend: own_label.replacen(": ", " (", 1) + ")",
                nn_active_s: nn_active_of(&trajectory_path(&dir, seq, "icd", protocol)),
                estimate: own.0,
                ape: own.1,
                baseline: MaxMean::from(&baseline.1.stats),
            }];
            let mut missing = Vec::new();
            for m in table_methods(inputs) {
                let (req, base_req) = m.requests(inputs, seq, protocol)?;
                let (p, bp) = (req.trajectory_path(&dir), base_req.trajectory_path(&dir));
                if !(p.is_file() && bp.is_file()) {
                    missing.push(format!(
                        "{}: no trajectory {} or {} (a failed run, or the estimator not run by this command)",
                        m.label,
                        p.display(),
                        bp.display()
                    ));
                    continue;
                }
                let est = read_tum(&p)?;
                let base = read_tum(&bp)?;
                methods.push(MethodApe {
                    method: m.label.into(),
                    legend: m.legend.into(),
                    nn_active_s: nn_active_of(&p),
                    ape: ape_of(&est, m.row.tag)?,
                    estimate: est,
                    baseline: MaxMean::from(&ape_of(&base, m.baseline.tag)?.stats),
                });
            }
            Ok(SequenceApe {
                sequence: seq.clone(),
                ground_truth: gt,
                baseline,
                methods,
                missing,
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
