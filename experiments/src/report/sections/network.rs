//! The network-only sections: Table I with one Fig. 3 per sequence, and the uncertainty
//! table with the pooled calibration plot.
//!
//! Takes evaluated predictions ([`crate::evaluation::predictions`]); must not run the network.

use crate::error::Result;
use crate::evaluation::network::{self, NetworkEvaluation};
use crate::evaluation::predictions::Evaluated;
use crate::figures::{self, XyzBandsFigure};
use crate::report::tables::{self, Column, Table};
use crate::report::writer::Report;
use icd_data::PoseSample;
use std::path::Path;

/// Table I and one Fig. 3 per sequence into `report`; `network` names the network of
/// `evals` (its profile) and `views` its variances (raw and calibrated bands).
pub(crate) fn add_table1_section(
    report: &mut Report,
    evals: &[Evaluated],
    network: &str,
    views: Option<&network::VarianceViews>,
) -> Result<Table> {
    let rows: Vec<tables::Table1Row> = evals
        .iter()
        .map(|(s, _, e)| tables::Table1Row {
            sequence: s.clone(),
            summary: e.position_errors,
        })
        .collect();
    let mut table = tables::table1(&rows)?;
    table.note(format!("Ours: the {network} network; positions integrated from the true position at the first window's start; errors at the window ends (the start itself is not counted)."));
    report.add_table(&table)?;
    add_position_figures(report, evals, network, views, "")?;
    Ok(table)
}

/// One Fig. 3 per sequence of `evals` (the `network` network), files `fig3_xyz_<seq><suffix>.png`.
pub(crate) fn add_position_figures(
    report: &mut Report,
    evals: &[Evaluated],
    network: &str,
    views: Option<&network::VarianceViews>,
    suffix: &str,
) -> Result<()> {
    for (seq, gt, ev) in evals {
        // Time from the start of the sequence's ground truth (real ground truth carries Unix stamps).
        let origin = gt.first().map_or(0.0, |p| p.t_s);
        let name = format!("fig3_xyz_{seq}{suffix}.png");
        let title = format!("{seq} — {network} network alone: positions from IMU only (1 Hz, ±1σ)");
        plot_network_positions(
            &report.figure_path(&name),
            &title,
            gt,
            ev,
            origin,
            views,
            report.is_simulated(),
        )?;
        report.add_figure(
            &name,
            &format!(
                "{seq}, {network} network: ground truth vs network-only positions on the test stretch with ±1σ of the accumulated variances{}; time after the start of the sequence",
                if views.is_some() { ", calibrated (shaded) and raw (lines)" } else { "" }
            ),
        )?;
    }
    Ok(())
}

/// Fig. 3 of one sequence: the ground truth over the span of the evaluated windows and the
/// network's integrated positions with ±1σ, time counted from `origin`; with the export's
/// `views`, the calibrated σ shaded and the raw σ as lines (else the σ the predictions hold).
pub(crate) fn plot_network_positions(
    path: &Path,
    title: &str,
    gt: &[PoseSample],
    ev: &NetworkEvaluation,
    origin: f64,
    views: Option<&network::VarianceViews>,
    simulated: bool,
) -> Result<()> {
    let scaled = |scale: [f64; 3]| -> Vec<nalgebra::Vector3<f64>> {
        let sq = nalgebra::Vector3::from_fn(|k, _| scale[k].sqrt());
        ev.sigma.iter().map(|s| s.component_mul(&sq)).collect()
    };
    let (cal, raw) = match views {
        Some(v) => (scaled(v.to_calibrated), Some(scaled(v.to_raw))),
        None => (ev.sigma.clone(), None),
    };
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
            pred_sigma: &cal,
            band_label: if views.is_some() {
                "±1σ calibrated (validation-fitted scale)"
            } else {
                "±1σ"
            },
            second_band: raw.as_deref().map(|r| ("±1σ raw (the network's own)", r)),
            simulated,
        },
    )
}

/// A network's evaluated predictions with its name and its variance views, for the sections
/// that show more than one network.
pub(crate) struct NetworkSet<'a> {
    /// The export's profile (`paper`, `body`).
    pub name: String,
    pub views: Option<network::VarianceViews>,
    pub evals: &'a [Evaluated],
}

impl<'a> NetworkSet<'a> {
    /// The set of `weights`' network: name and views from its export.
    pub fn of(weights: &Path, evals: &'a [Evaluated]) -> Self {
        let (profile, _) = crate::report::context::export_profile(weights);
        NetworkSet {
            name: profile.unwrap_or_else(|| "ICD-Net".into()),
            views: network::variance_views(weights).ok(),
            evals,
        }
    }

    /// All windows of all sequences in one evaluation, with the variances scaled by `scale`.
    fn pooled(&self, scale: [f64; 3]) -> Result<NetworkEvaluation> {
        crate::evaluation::predictions::pooled(self.evals).with_variance_scale(scale)
    }
}

