//! How correlated the network's errors are between overlapping windows: the autocorrelation
//! of normalised window errors along a stride grid, and the variance inflation of treating
//! overlapping measurements as independent.
//!
//! Conventions:
//! * A **series** is one contiguous range of windows on one grid (window `t` ends `t` strides
//!   after window 0), one normalised error `z = e / σ` per axis and window. Lags are counted in
//!   strides and taken **within** a series only: two series (two validation ranges, two
//!   sequences) never form a pair.
//! * `ρ(k) = c(k) / c(0)` per axis, pooled over series: `c(k)` is the sum of the products
//!   `z̃_t z̃_{t+k}` over every pair of every series divided by the number of pairs, `c(0)` the
//!   sum of squares `z̃_t²` divided by the number of windows, where `z̃` is `z` minus its
//!   series' mean ([`Centre::PerRange`]) or `z` itself ([`Centre::None`]: the errors are taken
//!   to have mean zero). Dividing by the pair count rather than the window count keeps short
//!   series from shrinking long lags by `(n − k) / n`. Removing each series' own mean biases
//!   `ρ(k)` by about `−F / n` for series of `n` windows (the variance of the mean), which is
//!   large for the few-second validation ranges; the uncentred estimate carries any real bias
//!   of the errors into `ρ` instead. `pooled` sums the products and squares of the three axes.
//! * **Variance inflation** of `K` consecutive measurements (one window length at the stride,
//!   `K = round(window / stride)`): `F = 1 + 2 Σ_{k=1}^{K−1} (1 − k/K) ρ(k)`, the factor by
//!   which the variance of their mean exceeds `σ²/K`, the value it would have if they were
//!   independent ([`variance_inflation`]).

use crate::error::{ExpError, Result};
use nalgebra::Vector3;

/// What is subtracted from `z` before the products are formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Centre {
    /// Each series' own mean, per axis.
    PerRange,
    /// Nothing: the errors are assumed to have mean zero.
    None,
}

/// `ρ` at one lag: per axis and pooled over the axes; `None` when no series is long enough
/// for a pair at that lag (or the errors have no variance).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LagCorrelation {
    /// Lag in strides.
    pub lag: usize,
    pub rho: [Option<f64>; 3],
    pub pooled: Option<f64>,
    /// Window pairs at this lag (per axis).
    pub pairs: usize,
}

/// Mean, standard deviation and RMS of `z` over every window of every series, per axis and
/// pooled over the axes (index 3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Moments {
    pub mean: [f64; 4],
    pub std: [f64; 4],
    pub rms: [f64; 4],
    pub windows: usize,
}

/// `ρ(k)` for `k = 1..=max_lag` over `series` ([module docs](self)).
pub fn autocorrelation(
    series: &[Vec<Vector3<f64>>],
    max_lag: usize,
    centre: Centre,
) -> Result<Vec<LagCorrelation>> {
    let windows: usize = series.iter().map(Vec::len).sum();
    if windows == 0 {
        return Err(ExpError::Input("no windows to correlate".into()));
    }
    let centred: Vec<Vec<Vector3<f64>>> = series
        .iter()
        .filter(|s| !s.is_empty())
        .map(|s| {
            let m = match centre {
                Centre::PerRange => s.iter().sum::<Vector3<f64>>() / s.len() as f64,
                Centre::None => Vector3::zeros(),
            };
            s.iter().map(|z| z - m).collect()
        })
        .collect();
    let squares: Vector3<f64> = centred.iter().flatten().map(|z| z.component_mul(z)).sum();
    let c0 = squares / windows as f64;
    let c0_pooled = squares.sum() / (3 * windows) as f64;
    Ok((1..=max_lag)
        .map(|lag| {
            let mut products = Vector3::zeros();
            let mut pairs = 0;
            for s in &centred {
                for t in lag..s.len() {
                    products += s[t - lag].component_mul(&s[t]);
                    pairs += 1;
                }
            }
            let ratio = |c: f64, c0: f64| (pairs > 0 && c0 > 0.0).then(|| c / c0);
            let ck = products / pairs.max(1) as f64;
            LagCorrelation {
                lag,
                rho: std::array::from_fn(|a| ratio(ck[a], c0[a])),
                pooled: ratio(products.sum() / (3 * pairs.max(1)) as f64, c0_pooled),
                pairs,
            }
        })
        .collect())
}

