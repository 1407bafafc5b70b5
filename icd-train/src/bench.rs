//! `icd-train bench`: training throughput and batch-1 inference latency per compiled backend.
//!
//! Training: batch 64 of random windows at T = 1000, the default network, the full phase-2 loss
//! (L1 + smoothness + reg + NLL), dropout on, AdamW; a few warm-up steps, then timed steps split
//! into forward+loss, backward and optimizer step. Inference: the predictor path the estimator
//! uses (raw window → normalisation → forward → displacement and variance), batch 1, median
//! and 90th percentile over repeated calls. This is a benchmark that prints figures, not a
//! timed test; on a shared machine compare ratios within one run.

use std::time::Instant;

use burn::optim::GradientsParams;
use burn::prelude::*;
use icd_model::export::{BURN_VERSION, ExportMetadata, FORMAT_VERSION};
use icd_model::loss::{LossWeights, total_loss};
use icd_model::{BackendKind, IcdNet, IcdNetConfig, IcdNetOutput, IcdNetPredictor, Normalization};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::adamw::FusedAdamW;
use crate::config::{Profile, TrainConfig};
use crate::error::Result;

/// What to measure.
#[derive(Debug, Clone)]
pub struct BenchSettings {
    pub batch: usize,
    pub samples: usize,
    pub warmup_steps: usize,
    pub steps: usize,
    pub inference_calls: usize,
    pub model: IcdNetConfig,
}

impl Default for BenchSettings {
    fn default() -> Self {
        let hyper = TrainConfig::profile(Profile::Paper, 0).model;
        Self {
            batch: 64,
            samples: 1000,
            warmup_steps: 3,
            steps: 20,
            inference_calls: 200,
            model: hyper.network(1000, 1.0),
        }
    }
}

/// Figures for one backend.
#[derive(Debug, Clone)]
pub struct BenchResult {
    pub backend: BackendKind,
    pub params: usize,
    pub train_samples_per_s: f64,
    /// The same with the unfused reference forward ([`IcdNet::forward_train_unfused`]),
    /// alternated step by step with the fused one.
    pub unfused_samples_per_s: f64,
    pub unfused_forward_ms: f64,
    pub unfused_backward_ms: f64,
    pub forward_ms: f64,
    pub backward_ms: f64,
    pub step_ms: f64,
    /// Burn's own AdamW step on the same model, for comparison.
    pub burn_adamw_step_ms: f64,
    /// Batch-1 latency of `predict_one` (single-window path, [`icd_model::FastForward`]).
    pub infer_median_ms: f64,
    pub infer_p90_ms: f64,
    /// The same window through the Burn module (`predict_one_module`), measured interleaved.
    pub infer_module_median_ms: f64,
    pub infer_module_p90_ms: f64,
}

fn random_windows(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect()
}

