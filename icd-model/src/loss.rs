//! The loss terms of ICD-Net (paper eqs. 7–10) as separate functions, and their weighted total.
//!
//! ```text
//! L      = α·L_base + β·L_reg + γ·L_NLL                                   (eq. 7)
//! L_base = ‖d − d_GT‖₁ + λ_smooth·Σ_{t=2}^{T/2} ‖(v[t] − v[t−1])/Δt‖²      (eq. 8)
//! L_NLL  = ½ Σ_k [log σ²_k + (d_GT,k − d_k)²/σ²_k + log 2π]              (eq. 10)
//! L_reg  = Σ_k λ_reg,k (log σ²_k)²                                        (eq. 11)
//! ```
//!
//! # Reduction (the paper leaves it open)
//!
//! Taken literally the terms are sums over axes (and the smoothness term over all `T/2 − 1`
//! steps). At T = 1000 (Δt = 2 ms) the summed smoothness term is ~1,000× the L1 term at the start
//! of training and the network never learns displacement (measured with an independent PyTorch
//! implementation). The default is therefore [`LossReduction::Mean`], the per-element means
//! `torch.mean` / `F.l1_loss` compute:
//!
//! | term | `Mean` (default) | `Sum` (literal) |
//! | --- | --- | --- |
//! | L1 | mean over the `B·3` elements | per window Σ over 3 axes, mean over the batch |
//! | smoothness | mean over the `B·3·(T/2−1)` squared differences | per window Σ over axes and steps, mean over the batch |
//! | NLL | mean over the `B·3` elements of `½[log σ² + e²/σ² + log 2π]` | per window Σ over axes, mean over the batch |
//! | reg | mean over the `B·3` elements of `λ_reg,k (log σ²_k)²` | per window Σ over axes, mean over the batch |
//!
//! Both variants average over the batch: the paper's loss is per window, and a batch mean keeps
//! the learning rate independent of the batch size.

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::model::IcdNetOutput;

/// How each term is reduced over axes, steps and the batch (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LossReduction {
    /// Per-element means (default; the literal sums stall learning at T = 1000).
    #[default]
    Mean,
    /// The paper's literal per-window sums, averaged over the batch.
    Sum,
}

/// `½ log 2π`, the constant of the Gaussian NLL (eq. 10).
const HALF_LOG_2PI: f64 = 0.918_938_533_204_672_7;

/// Reduces a `[B, n]` tensor of per-element values to a scalar `[1]`.
fn reduce(values: Tensor<2>, reduction: LossReduction) -> Tensor<1> {
    match reduction {
        LossReduction::Mean => values.mean(),
        LossReduction::Sum => {
            let [b, _] = values.dims();
            values.sum().div_scalar(b as f64)
        }
    }
}

/// L1 displacement term `‖d − d_GT‖₁` (eq. 8, first part).
///
/// Shapes: `pred`, `target` `[B, 3]`; result `[1]`.
pub fn l1_displacement(pred: Tensor<2>, target: Tensor<2>, reduction: LossReduction) -> Tensor<1> {
    reduce((pred - target).abs(), reduction)
}

/// Velocity smoothness `Σ_{t=2}^{T/2} ‖(v[t] − v[t−1])/Δt‖²` (eq. 8, second part, without
/// `λ_smooth`). The paper writes `d_pred[t]`; those are the per-step outputs of the velocity
/// head (eq. 6 sums them into the displacement).
///
/// Shapes: `velocities` `[B, N, 3]` with `N = T/2 ≥ 2`; result `[1]`.
pub fn velocity_smoothness(velocities: Tensor<3>, dt: f64, reduction: LossReduction) -> Tensor<1> {
    let [b, n, _] = velocities.dims();
    let later = velocities.clone().narrow(1, 1, n - 1);
    let earlier = velocities.narrow(1, 0, n - 1);
    let accel = (later - earlier).div_scalar(dt); // [B, N−1, 3]
    reduce(accel.square().reshape([b, 3 * (n - 1)]), reduction)
}

/// Gaussian negative log-likelihood `½ Σ_k [log σ²_k + (d_GT,k − d_k)²/σ²_k + log 2π]` (eq. 10).
///
/// Shapes: `pred`, `target`, `log_var` `[B, 3]`; result `[1]`.
pub fn gaussian_nll(
    pred: Tensor<2>,
    target: Tensor<2>,
    log_var: Tensor<2>,
    reduction: LossReduction,
) -> Tensor<1> {
    // e²/σ² = e²·exp(−log σ²): one exp and no division by a tiny variance.
    let err2 = (target - pred).square();
    let inv_var = log_var.clone().neg().exp();
    let per_elem = (log_var + err2 * inv_var)
        .mul_scalar(0.5)
        .add_scalar(HALF_LOG_2PI);
    reduce(per_elem, reduction)
}