/// [`Moments`] of `z` over every window of `series`.
pub fn moments(series: &[Vec<Vector3<f64>>]) -> Result<Moments> {
    let all: Vec<&Vector3<f64>> = series.iter().flatten().collect();
    let n = all.len();
    if n == 0 {
        return Err(ExpError::Input("no windows".into()));
    }
    let stats = |values: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = values.collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        let ms = v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64;
        (m, (ms - m * m).max(0.0).sqrt(), ms.sqrt())
    };
    let mut out = Moments {
        mean: [0.0; 4],
        std: [0.0; 4],
        rms: [0.0; 4],
        windows: n,
    };
    for a in 0..4 {
        let (m, s, r) = if a < 3 {
            stats(&mut all.iter().map(|z| z[a]))
        } else {
            stats(&mut all.iter().flat_map(|z| z.iter().copied()))
        };
        (out.mean[a], out.std[a], out.rms[a]) = (m, s, r);
    }
    Ok(out)
}

/// `F = 1 + 2 Σ_{k=1}^{K−1} (1 − k/K) ρ(k)` from `rho[k − 1] = ρ(k)`; `None` when a needed
/// lag is missing. `K = 1` gives 1 (a single measurement).
pub fn variance_inflation(rho: &[Option<f64>], k_window: usize) -> Option<f64> {
    if k_window == 0 {
        return None;
    }
    let mut f = 1.0;
    for k in 1..k_window {
        let r = (*rho.get(k - 1)?)?;
        f += 2.0 * (1.0 - k as f64 / k_window as f64) * r;
    }
    Some(f)
}