/// Runs the benchmark on `backend`.
pub fn run(backend: BackendKind, s: &BenchSettings) -> Result<BenchResult> {
    let plain = backend.device()?;
    let ad = plain.clone().autodiff();
    let cfg = s.model.clone();
    let model = cfg.init(&ad, 0)?;
    let params = model.num_params();
    let train_cfg = TrainConfig::profile(Profile::Paper, 0);
    let o = train_cfg.optimizer;
    let weights = LossWeights::paper_phase2();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let xs = random_windows(&mut rng, s.batch * 6 * s.samples);
    let ys = random_windows(&mut rng, s.batch * 3);

    // Training steps with the given optimizer step, alternating over `forwards` step by step
    // (so machine load hits every variant alike); returns per variant the (forward, backward,
    // step) seconds summed over the timed steps.
    type Forward = fn(&IcdNet, Tensor<3>, &mut ChaCha8Rng) -> IcdNetOutput;
    let mut timed = |model: &mut Option<IcdNet>,
                     forwards: &[Forward],
                     step: &mut dyn FnMut(IcdNet, GradientsParams) -> IcdNet| {
        let mut sums = vec![(0.0, 0.0, 0.0); forwards.len()];
        for i in 0..s.warmup_steps + s.steps {
            for (forward, sum) in forwards.iter().zip(sums.iter_mut()) {
                let m = model.take().expect("model present");
                let x = Tensor::<3>::from_data(
                    TensorData::new(xs.clone(), [s.batch, 6, s.samples]),
                    &ad,
                );
                let y = Tensor::<2>::from_data(TensorData::new(ys.clone(), [s.batch, 3]), &ad);
                let t0 = Instant::now();
                let out = forward(&m, x, &mut rng);
                let terms = total_loss(&out, y, m.dt(), &weights);
                let _ = terms.values();
                let t1 = Instant::now();
                let grads = GradientsParams::from_grads(terms.total.backward(), &m);
                let t2 = Instant::now();
                let m = step(m, grads);
                // Read a parameter back so the step's work is inside the timer.
                let _ = m.log_var_head.bias.as_ref().map(|b| b.val().into_data());
                let t3 = Instant::now();
                *model = Some(m);
                if i >= s.warmup_steps {
                    sum.0 += (t1 - t0).as_secs_f64();
                    sum.1 += (t2 - t1).as_secs_f64();
                    sum.2 += (t3 - t2).as_secs_f64();
                }
            }
        }
        sums
    };
    let fused_forward: Forward = |m, x, rng| m.forward_train(x, rng);
    let unfused_forward: Forward = |m, x, rng| m.forward_train_unfused(x, rng);

    // Burn's AdamW (composed tensor ops) for comparison, then the fused one training uses,
    // alternating the training forward with its unfused reference.
    let mut burn_opt = burn::optim::AdamWConfig::new()
        .with_beta_1(o.beta1 as f32)
        .with_beta_2(o.beta2 as f32)
        .with_epsilon(o.epsilon as f32)
        .with_weight_decay(o.weight_decay as f32)
        .init();
    let mut slot = Some(model);
    let burn_step = timed(&mut slot, &[fused_forward], &mut |m, g| {
        burn_opt.step(2e-3, m, g)
    })[0]
        .2;
    let mut fused = FusedAdamW::new(o);
    let sums = timed(&mut slot, &[fused_forward, unfused_forward], &mut |m, g| {
        fused.step(2e-3, m, g)
    });
    let ((fwd, bwd, stp), (ufwd, ubwd, ustp)) = (sums[0], sums[1]);
    let model = slot.expect("model present");
    let n = s.steps as f64;
    let per_step = (fwd + bwd + stp) / n;
    let unfused_per_step = (ufwd + ubwd + ustp) / n;

    // Inference through the predictor (normalisation + forward + readback), batch 1.
    let meta = bench_metadata(
        &cfg,
        s.samples as f64 / cfg.window_s,
        Normalization::identity(),
        params,
        backend,
    );
    let predictor = IcdNetPredictor::from_parts(model.valid(), meta, plain);
    let window = random_windows(&mut rng, 6 * s.samples);
    for _ in 0..10 {
        predictor.predict_one(&window)?;
        predictor.predict_one_module(&window)?;
    }
    // Alternate the two paths call by call so machine load affects both alike.
    let (mut fast, mut module) = (Vec::new(), Vec::new());
    for _ in 0..s.inference_calls {
        let t0 = Instant::now();
        predictor.predict_one(&window)?;
        let t1 = Instant::now();
        predictor.predict_one_module(&window)?;
        fast.push((t1 - t0).as_secs_f64() * 1e3);
        module.push(t1.elapsed().as_secs_f64() * 1e3);
    }
    fast.sort_by(f64::total_cmp);
    module.sort_by(f64::total_cmp);
    let pct = |times: &[f64], p: f64| times[((times.len() - 1) as f64 * p).round() as usize];
    Ok(BenchResult {
        backend,
        params,
        train_samples_per_s: s.batch as f64 / per_step,
        unfused_samples_per_s: s.batch as f64 / unfused_per_step,
        unfused_forward_ms: ufwd / n * 1e3,
        unfused_backward_ms: ubwd / n * 1e3,
        forward_ms: fwd / n * 1e3,
        backward_ms: bwd / n * 1e3,
        step_ms: stp / n * 1e3,
        burn_adamw_step_ms: burn_step / n * 1e3,
        infer_median_ms: pct(&fast, 0.5),
        infer_p90_ms: pct(&fast, 0.9),
        infer_module_median_ms: pct(&module, 0.5),
        infer_module_p90_ms: pct(&module, 0.9),
    })
}

