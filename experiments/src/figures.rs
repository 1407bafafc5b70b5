//! PNG figures with plotters (bitmap backend, DejaVu Sans embedded and registered once, so the
//! output does not depend on system fonts and needs no system libraries).
//!
//! * [`plot_xyz_bands`]: x/y/z of ground truth vs prediction over time with ±1σ bands, three
//!   stacked panels (the paper's Fig. 3).
//! * [`plot_trajectories`]: top view (x–y, equal aspect) of ground truth and estimates plus
//!   per-axis panels over time (the paper's Fig. 4); with `blackout_s` set, the blackout
//!   interval is shaded in the time panels and the estimates' blackout stretch is traced in
//!   grey under them in the top view (the paper's Fig. 5).
//! * [`plot_training_curves`]: per-term losses (log y) and learning rate against epoch, with
//!   the phase boundary, from a training run's metrics CSV ([`TrainingMetrics`]).
//! * [`plot_calibration`]: expected vs observed coverage of the predicted σ per axis.
//! * [`plot_log_lines`]: values on a log y axis against a numeric or categorical x, one
//!   marked line (or marker set) per series (the ablation and the blackout-length sweep).
//!
//! Every figure has a title, axis labels with units and a legend. Legends are drawn in a row
//! under the title rather than inside the plot, so they can never hide data; a
//! "SIMULATED DATA" line is added under the title when the data is simulated. Files are
//! rendered to a hidden temporary `.png` beside the target and renamed over it, so a reader
//! never sees a partial image. Lines are 2 px on figures rendered at about twice the print
//! size, which avoids the gaps plotters' bitmap backend leaves on steep 2 px segments at
//! small sizes (rust-notes §4).

use crate::error::{ExpError, Result};
use crate::metrics::CalibrationPoint;
use nalgebra::Vector3;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

type DrawResult<T = ()> = std::result::Result<T, Box<dyn std::error::Error>>;
type Area<'b> = DrawingArea<BitMapBackend<'b>, Shift>;
type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

const FONT: &str = "sans-serif";
const TITLE_PX: u32 = 34;
const BADGE_PX: u32 = 26;
const LEGEND_PX: u32 = 24;
const LABEL_PX: u32 = 24;
const TICK_PX: u32 = 20;
/// Width of every y label area, so stacked panels share the same plotting-area left edge.
const Y_LABEL_AREA: u32 = 110;
const SUBTITLE_PX: u32 = 22;

/// Colours: ground truth, prediction / ICD, baseline, per-axis x/y/z, shading.
pub const GT_COLOR: RGBColor = RGBColor(31, 119, 180);
pub const PRED_COLOR: RGBColor = RGBColor(214, 39, 40);
pub const BASELINE_COLOR: RGBColor = RGBColor(255, 127, 14);
pub const ICD_COLOR: RGBColor = RGBColor(44, 160, 44);
const AXIS_COLORS: [RGBColor; 3] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
];
const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];
const BLACKOUT_COLOR: RGBColor = RGBColor(120, 120, 120);

/// Registers the embedded DejaVu Sans under plotters' "sans-serif" family (once per process).
fn ensure_fonts() -> Result<()> {
    static FONTS: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    FONTS
        .get_or_init(|| {
            plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
                .and_then(|_| {
                    plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold())
                })
                .map_err(|_| "the embedded DejaVu Sans font could not be loaded".to_string())
        })
        .clone()
        .map_err(|message| ExpError::Figure {
            path: PathBuf::new(),
            message,
        })
}

/// Renders into `.NAME.PID.tmp.png` beside `path` (the encoder picks the format from the
/// extension, so the temporary name must end in `.png`) and renames it over `path`.
fn render(path: &Path, size: (u32, u32), draw: impl FnOnce(&Area) -> DrawResult) -> Result<()> {
    let fig_err = |message: String| ExpError::Figure {
        path: path.to_path_buf(),
        message,
    };
    if path.extension().and_then(|e| e.to_str()) != Some("png") {
        return Err(fig_err(
            "figures are PNG files: the path must end in .png".into(),
        ));
    }
    ensure_fonts()?;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| ExpError::io(dir, e))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp.png", std::process::id()));
    let drawn = (|| -> DrawResult {
        let root = BitMapBackend::new(&tmp, size).into_drawing_area();
        root.fill(&WHITE)?;
        draw(&root)?;
        root.present()?;
        Ok(())
    })();
    let result = drawn
        .map_err(|e| fig_err(e.to_string()))
        .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| ExpError::io(path, e)));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// What a legend entry looks like.
#[derive(Debug, Clone, Copy)]
enum Swatch {
    Line(RGBColor),
    Dashed(RGBColor),
    Band(RGBColor, f64),
}

