//! Micro-benchmark of FC1's forward and backward matrix products on flex, in the orientations
//! and layouts a training step could use, plus FC1's whole autodiff forward/backward in two
//! compositions (issue 3, session 3; results in BENCHMARKS.md).
//!
//! ```text
//! cargo build --release --workspace --example fc1_products
//! target/release/examples/fc1_products [--reps N] [--only blocked|linear|both]
//! RAYON_NUM_THREADS=1 target/release/examples/fc1_products
//! ```
//!
//! FC1 at the default size: batch B = 64, width N = 256, input rows K = 13000 (7000 conv
//! features + 6000 raw samples). Each product line prints the minimum and median over `reps`
//! calls and the GFLOP/s of the minimum (2·B·K·N flops per product; copies count 0 flops).
//! Variants are interleaved call by call so machine load hits them alike. Uses the same
//! allocator as the `icd-train` binary (jemalloc without decay), because allocation and page
//! faults are part of what these products cost in a training step.

use std::time::Instant;

#[global_allocator]
static ALLOCATOR: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

use burn::prelude::*;
use icd_model::BackendKind;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random(rng: &mut ChaCha8Rng, shape: [usize; 2], device: &Device) -> Tensor<2> {
    let n = shape[0] * shape[1];
    let v: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    Tensor::from_data(TensorData::new(v, shape), device)
}

/// A contiguous copy of `t` in its logical (row-major) order, made on the backend by an
/// elementwise op (flex writes elementwise results contiguously).
fn contiguous(t: Tensor<2>) -> Tensor<2> {
    t.mul_scalar(1.0)
}

/// dW [K, N] = xᵀ·g as a batch of K/Kb products `[Kb, B]·[B, N]`.
fn batched_dw(x: &Tensor<2>, g: &Tensor<2>, kb: usize) -> Tensor<2> {
    let [b, k] = x.dims();
    let n = g.dims()[1];
    let xb = x.clone().reshape([b, k / kb, kb]).permute([1, 2, 0]); // [nb, Kb, B] view
    xb.matmul(g.clone().unsqueeze_dim::<3>(0)).reshape([k, n])
}

fn batched_fwd(x: &Tensor<2>, w: &Tensor<2>, kb: usize) -> Tensor<2> {
    let [b, k] = x.dims();
    let n = w.dims()[1];
    let xb = x.clone().reshape([b, k / kb, kb]).permute([1, 0, 2]); // [nb, B, Kb]
    xb.matmul(w.clone().reshape([k / kb, kb, n]))
        .sum_dim(0)
        .reshape([b, n])
}

/// dx [B, K] = dz·Wᵀ in the blocked form: `[nb, B, N] × [nb, N, Kb]` then back to `[B, K]`.
fn batched_dx(g: &Tensor<2>, w: &Tensor<2>, kb: usize, back: bool) -> Tensor<2> {
    let [k, n] = w.dims();
    let b = g.dims()[0];
    let nb = k / kb;
    let gb = g
        .clone()
        .unsqueeze_dim::<3>(0)
        .expand([nb, b, n])
        .mul_scalar(1.0); // as the sum backward makes it
    let wbt = w.clone().reshape([nb, kb, n]).swap_dims(1, 2); // [nb, N, Kb] view
    let dxb = gb.matmul(wbt); // [nb, B, Kb]
    if back {
        dxb.swap_dims(0, 1).reshape([b, k])
    } else {
        dxb.reshape([nb * b, kb])
    }
}

/// FC1's product `x·W` as a batched product over row blocks of `r` rows, summed: Burn's matmul
/// backward then forms dW as the batched `[nb, r, B] × [nb, B, N]` products measured above.
fn blocked(x: Tensor<2>, w: Tensor<2>, r: usize) -> Tensor<2> {
    let [b, k] = x.dims();
    let n = w.dims()[1];
    let xb = x.reshape([b, k / r, r]).swap_dims(0, 1);
    let wb = w.reshape([k / r, r, n]);
    xb.matmul(wb).sum_dim(0).reshape([b, n])
}

type Case<'a> = (&'a str, f64, Box<dyn Fn() -> Tensor<2> + 'a>);

