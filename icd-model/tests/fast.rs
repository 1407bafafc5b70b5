//! The single-window forward pass ([`FastForward`]) against the Burn module's
//! `forward` on random weights and inputs, and the predictor's single-window path against its
//! module path.

use burn::module::Param;
use burn::prelude::*;
use icd_model::export::{BURN_VERSION, ExportMetadata, FORMAT_VERSION};
use icd_model::{FastForward, IcdNet, IcdNetConfig, IcdNetPredictor, Normalization};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn dev() -> Device {
    Device::flex()
}

fn random(rng: &mut ChaCha8Rng, n: usize, lo: f32, hi: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(lo..hi)).collect()
}

/// A network with non-trivial LayerNorm parameters (init gives γ = 1, β = 0, which would not
/// show whether the fast path reads them).
fn network(cfg: &IcdNetConfig, seed: u64) -> IcdNet {
    let mut net = cfg.init(&dev(), seed).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
    let n = cfg.fc1;
    net.norm.gamma = Param::from_tensor(Tensor::from_data(
        TensorData::new(random(&mut rng, n, 0.5, 1.5), [n]),
        &dev(),
    ));
    net.norm.beta = Some(Param::from_tensor(Tensor::from_data(
        TensorData::new(random(&mut rng, n, -0.3, 0.3), [n]),
        &dev(),
    )));
    net
}

fn vals<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

fn assert_close(got: f32, want: f32, what: &str) {
    let tol = 1e-5 * want.abs().max(1.0);
    assert!(
        (got - want).abs() <= tol,
        "{what}: fast {got} vs module {want} (tolerance {tol})"
    );
}

fn check(cfg: &IcdNetConfig, seed: u64, windows: usize) {
    let net = network(cfg, seed);
    let t = cfg.samples;
    let ch = cfg.input_channels();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x = random(&mut rng, windows * ch * t, -3.0, 3.0);
    let out = net.forward(Tensor::from_data(
        TensorData::new(x.clone(), [windows, ch, t]),
        &dev(),
    ));
    let (d, lv) = (vals(out.displacement), vals(out.log_var));
    let fast = FastForward::new(&net);
    assert_eq!(fast.input_channels(), ch);
    for w in 0..windows {
        let (fd, flv) = fast.forward(&x[w * ch * t..(w + 1) * ch * t]);
        for k in 0..3 {
            assert_close(
                fd[k],
                d[3 * w + k],
                &format!("T {t} window {w} displacement {k}"),
            );
            assert_close(
                flv[k],
                lv[3 * w + k],
                &format!("T {t} window {w} log var {k}"),
            );
        }
    }
}

#[test]
fn fast_forward_matches_module_default_network() {
    // The default network (FC 256/128) at T = 1000, the size the estimator runs.
    check(&IcdNetConfig::new(1000), 1, 3);
}

#[test]
fn fast_forward_matches_module_other_rates_and_sizes() {
    check(&IcdNetConfig::new(200).with_fc1(33).with_fc2(17), 2, 4);
    check(
        &IcdNetConfig::new(100)
            .with_conv_channels(3)
            .with_fc1(8)
            .with_fc2(5)
            .with_window_s(0.5),
        3,
        4,
    );
}

#[test]
fn fast_forward_matches_module_body_formulation() {
    use icd_model::{Formulation, GravityInput};
    for g in [
        GravityInput::Conv,
        GravityInput::Raw,
        GravityInput::ConvAndRaw,
    ] {
        let body = |cfg: IcdNetConfig| {
            cfg.with_formulation(Formulation::Body)
                .with_gravity_input(g)
        };
        check(&body(IcdNetConfig::new(1000)), 7, 2);
        check(
            &body(IcdNetConfig::new(120).with_fc1(33).with_fc2(17)),
            8,
            3,
        );
    }
}

