//! Network-only evaluation: from ICD-Net's per-window predictions to Table I, the
//! uncertainty-quality rows, the Fig. 3 series and the calibration curve.
//!
//! Conventions (the paper's §IV-C):
//! * The network runs at 1 Hz on consecutive, non-overlapping 1-s windows of a test stretch.
//!   Each prediction gives the displacement `d` over its window and `log σ²` per axis, in the
//!   ground-truth world frame (the frame Table I integrates in).
//! * Positions are integrated from the true position at the first window's start:
//!   `p̂_k = p_GT(t_start,0) + Σ_{j≤k} d_j`, compared with `p_GT(t_end,k)`. The exact start
//!   is not counted as an error sample. Ground truth is interpolated at the window stamps
//!   (linear in position).
//! * Windows must be contiguous (each starts where the previous ended, within
//!   [`CONTIGUITY_TOLERANCE_S`]); a gap would make the integrated positions meaningless.
//! * Uncertainty quality uses the per-window displacement errors `e = d − d_GT` with
//!   `d_GT = p_GT(t_end) − p_GT(t_start)`.
//! * A `body` network (icd-model's body formulation) predicts `d` in the body frame at the
//!   window's end. Network-only evaluation gives it the ground-truth attitude at the window's
//!   end as its gravity input (as in training; the estimator gives its own). Its errors and
//!   σ are scored in that frame, `d_GT = R_GT(t_end)ᵀ (p_GT(t_end) − p_GT(t_start))`, so each
//!   axis is compared with predicting zero in its own frame; Table I integrates
//!   `R_GT(t_end) d` and Fig. 3's bands the rotated variances `Σ_j R_ij² σ_j²`.
//!
//! Predictions come either from running the trained network here ([`predict_test_stretch`],
//! `icd_model::IcdNetPredictor` on the paper split's test stretch, windows cut by
//! `icd_data::windows::window_ending_at` exactly as for training) or from a CSV
//! (`t_start_s,t_end_s,dx,dy,dz,logvar_x,logvar_y,logvar_z`, header required, columns located
//! by name, an optional `frame` column `world` / `body`, default `world`;
//! [`write_predictions_csv`] writes it, so a run's predictions can be re-used).
//! [`predict_range`] runs the network on windows ending every `stride` over any range (overlapping
//! windows, `experiments nn-correlation`); [`groundtruth_displacement`] gives a window's target in
//! its prediction's frame.

use crate::error::{ExpError, Result};
use crate::evaluation::metrics::{
    self, CalibrationPoint, PositionErrorSummary, UncertaintyQuality,
};
use icd_data::{PoseSample, interpolate_pose};
use nalgebra::Vector3;
use std::path::Path;

/// Allowed mismatch between one window's end and the next one's start \[s\].
pub const CONTIGUITY_TOLERANCE_S: f64 = 5e-3;

/// The frame of a prediction's displacement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PredictionFrame {
    /// The ground-truth world frame (the paper's network).
    #[default]
    World,
    /// The body frame at the window's end (the `body` network).
    BodyAtWindowEnd,
}

impl PredictionFrame {
    /// The CSV / report name.
    pub fn name(self) -> &'static str {
        match self {
            PredictionFrame::World => "world",
            PredictionFrame::BodyAtWindowEnd => "body",
        }
    }
}

/// One network prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowPrediction {
    pub t_start_s: f64,
    pub t_end_s: f64,
    /// Displacement over the window \[m\], in `frame`.
    pub displacement_m: Vector3<f64>,
    /// Predicted `log σ²` per axis of `frame` (σ in metres).
    pub log_var: Vector3<f64>,
    pub frame: PredictionFrame,
}

/// Network-only results of one sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct NetworkEvaluation {
    /// Table I metrics (window ends only).
    pub position_errors: PositionErrorSummary,
    pub uncertainty: UncertaintyQuality,
    /// Times of the integrated positions, starting with the first window's start.
    pub t_s: Vec<f64>,
    /// Integrated positions (first = the true start).
    pub positions: Vec<Vector3<f64>>,
    /// 1σ of the integrated positions per axis (accumulated variances; 0 at the start).
    pub sigma: Vec<Vector3<f64>>,
    /// Per-window displacement errors `d − d_GT`.
    pub displacement_errors: Vec<Vector3<f64>>,
    /// The true displacements in the same frame: the error of predicting zero.
    pub groundtruth_displacements: Vec<Vector3<f64>>,
    pub log_var: Vec<Vector3<f64>>,
    /// The frame of the displacement errors, the true displacements and `log_var`.
    pub frame: PredictionFrame,
}