/// Title (bold, centred), an optional red "SIMULATED DATA" line, an optional grey subtitle
/// (how to read the figure) and a legend row; returns the area below them.
fn header<'b>(
    root: &Area<'b>,
    title: &str,
    simulated: bool,
    subtitle: Option<&str>,
    legend: &[(String, Swatch)],
) -> DrawResult<Area<'b>> {
    let (w, _) = root.dim_in_pixel();
    // Legend entries wrap onto as many centred rows as the width needs.
    let font = TextStyle::from((FONT, LEGEND_PX).into_font());
    let (swatch_w, gap) = (44i32, 36i32);
    let mut rows: Vec<Vec<(usize, i32)>> = Vec::new();
    let mut row_w = 0i32;
    for (k, (label, _)) in legend.iter().enumerate() {
        let width = root
            .estimate_text_size(label, &font)
            .map(|(tw, _)| tw as i32 + swatch_w + 10)?;
        match rows.last_mut() {
            Some(row) if row_w + gap + width <= w as i32 - 40 => {
                row.push((k, width));
                row_w += gap + width;
            }
            _ => {
                rows.push(vec![(k, width)]);
                row_w = width;
            }
        }
    }
    let mut h = 14 + TITLE_PX + 10;
    if simulated {
        h += BADGE_PX + 8;
    }
    if subtitle.is_some() {
        h += SUBTITLE_PX + 8;
    }
    h += rows.len() as u32 * (LEGEND_PX + 14);
    let (top, body) = root.split_vertically(h);
    let centre = |size: u32, style: FontStyle| {
        TextStyle::from((FONT, size).into_font().style(style))
            .pos(Pos::new(HPos::Center, VPos::Top))
    };
    let mut y = 14i32;
    top.draw(&Text::new(
        title.to_string(),
        (w as i32 / 2, y),
        centre(TITLE_PX, FontStyle::Bold),
    ))?;
    y += (TITLE_PX + 10) as i32;
    if simulated {
        let style = centre(BADGE_PX, FontStyle::Bold).color(&RED);
        top.draw(&Text::new(
            "SIMULATED DATA (not a real recording)",
            (w as i32 / 2, y),
            style,
        ))?;
        y += (BADGE_PX + 8) as i32;
    }
    if let Some(sub) = subtitle {
        let style = centre(SUBTITLE_PX, FontStyle::Normal).color(&RGBColor(90, 90, 90));
        top.draw(&Text::new(sub.to_string(), (w as i32 / 2, y), style))?;
        y += (SUBTITLE_PX + 8) as i32;
    }
    for row in &rows {
        let total: i32 = row.iter().map(|(_, wd)| wd).sum::<i32>() + gap * (row.len() as i32 - 1);
        let mut x = (w as i32 - total).max(0) / 2;
        let yc = y + LEGEND_PX as i32 / 2;
        for &(k, width) in row {
            let (label, swatch) = &legend[k];
            match *swatch {
                Swatch::Line(c) => {
                    top.draw(&PathElement::new(
                        vec![(x, yc), (x + swatch_w, yc)],
                        c.stroke_width(3),
                    ))?;
                }
                Swatch::Dashed(c) => {
                    for k in 0..3 {
                        let x0 = x + k * 16;
                        top.draw(&PathElement::new(
                            vec![(x0, yc), (x0 + 10, yc)],
                            c.stroke_width(3),
                        ))?;
                    }
                }
                Swatch::Band(c, alpha) => {
                    top.draw(&Rectangle::new(
                        [(x, yc - 9), (x + swatch_w, yc + 9)],
                        c.mix(alpha).filled(),
                    ))?;
                }
            }
            let style = font.pos(Pos::new(HPos::Left, VPos::Center));
            top.draw(&Text::new(label.clone(), (x + swatch_w + 10, yc), style))?;
            x += width + gap;
        }
        y += (LEGEND_PX + 14) as i32;
    }
    Ok(body)
}

/// Which axes get integer tick labels (epochs, percentages) instead of plotters' default.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum IntegerTicks {
    None,
    X,
    XY,
}

/// A chart with labelled axes on `area`.
fn chart<'a, 'b>(
    area: &'a Area<'b>,
    x: Range<f64>,
    y: Range<f64>,
    x_desc: Option<&str>,
    y_desc: &str,
    caption: Option<&str>,
    integer_ticks: IntegerTicks,
) -> DrawResult<Chart<'a, 'b>> {
    let mut builder = ChartBuilder::on(area);
    builder
        .margin(12)
        .margin_right(28)
        .x_label_area_size(if x_desc.is_some() { 70 } else { 40 })
        .y_label_area_size(Y_LABEL_AREA);
    if let Some(c) = caption {
        builder.caption(c, (FONT, LABEL_PX + 2));
    }
    let mut chart = builder.build_cartesian_2d(x, y)?;
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(y_desc)
        .axis_desc_style((FONT, LABEL_PX))
        .label_style((FONT, TICK_PX))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(205, 205, 205))
        .x_labels(10)
        .y_labels(7);
    if let Some(xd) = x_desc {
        mesh.x_desc(xd);
    }
    let int_fmt = |v: &f64| format!("{v:.0}");
    if integer_ticks != IntegerTicks::None {
        mesh.x_label_formatter(&int_fmt);
    }
    if integer_ticks == IntegerTicks::XY {
        mesh.y_label_formatter(&int_fmt);
    }
    mesh.draw()?;
    Ok(chart)
}

/// `[lo, hi]` of finite values, widened by 5 % of the span on each side (and to a minimum
/// span, so a constant series still gets a readable axis).
fn padded(values: impl IntoIterator<Item = f64>, min_span: f64) -> Option<Range<f64>> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.into_iter().filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return None;
    }
    let span = (hi - lo).max(min_span);
    let mid = 0.5 * (lo + hi);
    let (lo, hi) = (lo.min(mid - span / 2.0), hi.max(mid + span / 2.0));
    Some((lo - 0.05 * span)..(hi + 0.05 * span))
}

fn check_finite(what: &str, values: impl IntoIterator<Item = f64>) -> Result<()> {
    if values.into_iter().all(f64::is_finite) {
        Ok(())
    } else {
        Err(ExpError::Input(format!(
            "figure input {what} contains a non-finite value"
        )))
    }
}

