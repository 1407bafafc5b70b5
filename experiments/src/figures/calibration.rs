//! The calibration plot: nominal coverage of `±z·σ` intervals against the observed fraction
//! of errors inside them, per axis, with the ideal diagonal.

use super::toolkit::*;
use crate::error::{ExpError, Result};
use crate::evaluation::metrics::CalibrationPoint;
use plotters::prelude::*;
use std::path::Path;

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

#[cfg(test)]
mod tests {
    use super::*;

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
