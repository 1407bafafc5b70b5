//! The forward pass of ICD-Net for one window at a time (the estimator's 10-Hz calls).
//!
//! At batch 1 the network's cost is one pass over FC1's 13,000 × 256 f32 weights (13.3 MB at
//! T = 1000): a matrix–vector product (GEMV) bound by how fast the weights stream from memory.
//! [`FastForward`] prepares the weights once and evaluates the same function as the module
//! (module docs of [`crate::model`]):
//!
//! * FC1 (97 % of the arithmetic) is a host GEMV over a copy of the weights packed at
//!   construction into column blocks of [`BLOCK`] = 64 outputs, each block's rows contiguous, so
//!   one pass over a block is one sequential stream into 8 AVX accumulators of 8 lanes (FMA
//!   latency 4 × 2 FMA ports = 8 independent chains). AVX2/FMA is selected at run time through
//!   `pulp` (its `V3` token proves the CPU features, so no `unsafe` here; the workspace forbids
//!   it); other CPUs run the same loop in plain Rust (multiply, then add).
//! * Both cores: the caller shares the blocks (four at FC1 = 256) with one thread of rayon's
//!   pool (the one burn-flex's GEMM already uses) through a claim counter, never waiting for a
//!   pool thread that has not started, so a loaded machine degrades to one thread instead of
//!   stalling ([`Fc1Gemv`]). A block is always computed whole by one kernel call over the rows
//!   in their fixed order, so the result does not depend on who computed it: the same window
//!   gives the same bits on every call. flex's own product does not thread this shape (its
//!   GEMM goes parallel only from `m·n·k ≥ 192³`, `get_parallelism` in burn-flex 0.22.1
//!   `src/ops/matmul.rs`; here `1 · 256 · 13000 ≈ 3.3 M`).
//! * The velocity head is collapsed at construction: the caller needs only the displacement
//!   `d = Δt Σ_i v_i = Δt (Σ_i b_i + h · Σ_i W_i)` (paper eq. 6, linear in the head), so the
//!   `[fc2, 3·T/2]` head (768 KB at T = 1000) becomes an `[fc2, 3]` one, summed in f64.
//! * Conv, LayerNorm, FC2 and the log-variance head are straight loops on host vectors.
//!
//! The result equals [`IcdNet::forward`](crate::IcdNet::forward) up to f32 summation order
//! (tested to 1e-5 on random inputs in `tests/fast.rs`); batches of more than one window stay on
//! the Burn module, whose GEMM is faster there. Measured in `icd-train bench` (BENCHMARKS.md).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use burn::nn::LayerNormConfig;
use burn::prelude::*;

use crate::model::{IMU_CHANNELS, IcdNet};

/// FC1 outputs per packed column block: 8 AVX registers × 8 f32 lanes of accumulators.
pub const BLOCK: usize = 64;

/// Fewest FC1 weights for which the product is shared with a pool thread. Handing blocks to a
/// pool thread costs a wake-up and a copy of the input; below a 1-MiB weight the whole product
/// takes a few tens of µs, the order of a wake-up, so it stays on the caller (a chosen bound,
/// not a measured optimum; T = 1000 and T = 200 with the default widths, 13.3 and 2.7 MB, are
/// above it). Sharing never changes the result (see [`Fc1Gemv`]), only who computes what.
const SPLIT_MIN_WEIGHTS: usize = 1 << 18;

/// FC1's weight packed for the single-window product `z = xᵀ W` (`W` is `[rows, outputs]`).
///
/// The product runs block by block; a block's 64 outputs are always computed by one call of
/// the same kernel over the rows in order, so it has the same bits whichever thread runs it.
/// With [`Fc1Schedule::two_threads`], the calling thread and one rayon pool thread claim blocks
/// from a shared counter. The caller never waits for a pool thread that has not started (a
/// loaded machine then just runs the product on one thread), and waits for a block the pool
/// thread is still computing at most as long as one block takes the caller, after which it
/// computes that block itself.
#[derive(Clone)]
pub struct Fc1Gemv {
    rows: usize,
    outputs: usize,
    /// `packed[(b·rows + r)·BLOCK + i] = W[r, b·BLOCK + i]`, zero for columns past `outputs`;
    /// shared with the pool thread's job.
    packed: Arc<[f32]>,
}

impl std::fmt::Debug for Fc1Gemv {
    // The 3.3 M packed weights would drown any `{:?}` of the predictor.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Fc1Gemv")
            .field("rows", &self.rows)
            .field("outputs", &self.outputs)
            .finish_non_exhaustive()
    }
}

