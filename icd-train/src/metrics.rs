//! Per-epoch metrics and the `metrics.csv` file of a run: its writer ([`to_csv`]) and its
//! reader ([`from_csv`], [`read_csv`]), so the format has one owner.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The five loss values `[total, l1, smooth, nll, reg]` (unweighted terms, weighted total).
pub type LossValues = [f64; 5];

/// One row of `metrics.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    pub epoch: usize,
    pub phase: usize,
    /// Learning rate used during this epoch.
    pub lr: f64,
    /// Batch-weighted means over the epoch (with dropout, as trained).
    pub train: LossValues,
    /// On the validation windows, without dropout, with this epoch's loss weights.
    pub val: LossValues,
    /// Validation NLL after the per-axis variance calibration fitted on the same windows
    /// (`trainer::calibrated_nll`; the `calibrated_nll` selection criterion). NaN in
    /// state files written before it existed.
    #[serde(default = "nan")]
    pub val_cal_nll: f64,
    /// Wall-clock time of the epoch (training + validation) \[s\].
    pub seconds: f64,
}

fn nan() -> f64 {
    f64::NAN
}

pub const CSV_HEADER: &str = "epoch,phase,lr,train_total,train_l1,train_smooth,train_nll,train_reg,val_total,val_l1,val_smooth,val_nll,val_reg,val_cal_nll,seconds";

/// The CSV text of `rows` (header included).
pub fn to_csv(rows: &[EpochMetrics]) -> String {
    let mut s = String::from(CSV_HEADER);
    s.push('\n');
    for r in rows {
        let v: Vec<String> = r
            .train
            .iter()
            .chain(r.val.iter())
            .chain(std::iter::once(&r.val_cal_nll))
            .map(|x| format!("{x:.8e}"))
            .collect();
        s.push_str(&format!(
            "{},{},{:.6e},{},{:.3}\n",
            r.epoch,
            r.phase,
            r.lr,
            v.join(","),
            r.seconds
        ));
    }
    s
}

/// The header of `metrics.csv` files written before `val_cal_nll` was logged; [`from_csv`]
/// reads their `val_cal_nll` as NaN (as `state.json` files of that time).
pub const CSV_HEADER_WITHOUT_VAL_CAL_NLL: &str = "epoch,phase,lr,train_total,train_l1,train_smooth,train_nll,train_reg,val_total,val_l1,val_smooth,val_nll,val_reg,seconds";

/// A `metrics.csv` that [`from_csv`] cannot read; every message names the file and, for a
/// bad row, its 1-based line and the column at fault.
#[derive(Debug, thiserror::Error)]
pub enum MetricsCsvError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A whole-file problem (no header, an unknown header).
    #[error("{}: {message}", path.display())]
    File { path: PathBuf, message: String },
    /// A malformed row.
    #[error("{}:{line}: {message}", path.display())]
    Line {
        path: PathBuf,
        line: usize,
        message: String,
    },
}

