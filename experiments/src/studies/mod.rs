//! Studies beyond the paper's tables, behind `experiments all --ablation` and
//! `--blackout-sweep`:
//!
//! * **Ablation** ([`ablation_rows`]): which part of the paper's recipe fails and what each new
//!   piece buys — the paper's factor with the paper's network, the unbiased displacement
//!   factor with the same network (raw, then validation-calibrated σ), the `body` network
//!   (calibrated σ, with and without icd-slam's χ² innovation gate), and the displacement
//!   oracle at σ = [`ORACLE_SIGMA_M`] as the ceiling. Each row: network-only figures (Table I,
//!   window error against predicting zero, ±1σ coverage, mean d²), Table II / III mean APE and
//!   improvement over the baseline, estimator failures, and whether the run read ground truth
//!   (from the run summaries' `groundtruth_at_run_time`, measured, not declared).
//! * **Blackout-length sweep** ([`SWEEP_LENGTHS_S`]): camera blackouts of 0–16 s starting where
//!   Table III's start, for the baseline, the oracle, the paper and the body network: where a
//!   learned factor starts to pay.
//!
//! This module owns the rows of both studies and the helpers they share (requests, run
//! summaries, mean APE); `ablation` and `sweep` build one section each. Runs go through
//! [`crate::runs`] (same deterministic settings and re-use rule as Tables II/III); nothing
//! here reaches upstream of the estimator.

mod ablation;
pub mod blur;
pub mod faults;
pub mod methods;
mod sweep;

pub use ablation::add_ablation;
pub use sweep::add_blackout_sweep;

use crate::error::{ExpError, Result};
use crate::evaluation::ape::ape;
pub use crate::inputs::StudyOptions;
use crate::inputs::{Protocol, RunInputs};
use crate::locate::load_ground_truth;
use crate::runs::{self, RunOverrides, RunRecord, RunRequest, Variant};
use icd_data::PoseSample;
use icd_slam::estimator::NnFactorKind;
use icd_slam::measurement::{MeasurementFrame, WorldAlignment};
use icd_slam::network::NnVariance;
use icd_slam::runner::ImuNoiseChoice;
use std::collections::HashMap;
use std::path::Path;

/// σ of the displacement oracle row \[m\]: the ceiling a network could reach at that accuracy.
pub const ORACLE_SIGMA_M: f64 = 0.3;
/// Seed of the oracle's noise.
pub const ORACLE_SEED: u64 = 0;
/// χ²(3) at 95 %: the NN innovation gate of the gated row (icd-slam `--nn-gate-chi2`).
pub const GATE_CHI2: f64 = 7.81;
/// Blackout lengths of the sweep \[s\]; 0 = the run without blackout.
pub const SWEEP_LENGTHS_S: [f64; 5] = [0.0, 2.0, 4.0, 8.0, 16.0];

/// Which network a row's measurements come from (and so which network-only figures it has).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RowNetwork {
    /// The paper's formulation (`--weights`).
    Paper,
    /// The body formulation (`--body-weights`).
    Body,
    /// No network (baseline, oracle).
    None,
}

/// One configuration of the ablation / sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyRow {
    /// File-name tag of its trajectories (`<seq>.<tag>[...].tum`).
    pub tag: &'static str,
    pub label: &'static str,
    pub variant: Variant,
    pub network: RowNetwork,
    /// Whether the row's network-only σ figures use the validation-fitted scale.
    pub calibrated_sigma: bool,
    /// Departures from the report's estimator settings (one piece switched off).
    pub overrides: RunOverrides,
}

