//! The calibration plots: nominal coverage of `±z·σ` intervals against the observed fraction
//! of errors inside them, per axis, with the ideal diagonal (one panel per network with its raw
//! and calibrated σ); and per-window |error| against σ.

use super::toolkit::*;
use crate::error::{ExpError, Result};
use crate::evaluation::metrics::CalibrationPoint;
use plotters::prelude::*;
use std::path::Path;

/// One panel of [`plot_calibration_panels`]: a network's reliability curves with its raw
/// and its calibrated σ.
#[derive(Debug, Clone)]
pub struct CalibrationPanel {
    pub name: String,
    pub raw: Vec<CalibrationPoint>,
    pub calibrated: Vec<CalibrationPoint>,
}

/// Reliability curves, one panel per network side by side: per axis the raw σ dashed and the
/// calibrated σ solid, with the ideal diagonal.
pub fn plot_calibration_panels(
    path: &Path,
    title: &str,
    panels: &[CalibrationPanel],
    simulated: bool,
) -> Result<()> {
    if panels.is_empty()
        || panels
            .iter()
            .any(|p| p.raw.is_empty() || p.calibrated.is_empty())
    {
        return Err(ExpError::Input(
            "calibration panels need points in every panel".into(),
        ));
    }
    check_finite(
        "calibration",
        panels
            .iter()
            .flat_map(|p| p.raw.iter().chain(&p.calibrated))
            .flat_map(|p| std::iter::once(p.expected).chain(p.observed)),
    )?;
    let mut legend = vec![(
        "ideal (calibrated)".to_string(),
        Swatch::Dashed(RGBColor(90, 90, 90)),
    )];
    for (k, ax) in ["x", "y", "z"].iter().enumerate() {
        legend.push((format!("{ax} calibrated σ"), Swatch::Line(AXIS_COLORS[k])));
        legend.push((format!("{ax} raw σ"), Swatch::Dashed(AXIS_COLORS[k])));
    }
    let width = 200 + 900 * panels.len() as u32;
    render(path, (width, 1100), |root| {
        let sub = "above the diagonal: σ too large (under-confident); below: σ too small (over-confident)";
        let body = header(root, title, simulated, Some(sub), &legend)?;
        let areas = body.split_evenly((1, panels.len()));
        for (area, panel) in areas.iter().zip(panels) {
            let mut c = chart(
                area,
                -1.5..101.5,
                -1.5..101.5,
                Some("expected coverage of ±zσ [%]"),
                "observed coverage [%]",
                Some(&panel.name),
                IntegerTicks::XY,
            )?;
            c.draw_series(DashedLineSeries::new(
                vec![(0.0, 0.0), (100.0, 100.0)],
                12,
                8,
                RGBColor(90, 90, 90).stroke_width(2),
            ))?;
            for (k, col) in AXIS_COLORS.iter().enumerate() {
                let line = |pts: &[CalibrationPoint]| -> Vec<(f64, f64)> {
                    pts.iter()
                        .map(|p| (100.0 * p.expected, 100.0 * p.observed[k]))
                        .collect()
                };
                c.draw_series(DashedLineSeries::new(
                    line(&panel.raw),
                    10,
                    7,
                    col.stroke_width(2),
                ))?;
                let cal = line(&panel.calibrated);
                c.draw_series(LineSeries::new(cal.clone(), col.stroke_width(3)))?;
                c.draw_series(cal.into_iter().map(|p| Circle::new(p, 5, col.filled())))?;
            }
        }
        Ok(())
    })
}

/// One panel of [`plot_error_vs_sigma`]: per axis the `(σ, |error|)` of every window \[m\].
#[derive(Debug, Clone)]
pub struct ErrorSigmaPanel {
    pub name: String,
    pub points: [Vec<(f64, f64)>; 3],
}