fn main() -> anyhow::Result<()> {
    let reps: usize = std::env::args()
        .skip_while(|a| a != "--reps")
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(15);
    let backend = BackendKind::default_compiled()?;
    let dev = backend.device()?;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (b, n) = (64usize, 256usize);
    let (k_conv, k_raw) = (7000usize, 6000usize);
    let k = k_conv + k_raw;

    let x = random(&mut rng, [b, k], &dev); // FC1 input [B, K]
    let xc = random(&mut rng, [b, k_conv], &dev); // conv block [B, 7000]
    let xr = random(&mut rng, [b, k_raw], &dev); // raw block [B, 6000]
    let w = random(&mut rng, [k, n], &dev); // weight [K, N]
    let wc = random(&mut rng, [k_conv, n], &dev);
    let wt = contiguous(w.clone().transpose()); // [N, K] contiguous
    let wct = contiguous(wc.clone().transpose()); // [N, 7000]
    let g = random(&mut rng, [b, n], &dev); // output gradient [B, N]
    let xt = contiguous(x.clone().transpose()); // [K, B] contiguous
    let gt = contiguous(g.clone().transpose()); // [N, B] contiguous
    let flops = |k: usize| 2.0 * (b * k * n) as f64;

    let cases: Vec<Case> = vec![
        // forward
        (
            "fwd  x·W            [64,13000]x[13000,256]",
            flops(k),
            Box::new(|| x.clone().matmul(w.clone())),
        ),
        (
            "fwd  Wᵀ·xᵀ views    -> [256,64]",
            flops(k),
            Box::new(|| w.clone().transpose().matmul(x.clone().transpose())),
        ),
        (
            "fwd  Wt·xᵀ (Wt contiguous [256,13000])",
            flops(k),
            Box::new(|| wt.clone().matmul(x.clone().transpose())),
        ),
        (
            "fwd  x·Wtᵀ (Wt contiguous, view)",
            flops(k),
            Box::new(|| x.clone().matmul(wt.clone().transpose())),
        ),
        // weight gradient
        (
            "dW   xᵀ·g  view     -> [13000,256] (Burn)",
            flops(k),
            Box::new(|| x.clone().transpose().matmul(g.clone())),
        ),
        (
            "dW   xtc·g (xᵀ contiguous) -> [13000,256]",
            flops(k),
            Box::new(|| xt.clone().matmul(g.clone())),
        ),
        (
            "dW   xᵀ copy + xtc·g",
            flops(k),
            Box::new(|| contiguous(x.clone().transpose()).matmul(g.clone())),
        ),
        (
            "dWᵀ  gᵀ·x  view     -> [256,13000]",
            flops(k),
            Box::new(|| g.clone().transpose().matmul(x.clone())),
        ),
        (
            "dWᵀ  gtc·x (gᵀ contiguous)",
            flops(k),
            Box::new(|| gt.clone().matmul(x.clone())),
        ),
        (
            "dWᵀ  gᵀ·x then transpose copy -> [13000,256]",
            flops(k),
            Box::new(|| contiguous(g.clone().transpose().matmul(x.clone()).transpose())),
        ),
        (
            "dW   conv block xcᵀ·g [7000]",
            flops(k_conv),
            Box::new(|| xc.clone().transpose().matmul(g.clone())),
        ),
        (
            "dW   raw block  xrᵀ·g [6000]",
            flops(k_raw),
            Box::new(|| xr.clone().transpose().matmul(g.clone())),
        ),
        (
            "dWᵀ  conv block gᵀ·xc [7000]",
            flops(k_conv),
            Box::new(|| g.clone().transpose().matmul(xc.clone())),
        ),
        // input gradient (conv block only: the raw window needs none)
        (
            "dx   g·Wcᵀ view     [64,256]x[256,7000] (Burn)",
            flops(k_conv),
            Box::new(|| g.clone().matmul(wc.clone().transpose())),
        ),
        (
            "dx   g·Wct (Wcᵀ contiguous)",
            flops(k_conv),
            Box::new(|| g.clone().matmul(wct.clone())),
        ),
        (
            "dx   Wcᵀ copy + g·Wct",
            flops(k_conv),
            Box::new(|| g.clone().matmul(contiguous(wc.clone().transpose()))),
        ),
        (
            "dxᵀ  Wc·gᵀ view     -> [7000,64]",
            flops(k_conv),
            Box::new(|| wc.clone().matmul(g.clone().transpose())),
        ),
        (
            "dxᵀ  Wc·gtc (gᵀ contiguous)",
            flops(k_conv),
            Box::new(|| wc.clone().matmul(gt.clone())),
        ),
        (
            "dWᵀ  raw block  gᵀ·xr [6000]",
            flops(k_raw),
            Box::new(|| g.clone().transpose().matmul(xr.clone())),
        ),
        (
            "dWᵀ  conv block, then tiled transpose -> [7000,256]",
            flops(k_conv),
            Box::new(|| {
                g.clone()
                    .transpose()
                    .matmul(xc.clone())
                    .transpose()
                    .reshape([k_conv * n])
                    .reshape([k_conv, n])
            }),
        ),
        (
            "dxᵀ  Wc·gᵀ, then tiled transpose -> [64,7000]",
            flops(k_conv),
            Box::new(|| {
                wc.clone()
                    .matmul(g.clone().transpose())
                    .transpose()
                    .reshape([b * k_conv])
                    .reshape([b, k_conv])
            }),
        ),
        (
            "copy Wᵀ tiled (reshape) [256,13000]",
            0.0,
            Box::new(|| w.clone().transpose().reshape([k * n]).reshape([n, k])),
        ),
        (
            "mul  [64,7000] strided view × contiguous",
            0.0,
            Box::new(|| wc.clone().matmul(g.clone().transpose()).transpose() * xc.clone()),
        ),
        (
            "mul  [64,7000] contiguous × contiguous",
            0.0,
            Box::new(|| xc.clone() * xc.clone()),
        ),
        (
            "copy Wᵀ elementwise (mul_scalar) [256,13000]",
            0.0,
            Box::new(|| contiguous(w.clone().transpose())),
        ),
        (
            "dW   batched xᵀ·g, Kb = 250  [28,250,64]x[64,256]",
            flops(k_conv),
            Box::new(|| batched_dw(&xc, &g, 250)),
        ),
        (
            "dW   batched xᵀ·g, Kb = 500",
            flops(k_conv),
            Box::new(|| batched_dw(&xc, &g, 500)),
        ),
        (
            "dW   batched xᵀ·g, Kb = 1000",
            flops(k_conv),
            Box::new(|| batched_dw(&xc, &g, 1000)),
        ),
        (
            "dW   batched xᵀ·g, Kb = 1750",
            flops(k_conv),
            Box::new(|| batched_dw(&xc, &g, 1750)),
        ),
        (
            "fwd  batched x·W, Kb = 500, sum over blocks",
            flops(k_conv),
            Box::new(|| batched_fwd(&xc, &wc, 500)),
        ),
        (
            "fwd  conv block x·W [7000]",
            flops(k_conv),
            Box::new(|| xc.clone().matmul(wc.clone())),
        ),
        (
            "dx   batched dz·Wbᵀ, Kb = 500 [14,64,256]x[14,256,500]view",
            flops(k_conv),
            Box::new(|| batched_dx(&g, &wc, 500, false)),
        ),
        (
            "dx   batched, then permute+reshape copy -> [64,7000]",
            flops(k_conv),
            Box::new(|| batched_dx(&g, &wc, 500, true)),
        ),
        (
            "copy W (contiguous -> contiguous)",
            0.0,
            Box::new(|| contiguous(w.clone())),
        ),
    ];

    // FC1 forward + backward on the autodiff device, both compositions, gradients read out
    // (as the optimizer does): the whole cost of each FC1 path in a training step.
    let ad = dev.clone().autodiff();
    let on_ad = |t: &Tensor<2>| Tensor::<2>::from_data(t.to_data(), &ad);
    let (adx, adr, adw, adwr, adg) = (
        on_ad(&xc),
        on_ad(&xr),
        on_ad(&wc),
        on_ad(&w.clone().slice([0..k_raw, 0..n])),
        on_ad(&g),
    );
    let bias = Tensor::<1>::from_data(TensorData::new(vec![0.1f32; n], [n]), &ad);
    let step = move |blocked_fc1: bool| {
        let x = adx.clone().require_grad();
        let wc = adw.clone().require_grad();
        let wr = adwr.clone().require_grad();
        let b = bias.clone().require_grad();
        let z = if blocked_fc1 {
            blocked(x.clone(), wc.clone(), 500)
                + blocked(adr.clone(), wr.clone(), 500)
                + b.clone().reshape([1, n])
        } else {
            burn::tensor::module::linear(x.clone(), wc.clone(), Some(b.clone()))
                + burn::tensor::module::linear(adr.clone(), wr.clone(), None)
        };
        let loss = (z * adg.clone()).sum();
        let _ = loss.to_data();
        let t1 = Instant::now();
        let grads = loss.backward();
        let t2 = Instant::now();
        let gx = x.grad(&grads).map(|t| t.into_data());
        let gw = wc.grad(&grads).map(|t| t.into_data());
        let gr = wr.grad(&grads).map(|t| t.into_data());
        let gb = b.grad(&grads).map(|t| t.into_data());
        drop((gx, gw, gr, gb));
        (t1, t2)
    };
    // `--only blocked|linear`: run just that FC1 path (for `perf record`).
    let only: Option<String> = std::env::args().skip_while(|a| a != "--only").nth(1);
    let mut ad_times = vec![[Vec::new(), Vec::new(), Vec::new(), Vec::new()]; 2];
    for _ in 0..reps {
        for (i, t) in ad_times.iter_mut().enumerate() {
            match only.as_deref() {
                Some("blocked") if i != 0 => continue,
                Some("linear") if i != 1 => continue,
                _ => {}
            }
            let t0 = Instant::now();
            let (t1, t2) = step(i == 0);
            let t3 = Instant::now();
            t[0].push((t1 - t0).as_secs_f64());
            t[1].push((t2 - t1).as_secs_f64());
            t[2].push((t3 - t2).as_secs_f64());
            t[3].push((t3 - t0).as_secs_f64());
        }
    }
    for (name, t) in ["autodiff FC1, blocked", "autodiff FC1, Burn linear"]
        .iter()
        .zip(ad_times.iter_mut())
    {
        if t[0].is_empty() {
            continue;
        }
        let med = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            (v[0] * 1e3, v[v.len() / 2] * 1e3)
        };
        let (f, b, r, all) = (
            med(&mut t[0]),
            med(&mut t[1]),
            med(&mut t[2]),
            med(&mut t[3]),
        );
        println!(
            "{name}: min/median ms  forward {:.2}/{:.2}  backward {:.2}/{:.2}  grad readout {:.2}/{:.2}  total {:.2}/{:.2}",
            f.0, f.1, b.0, b.1, r.0, r.1, all.0, all.1
        );
    }

    if only.is_some() {
        return Ok(());
    }
    for (_, _, f) in &cases {
        let _ = f();
    }
    let mut times = vec![Vec::with_capacity(reps); cases.len()];
    for _ in 0..reps {
        for ((_, _, f), t) in cases.iter().zip(times.iter_mut()) {
            let t0 = Instant::now();
            let out = f();
            t.push(t0.elapsed().as_secs_f64());
            drop(out);
        }
    }
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "unset".into());
    println!(
        "fc1_products on {}: B = {b}, N = {n}, K = {k}; {reps} interleaved reps; RAYON_NUM_THREADS {threads}",
        backend.name()
    );
    println!("| product | min ms | median ms | GFLOP/s (min) |\n|---|---|---|---|");
    for ((name, fl, _), t) in cases.iter().zip(times.iter_mut()) {
        t.sort_by(f64::total_cmp);
        let (min, med) = (t[0], t[t.len() / 2]);
        let gf = if *fl > 0.0 {
            format!("{:.0}", fl / min / 1e9)
        } else {
            "—".into()
        };
        println!("| {name} | {:.2} | {:.2} | {gf} |", min * 1e3, med * 1e3);
    }
    Ok(())
}
