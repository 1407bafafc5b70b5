//! Running ICD-Net inside `experiments`: the paper split's test stretch, 1-Hz contiguous
//! windows cut as for training, the predictor's outputs carried into Table I's evaluation and
//! the predictions CSV round trip. The network is a small randomly initialised one: this checks
//! the plumbing, not accuracy (accuracy needs a trained run).

use experiments::network::{self, WindowPrediction};
use icd_data::{ImuSample, PoseSample, Sequence};
use icd_model::{BackendKind, ExportMetadata, IcdNetConfig, IcdNetPredictor, Normalization};
use nalgebra::{UnitQuaternion, Vector3};

fn sequence() -> Sequence {
    // 30 s at 100 Hz: a circle of radius 2 m at 1 rad/s; the IMU values only need to be finite.
    let n = 3001;
    let t = |i: usize| 100.0 + i as f64 / 100.0;
    Sequence {
        name: "indoor_forward_6".into(),
        imu: (0..n)
            .map(|i| ImuSample {
                t_s: t(i),
                gyro_rad_s: Vector3::new(0.0, 0.0, 1.0),
                acc_m_s2: Vector3::new(-2.0, 0.0, 9.81),
            })
            .collect(),
        groundtruth: (0..n)
            .map(|i| {
                let a = t(i) - 100.0;
                PoseSample {
                    t_s: t(i),
                    position_m: Vector3::new(2.0 * a.cos(), 2.0 * a.sin(), 1.0),
                    orientation: UnitQuaternion::from_euler_angles(0.0, 0.0, a),
                }
            })
            .collect(),
        ..Default::default()
    }
}

fn predictor() -> IcdNetPredictor {
    predictor_of(IcdNetConfig::new(100))
}

fn predictor_of(config: IcdNetConfig) -> IcdNetPredictor {
    let channels = config.input_channels();
    let device = BackendKind::default_compiled().unwrap().device().unwrap();
    let model = config.init(&device, 7).unwrap();
    let meta = ExportMetadata {
        format_version: icd_model::export::FORMAT_VERSION,
        model: config,
        rate_hz: 100.0,
        normalization: Normalization::identity_of(channels),
        num_params: 0,
        dataset: "test".into(),
        profile: "test".into(),
        seed: 7,
        epochs_trained: 0,
        selected_epoch: 0,
        git_revision: None,
        burn_version: icd_model::export::BURN_VERSION.into(),
        trained_backend: "test".into(),
        variance_calibration: None,
        selection: None,
        training_data: None,
    };
    IcdNetPredictor::from_parts(model, meta, device)
}

#[test]
fn predicts_contiguous_windows_over_the_test_stretch() {
    let seq = sequence();
    let stretch = network::paper_test_stretch(&seq).unwrap();
    // Chunks 1–2 of 3 of the 30 s span.
    assert!(
        (stretch.0 - 100.0).abs() < 1e-9 && (stretch.1 - 120.0).abs() < 1e-9,
        "{stretch:?}"
    );
    let p = predictor();
    let preds = network::predict_test_stretch(&seq, stretch, &p).unwrap();
    assert_eq!(preds.len(), 20);
    for (k, w) in preds.iter().enumerate() {
        assert!(
            (w.t_start_s - (100.0 + k as f64)).abs() < 1e-9,
            "window {k} starts at {}",
            w.t_start_s
        );
        assert!((w.t_end_s - w.t_start_s - 1.0).abs() < 1e-12);
    }
    // The carried values are the predictor's own for the same window (f32 network: a batch of
    // 20 and a batch of 1 round differently, hence the tolerance).
    let w5 = icd_data::windows::window_ending_at(&seq, 106.0, 1.0, 100).unwrap();
    let direct = p.predict_one(&w5.imu).unwrap();
    let want = WindowPrediction::from_variance(
        w5.t_start_s,
        w5.t_end_s,
        direct.displacement_m,
        direct.variance_m2,
    )
    .unwrap();
    assert_eq!(
        (preds[5].t_start_s, preds[5].t_end_s),
        (want.t_start_s, want.t_end_s)
    );
    assert!((preds[5].displacement_m - want.displacement_m).norm() < 1e-5);
    assert!((preds[5].log_var - want.log_var).norm() < 1e-5);
    // Table I evaluation runs on them; the CSV round trip is exact.
    let ev = network::evaluate(&seq.groundtruth, &preds).unwrap();
    assert_eq!(ev.position_errors.n, 20);
    let dir = std::env::temp_dir().join(format!("exp-infer-{}", std::process::id()));
    let path = dir.join("p.csv");
    network::write_predictions_csv(&path, &preds).unwrap();
    assert_eq!(network::read_predictions_csv(&path).unwrap(), preds);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A `body` network gets the ground-truth attitude at each window's end as its gravity input
/// (network-only evaluation) and its predictions are marked as body-frame: they equal the
/// predictor's own `predict_body` with the interpolated ground-truth orientation.
#[test]
fn body_network_predicts_with_the_groundtruth_attitude_in_the_body_frame() {
    let seq = sequence();
    let stretch = network::paper_test_stretch(&seq).unwrap();
    let p = predictor_of(IcdNetConfig::new(100).with_formulation(icd_model::Formulation::Body));
    let preds = network::predict_test_stretch(&seq, stretch, &p).unwrap();
    assert_eq!(preds.len(), 20);
    assert!(
        preds
            .iter()
            .all(|w| w.frame == network::PredictionFrame::BodyAtWindowEnd)
    );
    let w5 = icd_data::windows::window_ending_at(&seq, 106.0, 1.0, 100).unwrap();
    let q = icd_data::interpolate_pose(&seq.groundtruth, 106.0)
        .unwrap()
        .orientation
        .into_inner();
    let direct = p.predict_body_one(&w5.imu, [q.i, q.j, q.k, q.w]).unwrap();
    assert!((preds[5].displacement_m - Vector3::from(direct.displacement_m)).norm() < 1e-5);
    // Scored in the body frame: the true body-frame displacement of the circle is R_endᵀ Δp.
    let ev = network::evaluate(&seq.groundtruth, &preds).unwrap();
    let (a, b) = (
        icd_data::interpolate_pose(&seq.groundtruth, 105.0).unwrap(),
        icd_data::interpolate_pose(&seq.groundtruth, 106.0).unwrap(),
    );
    let d_body = b
        .orientation
        .inverse_transform_vector(&(b.position_m - a.position_m));
    assert!((ev.groundtruth_displacements[5] - d_body).norm() < 1e-9);
}