/// Per-window |error| against the predicted σ (log–log), one panel per network, with the
/// lines |e| = σ and |e| = 2σ: a calibrated σ puts 68 % of the points under the first.
pub fn plot_error_vs_sigma(
    path: &Path,
    title: &str,
    panels: &[ErrorSigmaPanel],
    simulated: bool,
) -> Result<()> {
    let all: Vec<(f64, f64)> = panels
        .iter()
        .flat_map(|p| p.points.iter().flatten().copied())
        .filter(|(s, e)| s.is_finite() && e.is_finite() && *s > 0.0 && *e > 0.0)
        .collect();
    if panels.is_empty() || all.is_empty() {
        return Err(ExpError::Input(format!(
            "{title}: no positive σ and error to plot"
        )));
    }
    // σ spans little; errors reach far below it (a lucky window): the y axis stops two
    // decades under the smallest σ, and the points below it are left out.
    let sigma_min = all.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
    let floor = 0.01 * sigma_min;
    let range = log_range(
        all.iter()
            .flat_map(|(s, e)| [*s, *e])
            .filter(|v| *v >= floor),
    )
    .expect("non-empty");
    let mut legend: Vec<(String, Swatch)> = ["x", "y", "z"]
        .iter()
        .enumerate()
        .map(|(k, ax)| (format!("{ax} windows"), Swatch::Line(AXIS_COLORS[k])))
        .collect();
    legend.push(("|error| = σ".into(), Swatch::Dashed(RGBColor(60, 60, 60))));
    legend.push((
        "|error| = 2σ".into(),
        Swatch::Dashed(RGBColor(160, 160, 160)),
    ));
    let width = 200 + 900 * panels.len() as u32;
    render(path, (width, 1100), |root| {
        let sub = "one point per test window and axis; with a calibrated σ, 68 % of the points lie below the dark line and 95 % below the light one";
        let body = header(root, title, simulated, Some(sub), &legend)?;
        let areas = body.split_evenly((1, panels.len()));
        for (area, panel) in areas.iter().zip(panels) {
            let mut c = ChartBuilder::on(area)
                .margin(12)
                .margin_right(28)
                .caption(&panel.name, (FONT, LABEL_PX + 2))
                .x_label_area_size(70)
                .y_label_area_size(Y_LABEL_AREA)
                .build_cartesian_2d(
                    range.clone().log_scale().with_key_points(log_keys(&range)),
                    range.clone().log_scale().with_key_points(log_keys(&range)),
                )?;
            c.configure_mesh()
                .x_desc("predicted σ [m]")
                .y_desc("|error| [m]")
                .axis_desc_style((FONT, LABEL_PX))
                .label_style((FONT, TICK_PX))
                .x_label_formatter(&|v: &f64| log_value_label(*v))
                .y_label_formatter(&|v: &f64| log_value_label(*v))
                .light_line_style(RGBColor(235, 235, 235))
                .bold_line_style(RGBColor(205, 205, 205))
                .draw()?;
            for (m, col) in [(1.0, RGBColor(60, 60, 60)), (2.0, RGBColor(160, 160, 160))] {
                c.draw_series(DashedLineSeries::new(
                    vec![(range.start, m * range.start), (range.end / m, range.end)],
                    12,
                    8,
                    col.stroke_width(2),
                ))?;
            }
            for (k, col) in AXIS_COLORS.iter().enumerate() {
                c.draw_series(
                    panel.points[k]
                        .iter()
                        .filter(|(s, e)| *s > 0.0 && *e >= floor && s.is_finite() && e.is_finite())
                        .map(|&(s, e)| Circle::new((s, e), 4, col.mix(0.75).filled())),
                )?;
            }
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_png_path_is_refused() {
        let point = CalibrationPoint {
            expected: 0.5,
            observed: [0.5; 3],
        };
        let panel = CalibrationPanel {
            name: "n".into(),
            raw: vec![point],
            calibrated: vec![point],
        };
        let e = plot_calibration_panels(Path::new("/tmp/x.jpg"), "t", &[panel], false).unwrap_err();
        assert!(e.to_string().contains(".png"));
    }
}