/// How [`Fc1Gemv::product_with`] runs. The thread split never changes the result; `simd`
/// does in the last bits (fused vs separate multiply–add, see `gemv_blocks`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fc1Schedule {
    /// Share the column blocks with a rayon pool thread.
    pub two_threads: bool,
    /// Use AVX2/FMA when the CPU has it (otherwise the portable loops).
    pub simd: bool,
}

/// One product shared between the caller and a pool thread (owned, so a pool thread that
/// starts after the caller has returned finds nothing left to claim and exits).
struct SharedProduct {
    packed: Arc<[f32]>,
    /// `[head; tail]`.
    input: Vec<f32>,
    /// Next unclaimed block.
    next: AtomicUsize,
    /// The pool thread's results as f32 bits, `[blocks · BLOCK]`, valid once `done[b]`.
    out: Vec<AtomicU32>,
    done: Vec<AtomicBool>,
    simd: bool,
}

impl SharedProduct {
    fn block_weights(&self, b: usize) -> &[f32] {
        let n = self.input.len() * BLOCK;
        &self.packed[b * n..(b + 1) * n]
    }

    /// The pool thread's side: claim, compute, publish, until no block is left.
    fn help(&self) {
        let mut local = [0.0f32; BLOCK];
        loop {
            let b = self.next.fetch_add(1, Ordering::Relaxed);
            if b >= self.done.len() {
                return;
            }
            gemv_blocks(
                &self.input,
                &[],
                self.block_weights(b),
                &mut local,
                self.simd,
            );
            for (slot, v) in self.out[b * BLOCK..(b + 1) * BLOCK].iter().zip(local) {
                slot.store(v.to_bits(), Ordering::Relaxed);
            }
            self.done[b].store(true, Ordering::Release);
        }
    }
}

impl Fc1Gemv {
    /// Packs a row-major `[rows, outputs]` weight.
    ///
    /// # Panics
    /// If `w.len() != rows · outputs`.
    pub fn new(w: &[f32], rows: usize, outputs: usize) -> Self {
        assert_eq!(w.len(), rows * outputs, "FC1 weight shape");
        let blocks = outputs.div_ceil(BLOCK);
        let mut packed = vec![0.0f32; blocks * rows * BLOCK];
        for (b, block) in packed.chunks_exact_mut(rows * BLOCK).enumerate() {
            let (c0, c1) = (b * BLOCK, ((b + 1) * BLOCK).min(outputs));
            for (dst, src) in block.chunks_exact_mut(BLOCK).zip(w.chunks_exact(outputs)) {
                dst[..c1 - c0].copy_from_slice(&src[c0..c1]);
            }
        }
        Self {
            rows,
            outputs,
            packed: packed.into(),
        }
    }

    /// Input length (rows of `W`).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Output length (columns of `W`).
    pub fn outputs(&self) -> usize {
        self.outputs
    }

    /// The schedule [`product`](Self::product) uses: two threads when there are at least two
    /// blocks, enough weights to pay for the hand-off and a rayon pool of at least two threads
    /// (`RAYON_NUM_THREADS=1` keeps the product on the calling thread), AVX2/FMA when available.
    pub fn default_schedule(&self) -> Fc1Schedule {
        Fc1Schedule {
            two_threads: self.packed.len() >= SPLIT_MIN_WEIGHTS
                && self.blocks() >= 2
                && rayon::current_num_threads() >= 2,
            simd: true,
        }
    }

    fn blocks(&self) -> usize {
        self.packed.len() / (self.rows * BLOCK).max(1)
    }

    /// `z = xᵀ W` for the input `x = [head; tail]` (given in two parts so the caller need not
    /// concatenate them).
    ///
    /// # Panics
    /// If `head.len() + tail.len() != rows`.
    pub fn product(&self, head: &[f32], tail: &[f32]) -> Vec<f32> {
        self.product_with(head, tail, self.default_schedule())
    }

