//! Order statistics shared by every crate: [`median`] and [`percentile`] of a sample.
//!
//! One rule for every caller:
//! * the sample is sorted in place with [`f64::total_cmp`], so NaN and infinities sort last
//!   (a NaN sample value is ranked, not rejected; callers that must reject it check first);
//! * an empty sample has no median or percentile: both return `None`, and the caller states
//!   what an empty sample means for it (an error, NaN in a report, 0 for a timing summary);
//! * the median of an even count is the mean of the two middle values (numpy's convention);
//! * the `q`-percentile is the element of rank `round((n − 1) q)` (0-based) of the sorted
//!   sample: the nearest rank on numpy's linear-interpolation grid, so `q = 0` is the minimum,
//!   `q = 1` the maximum and `q = 0.5` a middle element.
//!
//! It owns only these two statistics; it must not interpolate, weight or filter samples.

/// Sorts `v` with [`f64::total_cmp`] (NaN last).
fn sort(v: &mut [f64]) {
    v.sort_by(f64::total_cmp);
}

/// The median of `v` (mean of the two middle values for an even count), sorting `v` in place;
/// `None` for an empty slice.
pub fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    sort(v);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// The `q`-percentile (`q` in \[0, 1\]) of `v`: the element of 0-based rank `round((n − 1) q)`
/// after sorting `v` in place (clamped to the last element for `q > 1`); `None` for an empty
/// slice.
pub fn percentile(v: &mut [f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    sort(v);
    let idx = ((v.len() as f64 - 1.0) * q).round() as usize;
    Some(v[idx.min(v.len() - 1)])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_samples_have_no_statistics() {
        assert_eq!(median(&mut []), None);
        assert_eq!(percentile(&mut [], 0.5), None);
    }

    #[test]
    fn median_by_hand() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&mut [7.0]), Some(7.0));
        // NaN sorts last: of [1, NaN, 2, 3] the middle values are 2 and 3.
        assert_eq!(median(&mut [1.0, f64::NAN, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&mut [1.0, f64::NAN, 2.0, 3.0, 4.0]), Some(3.0));
    }

    #[test]
    fn percentile_ranks_by_hand() {
        // Ten values 1..=10: rank round(9 q).
        let v: Vec<f64> = (1..=10).map(f64::from).collect();
        let p = |q: f64| percentile(&mut v.clone(), q).unwrap();
        assert_eq!(p(0.0), 1.0);
        assert_eq!(p(1.0), 10.0);
        assert_eq!(p(0.5), 6.0); // round(4.5) = 5 (half away from zero)
        assert_eq!(p(0.9), 9.0); // round(8.1) = 8
        assert_eq!(p(0.99), 10.0); // round(8.91) = 9
        assert_eq!(p(2.0), 10.0); // clamped
        // Infinities and NaN sort last and are ranked.
        let mut w = [f64::INFINITY, 1.0, f64::NAN, 0.0];
        assert_eq!(percentile(&mut w, 0.0), Some(0.0));
        assert!(percentile(&mut w, 1.0).unwrap().is_nan());
        assert_eq!(percentile(&mut w, 0.67), Some(f64::INFINITY));
    }
}
