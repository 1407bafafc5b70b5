//! End-to-end training on analytic trajectories (no dataset needed): the smoke profile trains
//! and exports weights that reload bit-identically; a network learns displacement far better
//! than predicting zero; a handful of windows is overfit; same seed → same weights; resume
//! equals an uninterrupted run; a non-finite loss stops with the last good checkpoint kept.

use std::path::PathBuf;

use burn::prelude::*;
use icd_model::{BackendKind, IcdNet, IcdNetPredictor};
use icd_train::TrainError;
use icd_train::checkpoint;
use icd_train::config::{Profile, TrainConfig};
use icd_train::data::{RawSplits, RawWindow, TrainingData, WindowShape};
use icd_train::progress::ProgressMode;
use icd_train::synthetic::{self, SyntheticSpec};
use icd_train::trainer::{self, TrainOptions};

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("icd-train-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn opts() -> TrainOptions {
    TrainOptions {
        backend: BackendKind::Flex,
        resume: false,
        progress: ProgressMode::Silent,
        stop_after_epoch: None,
    }
}

fn dataset(
    train_seqs: usize,
    val_seqs: usize,
    test_seqs: usize,
    seed: u64,
) -> (TrainingData, Vec<RawWindow>) {
    let spec = SyntheticSpec::default();
    let train = synthetic::windows(&spec, train_seqs, seed);
    let val = synthetic::windows(&spec, val_seqs, seed + 1000);
    let test = synthetic::windows(&spec, test_seqs, seed + 2000);
    let data = TrainingData::from_raw(
        spec.samples(),
        spec.rate_hz,
        spec.window_s,
        train,
        val,
        test.clone(),
        "analytic test trajectories (simulated)".into(),
    )
    .unwrap();
    (data, test)
}

fn params(m: &IcdNet) -> Vec<Vec<f32>> {
    let v = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().unwrap();
    vec![
        m.conv_weight.val().into_data().try_to_vec::<f32>().unwrap(),
        v(m.fc1_raw.weight.val()),
        m.norm.gamma.val().into_data().try_to_vec::<f32>().unwrap(),
        v(m.fc2.weight.val()),
        v(m.velocity_head.weight.val()),
        m.log_var_head
            .bias
            .as_ref()
            .unwrap()
            .val()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap(),
    ]
}