/// The ablation's rows, baseline first. Body rows need `body_weights`. Besides the paper's
/// recipe and the networks, one row per piece of the displacement factor switched off on the
/// body network (anchoring, re-attachment, the sensor's IMU noise — against a baseline with
/// the same noise —, the Huber loss, the correlation inflation, or a 1-Hz spacing instead),
/// and the oracle in both frames and with the paper's full-rotation alignment.
pub fn ablation_rows(paper_weights: &Path, body_weights: Option<&Path>) -> Vec<StudyRow> {
    let (net, row) = (network_variant, study_row);
    let kalibr = kalibr_noise();
    let oracle = |frame| Variant::Oracle {
        sigma_m: ORACLE_SIGMA_M,
        seed: ORACLE_SEED,
        frame,
    };
    let mut rows = vec![
        row(
            "baseline",
            "baseline (no network)",
            Variant::Baseline,
            RowNetwork::None,
            false,
        ),
        StudyRow {
            overrides: kalibr.clone(),
            ..row(
                "baseline-kalibr",
                "baseline, the calibration's (Kalibr) IMU noise",
                Variant::Baseline,
                RowNetwork::None,
                false,
            )
        },
        StudyRow {
            overrides: kalibr.clone(),
            ..row(
                "paper",
                "paper factor + paper network, Kalibr IMU noise (the paper)",
                net(
                    paper_weights,
                    NnFactorKind::PaperVelocity,
                    NnVariance::Raw,
                    None,
                ),
                RowNetwork::Paper,
                false,
            )
        },
        row(
            "disp-paper-raw",
            "displacement factor + paper network, raw σ",
            net(
                paper_weights,
                NnFactorKind::Displacement,
                NnVariance::Raw,
                None,
            ),
            RowNetwork::Paper,
            false,
        ),
        row(
            "disp-paper-cal",
            "displacement factor + paper network, calibrated σ",
            net(
                paper_weights,
                NnFactorKind::Displacement,
                NnVariance::Fitted,
                None,
            ),
            RowNetwork::Paper,
            true,
        ),
    ];
    if let Some(b) = body_weights {
        rows.extend(body_rows(b));
    }
    rows.push(row(
        "oracle-0.3",
        "displacement oracle, σ 0.3 m, world frame (ceiling)",
        oracle(MeasurementFrame::World),
        RowNetwork::None,
        false,
    ));
    rows.push(row(
        "oracle-0.3-body",
        "displacement oracle, σ 0.3 m, body frame",
        oracle(MeasurementFrame::Body),
        RowNetwork::None,
        false,
    ));
    rows.push(StudyRow {
        overrides: RunOverrides {
            world_alignment: Some(WorldAlignment::Rotation),
            ..RunOverrides::default()
        },
        ..row(
            "oracle-0.3-full-rotation",
            "displacement oracle, world frame, the paper's full-rotation alignment",
            oracle(MeasurementFrame::World),
            RowNetwork::None,
            false,
        )
    });
    rows
}

/// The ablation's body-network rows: the default, then one piece of the displacement factor
/// or its IMU noise off at a time, and the χ² gate.
fn body_rows(b: &Path) -> Vec<StudyRow> {
    let (net, row) = (network_variant, study_row);
    let mut rows = Vec::new();
    let body = net(b, NnFactorKind::Displacement, NnVariance::Calibrated, None);
    let body_without = |tag, label, overrides| StudyRow {
        overrides,
        ..row(tag, label, body.clone(), RowNetwork::Body, true)
    };
    rows.push(row(
        "body-cal",
        "displacement factor + body network, calibrated σ (the default)",
        body.clone(),
        RowNetwork::Body,
        true,
    ));
    rows.push(body_without(
        "body-whole-second",
        "same, not anchored (the whole second of IMU counted twice)",
        RunOverrides {
            anchored: Some(false),
            ..RunOverrides::default()
        },
    ));
    rows.push(body_without(
        "body-no-reattach",
        "same, dropped frames' measurements lost (not re-attached)",
        RunOverrides {
            reattach: Some(false),
            ..RunOverrides::default()
        },
    ));
    rows.push(body_without(
        "body-kalibr",
        "same, Kalibr IMU noise (against the Kalibr baseline)",
        kalibr_noise(),
    ));
    rows.push(body_without(
        "body-no-huber",
        "same, plain least squares (no Huber)",
        RunOverrides {
            huber: Some(None),
            ..RunOverrides::default()
        },
    ));
    rows.push(body_without(
        "body-independent",
        "same, windows weighted as independent (F = 1)",
        RunOverrides {
            correlation_inflation: Some(1.0),
            ..RunOverrides::default()
        },
    ));
    rows.push(body_without(
        "body-1hz",
        "same, 1-Hz measurements (disjoint windows, F = 1) instead",
        RunOverrides {
            correlation_inflation: Some(1.0),
            nn_rate_hz: Some(1.0),
            ..RunOverrides::default()
        },
    ));
    rows.push(row(
        "body-cal-gate",
        "same + χ² gate (7.81)",
        net(
            b,
            NnFactorKind::Displacement,
            NnVariance::Calibrated,
            Some(GATE_CHI2),
        ),
        RowNetwork::Body,
        true,
    ));
    rows
}

