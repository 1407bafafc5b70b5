//! Shared by the integration tests: a randomly initialised ICD-Net written in the export format
//! icd-train produces (`RUN_DIR/export/{model.bpk, metadata.json}`), through icd-model's export
//! API. Nothing is trained: the tests check plumbing, not accuracy.

use burn::module::Module;
use icd_model::export::{
    BURN_VERSION, EXPORT_DIR, ExportMetadata, FORMAT_VERSION, METADATA_FILE, Normalization,
    WEIGHTS_FILE, model_to_bytes,
};
use icd_model::{BackendKind, Formulation, IcdNetConfig, VarianceCalibration};
use std::path::Path;

/// Writes a small random network for `samples` per 1-s window at `rate_hz` into
/// `run_dir/export/`. The normalisation is deliberately not the identity (gravity on acc z,
/// different scales), so a caller that normalised twice or not at all would get different
/// outputs from the predictor's.
#[allow(dead_code)]
pub fn export_random_model(run_dir: &Path, samples: usize, rate_hz: f64, seed: u64) {
    export_random(run_dir, IcdNetConfig::new(samples), rate_hz, seed, None);
}

/// [`export_random_model`] with a variance calibration (e.g. recorded but not applied, as the
/// `paper` profile writes it).
#[allow(dead_code)]
pub fn export_random_model_with_calibration(
    run_dir: &Path,
    samples: usize,
    rate_hz: f64,
    seed: u64,
    calibration: VarianceCalibration,
) {
    export_random(
        run_dir,
        IcdNetConfig::new(samples),
        rate_hz,
        seed,
        Some(calibration),
    );
}

/// [`export_random_model`] for the `body` formulation (IMU + gravity channels, displacement in
/// the body frame at the window's end), with an optional variance calibration.
#[allow(dead_code)]
pub fn export_random_body_model(
    run_dir: &Path,
    samples: usize,
    rate_hz: f64,
    seed: u64,
    calibration: Option<VarianceCalibration>,
) {
    let cfg = IcdNetConfig::new(samples).with_formulation(Formulation::Body);
    export_random(run_dir, cfg, rate_hz, seed, calibration);
}

fn export_random(
    run_dir: &Path,
    cfg: IcdNetConfig,
    rate_hz: f64,
    seed: u64,
    variance_calibration: Option<VarianceCalibration>,
) {
    let backend = BackendKind::default_compiled().unwrap();
    let device = backend.device().unwrap();
    let cfg = cfg.with_fc1(16).with_fc2(8);
    let model = cfg.init(&device, seed).unwrap();
    // Gravity channels (body) are unit vectors: mean near (0, 0, −1) at level flight.
    let (mean, std) = (
        [0.1, -0.2, 9.81, 0.0, 0.01, -0.01, 0.0, 0.0, -0.95],
        [2.0, 2.5, 3.0, 0.5, 0.6, 0.7, 0.2, 0.2, 0.05],
    );
    let ch = cfg.input_channels();
    let meta = ExportMetadata {
        format_version: FORMAT_VERSION,
        model: cfg,
        rate_hz,
        normalization: Normalization {
            mean: mean[..ch].to_vec(),
            std: std[..ch].to_vec(),
        },
        num_params: model.num_params(),
        dataset: "none (random weights, icd-slam test)".into(),
        profile: "test".into(),
        seed,
        epochs_trained: 0,
        selected_epoch: 0,
        git_revision: None,
        burn_version: BURN_VERSION.into(),
        trained_backend: backend.name().into(),
        variance_calibration,
        selection: None,
        training_data: None,
    };
    let dir = run_dir.join(EXPORT_DIR);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join(WEIGHTS_FILE), model_to_bytes(&model).unwrap()).unwrap();
    std::fs::write(dir.join(METADATA_FILE), meta.to_json()).unwrap();
}

/// The first `seconds` of the workspace simulator's indoor_forward_3 (built-in racing lap,
/// SIMULATED; `ideal` = noise-free sensors). `tag` keeps the temporary dataset directories of
/// concurrently running test binaries apart.
#[allow(dead_code)]
pub fn simulated_indoor_forward_3(tag: &str, ideal: bool, seconds: f64) -> icd_data::Sequence {
    use icd_data::sim::synth::{SynthOptions, synthesize};
    let dir = std::env::temp_dir().join(format!("icd-slam-{tag}-{}-{ideal}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let opts = SynthOptions {
        ideal,
        sequences: Some(vec!["indoor_forward_3".into()]),
        jobs: 1,
        progress: false,
        ..SynthOptions::default()
    };
    synthesize(&dir, &opts).unwrap();
    let mut seq = icd_data::dataset::load_sequence(&dir.join("indoor_forward_3")).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let t_end = seq.imu[0].t_s + seconds;
    seq.imu.retain(|s| s.t_s <= t_end);
    seq.groundtruth.retain(|s| s.t_s <= t_end + 0.1);
    if let Some(f) = seq.frames.as_mut() {
        f.retain(|f| f.t_s <= t_end);
    }
    assert!(seq.source.simulated);
    seq
}