impl BenchResult {
    pub fn report(&self, s: &BenchSettings) -> String {
        format!(
            "backend {:<8} params {}  training (batch {}, T = {}, full loss): {:.0} samples/s  [per batch: forward+loss {:.1} ms, backward {:.1} ms, fused AdamW step {:.1} ms (Burn's AdamW: {:.1} ms)]\n\
             {:<17} unfused reference forward, same run: {:.0} samples/s [forward+loss {:.1} ms, backward {:.1} ms]\n\
             {:<17} inference batch 1 (predict_one, single-window path): median {:.3} ms, p90 {:.3} ms; through the Burn module: median {:.3} ms, p90 {:.3} ms ({} calls each, interleaved)",
            self.backend.name(),
            self.params,
            s.batch,
            s.samples,
            self.train_samples_per_s,
            self.forward_ms,
            self.backward_ms,
            self.step_ms,
            self.burn_adamw_step_ms,
            "",
            self.unfused_samples_per_s,
            self.unfused_forward_ms,
            self.unfused_backward_ms,
            "",
            self.infer_median_ms,
            self.infer_p90_ms,
            self.infer_module_median_ms,
            self.infer_module_p90_ms,
            s.inference_calls
        )
    }
}

/// One variant of [`formulations`]: a name and its network.
fn variant_configs(samples: usize) -> Vec<(&'static str, IcdNetConfig)> {
    use icd_model::{Formulation, GravityInput};
    let paper = TrainConfig::profile(Profile::Paper, 0)
        .model
        .network(samples, 1.0);
    let body = |g| {
        paper
            .clone()
            .with_formulation(Formulation::Body)
            .with_gravity_input(g)
    };
    vec![
        ("paper", paper.clone()),
        ("body conv", body(GravityInput::Conv)),
        ("body raw", body(GravityInput::Raw)),
        ("body conv_and_raw", body(GravityInput::ConvAndRaw)),
    ]
}

/// The metadata of a benchmark network (random weights, never trained), so the predictor path
/// can be timed.
fn bench_metadata(
    cfg: &IcdNetConfig,
    rate_hz: f64,
    normalization: Normalization,
    num_params: usize,
    backend: BackendKind,
) -> ExportMetadata {
    ExportMetadata {
        format_version: FORMAT_VERSION,
        model: cfg.clone(),
        rate_hz,
        normalization,
        num_params,
        dataset: "benchmark (random)".into(),
        profile: "bench".into(),
        seed: 0,
        epochs_trained: 0,
        selected_epoch: 0,
        git_revision: None,
        burn_version: BURN_VERSION.into(),
        trained_backend: backend.name().into(),
        variance_calibration: None,
        selection: None,
        training_data: None,
    }
}

