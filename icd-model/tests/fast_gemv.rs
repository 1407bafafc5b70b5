//! The single-window FC1 product ([`Fc1Gemv`]) against an f64 reference product, for every
//! schedule (one or two threads, AVX2/FMA or portable loops); the thread split must not change
//! a single bit, on any call.

use icd_model::fast::{BLOCK, Fc1Gemv, Fc1Schedule};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect()
}

const SCHEDULES: [Fc1Schedule; 4] = [
    Fc1Schedule {
        two_threads: false,
        simd: false,
    },
    Fc1Schedule {
        two_threads: false,
        simd: true,
    },
    Fc1Schedule {
        two_threads: true,
        simd: false,
    },
    Fc1Schedule {
        two_threads: true,
        simd: true,
    },
];

/// `rows × outputs` with the input split `head | tail` at `split`.
fn check(rows: usize, outputs: usize, split: usize, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let w = random(&mut rng, rows * outputs);
    let x = random(&mut rng, rows);
    let g = Fc1Gemv::new(&w, rows, outputs);
    assert_eq!((g.rows(), g.outputs()), (rows, outputs));
    let (head, tail) = x.split_at(split);
    let want: Vec<f64> = (0..outputs)
        .map(|j| {
            (0..rows)
                .map(|r| x[r] as f64 * w[r * outputs + j] as f64)
                .sum()
        })
        .collect();
    for s in SCHEDULES {
        let first = g.product_with(head, tail, s);
        assert_eq!(first.len(), outputs);
        for (j, (&got, &want)) in first.iter().zip(&want).enumerate() {
            // f32 accumulation over `rows` terms of size ≤ 1: error ≲ rows · 2⁻²⁴ in the worst
            // case, far less in practice; a wrong column or row would be off by O(1).
            let tol = 1e-6 * rows as f64;
            assert!(
                (got as f64 - want).abs() <= tol,
                "{rows}×{outputs} {s:?} column {j}: {got} vs {want}"
            );
        }
        // The other thread count with the same arithmetic, and repeated calls: same bits.
        let other = Fc1Schedule {
            two_threads: !s.two_threads,
            ..s
        };
        for _ in 0..3 {
            assert_eq!(
                g.product_with(head, tail, s),
                first,
                "{rows}×{outputs} {s:?}"
            );
            assert_eq!(
                g.product_with(head, tail, other),
                first,
                "{rows}×{outputs} {other:?}"
            );
        }
    }
    let default = g.product(head, tail);
    assert_eq!(default, g.product_with(head, tail, g.default_schedule()));
}

#[test]
fn gemv_matches_reference_and_every_schedule_gives_the_same_bits() {
    // Whole blocks, a partial last block, fewer outputs than one block, one output; inputs
    // split anywhere (FC1's conv features | raw window), including an empty part.
    check(300, 4 * BLOCK, 140, 1);
    check(257, 2 * BLOCK + 3, 0, 2);
    check(64, BLOCK - 1, 64, 3);
    check(33, 1, 10, 4);
    check(1, 5 * BLOCK, 1, 5);
}

#[test]
fn default_network_size_runs_on_two_threads_with_the_same_bits() {
    // FC1 of the default network at T = 1000: 13,000 × 256, split over two threads by default.
    let (rows, outputs) = (13_000, 256);
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let w = random(&mut rng, rows * outputs);
    let x = random(&mut rng, rows);
    let g = Fc1Gemv::new(&w, rows, outputs);
    // (`RAYON_NUM_THREADS=1` keeps it on one thread.)
    assert_eq!(
        g.default_schedule().two_threads,
        rayon::current_num_threads() >= 2
    );
    let (head, tail) = x.split_at(7000);
    let one = g.product_with(head, tail, SCHEDULES[1]);
    for _ in 0..10 {
        assert_eq!(g.product(head, tail), one);
    }
    // Spot-check columns in both halves against f64.
    for j in [0, 63, 64, 127, 128, 200, 255] {
        let want: f64 = (0..rows)
            .map(|r| x[r] as f64 * w[r * outputs + j] as f64)
            .sum();
        assert!(
            (one[j] as f64 - want).abs() < 1e-3,
            "column {j}: {} vs {want}",
            one[j]
        );
    }
}

#[test]
fn fast_forward_gives_the_same_bits_on_one_or_two_threads() {
    use burn::prelude::*;
    use icd_model::{FastForward, IcdNetConfig};
    // The default network at T = 1000 (FC1 split over two threads by default).
    let net = IcdNetConfig::new(1000).init(&Device::flex(), 7).unwrap();
    let fast = FastForward::new(&net);
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let x: Vec<f32> = (0..6000).map(|_| rng.random_range(-3.0f32..3.0)).collect();
    let simd = fast.fc1_schedule().simd;
    let on = |two_threads| Fc1Schedule { two_threads, simd };
    let one = fast.forward_with(&x, on(false));
    for _ in 0..5 {
        assert_eq!(fast.forward_with(&x, on(true)), one);
        assert_eq!(fast.forward(&x), one);
    }
}