/// A network variant of the ablation.
fn network_variant(
    weights: &Path,
    factor: NnFactorKind,
    variance: NnVariance,
    gate_chi2: Option<f64>,
) -> Variant {
    Variant::Network {
        weights: weights.to_path_buf(),
        factor,
        variance,
        gate_chi2,
    }
}

/// A row without overrides.
fn study_row(
    tag: &'static str,
    label: &'static str,
    variant: Variant,
    network: RowNetwork,
    calibrated_sigma: bool,
) -> StudyRow {
    StudyRow {
        tag,
        label,
        variant,
        network,
        calibrated_sigma,
        overrides: RunOverrides::default(),
    }
}

/// The override of the Kalibr-noise rows.
fn kalibr_noise() -> RunOverrides {
    RunOverrides {
        imu_noise: Some(ImuNoiseChoice::Calibration),
        ..RunOverrides::default()
    }
}

/// The sweep's modes: baseline, oracle, the paper, body calibrated (when body weights exist).
pub fn sweep_rows(paper_weights: &Path, body_weights: Option<&Path>) -> Vec<StudyRow> {
    ablation_rows(paper_weights, body_weights)
        .into_iter()
        .filter(|r| matches!(r.tag, "baseline" | "oracle-0.3" | "paper" | "body-cal"))
        .collect()
}

/// A request for `row` on `seq` with a blackout of `length_s` from `start_s` (0 = none).
fn request(row: &StudyRow, seq: &str, blackout: Option<(f64, f64, &str)>) -> RunRequest {
    RunRequest {
        sequence: seq.into(),
        mode: row.tag.into(),
        variant: row.variant.clone(),
        blackout_s: blackout.map(|(a, b, _)| (a, b)),
        blackout_tag: blackout.map(|(_, _, t)| t.to_string()),
        overrides: row.overrides.clone(),
    }
}

/// The request of `row` on `seq` without blackout, or with the sequence's Table III blackout.
fn blackout_request(
    inputs: &RunInputs,
    row: &StudyRow,
    seq: &str,
    protocol: Protocol,
) -> Result<RunRequest> {
    let blackout = match protocol {
        Protocol::NoBlackout => None,
        Protocol::Blackout => {
            let (a, b) = runs::blackout_of(seq, &inputs.blackouts)?;
            Some((a, b, "blackout"))
        }
    };
    Ok(request(row, seq, blackout))
}

/// The file-name tag of a sweep blackout: `bo4s`, `bo16s`.
pub fn sweep_tag(length_s: f64) -> String {
    format!("bo{length_s}s")
}

/// Runs (or re-uses) `reqs` when the estimator is enabled; records, or `None` with
/// `--no-estimator` (then only existing trajectories are read).
fn ensure(inputs: &RunInputs, reqs: &[RunRequest]) -> Result<Option<Vec<RunRecord>>> {
    match &inputs.estimator {
        Some(s) => runs::ensure_runs(&inputs.data, &inputs.trajectories_dir(), reqs, s).map(Some),
        None => Ok(None),
    }
}

/// `" Failed (no trajectory): <sequence> <mode> (<error>); …."` for the runs of `r` that
/// failed, empty when none did: the studies' run summaries say which cells are missing and why.
fn failed_runs_text(r: &[RunRecord]) -> String {
    let failed: Vec<String> = r
        .iter()
        .filter(|x| x.error.is_some())
        .map(|x| {
            format!(
                "{} {} ({})",
                x.sequence,
                x.mode,
                x.error.as_deref().unwrap_or("")
            )
        })
        .collect();
    if failed.is_empty() {
        String::new()
    } else {
        format!(" Failed (no trajectory): {}.", failed.join("; "))
    }
}

/// The ground truth of every sequence of the report, loaded once.
fn ground_truths(inputs: &RunInputs) -> Result<HashMap<String, Vec<PoseSample>>> {
    inputs
        .sequences
        .iter()
        .map(|s| Ok((s.clone(), load_ground_truth(&inputs.data, s)?)))
        .collect()
}

/// Mean APE \[m\] of one request's trajectory, `None` when it does not exist (a failed run).
fn mean_ape(
    inputs: &RunInputs,
    gt: &HashMap<String, Vec<PoseSample>>,
    req: &RunRequest,
) -> Result<Option<f64>> {
    let p = req.trajectory_path(&inputs.trajectories_dir());
    if !p.is_file() {
        return Ok(None);
    }
    let est = crate::evaluation::tum::read_tum(&p)?;
    let r = ape(&gt[&req.sequence], &est, &inputs.ape)
        .map_err(|e| ExpError::Ape(format!("{}: {e}", p.display())))?;
    Ok(Some(r.stats.mean))
}