/// Log-variance regularisation `Σ_k λ_reg,k (log σ²_k)²` (eq. 11).
///
/// Shapes: `log_var` `[B, 3]`; `weights` are `λ_reg,x, λ_reg,y, λ_reg,z`; result `[1]`.
pub fn log_var_regularization(
    log_var: Tensor<2>,
    weights: [f64; 3],
    reduction: LossReduction,
) -> Tensor<1> {
    let w = Tensor::<1>::from_data(
        TensorData::new(weights.iter().map(|&v| v as f32).collect::<Vec<_>>(), [3]),
        &log_var.device(),
    )
    .unsqueeze_dim::<2>(0); // [1, 3]
    reduce(log_var.square() * w, reduction)
}

/// Weights of the total loss (eq. 7) for one training phase, plus the reduction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LossWeights {
    /// α, weight of `L_base`.
    pub alpha: f64,
    /// λ_smooth, weight of the smoothness term inside `L_base`.
    pub lambda_smooth: f64,
    /// β, weight of `L_reg`.
    pub beta: f64,
    /// γ, weight of `L_NLL`.
    pub gamma: f64,
    /// λ_reg,k per axis (the paper gives none; default 1).
    pub lambda_reg: [f64; 3],
    pub reduction: LossReduction,
}

impl LossWeights {
    /// Paper phase 1 (epochs 1–100): α = 1, λ_smooth = 5e-5, β = 0, γ = 0.
    pub fn paper_phase1() -> Self {
        Self {
            alpha: 1.0,
            lambda_smooth: 5e-5,
            beta: 0.0,
            gamma: 0.0,
            lambda_reg: [1.0; 3],
            reduction: LossReduction::Mean,
        }
    }

    /// Paper phase 2 (epochs 101–300): α = 1, λ_smooth = 5e-5, β = 0.1, γ = 8.
    pub fn paper_phase2() -> Self {
        Self {
            beta: 0.1,
            gamma: 8.0,
            ..Self::paper_phase1()
        }
    }
}

/// The loss terms of one batch, each a `[1]` tensor (unweighted), and the weighted total.
#[derive(Debug, Clone)]
pub struct LossTerms {
    pub total: Tensor<1>,
    pub l1: Tensor<1>,
    pub smooth: Tensor<1>,
    pub nll: Tensor<1>,
    pub reg: Tensor<1>,
}

impl LossTerms {
    /// Reads the five scalars back to the host in one go: `[total, l1, smooth, nll, reg]`.
    pub fn values(&self) -> [f64; 5] {
        let all = Tensor::cat(
            vec![
                self.total.clone(),
                self.l1.clone(),
                self.smooth.clone(),
                self.nll.clone(),
                self.reg.clone(),
            ],
            0,
        )
        .detach();
        let v: Vec<f32> = all
            .into_data()
            .try_to_vec()
            .unwrap_or_else(|_| vec![f32::NAN; 5]);
        [
            v[0] as f64,
            v[1] as f64,
            v[2] as f64,
            v[3] as f64,
            v[4] as f64,
        ]
    }
}

/// `L = α·(L1 + λ_smooth·smooth) + β·L_reg + γ·L_NLL` (eq. 7) for one batch.
///
/// `target` is the ground-truth displacement `[B, 3]`; `dt` the velocity-head step.
pub fn total_loss(output: &IcdNetOutput, target: Tensor<2>, dt: f64, w: &LossWeights) -> LossTerms {
    let l1 = l1_displacement(output.displacement.clone(), target.clone(), w.reduction);
    let smooth = velocity_smoothness(output.velocities.clone(), dt, w.reduction);
    let nll = gaussian_nll(
        output.displacement.clone(),
        target,
        output.log_var.clone(),
        w.reduction,
    );
    let reg = log_var_regularization(output.log_var.clone(), w.lambda_reg, w.reduction);
    // Terms with weight 0 are left out of the graph rather than multiplied by 0, so a non-finite
    // value in an inactive term (phase 1 has β = γ = 0) cannot turn the gradient into NaN.
    let mut total = (l1.clone() + smooth.clone().mul_scalar(w.lambda_smooth)).mul_scalar(w.alpha);
    if w.beta != 0.0 {
        total = total + reg.clone().mul_scalar(w.beta);
    }
    if w.gamma != 0.0 {
        total = total + nll.clone().mul_scalar(w.gamma);
    }
    LossTerms {
        total,
        l1,
        smooth,
        nll,
        reg,
    }
}