fn check_len(what: &str, a: usize, b: usize) -> Result<()> {
    if a == b && a > 0 {
        Ok(())
    } else {
        Err(ExpError::Input(format!(
            "figure input {what}: lengths {a} and {b} must be equal and non-zero"
        )))
    }
}

/// Input of [`plot_xyz_bands`]: ground truth (any rate) and predictions with per-axis σ.
#[derive(Debug, Clone, Copy)]
pub struct XyzBandsFigure<'a> {
    pub title: &'a str,
    pub gt_t_s: &'a [f64],
    pub gt: &'a [Vector3<f64>],
    pub pred_t_s: &'a [f64],
    pub pred: &'a [Vector3<f64>],
    /// One standard deviation per axis [m] (for network-only positions, the square root of
    /// the accumulated variances, see [`crate::metrics::integrate_variances`]).
    pub pred_sigma: &'a [Vector3<f64>],
    pub simulated: bool,
}

/// The paper's Fig. 3: three stacked panels (x, y, z) of GT (solid) vs prediction (dashed)
/// with a shaded ±1σ band, against time.
pub fn plot_xyz_bands(path: &Path, fig: &XyzBandsFigure) -> Result<()> {
    check_len("ground truth t / positions", fig.gt_t_s.len(), fig.gt.len())?;
    check_len(
        "prediction t / positions",
        fig.pred_t_s.len(),
        fig.pred.len(),
    )?;
    check_len(
        "prediction positions / sigmas",
        fig.pred.len(),
        fig.pred_sigma.len(),
    )?;
    check_finite("times", fig.gt_t_s.iter().chain(fig.pred_t_s).copied())?;
    check_finite(
        "positions",
        fig.gt
            .iter()
            .chain(fig.pred)
            .chain(fig.pred_sigma)
            .flat_map(|v| v.iter().copied()),
    )?;
    if fig.pred_sigma.iter().any(|s| s.iter().any(|&x| x < 0.0)) {
        return Err(ExpError::Input(
            "figure input sigma contains a negative value".into(),
        ));
    }
    let t_range =
        padded(fig.gt_t_s.iter().chain(fig.pred_t_s).copied(), 1e-3).expect("non-empty, checked");
    let t_range = (t_range.start + 0.04 * (t_range.end - t_range.start) / 1.1)
        ..(t_range.end - 0.04 * (t_range.end - t_range.start) / 1.1);
    let legend = vec![
        ("ground truth".to_string(), Swatch::Line(GT_COLOR)),
        ("prediction".to_string(), Swatch::Dashed(PRED_COLOR)),
        ("±1σ".to_string(), Swatch::Band(PRED_COLOR, 0.2)),
    ];
    render(path, (1600, 1300), |root| {
        let body = header(root, fig.title, fig.simulated, None, &legend)?;
        let panels = body.split_evenly((3, 1));
        for (k, (panel, axis)) in panels.iter().zip(["x", "y", "z"]).enumerate() {
            let vals = fig.gt.iter().map(|p| p[k]).chain(
                fig.pred
                    .iter()
                    .zip(fig.pred_sigma)
                    .flat_map(|(p, s)| [p[k] - s[k], p[k] + s[k]]),
            );
            let y = padded(vals, 0.1).expect("non-empty, checked");
            let x_desc = (k == 2).then_some("time [s]");
            let mut c = chart(
                panel,
                t_range.clone(),
                y,
                x_desc,
                &format!("{axis} [m]"),
                None,
                IntegerTicks::None,
            )?;
            let mut band: Vec<(f64, f64)> = fig
                .pred_t_s
                .iter()
                .zip(fig.pred.iter().zip(fig.pred_sigma))
                .map(|(t, (p, s))| (*t, p[k] + s[k]))
                .collect();
            band.extend(
                fig.pred_t_s
                    .iter()
                    .zip(fig.pred.iter().zip(fig.pred_sigma))
                    .rev()
                    .map(|(t, (p, s))| (*t, p[k] - s[k])),
            );
            c.draw_series(std::iter::once(Polygon::new(
                band,
                PRED_COLOR.mix(0.2).filled(),
            )))?;
            c.draw_series(LineSeries::new(
                fig.gt_t_s.iter().zip(fig.gt).map(|(t, p)| (*t, p[k])),
                GT_COLOR.stroke_width(2),
            ))?;
            let pred: Vec<(f64, f64)> = fig
                .pred_t_s
                .iter()
                .zip(fig.pred)
                .map(|(t, p)| (*t, p[k]))
                .collect();
            c.draw_series(DashedLineSeries::new(
                pred,
                14,
                8,
                PRED_COLOR.stroke_width(3),
            ))?;
        }
        Ok(())
    })
}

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
    for t in &all {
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
    let t_range = padded(all.iter().flat_map(|t| t.t_s.iter().copied()), 1e-3).expect("non-empty");
    let t_range = (t_range.start + 0.04 * (t_range.end - t_range.start) / 1.1)
        ..(t_range.end - 0.04 * (t_range.end - t_range.start) / 1.1);
    let in_blackout = |t: f64| fig.blackout_s.is_some_and(|(a, b)| t >= a && t <= b);
    render(path, (2000, 1150), |root| {
        let body = header(root, fig.title, fig.simulated, None, &legend)?;
        let (bw, bh) = body.dim_in_pixel();
        let (left, right) = body.split_horizontally(bw * 46 / 100);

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
            &left,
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
    })
}