    /// As [`product`](Self::product) with an explicit schedule (tests compare the schedules).
    ///
    /// # Panics
    /// If `head.len() + tail.len() != rows`.
    pub fn product_with(&self, head: &[f32], tail: &[f32], schedule: Fc1Schedule) -> Vec<f32> {
        assert_eq!(head.len() + tail.len(), self.rows, "FC1 input length");
        let blocks = self.blocks();
        let mut out = vec![0.0f32; blocks * BLOCK];
        let n = self.rows * BLOCK;
        if !(schedule.two_threads && blocks >= 2) {
            gemv_blocks(head, tail, &self.packed, &mut out, schedule.simd);
            out.truncate(self.outputs);
            return out;
        }
        let mut input = Vec::with_capacity(self.rows);
        input.extend_from_slice(head);
        input.extend_from_slice(tail);
        let job = Arc::new(SharedProduct {
            packed: Arc::clone(&self.packed),
            input,
            next: AtomicUsize::new(0),
            out: (0..blocks * BLOCK).map(|_| AtomicU32::new(0)).collect(),
            done: (0..blocks).map(|_| AtomicBool::new(false)).collect(),
            simd: schedule.simd,
        });
        let helper = Arc::clone(&job);
        rayon::spawn(move || helper.help());
        let mut mine = vec![false; blocks];
        let mut block_time = Duration::ZERO;
        loop {
            let b = job.next.fetch_add(1, Ordering::Relaxed);
            if b >= blocks {
                break;
            }
            let t0 = Instant::now();
            let o = &mut out[b * BLOCK..(b + 1) * BLOCK];
            gemv_blocks(
                head,
                tail,
                &self.packed[b * n..(b + 1) * n],
                o,
                schedule.simd,
            );
            block_time = t0.elapsed();
            mine[b] = true;
        }
        // Blocks the pool thread claimed: take its result if it arrives within one block time
        // of ours, else compute the block here (same bits either way).
        for b in (0..blocks).filter(|&b| !mine[b]) {
            let deadline = Instant::now() + block_time;
            let o = &mut out[b * BLOCK..(b + 1) * BLOCK];
            loop {
                if job.done[b].load(Ordering::Acquire) {
                    for (v, slot) in o.iter_mut().zip(&job.out[b * BLOCK..(b + 1) * BLOCK]) {
                        *v = f32::from_bits(slot.load(Ordering::Relaxed));
                    }
                    break;
                }
                if Instant::now() >= deadline {
                    gemv_blocks(
                        head,
                        tail,
                        &self.packed[b * n..(b + 1) * n],
                        o,
                        schedule.simd,
                    );
                    break;
                }
                std::hint::spin_loop();
            }
        }
        out.truncate(self.outputs);
        out
    }
}

/// `out[b·BLOCK + i] = Σ_r x[r] · w[(b·rows + r)·BLOCK + i]` for each block `b` of `w`, where
/// `x = [head; tail]`, the sum running over `r` in increasing order. The AVX2 path rounds once
/// per term (FMA); the portable one twice (`f32::mul_add` without hardware FMA is a libm call,
/// measured 16× slower than the AVX2 path), so the two differ in the last bits — the path is
/// fixed per CPU, so a machine gives the same bits on every call.
fn gemv_blocks(head: &[f32], tail: &[f32], w: &[f32], out: &mut [f32], simd: bool) {
    #[cfg(target_arch = "x86_64")]
    if simd && let Some(v3) = pulp::x86::V3::try_new() {
        v3.vectorize(GemvV3 {
            v3,
            head,
            tail,
            w,
            out,
        });
        return;
    }
    let _ = simd;
    gemv_blocks_portable(head, tail, w, out);
}

fn gemv_blocks_portable(head: &[f32], tail: &[f32], w: &[f32], out: &mut [f32]) {
    let rows = head.len() + tail.len();
    for (wb, ob) in w
        .chunks_exact(rows * BLOCK)
        .zip(out.chunks_exact_mut(BLOCK))
    {
        let mut acc = [0.0f32; BLOCK];
        let (w_head, w_tail) = wb.split_at(head.len() * BLOCK);
        for (x, wseg) in [(head, w_head), (tail, w_tail)] {
            for (&xr, wr) in x.iter().zip(wseg.chunks_exact(BLOCK)) {
                for (a, &wv) in acc.iter_mut().zip(wr) {
                    *a += xr * wv;
                }
            }
        }
        ob.copy_from_slice(&acc);
    }
}

/// [`gemv_blocks`] with AVX2/FMA: a struct rather than a closure because pulp needs the body
/// inlined into its `#[target_feature]` function (`#[inline(always)]` on `call`).
#[cfg(target_arch = "x86_64")]
struct GemvV3<'a> {
    v3: pulp::x86::V3,
    head: &'a [f32],
    tail: &'a [f32],
    w: &'a [f32],
    out: &'a mut [f32],
}

