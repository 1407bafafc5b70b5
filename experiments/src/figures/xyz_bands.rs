//! Fig. 3: x/y/z of ground truth against the network's integrated positions over time, with
//! ±1σ bands, three stacked panels.
//!
//! Drawing only (inputs checked, nothing computed beyond the bands).

use super::toolkit::*;
use crate::error::{ExpError, Result};
use nalgebra::Vector3;
use plotters::prelude::*;
use std::path::Path;

/// Input of [`plot_xyz_bands`]: ground truth (any rate) and predictions with per-axis σ.
#[derive(Debug, Clone, Copy)]
pub struct XyzBandsFigure<'a> {
    pub title: &'a str,
    pub gt_t_s: &'a [f64],
    pub gt: &'a [Vector3<f64>],
    pub pred_t_s: &'a [f64],
    pub pred: &'a [Vector3<f64>],
    /// One standard deviation per axis \[m\] (for network-only positions, the square root of
    /// the accumulated variances, see [`crate::evaluation::metrics::integrate_variances`]).
    pub pred_sigma: &'a [Vector3<f64>],
    /// The legend name of the shaded band (which σ it is: "±1σ calibrated", "±1σ raw").
    pub band_label: &'a str,
    /// A second σ of the same positions (e.g. the raw σ beside the calibrated one), drawn as
    /// two thin lines at ±1σ: name and σ per position.
    pub second_band: Option<(&'a str, &'a [Vector3<f64>])>,
    pub simulated: bool,
}

/// Colour of [`XyzBandsFigure::second_band`].
const SECOND_BAND_COLOR: RGBColor = RGBColor(148, 103, 189);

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
    if let Some((_, second)) = fig.second_band {
        check_len(
            "prediction positions / second sigmas",
            fig.pred.len(),
            second.len(),
        )?;
        check_finite(
            "second sigmas",
            second.iter().flat_map(|v| v.iter().copied()),
        )?;
    }
    if fig.pred_sigma.iter().any(|s| s.iter().any(|&x| x < 0.0)) {
        return Err(ExpError::Input(
            "figure input sigma contains a negative value".into(),
        ));
    }
    let t_range =
        padded(fig.gt_t_s.iter().chain(fig.pred_t_s).copied(), 1e-3).expect("non-empty, checked");
    let t_range = (t_range.start + 0.04 * (t_range.end - t_range.start) / 1.1)
        ..(t_range.end - 0.04 * (t_range.end - t_range.start) / 1.1);
    let mut legend = vec![
        ("ground truth".to_string(), Swatch::Line(GT_COLOR)),
        ("prediction".to_string(), Swatch::Dashed(PRED_COLOR)),
        (fig.band_label.to_string(), Swatch::Band(PRED_COLOR, 0.2)),
    ];
    if let Some((name, _)) = fig.second_band {
        legend.push((name.to_string(), Swatch::Dashed(SECOND_BAND_COLOR)));
    }
    let second: &[Vector3<f64>] = fig.second_band.map_or(&[], |(_, s)| s);
    render(path, (1600, 1300), |root| {
        let body = header(root, fig.title, fig.simulated, None, &legend)?;
        let panels = body.split_evenly((3, 1));
        for (k, (panel, axis)) in panels.iter().zip(["x", "y", "z"]).enumerate() {
            let vals = fig
                .gt
                .iter()
                .map(|p| p[k])
                .chain(
                    fig.pred
                        .iter()
                        .zip(fig.pred_sigma)
                        .flat_map(|(p, s)| [p[k] - s[k], p[k] + s[k]]),
                )
                .chain(
                    fig.pred
                        .iter()
                        .zip(second)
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
            for sign in [1.0, -1.0] {
                if second.is_empty() {
                    break;
                }
                let edge: Vec<(f64, f64)> = fig
                    .pred_t_s
                    .iter()
                    .zip(fig.pred.iter().zip(second))
                    .map(|(t, (p, s))| (*t, p[k] + sign * s[k]))
                    .collect();
                c.draw_series(DashedLineSeries::new(
                    edge,
                    8,
                    6,
                    SECOND_BAND_COLOR.stroke_width(2),
                ))?;
            }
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