/// Draws a dashed polyline at full resolution: 12-px dashes every 20 px of on-screen arc
/// length, each dash a solid piece of the original curve. (plotters' `DashedLineSeries`
/// restarts its pattern on every segment, so a dense series such as 500-Hz ground truth comes
/// out solid wherever segments are shorter than a dash.)
fn draw_dashed(chart: &mut Chart, pts: &[(f64, f64)], color: RGBColor) -> DrawResult {
    const DASH_PX: f64 = 12.0;
    const PERIOD_PX: f64 = 20.0;
    if pts.len() < 2 {
        return Ok(());
    }
    let px: Vec<(f64, f64)> = pts
        .iter()
        .map(|p| {
            let q = chart.backend_coord(p);
            (q.0 as f64, q.1 as f64)
        })
        .collect();
    let mut arc = Vec::with_capacity(pts.len());
    arc.push(0.0);
    for w in px.windows(2) {
        let d = ((w[1].0 - w[0].0).powi(2) + (w[1].1 - w[0].1).powi(2)).sqrt();
        arc.push(arc.last().copied().unwrap_or(0.0) + d);
    }
    let total = *arc.last().unwrap_or(&0.0);
    // The data point at arc length `s` (linear between the neighbouring samples).
    let at = |s: f64| {
        let i = arc.partition_point(|&l| l <= s).clamp(1, pts.len() - 1);
        let (l0, l1) = (arc[i - 1], arc[i]);
        let f = if l1 > l0 {
            ((s - l0) / (l1 - l0)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (a, b) = (pts[i - 1], pts[i]);
        (a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1))
    };
    let mut start = 0.0;
    while start < total {
        let end = (start + DASH_PX).min(total);
        let mut piece = vec![at(start)];
        let (i0, i1) = (
            arc.partition_point(|&l| l <= start),
            arc.partition_point(|&l| l < end),
        );
        piece.extend_from_slice(&pts[i0..i1.max(i0)]);
        piece.push(at(end));
        chart.draw_series(LineSeries::new(piece, color.stroke_width(2)))?;
        start += PERIOD_PX;
    }
    Ok(())
}

/// Maximal runs of consecutive points whose stamp satisfies `keep`.
fn runs<'p>(
    t: &[f64],
    p: &'p [Vector3<f64>],
    keep: impl Fn(f64) -> bool,
) -> Vec<&'p [Vector3<f64>]> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, &ti) in t.iter().enumerate() {
        match (keep(ti), start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                out.push(&p[s..i]);
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push(&p[s..]);
    }
    out
}

/// A training run's per-epoch metrics, read from its CSV. Column names come from the header:
/// `epoch` is required; `lr` or `learning_rate` is the learning rate; `phase`, if present,
/// gives the training phase (its change marks the phase boundary); every other column is a
/// loss term unless its name marks it as a time or count (see [`TrainingMetrics::is_loss_column`]).
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingMetrics {
    pub path: PathBuf,
    pub epoch: Vec<f64>,
    /// Loss columns in header order; `NaN` where a field was empty.
    pub losses: Vec<(String, Vec<f64>)>,
    pub lr: Option<Vec<f64>>,
    pub phase: Option<Vec<f64>>,
    /// Columns present but not plotted (times, counts).
    pub skipped_columns: Vec<String>,
}

impl TrainingMetrics {
    /// Whether a column (other than epoch / lr / phase) is plotted as a loss: names that read
    /// as times, counts or rates of samples are not.
    pub fn is_loss_column(name: &str) -> bool {
        let n = name.to_ascii_lowercase();
        let not_loss = [
            "time",
            "seconds",
            "duration",
            "elapsed",
            "samples",
            "step",
            "batch",
            "count",
            "throughput",
        ];
        !(not_loss.iter().any(|w| n.contains(w)) || n.ends_with("_s") || n.ends_with("_ms"))
    }

    /// Reads a comma-separated metrics file with a header row. Empty fields are missing values;
    /// anything else must be a number. Errors name file, line and column.
    pub fn read_csv(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| ExpError::io(path, e))?;
        Self::parse_csv(&text, path)
    }

    /// Parses metrics CSV text; `path` is used in messages.
    pub fn parse_csv(text: &str, path: &Path) -> Result<Self> {
        let file_err = |m: String| ExpError::File {
            path: path.into(),
            message: m,
        };
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#'));
        let (_, header) = lines
            .next()
            .ok_or_else(|| file_err("empty metrics file (no header row)".into()))?;
        let names: Vec<String> = header
            .trim_end_matches('\r')
            .split(',')
            .map(|s| s.trim().to_string())
            .collect();
        let find = |cands: &[&str]| {
            names
                .iter()
                .position(|n| cands.iter().any(|c| n.eq_ignore_ascii_case(c)))
        };
        let i_epoch = find(&["epoch"]).ok_or_else(|| {
            file_err(format!(
                "no `epoch` column in the header (columns: {})",
                names.join(", ")
            ))
        })?;
        let i_lr = find(&["lr", "learning_rate"]);
        let i_phase = find(&["phase"]);
        for (i, n) in names.iter().enumerate() {
            if n.is_empty() {
                return Err(file_err(format!("header column {} has no name", i + 1)));
            }
            if names[..i].contains(n) {
                return Err(file_err(format!("header names column {n:?} twice")));
            }
        }
        let mut cols: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
        for (ln, line) in lines {
            let fields: Vec<&str> = line.trim_end_matches('\r').split(',').collect();
            if fields.len() != names.len() {
                return Err(ExpError::parse(
                    path,
                    ln + 1,
                    format!("{} fields, the header has {}", fields.len(), names.len()),
                ));
            }
            for (j, f) in fields.iter().enumerate() {
                let f = f.trim();
                let v = if f.is_empty() {
                    f64::NAN
                } else {
                    f.parse::<f64>().map_err(|_| {
                        ExpError::parse(
                            path,
                            ln + 1,
                            format!("column {:?}: {f:?} is not a number", names[j]),
                        )
                    })?
                };
                if j == i_epoch && !v.is_finite() {
                    return Err(ExpError::parse(
                        path,
                        ln + 1,
                        "the epoch field must be a finite number",
                    ));
                }
                cols[j].push(v);
            }
        }
        if cols[i_epoch].is_empty() {
            return Err(file_err("no data rows after the header".into()));
        }
        let mut losses = Vec::new();
        let mut skipped = Vec::new();
        for (j, n) in names.iter().enumerate() {
            if j == i_epoch || Some(j) == i_lr || Some(j) == i_phase {
                continue;
            }
            if Self::is_loss_column(n) {
                losses.push((n.clone(), cols[j].clone()));
            } else {
                skipped.push(n.clone());
            }
        }
        Ok(TrainingMetrics {
            path: path.into(),
            epoch: cols[i_epoch].clone(),
            losses,
            lr: i_lr.map(|i| cols[i].clone()),
            phase: i_phase.map(|i| cols[i].clone()),
            skipped_columns: skipped,
        })
    }

    /// Epoch boundaries where `phase` changes: midway between the last epoch of one phase and
    /// the first of the next.
    pub fn phase_boundaries(&self) -> Vec<f64> {
        let Some(ph) = &self.phase else {
            return Vec::new();
        };
        (1..ph.len())
            .filter(|&i| ph[i].is_finite() && ph[i - 1].is_finite() && ph[i] != ph[i - 1])
            .map(|i| 0.5 * (self.epoch[i - 1] + self.epoch[i]))
            .collect()
    }
}