#[test]
fn fast_forward_applies_the_log_variance_clamp() {
    // A clamp range narrower than the head's outputs: every value lands on a bound.
    let cfg = IcdNetConfig::new(20)
        .with_fc1(16)
        .with_fc2(8)
        .with_log_var_min(-1e-3)
        .with_log_var_max(1e-3);
    let net = network(&cfg, 4);
    let x = random(&mut ChaCha8Rng::seed_from_u64(9), 6 * 20, -3.0, 3.0);
    let (_, lv) = FastForward::new(&net).forward(&x);
    assert!(lv.iter().all(|&v| v == -1e-3 || v == 1e-3), "{lv:?}");
    check(&cfg, 4, 2);
}

#[test]
fn predictor_single_window_path_matches_module_path() {
    let cfg = IcdNetConfig::new(200).with_fc1(32).with_fc2(16);
    let net = network(&cfg, 5);
    let normalization = Normalization {
        mean: vec![0.1, -0.2, 9.8, 0.01, 0.0, -0.02],
        std: vec![2.0, 1.5, 3.0, 0.5, 0.4, 0.3],
    };
    let meta = ExportMetadata {
        format_version: FORMAT_VERSION,
        model: cfg.clone(),
        rate_hz: 200.0,
        normalization,
        num_params: net.num_params(),
        dataset: "test (random)".into(),
        profile: "test".into(),
        seed: 5,
        epochs_trained: 0,
        selected_epoch: 0,
        git_revision: None,
        burn_version: BURN_VERSION.into(),
        trained_backend: "flex".into(),
        variance_calibration: None,
        selection: None,
        training_data: None,
    };
    let p = IcdNetPredictor::from_parts(net, meta, dev());
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    for _ in 0..5 {
        let w = random(&mut rng, 6 * 200, -5.0, 12.0);
        let fast = p.predict_one(&w).unwrap();
        assert_eq!(
            p.predict(&[&w]).unwrap()[0],
            fast,
            "predict of one window is predict_one"
        );
        let module = p.predict_one_module(&w).unwrap();
        for k in 0..3 {
            assert_close(
                fast.displacement_m[k] as f32,
                module.displacement_m[k] as f32,
                "displacement",
            );
            assert!(
                (fast.variance_m2[k] / module.variance_m2[k] - 1.0).abs() < 1e-5,
                "variance {k}"
            );
        }
    }
    // Bad input is still an error on the fast path.
    assert!(p.predict_one(&[0.0; 10]).is_err());
    let mut w = vec![0.0f32; 6 * 200];
    w[3] = f32::NAN;
    assert!(p.predict_one(&w).is_err());
}

/// Loads an export written by another build (e.g. the main branch's `icd-train --profile
/// smoke`) and checks both inference paths on it. Needs a directory, hence ignored by default:
/// `ICD_EXPORT_DIR=/path/to/run cargo test --workspace --release -- --ignored exported_by`.
#[test]
#[ignore = "needs ICD_EXPORT_DIR pointing at a run or export directory"]
fn export_written_by_another_build_loads_and_both_paths_agree() {
    let dir =
        std::env::var("ICD_EXPORT_DIR").expect("set ICD_EXPORT_DIR to a run or export directory");
    let p = IcdNetPredictor::load(std::path::Path::new(&dir)).unwrap();
    let t = p.samples();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let windows: Vec<Vec<f32>> = (0..3)
        .map(|_| random(&mut rng, 6 * t, -5.0, 12.0))
        .collect();
    let refs: Vec<&[f32]> = windows.iter().map(Vec::as_slice).collect();
    let batch = p.predict(&refs).unwrap();
    for (w, b) in windows.iter().zip(&batch) {
        let (fast, module) = (p.predict_one(w).unwrap(), p.predict_one_module(w).unwrap());
        for k in 0..3 {
            assert_close(
                fast.displacement_m[k] as f32,
                module.displacement_m[k] as f32,
                "fast vs module",
            );
            assert_close(
                b.displacement_m[k] as f32,
                module.displacement_m[k] as f32,
                "batch vs module",
            );
            assert!((fast.variance_m2[k] / module.variance_m2[k] - 1.0).abs() < 1e-5);
        }
    }
}
