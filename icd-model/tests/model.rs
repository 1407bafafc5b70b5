//! ICD-Net against an independent plain-Rust implementation of the paper's network (explicit
//! convolution loops, LayerNorm formula), parameter counts, shapes for T = 1000/200/100,
//! clamping and dropout.

use burn::prelude::*;
use icd_model::model::dropout_mask;
use icd_model::{IcdNet, IcdNetConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn dev() -> Device {
    Device::flex()
}

fn vals<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

fn leaky(x: f64, s: f64) -> f64 {
    if x >= 0.0 { x } else { s * x }
}

/// y = x·W + b with Burn's row layout `W [d_in, d_out]`.
fn dense(x: &[f64], w: &[f32], b: &[f32], d_out: usize) -> Vec<f64> {
    (0..d_out)
        .map(|o| {
            b[o] as f64
                + x.iter()
                    .enumerate()
                    .map(|(i, xi)| xi * w[i * d_out + o] as f64)
                    .sum::<f64>()
        })
        .collect()
}

/// The paper's forward pass written out with loops, reading the weights of `net`.
/// Returns (velocities [T/2·3], displacement [3], log_var [3]) for one window `x [C·T]`
/// (C = 6; 9 for the body formulation, whose gravity channels 6–8 are three more inputs of
/// both conv branches and/or more raw rows of FC1, as its `gravity_input` says).
fn reference_forward(
    net: &IcdNet,
    cfg: &IcdNetConfig,
    x: &[f32],
) -> (Vec<f64>, [f64; 3], [f64; 3]) {
    let t = cfg.samples;
    let steps = t / 2;
    let c = cfg.conv_channels;
    let ni = cfg.conv_inputs(); // 6, or 12 with gravity in the convolutions
    let cw = vals(net.conv_weight.val()); // [2, ni, C]: (branch, 2·in + tap, out)
    let cb = vals(net.conv_bias.val()); // [2, 1, C]
    // Conv1d(3 → C, kernel 2, stride 2) per branch: y[o, s] = b[o] + Σ_i Σ_k w[o, i, k]·x[i, 2s + k],
    // the inputs i being the branch's 3 channels, then (body) the 3 gravity channels.
    let mut features = Vec::new();
    for br in 0..2 {
        for s in 0..steps {
            for o in 0..c {
                let mut y = cb[br * c + o] as f64;
                for i in 0..ni / 2 {
                    let channel = if i < 3 { 3 * br + i } else { 6 + (i - 3) };
                    for k in 0..2 {
                        let w = cw[br * ni * c + (2 * i + k) * c + o] as f64;
                        y += w * x[channel * t + 2 * s + k] as f64;
                    }
                }
                features.push(leaky(y, cfg.leaky_slope));
            }
        }
    }
    features.extend(x[..cfg.raw_channels() * t].iter().map(|&v| v as f64));
    assert_eq!(features.len(), cfg.fc1_input());

    // FC1 on the concatenation: its weight is the conv rows stacked on the raw rows.
    let mut w1 = vals(net.fc1_conv.weight.val());
    w1.extend(vals(net.fc1_raw.weight.val()));
    assert!(net.fc1_raw.bias.is_none());
    let z = dense(
        &features,
        &w1,
        &vals(net.fc1_conv.bias.as_ref().unwrap().val()),
        cfg.fc1,
    );
    let mean = z.iter().sum::<f64>() / z.len() as f64;
    let var = z.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / z.len() as f64;
    let gamma = vals(net.norm.gamma.val());
    let beta = vals(net.norm.beta.as_ref().unwrap().val());
    let z: Vec<f64> = z
        .iter()
        .enumerate()
        .map(|(i, v)| {
            leaky(
                (v - mean) / (var + 1e-5).sqrt() * gamma[i] as f64 + beta[i] as f64,
                cfg.leaky_slope,
            )
        })
        .collect();
    let h = dense(
        &z,
        &vals(net.fc2.weight.val()),
        &vals(net.fc2.bias.as_ref().unwrap().val()),
        cfg.fc2,
    );
    let v = dense(
        &h,
        &vals(net.velocity_head.weight.val()),
        &vals(net.velocity_head.bias.as_ref().unwrap().val()),
        3 * steps,
    );
    let dt = cfg.window_s / steps as f64;
    let mut d = [0.0; 3];
    for s in 0..steps {
        for k in 0..3 {
            d[k] += v[3 * s + k] * dt;
        }
    }
    let lv = dense(
        &h,
        &vals(net.log_var_head.weight.val()),
        &vals(net.log_var_head.bias.as_ref().unwrap().val()),
        3,
    );
    let lv = std::array::from_fn(|k| lv[k].clamp(cfg.log_var_min, cfg.log_var_max));
    (v, d, lv)
}

fn input(b: usize, t: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    use rand::RngExt;
    (0..b * 6 * t)
        .map(|_| rng.random::<f32>() * 4.0 - 2.0)
        .collect()
}

#[test]
fn forward_matches_independent_reference() {
    let cfg = IcdNetConfig::new(20)
        .with_fc1(16)
        .with_fc2(8)
        .with_window_s(0.5);
    let net = cfg.init(&dev(), 3).unwrap();
    let (b, t) = (3, 20);
    let x = input(b, t, 11);
    let out = net.forward(Tensor::from_data(
        TensorData::new(x.clone(), [b, 6, t]),
        &dev(),
    ));
    assert_eq!(out.velocities.dims(), [b, 10, 3]);
    let v = vals(out.velocities);
    let d = vals(out.displacement);
    let lv = vals(out.log_var);
    for w in 0..b {
        let (rv, rd, rlv) = reference_forward(&net, &cfg, &x[w * 6 * t..(w + 1) * 6 * t]);
        for (i, r) in rv.iter().enumerate() {
            assert!(
                (v[w * 30 + i] as f64 - r).abs() < 1e-4,
                "velocity {w}/{i}: {} vs {r}",
                v[w * 30 + i]
            );
        }
        for k in 0..3 {
            assert!(
                (d[3 * w + k] as f64 - rd[k]).abs() < 1e-4,
                "displacement {w}/{k}"
            );
            assert!(
                (lv[3 * w + k] as f64 - rlv[k]).abs() < 1e-4,
                "log var {w}/{k}"
            );
        }
    }
}

#[test]
fn body_networks_match_the_independent_reference() {
    use icd_model::{Formulation, GravityInput};
    for (g, conv_in, raw_rows) in [
        (GravityInput::Conv, 12, 6 * 20),
        (GravityInput::Raw, 6, 9 * 20),
        (GravityInput::ConvAndRaw, 12, 9 * 20),
    ] {
        let cfg = IcdNetConfig::new(20)
            .with_fc1(16)
            .with_fc2(8)
            .with_formulation(Formulation::Body)
            .with_gravity_input(g);
        let net = cfg.init(&dev(), 4).unwrap();
        assert_eq!(net.conv_weight.val().dims(), [2, conv_in, 7], "{g:?}");
        assert_eq!(net.fc1_raw.weight.val().dims(), [raw_rows, 16], "{g:?}");
        let (b, t) = (2, 20);
        use rand::RngExt;
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let x: Vec<f32> = (0..b * 9 * t)
            .map(|_| rng.random::<f32>() * 4.0 - 2.0)
            .collect();
        let out = net.forward(Tensor::from_data(
            TensorData::new(x.clone(), [b, 9, t]),
            &dev(),
        ));
        let d = vals(out.displacement);
        let lv = vals(out.log_var);
        for w in 0..b {
            let (_, rd, rlv) = reference_forward(&net, &cfg, &x[w * 9 * t..(w + 1) * 9 * t]);
            for k in 0..3 {
                assert!(
                    (d[3 * w + k] as f64 - rd[k]).abs() < 1e-4,
                    "{g:?} displacement {w}/{k}"
                );
                assert!(
                    (lv[3 * w + k] as f64 - rlv[k]).abs() < 1e-4,
                    "{g:?} log var {w}/{k}"
                );
            }
        }
        // The gravity channels matter: changing them changes the output.
        let mut x2 = x.clone();
        for v in &mut x2[6 * t..9 * t] {
            *v += 0.5;
        }
        let d2 = vals(
            net.forward(Tensor::from_data(TensorData::new(x2, [b, 9, t]), &dev()))
                .displacement,
        );
        assert!(
            d2.iter().zip(&d).any(|(a, b)| (a - b).abs() > 1e-4),
            "{g:?}"
        );
    }
}

#[test]
fn paper_network_and_weights_are_unchanged_by_the_body_formulation() {
    // The paper config draws exactly the same weights whatever gravity_input says (it is
    // ignored), and its shapes are the paper's.
    let a = IcdNetConfig::new(20).with_fc1(16).with_fc2(8);
    let b = a.clone().with_gravity_input(icd_model::GravityInput::Conv);
    let (na, nb) = (a.init(&dev(), 5).unwrap(), b.init(&dev(), 5).unwrap());
    assert_eq!(na.conv_weight.val().dims(), [2, 6, 7]);
    assert_eq!(vals(na.fc1_raw.weight.val()), vals(nb.fc1_raw.weight.val()));
    assert_eq!(
        icd_model::export::model_to_bytes(&na).unwrap(),
        icd_model::export::model_to_bytes(&nb).unwrap()
    );
}

#[test]
fn default_model_has_the_proof_model_parameter_count() {
    // rust-notes §1.8: 3,555,649 parameters at T = 1000 with FC widths 256/128 (same in PyTorch).
    let cfg = IcdNetConfig::new(1000);
    let net = cfg.init(&dev(), 0).unwrap();
    assert_eq!(net.num_params(), 3_555_649);
    assert!(
        (cfg.dt() - 0.002).abs() < 1e-15,
        "paper: Δt = 0.002 s at T = 1000"
    );
}

#[test]
fn works_for_imu_rates_of_200_and_100_hz() {
    for t in [200usize, 100] {
        let cfg = IcdNetConfig::new(t).with_fc1(32).with_fc2(16);
        let net = cfg.init(&dev(), 1).unwrap();
        let out = net.forward(Tensor::from_data(
            TensorData::new(input(2, t, 5), [2, 6, t]),
            &dev(),
        ));
        assert_eq!(out.velocities.dims(), [2, t / 2, 3]);
        assert_eq!(out.displacement.dims(), [2, 3]);
        assert!((cfg.dt() - 1.0 / (t / 2) as f64).abs() < 1e-15);
    }
}

#[test]
fn log_variance_is_clamped() {
    let cfg = IcdNetConfig::new(10)
        .with_fc1(8)
        .with_fc2(4)
        .with_log_var_min(-0.01)
        .with_log_var_max(0.01);
    let net = cfg.init(&dev(), 2).unwrap();
    let x: Vec<f32> = input(4, 10, 9).iter().map(|v| v * 50.0).collect();
    let lv = vals(
        net.forward(Tensor::from_data(TensorData::new(x, [4, 6, 10]), &dev()))
            .log_var,
    );
    assert!(
        lv.iter().all(|v| (-0.01001..=0.01001).contains(v)),
        "{lv:?}"
    );
    assert!(
        lv.iter().any(|v| v.abs() > 0.0099),
        "big inputs should hit the clamp: {lv:?}"
    );
}

#[test]
fn same_seed_same_weights_and_different_seed_differs() {
    let cfg = IcdNetConfig::new(10).with_fc1(8).with_fc2(4);
    let a = vals(cfg.init(&dev(), 7).unwrap().fc1_raw.weight.val());
    let b = vals(cfg.init(&dev(), 7).unwrap().fc1_raw.weight.val());
    let c = vals(cfg.init(&dev(), 8).unwrap().fc1_raw.weight.val());
    assert_eq!(a, b);
    assert_ne!(a, c);
    // PyTorch-style bound 1/√fan_in.
    let bound = 1.0 / (cfg.fc1_input() as f32).sqrt();
    assert!(a.iter().all(|w| w.abs() <= bound));
}

#[test]
fn dropout_mask_rate_and_scale() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let m = dropout_mask(&mut rng, 100_001, 0.25);
    assert_eq!(m.len(), 100_001);
    let dropped = m.iter().filter(|&&v| v == 0.0).count() as f64 / m.len() as f64;
    assert!((dropped - 0.25).abs() < 0.01, "{dropped}");
    assert!(m.iter().all(|&v| v == 0.0 || (v - 1.0 / 0.75).abs() < 1e-6));
    // Same stream → same mask.
    let again = dropout_mask(&mut ChaCha8Rng::seed_from_u64(1), 100_001, 0.25);
    assert_eq!(m, again);
}

