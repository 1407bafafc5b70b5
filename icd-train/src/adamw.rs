//! AdamW with PyTorch's update rule, fused into one pass per parameter on the host.
//!
//! Burn's `AdamW` composes ~14 whole-tensor operations per parameter (each allocating and
//! writing a full tensor: 13 MB for FC1 at T = 1000), which made the optimizer step a third of
//! the training time (measured: 20 ms of 65 ms per batch at T = 1000). This optimizer reads the
//! parameter and its gradient once, updates the two moment buffers and the parameter in a
//! single loop (split over the available cores for large tensors), and hands the parameter back
//! to the autodiff device. The rule is PyTorch's `torch.optim.AdamW` (and Burn's):
//!
//! ```text
//! p ← p·(1 − lr·λ);  m ← β₁m + (1−β₁)g;  v ← β₂v + (1−β₂)g²
//! p ← p − lr · (m/(1−β₁ᵗ)) / (√(v/(1−β₂ᵗ)) + ε)
//! ```
//!
//! State (`t` and the moments, keyed by the persistent `ParamId`s that the model record keeps)
//! is saved with [`FusedAdamW::to_bytes`] for `--resume`.

use std::collections::BTreeMap;

use burn::module::{ModuleMapper, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;

use crate::config::OptimizerConfig;

const MAGIC: &[u8; 8] = b"ICDADAMW";
const VERSION: u32 = 1;
/// Tensors at least this large are updated on several threads.
const PARALLEL_MIN: usize = 1 << 16;

#[derive(Debug, Clone, PartialEq)]
struct Moments {
    m: Vec<f32>,
    v: Vec<f32>,
}

/// The optimizer and its state.
#[derive(Debug, Clone, PartialEq)]
pub struct FusedAdamW {
    config: OptimizerConfig,
    /// Number of steps taken (`t` of the bias correction).
    steps: u64,
    states: BTreeMap<u64, Moments>,
}

impl FusedAdamW {
    pub fn new(config: OptimizerConfig) -> Self {
        Self {
            config,
            steps: 0,
            states: BTreeMap::new(),
        }
    }

    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// One optimizer step with learning rate `lr` on every parameter that has a gradient.
    pub fn step<M: Module>(&mut self, lr: f64, module: M, grads: GradientsParams) -> M {
        self.steps += 1;
        let mut mapper = StepMapper {
            opt: self,
            grads,
            lr,
        };
        module.map(&mut mapper)
    }

    /// Serialises `t` and the moments (little-endian binary).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(
            32 + self
                .states
                .values()
                .map(|s| 8 * s.m.len() + 16)
                .sum::<usize>(),
        );
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        out.extend_from_slice(&self.steps.to_le_bytes());
        out.extend_from_slice(&(self.states.len() as u64).to_le_bytes());
        for (id, s) in &self.states {
            out.extend_from_slice(&id.to_le_bytes());
            out.extend_from_slice(&(s.m.len() as u64).to_le_bytes());
            for x in s.m.iter().chain(&s.v) {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
        out
    }

    /// Restores the state written by [`to_bytes`](Self::to_bytes).
    pub fn from_bytes(config: OptimizerConfig, bytes: &[u8]) -> Result<Self, String> {
        let mut r = Reader { b: bytes, pos: 0 };
        if r.take(8)? != MAGIC {
            return Err("not an ICD-Net optimizer state file".into());
        }
        let version = u32::from_le_bytes(r.take(4)?.try_into().expect("4 bytes"));
        if version != VERSION {
            return Err(format!(
                "optimizer state version {version} is not supported"
            ));
        }
        let steps = r.u64()?;
        let n = r.u64()?;
        let mut states = BTreeMap::new();
        for _ in 0..n {
            let id = r.u64()?;
            let len = r.u64()? as usize;
            let mut floats = |k: usize| -> Result<Vec<f32>, String> {
                Ok(r.take(4 * k)?
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
                    .collect())
            };
            let m = floats(len)?;
            let v = floats(len)?;
            states.insert(id, Moments { m, v });
        }
        if r.pos != bytes.len() {
            return Err("trailing bytes after the optimizer state".into());
        }
        Ok(Self {
            config,
            steps,
            states,
        })
    }
}

struct Reader<'a> {
    b: &'a [u8],
    pos: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], String> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.b.len())
            .ok_or("optimizer state file is truncated")?;
        let s = &self.b[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }
}

/// Coefficients of one step, shared by all parameters.
#[derive(Clone, Copy)]
struct Coeffs {
    decay: f32,
    b1: f32,
    b2: f32,
    c1: f32,
    c2: f32,
    lr: f32,
    eps: f32,
}

fn update(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], k: Coeffs) {
    for i in 0..p.len() {
        let gi = g[i];
        let mi = k.b1 * m[i] + (1.0 - k.b1) * gi;
        let vi = k.b2 * v[i] + (1.0 - k.b2) * gi * gi;
        m[i] = mi;
        v[i] = vi;
        let m_hat = mi / k.c1;
        let v_hat = vi / k.c2;
        p[i] = p[i] * k.decay - k.lr * (m_hat / (v_hat.sqrt() + k.eps));
    }
}