impl NetworkEvaluation {
    /// Per-axis MAE of the window displacements \[m\] (in [`NetworkEvaluation::frame`]).
    pub fn window_mae(&self) -> Vector3<f64> {
        mean_abs(&self.displacement_errors)
    }

    /// Per-axis MAE of predicting zero displacement for every window \[m\].
    pub fn zero_window_mae(&self) -> Vector3<f64> {
        mean_abs(&self.groundtruth_displacements)
    }

    /// Mean 3-D window error ‖d − d_GT‖ \[m\] (frame-independent).
    pub fn window_mae_3d(&self) -> f64 {
        mean_norm(&self.displacement_errors)
    }

    /// Mean ‖d_GT‖ \[m\]: the 3-D error of predicting zero.
    pub fn zero_window_mae_3d(&self) -> f64 {
        mean_norm(&self.groundtruth_displacements)
    }

    /// The uncertainty quality with every variance scaled per axis by `scale` (a
    /// validation-fitted calibration: `σ²_k → s_k σ²_k`).
    pub fn uncertainty_scaled(&self, scale: [f64; 3]) -> Result<UncertaintyQuality> {
        let shift = Vector3::from(scale.map(f64::ln));
        let lv: Vec<Vector3<f64>> = self.log_var.iter().map(|v| v + shift).collect();
        metrics::uncertainty_quality(&self.displacement_errors, &lv)
    }
}

fn mean_abs(v: &[Vector3<f64>]) -> Vector3<f64> {
    v.iter().map(|e| e.abs()).sum::<Vector3<f64>>() / v.len().max(1) as f64
}

fn mean_norm(v: &[Vector3<f64>]) -> f64 {
    v.iter().map(|e| e.norm()).sum::<f64>() / v.len().max(1) as f64
}

impl WindowPrediction {
    /// From a predicted variance `σ²` per axis (the form `icd_model`'s predictor returns).
    pub fn from_variance(
        t_start_s: f64,
        t_end_s: f64,
        displacement_m: [f64; 3],
        variance_m2: [f64; 3],
    ) -> Result<Self> {
        if variance_m2.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(ExpError::Input(format!(
                "predicted variances must be positive and finite, got {variance_m2:?}"
            )));
        }
        Ok(WindowPrediction {
            t_start_s,
            t_end_s,
            displacement_m: Vector3::from(displacement_m),
            log_var: Vector3::from(variance_m2.map(f64::ln)),
            frame: PredictionFrame::World,
        })
    }
}

fn gt_at(gt: &[PoseSample], t: f64) -> Result<Vector3<f64>> {
    Ok(gt_pose_at(gt, t)?.position_m)
}

fn gt_pose_at(gt: &[PoseSample], t: f64) -> Result<PoseSample> {
    interpolate_pose(gt, t).ok_or_else(|| {
        let span = match (gt.first(), gt.last()) {
            (Some(a), Some(b)) => format!("{:.3}..{:.3} s", a.t_s, b.t_s),
            _ => "empty".into(),
        };
        ExpError::Input(format!(
            "window stamp {t:.3} s lies outside the ground truth ({span})"
        ))
    })
}

/// The true displacement over a prediction's window in the prediction's frame:
/// `d_GT = p_GT(t_end) − p_GT(t_start)` in the world frame, `R_GT(t_end)ᵀ d_GT` for a `body`
/// prediction (module docs). The error of the prediction is `displacement_m − d_GT`.
pub fn groundtruth_displacement(gt: &[PoseSample], w: &WindowPrediction) -> Result<Vector3<f64>> {
    let end = gt_pose_at(gt, w.t_end_s)?;
    let d = end.position_m - gt_at(gt, w.t_start_s)?;
    Ok(match w.frame {
        PredictionFrame::World => d,
        PredictionFrame::BodyAtWindowEnd => end.orientation.inverse_transform_vector(&d),
    })
}

