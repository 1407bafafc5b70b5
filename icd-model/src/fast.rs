//! The forward pass of ICD-Net for one window at a time (the estimator's 10-Hz calls).
//!
//! At batch 1 the network's cost is one pass over FC1's 13,000 × 256 weights (13 MB at
//! T = 1000); the Burn module adds ~20 further tensor ops, each allocating and dispatching.
//! [`FastForward`] prepares the weights once and evaluates the same function (module docs of
//! [`crate::model`]):
//!
//! * FC1 (97 % of the arithmetic) is one `[1, 13000] × [13000, 256]` product on the backend,
//!   against the two row blocks stacked once at construction: the backend's GEMM selects
//!   AVX2/FMA at run time (plain Rust here cannot without `unsafe`, which the workspace
//!   forbids). A hand-written loop measured 1.9 ms against the module's 1.3 ms (same run,
//!   loaded machine), so FC1 stays on the backend.
//! * Conv, LayerNorm, FC2 and the heads are straight loops on host vectors.
//!
//! The product is a single-threaded matrix–vector pass (GEMV) bound by reading the 13 MB, so
//! the gain over the module is the saved op overhead: 2–10 % (median) in
//! `icd-train bench` (interleaved calls, loaded machine; see BENCHMARKS.md).
//!
//! The result equals [`IcdNet::forward`](crate::IcdNet::forward) up to f32 summation order
//! (tested to 1e-5 on random inputs in `tests/fast.rs`); batches of more than one window stay on
//! the Burn module, whose GEMM is faster there.

use burn::nn::LayerNormConfig;
use burn::prelude::*;

use crate::model::{IMU_CHANNELS, IcdNet};

/// ICD-Net's weights prepared for [`FastForward::forward`] (FC1 stacked on the backend, the
/// rest as host vectors).
#[derive(Debug, Clone)]
pub struct FastForward {
    samples: usize,
    conv_channels: usize,
    fc1: usize,
    fc2: usize,
    dt: f32,
    leaky_slope: f32,
    log_var_min: f32,
    log_var_max: f32,
    layer_norm_eps: f64,
    /// `[2, 6, C]` and `[2, C]`.
    conv_w: Vec<f32>,
    conv_b: Vec<f32>,
    /// FC1's two row blocks stacked, `[2·C·T/2 + 6·T, fc1]`, on the module's (plain) device;
    /// and FC1's bias `[fc1]`.
    fc1_w: Tensor<2>,
    fc1_b: Vec<f32>,
    ln_gamma: Vec<f32>,
    ln_beta: Vec<f32>,
    /// `[fc1, fc2]`, `[fc2]`.
    fc2_w: Vec<f32>,
    fc2_b: Vec<f32>,
    /// `[fc2, 3·T/2]`, `[3·T/2]`.
    vel_w: Vec<f32>,
    vel_b: Vec<f32>,
    /// `[fc2, 3]`, `[3]`.
    lv_w: Vec<f32>,
    lv_b: Vec<f32>,
}

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    // `convert::<f32>()` makes the element type f32, so reading it as f32 cannot fail.
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .expect("data converted to f32 reads as f32")
}

fn host_or_zeros(t: Option<Tensor<1>>, n: usize) -> Vec<f32> {
    t.map_or_else(|| vec![0.0; n], host)
}

impl FastForward {
    /// Copies the weights of `net` (any backend, autodiff or not).
    pub fn new(net: &IcdNet) -> Self {
        let samples = net.samples();
        let [_, _, c] = net.conv_weight.val().dims();
        let [_, fc1] = net.fc1_conv.weight.val().dims();
        let [_, fc2] = net.fc2.weight.val().dims();
        Self {
            samples,
            conv_channels: c,
            fc1,
            fc2,
            dt: net.dt() as f32,
            leaky_slope: net.leaky_slope() as f32,
            log_var_min: net.log_var_range().0 as f32,
            log_var_max: net.log_var_range().1 as f32,
            // The module's LayerNorm is built by `LayerNormConfig::new(fc1)` (model.rs), whose
            // epsilon is not stored in the weights.
            layer_norm_eps: LayerNormConfig::new(fc1).epsilon,
            conv_w: host(net.conv_weight.val()),
            conv_b: host(net.conv_bias.val()),
            // Stacked once here so each call is one product; `inner()` drops autodiff tracking.
            fc1_w: Tensor::cat(
                vec![
                    net.fc1_conv.weight.val().inner(),
                    net.fc1_raw.weight.val().inner(),
                ],
                0,
            ),
            fc1_b: host_or_zeros(net.fc1_conv.bias.as_ref().map(|b| b.val()), fc1),
            ln_gamma: host(net.norm.gamma.val()),
            ln_beta: host_or_zeros(net.norm.beta.as_ref().map(|b| b.val()), fc1),
            fc2_w: host(net.fc2.weight.val()),
            fc2_b: host_or_zeros(net.fc2.bias.as_ref().map(|b| b.val()), fc2),
            vel_w: host(net.velocity_head.weight.val()),
            vel_b: host_or_zeros(
                net.velocity_head.bias.as_ref().map(|b| b.val()),
                3 * (samples / 2),
            ),
            lv_w: host(net.log_var_head.weight.val()),
            lv_b: host_or_zeros(net.log_var_head.bias.as_ref().map(|b| b.val()), 3),
        }
    }

