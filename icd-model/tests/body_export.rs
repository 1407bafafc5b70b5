//! The `body` formulation through the export format and the inference API: metadata round trip
//! (formulation, variance calibration, selection), exports written before those fields existed
//! still load as `paper`, the predictor's body path against the module fed with the gravity
//! channels of `icd_model::body`, calibrated vs raw variances, and clear errors for a window
//! given to the wrong formulation.

use burn::prelude::*;
use icd_model::body::{body_input, gravity_channels, gravity_in_body};
use icd_model::export::{
    BURN_VERSION, EXPORT_DIR, FORMAT_VERSION, METADATA_FILE, VarianceCalibration, WEIGHTS_FILE,
    model_to_bytes,
};
use icd_model::{
    BodyWindow, ExportMetadata, Formulation, IcdNetConfig, IcdNetPredictor, ModelError,
    Normalization, OutputFrame, Sigma,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("icd-model-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn meta(cfg: &IcdNetConfig, calibration: Option<VarianceCalibration>) -> ExportMetadata {
    let ch = cfg.input_channels();
    ExportMetadata {
        format_version: FORMAT_VERSION,
        model: cfg.clone(),
        rate_hz: 100.0,
        // Not the identity, so a missing or doubled normalisation shows.
        normalization: Normalization {
            mean: (0..ch)
                .map(|c| [0.1, -0.2, 9.8, 0.01, 0.0, -0.02, 0.0, 0.0, -0.95][c])
                .collect(),
            std: (0..ch)
                .map(|c| [2.0, 1.5, 3.0, 0.5, 0.4, 0.3, 0.2, 0.2, 0.05][c])
                .collect(),
        },
        num_params: 0,
        dataset: "test (random weights)".into(),
        profile: "test".into(),
        seed: 3,
        epochs_trained: 0,
        selected_epoch: 0,
        git_revision: None,
        burn_version: BURN_VERSION.into(),
        trained_backend: "flex".into(),
        variance_calibration: calibration,
        selection: Some("lowest calibrated validation NLL of the last phase".into()),
        training_data: None,
    }
}

fn body_cfg() -> IcdNetConfig {
    IcdNetConfig::new(100)
        .with_fc1(16)
        .with_fc2(8)
        .with_formulation(Formulation::Body)
}

fn write_export(dir: &std::path::Path, cfg: &IcdNetConfig, m: &ExportMetadata) {
    let net = cfg.init(&Device::flex(), 3).unwrap();
    let d = dir.join(EXPORT_DIR);
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join(WEIGHTS_FILE), model_to_bytes(&net).unwrap()).unwrap();
    std::fs::write(d.join(METADATA_FILE), m.to_json()).unwrap();
}

fn imu(rng: &mut ChaCha8Rng, t: usize) -> Vec<f32> {
    (0..6 * t)
        .map(|i| {
            let c = i / t;
            let base = if c == 2 { 9.81 } else { 0.0 };
            base + rng.random_range(-1.0f32..1.0)
        })
        .collect()
}

#[test]
fn calibration_scale_of_a_hand_made_set() {
    // Errors (1, 2, 0), (3, 0, 2) with variances (1, 4, 1), (1, 1, 4):
    // s = mean(e²/σ²) = ((1 + 9)/2, (1 + 0)/2, (0 + 1)/2) = (5, 0.5, 0.5).
    let s = VarianceCalibration::fit(
        &[[1.0, 2.0, 0.0], [3.0, 0.0, 2.0]],
        &[[1.0, 4.0, 1.0], [1.0, 1.0, 4.0]],
    )
    .unwrap();
    assert_eq!(s, [5.0, 0.5, 0.5]);
    assert!(VarianceCalibration::fit(&[], &[]).is_none());
    assert!(VarianceCalibration::fit(&[[1.0; 3]], &[[0.0, 1.0, 1.0]]).is_none());
}

