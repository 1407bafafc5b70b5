//! Loss terms against values computed by hand (paper eqs. 7–11).

use burn::prelude::*;
use icd_model::IcdNetOutput;
use icd_model::loss::{self, LossReduction, LossWeights};

fn dev() -> Device {
    Device::flex()
}

fn t2(rows: &[[f32; 3]]) -> Tensor<2> {
    let flat: Vec<f32> = rows.iter().flatten().copied().collect();
    Tensor::from_data(TensorData::new(flat, [rows.len(), 3]), &dev())
}

fn scalar(t: Tensor<1>) -> f64 {
    t.into_scalar::<f32>() as f64
}

fn close(a: f64, b: f64) {
    assert!((a - b).abs() <= 1e-5 * (1.0 + b.abs()), "{a} != {b}");
}

#[test]
fn l1_mean_and_sum() {
    // |errors| = [1,2,3] and [1,1,2]: total 10 over 2 windows × 3 axes.
    let pred = t2(&[[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]]);
    let gt = t2(&[[0.0, 0.0, 0.0], [1.0, -1.0, 2.0]]);
    close(
        scalar(loss::l1_displacement(
            pred.clone(),
            gt.clone(),
            LossReduction::Mean,
        )),
        10.0 / 6.0,
    );
    close(
        scalar(loss::l1_displacement(pred, gt, LossReduction::Sum)),
        10.0 / 2.0,
    );
}

#[test]
fn smoothness_mean_and_sum() {
    // v = [0,0,0], [1,2,0], [3,2,1], Δt = 0.5: (Δv/Δt) = [2,4,0], [4,0,2]; squares sum to 40
    // over 2 steps × 3 axes.
    let v = Tensor::<3>::from_data(
        TensorData::new(
            vec![0.0f32, 0.0, 0.0, 1.0, 2.0, 0.0, 3.0, 2.0, 1.0],
            [1, 3, 3],
        ),
        &dev(),
    );
    close(
        scalar(loss::velocity_smoothness(
            v.clone(),
            0.5,
            LossReduction::Mean,
        )),
        40.0 / 6.0,
    );
    close(
        scalar(loss::velocity_smoothness(v, 0.5, LossReduction::Sum)),
        40.0,
    );
}

#[test]
fn smoothness_of_constant_velocity_is_zero_and_batch_is_averaged() {
    // Window 1 constant (0), window 2: steps [0,0,0] → [0,0,1] with Δt = 1: one square = 1.
    let v = Tensor::<3>::from_data(
        TensorData::new(
            vec![
                5.0f32, 5.0, 5.0, 5.0, 5.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0,
            ],
            [2, 2, 3],
        ),
        &dev(),
    );
    close(
        scalar(loss::velocity_smoothness(
            v.clone(),
            1.0,
            LossReduction::Mean,
        )),
        1.0 / 6.0,
    );
    close(
        scalar(loss::velocity_smoothness(v, 1.0, LossReduction::Sum)),
        1.0 / 2.0,
    );
}

#[test]
fn gaussian_nll_mean_and_sum() {
    // e = (1, 2, 0), log σ² = (0, ln 4, −ln 2):
    // Σ_k ½[log σ² + e²/σ² + ln 2π] = ½[(0 + 1) + (ln 4 + 1) + (−ln 2 + 0)] + 3·½ ln 2π.
    let ln2 = std::f64::consts::LN_2;
    let ln2pi = (2.0 * std::f64::consts::PI).ln();
    let expected_sum = 0.5 * (1.0 + 2.0 * ln2 + 1.0 - ln2) + 1.5 * ln2pi;
    let pred = t2(&[[0.0, 0.0, 0.0]]);
    let gt = t2(&[[1.0, 2.0, 0.0]]);
    let lv = t2(&[[0.0, (4.0f64).ln() as f32, -(ln2 as f32)]]);
    close(
        scalar(loss::gaussian_nll(
            pred.clone(),
            gt.clone(),
            lv.clone(),
            LossReduction::Sum,
        )),
        expected_sum,
    );
    close(
        scalar(loss::gaussian_nll(pred, gt, lv, LossReduction::Mean)),
        expected_sum / 3.0,
    );
}