#[test]
fn smoke_profile_trains_exports_and_reloads_bit_identically() {
    let (data, raw_test) = dataset(6, 2, 2, 1);
    let cfg = TrainConfig::profile(Profile::Smoke, 3);
    let mut data = data;
    data.limit_train(cfg.max_train_windows.unwrap());
    let dir = tmp_dir("smoke");
    let dev = Device::flex();

    let out = trainer::train(&cfg, &data, &dir, &opts()).unwrap();
    assert_eq!(out.epochs_trained, 4);
    assert_eq!(out.metrics.len(), 4);
    // The training loss falls within each phase (the loss changes definition at epoch 3).
    let train_total: Vec<f64> = out.metrics.iter().map(|m| m.train[0]).collect();
    assert!(
        train_total[1] < train_total[0] && train_total[3] < train_total[2],
        "{train_total:?}"
    );
    // Phase 2 from epoch 3, learning rate recorded.
    assert_eq!(
        out.metrics.iter().map(|m| m.phase).collect::<Vec<_>>(),
        vec![1, 1, 2, 2]
    );
    assert_eq!(out.metrics[0].lr, 0.002);
    for f in [
        "config.toml",
        "metrics.csv",
        "summary.json",
        "export/model.bpk",
        "export/metadata.json",
        "checkpoints/last/optimizer.bin",
        "checkpoints/best/model.bpk",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    assert_eq!(
        std::fs::read_to_string(dir.join("metrics.csv"))
            .unwrap()
            .lines()
            .count(),
        5
    );
    let saved = TrainConfig::from_toml_file(&dir.join("config.toml")).unwrap();
    assert_eq!(saved, cfg);

    // Reload from the run directory and compare with the in-memory network, bit for bit.
    let predictor = IcdNetPredictor::load(&dir).unwrap();
    assert_eq!(predictor.samples(), 100);
    assert_eq!(predictor.rate_hz(), 100.0);
    assert_eq!(predictor.window_s(), 1.0);
    let windows: Vec<&[f32]> = raw_test.iter().map(|w| w.imu.as_slice()).collect();
    let preds = predictor.predict(&windows).unwrap();
    let model = out.model.unwrap();
    let (x, _) = icd_train::data::batch(
        &data.test,
        &(0..data.test.len()).collect::<Vec<_>>(),
        data.samples,
        &dev,
    );
    let o = model.forward(x);
    let d: Vec<f32> = o.displacement.into_data().try_to_vec().unwrap();
    let lv: Vec<f32> = o.log_var.into_data().try_to_vec().unwrap();
    for (i, p) in preds.iter().enumerate() {
        for k in 0..3 {
            assert_eq!(
                p.displacement_m[k],
                d[3 * i + k] as f64,
                "window {i} axis {k}"
            );
            assert_eq!(p.variance_m2[k], (lv[3 * i + k] as f64).exp());
        }
    }
    // A single-window call agrees with the batch call to float rounding (the matmul kernels
    // block a 1-row product differently from an N-row one, so the last bits may differ).
    let one = predictor.predict_one(windows[1]).unwrap();
    for k in 0..3 {
        assert!((one.displacement_m[k] - preds[1].displacement_m[k]).abs() < 1e-6);
        assert!((one.variance_m2[k] / preds[1].variance_m2[k] - 1.0).abs() < 1e-5);
    }
    // Bad input is an error, not a panic.
    assert!(predictor.predict(&[&windows[0][..10]]).is_err());

    // Training again into the same directory without --resume is refused.
    let err = trainer::train(&cfg, &data, &dir, &opts()).unwrap_err();
    assert!(err.to_string().contains("--resume"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn learns_displacement_far_better_than_predicting_zero() {
    let (data, raw_test) = dataset(32, 4, 8, 10);
    let mut cfg = TrainConfig::profile(Profile::Quick, 0);
    cfg.epochs = 30;
    cfg.phases[1].first_epoch = 21;
    cfg.batch_size = 32;
    cfg.model.fc1 = 64;
    cfg.model.fc2 = 32;
    let dir = tmp_dir("learn");
    let out = trainer::train(&cfg, &data, &dir, &opts()).unwrap();
    let test = out.test.unwrap();
    let zero = synthetic::zero_prediction_mae(&raw_test);
    let mae = test.mae_m.iter().sum::<f64>() / 3.0;
    assert!((test.zero_mae_m.iter().sum::<f64>() / 3.0 - zero).abs() < 1e-4);
    eprintln!(
        "learn: test MAE {mae:.4} m vs zero-prediction {zero:.4} m; sigma {:?} mae {:?}",
        test.mean_sigma_m, test.mae_m
    );
    assert!(
        mae < 0.3 * zero,
        "test MAE {mae:.4} m vs zero-prediction {zero:.4} m"
    );
    // After the NLL phase the predicted σ is finite, positive and within 10× of the real error.
    for k in 0..3 {
        let s = test.mean_sigma_m[k];
        assert!(s > 0.0 && s.is_finite());
        assert!(
            s < 10.0 * test.mae_m[k] && s > 0.1 * test.mae_m[k],
            "axis {k}: σ {s} vs MAE {}",
            test.mae_m[k]
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn overfits_a_handful_of_windows() {
    let spec = SyntheticSpec {
        stride_s: 1.0,
        ..Default::default()
    };
    let train = synthetic::windows(&spec, 1, 42)[..8].to_vec();
    let data = TrainingData::from_raw(
        100,
        100.0,
        1.0,
        train.clone(),
        train.clone(),
        vec![],
        "8 windows".into(),
    )
    .unwrap();
    let mut cfg = TrainConfig::profile(Profile::Smoke, 0);
    cfg.epochs = 400;
    cfg.phases.truncate(1); // L1 + smoothness only
    cfg.batch_size = 8;
    cfg.model.dropout = 0.0;
    cfg.model.fc1 = 64;
    cfg.model.fc2 = 32;
    cfg.plateau.patience = 50;
    cfg.max_train_windows = None;
    let dir = tmp_dir("overfit");
    let out = trainer::train(&cfg, &data, &dir, &opts()).unwrap();
    let v = out.validation.unwrap();
    let zero = synthetic::zero_prediction_mae(&train);
    let mae = v.mae_m.iter().sum::<f64>() / 3.0;
    assert!(mae < 0.03 * zero, "MAE {mae} m vs zero-prediction {zero} m");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn same_seed_same_weights_and_resume_equals_uninterrupted() {
    let (mut data, _) = dataset(4, 1, 0, 5);
    let cfg = TrainConfig::profile(Profile::Smoke, 9);
    data.limit_train(cfg.max_train_windows.unwrap());
    let dev = Device::flex();
    let load_last = |dir: &PathBuf| {
        checkpoint::load_model(
            &dir.join("checkpoints/last"),
            &trainer::network_config(&cfg, &data),
            &dev,
        )
        .unwrap()
    };

    let a = tmp_dir("det-a");
    trainer::train(&cfg, &data, &a, &opts()).unwrap();
    let b = tmp_dir("det-b");
    trainer::train(&cfg, &data, &b, &opts()).unwrap();
    assert_eq!(
        params(&load_last(&a)),
        params(&load_last(&b)),
        "same seed → same weights"
    );
    let file = |dir: &PathBuf| std::fs::read(dir.join("export/model.bpk")).unwrap();
    assert!(
        file(&a) == file(&b),
        "same seed → byte-identical weights file"
    );

    // 2 epochs, "crash", then --resume for the remaining 2.
    let c = tmp_dir("det-c");
    let stopped = trainer::train(
        &cfg,
        &data,
        &c,
        &TrainOptions {
            stop_after_epoch: Some(2),
            ..opts()
        },
    )
    .unwrap();
    assert_eq!(stopped.epochs_trained, 2);
    assert!(stopped.export_dir.is_none());
    let resumed = trainer::train(
        &cfg,
        &data,
        &c,
        &TrainOptions {
            resume: true,
            ..opts()
        },
    )
    .unwrap();
    assert_eq!(resumed.epochs_trained, 4);
    assert_eq!(
        params(&load_last(&a)),
        params(&load_last(&c)),
        "2 + resume 2 must equal 4 epochs"
    );
    let csv_a = std::fs::read_to_string(a.join("metrics.csv")).unwrap();
    let csv_c = std::fs::read_to_string(c.join("metrics.csv")).unwrap();
    let strip = |s: &str| {
        s.lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string())
            .collect::<Vec<_>>()
    }; // drop seconds
    assert_eq!(strip(&csv_a), strip(&csv_c));

    // A different seed gives different weights.
    let d = tmp_dir("det-d");
    let mut other = cfg.clone();
    other.seed = 10;
    trainer::train(&other, &data, &d, &opts()).unwrap();
    assert_ne!(params(&load_last(&a)), params(&load_last(&d)));
    for dir in [a, b, c, d] {
        std::fs::remove_dir_all(dir).unwrap();
    }
}

#[test]
fn non_finite_loss_stops_and_keeps_the_last_good_checkpoint() {
    let (mut data, _) = dataset(2, 1, 0, 7);
    data.limit_train(16);
    let mut cfg = TrainConfig::profile(Profile::Smoke, 0);
    cfg.batch_size = 16; // one batch per epoch
    cfg.optimizer.lr = 1e25; // the first step blows the weights up
    let dir = tmp_dir("nan");
    let err = trainer::train(&cfg, &data, &dir, &opts()).unwrap_err();
    // Depending on where the overflow surfaces first (epoch-1 validation or epoch-2 training),
    // the failing epoch is 1 or 2; the checkpoint must be the epoch before it.
    let (epoch, last_good) = match &err {
        TrainError::NonFinite {
            epoch,
            last_good_epoch,
            ..
        } => (*epoch, *last_good_epoch),
        other => panic!("expected NonFinite, got {other}"),
    };
    assert_eq!(epoch, last_good + 1, "{err}");
    assert!(err.to_string().contains("training stopped"), "{err}");
    let state = checkpoint::load_state(&dir.join("checkpoints/last")).unwrap();
    assert_eq!(state.epoch, last_good);
    checkpoint::load_model(
        &dir.join("checkpoints/last"),
        &trainer::network_config(&cfg, &data),
        &Device::flex(),
    )
    .unwrap();
    assert!(!dir.join("export").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Body-formulation data from the analytic trajectories (body aligned with the world).
fn body_dataset(seed: u64) -> TrainingData {
    let spec = SyntheticSpec::default();
    TrainingData::from_raw_formulation(
        icd_model::Formulation::Body,
        WindowShape {
            samples: spec.samples(),
            rate_hz: spec.rate_hz,
            window_s: spec.window_s,
        },
        RawSplits {
            train: synthetic::as_body(synthetic::windows(&spec, 4, seed)),
            validation: synthetic::as_body(synthetic::windows(&spec, 1, seed + 1000)),
            test: synthetic::as_body(synthetic::windows(&spec, 1, seed + 2000)),
        },
        "analytic test trajectories, body formulation (simulated)".into(),
    )
    .unwrap()
}

#[test]
fn body_batches_are_the_inference_inputs_and_augmentation_is_seeded() {
    use icd_model::body::body_input_from_gravity;
    use icd_train::augment::AugmentationConfig;
    use icd_train::data::input_batch;
    use rand::SeedableRng;
    let data = body_dataset(3);
    assert_eq!(data.normalization.mean.len(), 9);
    let dev = Device::flex();
    let idx = [0usize, 5, 9];
    let (x, _) = input_batch(&data, &data.validation, &idx, None, &dev);
    assert_eq!(x.dims(), [3, 9, 100]);
    let x: Vec<f32> = x.into_data().try_to_vec().unwrap();
    // The un-augmented batch is the normalised inference input of the raw window (the raw
    // window recovered from the stored normalised one, as the batch builder does).
    let raw_val = synthetic::as_body(synthetic::windows(&SyntheticSpec::default(), 1, 1003));
    for (j, &i) in idx.iter().enumerate() {
        let mut want = body_input_from_gravity(&raw_val[i].imu, [0.0, 0.0, -1.0], 1.0);
        data.normalization.apply_in_place(&mut want);
        for (a, b) in x[j * 900..(j + 1) * 900].iter().zip(&want) {
            assert!((a - b).abs() < 1e-4, "{a} vs {b}");
        }
    }
    // Augmented batches: the same seed gives the same batch, another seed another one, and
    // the perturbation is bounded (bias offsets ≤ 0.2 m/s² on the accelerometer).
    let aug = AugmentationConfig::tlio();
    let mk = |seed| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let (x, _) = input_batch(&data, &data.validation, &idx, Some((&aug, &mut rng)), &dev);
        x.into_data().try_to_vec::<f32>().unwrap()
    };
    let (a, b, c) = (mk(1), mk(1), mk(2));
    assert_eq!(a, b);
    assert_ne!(a, c);
    let std0 = data.normalization.std[0] as f32;
    for j in 0..3 {
        let shift = (a[j * 900] - x[j * 900]) * std0;
        assert!(shift.abs() <= 0.2 + 1e-4, "{shift}");
        // A constant offset over the window.
        let shift_last = (a[j * 900 + 99] - x[j * 900 + 99]) * std0;
        assert!((shift - shift_last).abs() < 1e-4);
    }
}

#[test]
fn body_smoke_profile_trains_calibrates_and_exports() {
    use icd_train::config::Selection;
    let mut data = body_dataset(11);
    let mut cfg = TrainConfig::profile(Profile::Smoke, 2);
    cfg.model.formulation = icd_model::Formulation::Body;
    cfg.augmentation = icd_train::augment::AugmentationConfig::tlio();
    cfg.selection = Selection::CalibratedNll;
    cfg.apply_variance_calibration = true;
    data.limit_train(cfg.max_train_windows.unwrap());
    let dir = tmp_dir("body-smoke");
    let out = trainer::train(&cfg, &data, &dir, &opts()).unwrap();
    // Selection among the last phase's epochs (3 and 4) by the calibrated NLL.
    let best = out.best_epoch.unwrap();
    assert!(best >= 3, "{best}");
    let m = &out.metrics;
    let cal: Vec<f64> = m.iter().map(|r| r.val_cal_nll).collect();
    assert!(cal.iter().all(|v| v.is_finite()), "{cal:?}");
    assert!(cal[best - 1] <= cal[2].min(cal[3]) + 1e-12);
    // The export: body formulation, calibration fitted on validation and applied.
    let p = IcdNetPredictor::load(&dir).unwrap();
    assert_eq!(p.formulation(), icd_model::Formulation::Body);
    let c = p.metadata().variance_calibration.clone().unwrap();
    assert!(c.applied && c.windows == data.validation.len());
    // The summary's calibrated validation report uses exactly that scale: mean d² = 3
    // (s_k = mean(e²/σ²) makes the mean of each axis' term 1).
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["formulation"], "body");
    let d2 = s["validation"]["uncertainty_calibrated"]["mean_d2"]
        .as_f64()
        .unwrap();
    assert!((d2 - 3.0).abs() < 1e-6, "{d2}");
    assert!(
        s["test"]["uncertainty_raw"]["coverage_1sigma"][0]
            .as_f64()
            .is_some()
    );
    assert!(s["train_seconds"].as_f64().unwrap() > 0.0);
    // The predictor on the raw test windows equals the in-memory network on the test batch.
    let raw_test = synthetic::as_body(synthetic::windows(&SyntheticSpec::default(), 1, 2011));
    let model = out.model.unwrap();
    let all: Vec<usize> = (0..data.test.len()).collect();
    let (x, _) = icd_train::data::input_batch(&data, &data.test, &all, None, &Device::flex());
    let o = model.forward(x);
    let d: Vec<f32> = o.displacement.into_data().try_to_vec().unwrap();
    let lv: Vec<f32> = o.log_var.into_data().try_to_vec().unwrap();
    for (i, w) in raw_test.iter().enumerate().take(4) {
        let pr = p.predict_body_one(&w.imu, [0.0, 0.0, 0.0, 1.0]).unwrap();
        for k in 0..3 {
            assert!((pr.displacement_m[k] - d[3 * i + k] as f64).abs() < 1e-4);
            let raw = (lv[3 * i + k] as f64).exp();
            assert!((pr.raw_variance_m2[k] / raw - 1.0).abs() < 1e-3);
            assert!((pr.variance_m2[k] / pr.raw_variance_m2[k] - c.scale[k]).abs() < 1e-9);
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