/// Consecutive finite `(x, y)` runs (missing values break the line instead of joining across).
fn finite_runs(x: &[f64], y: &[f64], positive: bool) -> Vec<Vec<(f64, f64)>> {
    let mut out = vec![Vec::new()];
    for (&a, &b) in x.iter().zip(y) {
        if b.is_finite() && (!positive || b > 0.0) {
            out.last_mut().expect("non-empty").push((a, b));
        } else if !out.last().expect("non-empty").is_empty() {
            out.push(Vec::new());
        }
    }
    out.retain(|r| !r.is_empty());
    out
}

fn log_range(values: impl IntoIterator<Item = f64>) -> Option<Range<f64>> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.into_iter().filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    (lo <= hi).then(|| {
        let (l, h) = (lo.log10().floor(), hi.log10().ceil());
        let h = if h <= l { l + 1.0 } else { h };
        10f64.powf(l)..10f64.powf(h)
    })
}

/// Loss columns grouped by term: `train_X` and `val_X` share term `X` (other names are their
/// own term). Returns the terms in order of first appearance and, per column, its colour (by
/// term) and whether it is drawn dashed (validation).
fn loss_styles(losses: &[(String, Vec<f64>)]) -> (Vec<String>, Vec<(RGBColor, bool)>) {
    let split = |n: &str| -> (String, bool) {
        if let Some(t) = n.strip_prefix("train_") {
            (t.to_string(), false)
        } else if let Some(t) = n.strip_prefix("val_") {
            (t.to_string(), true)
        } else {
            (n.to_string(), false)
        }
    };
    let mut terms: Vec<String> = Vec::new();
    let styles = losses
        .iter()
        .map(|(n, _)| {
            let (t, dashed) = split(n);
            let k = terms.iter().position(|x| *x == t).unwrap_or_else(|| {
                terms.push(t);
                terms.len() - 1
            });
            (PALETTE[k % PALETTE.len()], dashed)
        })
        .collect();
    (terms, styles)
}

/// A line as gap-free runs of points, its colour, and whether it is dashed.
type StyledRuns = (Vec<Vec<(f64, f64)>>, RGBColor, bool);

/// A panel with a log-scale y axis: lines (each a list of gap-free runs, in one colour) and
/// dashed vertical lines at `boundaries` (phase changes). `x_desc` only on the bottom panel.
fn log_y_panel(
    area: &Area,
    x: Range<f64>,
    y: Range<f64>,
    x_desc: Option<&str>,
    y_desc: &str,
    series: &[StyledRuns],
    boundaries: &[f64],
) -> DrawResult {
    let mut c = ChartBuilder::on(area)
        .margin(12)
        .margin_right(28)
        .x_label_area_size(if x_desc.is_some() { 70 } else { 40 })
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(x, y.clone().log_scale())?;
    let mut mesh = c.configure_mesh();
    mesh.y_desc(y_desc)
        .axis_desc_style((FONT, LABEL_PX))
        .label_style((FONT, TICK_PX))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(205, 205, 205))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .x_label_formatter(&|v| format!("{v:.0}"));
    if let Some(d) = x_desc {
        mesh.x_desc(d);
    }
    mesh.draw()?;
    for (runs, color, dashed) in series {
        for run in runs {
            if *dashed {
                c.draw_series(DashedLineSeries::new(
                    run.clone(),
                    12,
                    8,
                    color.stroke_width(2),
                ))?;
            } else {
                c.draw_series(LineSeries::new(run.clone(), color.stroke_width(2)))?;
            }
        }
    }
    for &b in boundaries {
        c.draw_series(DashedLineSeries::new(
            vec![(b, y.start), (b, y.end)],
            10,
            6,
            RGBColor(100, 100, 100).stroke_width(2),
        ))?;
    }
    Ok(())
}
/// Options of [`plot_training_curves`].
#[derive(Debug, Clone, Default)]
pub struct TrainingCurvesOptions {
    /// Phase boundaries [epochs] to mark in addition to those found in a `phase` column
    /// (e.g. 100.5 for the paper schedule).
    pub extra_phase_boundaries: Vec<f64>,
    pub simulated: bool,
}