/// Per network and sequence, the signed mean of the window errors (prediction − truth, in
/// the network's frame) and where the integrated position ends against the ground truth (world
/// frame): a bias that the MAE does not show and that Fig. 3 integrates into a drift.
pub(crate) fn network_bias_table(sets: &[NetworkSet], simulated: bool) -> Result<Table> {
    let mut t = Table::new(
        "network_bias",
        "Signed window errors of the networks — the drift of Fig. 3",
        vec![
            Column::text("network", "Network"),
            Column::text("frame", "Frame"),
            Column::text("sequence", "Sequence"),
            Column::number("windows", "Windows", "", 0),
            Column::number("mean_error_x_m", "Mean error x", "m", 3),
            Column::number("mean_error_y_m", "Mean error y", "m", 3),
            Column::number("mean_error_z_m", "Mean error z", "m", 3),
            Column::number("end_error_z_m", "World z error at the end", "m", 2),
            Column::number("end_error_z_per_window_m", "… per window", "m", 3),
        ],
    );
    for set in sets {
        for (seq, gt, ev) in set.evals {
            let n = ev.displacement_errors.len().max(1) as f64;
            let mean = ev
                .displacement_errors
                .iter()
                .fold(nalgebra::Vector3::zeros(), |a, e| a + e)
                / n;
            let end = ev.t_s.last().copied().unwrap_or(0.0);
            let end_err = icd_data::interpolate_pose(gt, end)
                .zip(ev.positions.last())
                .map(|(g, p)| p.z - g.position_m.z);
            t.push_row(vec![
                set.name.as_str().into(),
                ev.frame.name().into(),
                seq.as_str().into(),
                n.into(),
                mean.x.into(),
                mean.y.into(),
                mean.z.into(),
                end_err.into(),
                end_err.map(|e| e / n).into(),
            ])?;
        }
    }
    if simulated {
        t.mark_simulated();
    }
    t.note("Mean error = mean over the test windows of the predicted minus the true displacement, per axis in the network's frame (world for `paper`, body at the window's end for `body`); world z error at the end = the integrated network position minus the ground truth at the end of the test stretch (Fig. 3), and per window = that divided by the windows: the part of the drift a constant bias explains.");
    Ok(t)
}

/// The uncertainty table of the report's network (`sets[0]`), then for every network the
/// reliability curves with raw and calibrated σ and the per-window |error| against σ.
pub(crate) fn add_uncertainty_section(report: &mut Report, sets: &[NetworkSet]) -> Result<Table> {
    let main = &sets[0];
    let rows: Vec<(String, crate::evaluation::metrics::UncertaintyQuality)> = main
        .evals
        .iter()
        .map(|(s, _, e)| (s.clone(), e.uncertainty))
        .collect();
    let mut table = tables::uncertainty_table(&rows)?;
    table.note(format!(
        "The {} network with the σ its export applies ({}); the calibration figures below show both σ for every network.",
        main.name,
        if main.views.is_some_and(|v| v.applied) { "calibrated" } else { "raw" }
    ));
    report.add_table(&table)?;
    let mut views = Vec::new();
    for set in sets {
        let v = set.views.unwrap_or(network::VarianceViews {
            to_raw: [1.0; 3],
            to_calibrated: [1.0; 3],
            applied: false,
        });
        views.push(SigmaViews {
            name: set.name.clone(),
            raw: set.pooled(v.to_raw)?,
            calibrated: set.pooled(v.to_calibrated)?,
        });
    }
    add_reliability_figures(report, &views)?;
    Ok(table)
}

/// One network's pooled test windows with its raw σ and with its calibrated σ (the raw σ² ×
/// the validation-fitted scale its export records).
pub(crate) struct SigmaViews {
    pub name: String,
    pub raw: NetworkEvaluation,
    pub calibrated: NetworkEvaluation,
}

/// `calibration.png` (reliability curves, one panel per network, raw σ dashed and calibrated σ
/// solid) and `error_vs_sigma.png` (per-window |error| against the calibrated σ): the same two
/// figures in the full report and the network-only report.
pub(crate) fn add_reliability_figures(report: &mut Report, nets: &[SigmaViews]) -> Result<()> {
    let mut panels = Vec::new();
    let mut scatter = Vec::new();
    for net in nets {
        panels.push(figures::CalibrationPanel {
            name: format!(
                "{} network ({} windows, {} frame)",
                net.name,
                net.calibrated.displacement_errors.len(),
                net.calibrated.frame.name()
            ),
            raw: network::calibration(&net.raw)?,
            calibrated: network::calibration(&net.calibrated)?,
        });
        let cal = &net.calibrated;
        scatter.push(figures::ErrorSigmaPanel {
            name: format!("{} network, calibrated σ", net.name),
            points: std::array::from_fn(|k| {
                cal.displacement_errors
                    .iter()
                    .zip(&cal.log_var)
                    .map(|(e, l)| ((0.5 * l[k]).exp(), e[k].abs()))
                    .collect()
            }),
        });
    }
    let names: Vec<&str> = nets.iter().map(|n| n.name.as_str()).collect();
    let name = "calibration.png";
    figures::plot_calibration_panels(
        &report.figure_path(name),
        "Reliability of the predicted σ, raw and calibrated (all test windows)",
        &panels,
        report.is_simulated(),
    )?;
    report.add_figure(
        name,
        &format!(
            "expected vs observed coverage of ±zσ intervals of the per-window displacement, per axis (in each network's own frame), over the pooled test windows: the {} network(s), each with its raw σ (dashed) and its σ × the validation-fitted scale recorded in its export (solid)",
            names.join(" and ")
        ),
    )?;
    let name = "error_vs_sigma.png";
    figures::plot_error_vs_sigma(
        &report.figure_path(name),
        "Per-window |error| against the calibrated σ (all test windows)",
        &scatter,
        report.is_simulated(),
    )?;
    report.add_figure(
        name,
        "per test window and axis, |predicted − true displacement| against the calibrated σ, one panel per network: an informative σ rises with the error; a calibrated one keeps 68 % of the points below |error| = σ",
    )?;
    Ok(())
}
