//! The Table II / III section: the APE table of baseline and ICD-Net and one trajectory
//! figure per sequence (Fig. 4; Fig. 5 with the camera blackout shaded).
//!
//! Computes APE through [`crate::evaluation::estimates`]; must not run the estimator.

use crate::error::Result;
use crate::evaluation::estimates::{SequenceApe, aligned_positions, describe_ape, evaluate_ape};
use crate::figures::{self, LogLineSeries, LogLinesFigure, NamedTrajectory, TrajectoryFigure};
use crate::inputs::{Protocol, RunInputs};
use crate::locate::{blackout_interval, imu_start_s, summary_path};
use crate::report::tables::{self, ApeComparisonRow, ApeTableKind};
use crate::report::writer::Report;

/// Adds Table II or III and its trajectory figures to `report`.
pub(crate) fn add_ape_section(
    report: &mut Report,
    inputs: &RunInputs,
    protocol: Protocol,
) -> Result<Vec<ApeComparisonRow>> {
    let results = evaluate_ape(inputs, protocol)?;
    let rows: Vec<ApeComparisonRow> = results.iter().flat_map(SequenceApe::rows).collect();
    let kind = match protocol {
        Protocol::Blackout => ApeTableKind::Blackout,
        Protocol::NoBlackout => ApeTableKind::Normal,
    };
    let mut table = tables::ape_table(kind, &rows, &describe_ape(&inputs.ape))?;
    for r in &results {
        for m in &r.missing {
            table.note(format!("Not in the table for {}: {m}.", r.sequence));
        }
    }
    if inputs.studies.body_weights.is_none() {
        table.note(working_version_absent(inputs));
    }
    if let Some(scale) = inputs
        .estimator
        .as_ref()
        .map(|s| s.imu_noise_scale)
        .filter(|s| *s != 1.0)
    {
        table.note(format!(
            "Every run of this table, baselines included, uses its IMU noise densities × {scale} (`--imu-noise-scale`)."
        ));
    }
    if !rows
        .iter()
        .any(|r| r.method.starts_with("the paper's recipe"))
    {
        table.note("The paper's recipe (paper factor + paper network, raw σ, Kalibr IMU noise) is not in this table: `--weights` is not a network of the paper's formulation (train one with `icd-train --profile paper`, the main job's default).");
    }
    report.add_table(&table)?;
    for r in &results {
        add_trajectory_figure(report, inputs, r, protocol)?;
        add_ape_over_time(report, inputs, r, protocol)?;
    }
    Ok(rows)
}

/// The note of a report without body weights: what is missing and the commands that make it.
pub(crate) fn working_version_absent(inputs: &RunInputs) -> String {
    format!(
        "The working version (displacement factor + body network, calibrated σ) is not in this table: no `--body-weights`. \
         Train it and add it with `cargo run --release -p icd-train -- --data {} --out runs/body-seed0 --profile body --seed 0`, \
         then this command again with `--body-weights runs/body-seed0`.",
        inputs.data.display()
    )
}

/// One sequence's trajectory figure (Fig. 4, or Fig. 5 with the blackout shaded) and its
/// caption.
fn add_trajectory_figure(
    report: &mut Report,
    inputs: &RunInputs,
    r: &SequenceApe,
    protocol: Protocol,
) -> Result<()> {
    let blackout = protocol.is_blackout();
    {
        // Figures count time from the first IMU sample (the origin of the blackout intervals;
        // real ground truth carries Unix stamps).
        let t0 = imu_start_s(inputs, &r.sequence)
            .or(r.ground_truth.first().map(|p| p.t_s))
            .unwrap_or(0.0);
        let shift = |mut t: NamedTrajectory| {
            t.t_s.iter_mut().for_each(|x| *x -= t0);
            t
        };
        let gt = shift(NamedTrajectory::from_poses("ground truth", &r.ground_truth));
        let mut base = shift(aligned_positions(&r.baseline.0, &r.baseline.1));
        base.name = format!(
            "baseline (no network): APE mean {:.2} m",
            r.baseline.1.stats.mean
        );
        let methods: Vec<NamedTrajectory> = r
            .methods
            .iter()
            .map(|m| {
                let mut t = shift(aligned_positions(&m.estimate, &m.ape));
                t.name = format!("{}: APE mean {:.2} m", m.legend, m.ape.stats.mean);
                t
            })
            .collect();
        let nn_active_end_s = r
            .methods
            .iter()
            .find_map(|m| m.nn_active_s)
            .map(|(_, b)| b - t0);
        let (blackout_s, blackout_note) = if blackout {
            match blackout_interval(inputs, &r.sequence) {
                Ok(Some((a, b))) => (Some((a - t0, b - t0)), None),
                Ok(None) => (
                    None,
                    Some(format!(
                        "interval unknown: no --blackout {}=START:END and no \"blackout\" in the icd-slam summary {}",
                        r.sequence,
                        summary_path(&inputs.trajectories_dir(), &r.sequence).display()
                    )),
                ),
                Err(e) => (None, Some(format!("interval not shaded: {e}"))),
            }
        } else {
            (None, None)
        };
        let stem = if blackout {
            "fig5_blackout"
        } else {
            "fig4_trajectory"
        };
        let name = format!("{stem}_{}.png", r.sequence);
        let title = format!(
            "{}{} — estimates aligned as for APE",
            r.sequence,
            if blackout {
                " with camera blackout"
            } else {
                ""
            },
        );
        let mut estimates = vec![(&base, figures::BASELINE_COLOR)];
        estimates.extend(methods.iter().zip(figures::METHOD_COLORS));
        figures::plot_trajectories(
            &report.figure_path(&name),
            &TrajectoryFigure {
                title: &title,
                ground_truth: &gt,
                estimates,
                blackout_s,
                nn_active_end_s,
                simulated: report.is_simulated(),
            },
        )?;
        let caption = match (blackout, blackout_note, blackout_s) {
            (true, Some(note), _) => {
                format!("{}: trajectories with camera blackout ({note})", r.sequence)
            }
            (true, None, Some((a, b))) => format!(
                "{}: top view and per-axis positions (time after the first IMU sample) with the camera blackout {a:.1}–{b:.1} s shaded (grey trace in the top view), estimates aligned as for APE",
                r.sequence
            ),
            _ => format!(
                "{}: top view and per-axis positions (time after the first IMU sample), estimates aligned as for APE",
                r.sequence
            ),
        };
        let caption = format!(
            "{caption}. Ground truth drawn last (dashed black); the dotted vertical line ends the stretch with network factors (first {:.0} % of the IMU span); an estimate leaving the ground truth's view is clipped at the frame (its APE is in the legend); dots mark the ground truth's start and each estimate's first pose.",
            100.0 * crate::runs::NN_ACTIVE_FRACTION
        );
        report.add_figure(&name, &caption)?;
    }
    Ok(())
}

