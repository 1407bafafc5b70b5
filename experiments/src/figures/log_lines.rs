//! Values on a log y axis against a numeric or categorical x, one marked line (or marker set)
//! per series: the ablation and the blackout-length sweep figures.

use super::toolkit::DrawResult;
use super::toolkit::*;
use crate::error::{ExpError, Result};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// One series of [`plot_log_lines`].
#[derive(Debug, Clone, Default)]
pub struct LogLineSeries {
    pub name: String,
    /// `(x, y)`, `y > 0`; non-finite or non-positive y are left out (a missing run).
    pub points: Vec<(f64, f64)>,
    /// Joined by a line (a sweep) or markers only (categories).
    pub connect: bool,
    /// Dashed (a reference such as the baseline).
    pub dashed: bool,
    /// Per member (a sequence, in [`LogLinesFigure::member_names`] order) its own points,
    /// drawn as small hollow markers in the series' colour; empty = none.
    pub members: Vec<Vec<(f64, f64)>>,
    /// A dense line (a time series): no marker at every point.
    pub no_markers: bool,
    /// Its colour; `None` = the palette's colour of its position.
    pub color: Option<RGBColor>,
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
    /// Names of the members of [`LogLineSeries::members`] (marker shapes in the legend).
    pub member_names: &'a [String],
    /// Write each point's value beside it.
    pub value_labels: bool,
    /// An x interval shaded grey, with its legend name (a camera blackout).
    pub shade_x: Option<(f64, f64, &'a str)>,
    /// A vertical dotted line at x, with its legend name (the end of the network factors).
    pub mark_x: Option<(f64, &'a str)>,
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
    let positive = |p: &(f64, f64)| p.0.is_finite() && p.1.is_finite() && p.1 > 0.0;
    let all: Vec<(f64, f64)> = fig
        .series
        .iter()
        .flat_map(|s| {
            pts(s)
                .into_iter()
                .chain(s.members.iter().flatten().copied().filter(positive))
        })
        .collect();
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
    let legend = legend_of(fig, &pts);
    render(path, (1600, 1000), |root| {
        let body = header(root, fig.title, fig.simulated, fig.subtitle, &legend)?;
        let mut c = ChartBuilder::on(&body)
            .margin(12)
            .margin_right(40)
            // Category names stand vertically (a dozen tags side by side overlap).
            .x_label_area_size(match fig.x_categories {
                Some(c) => 30 + 11 * c.iter().map(|s| s.chars().count()).max().unwrap_or(4) as u32,
                None => 70,
            })
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(
                x.clone(),
                y.clone().log_scale().with_key_points(one_two_five(&y)),
            )?;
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
            } else if *v >= 0.01 {
                format!("{v:.2}")
            } else {
                format!("{v:.0e}")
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
        // Category names are drawn below the axis, standing vertically (a dozen tags side by
        // side overlap), instead of as the mesh's centred labels.
        if cats.is_some() {
            mesh.x_labels(0);
        }
        mesh.draw()?;
        if let Some((a, b, _)) = fig.shade_x {
            c.draw_series(std::iter::once(Rectangle::new(
                [(a, y.start), (b, y.end)],
                BLACKOUT_COLOR.mix(0.3).filled(),
            )))?;
        }
        if let Some((at, _)) = fig.mark_x {
            c.draw_series(DashedLineSeries::new(
                vec![(at, y.start), (at, y.end)],
                10,
                6,
                RGBColor(90, 90, 90).stroke_width(2),
            ))?;
        }
        if let Some(cats) = cats {
            let vertical = TextStyle::from((FONT, TICK_PX).into_font())
                .transform(FontTransform::Rotate90)
                .pos(Pos::new(HPos::Left, VPos::Top));
            for (k, name) in cats.iter().enumerate() {
                let (px, py) = c.backend_coord(&(k as f64, y.start));
                root.draw(&Text::new(
                    name.clone(),
                    (px + TICK_PX as i32 / 2, py + 10),
                    vertical.clone(),
                ))?;
            }
        }
        for (k, s) in fig.series.iter().enumerate() {
            let col = s.color.unwrap_or(PALETTE[k % PALETTE.len()]);
            let p = pts(s);
            if s.connect {
                if s.dashed {
                    c.draw_series(DashedLineSeries::new(p.clone(), 12, 8, col.stroke_width(3)))?;
                } else {
                    c.draw_series(LineSeries::new(p.clone(), col.stroke_width(3)))?;
                }
            }
            let to_px = |q: &(f64, f64)| c.backend_coord(q);
            draw_members_and_values(root, &to_px, s, &p, col, fig.value_labels)?;
            if !s.no_markers {
                c.draw_series(p.into_iter().map(|q| Circle::new(q, 7, col.filled())))?;
            }
        }
        Ok(())
    })
}

/// The legend: every series with something to plot (a series whose runs all failed gets no
/// entry: a legend line without a line in the plot reads as one hidden behind another), the
/// shaded interval, the mark, and the member markers.
fn legend_of(
    fig: &LogLinesFigure,
    pts: &dyn Fn(&LogLineSeries) -> Vec<(f64, f64)>,
) -> Vec<(String, Swatch)> {
    let mut legend: Vec<(String, Swatch)> = fig
        .series
        .iter()
        .enumerate()
        .filter(|(_, s)| !pts(s).is_empty())
        .map(|(k, s)| {
            let c = s.color.unwrap_or(PALETTE[k % PALETTE.len()]);
            let sw = if s.dashed {
                Swatch::Dashed(c)
            } else {
                Swatch::Line(c)
            };
            (s.name.clone(), sw)
        })
        .collect();
    if let Some((a, b, name)) = fig.shade_x {
        legend.push((
            format!("{name} {a:.1}–{b:.1} s"),
            Swatch::Band(BLACKOUT_COLOR, 0.3),
        ));
    }
    if let Some((_, name)) = fig.mark_x {
        legend.push((name.to_string(), Swatch::Dashed(RGBColor(90, 90, 90))));
    }
    legend.extend(
        fig.member_names
            .iter()
            .enumerate()
            .map(|(k, m)| (m.clone(), Swatch::Marker(k))),
    );
    legend
}

/// Data coordinates to backend pixels.
type ToPixel<'a> = &'a dyn Fn(&(f64, f64)) -> (i32, i32);

/// A series' per-member hollow markers and, when asked, the value beside each point
/// (`to_px`: data to backend pixels).
fn draw_members_and_values(
    root: &Area,
    to_px: ToPixel,
    s: &LogLineSeries,
    p: &[(f64, f64)],
    col: RGBColor,
    value_labels: bool,
) -> DrawResult {
    let positive = |q: &(f64, f64)| q.0.is_finite() && q.1.is_finite() && q.1 > 0.0;
    for (j, member) in s.members.iter().enumerate() {
        for q in member.iter().filter(|q| positive(q)) {
            draw_member_marker(root, to_px(q), j, col)?;
        }
    }
    if value_labels {
        let style = TextStyle::from((FONT, TICK_PX).into_font())
            .color(&col)
            .pos(Pos::new(HPos::Left, VPos::Center));
        for q in p {
            let (px, py) = to_px(q);
            root.draw(&Text::new(
                log_value_label(q.1),
                (px + 10, py - 14),
                style.clone(),
            ))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::figures::is_nontrivial_png;

    #[test]
    fn log_lines_plot_numeric_and_categorical_and_refuses_nothing_to_plot() {
        let dir = std::env::temp_dir().join(format!("exp-loglines-{}", std::process::id()));
        let series = vec![
            LogLineSeries {
                name: "a".into(),
                points: vec![(0.0, 0.2), (4.0, 1.5), (16.0, f64::NAN)],
                connect: true,
                dashed: false,
                members: Vec::new(),
                no_markers: false,
                color: None,
            },
            LogLineSeries {
                name: "b".into(),
                points: vec![(0.0, 0.3), (4.0, 0.0)],
                connect: true,
                dashed: true,
                members: Vec::new(),
                no_markers: false,
                color: None,
            },
        ];
        let fig = LogLinesFigure {
            title: "t",
            subtitle: None,
            x_desc: "x [s]",
            y_desc: "y [m]",
            x_categories: None,
            series: &series,
            member_names: &[],
            value_labels: false,
            shade_x: None,
            mark_x: None,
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
            members: Vec::new(),
            no_markers: false,
            color: None,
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
}

#[cfg(test)]
mod axis_tests {
    #[test]
    fn log_axis_labels_are_the_one_two_three_five_values_in_range() {
        let v = super::one_two_five(&(0.15..0.7));
        assert_eq!(v.len(), 3);
        for (a, b) in v.iter().zip([0.2, 0.3, 0.5]) {
            assert!((a - b).abs() < 1e-12, "{v:?}");
        }
        assert_eq!(super::one_two_five(&(0.9..25.0)).len(), 6);
        assert!(super::one_two_five(&(0.0..1.0)).is_empty());
    }
}