/// Evaluates contiguous window predictions against ground truth (sorted by time).
pub fn evaluate(gt: &[PoseSample], preds: &[WindowPrediction]) -> Result<NetworkEvaluation> {
    if preds.is_empty() {
        return Err(ExpError::Input("no network predictions".into()));
    }
    if gt
        .windows(2)
        .any(|w| w[1].t_s.partial_cmp(&w[0].t_s) != Some(std::cmp::Ordering::Greater))
    {
        return Err(ExpError::Input(
            "ground truth stamps must increase strictly for interpolation".into(),
        ));
    }
    for (k, w) in preds.iter().enumerate() {
        if w.t_end_s.partial_cmp(&w.t_start_s) != Some(std::cmp::Ordering::Greater)
            || !w
                .displacement_m
                .iter()
                .chain(w.log_var.iter())
                .all(|x| x.is_finite())
        {
            return Err(ExpError::Input(format!(
                "prediction {k}: empty window or non-finite values"
            )));
        }
        if k > 0 && (w.t_start_s - preds[k - 1].t_end_s).abs() > CONTIGUITY_TOLERANCE_S {
            return Err(ExpError::Input(format!(
                "prediction {k} starts at {:.4} s but the previous window ended at {:.4} s: windows must be contiguous",
                w.t_start_s,
                preds[k - 1].t_end_s
            )));
        }
    }
    let frame = preds[0].frame;
    if let Some(k) = preds.iter().position(|w| w.frame != frame) {
        return Err(ExpError::Input(format!(
            "prediction {k} is in the {} frame, the first in the {} frame: one frame per sequence",
            preds[k].frame.name(),
            frame.name()
        )));
    }
    let start = gt_at(gt, preds[0].t_start_s)?;
    let ends: Vec<PoseSample> = preds
        .iter()
        .map(|w| gt_pose_at(gt, w.t_end_s))
        .collect::<Result<_>>()?;
    // World-frame displacement and per-axis variance, for Table I and Fig. 3.
    let (d_world, var_world): (Vec<Vector3<f64>>, Vec<Vector3<f64>>) = preds
        .iter()
        .zip(&ends)
        .map(|(w, end)| {
            let var = w.log_var.map(f64::exp);
            match frame {
                PredictionFrame::World => (w.displacement_m, var),
                PredictionFrame::BodyAtWindowEnd => {
                    let r = end.orientation.to_rotation_matrix().into_inner();
                    (r * w.displacement_m, r.component_mul(&r) * var)
                }
            }
        })
        .unzip();
    let positions = metrics::integrate_displacements(start, &d_world);
    let sigma = metrics::integrate_variances(&var_world)
        .iter()
        .map(|v| v.map(f64::sqrt))
        .collect();
    let gt_end: Vec<Vector3<f64>> = ends.iter().map(|p| p.position_m).collect();
    let position_errors = metrics::position_errors(&positions[1..], &gt_end)?;
    let groundtruth_displacements: Vec<Vector3<f64>> = preds
        .iter()
        .map(|w| groundtruth_displacement(gt, w))
        .collect::<Result<_>>()?;
    let displacement_errors: Vec<Vector3<f64>> = preds
        .iter()
        .zip(&groundtruth_displacements)
        .map(|(w, d)| w.displacement_m - d)
        .collect();
    let log_var: Vec<Vector3<f64>> = preds.iter().map(|w| w.log_var).collect();
    let uncertainty = metrics::uncertainty_quality(&displacement_errors, &log_var)?;
    let t_s = std::iter::once(preds[0].t_start_s)
        .chain(preds.iter().map(|w| w.t_end_s))
        .collect();
    Ok(NetworkEvaluation {
        position_errors,
        uncertainty,
        t_s,
        positions,
        sigma,
        displacement_errors,
        groundtruth_displacements,
        log_var,
        frame,
    })
}

/// Calibration curve of an evaluation at the levels 0, 0.05, …, 0.95 and 0.99.
/// How to turn the variances a network's predictions hold (what its export applies:
/// calibrated for `body`, raw for `paper`) into each view: multiply σ² per axis by `to_raw`
/// or `to_calibrated` (the validation-fitted scale recorded in the export).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VarianceViews {
    pub to_raw: [f64; 3],
    pub to_calibrated: [f64; 3],
    /// Whether the predictions hold calibrated variances (the export applies its scale).
    pub applied: bool,
}