/// Reads `path` with [`from_csv`].
pub fn read_csv(path: &Path) -> Result<Vec<EpochMetrics>, MetricsCsvError> {
    let text = std::fs::read_to_string(path).map_err(|source| MetricsCsvError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    from_csv(&text, path)
}

/// The rows of `metrics.csv` text as [`to_csv`] writes it (`path` names the file in errors).
/// The header must be [`CSV_HEADER`] or [`CSV_HEADER_WITHOUT_VAL_CAL_NLL`]; blank lines are
/// skipped (as are `\r` line ends); every row has one field per column: whole numbers for
/// `epoch` and `phase`, numbers (`NaN` included, as the writer writes it) elsewhere. A header
/// without rows is an empty run.
pub fn from_csv(text: &str, path: &Path) -> Result<Vec<EpochMetrics>, MetricsCsvError> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim_end_matches('\r')))
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err(MetricsCsvError::File {
            path: path.to_path_buf(),
            message: "empty metrics file (no header row)".into(),
        });
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let with_cal = if names.join(",") == CSV_HEADER {
        true
    } else if names.join(",") == CSV_HEADER_WITHOUT_VAL_CAL_NLL {
        false
    } else {
        return Err(MetricsCsvError::File {
            path: path.to_path_buf(),
            message: format!("the header is not icd-train's (expected `{CSV_HEADER}`)"),
        });
    };
    let mut rows = Vec::new();
    for (line, text) in lines {
        let err = |message: String| MetricsCsvError::Line {
            path: path.to_path_buf(),
            line,
            message,
        };
        let fields: Vec<&str> = text.split(',').map(str::trim).collect();
        if fields.len() != names.len() {
            return Err(err(format!(
                "{} fields, the header has {}",
                fields.len(),
                names.len()
            )));
        }
        let whole = |j: usize| -> Result<usize, MetricsCsvError> {
            fields[j].parse().map_err(|_| {
                err(format!(
                    "column {:?}: {:?} is not a whole number",
                    names[j], fields[j]
                ))
            })
        };
        let number = |j: usize| -> Result<f64, MetricsCsvError> {
            fields[j].parse().map_err(|_| {
                err(format!(
                    "column {:?}: {:?} is not a number",
                    names[j], fields[j]
                ))
            })
        };
        let terms = |first: usize| -> Result<LossValues, MetricsCsvError> {
            let mut v = [0.0; 5];
            for (k, x) in v.iter_mut().enumerate() {
                *x = number(first + k)?;
            }
            Ok(v)
        };
        rows.push(EpochMetrics {
            epoch: whole(0)?,
            phase: whole(1)?,
            lr: number(2)?,
            train: terms(3)?,
            val: terms(8)?,
            val_cal_nll: if with_cal { number(13)? } else { f64::NAN },
            seconds: number(names.len() - 1)?,
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_has_one_line_per_epoch_and_all_columns() {
        let row = EpochMetrics {
            epoch: 3,
            phase: 1,
            lr: 0.002,
            train: [1.0, 0.5, 2.0, 0.0, 0.0],
            val: [1.5, 0.7, 1.0, 0.1, 0.2],
            val_cal_nll: 0.5,
            seconds: 1.25,
        };
        let csv = to_csv(&[row.clone(), EpochMetrics { epoch: 4, ..row }]);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 3);
        let ncol = CSV_HEADER.split(',').count();
        assert!(lines.iter().all(|l| l.split(',').count() == ncol));
        let cells: Vec<&str> = lines[1].split(',').collect();
        assert_eq!(cells[0], "3");
        assert_eq!(cells[2].parse::<f64>().unwrap(), 0.002);
        assert_eq!(cells[9].parse::<f64>().unwrap(), 0.7);
        assert_eq!(cells[13].parse::<f64>().unwrap(), 0.5);
    }

    #[test]
    fn csv_round_trips_through_the_reader() {
        let row = EpochMetrics {
            epoch: 1,
            phase: 2,
            lr: 1.234567e-3,
            train: [1.0, 0.123456789, 2.5e-7, -0.75, 0.0],
            val: [1.5, 0.7, 1.0, f64::NAN, 0.2],
            val_cal_nll: -0.31415926,
            seconds: 12.345,
        };
        let rows = vec![row.clone(), EpochMetrics { epoch: 2, ..row }];
        let csv = to_csv(&rows);
        let back = from_csv(&csv, Path::new("m.csv")).unwrap();
        assert_eq!(back.len(), 2);
        // The writer rounds (8 significant digits, lr 7, seconds to ms); the reader returns
        // exactly what was written, so writing again gives the same bytes.
        assert_eq!(to_csv(&back), csv);
        assert_eq!(back[1].epoch, 2);
        assert_eq!(back[0].phase, 2);
        assert!(back[0].val[3].is_nan());
        assert_eq!(back[0].val_cal_nll, -0.31415926);
        assert_eq!(back[0].seconds, 12.345);
        assert!(from_csv(CSV_HEADER, Path::new("m.csv")).unwrap().is_empty());
        // A file of the older layout has no val_cal_nll: read as NaN.
        let old =
            format!("{CSV_HEADER_WITHOUT_VAL_CAL_NLL}\n3,1,2e-3,1,2,3,4,5,6,7,8,9,10,1.5\r\n\n");
        let r = from_csv(&old, Path::new("m.csv")).unwrap();
        assert_eq!(r.len(), 1);
        assert!(r[0].val_cal_nll.is_nan());
        assert_eq!((r[0].val[4], r[0].seconds), (10.0, 1.5));
    }

    #[test]
    fn csv_errors_name_file_line_and_column() {
        let p = Path::new("m.csv");
        let good = to_csv(&[EpochMetrics {
            epoch: 1,
            phase: 1,
            lr: 0.002,
            train: [1.0; 5],
            val: [1.0; 5],
            val_cal_nll: 0.5,
            seconds: 1.0,
        }]);
        let bad = good.replacen("1.00000000e0", "abc", 1);
        assert_eq!(
            from_csv(&bad, p).unwrap_err().to_string(),
            "m.csv:2: column \"train_total\": \"abc\" is not a number"
        );
        let short = format!("{CSV_HEADER}\n1,1,0.002\n");
        assert_eq!(
            from_csv(&short, p).unwrap_err().to_string(),
            "m.csv:2: 3 fields, the header has 15"
        );
        let frac = good.replacen("\n1,1,", "\n1.5,1,", 1);
        assert_eq!(
            from_csv(&frac, p).unwrap_err().to_string(),
            "m.csv:2: column \"epoch\": \"1.5\" is not a whole number"
        );
        let e = from_csv("step,loss\n1,0.5\n", p).unwrap_err().to_string();
        assert!(e.starts_with("m.csv: the header is not icd-train's"), "{e}");
        assert_eq!(
            from_csv("\n", p).unwrap_err().to_string(),
            "m.csv: empty metrics file (no header row)"
        );
        let e = read_csv(Path::new("/nonexistent/metrics.csv")).unwrap_err();
        assert!(
            e.to_string().starts_with("/nonexistent/metrics.csv: "),
            "{e}"
        );
    }
}