#[test]
fn recorded_and_applied_variance_scales_follow_the_calibration_flag() {
    let cal = |applied| VarianceCalibration {
        scale: [2.0, 0.5, 3.0],
        fitted_on: "validation".into(),
        windows: 12,
        applied,
    };
    let body = meta(&body_cfg(), Some(cal(true)));
    assert_eq!(body.recorded_variance_scale(), [2.0, 0.5, 3.0]);
    assert_eq!(body.applied_variance_scale(), [2.0, 0.5, 3.0]);
    // The paper profile records the scale but reports the raw variance.
    let paper = meta(&body_cfg(), Some(cal(false)));
    assert_eq!(paper.recorded_variance_scale(), [2.0, 0.5, 3.0]);
    assert_eq!(paper.applied_variance_scale(), [1.0; 3]);
    let none = meta(&body_cfg(), None);
    assert_eq!(none.recorded_variance_scale(), [1.0; 3]);
    assert_eq!(none.applied_variance_scale(), [1.0; 3]);
}

#[test]
fn body_metadata_round_trips_and_old_exports_load_as_paper() {
    let cal = VarianceCalibration {
        scale: [2.0, 0.5, 3.0],
        fitted_on: "validation".into(),
        windows: 12,
        applied: true,
    };
    let m = meta(&body_cfg(), Some(cal));
    let dir = tmp("roundtrip");
    write_export(&dir, &body_cfg(), &m);
    let back = ExportMetadata::read(&dir.join(EXPORT_DIR).join(METADATA_FILE)).unwrap();
    assert_eq!(back, m);
    assert_eq!(back.model.formulation, Formulation::Body);

    // An export of the paper network written before issue 14: no formulation, gravity input,
    // calibration or selection.
    let paper = IcdNetConfig::new(100).with_fc1(16).with_fc2(8);
    let mut json: serde_json::Value = serde_json::from_str(&meta(&paper, None).to_json()).unwrap();
    json["model"].as_object_mut().unwrap().remove("formulation");
    json["model"]
        .as_object_mut()
        .unwrap()
        .remove("gravity_input");
    json.as_object_mut().unwrap().remove("variance_calibration");
    json.as_object_mut().unwrap().remove("selection");
    let old = tmp("old");
    write_export(&old, &paper, &meta(&paper, None));
    std::fs::write(
        old.join(EXPORT_DIR).join(METADATA_FILE),
        serde_json::to_string_pretty(&json).unwrap(),
    )
    .unwrap();
    let p = IcdNetPredictor::load(&old).unwrap();
    assert_eq!(p.formulation(), Formulation::Paper);
    assert_eq!(p.output_frame(), OutputFrame::World);
    assert_eq!(p.variance_scale(), [1.0; 3]);
    let w = imu(&mut ChaCha8Rng::seed_from_u64(1), 100);
    let pr = p.predict_one(&w).unwrap();
    assert_eq!(pr.variance_m2, pr.raw_variance_m2);

    // A metadata file whose normalisation does not match the formulation is refused.
    let mut bad = meta(&body_cfg(), None);
    bad.normalization = Normalization::identity();
    let d = tmp("badnorm");
    write_export(&d, &body_cfg(), &bad);
    let err = IcdNetPredictor::load(&d).unwrap_err().to_string();
    assert!(
        err.contains("metadata.json") && err.contains("9 input channels"),
        "{err}"
    );
    for d in [dir, old, d] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn body_predictor_uses_the_gravity_channels_and_calibrates_variance() {
    let cal = VarianceCalibration {
        scale: [2.0, 0.5, 3.0],
        fitted_on: "validation".into(),
        windows: 12,
        applied: true,
    };
    let cfg = body_cfg();
    let dir = tmp("body");
    write_export(&dir, &cfg, &meta(&cfg, Some(cal.clone())));
    let p = IcdNetPredictor::load(&dir).unwrap();
    assert_eq!(p.output_frame(), OutputFrame::BodyAtWindowEnd);
    assert_eq!(p.variance_scale(), [2.0, 0.5, 3.0]);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let windows: Vec<Vec<f32>> = (0..3).map(|_| imu(&mut rng, 100)).collect();
    // Orientations at the window ends: tilted, with some yaw.
    let qs: Vec<[f64; 4]> = [(0.1, -0.05, 0.7), (-0.2, 0.1, -1.5), (0.0, 0.3, 3.0)]
        .iter()
        .map(|&(r, pi, y): &(f64, f64, f64)| {
            // Hamilton quaternion of R_z(y)·R_y(pi)·R_x(r).
            let (sr, cr) = (r / 2.0).sin_cos();
            let (sp, cp) = (pi / 2.0).sin_cos();
            let (sy, cy) = (y / 2.0).sin_cos();
            [
                sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy,
                cr * cp * sy - sr * sp * cy,
                cr * cp * cy + sr * sp * sy,
            ]
        })
        .collect();
    let body: Vec<BodyWindow> = windows
        .iter()
        .zip(&qs)
        .map(|(w, q)| BodyWindow {
            imu: w,
            orientation_end_xyzw: *q,
        })
        .collect();
    let batch = p.predict_body(&body).unwrap();
    for (i, (w, q)) in windows.iter().zip(&qs).enumerate() {
        // The same input built by hand: IMU, then the gyro carrying R_endᵀ(0, 0, −1) back.
        let mut x = w.clone();
        x.extend(gravity_channels(&w[300..], gravity_in_body(*q), 0.01));
        assert_eq!(x, body_input(w, *q, 1.0));
        let reference = p.predict_one_module(&x).unwrap();
        let one = p.predict_body_one(w, *q).unwrap();
        for k in 0..3 {
            assert!((one.displacement_m[k] - reference.displacement_m[k]).abs() < 1e-5);
            assert!((batch[i].displacement_m[k] - reference.displacement_m[k]).abs() < 1e-5);
            // Calibrated = raw × s_k; raw = exp(log σ²).
            assert!((one.variance_m2[k] / one.raw_variance_m2[k] - cal.scale[k]).abs() < 1e-12);
            // σ: calibrated by default, √s_k times the raw one.
            let (sc, sr) = (one.sigma_m(Sigma::default()), one.sigma_m(Sigma::Raw));
            assert!((sc[k] / sr[k] - cal.scale[k].sqrt()).abs() < 1e-12);
            assert!((sr[k] * sr[k] / reference.raw_variance_m2[k] - 1.0).abs() < 1e-4);
            assert!(
                (batch[i].raw_variance_m2[k] / reference.raw_variance_m2[k] - 1.0).abs() < 1e-4
            );
        }
        // Yaw does not reach the network: the same tilt with another heading gives the same bits.
        let yawed = {
            let (s, c) = (0.6f64).sin_cos();
            let qz = [0.0, 0.0, s, c];
            // q_z(1.2) ⊗ q: heading turned by 1.2 rad, tilt kept.
            let [x1, y1, z1, w1] = qz;
            let [x2, y2, z2, w2] = *q;
            [
                w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
                w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            ]
        };
        let y = p.predict_body_one(w, yawed).unwrap();
        for k in 0..3 {
            assert!((y.displacement_m[k] - one.displacement_m[k]).abs() < 1e-6);
        }
    }
    // Wrong calls are errors, not panics.
    assert!(matches!(
        p.predict_one(&windows[0]),
        Err(ModelError::NeedsOrientation)
    ));
    assert!(matches!(
        p.predict_body_one(&windows[0], [0.0, 0.0, 0.0, 2.0]),
        Err(ModelError::BadOrientation { .. })
    ));
    assert!(matches!(
        p.predict_body_one(&windows[0][..10], qs[0]),
        Err(ModelError::WindowLength { .. })
    ));
    let mut nan = windows[0].clone();
    nan[5] = f32::NAN;
    assert!(matches!(
        p.predict_body_one(&nan, qs[0]),
        Err(ModelError::NonFiniteInput {
            channel: 0,
            sample: 5,
            ..
        })
    ));
    // The calibration recorded but not applied (the paper profile's way): raw variances.
    let off = VarianceCalibration {
        applied: false,
        ..cal
    };
    let d2 = tmp("body-raw");
    write_export(&d2, &cfg, &meta(&cfg, Some(off)));
    let raw = IcdNetPredictor::load(&d2).unwrap();
    let r = raw.predict_body_one(&windows[0], qs[0]).unwrap();
    assert_eq!(r.variance_m2, r.raw_variance_m2);
    // A paper export refuses orientations.
    let paper = IcdNetConfig::new(100).with_fc1(16).with_fc2(8);
    let d3 = tmp("paper");
    write_export(&d3, &paper, &meta(&paper, None));
    let pp = IcdNetPredictor::load(&d3).unwrap();
    assert!(matches!(
        pp.predict_body_one(&windows[0], qs[0]),
        Err(ModelError::NotBody)
    ));
    for d in [dir, d2, d3] {
        std::fs::remove_dir_all(d).unwrap();
    }
}