    /// Samples per window `T`.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Forward pass (no dropout) of one **normalised** window `x` (`6 × T`, channel-major).
    /// Returns the displacement [m] and the clamped log-variance [log m²].
    ///
    /// # Panics
    /// If `x.len() != 6·T` (the predictor checks lengths before calling).
    pub fn forward(&self, x: &[f32]) -> ([f32; 3], [f32; 3]) {
        let t = self.samples;
        assert_eq!(x.len(), IMU_CHANNELS * t, "window length");
        let steps = t / 2;
        let c = self.conv_channels;
        let slope = self.leaky_slope;
        let leaky = |v: f32| if v >= 0.0 { v } else { slope * v };

        // Conv branches (kernel 2, stride 2), features in FC1's [branch, step, channel] order.
        let mut conv = vec![0.0f32; 2 * steps * c];
        for br in 0..2 {
            let w = &self.conv_w[br * 6 * c..(br + 1) * 6 * c]; // [6 (i·2 + k), C]
            let b = &self.conv_b[br * c..(br + 1) * c];
            let ch = |i: usize| &x[(3 * br + i) * t..(3 * br + i + 1) * t];
            let (c0, c1, c2) = (ch(0), ch(1), ch(2));
            for s in 0..steps {
                let taps = [
                    c0[2 * s],
                    c0[2 * s + 1],
                    c1[2 * s],
                    c1[2 * s + 1],
                    c2[2 * s],
                    c2[2 * s + 1],
                ];
                let out = &mut conv[(br * steps + s) * c..(br * steps + s + 1) * c];
                for (o, y) in out.iter_mut().enumerate() {
                    let mut acc = b[o];
                    for (q, &tap) in taps.iter().enumerate() {
                        acc += tap * w[q * c + o];
                    }
                    *y = leaky(acc);
                }
            }
        }

        // FC1 on [conv; raw] as one vector–matrix product on the backend (its GEMM picks the
        // widest SIMD the CPU has at run time and splits over its thread pool).
        let mut input = conv;
        input.extend_from_slice(x);
        let rows = input.len();
        let input = Tensor::<2>::from_data(TensorData::new(input, [1, rows]), &self.fc1_w.device());
        let mut z = host(input.matmul(self.fc1_w.clone()));
        for (v, b) in z.iter_mut().zip(&self.fc1_b) {
            *v += b;
        }
        let n1 = self.fc1;

        // LayerNorm (biased variance, ε inside the root, as burn/PyTorch) → LeakyReLU.
        let mean = z.iter().map(|&v| v as f64).sum::<f64>() / n1 as f64;
        let var = z.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n1 as f64;
        let inv = 1.0 / (var + self.layer_norm_eps).sqrt();
        for ((v, g), b) in z.iter_mut().zip(&self.ln_gamma).zip(&self.ln_beta) {
            *v = leaky((((*v as f64 - mean) * inv) as f32) * g + b);
        }

        let mut h = self.fc2_b.clone();
        accumulate_rows(&mut h, &z, &self.fc2_w, self.fc2);
        let mut v = self.vel_b.clone();
        accumulate_rows(&mut v, &h, &self.vel_w, 3 * steps);
        let mut lv = self.lv_b.clone();
        accumulate_rows(&mut lv, &h, &self.lv_w, 3);

        // d = Σ_i v_i·Δt (paper eq. 6).
        let mut disp = [0.0f32; 3];
        for step in v.chunks_exact(3) {
            for k in 0..3 {
                disp[k] += step[k];
            }
        }
        let disp = disp.map(|d| d * self.dt);
        let log_var = std::array::from_fn(|k| lv[k].clamp(self.log_var_min, self.log_var_max));
        (disp, log_var)
    }
}

/// `acc[j] += Σ_r a[r]·w[r·n + j]`: rows of a row-major `[a.len(), n]` matrix, four at a time
/// so the accumulator makes one round trip per four rows (the inner loop vectorises).
fn accumulate_rows(acc: &mut [f32], a: &[f32], w: &[f32], n: usize) {
    debug_assert_eq!(acc.len(), n);
    debug_assert_eq!(w.len(), a.len() * n);
    let quads = a.len() / 4;
    for (a4, w4) in a.chunks_exact(4).zip(w.chunks_exact(4 * n)) {
        let (w0, rest) = w4.split_at(n);
        let (w1, rest) = rest.split_at(n);
        let (w2, w3) = rest.split_at(n);
        let (p, q, r, s) = (a4[0], a4[1], a4[2], a4[3]);
        for ((((y, &x0), &x1), &x2), &x3) in acc.iter_mut().zip(w0).zip(w1).zip(w2).zip(w3) {
            *y += p * x0 + q * x1 + r * x2 + s * x3;
        }
    }
    for (&ar, wr) in a[4 * quads..]
        .iter()
        .zip(w[4 * quads * n..].chunks_exact(n))
    {
        for (y, &x) in acc.iter_mut().zip(wr) {
            *y += ar * x;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::accumulate_rows;

    #[test]
    fn accumulate_rows_is_a_vector_matrix_product() {
        // 6 rows (one quad + 2 leftovers) × 3 columns, by hand.
        let a = [1.0f32, 2.0, -1.0, 0.5, 3.0, -2.0];
        let w: Vec<f32> = (0..18).map(|i| i as f32).collect();
        let mut acc = [10.0f32, 0.0, -1.0];
        accumulate_rows(&mut acc, &a, &w, 3);
        let want: Vec<f32> = (0..3)
            .map(|j| [10.0f32, 0.0, -1.0][j] + (0..6).map(|r| a[r] * w[3 * r + j]).sum::<f32>())
            .collect();
        assert_eq!(acc.to_vec(), want);
    }
}