/// The [`VarianceViews`] of the export in `weights` (only its metadata is read).
pub fn variance_views(weights: &Path) -> Result<VarianceViews> {
    let meta_path = icd_model::export::resolve_export_dir(weights)
        .map_err(|e| ExpError::Input(format!("{}: {e}", weights.display())))?
        .join(icd_model::export::METADATA_FILE);
    let meta = icd_model::ExportMetadata::read(&meta_path)
        .map_err(|e| ExpError::Input(format!("{}: {e}", meta_path.display())))?;
    let (recorded, applied) = (
        meta.recorded_variance_scale(),
        meta.applied_variance_scale(),
    );
    Ok(VarianceViews {
        to_raw: std::array::from_fn(|k| 1.0 / applied[k]),
        to_calibrated: std::array::from_fn(|k| recorded[k] / applied[k]),
        applied: applied.iter().any(|a| *a != 1.0),
    })
}

impl NetworkEvaluation {
    /// The same evaluation with every variance multiplied per axis by `scale` (log σ² and
    /// the integrated σ of the positions; the accumulated variances scale the same way).
    pub fn with_variance_scale(&self, scale: [f64; 3]) -> Result<NetworkEvaluation> {
        let ln: Vector3<f64> = Vector3::from_fn(|k, _| scale[k].ln());
        let sq: Vector3<f64> = Vector3::from_fn(|k, _| scale[k].sqrt());
        Ok(NetworkEvaluation {
            uncertainty: self.uncertainty_scaled(scale)?,
            sigma: self.sigma.iter().map(|s| s.component_mul(&sq)).collect(),
            log_var: self.log_var.iter().map(|l| l + ln).collect(),
            ..self.clone()
        })
    }
}

/// Expected against observed coverage of `±zσ` per axis over `ev`'s windows.
pub fn calibration(ev: &NetworkEvaluation) -> Result<Vec<CalibrationPoint>> {
    let levels: Vec<f64> = (0..20).map(|i| i as f64 / 20.0).chain([0.99]).collect();
    metrics::calibration_curve(&ev.displacement_errors, &ev.log_var, &levels)
}

/// The paper split's test stretch of a sequence: chunks 1–2 of 3 of its IMU ∩ ground-truth
/// span (`icd_data::split`), merged into one contiguous range.
pub fn paper_test_stretch(seq: &icd_data::Sequence) -> Result<(f64, f64)> {
    use icd_data::split::{SequenceSpan, SplitSpec};
    let (a, b) = seq.overlap_s().ok_or_else(|| {
        ExpError::Input(format!(
            "sequence {}: IMU and ground truth do not overlap in time",
            seq.name
        ))
    })?;
    let split =
        SplitSpec::with_test_sequences([seq.name.clone()]).apply_spans(&[SequenceSpan {
            name: seq.name.clone(),
            start_s: a,
            end_s: b,
        }])?;
    test_stretch_of(
        &seq.name,
        split.sequences.iter().flat_map(|s| s.ranges.iter()),
    )?
    .ok_or_else(|| {
        ExpError::Input(format!(
            "sequence {}: the split has no test range",
            seq.name
        ))
    })
}

/// The test ranges among `ranges` (one sequence's) merged into one contiguous stretch; `None`
/// without a test range, an error when they are not contiguous (Table I integrates one
/// stretch per sequence).
pub fn test_stretch_of<'a>(
    sequence: &str,
    ranges: impl IntoIterator<Item = &'a icd_data::split::TimeRange>,
) -> Result<Option<(f64, f64)>> {
    let mut test: Vec<(f64, f64)> = ranges
        .into_iter()
        .filter(|r| r.role == icd_data::split::Role::Test)
        .map(|r| (r.start_s, r.end_s))
        .collect();
    test.sort_by(|x, y| x.0.total_cmp(&y.0));
    let Some(&first) = test.first() else {
        return Ok(None);
    };
    let mut stretch = first;
    for r in &test[1..] {
        if (r.0 - stretch.1).abs() > 1e-6 {
            return Err(ExpError::Input(format!(
                "sequence {sequence}: test ranges are not contiguous"
            )));
        }
        stretch.1 = r.1;
    }
    Ok(Some(stretch))
}