/// Loss terms on a log scale (all-positive columns), signed terms (e.g. a Gaussian NLL, which
/// goes negative) on a linear panel, and the learning rate (log scale), against epoch.
pub fn plot_training_curves(
    path: &Path,
    title: &str,
    m: &TrainingMetrics,
    opts: &TrainingCurvesOptions,
) -> Result<()> {
    // Columns without a single value (e.g. a validation term never logged) are not drawn.
    let drawable: Vec<(usize, &(String, Vec<f64>))> = m
        .losses
        .iter()
        .enumerate()
        .filter(|(_, (_, v))| v.iter().any(|x| x.is_finite()))
        .collect();
    if drawable.is_empty() {
        return Err(ExpError::File {
            path: m.path.clone(),
            message: "no loss column with any value to plot".into(),
        });
    }
    let (positive, signed): (Vec<_>, Vec<_>) = drawable
        .into_iter()
        .partition(|(_, (_, v))| v.iter().filter(|x| x.is_finite()).all(|x| *x > 0.0));
    let lr =
        m.lr.as_ref()
            .filter(|v| v.iter().any(|x| x.is_finite() && *x > 0.0));
    let mut boundaries = m.phase_boundaries();
    boundaries.extend(opts.extra_phase_boundaries.iter().copied());
    // One colour per loss term, solid for training and dashed for validation: with ten or
    // more columns, a colour per column would repeat and the pairs would be hard to match.
    let (terms, styles) = loss_styles(&m.losses);
    let mut legend: Vec<(String, Swatch)> = terms
        .iter()
        .zip(PALETTE.iter().cycle())
        .map(|(t, c)| (t.clone(), Swatch::Line(*c)))
        .collect();
    if styles.iter().any(|(_, dashed)| *dashed) {
        legend.push((
            "training (solid)".into(),
            Swatch::Line(RGBColor(70, 70, 70)),
        ));
        legend.push((
            "validation (dashed)".into(),
            Swatch::Dashed(RGBColor(70, 70, 70)),
        ));
    }
    if lr.is_some() {
        legend.push(("learning rate".into(), Swatch::Line(BLACK)));
    }
    if !boundaries.is_empty() {
        legend.push((
            "phase boundary".into(),
            Swatch::Dashed(RGBColor(100, 100, 100)),
        ));
    }
    let x = padded(m.epoch.iter().copied(), 1.0).expect("epochs checked non-empty");
    let x = (x.start + 0.04 * (x.end - x.start) / 1.1)..(x.end - 0.04 * (x.end - x.start) / 1.1);
    let n_panels = usize::from(!positive.is_empty())
        + usize::from(!signed.is_empty())
        + usize::from(lr.is_some());
    let height = 380 + 330 * n_panels as u32;
    render(path, (1600, height), |root| {
        let body = header(root, title, opts.simulated, None, &legend)?;
        let panels = body.split_evenly((n_panels, 1));
        let mut next = panels.iter();
        let last_x_desc = |i: usize| (i + 1 == n_panels).then_some("epoch");
        let mut i_panel = 0usize;
        let draw_boundaries = |c: &mut Chart, y: &Range<f64>| -> DrawResult {
            for &b in &boundaries {
                c.draw_series(DashedLineSeries::new(
                    vec![(b, y.start), (b, y.end)],
                    10,
                    6,
                    RGBColor(100, 100, 100).stroke_width(2),
                ))?;
            }
            Ok(())
        };
        if !positive.is_empty() {
            let area = next.next().expect("panel count");
            let y = log_range(positive.iter().flat_map(|(_, (_, v))| v.iter().copied()))
                .expect("positive values");
            let series: Vec<_> = positive
                .iter()
                .map(|&(i, (_, v))| (finite_runs(&m.epoch, v, true), styles[i].0, styles[i].1))
                .collect();
            log_y_panel(
                area,
                x.clone(),
                y,
                last_x_desc(i_panel),
                "loss (log scale)",
                &series,
                &boundaries,
            )?;
            i_panel += 1;
        }
        if !signed.is_empty() {
            let area = next.next().expect("panel count");
            let y = padded(
                signed.iter().flat_map(|(_, (_, v))| v.iter().copied()),
                1e-6,
            )
            .expect("finite values");
            let mut c = chart(
                area,
                x.clone(),
                y.clone(),
                last_x_desc(i_panel),
                "loss (signed terms)",
                None,
                IntegerTicks::X,
            )?;
            for &(i, (_, v)) in &signed {
                let (color, dashed) = styles[i];
                for run in finite_runs(&m.epoch, v, false) {
                    if dashed {
                        draw_dashed(&mut c, &run, color)?;
                    } else {
                        c.draw_series(LineSeries::new(run, color.stroke_width(2)))?;
                    }
                }
            }
            draw_boundaries(&mut c, &y)?;
        }
        if let Some(lr) = lr {
            let area = next.next().expect("panel count");
            let y = log_range(lr.iter().copied()).expect("positive lr");
            let series = [(finite_runs(&m.epoch, lr, true), BLACK, false)];
            log_y_panel(
                area,
                x.clone(),
                y,
                Some("epoch"),
                "learning rate (log)",
                &series,
                &boundaries,
            )?;
        }
        Ok(())
    })
}

