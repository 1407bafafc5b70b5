//! `experiments nn-correlation`: how correlated one trained ICD-Net's displacement errors are
//! between overlapping windows, on its validation windows, so that an estimator taking a 1-s
//! window every `stride` (10 Hz: 90 % shared IMU samples) can weight them.
//!
//! * **Validation ranges** exactly as training cut them: the run's split (`--split FILE`, else
//!   the one its `data_source.json` records, `icd_train::request::recorded_split`, resolved by
//!   `icd_train::dataset::split_spec`), with the hold-out of the run's `[windows]` config
//!   (`icd_data::windows::with_validation_holdout`: the last `validation_fraction` of every
//!   training range). Each range is one contiguous series; ranges are never joined.
//! * **Ground truth** aligned as the run was trained (`config.toml` `windows.gt_alignment`,
//!   as `experiments network`), each range kept inside the aligned ground truth.
//! * **Windows** end every `--stride-s` over each range (the first at its start + 1 s),
//!   [`network::predict_range`]; errors `e = d_NN − d_GT` in the network's own frame (body at
//!   the window's end for `body` exports, world for `paper`,
//!   [`network::groundtruth_displacement`]); `z = e / σ` with the validation-fitted σ (the
//!   export's `variance_calibration.scale` × the raw variance, applied by the export or not).
//! * **Statistics** ([`crate::evaluation::correlation`]): ρ(k) per axis and pooled at lags
//!   `k · stride` up to `--max-lag-s`, centred per range and uncentred; the variance inflation
//!   `F` of `K = round(window / stride)` consecutive measurements; mean, std and RMS of `z`.
//!
//! Writes `OUT/nn_correlation.{md,csv,json}` (the crate's table writer, labelled SIMULATED
//! DATA on simulated datasets) and `OUT/nn_correlation_windows.csv` (every window's `e`, σ and
//! `z`), each atomically.

use crate::commands::network::{aligned_sequence, run_windows};
use crate::error::{ExpError, Result};
use crate::evaluation::correlation::{
    self, Centre, LagCorrelation, Moments, autocorrelation, variance_inflations,
};
use crate::evaluation::network;
use crate::locate::dataset_is_simulated;
use crate::report::tables::{Cell, Column, Table, TableFiles};
use icd_data::split::Role;
use icd_data::windows::with_validation_holdout;
use icd_train::dataset::SplitChoice;
use nalgebra::Vector3;
use std::path::{Path, PathBuf};

/// Default step between window ends \[s\]: the estimator's 10 Hz.
pub const DEFAULT_STRIDE_S: f64 = 0.1;
/// Default largest lag \[s\]: one window length (disjoint windows).
pub const DEFAULT_MAX_LAG_S: f64 = 1.0;

/// Inputs of `experiments nn-correlation`.
#[derive(Debug, Clone, PartialEq)]
pub struct CorrelationInputs {
    pub data: PathBuf,
    /// The training run (export, `config.toml`, `data_source.json`).
    pub weights: PathBuf,
    pub out: PathBuf,
    /// Split file; `None`: the split the run records.
    pub split: Option<PathBuf>,
    pub stride_s: f64,
    pub max_lag_s: f64,
    pub read: icd_data::dataset::ReadOptions,
}

/// One validation range and its windows' normalised errors.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeErrors {
    pub sequence: String,
    /// The range the windows were cut from (inside the aligned ground truth) \[s\].
    pub range_s: (f64, f64),
    /// Windows on the stride grid; `None` where the IMU could not fill one.
    pub windows: Vec<Option<WindowError>>,
}

/// One window's error in the network's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowError {
    pub t_start_s: f64,
    pub t_end_s: f64,
    /// `d_NN − d_GT` \[m\].
    pub error_m: Vector3<f64>,
    /// Calibrated σ \[m\].
    pub sigma_m: Vector3<f64>,
}

impl WindowError {
    pub fn z(&self) -> Vector3<f64> {
        self.error_m.component_div(&self.sigma_m)
    }
}

/// What `nn-correlation` measured and wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct CorrelationOutcome {
    pub table: Table,
    pub files: TableFiles,
    pub windows_csv: PathBuf,
    /// `K`: measurements per window length.
    pub k_window: usize,
    /// F per axis and pooled (index 3), centred per range.
    pub inflation: [Option<f64>; 4],
    pub windows: usize,
    pub ranges: usize,
}

/// The contiguous runs of windows of each range (a missing window splits its range), as `z`.
pub fn series(ranges: &[RangeErrors]) -> Vec<Vec<Vector3<f64>>> {
    let mut out = Vec::new();
    for r in ranges {
        for run in r.windows.split(Option::is_none) {
            if !run.is_empty() {
                out.push(run.iter().flatten().map(WindowError::z).collect());
            }
        }
    }
    out
}

