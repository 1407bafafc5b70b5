//! Figs. 4 and 5: top view (x–y, equal aspect) of ground truth and estimates beside the
//! per-axis positions over time; with a blackout, the interval is shaded in the time panels
//! and each estimate's blackout stretch traced in grey under it in the top view.
//!
//! Drawing only (inputs checked; the alignment is the caller's).

use super::toolkit::DrawResult;
use super::toolkit::*;
use crate::error::{ExpError, Result};
use nalgebra::Vector3;
use plotters::prelude::*;
use std::path::Path;

/// A named trajectory (positions with their stamps).
#[derive(Debug, Clone, PartialEq)]
pub struct NamedTrajectory {
    pub name: String,
    pub t_s: Vec<f64>,
    pub positions: Vec<Vector3<f64>>,
}

impl NamedTrajectory {
    /// From workspace poses.
    pub fn from_poses(name: &str, poses: &[icd_data::PoseSample]) -> Self {
        NamedTrajectory {
            name: name.into(),
            t_s: poses.iter().map(|p| p.t_s).collect(),
            positions: poses.iter().map(|p| p.position_m).collect(),
        }
    }
}

/// Input of [`plot_trajectories`].
#[derive(Debug, Clone)]
pub struct TrajectoryFigure<'a> {
    pub title: &'a str,
    pub ground_truth: &'a NamedTrajectory,
    /// Up to 7 estimates (e.g. baseline and ICD-Net), drawn in this order.
    pub estimates: Vec<(&'a NamedTrajectory, RGBColor)>,
    /// Camera blackout interval [s] on the trajectories' clock, if any.
    pub blackout_s: Option<(f64, f64)>,
    pub simulated: bool,
}

/// Top view (x–y, equal aspect) on the left, x/y/z against time on the right.
pub fn plot_trajectories(path: &Path, fig: &TrajectoryFigure) -> Result<()> {
    let all: Vec<&NamedTrajectory> = std::iter::once(fig.ground_truth)
        .chain(fig.estimates.iter().map(|(t, _)| *t))
        .collect();
    check_inputs(fig, &all)?;
    let legend = legend(fig);
    let t_range = padded(all.iter().flat_map(|t| t.t_s.iter().copied()), 1e-3).expect("non-empty");
    let t_range = (t_range.start + 0.04 * (t_range.end - t_range.start) / 1.1)
        ..(t_range.end - 0.04 * (t_range.end - t_range.start) / 1.1);
    render(path, (2000, 1150), |root| {
        let body = header(root, fig.title, fig.simulated, None, &legend)?;
        let (bw, bh) = body.dim_in_pixel();
        let (left, right) = body.split_horizontally(bw * 46 / 100);
        draw_top_view(&left, bh, fig, &all)?;
        draw_time_panels(&right, fig, &all, t_range.clone())
    })
}

/// Equal stamp and position counts, finite values, an increasing blackout interval.
fn check_inputs(fig: &TrajectoryFigure, all: &[&NamedTrajectory]) -> Result<()> {
    for t in all {
        check_len(
            &format!("trajectory {:?} t / positions", t.name),
            t.t_s.len(),
            t.positions.len(),
        )?;
        check_finite(
            &t.name,
            t.t_s
                .iter()
                .copied()
                .chain(t.positions.iter().flat_map(|p| p.iter().copied())),
        )?;
    }
    if let Some((a, b)) = fig.blackout_s
        && !(a.is_finite() && b.is_finite() && a < b)
    {
        return Err(ExpError::Input(format!(
            "blackout interval {a}..{b} s is not an increasing finite interval"
        )));
    }
    Ok(())
}

/// Ground truth (dashed), the estimates, and the blackout band.
fn legend(fig: &TrajectoryFigure) -> Vec<(String, Swatch)> {
    let mut legend = vec![(
        fig.ground_truth.name.clone(),
        Swatch::Dashed(RGBColor(0, 0, 0)),
    )];
    legend.extend(
        fig.estimates
            .iter()
            .map(|(t, c)| (t.name.clone(), Swatch::Line(*c))),
    );
    if let Some((a, b)) = fig.blackout_s {
        legend.push((
            format!("camera blackout {a:.1}–{b:.1} s"),
            Swatch::Band(BLACKOUT_COLOR, 0.3),
        ));
    }
    legend
}