#[cfg(target_arch = "x86_64")]
impl pulp::NullaryFnOnce for GemvV3<'_> {
    type Output = ();

    #[inline(always)]
    fn call(self) {
        use pulp::f32x8;
        let Self {
            v3,
            head,
            tail,
            w,
            out,
        } = self;
        let rows = head.len() + tail.len();
        let (w_rows, _) = pulp::as_arrays::<BLOCK, f32>(w);
        let (out_blocks, _) = pulp::as_arrays_mut::<BLOCK, f32>(out);
        for (wb, ob) in w_rows.chunks_exact(rows).zip(out_blocks) {
            let mut acc = [v3.splat_f32x8(0.0); BLOCK / 8];
            let (w_head, w_tail) = wb.split_at(head.len());
            for (x, wseg) in [(head, w_head), (tail, w_tail)] {
                for (&xr, wr) in x.iter().zip(wseg) {
                    let xv = v3.splat_f32x8(xr);
                    let (wv, _) = pulp::as_arrays::<8, f32>(wr);
                    for (a, &v) in acc.iter_mut().zip(wv) {
                        *a = v3.mul_add_f32x8(xv, pulp::cast::<[f32; 8], f32x8>(v), *a);
                    }
                }
            }
            let (o8, _) = pulp::as_arrays_mut::<8, f32>(ob);
            for (o, a) in o8.iter_mut().zip(acc) {
                *o = pulp::cast::<f32x8, [f32; 8]>(a);
            }
        }
    }
}

