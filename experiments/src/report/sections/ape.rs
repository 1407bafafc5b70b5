//! The Table II / III section: the APE table of baseline and ICD-Net and one trajectory
//! figure per sequence (Fig. 4; Fig. 5 with the camera blackout shaded).
//!
//! Computes APE through [`crate::evaluation::estimates`]; must not run the estimator.

use crate::error::Result;
use crate::evaluation::estimates::{SequenceApe, aligned_positions, describe_ape, evaluate_ape};
use crate::figures::{self, NamedTrajectory, TrajectoryFigure};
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
    let rows: Vec<ApeComparisonRow> = results.iter().map(SequenceApe::row).collect();
    let kind = match protocol {
        Protocol::Blackout => ApeTableKind::Blackout,
        Protocol::NoBlackout => ApeTableKind::Normal,
    };
    let table = tables::ape_table(kind, &rows, &describe_ape(&inputs.ape))?;
    report.add_table(&table)?;
    for r in &results {
        add_trajectory_figure(report, inputs, r, protocol)?;
    }
    Ok(rows)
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
        base.name = "baseline".into();
        let mut icd = shift(aligned_positions(&r.icd.0, &r.icd.1));
        icd.name = "ICD-Net".into();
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
            "{}{} — baseline vs ICD-Net (APE mean {:.2} m vs {:.2} m)",
            r.sequence,
            if blackout {
                " with camera blackout"
            } else {
                ""
            },
            r.baseline.1.stats.mean,
            r.icd.1.stats.mean
        );
        figures::plot_trajectories(
            &report.figure_path(&name),
            &TrajectoryFigure {
                title: &title,
                ground_truth: &gt,
                estimates: vec![(&base, figures::BASELINE_COLOR), (&icd, figures::ICD_COLOR)],
                blackout_s,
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
        report.add_figure(&name, &caption)?;
    }
    Ok(())
}