/// The top view (x–y, equal aspect) in `left` (`bh`: the body's height in pixels).
fn draw_top_view(
    left: &Area,
    bh: u32,
    fig: &TrajectoryFigure,
    all: &[&NamedTrajectory],
) -> DrawResult {
    let in_blackout = |t: f64| fig.blackout_s.is_some_and(|(a, b)| t >= a && t <= b);
    // Equal aspect: widen the shorter data range to the shape of the plotting area
    // (area minus label areas and margins, as set in `chart`).
    let plot_w = (left.dim_in_pixel().0 as f64 - Y_LABEL_AREA as f64 - 40.0).max(1.0);
    let plot_h = (bh as f64 - 70.0 - 24.0 - 40.0).max(1.0);
    let xr = padded(
        all.iter().flat_map(|t| t.positions.iter().map(|p| p.x)),
        0.5,
    )
    .expect("non-empty");
    let yr = padded(
        all.iter().flat_map(|t| t.positions.iter().map(|p| p.y)),
        0.5,
    )
    .expect("non-empty");
    let (dx, dy) = (xr.end - xr.start, yr.end - yr.start);
    let (xr, yr) = if dx / dy > plot_w / plot_h {
        let half = dx * plot_h / plot_w / 2.0;
        let mid = 0.5 * (yr.start + yr.end);
        (xr, (mid - half)..(mid + half))
    } else {
        let half = dy * plot_w / plot_h / 2.0;
        let mid = 0.5 * (xr.start + xr.end);
        ((mid - half)..(mid + half), yr)
    };
    let mut top = chart(
        left,
        xr,
        yr,
        Some("x [m]"),
        "y [m]",
        Some("top view (x–y)"),
        IntegerTicks::None,
    )?;
    if fig.blackout_s.is_some() {
        // A wide opaque light-grey trace under the blackout stretch of each estimate. Thick
        // polylines get spiky miter joins on noisy paths, so the trace is a chain of discs
        // (opaque, so overlaps do not darken), densified along each segment.
        let shade = RGBColor(214, 214, 214);
        for (t, _) in &fig.estimates {
            for run in runs(&t.t_s, &t.positions, in_blackout) {
                let mut pts: Vec<(f64, f64)> = Vec::new();
                for w in run.windows(2) {
                    for k in 0..8 {
                        let p = w[0].lerp(&w[1], k as f64 / 8.0);
                        pts.push((p.x, p.y));
                    }
                }
                if let Some(last) = run.last() {
                    pts.push((last.x, last.y));
                }
                top.draw_series(pts.into_iter().map(|p| Circle::new(p, 8, shade.filled())))?;
            }
        }
    }
    let gt: Vec<(f64, f64)> = fig
        .ground_truth
        .positions
        .iter()
        .map(|p| (p.x, p.y))
        .collect();
    draw_dashed(&mut top, &gt, BLACK)?;
    for (t, c) in &fig.estimates {
        top.draw_series(LineSeries::new(
            t.positions.iter().map(|p| (p.x, p.y)),
            c.stroke_width(2),
        ))?;
    }
    // Start marker of the ground truth, so the direction of travel is readable.
    if let Some(p0) = fig.ground_truth.positions.first() {
        let marker = EmptyElement::at((p0.x, p0.y))
            + Circle::new((0, 0), 7, BLACK.filled())
            + Text::new(
                "start",
                (10, -28),
                TextStyle::from((FONT, TICK_PX).into_font()).color(&BLACK),
            );
        top.draw_series(std::iter::once(marker))?;
    }
    Ok(())
}

/// x, y and z against time in `right`, the blackout shaded.
fn draw_time_panels(
    right: &Area,
    fig: &TrajectoryFigure,
    all: &[&NamedTrajectory],
    t_range: std::ops::Range<f64>,
) -> DrawResult {
    let panels = right.split_evenly((3, 1));
    for (k, (panel, axis)) in panels.iter().zip(["x", "y", "z"]).enumerate() {
        let y = padded(
            all.iter().flat_map(|t| t.positions.iter().map(|p| p[k])),
            0.2,
        )
        .expect("non-empty");
        let x_desc = (k == 2).then_some("time [s]");
        let mut c = chart(
            panel,
            t_range.clone(),
            y.clone(),
            x_desc,
            &format!("{axis} [m]"),
            None,
            IntegerTicks::None,
        )?;
        if let Some((a, b)) = fig.blackout_s {
            c.draw_series(std::iter::once(Rectangle::new(
                [(a, y.start), (b, y.end)],
                BLACKOUT_COLOR.mix(0.3).filled(),
            )))?;
        }
        let gt: Vec<(f64, f64)> = fig
            .ground_truth
            .t_s
            .iter()
            .zip(&fig.ground_truth.positions)
            .map(|(t, p)| (*t, p[k]))
            .collect();
        draw_dashed(&mut c, &gt, BLACK)?;
        for (t, col) in &fig.estimates {
            c.draw_series(LineSeries::new(
                t.t_s.iter().zip(&t.positions).map(|(tt, p)| (*tt, p[k])),
                col.stroke_width(2),
            ))?;
        }
    }
    Ok(())
}