/// ICD-Net's weights prepared for [`FastForward::forward`] (FC1 packed for the GEMV, the
/// velocity head collapsed, the rest as host vectors).
#[derive(Debug, Clone)]
pub struct FastForward {
    samples: usize,
    /// Channels of one input window (6 paper, 9 body).
    input_channels: usize,
    /// Inputs of one conv output (6, or 12 with the body formulation's gravity in the convs).
    conv_inputs: usize,
    /// Channels of the raw window FC1 sees (6, or 9 with gravity in FC1's raw rows).
    raw_channels: usize,
    conv_channels: usize,
    fc1: usize,
    fc2: usize,
    dt: f64,
    leaky_slope: f32,
    log_var_min: f32,
    log_var_max: f32,
    layer_norm_eps: f64,
    /// `[2, conv_inputs, C]` and `[2, C]`.
    conv_w: Vec<f32>,
    conv_b: Vec<f32>,
    /// FC1's two row blocks stacked (`[2·C·T/2 + raw·T, fc1]`: conv features then raw window),
    /// packed; and FC1's bias `[fc1]`.
    fc1_w: Fc1Gemv,
    fc1_b: Vec<f32>,
    ln_gamma: Vec<f32>,
    ln_beta: Vec<f32>,
    /// `[fc1, fc2]`, `[fc2]`.
    fc2_w: Vec<f32>,
    fc2_b: Vec<f32>,
    /// The velocity head summed over the `T/2` steps: `[fc2, 3]` and `[3]`, in f64.
    vel_sum_w: Vec<f64>,
    vel_sum_b: [f64; 3],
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
        let steps = samples / 2;
        let [_, conv_inputs, c] = net.conv_weight.val().dims();
        let input_channels = net.input_channels();
        let raw_channels = if net.gravity_in_raw() {
            input_channels
        } else {
            IMU_CHANNELS
        };
        let [_, fc1] = net.fc1_conv.weight.val().dims();
        let [_, fc2] = net.fc2.weight.val().dims();
        let mut fc1_rows = host(net.fc1_conv.weight.val());
        fc1_rows.extend(host(net.fc1_raw.weight.val()));
        let rows = fc1_rows.len() / fc1;
        let vel_w = host(net.velocity_head.weight.val()); // [fc2, 3·T/2], column 3·i + k
        let vel_b = host_or_zeros(net.velocity_head.bias.as_ref().map(|b| b.val()), 3 * steps);
        let mut vel_sum_w = vec![0.0f64; 3 * fc2];
        for (sum, row) in vel_sum_w
            .chunks_exact_mut(3)
            .zip(vel_w.chunks_exact(3 * steps))
        {
            for step in row.chunks_exact(3) {
                for k in 0..3 {
                    sum[k] += step[k] as f64;
                }
            }
        }
        let mut vel_sum_b = [0.0f64; 3];
        for step in vel_b.chunks_exact(3) {
            for k in 0..3 {
                vel_sum_b[k] += step[k] as f64;
            }
        }
        Self {
            samples,
            input_channels,
            conv_inputs,
            raw_channels,
            conv_channels: c,
            fc1,
            fc2,
            dt: net.dt(),
            leaky_slope: net.leaky_slope() as f32,
            log_var_min: net.log_var_range().0 as f32,
            log_var_max: net.log_var_range().1 as f32,
            // The module's LayerNorm is built by `LayerNormConfig::new(fc1)` (model.rs), whose
            // epsilon is not stored in the weights.
            layer_norm_eps: LayerNormConfig::new(fc1).epsilon,
            conv_w: host(net.conv_weight.val()),
            conv_b: host(net.conv_bias.val()),
            fc1_w: Fc1Gemv::new(&fc1_rows, rows, fc1),
            fc1_b: host_or_zeros(net.fc1_conv.bias.as_ref().map(|b| b.val()), fc1),
            ln_gamma: host(net.norm.gamma.val()),
            ln_beta: host_or_zeros(net.norm.beta.as_ref().map(|b| b.val()), fc1),
            fc2_w: host(net.fc2.weight.val()),
            fc2_b: host_or_zeros(net.fc2.bias.as_ref().map(|b| b.val()), fc2),
            vel_sum_w,
            vel_sum_b,
            lv_w: host(net.log_var_head.weight.val()),
            lv_b: host_or_zeros(net.log_var_head.bias.as_ref().map(|b| b.val()), 3),
        }
    }

    /// Samples per window `T`.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Channels of one input window (6 paper, 9 body).
    pub fn input_channels(&self) -> usize {
        self.input_channels
    }

    /// Forward pass (no dropout) of one **normalised** window `x` (`C × T`, channel-major,
    /// `C` = [`input_channels`](Self::input_channels)). Returns the displacement \[m\] and the
    /// clamped log-variance [log m²].
    ///
    /// # Panics
    /// If `x.len() != C·T` (the predictor checks lengths before calling).
    pub fn forward(&self, x: &[f32]) -> ([f32; 3], [f32; 3]) {
        self.forward_with(x, self.fc1_w.default_schedule())
    }

    /// The schedule [`forward`](Self::forward) runs FC1 with.
    pub fn fc1_schedule(&self) -> Fc1Schedule {
        self.fc1_w.default_schedule()
    }

    /// As [`forward`](Self::forward) with FC1 run on the given schedule (the thread split does
    /// not change the result; tests and the benchmark compare schedules).
    ///
    /// # Panics
    /// If `x.len() != C·T`.
    pub fn forward_with(&self, x: &[f32], fc1: Fc1Schedule) -> ([f32; 3], [f32; 3]) {
        let t = self.samples;
        assert_eq!(x.len(), self.input_channels * t, "window length");
        let steps = t / 2;
        let c = self.conv_channels;
        let slope = self.leaky_slope;
        let leaky = |v: f32| if v >= 0.0 { v } else { slope * v };

        // Conv branches (kernel 2, stride 2), features in FC1's [branch, step, channel] order.
        // With the body formulation's gravity in the convolutions, both branches also see the
        // gravity channels 6–8 as taps 6..12 (model docs of `IcdNet::conv_weight`).
        let ni = self.conv_inputs;
        let mut conv = vec![0.0f32; 2 * steps * c];
        let mut taps = [0.0f32; 12];
        for br in 0..2 {
            let w = &self.conv_w[br * ni * c..(br + 1) * ni * c]; // [ni (i·2 + k), C]
            let b = &self.conv_b[br * c..(br + 1) * c];
            let ch = |i: usize| &x[i * t..(i + 1) * t];
            let channels: [usize; 6] = [3 * br, 3 * br + 1, 3 * br + 2, 6, 7, 8];
            for s in 0..steps {
                for (q, &chn) in channels[..ni / 2].iter().enumerate() {
                    let v = ch(chn);
                    taps[2 * q] = v[2 * s];
                    taps[2 * q + 1] = v[2 * s + 1];
                }
                let out = &mut conv[(br * steps + s) * c..(br * steps + s + 1) * c];
                for (o, y) in out.iter_mut().enumerate() {
                    let mut acc = b[o];
                    for (q, &tap) in taps[..ni].iter().enumerate() {
                        acc += tap * w[q * c + o];
                    }
                    *y = leaky(acc);
                }
            }
        }

        // FC1 on [conv; raw window] (module docs: packed GEMV, two threads).
        let mut z = self
            .fc1_w
            .product_with(&conv, &x[..self.raw_channels * t], fc1);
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
        let mut lv = self.lv_b.clone();
        accumulate_rows(&mut lv, &h, &self.lv_w, 3);

        // d = Σ_i v_i·Δt (paper eq. 6) with the head summed over i beforehand (module docs).
        let disp = std::array::from_fn(|k| {
            let hw: f64 = h
                .iter()
                .zip(self.vel_sum_w.chunks_exact(3))
                .map(|(&hj, w)| hj as f64 * w[k])
                .sum();
            ((self.vel_sum_b[k] + hw) * self.dt) as f32
        });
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