#[test]
fn training_forward_applies_dropout_and_eval_does_not() {
    let cfg = IcdNetConfig::new(10)
        .with_fc1(8)
        .with_fc2(4)
        .with_dropout(0.5);
    let net = cfg.init(&dev(), 2).unwrap();
    let x = Tensor::<3>::from_data(TensorData::new(input(2, 10, 3), [2, 6, 10]), &dev());
    let eval1 = vals(net.forward(x.clone()).displacement);
    let eval2 = vals(net.forward(x.clone()).displacement);
    assert_eq!(eval1, eval2);
    let train = vals(
        net.forward_train(x, &mut ChaCha8Rng::seed_from_u64(4))
            .displacement,
    );
    assert_ne!(eval1, train);
}

#[test]
fn invalid_configs_are_rejected() {
    for cfg in [
        IcdNetConfig::new(99),
        IcdNetConfig::new(2),
        IcdNetConfig::new(100).with_dropout(1.0),
        IcdNetConfig::new(100)
            .with_log_var_min(3.0)
            .with_log_var_max(-3.0),
        IcdNetConfig::new(100).with_window_s(0.0),
    ] {
        let err = cfg.init(&dev(), 0).unwrap_err().to_string();
        assert!(err.contains("invalid ICD-Net configuration"), "{err}");
    }
}