/// Runs the network at 1 window per window length (1 Hz for 1-s windows) over `stretch`:
/// consecutive windows on icd-train's test grid ([`predict_range`] with the window length as
/// stride), so the report's test windows are the ones icd-train's `summary.json` scores. A
/// window the IMU cannot fill (gap, missing data) ends the run there, since integration needs
/// contiguity.
pub fn predict_test_stretch(
    seq: &icd_data::Sequence,
    stretch: (f64, f64),
    predictor: &icd_model::IcdNetPredictor,
) -> Result<Vec<WindowPrediction>> {
    let preds: Vec<WindowPrediction> =
        predict_range(seq, stretch, predictor.window_s(), predictor)?
            .into_iter()
            .map_while(|p| p)
            .collect();
    if preds.is_empty() {
        return Err(ExpError::Input(format!(
            "sequence {}: no complete {} s window of {} IMU samples in the test stretch {:.3}..{:.3} s",
            seq.name,
            predictor.window_s(),
            predictor.samples(),
            stretch.0,
            stretch.1
        )));
    }
    Ok(preds)
}

/// Runs the network on the windows starting every `stride_s` over `range`, on the grid
/// icd-train cuts its windows on (`icd_data::windows::grid_inputs`: the `k`-th window (from 0)
/// starts at the first IMU sample at or after `range.0 + k·stride_s`, the last ends at or
/// before `range.1`). Entry `k` is `None` where the IMU cannot fill that window (gap, missing
/// data), so the entries stay on the stride's grid. A `body` network gets the ground-truth
/// attitude at each window's end (module docs).
pub fn predict_range(
    seq: &icd_data::Sequence,
    range: (f64, f64),
    stride_s: f64,
    predictor: &icd_model::IcdNetPredictor,
) -> Result<Vec<Option<WindowPrediction>>> {
    if !(stride_s.is_finite() && stride_s > 0.0) {
        return Err(ExpError::Input(format!(
            "the stride must be positive, got {stride_s} s"
        )));
    }
    let (window_s, samples) = (predictor.window_s(), predictor.samples());
    let slots = icd_data::windows::grid_inputs(seq, range, stride_s, window_s, samples);
    let inputs: Vec<&icd_data::windows::ImuInput> = slots.iter().flatten().collect();
    if inputs.is_empty() {
        return Ok(vec![None; slots.len()]);
    }
    let body = predictor.formulation() == icd_model::Formulation::Body;
    let preds = if body {
        // Network-only evaluation: the ground-truth attitude at each window's end is the
        // gravity input (module docs).
        let q: Vec<[f64; 4]> = inputs
            .iter()
            .map(|w| {
                let c = gt_pose_at(&seq.groundtruth, w.t_end_s)?
                    .orientation
                    .into_inner();
                Ok([c.i, c.j, c.k, c.w])
            })
            .collect::<Result<_>>()?;
        let windows: Vec<icd_model::BodyWindow<'_>> = inputs
            .iter()
            .zip(&q)
            .map(|(w, q)| icd_model::BodyWindow {
                imu: &w.imu,
                orientation_end_xyzw: *q,
            })
            .collect();
        predictor.predict_body(&windows)
    } else {
        let refs: Vec<&[f32]> = inputs.iter().map(|w| w.imu.as_slice()).collect();
        predictor.predict(&refs)
    }
    .map_err(|e| ExpError::Input(format!("ICD-Net inference on {}: {e}", seq.name)))?;
    let frame = if body {
        PredictionFrame::BodyAtWindowEnd
    } else {
        PredictionFrame::World
    };
    let mut preds = inputs.iter().zip(preds).map(|(w, p)| {
        let mut wp = WindowPrediction::from_variance(
            w.t_start_s,
            w.t_end_s,
            p.displacement_m,
            p.variance_m2,
        )?;
        wp.frame = frame;
        Ok(wp)
    });
    slots
        .iter()
        .map(|slot| {
            slot.as_ref()
                .map(|_| preds.next().expect("one prediction per input"))
                .transpose()
        })
        .collect()
}

