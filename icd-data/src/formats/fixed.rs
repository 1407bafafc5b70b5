//! Fixed-precision decimal output for the writers' row loops, byte-identical to `{:.P}`.
//!
//! Why it exists: writing a simulated dataset formats ~30 M numbers, and `core::fmt`'s
//! exact-precision float path (Grisu with a Dragon fallback) was the largest CPU cost of
//! `synth`'s writing (measured with `perf` on `examples/bench_synth.rs`).
//!
//! How it stays identical: for `s = fl(|x| · 10^P)` (10^P is exact, so `s` carries one rounding
//! error of at most half an ulp), the exact `|x| · 10^P` rounds to the same integer as `s`
//! unless a half-integer lies within that error of `s`. When `s` is farther than one ulp from
//! the nearest half-integer, `round(s)` is therefore the correctly rounded value that `{:.P}`
//! prints; the digits are then written from that integer. Everything else — values within an
//! ulp of a tie, scaled values of 2^51 and more (where an ulp approaches 1/2), NaN and
//! infinities — goes to `core::fmt`, so the output never differs, only the speed.
//! `{:.P}` prints the sign of every negative value, including `-0.0` and values that round to
//! zero (`-0.000000`), and so does this.

use std::fmt::Write as _;

/// 10^P as `f64` (exact) and `u64`, for P = 0..=9.
const POW10_F64: [f64; 10] = [1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9];
const POW10_U64: [u64; 10] = [
    1,
    10,
    100,
    1_000,
    10_000,
    100_000,
    1_000_000,
    10_000_000,
    100_000_000,
    1_000_000_000,
];

/// Scaled values from here on go to `core::fmt`: 2^51, below which one ulp is at most 1/4,
/// far from the 1/2 that separates two candidate roundings.
const FAST_LIMIT: f64 = 2_251_799_813_685_248.0;

/// Appends `x` with `precision` decimals, exactly as `write!(out, "{x:.precision$}")` does.
pub(crate) fn push_fixed(out: &mut String, x: f64, precision: usize) {
    if !push_fixed_fast(out, x, precision) {
        let _ = write!(out, "{x:.precision$}");
    }
}

/// The fast path of [`push_fixed`]: appends and returns `true`, or appends nothing and returns
/// `false` when `core::fmt` must decide.
fn push_fixed_fast(out: &mut String, x: f64, precision: usize) -> bool {
    let (Some(&scale), Some(&divisor)) = (POW10_F64.get(precision), POW10_U64.get(precision))
    else {
        return false;
    };
    let scaled = x.abs() * scale;
    // `scaled < FAST_LIMIT` is false for NaN and infinities too, which go to `core::fmt`.
    // `scaled * EPSILON` bounds one ulp of `scaled`, twice its rounding error.
    let decided = scaled < FAST_LIMIT && (scaled.fract() - 0.5).abs() > scaled * f64::EPSILON;
    if !decided {
        return false;
    }
    let r = scaled.round() as u64;
    if x.is_sign_negative() {
        out.push('-');
    }
    push_u64(out, r / divisor);
    if precision > 0 {
        out.push('.');
        let mut frac = r % divisor;
        let mut digits = [b'0'; 9];
        for d in digits[..precision].iter_mut().rev() {
            *d = b'0' + (frac % 10) as u8;
            frac /= 10;
        }
        out.extend(digits[..precision].iter().map(|&b| char::from(b)));
    }
    true
}

/// Appends `n` in decimal, as `write!(out, "{n}")` does.
pub(crate) fn push_u64(out: &mut String, mut n: u64) {
    let mut digits = [0u8; 20];
    let mut i = digits.len();
    loop {
        i -= 1;
        digits[i] = b'0' + (n % 10) as u8;
        n /= 10;
        if n == 0 {
            break;
        }
    }
    out.extend(digits[i..].iter().map(|&b| char::from(b)));
}

