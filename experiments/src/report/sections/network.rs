//! The network-only sections: Table I with one Fig. 3 per sequence, and the uncertainty
//! table with the pooled calibration plot.
//!
//! Takes evaluated predictions ([`crate::evaluation::predictions`]); must not run the network.

use crate::error::Result;
use crate::evaluation::network::{self, NetworkEvaluation};
use crate::evaluation::predictions::Evaluated;
use crate::figures::{self, XyzBandsFigure};
use crate::report::tables::{self, Table};
use crate::report::writer::Report;
use icd_data::PoseSample;
use std::path::Path;

/// Table I and one Fig. 3 per sequence into `report`.
pub(crate) fn add_table1_section(report: &mut Report, evals: &[Evaluated]) -> Result<Table> {
    let rows: Vec<tables::Table1Row> = evals
        .iter()
        .map(|(s, _, e)| tables::Table1Row {
            sequence: s.clone(),
            summary: e.position_errors,
        })
        .collect();
    let mut table = tables::table1(&rows)?;
    table.note("Ours: positions integrated from the true position at the first window's start; errors at the window ends (the start itself is not counted).");
    report.add_table(&table)?;
    for (seq, gt, ev) in evals {
        // Time from the start of the sequence's ground truth (real ground truth carries Unix stamps).
        let origin = gt.first().map_or(0.0, |p| p.t_s);
        let name = format!("fig3_xyz_{seq}.png");
        let title = format!("{seq} — ICD-Net positions from IMU only (1 Hz, ±1σ)");
        plot_network_positions(
            &report.figure_path(&name),
            &title,
            gt,
            ev,
            origin,
            report.is_simulated(),
        )?;
        report.add_figure(
            &name,
            &format!(
                "{seq}: ground truth vs network-only positions with ±1σ (accumulated variances) on the test stretch; time after the start of the sequence"
            ),
        )?;
    }
    Ok(table)
}

/// Fig. 3 of one sequence: the ground truth over the span of the evaluated windows and the
/// network's integrated positions with ±1σ, time counted from `origin`.
pub(crate) fn plot_network_positions(
    path: &Path,
    title: &str,
    gt: &[PoseSample],
    ev: &NetworkEvaluation,
    origin: f64,
    simulated: bool,
) -> Result<()> {
    let (t0, t1) = (ev.t_s[0], ev.t_s[ev.t_s.len() - 1]);
    let gt_part: Vec<&PoseSample> = gt.iter().filter(|p| p.t_s >= t0 && p.t_s <= t1).collect();
    let gt_t: Vec<f64> = gt_part.iter().map(|p| p.t_s - origin).collect();
    let pred_t: Vec<f64> = ev.t_s.iter().map(|t| t - origin).collect();
    let gt_p: Vec<_> = gt_part.iter().map(|p| p.position_m).collect();
    figures::plot_xyz_bands(
        path,
        &XyzBandsFigure {
            title,
            gt_t_s: &gt_t,
            gt: &gt_p,
            pred_t_s: &pred_t,
            pred: &ev.positions,
            pred_sigma: &ev.sigma,
            simulated,
        },
    )
}

/// The uncertainty table and a pooled calibration plot into `report`.
pub(crate) fn add_uncertainty_section(report: &mut Report, evals: &[Evaluated]) -> Result<Table> {
    let rows: Vec<(String, crate::evaluation::metrics::UncertaintyQuality)> = evals
        .iter()
        .map(|(s, _, e)| (s.clone(), e.uncertainty))
        .collect();
    let table = tables::uncertainty_table(&rows)?;
    report.add_table(&table)?;
    let pooled = NetworkEvaluation {
        displacement_errors: evals
            .iter()
            .flat_map(|(_, _, e)| e.displacement_errors.iter().copied())
            .collect(),
        log_var: evals
            .iter()
            .flat_map(|(_, _, e)| e.log_var.iter().copied())
            .collect(),
        ..evals[0].2.clone()
    };
    let name = "calibration.png";
    figures::plot_calibration(
        &report.figure_path(name),
        "Calibration of the predicted σ (all test windows)",
        &network::calibration(&pooled)?,
        report.is_simulated(),
    )?;
    report.add_figure(
        name,
        "expected vs observed coverage of ±zσ intervals of the per-window displacement, per axis",
    )?;
    Ok(table)
}