/// `K = round(window / stride)`, and the largest lag in strides.
fn lag_steps(inputs: &CorrelationInputs, window_s: f64) -> Result<(usize, usize)> {
    let (stride, max_lag) = (inputs.stride_s, inputs.max_lag_s);
    if !(stride.is_finite() && stride >= icd_data::windows::MIN_STRIDE_S && stride <= window_s) {
        return Err(ExpError::Input(format!(
            "--stride-s {stride} must be between {} s and the window length {window_s} s",
            icd_data::windows::MIN_STRIDE_S
        )));
    }
    let lags = (max_lag / stride + 1e-9).floor();
    if !(max_lag.is_finite() && lags >= 1.0) {
        return Err(ExpError::Input(format!(
            "--max-lag-s {max_lag} must be at least the stride {stride} s"
        )));
    }
    Ok(((window_s / stride).round() as usize, lags as usize))
}

/// The network's normalised errors on every validation range of the run's split.
pub fn validation_errors(
    inputs: &CorrelationInputs,
    dataset: &icd_data::dataset::Dataset,
    predictor: &icd_model::IcdNetPredictor,
) -> Result<Vec<RangeErrors>> {
    let windows_cfg = run_windows(&inputs.weights)?;
    let split =
        split_spec(inputs, dataset)?.apply_aligned(dataset, windows_cfg.gt_alignment.as_ref())?;
    let held = with_validation_holdout(&split, &windows_cfg);
    let meta = predictor.metadata();
    let (recorded, applied) = (
        meta.recorded_variance_scale(),
        meta.applied_variance_scale(),
    );
    // The predictions' σ² carry `applied`; the calibrated σ² is `recorded` × the raw one.
    let to_calibrated = Vector3::from(std::array::from_fn::<f64, 3, _>(|k| {
        recorded[k] / applied[k]
    }));
    let mut out = Vec::new();
    for ss in &held.sequences {
        for r in ss.ranges.iter().filter(|r| r.role == Role::Validation) {
            let seq = dataset.get(&ss.name).ok_or_else(|| {
                ExpError::Input(format!("split sequence {} is not in the dataset", ss.name))
            })?;
            // The split's spans are on the IMU's clock where the shifted ground truth exists.
            let aligned = aligned_sequence(seq, windows_cfg.gt_alignment.as_ref())?;
            let range = (r.start_s, r.end_s);
            let preds = network::predict_range(&aligned, range, inputs.stride_s, predictor)?;
            let windows = preds
                .iter()
                .map(|p| {
                    p.as_ref()
                        .map(|p| {
                            let d_gt = network::groundtruth_displacement(&aligned.groundtruth, p)?;
                            Ok(WindowError {
                                t_start_s: p.t_start_s,
                                t_end_s: p.t_end_s,
                                error_m: p.displacement_m - d_gt,
                                sigma_m: (p.log_var.map(f64::exp).component_mul(&to_calibrated))
                                    .map(f64::sqrt),
                            })
                        })
                        .transpose()
                })
                .collect::<Result<_>>()?;
            out.push(RangeErrors {
                sequence: ss.name.clone(),
                range_s: range,
                windows,
            });
        }
    }
    if out.is_empty() {
        return Err(ExpError::Input(
            "the split has no validation range (no training range, or validation_fraction 0)"
                .into(),
        ));
    }
    Ok(out)
}

/// The split to take the validation ranges from: `--split`, else the run's recorded one.
fn split_choice(inputs: &CorrelationInputs) -> Result<SplitChoice> {
    if let Some(p) = &inputs.split {
        return Ok(SplitChoice::File(p.clone()));
    }
    Ok(icd_train::request::recorded_split(&inputs.weights)
        .map_err(|e| ExpError::Input(format!("{e:#}")))?
        .unwrap_or(SplitChoice::Default))
}

fn split_spec(
    inputs: &CorrelationInputs,
    dataset: &icd_data::dataset::Dataset,
) -> Result<icd_data::split::SplitSpec> {
    icd_train::dataset::split_spec(dataset, &split_choice(inputs)?)
        .map_err(|e| ExpError::Input(format!("the split: {e}")))
}

fn describe_split(choice: &SplitChoice) -> String {
    match choice {
        SplitChoice::Default => "the default (paper) split".into(),
        SplitChoice::TestSequences(t) => format!("test sequences {}", t.join(", ")),
        SplitChoice::File(p) => format!("split file {}", p.display()),
    }
}