fn update_parallel(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], k: Coeffs) {
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    if threads < 2 || p.len() < PARALLEL_MIN {
        return update(p, g, m, v, k);
    }
    let chunk = p.len().div_ceil(threads);
    std::thread::scope(|s| {
        for (((p, g), m), v) in p
            .chunks_mut(chunk)
            .zip(g.chunks(chunk))
            .zip(m.chunks_mut(chunk))
            .zip(v.chunks_mut(chunk))
        {
            s.spawn(move || update(p, g, m, v, k));
        }
    });
}

struct StepMapper<'a> {
    opt: &'a mut FusedAdamW,
    grads: GradientsParams,
    lr: f64,
}

impl ModuleMapper for StepMapper<'_> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (id, tensor, mapper) = param.consume();
        let Some(grad) = self.grads.remove::<D>(id) else {
            return Param::from_mapped_value(id, tensor, mapper);
        };
        let require_grad = tensor.is_require_grad();
        let plain = tensor.inner();
        let device = plain.device();
        let mut data = plain.into_data();
        let g = grad.into_data();
        let (Ok(p), Ok(g)) = (data.as_mut_slice::<f32>(), g.as_slice::<f32>()) else {
            panic!("ICD-Net parameters and gradients are f32");
        };
        let state = self.opt.states.entry(id.val()).or_insert_with(|| Moments {
            m: vec![0.0; p.len()],
            v: vec![0.0; p.len()],
        });
        let c = &self.opt.config;
        let t = self.opt.steps as i32;
        let k = Coeffs {
            decay: (1.0 - self.lr * c.weight_decay) as f32,
            b1: c.beta1 as f32,
            b2: c.beta2 as f32,
            c1: 1.0 - (c.beta1 as f32).powi(t),
            c2: 1.0 - (c.beta2 as f32).powi(t),
            lr: self.lr as f32,
            eps: c.epsilon as f32,
        };
        update_parallel(p, g, &mut state.m, &mut state.v, k);
        let mut updated = Tensor::<D>::from_inner(Tensor::from_data(data, &device));
        if require_grad {
            updated = updated.require_grad();
        }
        Param::from_mapped_value(id, updated, mapper)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::optim::AdamWConfig;
    use icd_model::IcdNetConfig;
    use rand::{RngExt, SeedableRng};

    /// The fused optimizer and Burn's AdamW, configured alike, must give the same weights.
    #[test]
    fn matches_burns_adamw() {
        let dev = Device::flex().autodiff();
        let cfg = IcdNetConfig::new(10)
            .with_fc1(8)
            .with_fc2(4)
            .with_dropout(0.0);
        let oc = OptimizerConfig {
            weight_decay: 0.05,
            ..OptimizerConfig::default()
        };
        let mut a = cfg.init(&dev, 1).unwrap();
        let mut b = cfg.init(&dev, 1).unwrap();
        let mut fused = FusedAdamW::new(oc);
        let mut burn_opt = AdamWConfig::new()
            .with_beta_1(oc.beta1 as f32)
            .with_beta_2(oc.beta2 as f32)
            .with_epsilon(oc.epsilon as f32)
            .with_weight_decay(oc.weight_decay as f32)
            .init();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        for step in 0..5 {
            let x: Vec<f32> = (0..2 * 60)
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect();
            let loss = |m: &icd_model::IcdNet| {
                let xt = Tensor::<3>::from_data(TensorData::new(x.clone(), [2, 6, 10]), &dev);
                let o = m.forward(xt);
                o.displacement.square().sum() + o.log_var.sum()
            };
            let ga = GradientsParams::from_grads(loss(&a).backward(), &a);
            a = fused.step(1e-2, a, ga);
            let gb = GradientsParams::from_grads(loss(&b).backward(), &b);
            b = burn_opt.step(1e-2, b, gb);
            let wa: Vec<f32> = a.fc1_raw.weight.val().into_data().try_to_vec().unwrap();
            let wb: Vec<f32> = b.fc1_raw.weight.val().into_data().try_to_vec().unwrap();
            let max = wa
                .iter()
                .zip(&wb)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0f32, f32::max);
            assert!(max < 1e-6, "step {step}: max |Δw| {max}");
            assert!(a.fc1_raw.weight.val().is_require_grad());
        }
        assert_eq!(fused.steps(), 5);
        let back = FusedAdamW::from_bytes(oc, &fused.to_bytes()).unwrap();
        assert_eq!(back, fused);
        assert!(FusedAdamW::from_bytes(oc, &fused.to_bytes()[..20]).is_err());
    }

    #[test]
    fn one_step_by_hand() {
        // t = 1: m̂ = g, v̂ = g², update = lr·g/(|g| + ε) ≈ lr·sign(g); decay first.
        let k = Coeffs {
            decay: 1.0 - 0.1 * 0.01,
            b1: 0.9,
            b2: 0.999,
            c1: 0.1,
            c2: 0.001,
            lr: 0.1,
            eps: 1e-8,
        };
        let (mut p, g, mut m, mut v) = (
            vec![1.0f32, -2.0],
            vec![0.5f32, -4.0],
            vec![0.0f32; 2],
            vec![0.0f32; 2],
        );
        update(&mut p, &g, &mut m, &mut v, k);
        assert!((p[0] - (1.0 * 0.999 - 0.1)).abs() < 1e-6, "{}", p[0]);
        assert!((p[1] - (-2.0 * 0.999 + 0.1)).abs() < 1e-6, "{}", p[1]);
        assert!(
            (m[0] - 0.05).abs() < 1e-6 && (v[1] - 0.016).abs() < 1e-5,
            "{m:?} {v:?}"
        );
    }
}