#[test]
fn log_var_regularization_uses_per_axis_weights() {
    // λ = (1, 2, 0.5), log σ² = (1, −2, 3): 1·1 + 2·4 + 0.5·9 = 13.5.
    let lv = t2(&[[1.0, -2.0, 3.0]]);
    close(
        scalar(loss::log_var_regularization(
            lv.clone(),
            [1.0, 2.0, 0.5],
            LossReduction::Sum,
        )),
        13.5,
    );
    close(
        scalar(loss::log_var_regularization(
            lv,
            [1.0, 2.0, 0.5],
            LossReduction::Mean,
        )),
        4.5,
    );
}

#[test]
fn total_combines_terms_with_phase_weights() {
    let d = dev();
    // One window, N = 2 steps, Δt = 0.5: v = [1,0,0], [2,0,0] → d = (1.5, 0, 0).
    let velocities = Tensor::<3>::from_data(
        TensorData::new(vec![1.0f32, 0.0, 0.0, 2.0, 0.0, 0.0], [1, 2, 3]),
        &d,
    );
    let out = IcdNetOutput {
        velocities,
        displacement: t2(&[[1.5, 0.0, 0.0]]),
        log_var: t2(&[[0.0, 1.0, 0.0]]),
    };
    let gt = t2(&[[0.5, 1.0, 0.0]]);
    let w = LossWeights {
        alpha: 2.0,
        lambda_smooth: 0.1,
        beta: 0.5,
        gamma: 3.0,
        lambda_reg: [1.0; 3],
        reduction: LossReduction::Sum,
    };
    let terms = loss::total_loss(&out, gt, 0.5, &w);
    let [total, l1, smooth, nll, reg] = terms.values();
    // L1 = |1| + |−1| + 0 = 2; smooth = ((2−1)/0.5)² = 4; reg = 0 + 1 + 0 = 1;
    // NLL = ½[(0 + 1) + (1 + e⁻¹) + 0] + 1.5 ln 2π.
    let ln2pi = (2.0 * std::f64::consts::PI).ln();
    let nll_expected = 0.5 * (1.0 + 1.0 + (-1.0f64).exp()) + 1.5 * ln2pi;
    close(l1, 2.0);
    close(smooth, 4.0);
    close(reg, 1.0);
    close(nll, nll_expected);
    close(
        total,
        2.0 * (2.0 + 0.1 * 4.0) + 0.5 * 1.0 + 3.0 * nll_expected,
    );

    // Phase 1 (β = γ = 0): total = L1 + λ_smooth·smooth only.
    let p1 = loss::total_loss(
        &out,
        t2(&[[0.5, 1.0, 0.0]]),
        0.5,
        &LossWeights {
            reduction: LossReduction::Sum,
            ..LossWeights::paper_phase1()
        },
    );
    close(p1.values()[0], 2.0 + 5e-5 * 4.0);
}

#[test]
fn nll_gradient_matches_analytic_derivative() {
    // ∂/∂(log σ²) of ½[log σ² + e² exp(−log σ²)] = ½(1 − e² exp(−log σ²)); e = 2, log σ² = 0.5.
    let ad = dev().autodiff();
    let lv =
        Tensor::<2>::from_data(TensorData::new(vec![0.5f32, 0.5, 0.5], [1, 3]), &ad).require_grad();
    let pred = Tensor::<2>::from_data(TensorData::new(vec![0.0f32; 3], [1, 3]), &ad);
    let gt = Tensor::<2>::from_data(TensorData::new(vec![2.0f32, 0.0, 0.0], [1, 3]), &ad);
    let l = loss::gaussian_nll(pred, gt, lv.clone(), LossReduction::Sum);
    let grads = l.backward();
    let g: Vec<f32> = lv.grad(&grads).unwrap().into_data().try_to_vec().unwrap();
    close(g[0] as f64, 0.5 * (1.0 - 4.0 * (-0.5f64).exp()));
    close(g[1] as f64, 0.5);
}

#[test]
fn paper_phase_weights() {
    let p1 = LossWeights::paper_phase1();
    assert_eq!(
        (p1.alpha, p1.lambda_smooth, p1.beta, p1.gamma),
        (1.0, 5e-5, 0.0, 0.0)
    );
    let p2 = LossWeights::paper_phase2();
    assert_eq!(
        (p2.alpha, p2.lambda_smooth, p2.beta, p2.gamma),
        (1.0, 5e-5, 0.1, 8.0)
    );
    assert_eq!(p1.reduction, LossReduction::Mean);
}