/// `experiments nn-correlation`: measures and writes the table ([module docs](self)).
pub fn nn_correlation(inputs: &CorrelationInputs, command: &str) -> Result<CorrelationOutcome> {
    let simulated = dataset_is_simulated(&inputs.data)?;
    let predictor = icd_model::IcdNetPredictor::load(&inputs.weights)
        .map_err(|e| ExpError::Input(format!("--weights {}: {e}", inputs.weights.display())))?;
    let (k_window, max_lag) = lag_steps(inputs, predictor.window_s())?;
    let dataset = icd_data::dataset::load_dataset_with(&inputs.data, &inputs.read)?;
    for s in &dataset.sequences {
        for r in &s.source.repairs {
            eprintln!("repaired: {r}");
        }
        if let Some(w) = s.gap_warning() {
            eprintln!("{w}");
        }
    }
    let ranges = validation_errors(inputs, &dataset, &predictor)?;
    let z = series(&ranges);
    let centred = autocorrelation(&z, max_lag, Centre::PerRange)?;
    let uncentred = autocorrelation(&z, max_lag, Centre::None)?;
    let m = correlation::moments(&z)?;
    let frame = match predictor.formulation() {
        icd_model::Formulation::Body => network::PredictionFrame::BodyAtWindowEnd,
        _ => network::PredictionFrame::World,
    };
    let mut table = correlation_table(
        inputs.stride_s,
        k_window,
        &centred,
        &uncentred,
        &m,
        frame.name(),
    )?;
    let missing = ranges
        .iter()
        .flat_map(|r| &r.windows)
        .filter(|w| w.is_none())
        .count();
    let meta = predictor.metadata();
    table.note(format!(
        "Network: `{}` ({} formulation), errors in the {} frame; σ = sqrt(scale × raw σ²) with the validation-fitted scale {:?} (applied by the export: {}). Command: `{command}`.",
        inputs.weights.display(),
        predictor.formulation().name(),
        frame.name(),
        meta.recorded_variance_scale(),
        meta.applied_variance_scale() != [1.0; 3],
    ));
    table.note(format!(
        "Validation ranges of {} with the run's hold-out (last {:.0} % of each training range), one series each, never joined: {}. {} windows in {} ranges ({} series){}.",
        describe_split(&split_choice(inputs)?),
        100.0 * run_windows(&inputs.weights)?.validation_fraction,
        ranges
            .iter()
            .map(|r| format!(
                "{} {:.2}–{:.2} s ({})",
                r.sequence,
                r.range_s.0,
                r.range_s.1,
                r.windows.iter().flatten().count()
            ))
            .collect::<Vec<_>>()
            .join(", "),
        m.windows,
        ranges.len(),
        z.len(),
        if missing > 0 {
            format!("; {missing} windows the IMU could not fill split their ranges")
        } else {
            String::new()
        }
    ));
    if simulated {
        table.mark_simulated();
    }
    let files = table.write(&inputs.out)?;
    let windows_csv = inputs.out.join("nn_correlation_windows.csv");
    write_windows_csv(&windows_csv, &ranges)?;
    Ok(CorrelationOutcome {
        inflation: variance_inflations(&centred, k_window),
        table,
        files,
        windows_csv,
        k_window,
        windows: m.windows,
        ranges: ranges.len(),
    })
}