/// Calibration plot: nominal coverage of `±z·σ` intervals against the observed fraction of
/// errors inside them, per axis, with the ideal diagonal.
pub fn plot_calibration(
    path: &Path,
    title: &str,
    points: &[CalibrationPoint],
    simulated: bool,
) -> Result<()> {
    if points.is_empty() {
        return Err(ExpError::Input(
            "calibration plot needs at least one point".into(),
        ));
    }
    check_finite(
        "calibration",
        points
            .iter()
            .flat_map(|p| std::iter::once(p.expected).chain(p.observed)),
    )?;
    let legend = vec![
        (
            "ideal (calibrated)".to_string(),
            Swatch::Dashed(RGBColor(90, 90, 90)),
        ),
        ("x".to_string(), Swatch::Line(AXIS_COLORS[0])),
        ("y".to_string(), Swatch::Line(AXIS_COLORS[1])),
        ("z".to_string(), Swatch::Line(AXIS_COLORS[2])),
    ];
    render(path, (1100, 1200), |root| {
        let sub = "above the diagonal: σ too large (under-confident); below: σ too small (over-confident)";
        let body = header(root, title, simulated, Some(sub), &legend)?;
        let mut c = chart(
            &body,
            -1.5..101.5,
            -1.5..101.5,
            Some("expected coverage of ±zσ [%]"),
            "observed coverage [%]",
            None,
            IntegerTicks::XY,
        )?;
        c.draw_series(DashedLineSeries::new(
            vec![(0.0, 0.0), (100.0, 100.0)],
            12,
            8,
            RGBColor(90, 90, 90).stroke_width(2),
        ))?;
        for (k, col) in AXIS_COLORS.iter().enumerate() {
            let pts: Vec<(f64, f64)> = points
                .iter()
                .map(|p| (100.0 * p.expected, 100.0 * p.observed[k]))
                .collect();
            c.draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))?;
            c.draw_series(pts.into_iter().map(|p| Circle::new(p, 5, col.filled())))?;
        }
        Ok(())
    })
}

/// One series of [`plot_log_lines`].
#[derive(Debug, Clone)]
pub struct LogLineSeries {
    pub name: String,
    /// `(x, y)`, `y > 0`; non-finite or non-positive y are left out (a missing run).
    pub points: Vec<(f64, f64)>,
    /// Joined by a line (a sweep) or markers only (categories).
    pub connect: bool,
    /// Dashed (a reference such as the baseline).
    pub dashed: bool,
}

/// Inputs of [`plot_log_lines`].
#[derive(Debug, Clone)]
pub struct LogLinesFigure<'a> {
    pub title: &'a str,
    pub subtitle: Option<&'a str>,
    pub x_desc: &'a str,
    pub y_desc: &'a str,
    /// Tick labels of a categorical x axis (x = 0, 1, …); `None` = numeric x.
    pub x_categories: Option<&'a [String]>,
    pub series: &'a [LogLineSeries],
    pub simulated: bool,
}

/// Values on a log-scale y axis, one colour per series, each point marked.
pub fn plot_log_lines(path: &Path, fig: &LogLinesFigure) -> Result<()> {
    let pts = |s: &LogLineSeries| -> Vec<(f64, f64)> {
        s.points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite() && *y > 0.0)
            .collect()
    };
    let all: Vec<(f64, f64)> = fig.series.iter().flat_map(pts).collect();
    if all.is_empty() {
        return Err(ExpError::Input(format!(
            "{}: no positive finite value to plot",
            fig.title
        )));
    }
    let y = log_range(all.iter().map(|p| p.1)).expect("non-empty positive values");
    let x = match fig.x_categories {
        Some(c) => -0.5..(c.len() as f64 - 0.5),
        None => padded(all.iter().map(|p| p.0), 1.0).expect("non-empty"),
    };
    let legend: Vec<(String, Swatch)> = fig
        .series
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let c = PALETTE[k % PALETTE.len()];
            let sw = if s.dashed {
                Swatch::Dashed(c)
            } else {
                Swatch::Line(c)
            };
            (s.name.clone(), sw)
        })
        .collect();
    render(path, (1600, 1000), |root| {
        let body = header(root, fig.title, fig.simulated, fig.subtitle, &legend)?;
        let mut c = ChartBuilder::on(&body)
            .margin(12)
            .margin_right(40)
            .x_label_area_size(if fig.x_categories.is_some() { 90 } else { 70 })
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(x.clone(), y.clone().log_scale())?;
        let cats = fig.x_categories;
        let x_fmt = |v: &f64| match cats {
            Some(c) => {
                let k = v.round();
                if (v - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < c.len() {
                    c[k as usize].clone()
                } else {
                    String::new()
                }
            }
            None => format!("{v}"),
        };
        let y_fmt = |v: &f64| {
            if *v >= 1.0 {
                format!("{v:.0}")
            } else if *v >= 0.1 {
                format!("{v:.1}")
            } else {
                format!("{v:.2}")
            }
        };
        let mut mesh = c.configure_mesh();
        mesh.x_desc(fig.x_desc)
            .y_desc(fig.y_desc)
            .axis_desc_style((FONT, LABEL_PX))
            .label_style((FONT, TICK_PX))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(205, 205, 205))
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt);
        if let Some(cats) = cats {
            mesh.x_labels(cats.len());
        }
        mesh.draw()?;
        for (k, s) in fig.series.iter().enumerate() {
            let col = PALETTE[k % PALETTE.len()];
            let p = pts(s);
            if s.connect {
                if s.dashed {
                    c.draw_series(DashedLineSeries::new(p.clone(), 12, 8, col.stroke_width(3)))?;
                } else {
                    c.draw_series(LineSeries::new(p.clone(), col.stroke_width(3)))?;
                }
            }
            c.draw_series(p.into_iter().map(|q| Circle::new(q, 7, col.filled())))?;
        }
        Ok(())
    })
}

