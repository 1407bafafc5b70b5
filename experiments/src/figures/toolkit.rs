//! The plot toolkit every figure is drawn with: the embedded font, atomic PNG rendering,
//! the title / badge / legend header, a styled 2-D chart, axis ranges, colours, input checks
//! and the line helpers (dashed polylines at full resolution, gap-free runs, a log-y panel).
//!
//! Owns the look shared by all figures; must not know any figure's content.

use crate::error::{ExpError, Result};
use nalgebra::Vector3;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

pub(super) type DrawResult<T = ()> = std::result::Result<T, Box<dyn std::error::Error>>;
pub(super) type Area<'b> = DrawingArea<BitMapBackend<'b>, Shift>;
pub(super) type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

pub(super) const FONT: &str = "sans-serif";
pub(super) const TITLE_PX: u32 = 34;
pub(super) const BADGE_PX: u32 = 26;
pub(super) const LEGEND_PX: u32 = 24;
pub(super) const LABEL_PX: u32 = 24;
pub(super) const TICK_PX: u32 = 20;
/// Width of every y label area, so stacked panels share the same plotting-area left edge.
pub(super) const Y_LABEL_AREA: u32 = 110;
pub(super) const SUBTITLE_PX: u32 = 22;

/// Colours: ground truth, prediction / ICD, baseline, per-axis x/y/z, shading.
pub const GT_COLOR: RGBColor = RGBColor(31, 119, 180);
pub const PRED_COLOR: RGBColor = RGBColor(214, 39, 40);
pub const BASELINE_COLOR: RGBColor = RGBColor(255, 127, 14);
pub const ICD_COLOR: RGBColor = RGBColor(44, 160, 44);
/// Colours of the compared methods of Figs. 4/5 after the baseline (the report's run, the
/// paper's recipe, the working version, …).
pub const METHOD_COLORS: [RGBColor; 4] = [
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(148, 103, 189),
];
pub(super) const AXIS_COLORS: [RGBColor; 3] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
];
pub(super) const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];
pub(super) const BLACKOUT_COLOR: RGBColor = RGBColor(120, 120, 120);