/// [`predict_test_stretch`], the predictions written to `csv` ([`write_predictions_csv`]) and
/// [`evaluate`]d against the sequence's ground truth; an evaluation error is prefixed with
/// `context`.
pub fn predict_save_evaluate(
    seq: &icd_data::Sequence,
    stretch: (f64, f64),
    predictor: &icd_model::IcdNetPredictor,
    csv: &Path,
    context: &str,
) -> Result<NetworkEvaluation> {
    let preds = predict_test_stretch(seq, stretch, predictor)?;
    write_predictions_csv(csv, &preds)?;
    evaluate(&seq.groundtruth, &preds).map_err(|e| ExpError::Input(format!("{context}: {e}")))
}

/// Writes predictions in the CSV format [`read_predictions_csv`] reads (full precision).
pub fn write_predictions_csv(path: &Path, preds: &[WindowPrediction]) -> Result<()> {
    let mut s = PRED_COLUMNS.join(",");
    s.push_str(",frame\n");
    for w in preds {
        let v = [
            w.t_start_s,
            w.t_end_s,
            w.displacement_m.x,
            w.displacement_m.y,
            w.displacement_m.z,
            w.log_var.x,
            w.log_var.y,
            w.log_var.z,
        ];
        s.push_str(
            &v.iter()
                .map(|x| format!("{x:?}"))
                .collect::<Vec<_>>()
                .join(","),
        );
        s.push(',');
        s.push_str(w.frame.name());
        s.push('\n');
    }
    Ok(icd_data::formats::write_atomic(path, s.as_bytes())?)
}

const PRED_COLUMNS: [&str; 8] = [
    "t_start_s",
    "t_end_s",
    "dx",
    "dy",
    "dz",
    "logvar_x",
    "logvar_y",
    "logvar_z",
];

