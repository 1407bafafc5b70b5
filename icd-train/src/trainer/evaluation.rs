//! Evaluation of a network on a set of windows: the loss terms, per-window errors and raw
//! variances, and the accuracy / uncertainty reports written to `summary.json`.
//!
//! Owns [`UncertaintyReport`], [`EvalReport`], [`WindowErrors`] and the forward passes in
//! validation mode (no dropout, no augmentation, chunks of 256 windows). It must not change
//! weights, draw random numbers or write files: the training loop and the export call it.

use burn::prelude::*;
use icd_model::IcdNet;
use icd_model::export::VarianceCalibration;
use icd_model::loss::{LossWeights, total_loss};
use serde::{Deserialize, Serialize};

use crate::data::{Example, TrainingData, input_batch};
use crate::error::{Result, TrainError};
use crate::metrics::LossValues;

/// How well predicted variances describe the errors of a set of windows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UncertaintyReport {
    /// Fraction of windows with `|e_k| ≤ σ_k`, per axis (68.3 % for a Gaussian).
    pub coverage_1sigma: [f64; 3],
    /// Fraction with `|e_k| ≤ 2σ_k`, per axis (95.4 %).
    pub coverage_2sigma: [f64; 3],
    /// Mean squared Mahalanobis distance `Σ_k e_k²/σ_k²` (3 for a calibrated 3-D Gaussian).
    pub mean_d2: f64,
    /// Mean per-window Gaussian NLL `½ Σ_k [log σ²_k + e_k²/σ²_k + log 2π]` (eq. 10) \[nats\].
    pub nll: f64,
    /// Mean σ per axis \[m\].
    pub mean_sigma_m: [f64; 3],
}

impl UncertaintyReport {
    /// From per-window errors and variances (the variances already scaled if calibrated).
    pub fn new(errors: &[[f64; 3]], variances: &[[f64; 3]]) -> Self {
        let n = errors.len().max(1) as f64;
        let (mut c1, mut c2, mut sig) = ([0.0; 3], [0.0; 3], [0.0; 3]);
        let (mut d2, mut nll) = (0.0, 0.0);
        for (e, v) in errors.iter().zip(variances) {
            for k in 0..3 {
                let s = v[k].sqrt();
                c1[k] += f64::from(u8::from(e[k].abs() <= s));
                c2[k] += f64::from(u8::from(e[k].abs() <= 2.0 * s));
                sig[k] += s;
                let r = e[k] * e[k] / v[k];
                d2 += r;
                nll += 0.5 * (v[k].ln() + r + (2.0 * std::f64::consts::PI).ln());
            }
        }
        Self {
            coverage_1sigma: c1.map(|c| c / n),
            coverage_2sigma: c2.map(|c| c / n),
            mean_d2: d2 / n,
            nll: nll / n,
            mean_sigma_m: sig.map(|s| s / n),
        }
    }
}

/// Window-displacement accuracy and predicted uncertainty on a set of windows, in the frame of
/// the formulation (world for `paper`, body at the window's end for `body`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub windows: usize,
    /// Mean absolute error per axis \[m\].
    pub mae_m: [f64; 3],
    /// Mean Euclidean norm of the error \[m\] (frame-independent: the two formulations compare
    /// on this).
    pub mae_3d_m: f64,
    /// MAE of predicting zero displacement, per axis \[m\] (the trivial baseline, in the
    /// formulation's own frame).
    pub zero_mae_m: [f64; 3],
    /// Mean norm of the displacement, i.e. the 3-D MAE of predicting zero \[m\].
    #[serde(default)]
    pub zero_mae_3d_m: f64,
    /// Mean predicted (raw) σ per axis \[m\].
    pub mean_sigma_m: [f64; 3],
    /// The raw network variances against the errors.
    #[serde(default)]
    pub uncertainty_raw: Option<UncertaintyReport>,
    /// The same with the validation-fitted per-axis scale applied (whether or not the export
    /// applies it by default).
    #[serde(default)]
    pub uncertainty_calibrated: Option<UncertaintyReport>,
}

/// Per-window errors (prediction − ground truth) \[m\] and raw variances \[m²\] of a set.
#[derive(Debug, Clone, Default)]
pub struct WindowErrors {
    pub errors: Vec<[f64; 3]>,
    pub variances: Vec<[f64; 3]>,
    /// Ground-truth displacements \[m\].
    pub targets: Vec<[f64; 3]>,
}