/// [`variance_inflation`] for each axis and pooled (index 3) from [`autocorrelation`]'s lags.
pub fn variance_inflations(lags: &[LagCorrelation], k_window: usize) -> [Option<f64>; 4] {
    std::array::from_fn(|a| {
        let rho: Vec<Option<f64>> = lags
            .iter()
            .map(|l| if a < 3 { l.rho[a] } else { l.pooled })
            .collect();
        variance_inflation(&rho, k_window)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic generator (SplitMix64) and Box–Muller normals, so the test needs
    /// no random-number crate.
    struct Normal(u64);
    impl Normal {
        fn uniform(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }
        fn sample(&mut self) -> f64 {
            let (u, v) = (self.uniform(), self.uniform());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        }
    }

    /// Window errors that are sums over the window of i.i.d. per-stride increments: a 1-s
    /// window at a 0.1-s stride holds `K = 10` increments and shares `10 − k` of them with the
    /// window `k` strides later, so `ρ(k) = 1 − k/10` for `k ≤ 10` and 0 beyond, exactly in
    /// expectation. Normalised by `√K` (unit variance). Each series has its own increments.
    fn overlapping_window_errors(
        rng: &mut Normal,
        series: usize,
        windows: usize,
        k: usize,
    ) -> Vec<Vec<Vector3<f64>>> {
        (0..series)
            .map(|_| {
                let inc: Vec<Vector3<f64>> = (0..windows + k - 1)
                    .map(|_| Vector3::new(rng.sample(), rng.sample(), rng.sample()))
                    .collect();
                (0..windows)
                    .map(|t| inc[t..t + k].iter().sum::<Vector3<f64>>() / (k as f64).sqrt())
                    .collect()
            })
            .collect()
    }

    #[test]
    fn recovers_the_triangular_autocorrelation_and_the_analytic_inflation() {
        let mut rng = Normal(7);
        let k_window = 10;
        let series = overlapping_window_errors(&mut rng, 40, 2500, k_window);
        // By hand: F = 1 + 2 Σ_{k=1}^{9} (1 − k/10)² = 1 + 2 · (9² + 8² + … + 1²) / 100
        // = 1 + 2 · 285 / 100 = 6.7.
        let exact: Vec<Option<f64>> = (1..=12)
            .map(|k| Some((1.0 - k as f64 / 10.0).max(0.0)))
            .collect();
        assert!((variance_inflation(&exact, k_window).unwrap() - 6.7).abs() < 1e-12);
        assert_eq!(variance_inflation(&[Some(0.0); 9], k_window), Some(1.0));
        assert_eq!(variance_inflation(&[Some(0.5); 8], k_window), None);
        for centre in [Centre::PerRange, Centre::None] {
            let lags = autocorrelation(&series, 12, centre).unwrap();
            assert_eq!(lags.len(), 12);
            for l in &lags {
                let truth = (1.0 - l.lag as f64 / 10.0).max(0.0);
                assert_eq!(l.pairs, 40 * (2500 - l.lag));
                for r in l.rho {
                    assert!((r.unwrap() - truth).abs() < 0.03, "{centre:?} {l:?}");
                }
                assert!(
                    (l.pooled.unwrap() - truth).abs() < 0.015,
                    "{centre:?} {l:?}"
                );
            }
            let f = variance_inflations(&lags, k_window);
            for (a, v) in f.iter().enumerate() {
                let tol = if a == 3 { 0.2 } else { 0.3 };
                assert!((v.unwrap() - 6.7).abs() < tol, "{centre:?} axis {a}: {v:?}");
            }
        }
        // F is what it claims to be: the variance of the mean of K consecutive measurements,
        // times K (σ² = 1), here over disjoint blocks of the simulated series.
        let means: Vec<f64> = series
            .iter()
            .flat_map(|s| {
                s.chunks_exact(k_window)
                    .map(|c| c.iter().map(|z| z.x).sum::<f64>() / k_window as f64)
            })
            .collect();
        let var = means.iter().map(|m| m * m).sum::<f64>() / means.len() as f64;
        assert!((var * k_window as f64 - 6.7).abs() < 0.4, "{}", var * 10.0);
        let m = moments(&series).unwrap();
        assert_eq!(m.windows, 100_000);
        for a in 0..4 {
            assert!(
                m.mean[a].abs() < 0.05 && (m.std[a] - 1.0).abs() < 0.03,
                "{m:?}"
            );
        }
    }

    #[test]
    fn independent_errors_have_no_correlation_and_unit_inflation() {
        let mut rng = Normal(11);
        let series = overlapping_window_errors(&mut rng, 20, 2000, 1);
        let lags = autocorrelation(&series, 10, Centre::PerRange).unwrap();
        for l in &lags {
            assert!(l.pooled.unwrap().abs() < 0.015, "{l:?}");
        }
        let f = variance_inflations(&lags, 10);
        assert!((f[3].unwrap() - 1.0).abs() < 0.15, "{f:?}");
    }

    /// Two series are never joined: pairs and means are per series.
    #[test]
    fn ranges_are_not_mixed() {
        let v = |x: f64| Vector3::new(x, x, x);
        // Each range alternates: within it, lag 1 always pairs opposite signs. Joined end to
        // end ([1, −1, 1, −1]) lag 1 would have 3 pairs and lag 2 two pairs of equal signs.
        let series = vec![vec![v(1.0), v(-1.0)], vec![v(1.0), v(-1.0)]];
        let lags = autocorrelation(&series, 2, Centre::None).unwrap();
        assert_eq!(lags[0].pairs, 2);
        assert_eq!(lags[0].pooled, Some(-1.0));
        assert_eq!(lags[1].pairs, 0, "no range holds a lag-2 pair");
        assert_eq!(lags[1].pooled, None);
        // Per-range means: a constant offset per range is removed range by range. Ranges at
        // +5 and −5 with the same alternating pattern: centred per range they are the
        // alternating pattern (ρ(1) = −1); centred on the pooled mean (0) they would be
        // dominated by the offsets and ρ(1) would be close to +1.
        let series = vec![
            vec![v(6.0), v(4.0), v(6.0), v(4.0)],
            vec![v(-4.0), v(-6.0), v(-4.0), v(-6.0)],
        ];
        let lags = autocorrelation(&series, 1, Centre::PerRange).unwrap();
        assert!((lags[0].pooled.unwrap() + 1.0).abs() < 1e-12, "{lags:?}");
        let raw = autocorrelation(&series, 1, Centre::None).unwrap();
        assert!(raw[0].pooled.unwrap() > 0.8, "{raw:?}");
        assert!(autocorrelation(&[], 1, Centre::None).is_err());
    }
}
