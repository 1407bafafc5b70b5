//! Figs. 4 and 5: top view (x–y, equal aspect) of ground truth and estimates beside the
//! per-axis positions over time; with a blackout, the interval is shaded in the time panels
//! and each estimate's blackout stretch traced in grey under it in the top view. The view is
//! the ground truth's (with a margin): a diverged estimate is clipped at the frame instead of
//! squashing the flight. Ground truth is drawn last so good estimates do not hide it; the end
//! of the stretch with network factors and each estimate's first pose are marked.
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
    /// Camera blackout interval \[s\] on the trajectories' clock, if any.
    pub blackout_s: Option<(f64, f64)>,
    /// End of the stretch with network factors \[s\] on the trajectories' clock, if any.
    pub nn_active_end_s: Option<f64>,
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
    let views = [view(fig, 0), view(fig, 1), view(fig, 2)];
    legend.extend(fig.estimates.iter().map(|(t, c)| {
        let leaves = t
            .positions
            .iter()
            .any(|p| (0..3).any(|k| !views[k].contains(&p[k])));
        let name = if leaves {
            format!("{} (leaves the view)", t.name)
        } else {
            t.name.clone()
        };
        (name, Swatch::Line(*c))
    }));
    if fig.nn_active_end_s.is_some() {
        legend.push((
            "end of the network factors".into(),
            Swatch::Dashed(RGBColor(90, 90, 90)),
        ));
    }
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
    let _ = all;
    let (xr, yr) = (view(fig, 0), view(fig, 1));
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
        xr.clone(),
        yr.clone(),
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
    let inside = |p: &Vector3<f64>| xr.contains(&p.x) && yr.contains(&p.y);
    for (t, c) in &fig.estimates {
        for piece in inside_runs(&t.positions, inside) {
            top.draw_series(LineSeries::new(
                piece.iter().map(|p| (p.x, p.y)),
                c.stroke_width(2),
            ))?;
        }
    }
    let gt: Vec<(f64, f64)> = fig
        .ground_truth
        .positions
        .iter()
        .map(|p| (p.x, p.y))
        .collect();
    draw_dashed(&mut top, &gt, BLACK)?;
    draw_top_markers(&mut top, fig, &inside)
}

/// The ground truth's start, each estimate's first pose (in its colour, the earliest
/// labelled with its time), and the ground-truth position where the network factors end.
fn draw_top_markers(
    top: &mut Chart,
    fig: &TrajectoryFigure,
    inside: &dyn Fn(&Vector3<f64>) -> bool,
) -> DrawResult {
    if let Some(p0) = fig.ground_truth.positions.first() {
        let marker = EmptyElement::at((p0.x, p0.y)) + Circle::new((0, 0), 7, BLACK.filled());
        top.draw_series(std::iter::once(marker))?;
        draw_label(top, (p0.x, p0.y), "start (ground truth)", 10)?;
    }
    let earliest = fig
        .estimates
        .iter()
        .filter_map(|(t, _)| t.t_s.first().copied())
        .reduce(f64::min);
    let mut labelled = false;
    for (t, c) in &fig.estimates {
        let (Some(p), Some(&t0)) = (t.positions.first(), t.t_s.first()) else {
            continue;
        };
        if !inside(p) {
            continue;
        }
        let marker = EmptyElement::at((p.x, p.y))
            + Circle::new((0, 0), 7, c.filled())
            + Circle::new((0, 0), 7, BLACK.stroke_width(1));
        top.draw_series(std::iter::once(marker))?;
        if !labelled && Some(t0) == earliest {
            labelled = true;
            draw_label(top, (p.x, p.y), &format!("first estimate ({t0:.1} s)"), -40)?;
        }
    }
    if let Some(te) = fig.nn_active_end_s {
        let gt = fig.ground_truth;
        let i = gt.t_s.partition_point(|&t| t < te).min(gt.t_s.len() - 1);
        let p = gt.positions[i];
        let marker = EmptyElement::at((p.x, p.y)) + TriangleMarker::new((0, 0), 9, BLACK.filled());
        top.draw_series(std::iter::once(marker))?;
        draw_label(
            top,
            (p.x, p.y),
            &format!("network factors end ({te:.1} s)"),
            14,
        )?;
    }
    Ok(())
}

/// `text` beside the data point `at`, `dy` pixels below it, on a white box so crossing
/// traces do not make it unreadable; to the point's left when it would run past the panel's
/// right edge.
fn draw_label(top: &mut Chart, at: (f64, f64), text: &str, dy: i32) -> DrawResult {
    let w = (text.chars().count() as f64 * 0.58 * TICK_PX as f64) as i32 + 8;
    let h = TICK_PX as i32 + 6;
    let right_edge = top.plotting_area().get_pixel_range().0.end;
    let x0 = if top.backend_coord(&at).0 + 14 + w > right_edge {
        -14 - w
    } else {
        10
    };
    let element = EmptyElement::at(at)
        + Rectangle::new(
            [(x0, dy - 3), (x0 + w, dy + h - 3)],
            WHITE.mix(0.85).filled(),
        )
        + Text::new(
            text.to_string(),
            (x0 + 4, dy),
            TextStyle::from((FONT, TICK_PX).into_font()).color(&BLACK),
        );
    top.draw_series(std::iter::once(element))?;
    Ok(())
}

/// Maximal runs of consecutive points with `inside` (a clipped polyline's pieces).
fn inside_runs(p: &[Vector3<f64>], inside: impl Fn(&Vector3<f64>) -> bool) -> Vec<&[Vector3<f64>]> {
    p.split(|q| !inside(q)).filter(|r| !r.is_empty()).collect()
}

/// The plotted range of position axis `k`: the ground truth's with a margin of a quarter of
/// its extent (at least 1 m), widened to take in estimates that stay within it.
fn view(fig: &TrajectoryFigure, k: usize) -> std::ops::Range<f64> {
    let gt = padded(fig.ground_truth.positions.iter().map(|p| p[k]), 0.0).expect("non-empty");
    let margin = (0.25 * (gt.end - gt.start)).max(1.0);
    let limit = (gt.start - margin)..(gt.end + margin);
    let estimates = fig
        .estimates
        .iter()
        .flat_map(|(t, _)| t.positions.iter().map(move |p| p[k]))
        .filter(|v| limit.contains(v));
    let all = padded(
        fig.ground_truth
            .positions
            .iter()
            .map(|p| p[k])
            .chain(estimates),
        0.3,
    )
    .expect("non-empty");
    all.start.max(limit.start)..all.end.min(limit.end)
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
        let _ = all;
        let y = view(fig, k);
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
        if let Some(te) = fig.nn_active_end_s {
            draw_dashed(&mut c, &[(te, y.start), (te, y.end)], RGBColor(90, 90, 90))?;
        }
        for (t, col) in &fig.estimates {
            let pts: Vec<(f64, f64)> = t
                .t_s
                .iter()
                .zip(&t.positions)
                .map(|(tt, p)| (*tt, p[k]))
                .collect();
            for piece in pts.split(|q| !y.contains(&q.1)).filter(|r| !r.is_empty()) {
                c.draw_series(LineSeries::new(piece.iter().copied(), col.stroke_width(2)))?;
            }
        }
        let gt: Vec<(f64, f64)> = fig
            .ground_truth
            .t_s
            .iter()
            .zip(&fig.ground_truth.positions)
            .map(|(t, p)| (*t, p[k]))
            .collect();
        draw_dashed(&mut c, &gt, BLACK)?;
    }
    Ok(())
}
