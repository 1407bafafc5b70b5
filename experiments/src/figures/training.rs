//! The training curves: per-term losses (log y, signed terms on a linear panel) and the
//! learning rate against epoch, with the phase boundaries, from a run's `metrics.csv`.
//!
//! The file is read by icd-train's reader (`icd_train::metrics::read_csv`, the format's
//! owner); [`TrainingMetrics`] is the figure's column view of those rows.

use super::toolkit::DrawResult;
use super::toolkit::*;
use crate::error::{ExpError, Result};
use plotters::prelude::*;
use std::path::Path;
use std::path::PathBuf;

/// A training run's per-epoch metrics as plot columns: `epoch`, the learning rate, the
/// training `phase` (its change marks the phase boundary) and the loss terms; a column whose
/// name marks it as a time or count is not a loss (see [`TrainingMetrics::is_loss_column`]).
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

    /// Reads a run's `metrics.csv` with icd-train's reader (errors name file, line and
    /// column); a file without rows is refused, there is nothing to plot.
    pub fn read_csv(path: &Path) -> Result<Self> {
        use icd_train::metrics::MetricsCsvError;
        let rows = icd_train::metrics::read_csv(path).map_err(|e| match e {
            MetricsCsvError::Io { path, source } => ExpError::Io { path, source },
            MetricsCsvError::File { path, message } => ExpError::File { path, message },
            MetricsCsvError::Line {
                path,
                line,
                message,
            } => ExpError::Parse {
                path,
                line,
                message,
            },
        })?;
        if rows.is_empty() {
            return Err(ExpError::File {
                path: path.into(),
                message: "no data rows after the header".into(),
            });
        }
        Ok(Self::from_epochs(path, &rows))
    }

    /// The column view of icd-train's rows, columns named and ordered as `metrics.csv`'s
    /// header ([`icd_train::metrics::CSV_HEADER`]): `epoch`, `phase` and `lr` apart, every
    /// other column a loss unless [`Self::is_loss_column`] says otherwise (`seconds`).
    pub fn from_epochs(path: &Path, rows: &[icd_train::metrics::EpochMetrics]) -> Self {
        let names = icd_train::metrics::CSV_HEADER.split(',');
        let cols: Vec<(&str, Vec<f64>)> = names
            .enumerate()
            .map(|(j, n)| (n, rows.iter().map(|r| csv_value(r, j)).collect()))
            .collect();
        let mut m = TrainingMetrics {
            path: path.into(),
            epoch: Vec::new(),
            losses: Vec::new(),
            lr: None,
            phase: None,
            skipped_columns: Vec::new(),
        };
        for (n, v) in cols {
            match n {
                "epoch" => m.epoch = v,
                "lr" => m.lr = Some(v),
                "phase" => m.phase = Some(v),
                _ if Self::is_loss_column(n) => m.losses.push((n.to_string(), v)),
                _ => m.skipped_columns.push(n.to_string()),
            }
        }
        m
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

/// Column `j` of `metrics.csv` (in [`icd_train::metrics::CSV_HEADER`] order) of one row.
fn csv_value(r: &icd_train::metrics::EpochMetrics, j: usize) -> f64 {
    match j {
        0 => r.epoch as f64,
        1 => r.phase as f64,
        2 => r.lr,
        3..=7 => r.train[j - 3],
        8..=12 => r.val[j - 8],
        13 => r.val_cal_nll,
        _ => r.seconds,
    }
}

/// Options of [`plot_training_curves`].
#[derive(Debug, Clone, Default)]
pub struct TrainingCurvesOptions {
    /// Phase boundaries \[epochs\] to mark in addition to those found in a `phase` column
    /// (e.g. 100.5 for the paper schedule).
    pub extra_phase_boundaries: Vec<f64>,
    /// The epoch whose weights were exported, marked in every panel.
    pub exported_epoch: Option<f64>,
    pub simulated: bool,
}

/// One drawn line of a panel: its points, colour, and whether it is dashed (validation).
type Curve = (Vec<(f64, f64)>, RGBColor, bool);

/// Colour of the exported-epoch mark.
const EXPORTED_COLOR: RGBColor = RGBColor(214, 39, 40);

/// One panel per loss term (training solid, validation dashed; log y when every value is
/// positive, linear otherwise, so a term that changes sign keeps its panel) and the learning
/// rate, two columns, against epoch; the phase boundaries and the exported epoch marked.
pub fn plot_training_curves(
    path: &Path,
    title: &str,
    m: &TrainingMetrics,
    opts: &TrainingCurvesOptions,
) -> Result<()> {
    // Columns without a single value (e.g. a validation term never logged) are not drawn.
    let (terms, styles) = loss_styles(&m.losses);
    let styles = &styles;
    let per_term: Vec<(String, Vec<usize>)> = terms
        .iter()
        .enumerate()
        .map(|(t, name)| {
            let cols = (0..m.losses.len())
                .filter(|&i| styles[i].0 == PALETTE[t % PALETTE.len()])
                .filter(|&i| term_of(&m.losses[i].0) == *name)
                .filter(|&i| m.losses[i].1.iter().any(|x| x.is_finite()))
                .collect();
            (name.clone(), cols)
        })
        .filter(|(_, cols): &(String, Vec<usize>)| !cols.is_empty())
        .collect();
    if per_term.is_empty() {
        return Err(ExpError::File {
            path: m.path.clone(),
            message: "no loss column with any value to plot".into(),
        });
    }
    let lr =
        m.lr.as_ref()
            .filter(|v| v.iter().any(|x| x.is_finite() && *x > 0.0));
    let mut boundaries = m.phase_boundaries();
    boundaries.extend(opts.extra_phase_boundaries.iter().copied());
    let mut legend: Vec<(String, Swatch)> = vec![
        ("training".into(), Swatch::Line(RGBColor(70, 70, 70))),
        ("validation".into(), Swatch::Dashed(RGBColor(70, 70, 70))),
    ];
    if !boundaries.is_empty() {
        legend.push((
            "phase boundary".into(),
            Swatch::Dashed(RGBColor(100, 100, 100)),
        ));
    }
    if let Some(e) = opts.exported_epoch {
        legend.push((
            format!("exported weights (epoch {e:.0})"),
            Swatch::Line(EXPORTED_COLOR),
        ));
    }
    let x = padded(m.epoch.iter().copied(), 1.0).expect("epochs checked non-empty");
    let x = (x.start + 0.04 * (x.end - x.start) / 1.1)..(x.end - 0.04 * (x.end - x.start) / 1.1);
    let n_panels = per_term.len() + usize::from(lr.is_some());
    let rows = n_panels.div_ceil(2);
    let height = 300 + 360 * rows as u32;
    let mut marks: Vec<(f64, RGBColor, bool)> = boundaries
        .iter()
        .map(|b| (*b, RGBColor(100, 100, 100), true))
        .collect();
    if let Some(e) = opts.exported_epoch {
        marks.push((e, EXPORTED_COLOR, false));
    }
    render(path, (1800, height), |root| {
        let body = header(root, title, opts.simulated, None, &legend)?;
        let panels = body.split_evenly((rows, 2));
        for (k, (term, cols)) in per_term.iter().enumerate() {
            let series: Vec<Curve> = cols
                .iter()
                .flat_map(|&i| {
                    finite_runs(&m.epoch, &m.losses[i].1, false)
                        .into_iter()
                        .map(move |r| (r, styles[i].0, styles[i].1))
                })
                .collect();
            epoch_panel(
                &panels[k],
                x.clone(),
                &format!("{term} loss"),
                &series,
                &marks,
            )?;
        }
        if let Some(lr) = lr {
            let series = vec![(finite_runs(&m.epoch, lr, true).concat(), BLACK, false)];
            epoch_panel(
                &panels[per_term.len()],
                x.clone(),
                "learning rate",
                &series,
                &marks,
            )?;
        }
        Ok(())
    })
}

/// The term a `train_X` / `val_X` column belongs to (`X`; other names are their own).
fn term_of(name: &str) -> String {
    name.strip_prefix("train_")
        .or_else(|| name.strip_prefix("val_"))
        .unwrap_or(name)
        .to_string()
}

/// One captioned panel against epoch: log y when every value is positive, else linear;
/// vertical `marks` (epoch, colour, dashed).
fn epoch_panel(
    area: &Area,
    x: std::ops::Range<f64>,
    caption: &str,
    series: &[Curve],
    marks: &[(f64, RGBColor, bool)],
) -> DrawResult {
    let values = || series.iter().flat_map(|(r, _, _)| r.iter().map(|p| p.1));
    let positive = values().all(|v| v > 0.0);
    if positive {
        let y = log_range(values()).expect("positive values");
        let keys = log_keys(&y);
        let mut c = ChartBuilder::on(area)
            .margin(12)
            .margin_right(28)
            .caption(caption, (FONT, LABEL_PX + 2))
            .x_label_area_size(60)
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(x, y.clone().log_scale().with_key_points(keys))?;
        c.configure_mesh()
            .x_desc("epoch")
            .axis_desc_style((FONT, LABEL_PX))
            .label_style((FONT, TICK_PX))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(205, 205, 205))
            .y_label_formatter(&|v: &f64| {
                if *v >= 0.01 && *v < 1e4 {
                    log_value_label(*v)
                } else {
                    format!("{v:.0e}")
                }
            })
            .x_label_formatter(&|v: &f64| format!("{v:.0}"))
            .draw()?;
        for (run, color, dashed) in series {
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
        for (e, col, dashed) in marks {
            let line = vec![(*e, y.start), (*e, y.end)];
            if *dashed {
                c.draw_series(DashedLineSeries::new(line, 10, 6, col.stroke_width(2)))?;
            } else {
                c.draw_series(LineSeries::new(line, col.stroke_width(2)))?;
            }
        }
    } else {
        let y = padded(values(), 1e-6).expect("finite values");
        let mut c = chart(
            area,
            x,
            y.clone(),
            Some("epoch"),
            "",
            Some(caption),
            IntegerTicks::X,
        )?;
        for (run, color, dashed) in series {
            if *dashed {
                draw_dashed(&mut c, run, *color)?;
            } else {
                c.draw_series(LineSeries::new(run.clone(), color.stroke_width(2)))?;
            }
        }
        for (e, col, dashed) in marks {
            let line = [(*e, y.start), (*e, y.end)];
            if *dashed {
                draw_dashed(&mut c, &line, *col)?;
            } else {
                c.draw_series(LineSeries::new(line, col.stroke_width(2)))?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metrics(losses: Vec<(&str, Vec<f64>)>) -> TrainingMetrics {
        TrainingMetrics {
            path: "m.csv".into(),
            epoch: (1..=losses[0].1.len()).map(|e| e as f64).collect(),
            losses: losses
                .into_iter()
                .map(|(n, v)| (n.to_string(), v))
                .collect(),
            lr: None,
            phase: None,
            skipped_columns: Vec::new(),
        }
    }

    #[test]
    fn metrics_csv_columns_are_icd_trains_header() {
        let row = |epoch, phase, nll| icd_train::metrics::EpochMetrics {
            epoch,
            phase,
            lr: 0.002,
            train: [0.9, 0.5, 0.1, nll, 0.0],
            val: [1.0, 0.6, 0.2, nll, 0.0],
            val_cal_nll: nll,
            seconds: 3.1,
        };
        let rows = [row(1, 1, f64::NAN), row(2, 1, f64::NAN), row(3, 2, -0.2)];
        let m = TrainingMetrics::from_epochs(Path::new("m.csv"), &rows);
        assert_eq!(m.epoch, vec![1.0, 2.0, 3.0]);
        let names: Vec<&str> = m.losses.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            [
                "train_total",
                "train_l1",
                "train_smooth",
                "train_nll",
                "train_reg",
                "val_total",
                "val_l1",
                "val_smooth",
                "val_nll",
                "val_reg",
                "val_cal_nll"
            ]
        );
        assert_eq!(m.skipped_columns, ["seconds"]);
        assert!(m.losses[3].1[0].is_nan());
        assert_eq!(m.losses[10].1[2], -0.2);
        assert_eq!(m.lr.as_deref(), Some(&[0.002, 0.002, 0.002][..]));
        assert_eq!(m.phase_boundaries(), vec![2.5]);
    }

    #[test]
    fn metrics_csv_errors_keep_file_line_and_column() {
        let dir = std::env::temp_dir().join(format!("exp-metrics-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("metrics.csv");
        let header = icd_train::metrics::CSV_HEADER;
        std::fs::write(
            &p,
            format!("{header}\n1,1,1e-3,1,1,1,1,1,1,abc,1,1,1,1,2.0\n"),
        )
        .unwrap();
        let e = TrainingMetrics::read_csv(&p).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "{}:2: column \"val_l1\": \"abc\" is not a number",
                p.display()
            )
        );
        assert!(matches!(e, ExpError::Parse { line: 2, .. }));
        std::fs::write(&p, format!("{header}\n")).unwrap();
        let e = TrainingMetrics::read_csv(&p).unwrap_err();
        assert!(
            e.to_string().ends_with("no data rows after the header"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn training_plot_skips_empty_columns_and_refuses_all_empty() {
        let dir = std::env::temp_dir().join(format!("exp-train-{}", std::process::id()));
        let m = metrics(vec![
            ("train_loss", vec![0.5, 0.4]),
            ("val_loss", vec![f64::NAN, f64::NAN]),
        ]);
        let p = dir.join("t.png");
        plot_training_curves(&p, "t", &m, &TrainingCurvesOptions::default()).unwrap();
        assert!(crate::figures::is_nontrivial_png(&p, 10_000));
        let m = metrics(vec![("val_loss", vec![f64::NAN])]);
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
}