/// Training-step time of each formulation (the target: `body` within 1.3× of `paper`) and batch-1
/// inference latency, interleaved step by step so machine load hits all alike. A training step
/// here is what the trainer does per batch: build the batch from normalised examples
/// (`data::input_batch`; for `body` with the profile's augmentation and the gravity channels),
/// forward with dropout, full phase-2 loss, backward, fused AdamW step. Inference is
/// `predict_one` (paper) or `predict_body_one` (body) through the single-window path.
pub fn formulations(backend: BackendKind, steps: usize, calls: usize) -> Result<String> {
    use crate::augment::AugmentationConfig;
    use crate::data::{RawSplits, RawWindow, TrainingData, WindowShape, input_batch};
    let samples = 1000;
    let batch = 64;
    let plain = backend.device()?;
    let ad = plain.clone().autodiff();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    // Random but plausible windows (gravity on acc z, small rates), one batch's worth.
    let raw: Vec<RawWindow> = (0..batch)
        .map(|_| RawWindow {
            imu: (0..6 * samples)
                .map(|i| {
                    let c = i / samples;
                    let base = if c == 2 { 9.81 } else { 0.0 };
                    base + rng.random_range(-1.0f32..1.0)
                })
                .collect(),
            displacement_m: [0.5, -0.2, 0.1],
            gravity_end: Some([0.05, -0.03, -0.998]),
        })
        .collect();
    let weights = LossWeights::paper_phase2();
    let o = TrainConfig::profile(Profile::Paper, 0).optimizer;
    let variants = variant_configs(samples);
    struct Slot {
        name: &'static str,
        data: TrainingData,
        model: Option<IcdNet>,
        optim: FusedAdamW,
        aug: AugmentationConfig,
        seconds: f64,
        predictor: IcdNetPredictor,
        infer: Vec<f64>,
        params: usize,
    }
    let mut slots = Vec::new();
    for (name, cfg) in variants {
        let data = TrainingData::from_raw_formulation(
            cfg.formulation,
            WindowShape {
                samples,
                rate_hz: 1000.0,
                window_s: 1.0,
            },
            RawSplits {
                train: raw.clone(),
                validation: raw[..4].to_vec(),
                test: vec![],
            },
            "bench".into(),
        )?;
        let model = cfg.init(&ad, 0)?;
        let params = model.num_params();
        let meta = bench_metadata(&cfg, 1000.0, data.normalization.clone(), params, backend);
        let predictor = IcdNetPredictor::from_parts(cfg.init(&plain, 0)?, meta, plain.clone());
        slots.push(Slot {
            name,
            aug: if name == "paper" {
                AugmentationConfig::default()
            } else {
                AugmentationConfig::tlio()
            },
            data,
            model: Some(model),
            optim: FusedAdamW::new(o),
            seconds: 0.0,
            predictor,
            infer: Vec::new(),
            params,
        });
    }
    let idx: Vec<usize> = (0..batch).collect();
    let warmup = 2;
    for i in 0..warmup + steps {
        for s in slots.iter_mut() {
            let t0 = Instant::now();
            let (x, y) = input_batch(&s.data, &s.data.train, &idx, Some((&s.aug, &mut rng)), &ad);
            let m = s.model.take().expect("model present");
            let out = m.forward_train(x, &mut rng);
            let terms = total_loss(&out, y, m.dt(), &weights);
            let _ = terms.values();
            let grads = GradientsParams::from_grads(terms.total.backward(), &m);
            let m = s.optim.step(2e-3, m, grads);
            let _ = m.log_var_head.bias.as_ref().map(|b| b.val().into_data());
            s.model = Some(m);
            if i >= warmup {
                s.seconds += t0.elapsed().as_secs_f64();
            }
        }
    }
    let window = &raw[0].imu;
    let q = [
        0.02,
        -0.01,
        0.3,
        (1.0f64 - 0.02 * 0.02 - 0.01 * 0.01 - 0.09).sqrt(),
    ];
    for i in 0..10 + calls {
        for s in slots.iter_mut() {
            let t0 = Instant::now();
            if s.name == "paper" {
                s.predictor.predict_one(window)?;
            } else {
                s.predictor.predict_body_one(window, q)?;
            }
            if i >= 10 {
                s.infer.push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
    }
    let paper_s = slots[0].seconds;
    let mut out = format!(
        "formulations (backend {}, batch {batch}, T = {samples}, {steps} timed training steps each after {warmup} warm-up, interleaved; {calls} batch-1 inference calls each):\n",
        backend.name()
    );
    for s in slots.iter_mut() {
        s.infer.sort_by(f64::total_cmp);
        let med = s.infer[s.infer.len() / 2];
        let p90 = s.infer[((s.infer.len() - 1) as f64 * 0.9).round() as usize];
        out.push_str(&format!(
            "  {:<18} params {:>9}  training {:>7.1} ms/step ({:.2}× paper, {:.0} samples/s)  inference batch 1: median {:.3} ms, p90 {:.3} ms\n",
            s.name,
            s.params,
            s.seconds / steps as f64 * 1e3,
            s.seconds / paper_s,
            (batch * steps) as f64 / s.seconds,
            med,
            p90
        ));
    }
    Ok(out)
}