/// Registers the embedded DejaVu Sans under plotters' "sans-serif" family (once per process).
pub(super) fn ensure_fonts() -> Result<()> {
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
pub(super) fn render(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Area) -> DrawResult,
) -> Result<()> {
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
pub(super) enum Swatch {
    Line(RGBColor),
    Dashed(RGBColor),
    Band(RGBColor, f64),
    /// A hollow member marker of [`draw_member_marker`] (shape index), in grey.
    Marker(usize),
}

/// A small hollow marker of member `shape` (circle, triangle, square, diamond, …) at pixel
/// `at`: the per-sequence points beside a mean.
pub(super) fn draw_member_marker(
    area: &Area,
    at: (i32, i32),
    shape: usize,
    color: RGBColor,
) -> DrawResult {
    let style = color.stroke_width(2);
    let (x, y) = at;
    let r = 7;
    match shape % 4 {
        0 => area.draw(&Circle::new(at, r, style))?,
        1 => area.draw(&PathElement::new(
            vec![
                (x, y - r),
                (x + r, y + r - 2),
                (x - r, y + r - 2),
                (x, y - r),
            ],
            style,
        ))?,
        2 => area.draw(&Rectangle::new(
            [(x - r + 1, y - r + 1), (x + r - 1, y + r - 1)],
            style,
        ))?,
        _ => area.draw(&PathElement::new(
            vec![(x, y - r), (x + r, y), (x, y + r), (x - r, y), (x, y - r)],
            style,
        ))?,
    }
    Ok(())
}

/// The 1–2–3–5 values inside `range` (0.1, 0.2, 0.3, 0.5, 1, 2, …): labels a log axis can
/// carry readably at any span, where plotters labels only the decades.
pub(super) fn one_two_five(range: &std::ops::Range<f64>) -> Vec<f64> {
    let (lo, hi) = (range.start.min(range.end), range.start.max(range.end));
    if !(lo > 0.0 && hi.is_finite()) {
        return Vec::new();
    }
    let mut out = Vec::new();
    let mut decade = 10f64.powi(lo.log10().floor() as i32);
    while decade <= hi {
        for m in [1.0, 2.0, 3.0, 5.0] {
            let v = m * decade;
            if v >= lo && v <= hi {
                out.push(v);
            }
        }
        decade *= 10.0;
    }
    out
}

/// The labelled values of a log axis of `range`: 1–2–3–5 over up to 3.5 decades, the
/// decades only beyond (more labels collide on a panel of ordinary size).
pub(super) fn log_keys(range: &Range<f64>) -> Vec<f64> {
    let all = one_two_five(range);
    if (range.end / range.start).log10() > 3.5 {
        all.into_iter()
            .filter(|v| (v.log10() - v.log10().round()).abs() < 1e-9)
            .collect()
    } else {
        all
    }
}

/// Formats a value of a log axis or its label: two significant digits below 10.
pub(super) fn log_value_label(v: f64) -> String {
    if v >= 10.0 {
        format!("{v:.0}")
    } else if v >= 1.0 {
        format!("{v:.1}")
    } else if v >= 0.01 {
        format!("{v:.2}")
    } else {
        format!("{v:.1e}")
    }
}

/// Title (bold, centred), an optional red "SIMULATED DATA" line, an optional grey subtitle
/// (how to read the figure) and a legend row; returns the area below them.
pub(super) fn header<'b>(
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
                Swatch::Marker(shape) => {
                    draw_member_marker(&top, (x + swatch_w / 2, yc), shape, RGBColor(60, 60, 60))?;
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
pub(super) enum IntegerTicks {
    None,
    X,
    XY,
}

/// A chart with labelled axes on `area`.
pub(super) fn chart<'a, 'b>(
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
pub(super) fn padded(values: impl IntoIterator<Item = f64>, min_span: f64) -> Option<Range<f64>> {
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

pub(super) fn check_finite(what: &str, values: impl IntoIterator<Item = f64>) -> Result<()> {
    if values.into_iter().all(f64::is_finite) {
        Ok(())
    } else {
        Err(ExpError::Input(format!(
            "figure input {what} contains a non-finite value"
        )))
    }
}

pub(super) fn check_len(what: &str, a: usize, b: usize) -> Result<()> {
    if a == b && a > 0 {
        Ok(())
    } else {
        Err(ExpError::Input(format!(
            "figure input {what}: lengths {a} and {b} must be equal and non-zero"
        )))
    }
}

/// Draws a dashed polyline at full resolution: 12-px dashes every 20 px of on-screen arc
/// length, each dash a solid piece of the original curve. (plotters' `DashedLineSeries`
/// restarts its pattern on every segment, so a dense series such as 500-Hz ground truth comes
/// out solid wherever segments are shorter than a dash.)
pub(super) fn draw_dashed(chart: &mut Chart, pts: &[(f64, f64)], color: RGBColor) -> DrawResult {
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
pub(super) fn runs<'p>(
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

/// Consecutive finite `(x, y)` runs (missing values break the line instead of joining across).
pub(super) fn finite_runs(x: &[f64], y: &[f64], positive: bool) -> Vec<Vec<(f64, f64)>> {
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

pub(super) fn log_range(values: impl IntoIterator<Item = f64>) -> Option<Range<f64>> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.into_iter().filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    (lo <= hi).then(|| {
        // Whole decades, with a point that sits on a decade's edge moved inside (its marker
        // would be cut in half).
        let (l, h) = ((lo.log10() - 0.02).floor(), (hi.log10() + 0.02).ceil());
        let h = if h <= l { l + 1.0 } else { h };
        10f64.powf(l)..10f64.powf(h)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_split_at_gaps() {
        let r = finite_runs(
            &[1.0, 2.0, 3.0, 4.0, 5.0],
            &[1.0, f64::NAN, 2.0, 3.0, -1.0],
            true,
        );
        assert_eq!(r, vec![vec![(1.0, 1.0)], vec![(3.0, 2.0), (4.0, 3.0)]]);
    }
}
