//! The training curves: per-term losses (log y, signed terms on a linear panel) and the
//! learning rate against epoch, with the phase boundaries, from a run's `metrics.csv`.
//!
//! The file is read by icd-train's reader (`icd_train::metrics::read_csv`, the format's
//! owner); [`TrainingMetrics`] is the figure's column view of those rows.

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
            draw_boundaries(&mut c, &boundaries, &y)?;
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