/// The table: one row per lag, then F, ρ at one window length, and the moments of z.
pub fn correlation_table(
    stride_s: f64,
    k_window: usize,
    centred: &[LagCorrelation],
    uncentred: &[LagCorrelation],
    m: &Moments,
    frame: &str,
) -> Result<Table> {
    let mut cols = vec![
        Column::text("quantity", "Quantity"),
        Column::number("lag_s", "Lag", "s", 2),
    ];
    for (prefix, label) in [("", ""), ("uncentred_", " (uncentred)")] {
        for ax in ["x", "y", "z", "pooled"] {
            cols.push(Column::number(
                &format!("{prefix}{ax}"),
                &format!("{ax}{label}"),
                "",
                3,
            ));
        }
    }
    cols.push(Column::number("count", "Pairs / windows", "", 0));
    let mut t = Table::new(
        "nn_correlation",
        &format!(
            "Autocorrelation of ICD-Net's normalised window errors z = e/σ between overlapping windows ({frame} frame, validation windows every {stride_s} s)"
        ),
        cols,
    );
    let values = |l: &LagCorrelation| -> Vec<Cell> {
        l.rho
            .iter()
            .chain(std::iter::once(&l.pooled))
            .map(|v| Cell::from(*v))
            .collect()
    };
    for (c, u) in centred.iter().zip(uncentred) {
        let mut row: Vec<Cell> = vec!["ρ(k)".into(), (c.lag as f64 * stride_s).into()];
        row.extend(values(c));
        row.extend(values(u));
        row.push((c.pairs as f64).into());
        t.push_row(row)?;
    }
    let windows = m.windows as f64;
    let (fc, fu) = (
        variance_inflations(centred, k_window),
        variance_inflations(uncentred, k_window),
    );
    let mut row: Vec<Cell> = vec![format!("F (K = {k_window})").as_str().into(), Cell::Missing];
    row.extend(fc.iter().chain(&fu).map(|v| Cell::from(*v)));
    row.push(windows.into());
    t.push_row(row)?;
    if let (Some(c), Some(u)) = (
        centred.iter().find(|l| l.lag == k_window),
        uncentred.iter().find(|l| l.lag == k_window),
    ) {
        let mut row: Vec<Cell> = vec![
            "ρ at one window length (disjoint windows)".into(),
            (k_window as f64 * stride_s).into(),
        ];
        row.extend(values(c));
        row.extend(values(u));
        row.push((c.pairs as f64).into());
        t.push_row(row)?;
    }
    for (name, v) in [("mean z", m.mean), ("std z", m.std), ("rms z", m.rms)] {
        let mut row: Vec<Cell> = vec![name.into(), Cell::Missing];
        row.extend(v.iter().map(|x| Cell::from(*x)));
        row.extend([Cell::Missing, Cell::Missing, Cell::Missing, Cell::Missing]);
        row.push(windows.into());
        t.push_row(row)?;
    }
    t.note(
        "ρ(k) = c(k)/c(0) pooled over the validation ranges: c(k) = Σ z̃_t z̃_{t+k} over all pairs within a range / number of pairs, c(0) = Σ z̃² / number of windows; z̃ = z minus its range's mean (centred) or z itself (uncentred: errors assumed to have mean zero). Pooled = the three axes' sums together. Centring per range biases ρ by about −F/n for ranges of n windows.",
    );
    t.note(format!(
        "F = 1 + 2 Σ_{{k=1}}^{{K−1}} (1 − k/K) ρ(k): the variance of the mean of K = {k_window} consecutive measurements (one window length) over σ²/K, i.e. by how much treating them as independent overstates their information. Mean / std / rms z over all windows (rms 1 = σ calibrated on these windows)."
    ));
    Ok(t)
}

/// Every window's error, σ and z (full precision), atomically.
fn write_windows_csv(path: &Path, ranges: &[RangeErrors]) -> Result<()> {
    let mut s = String::from(
        "sequence,range,t_start_s,t_end_s,e_x_m,e_y_m,e_z_m,sigma_x_m,sigma_y_m,sigma_z_m,z_x,z_y,z_z\n",
    );
    for (i, r) in ranges.iter().enumerate() {
        for w in r.windows.iter().flatten() {
            let z = w.z();
            let v = [
                w.t_start_s,
                w.t_end_s,
                w.error_m.x,
                w.error_m.y,
                w.error_m.z,
                w.sigma_m.x,
                w.sigma_m.y,
                w.sigma_m.z,
                z.x,
                z.y,
                z.z,
            ];
            s.push_str(&format!("{},{i}", r.sequence));
            for x in v {
                s.push_str(&format!(",{x:?}"));
            }
            s.push('\n');
        }
    }
    Ok(icd_data::formats::write_atomic(path, s.as_bytes())?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn w(x: f64) -> Option<WindowError> {
        Some(WindowError {
            t_start_s: 0.0,
            t_end_s: 1.0,
            error_m: Vector3::repeat(x),
            sigma_m: Vector3::repeat(2.0),
        })
    }

    /// Missing windows and range boundaries both end a series; z = e / σ.
    #[test]
    fn series_split_at_ranges_and_missing_windows() {
        let r = |windows| RangeErrors {
            sequence: "s".into(),
            range_s: (0.0, 1.0),
            windows,
        };
        let s = series(&[r(vec![w(2.0), None, w(4.0), w(6.0)]), r(vec![None, w(8.0)])]);
        let x: Vec<Vec<f64>> = s.iter().map(|v| v.iter().map(|z| z.x).collect()).collect();
        assert_eq!(x, vec![vec![1.0], vec![2.0, 3.0], vec![4.0]]);
    }

    #[test]
    fn table_has_a_row_per_lag_and_the_summary() {
        let z: Vec<Vec<Vector3<f64>>> = vec![
            (0..30)
                .map(|t| Vector3::repeat(((t * 7) % 5) as f64 - 2.0))
                .collect(),
        ];
        let c = autocorrelation(&z, 10, Centre::PerRange).unwrap();
        let u = autocorrelation(&z, 10, Centre::None).unwrap();
        let m = correlation::moments(&z).unwrap();
        let t = correlation_table(0.1, 10, &c, &u, &m, "body").unwrap();
        // 10 lags, F, ρ at 1 s, mean / std / rms.
        assert_eq!(t.rows.len(), 15);
        assert_eq!(t.rows[10][0], Cell::from("F (K = 10)"));
        assert_eq!(t.rows[11][1], Cell::Value(1.0));
    }
}