impl WindowErrors {
    /// The accuracy and uncertainty report, with `scale` (the calibration) for the calibrated
    /// part.
    pub fn report(&self, scale: Option<[f64; 3]>) -> EvalReport {
        let n = self.errors.len().max(1) as f64;
        let (mut abs, mut zero) = ([0.0; 3], [0.0; 3]);
        let (mut norm, mut zero3) = (0.0, 0.0);
        for (e, g) in self.errors.iter().zip(&self.targets) {
            for k in 0..3 {
                abs[k] += e[k].abs();
                zero[k] += g[k].abs();
            }
            norm += (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
            zero3 += (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        }
        let raw = UncertaintyReport::new(&self.errors, &self.variances);
        let calibrated = scale.map(|s| {
            let v: Vec<[f64; 3]> = self
                .variances
                .iter()
                .map(|v| std::array::from_fn(|k| v[k] * s[k]))
                .collect();
            UncertaintyReport::new(&self.errors, &v)
        });
        EvalReport {
            windows: self.errors.len(),
            mae_m: abs.map(|v| v / n),
            mae_3d_m: norm / n,
            zero_mae_m: zero.map(|v| v / n),
            zero_mae_3d_m: zero3 / n,
            mean_sigma_m: raw.mean_sigma_m,
            uncertainty_raw: Some(raw),
            uncertainty_calibrated: calibrated,
        }
    }
}

/// The validation NLL after the per-axis variance calibration fitted on the same windows:
/// with `s_k = mean(e_k²/σ²_k)`, `mean_windows ½ Σ_k [log(s_k σ²_k) + e_k²/(s_k σ²_k) + log 2π]
/// = ½ Σ_k [mean log σ²_k + log s_k + 1 + log 2π]`. NaN without windows.
pub fn calibrated_nll(w: &WindowErrors) -> f64 {
    let Some(s) = VarianceCalibration::fit(&w.errors, &w.variances) else {
        return f64::NAN;
    };
    let n = w.variances.len() as f64;
    (0..3)
        .map(|k| {
            let mean_log = w.variances.iter().map(|v| v[k].ln()).sum::<f64>() / n;
            0.5 * (mean_log + s[k].ln() + 1.0 + (2.0 * std::f64::consts::PI).ln())
        })
        .sum()
}

/// Loss values of `model` (validation mode) on `examples`, batch-weighted means, and the
/// per-window errors and raw variances of the same forward passes.
pub fn evaluate_loss(
    model: &IcdNet,
    data: &TrainingData,
    examples: &[Example],
    weights: &LossWeights,
    device: &Device,
) -> Result<(LossValues, WindowErrors)> {
    let mut acc = [0.0; 5];
    let chunk = 256;
    let all: Vec<usize> = (0..examples.len()).collect();
    let mut w = WindowErrors::default();
    for idx in all.chunks(chunk) {
        let (x, y) = input_batch(data, examples, idx, None, device);
        let out = model.forward(x);
        let v = total_loss(&out, y, model.dt(), weights).values();
        for k in 0..5 {
            acc[k] += v[k] * idx.len() as f64;
        }
        collect_errors(&out, examples, idx, &mut w)?;
    }
    Ok((acc.map(|a| a / examples.len().max(1) as f64), w))
}

fn collect_errors(
    out: &icd_model::IcdNetOutput,
    examples: &[Example],
    idx: &[usize],
    w: &mut WindowErrors,
) -> Result<()> {
    let read = |t: Tensor<2>| -> Result<Vec<f32>> {
        t.into_data()
            .try_to_vec()
            .map_err(|e| TrainError::Dataset(format!("readback: {e:?}")))
    };
    let d = read(out.displacement.clone())?;
    let lv = read(out.log_var.clone())?;
    for (j, &i) in idx.iter().enumerate() {
        let gt = examples[i].displacement_m.map(|v| v as f64);
        w.errors
            .push(std::array::from_fn(|k| d[3 * j + k] as f64 - gt[k]));
        w.variances
            .push(std::array::from_fn(|k| (lv[3 * j + k] as f64).exp()));
        w.targets.push(gt);
    }
    Ok(())
}

/// Per-window errors and raw variances of `model` (validation mode) on `examples`.
pub fn window_errors(
    model: &IcdNet,
    data: &TrainingData,
    examples: &[Example],
    device: &Device,
) -> Result<WindowErrors> {
    let mut w = WindowErrors::default();
    let all: Vec<usize> = (0..examples.len()).collect();
    for idx in all.chunks(256) {
        let (x, _) = input_batch(data, examples, idx, None, device);
        let out = model.forward(x);
        collect_errors(&out, examples, idx, &mut w)?;
    }
    Ok(w)
}

/// Displacement MAE and uncertainty of `model` (validation mode) on `examples`; `scale` is
/// the variance calibration for the report's calibrated part.
pub fn evaluate(
    model: &IcdNet,
    data: &TrainingData,
    examples: &[Example],
    scale: Option<[f64; 3]>,
    device: &Device,
) -> Result<EvalReport> {
    Ok(window_errors(model, data, examples, device)?.report(scale))
}