/// Checks that a file is a PNG of at least `min_bytes` (used by tests and by report writers
/// to refuse linking a broken figure).
pub fn is_nontrivial_png(path: &Path, min_bytes: u64) -> bool {
    const SIG: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];
    match std::fs::read(path) {
        Ok(b) => b.len() as u64 >= min_bytes && b.starts_with(&SIG),
        Err(_) => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_csv_takes_columns_from_the_header() {
        let csv = "epoch,phase,train_loss,val_l1,val_nll,lr,epoch_time_s\n1,1,0.9,0.5,,0.002,3.1\n2,1,0.7,0.4,,0.002,3.0\n3,2,0.5,0.3,-0.2,0.001,3.2\n";
        let m = TrainingMetrics::parse_csv(csv, Path::new("m.csv")).unwrap();
        assert_eq!(m.epoch, vec![1.0, 2.0, 3.0]);
        let names: Vec<&str> = m.losses.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["train_loss", "val_l1", "val_nll"]);
        assert_eq!(m.skipped_columns, ["epoch_time_s"]);
        assert!(m.losses[2].1[0].is_nan());
        assert_eq!(m.lr.as_deref(), Some(&[0.002, 0.002, 0.001][..]));
        assert_eq!(m.phase_boundaries(), vec![2.5]);
    }

    #[test]
    fn metrics_csv_errors_name_line_and_column() {
        let e = TrainingMetrics::parse_csv("epoch,loss\n1,0.5\n2,abc\n", Path::new("m.csv"))
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "m.csv:3: column \"loss\": \"abc\" is not a number"
        );
        let e =
            TrainingMetrics::parse_csv("epoch,loss\n1,0.5,7\n", Path::new("m.csv")).unwrap_err();
        assert_eq!(e.to_string(), "m.csv:2: 3 fields, the header has 2");
        let e = TrainingMetrics::parse_csv("step,loss\n1,0.5\n", Path::new("m.csv")).unwrap_err();
        assert!(e.to_string().contains("no `epoch` column"), "{e}");
    }

    #[test]
    fn training_plot_skips_empty_columns_and_refuses_all_empty() {
        let dir = std::env::temp_dir().join(format!("exp-train-{}", std::process::id()));
        let m = TrainingMetrics::parse_csv(
            "epoch,train_loss,val_loss\n1,0.5,\n2,0.4,\n",
            Path::new("m.csv"),
        )
        .unwrap();
        let p = dir.join("t.png");
        plot_training_curves(&p, "t", &m, &TrainingCurvesOptions::default()).unwrap();
        assert!(is_nontrivial_png(&p, 10_000));
        let m = TrainingMetrics::parse_csv("epoch,val_loss\n1,\n", Path::new("m.csv")).unwrap();
        let e = plot_training_curves(
            &dir.join("u.png"),
            "t",
            &m,
            &TrainingCurvesOptions::default(),
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("no loss column with any value"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn runs_split_at_gaps() {
        let r = finite_runs(
            &[1.0, 2.0, 3.0, 4.0, 5.0],
            &[1.0, f64::NAN, 2.0, 3.0, -1.0],
            true,
        );
        assert_eq!(r, vec![vec![(1.0, 1.0)], vec![(3.0, 2.0), (4.0, 3.0)]]);
    }

    #[test]
    fn log_lines_plot_numeric_and_categorical_and_refuses_nothing_to_plot() {
        let dir = std::env::temp_dir().join(format!("exp-loglines-{}", std::process::id()));
        let series = vec![
            LogLineSeries {
                name: "a".into(),
                points: vec![(0.0, 0.2), (4.0, 1.5), (16.0, f64::NAN)],
                connect: true,
                dashed: false,
            },
            LogLineSeries {
                name: "b".into(),
                points: vec![(0.0, 0.3), (4.0, 0.0)],
                connect: true,
                dashed: true,
            },
        ];
        let fig = LogLinesFigure {
            title: "t",
            subtitle: None,
            x_desc: "x [s]",
            y_desc: "y [m]",
            x_categories: None,
            series: &series,
            simulated: true,
        };
        plot_log_lines(&dir.join("n.png"), &fig).unwrap();
        assert!(is_nontrivial_png(&dir.join("n.png"), 10_000));
        let cats = vec!["one".to_string(), "two".to_string()];
        let fig = LogLinesFigure {
            x_categories: Some(&cats),
            ..fig
        };
        plot_log_lines(&dir.join("c.png"), &fig).unwrap();
        let empty = vec![LogLineSeries {
            name: "e".into(),
            points: vec![(0.0, -1.0)],
            connect: false,
            dashed: false,
        }];
        let fig = LogLinesFigure {
            series: &empty,
            ..fig
        };
        let e = plot_log_lines(&dir.join("e.png"), &fig).unwrap_err();
        assert!(e.to_string().contains("no positive finite value"), "{e}");
        assert!(!dir.join("e.png").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn non_png_path_is_refused() {
        let e = plot_calibration(
            Path::new("/tmp/x.jpg"),
            "t",
            &[CalibrationPoint {
                expected: 0.5,
                observed: [0.5; 3],
            }],
            false,
        )
        .unwrap_err();
        assert!(e.to_string().contains(".png"));
    }
}