/// Reads a predictions CSV. Columns are found by name in the header (extra columns are
/// ignored); every row must hold finite numbers. Errors name file, line and column.
pub fn read_predictions_csv(path: &Path) -> Result<Vec<WindowPrediction>> {
    let text = std::fs::read_to_string(path).map_err(|e| ExpError::io(path, e))?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#'));
    let (_, header) = lines.next().ok_or_else(|| ExpError::File {
        path: path.into(),
        message: "empty predictions file (no header)".into(),
    })?;
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let idx: Vec<usize> = PRED_COLUMNS
        .iter()
        .map(|c| {
            names
                .iter()
                .position(|n| n == c)
                .ok_or_else(|| ExpError::File {
                    path: path.into(),
                    message: format!(
                        "no column {c:?} in the header (need {})",
                        PRED_COLUMNS.join(",")
                    ),
                })
        })
        .collect::<Result<_>>()?;
    let frame_col = names.iter().position(|n| *n == "frame");
    let mut out = Vec::new();
    for (ln, line) in lines {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != names.len() {
            return Err(ExpError::parse(
                path,
                ln + 1,
                format!("{} fields, the header has {}", fields.len(), names.len()),
            ));
        }
        let mut v = [0.0; 8];
        for (k, &j) in idx.iter().enumerate() {
            v[k] = fields[j]
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    ExpError::parse(
                        path,
                        ln + 1,
                        format!(
                            "column {:?}: {:?} is not a finite number",
                            PRED_COLUMNS[k], fields[j]
                        ),
                    )
                })?;
        }
        let frame = match frame_col.map(|j| fields[j]) {
            None | Some("world") => PredictionFrame::World,
            Some("body") => PredictionFrame::BodyAtWindowEnd,
            Some(other) => {
                return Err(ExpError::parse(
                    path,
                    ln + 1,
                    format!("column \"frame\": {other:?} is neither \"world\" nor \"body\""),
                ));
            }
        };
        out.push(WindowPrediction {
            t_start_s: v[0],
            t_end_s: v[1],
            displacement_m: Vector3::new(v[2], v[3], v[4]),
            log_var: Vector3::new(v[5], v[6], v[7]),
            frame,
        });
    }
    if out.is_empty() {
        return Err(ExpError::File {
            path: path.into(),
            message: "no prediction rows after the header".into(),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn gt() -> Vec<PoseSample> {
        // Straight line at 1 m/s along x, 10 Hz, t = 0..5 s.
        (0..=50)
            .map(|i| PoseSample {
                t_s: i as f64 / 10.0,
                position_m: Vector3::new(i as f64 / 10.0, 0.0, 1.0),
                orientation: UnitQuaternion::identity(),
            })
            .collect()
    }

    fn w(t: f64, d: [f64; 3], lv: f64) -> WindowPrediction {
        WindowPrediction {
            t_start_s: t,
            t_end_s: t + 1.0,
            displacement_m: Vector3::from(d),
            log_var: Vector3::repeat(lv),
            frame: PredictionFrame::World,
        }
    }

    #[test]
    fn integrates_from_true_start_and_scores_window_ends() {
        // True displacement per window: (1, 0, 0). Predictions overshoot x by 0.5, then are
        // exact, then y is off by −1: from the true start x = 0.5 the integrated positions are
        // x = 2.0, 3.0, 4.0 (y = 0, 0, −1) against GT x = 1.5, 2.5, 3.5 at the window ends.
        let preds = [
            w(0.5, [1.5, 0.0, 0.0], 0.0),
            w(1.5, [1.0, 0.0, 0.0], 0.0),
            w(2.5, [1.0, -1.0, 0.0], (0.25f64).ln()),
        ];
        let ev = evaluate(&gt(), &preds).unwrap();
        assert_eq!(ev.t_s, vec![0.5, 1.5, 2.5, 3.5]);
        assert!((ev.positions[0] - Vector3::new(0.5, 0.0, 1.0)).norm() < 1e-12);
        // Errors at window ends: (0.5,0,0), (0.5,0,0), (0.5,−1,0).
        let s = ev.position_errors;
        assert!(
            (s.mae[0] - 0.5).abs() < 1e-12
                && (s.mae[1] - 1.0 / 3.0).abs() < 1e-12
                && s.mae[2].abs() < 1e-12
        );
        assert!((s.medae_3d - 0.5).abs() < 1e-12);
        assert!((s.mae_3d - (0.5 + 0.5 + 1.25f64.sqrt()) / 3.0).abs() < 1e-12);
        // Displacement errors (0.5,0,0), (0,0,0), (0,−1,0); σ = 1, 1, 0.5.
        assert!((ev.displacement_errors[2] - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
        // within 1σ on y: |0| ≤ 1, |0| ≤ 1, |−1| > 0.5 → 2/3.
        assert!((ev.uncertainty.within_1sigma[1] - 2.0 / 3.0).abs() < 1e-12);
        // Accumulated σ after 3 windows: sqrt(1 + 1 + 0.25).
        assert!((ev.sigma[3].x - 2.25f64.sqrt()).abs() < 1e-12);
    }

    /// A body-frame prediction on a track whose body is yawed +90° (body x = world y): the
    /// true body-frame displacement of a 1 m/s world-x motion is (0, −1, 0). A body network
    /// that predicts it exactly integrates to the true positions; one that predicts (0, −1.5,
    /// 0) with σ = (1, 2, 0.5) overshoots world x by 0.5 m per window, and its world σ bands
    /// carry σ_y onto x.
    #[test]
    fn body_frame_predictions_are_scored_in_their_frame_and_integrated_in_the_world() {
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let track: Vec<PoseSample> = gt()
            .into_iter()
            .map(|p| PoseSample {
                orientation: yaw,
                ..p
            })
            .collect();
        let body = |t: f64, d: [f64; 3], var: [f64; 3]| {
            let mut p = WindowPrediction::from_variance(t, t + 1.0, d, var).unwrap();
            p.frame = PredictionFrame::BodyAtWindowEnd;
            p
        };
        let exact = [
            body(0.0, [0.0, -1.0, 0.0], [1.0; 3]),
            body(1.0, [0.0, -1.0, 0.0], [1.0; 3]),
        ];
        let ev = evaluate(&track, &exact).unwrap();
        assert_eq!(ev.frame, PredictionFrame::BodyAtWindowEnd);
        assert!(ev.position_errors.mae_3d < 1e-12);
        assert!((ev.positions[2] - Vector3::new(2.0, 0.0, 1.0)).norm() < 1e-12);
        assert!((ev.groundtruth_displacements[0] - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
        assert!((ev.zero_window_mae() - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
        let off = [body(0.0, [0.0, -1.5, 0.0], [1.0, 4.0, 0.25])];
        let ev = evaluate(&track, &off).unwrap();
        assert!((ev.positions[1] - Vector3::new(1.5, 0.0, 1.0)).norm() < 1e-12);
        assert!((ev.window_mae() - Vector3::new(0.0, 0.5, 0.0)).norm() < 1e-12);
        assert!((ev.window_mae_3d() - 0.5).abs() < 1e-12);
        assert!((ev.zero_window_mae_3d() - 1.0).abs() < 1e-12);
        // World σ: x carries body y's σ (2), y body x's (1).
        assert!((ev.sigma[1] - Vector3::new(2.0, 1.0, 0.5)).norm() < 1e-12);
        // |e_y| = 0.5 ≤ σ_y = 2: inside ±1σ; scaled by 1/64 (σ_y = 0.25) it is not.
        assert_eq!(ev.uncertainty.within_1sigma[1], 1.0);
        let scaled = ev.uncertainty_scaled([1.0, 1.0 / 64.0, 1.0]).unwrap();
        assert_eq!(scaled.within_1sigma[1], 0.0);
        // Mixed frames in one sequence are refused.
        let mixed = [exact[0], w(1.0, [1.0, 0.0, 0.0], 0.0)];
        let e = evaluate(&track, &mixed).unwrap_err();
        assert!(e.to_string().contains("one frame per sequence"), "{e}");
    }

    #[test]
    fn from_variance_takes_logs_and_rejects_non_positive() {
        let w =
            WindowPrediction::from_variance(0.0, 1.0, [1.0, 2.0, 3.0], [1.0, 0.25, 4.0]).unwrap();
        assert_eq!(w.log_var, Vector3::new(0.0, 0.25f64.ln(), 4f64.ln()));
        assert!(WindowPrediction::from_variance(0.0, 1.0, [0.0; 3], [1.0, 0.0, 1.0]).is_err());
    }

    #[test]
    fn rejects_gaps_and_windows_outside_ground_truth() {
        let e = evaluate(&gt(), &[w(0.0, [1.0; 3], 0.0), w(1.5, [1.0; 3], 0.0)]).unwrap_err();
        assert!(e.to_string().contains("contiguous"), "{e}");
        let e = evaluate(&gt(), &[w(4.5, [1.0; 3], 0.0)]).unwrap_err();
        assert!(e.to_string().contains("outside the ground truth"), "{e}");
    }

    #[test]
    fn predictions_csv_by_header_names() {
        let dir = std::env::temp_dir().join(format!("exp-pred-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("p.csv");
        std::fs::write(
            &p,
            "t_end_s,t_start_s,dx,dy,dz,logvar_x,logvar_y,logvar_z,extra\n1,0,0.5,0,0,-1,-1,-1,x\n",
        )
        .unwrap();
        let v = read_predictions_csv(&p).unwrap();
        assert_eq!(
            (v[0].t_start_s, v[0].t_end_s, v[0].displacement_m.x),
            (0.0, 1.0, 0.5)
        );
        std::fs::write(
            &p,
            "t_start_s,t_end_s,dx,dy,dz,logvar_x,logvar_y,logvar_z\n0,1,0.5,0,nan,-1,-1,-1\n",
        )
        .unwrap();
        let e = read_predictions_csv(&p).unwrap_err().to_string();
        assert!(
            e.ends_with("p.csv:2: column \"dz\": \"nan\" is not a finite number"),
            "{e}"
        );
        // The frame column round-trips; an unknown frame is an error naming the line.
        let mut body = w(0.0, [0.5, 0.0, 0.0], -1.0);
        body.frame = PredictionFrame::BodyAtWindowEnd;
        write_predictions_csv(&p, &[body]).unwrap();
        assert_eq!(read_predictions_csv(&p).unwrap(), vec![body]);
        std::fs::write(
            &p,
            "t_start_s,t_end_s,dx,dy,dz,logvar_x,logvar_y,logvar_z,frame\n0,1,0,0,0,-1,-1,-1,imu\n",
        )
        .unwrap();
        let e = read_predictions_csv(&p).unwrap_err().to_string();
        assert!(e.contains("p.csv:2: column \"frame\""), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