/// The training forward (LeakyReLU and dropout folded into one factor computed off the graph,
/// bias folded into the conv product) against `forward_train_unfused`, the textbook
/// composition of Burn ops (batched per-window conv product, bias add, `leaky_relu`, then the
/// dropout mask from the same stream): same outputs and same gradients for every parameter.
#[test]
fn training_forward_and_gradients_equal_the_textbook_composition() {
    let cfg = IcdNetConfig::new(20)
        .with_fc1(16)
        .with_fc2(8)
        .with_dropout(0.3);
    let ad = Device::flex().autodiff();
    let net = cfg.init(&ad, 7).unwrap();
    let (b, t) = (3, 20);
    let xdata = input(b, t, 5);
    let x = || Tensor::<3>::from_data(TensorData::new(xdata.clone(), [b, 6, t]), &ad);
    let loss =
        |d: Tensor<2>, lv: Tensor<2>, v: Tensor<3>| d.square().sum() + lv.sum() + v.square().sum();

    let out = net.forward_train(x(), &mut ChaCha8Rng::seed_from_u64(9));
    let (d, lv, v) = (
        vals(out.displacement.clone()),
        vals(out.log_var.clone()),
        vals(out.velocities.clone()),
    );
    let grads = loss(out.displacement, out.log_var, out.velocities).backward();

    let reference = net.forward_train_unfused(x(), &mut ChaCha8Rng::seed_from_u64(9));
    let (rd, rlv, rv) = (
        reference.displacement,
        reference.log_var,
        reference.velocities,
    );
    let close = |a: &[f32], r: &[f32], what: &str| {
        assert_eq!(a.len(), r.len());
        for (i, (x, y)) in a.iter().zip(r).enumerate() {
            assert!(
                (x - y).abs() <= 1e-5 * y.abs().max(1.0),
                "{what}[{i}]: {x} vs {y}"
            );
        }
    };
    close(&d, &vals(rd.clone()), "displacement");
    close(&lv, &vals(rlv.clone()), "log var");
    close(&v, &vals(rv.clone()), "velocities");
    let rgrads = loss(rd, rlv, rv).backward();
    let g = |p: &burn::module::Param<Tensor<3>>, gr: &burn::tensor::Gradients| {
        vals(p.val().grad(gr).unwrap())
    };
    close(
        &g(&net.conv_weight, &grads),
        &g(&net.conv_weight, &rgrads),
        "conv weight grad",
    );
    close(
        &g(&net.conv_bias, &grads),
        &g(&net.conv_bias, &rgrads),
        "conv bias grad",
    );
    let w = |p: &burn::module::Param<Tensor<2>>, gr: &burn::tensor::Gradients| {
        vals(p.val().grad(gr).unwrap())
    };
    close(
        &w(&net.fc1_conv.weight, &grads),
        &w(&net.fc1_conv.weight, &rgrads),
        "fc1 conv-block grad",
    );
    close(
        &w(&net.fc1_raw.weight, &grads),
        &w(&net.fc1_raw.weight, &rgrads),
        "fc1 raw-block grad",
    );
    // The dropout really acted (the comparison is not between two mask-free passes).
    assert_ne!(d, vals(net.forward(x()).displacement));
}
