//! Per-epoch metrics and the `metrics.csv` file of a run.

use serde::{Deserialize, Serialize};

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
    /// Wall-clock time of the epoch (training + validation) [s].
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
}