/// What a run's JSON summary says.
struct RunFacts {
    /// The estimator's failure detections.
    failures: u64,
    /// The ground truth the run read at run time.
    groundtruth: Vec<String>,
    /// The longest time from a fault the run reported (an IMU gap, a divergence) to the
    /// re-initialization that ended it; infinite for one never recovered from, `None`
    /// without faults.
    longest_recovery_s: Option<f64>,
}

/// The [`RunFacts`] of `req`'s run in `dir`, `None` when it has no summary.
fn summary_facts(req: &RunRequest, dir: &Path) -> Result<Option<RunFacts>> {
    let p = req.trajectory_path(dir).with_extension("json");
    if !p.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&p).map_err(|e| ExpError::io(&p, e))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| ExpError::parse(&p, e.line(), format!("not valid JSON: {e}")))?;
    let failures = v.get("failures").and_then(|x| x.as_u64()).unwrap_or(0);
    let groundtruth = v
        .get("groundtruth_at_run_time")
        .and_then(|x| x.as_array())
        .map(|a| {
            a.iter()
                .filter_map(|s| s.as_str().map(String::from))
                .collect()
        })
        .unwrap_or_default();
    let longest_recovery_s = v
        .get("faults")
        .and_then(|x| x.as_array())
        .into_iter()
        .flatten()
        .map(|f| f["recovered_after_s"].as_f64().unwrap_or(f64::INFINITY))
        .reduce(f64::max);
    Ok(Some(RunFacts {
        failures,
        groundtruth,
        longest_recovery_s,
    }))
}

/// Mean over the sequences, `None` when one is missing (a failed run).
fn avg(v: &[Option<f64>]) -> Option<f64> {
    let all: Option<Vec<f64>> = v.iter().copied().collect();
    mean(&all?)
}

/// `a / b`, `None` when either is missing or `b` is not positive.
fn ratio(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) if b > 0.0 => Some(a / b),
        _ => None,
    }
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ablation_rows_are_the_issues_rows_and_tags_are_unique() {
        let p = Path::new("paper");
        let b = Path::new("body");
        let rows = ablation_rows(p, Some(b));
        let tags: Vec<&str> = rows.iter().map(|r| r.tag).collect();
        assert_eq!(
            tags,
            [
                "baseline",
                "baseline-kalibr",
                "paper",
                "disp-paper-raw",
                "disp-paper-cal",
                "body-cal",
                "body-whole-second",
                "body-no-reattach",
                "body-kalibr",
                "body-no-huber",
                "body-independent",
                "body-1hz",
                "body-cal-gate",
                "oracle-0.3",
                "oracle-0.3-body",
                "oracle-0.3-full-rotation"
            ]
        );
        let mut unique = tags.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), tags.len());
        // Each body ablation row differs from the default in exactly one override group.
        assert_eq!(rows[5].overrides, RunOverrides::default());
        assert_eq!(rows[6].overrides.anchored, Some(false));
        assert_eq!(
            rows[8].overrides.imu_noise,
            Some(ImuNoiseChoice::Calibration)
        );
        assert_eq!(
            rows[1].overrides.imu_noise,
            Some(ImuNoiseChoice::Calibration)
        );
        assert_eq!(
            rows[2].variant,
            Variant::Network {
                weights: p.into(),
                factor: NnFactorKind::PaperVelocity,
                variance: NnVariance::Raw,
                gate_chi2: None
            }
        );
        assert!(matches!(
            rows[12].variant,
            Variant::Network { gate_chi2: Some(g), .. } if g == GATE_CHI2
        ));
        // Without body weights the body rows are left out, not run with the paper network.
        let rows = ablation_rows(p, None);
        assert!(rows.iter().all(|r| r.network != RowNetwork::Body));
        let sweep: Vec<&str> = sweep_rows(p, Some(b)).iter().map(|r| r.tag).collect();
        assert_eq!(sweep, ["baseline", "paper", "body-cal", "oracle-0.3"]);
        assert_eq!(sweep_tag(4.0), "bo4s");
        assert_eq!(sweep_tag(16.0), "bo16s");
    }
}