/// Appends ` x₁ x₂ …\n`: each value preceded by one space, with its own precision.
pub(crate) fn push_fields(out: &mut String, fields: &[(f64, usize)]) {
    for &(x, precision) in fields {
        out.push(' ');
        push_fixed(out, x, precision);
    }
    out.push('\n');
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The precisions the writers use, and the extremes of the fast path.
    const PRECISIONS: [usize; 7] = [0, 1, 3, 5, 6, 7, 9];

    fn assert_same(x: f64, precision: usize) {
        let mut got = String::new();
        push_fixed(&mut got, x, precision);
        let want = format!("{x:.precision$}");
        assert_eq!(
            got,
            want,
            "x = {x:e} ({:#018x}), precision {precision}",
            x.to_bits()
        );
    }

    #[test]
    fn edge_cases_match_core_fmt() {
        let specials = [
            0.0,
            -0.0,
            0.0000005,
            -0.0000005,
            0.0000015,
            0.0000025,
            0.00000049999999999,
            1e-7,
            -1e-7,
            -4e-10,
            0.5,
            1.5,
            2.5,
            -2.5,
            0.125,
            0.375,
            0.1 + 0.2,
            1.0 - f64::EPSILON,
            123_456.789_012_5,
            9.999_999_5,
            9.999_999_95,
            99.999_999_999,
            1e9,
            1e15,
            2_251_799_813_685_247.0,
            2_251_799_813_685_248.0,
            1e16,
            1e300,
            -1e300,
            f64::MAX,
            f64::MIN,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            5e-324,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            1_403_636_579.758_56,
            -1_403_636_579.758_56,
        ];
        for x in specials {
            for p in PRECISIONS {
                assert_same(x, p);
            }
        }
        // Beyond the table: still identical (through core::fmt).
        assert_same(1.0 / 3.0, 12);
    }

    #[test]
    fn random_values_of_every_magnitude_match_core_fmt() {
        let mut rng = ChaCha8Rng::seed_from_u64(0xf1e1d);
        let mut fast = 0;
        for _ in 0..400_000 {
            let magnitude = 10f64.powf(rng.random_range(-12.0..13.0));
            let x = if rng.random_bool(0.5) {
                -magnitude
            } else {
                magnitude
            };
            let p = PRECISIONS[rng.random_range(0..PRECISIONS.len())];
            assert_same(x, p);
            fast += usize::from(push_fixed_fast(&mut String::new(), x, p));
        }
        // The comparison above is about the fast path: most of these values must take it
        // (those scaled beyond 2^51, about a fifth here, do not).
        assert!(
            fast > 250_000,
            "only {fast} of 400000 values took the fast path"
        );
        // Arbitrary bit patterns: every exponent, subnormals, NaNs.
        for _ in 0..200_000 {
            let x = f64::from_bits(rng.random::<u64>());
            assert_same(x, PRECISIONS[rng.random_range(0..PRECISIONS.len())]);
        }
    }

    #[test]
    fn values_next_to_decimal_ties_match_core_fmt() {
        // (n + 1/2) / 10^P and its neighbours a few ulps away: where rounding is decided by
        // the last bits, the case the fast path must hand over or get exactly right.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..100_000 {
            let p = PRECISIONS[rng.random_range(0..PRECISIONS.len())];
            let digits = rng.random_range(1..12);
            let n = rng.random_range(0..10u64.pow(digits));
            let tie = (n as f64 + 0.5) / 10f64.powi(p as i32);
            let mut x = tie;
            for _ in 0..4 {
                x = x.next_down();
            }
            for _ in 0..9 {
                assert_same(x, p);
                assert_same(-x, p);
                x = x.next_up();
            }
        }
    }

    #[test]
    fn integers_and_rows_match_core_fmt() {
        for n in [0, 1, 9, 10, 99, 100, 12_345, u64::MAX / 7, u64::MAX] {
            let mut got = String::new();
            push_u64(&mut got, n);
            assert_eq!(got, n.to_string());
        }
        let mut row = String::new();
        push_fields(&mut row, &[(1.5, 6), (-0.25, 7), (0.1, 9)]);
        assert_eq!(row, format!(" {:.6} {:.7} {:.9}\n", 1.5, -0.25, 0.1));
    }
}
