//! Named rows against a log x axis: per row and series a filled mean with its value written
//! beside it, and one hollow marker per member (sequence) so a mean that one member
//! dominates shows as such. The ablation figure; rows keep their full names.

use super::toolkit::*;
use crate::error::{ExpError, Result};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// One row's values in one series of [`plot_log_rows`]; non-finite or non-positive values
/// are left out (a missing run).
#[derive(Debug, Clone, Default)]
pub struct RowValues {
    pub mean: Option<f64>,
    /// One per [`LogRowsFigure::member_names`].
    pub members: Vec<Option<f64>>,
}

/// One series (a colour) of [`plot_log_rows`]: one [`RowValues`] per row.
#[derive(Debug, Clone)]
pub struct LogRowsSeries {
    pub name: String,
    pub values: Vec<RowValues>,
}

/// Inputs of [`plot_log_rows`].
#[derive(Debug, Clone)]
pub struct LogRowsFigure<'a> {
    pub title: &'a str,
    pub subtitle: Option<&'a str>,
    pub x_desc: &'a str,
    /// Row names, drawn top to bottom in this order.
    pub rows: &'a [String],
    /// Names of the members (marker shapes in the legend).
    pub member_names: &'a [String],
    pub series: &'a [LogRowsSeries],
    pub simulated: bool,
}

fn positive(v: Option<f64>) -> Option<f64> {
    v.filter(|x| x.is_finite() && *x > 0.0)
}

/// The figure (module doc).
pub fn plot_log_rows(path: &Path, fig: &LogRowsFigure) -> Result<()> {
    for s in fig.series {
        check_len(
            &format!("{} rows / values", s.name),
            fig.rows.len(),
            s.values.len(),
        )?;
    }
    let values: Vec<f64> = fig
        .series
        .iter()
        .flat_map(|s| s.values.iter())
        .flat_map(|v| std::iter::once(v.mean).chain(v.members.iter().copied()))
        .filter_map(positive)
        .collect();
    let x = log_range(values.iter().copied()).ok_or_else(|| {
        ExpError::Input(format!("{}: no positive finite value to plot", fig.title))
    })?;
    let mut legend: Vec<(String, Swatch)> = fig
        .series
        .iter()
        .enumerate()
        .map(|(k, s)| {
            (
                format!("{} (mean)", s.name),
                Swatch::Line(PALETTE[k % PALETTE.len()]),
            )
        })
        .collect();
    legend.extend(
        fig.member_names
            .iter()
            .enumerate()
            .map(|(k, m)| (m.clone(), Swatch::Marker(k))),
    );
    let n = fig.rows.len();
    let label_w = 40
        + (0.56
            * TICK_PX as f64
            * fig
                .rows
                .iter()
                .map(|r| r.chars().count())
                .max()
                .unwrap_or(8) as f64) as u32;
    let height = 330 + 64 * n as u32;
    render(path, (2000, height), |root| {
        let body = header(root, fig.title, fig.simulated, fig.subtitle, &legend)?;
        let mut c = ChartBuilder::on(&body)
            .margin(12)
            .margin_right(60)
            .x_label_area_size(70)
            .y_label_area_size(label_w)
            .build_cartesian_2d(
                x.clone().log_scale().with_key_points(one_two_five(&x)),
                -0.5..(n as f64 - 0.5),
            )?;
        c.configure_mesh()
            .x_desc(fig.x_desc)
            .axis_desc_style((FONT, LABEL_PX))
            .label_style((FONT, TICK_PX))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(205, 205, 205))
            .x_label_formatter(&|v: &f64| log_value_label(*v))
            .y_labels(0)
            .draw()?;
        let row_y = |k: usize| (n - 1 - k) as f64;
        let label_style =
            TextStyle::from((FONT, TICK_PX).into_font()).pos(Pos::new(HPos::Right, VPos::Center));
        for (k, name) in fig.rows.iter().enumerate() {
            let (px, py) = c.backend_coord(&(x.start, row_y(k)));
            root.draw(&Text::new(name.clone(), (px - 12, py), label_style.clone()))?;
            if k > 0 {
                c.draw_series(std::iter::once(PathElement::new(
                    vec![(x.start, row_y(k) + 0.5), (x.end, row_y(k) + 0.5)],
                    RGBColor(215, 215, 215).stroke_width(1),
                )))?;
            }
        }
        let m = fig.series.len().max(1) as f64;
        for (s, series) in fig.series.iter().enumerate() {
            let col = PALETTE[s % PALETTE.len()];
            let dy = (s as f64 - (m - 1.0) / 2.0) * 0.3;
            for (k, v) in series.values.iter().enumerate() {
                let yk = row_y(k) - dy;
                for (j, member) in v.members.iter().enumerate() {
                    if let Some(mv) = positive(*member) {
                        let at = c.backend_coord(&(mv, yk));
                        draw_member_marker(root, at, j, col)?;
                    }
                }
                if let Some(mean) = positive(v.mean) {
                    c.draw_series(std::iter::once(Circle::new((mean, yk), 8, col.filled())))?;
                    let (px, py) = c.backend_coord(&(mean, yk));
                    let style = TextStyle::from((FONT, TICK_PX).into_font())
                        .color(&col)
                        .pos(Pos::new(HPos::Left, VPos::Center));
                    root.draw(&Text::new(log_value_label(mean), (px + 12, py - 14), style))?;
                }
            }
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::figures::is_nontrivial_png;

    #[test]
    fn rows_plot_and_refuse_nothing_to_plot() {
        let dir = std::env::temp_dir().join(format!("icd-log-rows-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let rows = vec![
            "baseline (no network)".to_string(),
            "a much longer row name".to_string(),
        ];
        let members = vec!["seq_a".to_string(), "seq_b".to_string()];
        let series = vec![LogRowsSeries {
            name: "Table II".into(),
            values: vec![
                RowValues {
                    mean: Some(0.2),
                    members: vec![Some(0.1), Some(0.3)],
                },
                RowValues {
                    mean: None,
                    members: vec![None, Some(2.0)],
                },
            ],
        }];
        let fig = LogRowsFigure {
            title: "t",
            subtitle: None,
            x_desc: "mean APE [m]",
            rows: &rows,
            member_names: &members,
            series: &series,
            simulated: true,
        };
        let p = dir.join("rows.png");
        plot_log_rows(&p, &fig).unwrap();
        assert!(is_nontrivial_png(&p, 5000));
        let empty = vec![LogRowsSeries {
            name: "none".into(),
            values: vec![RowValues::default(), RowValues::default()],
        }];
        let err = plot_log_rows(
            &dir.join("none.png"),
            &LogRowsFigure {
                series: &empty,
                ..fig.clone()
            },
        );
        assert!(err.is_err());
        let short = vec![LogRowsSeries {
            name: "short".into(),
            values: vec![RowValues::default()],
        }];
        assert!(
            plot_log_rows(
                &dir.join("short.png"),
                &LogRowsFigure {
                    series: &short,
                    ..fig
                }
            )
            .is_err()
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