/// APE over time of one sequence: the translation error of every associated pose for the
/// baseline, each method and (when the ablation ran it) the σ 0.3 m oracle, log scale, with
/// the blackout shaded and the end of the network factors marked.
fn add_ape_over_time(
    report: &mut Report,
    inputs: &RunInputs,
    r: &SequenceApe,
    protocol: Protocol,
) -> Result<()> {
    let t0 = imu_start_s(inputs, &r.sequence)
        .or(r.ground_truth.first().map(|p| p.t_s))
        .unwrap_or(0.0);
    // The colours of Figs. 4/5: baseline, then the methods in order, the oracle last.
    let line = |name: String,
                a: &crate::evaluation::ape::ApeResult,
                dashed: bool,
                color: plotters::style::RGBColor| LogLineSeries {
        name,
        points: a
            .est_timestamps
            .iter()
            .zip(&a.errors)
            .map(|(t, e)| (t - t0, *e))
            .collect(),
        connect: true,
        dashed,
        no_markers: true,
        members: Vec::new(),
        color: Some(color),
    };
    let mut series = vec![line(
        format!(
            "baseline (no network): mean {:.2} m",
            r.baseline.1.stats.mean
        ),
        &r.baseline.1,
        true,
        figures::BASELINE_COLOR,
    )];
    for (m, c) in r.methods.iter().zip(figures::METHOD_COLORS) {
        series.push(line(
            format!("{}: mean {:.2} m", m.legend, m.ape.stats.mean),
            &m.ape,
            false,
            c,
        ));
    }
    let oracle = crate::studies::methods::oracle_request(inputs, &r.sequence, protocol)?
        .trajectory_path(&inputs.trajectories_dir());
    if oracle.is_file() {
        let est = crate::evaluation::tum::read_tum(&oracle)?;
        let a = crate::evaluation::ape::ape(&r.ground_truth, &est, &inputs.ape)
            .map_err(|e| crate::error::ExpError::Ape(format!("{}: {e}", oracle.display())))?;
        series.push(line(
            format!(
                "displacement oracle σ 0.3 m (ceiling): mean {:.2} m",
                a.stats.mean
            ),
            &a,
            false,
            figures::METHOD_COLORS[3],
        ));
    }
    let blackout = match protocol {
        Protocol::Blackout => {
            blackout_interval(inputs, &r.sequence)?.map(|(a, b)| (a - t0, b - t0))
        }
        Protocol::NoBlackout => None,
    };
    let nn_end = r
        .methods
        .iter()
        .find_map(|m| m.nn_active_s)
        .map(|(_, b)| b - t0);
    let name = format!(
        "ape_over_time_{}{}.png",
        r.sequence,
        if protocol.is_blackout() {
            "_blackout"
        } else {
            ""
        }
    );
    let title = format!(
        "{}{} — APE over time",
        r.sequence,
        if protocol.is_blackout() {
            " with camera blackout"
        } else {
            ""
        }
    );
    figures::plot_log_lines(
        &report.figure_path(&name),
        &LogLinesFigure {
            title: &title,
            subtitle: Some(
                "translation error of every estimate after the SE(3) alignment of APE; lower is better",
            ),
            x_desc: "time after the first IMU sample [s]",
            y_desc: "APE [m] (log scale)",
            x_categories: None,
            series: &series,
            member_names: &[],
            value_labels: false,
            shade_x: blackout.map(|(a, b)| (a, b, "camera blackout")),
            mark_x: nn_end.map(|t| (t, "end of the network factors")),
            simulated: report.is_simulated(),
        },
    )?;
    report.add_figure(
        &name,
        &format!(
            "{}: APE of every estimate over time (log scale), each method's mean in the legend{}",
            r.sequence,
            if blackout.is_some() {
                ", the camera blackout shaded"
            } else {
                ""
            }
        ),
    )
}
