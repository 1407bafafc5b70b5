//! Absolute pose error (translation part), computed exactly as `evo_ape tum REF EST [-a] [-s]`
//! (evo 1.38.1, `pose_relation = translation_part`, `sync_method = nearest_time`).
//!
//! The rules, from evo's `core/sync.py`, `core/geometry.py`, `core/trajectory.py` and
//! `core/metrics.py`:
//!
//! * **Association.** The trajectory with fewer poses is "short" (on equal counts the estimate
//!   is). Every short stamp is matched to the nearest stamp of the long trajectory after the
//!   offset is applied to the long side (`t_est + offset` when the estimate is long,
//!   `t_ref − offset` when the reference is long); the pair is kept when `|Δt| ≤ max_diff`.
//!   When the offset long stamps are sorted evo uses a binary search: short stamps outside
//!   `[first − max_diff, last + max_diff]` are skipped, an exact tie between the neighbours
//!   below and above goes to the one below, and among duplicated long stamps the last one is
//!   taken (it is the neighbour just below the insertion point). When they are not sorted, it
//!   uses a linear `argmin` of `|Δt|`, where the first minimum in file order wins. Long
//!   indices may repeat; unmatched short poses are dropped; pairs stay in short order.
//!   The arithmetic below is the same floating-point expression evo evaluates, so borderline
//!   cases (a stamp exactly 10 ms away) fall on the same side.
//! * **Alignment.** Umeyama on positions only (x = estimate, y = reference, optionally the
//!   first `n` pairs). `-a`: `p ← R p + t`; `-a -s`: `p ← c R p + t`; `-s` alone: Umeyama
//!   with scale is solved but only `p ← c p` is applied.
//! * **Error and statistics.** `e_i = ‖p_est,i − p_ref,i‖`; rmse, mean, median (mean of the
//!   two middle values for an even count), population std (ddof 0), min, max, sse.

use crate::error::{ExpError, Result};
use icd_data::PoseSample;
use nalgebra::Vector3;
use serde::Serialize;
use std::fmt::Write as _;

/// evo's default `--t_max_diff` \[s\].
pub const DEFAULT_MAX_DIFF_S: f64 = 0.01;

/// Index pairs of associated poses, in the order of the short trajectory.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Association {
    pub ref_indices: Vec<usize>,
    pub est_indices: Vec<usize>,
    /// True when the estimate was the short side (fewer poses, or equal counts).
    pub est_is_short: bool,
    /// True when evo's linear search was used because the long side's stamps are not sorted.
    pub linear_search: bool,
}

impl Association {
    pub fn len(&self) -> usize {
        self.ref_indices.len()
    }
    pub fn is_empty(&self) -> bool {
        self.ref_indices.is_empty()
    }
}

/// evo's `matching_time_indices(stamps_1 = short, stamps_2 = long, max_diff, offset_2)`.
/// Returns (short indices, long indices, linear search used).
pub fn matching_time_indices(
    short: &[f64],
    long: &[f64],
    max_diff: f64,
    offset_long: f64,
) -> (Vec<usize>, Vec<usize>, bool) {
    let long: Vec<f64> = long.iter().map(|t| t + offset_long).collect();
    let (mut idx_short, mut idx_long) = (Vec::new(), Vec::new());
    if long.is_empty() {
        return (idx_short, idx_long, false);
    }
    let sorted = long.windows(2).all(|w| w[1] - w[0] >= 0.0);
    if !sorted {
        for (i, &s) in short.iter().enumerate() {
            // argmin: the first index of the smallest |Δt|.
            let mut best = 0;
            let mut best_d = (long[0] - s).abs();
            for (j, &l) in long.iter().enumerate().skip(1) {
                let d = (l - s).abs();
                if d < best_d {
                    best = j;
                    best_d = d;
                }
            }
            if best_d <= max_diff {
                idx_short.push(i);
                idx_long.push(best);
            }
        }
        return (idx_short, idx_long, true);
    }
    let last = long.len() - 1;
    for (i, &s) in short.iter().enumerate() {
        if s < long[0] - max_diff || s > long[last] + max_diff {
            continue;
        }
        // numpy searchsorted(side="right"): first index whose stamp is > s; clamped.
        let upper = long.partition_point(|&l| l <= s).min(last);
        let diff_ub = long[upper] - s;
        let diff_lb = if upper > 0 {
            s - long[upper - 1]
        } else {
            f64::INFINITY
        };
        let best = if diff_ub <= max_diff && diff_ub < diff_lb {
            upper
        } else if diff_lb <= max_diff && diff_lb <= diff_ub {
            upper - 1
        } else {
            continue;
        };
        idx_short.push(i);
        idx_long.push(best);
    }
    (idx_short, idx_long, false)
}

/// Associates reference and estimate poses as `evo_ape` does (`--t_max_diff`, `--t_offset`;
/// the offset is in the estimate's favour: `t_est + offset` is compared with `t_ref`).
pub fn associate(
    reference: &[PoseSample],
    estimate: &[PoseSample],
    max_diff_s: f64,
    offset_s: f64,
) -> Association {
    let t_ref: Vec<f64> = reference.iter().map(|p| p.t_s).collect();
    let t_est: Vec<f64> = estimate.iter().map(|p| p.t_s).collect();
    let est_longer = estimate.len() > reference.len();
    if est_longer {
        let (r, e, linear) = matching_time_indices(&t_ref, &t_est, max_diff_s, offset_s);
        Association {
            ref_indices: r,
            est_indices: e,
            est_is_short: false,
            linear_search: linear,
        }
    } else {
        let (e, r, linear) = matching_time_indices(&t_est, &t_ref, max_diff_s, -offset_s);
        Association {
            ref_indices: r,
            est_indices: e,
            est_is_short: true,
            linear_search: linear,
        }
    }
}

/// A similarity transform `p ↦ s·R·p + t` (defined in `icd_data::align`, shared with
/// `icd_slam::ape`).
pub use icd_data::align::Sim3;

/// Umeyama (1991) least-squares similarity mapping `src` onto `dst`: minimises
/// `Σ‖dst_i − (c·R·src_i + t)‖²` with `c = 1` unless `with_scale`.
/// Fails, as evo does, when fewer than two singular values of the cross-covariance exceed
/// machine epsilon (collinear or coincident points: the rotation is not determined).
/// The implementation (with its rotation refinement) is `icd_data::align::umeyama`, the one
/// shared with `icd_slam::ape`; this only maps its error to [`ExpError::Ape`].
pub fn umeyama(src: &[Vector3<f64>], dst: &[Vector3<f64>], with_scale: bool) -> Result<Sim3> {
    icd_data::align::umeyama(src, dst, with_scale).map_err(|e| ExpError::Ape(e.0))
}

/// Which alignment is applied before the errors are computed (evo's `-a` / `-s` flags).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Alignment {
    /// No flag: the trajectories are compared as they are.
    None,
    /// `-a`: Umeyama SE(3).
    Se3,
    /// `-a -s`: Umeyama Sim(3).
    Sim3,
    /// `-s` alone: Umeyama with scale is solved, only the scale is applied.
    ScaleOnly,
}

impl Alignment {
    /// From evo's two flags.
    pub fn from_flags(align: bool, correct_scale: bool) -> Self {
        match (align, correct_scale) {
            (false, false) => Alignment::None,
            (true, false) => Alignment::Se3,
            (true, true) => Alignment::Sim3,
            (false, true) => Alignment::ScaleOnly,
        }
    }
    /// The second line of evo's result title.
    pub fn evo_title_suffix(self) -> &'static str {
        match self {
            Alignment::None => "(not aligned)",
            Alignment::Se3 => "(with SE(3) Umeyama alignment)",
            Alignment::Sim3 => "(with Sim(3) Umeyama alignment)",
            Alignment::ScaleOnly => "(scale corrected)",
        }
    }
}

/// Options of [`ape`]; the defaults are `evo_ape`'s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ApeOptions {
    pub alignment: Alignment,
    /// `--t_max_diff` \[s\].
    pub max_diff_s: f64,
    /// `--t_offset` \[s\], added to the estimate's stamps.
    pub offset_s: f64,
    /// `--n_to_align`: use only the first N associated pairs for Umeyama (`None` = all).
    pub n_to_align: Option<usize>,
}

impl Default for ApeOptions {
    fn default() -> Self {
        ApeOptions {
            alignment: Alignment::None,
            max_diff_s: DEFAULT_MAX_DIFF_S,
            offset_s: 0.0,
            n_to_align: None,
        }
    }
}

/// evo's statistics of an error vector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ApeStats {
    pub rmse: f64,
    pub mean: f64,
    pub median: f64,
    /// Population standard deviation (ddof = 0), as `np.std`.
    pub std: f64,
    pub min: f64,
    pub max: f64,
    pub sse: f64,
}

impl ApeStats {
    /// Statistics of a non-empty error vector.
    pub fn from_errors(errors: &[f64]) -> Result<Self> {
        if errors.is_empty() {
            return Err(ExpError::Ape("no errors to summarise".into()));
        }
        let n = errors.len() as f64;
        let sse: f64 = errors.iter().map(|e| e * e).sum();
        let mean = errors.iter().sum::<f64>() / n;
        let var = errors.iter().map(|e| (e - mean) * (e - mean)).sum::<f64>() / n;
        Ok(ApeStats {
            rmse: (sse / n).sqrt(),
            mean,
            median: crate::evaluation::metrics::median(errors)?,
            std: var.sqrt(),
            min: errors.iter().copied().fold(f64::INFINITY, f64::min),
            max: errors.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            sse,
        })
    }

    /// `(name, value)` in evo's print order (alphabetical).
    pub fn named(&self) -> [(&'static str, f64); 7] {
        [
            ("max", self.max),
            ("mean", self.mean),
            ("median", self.median),
            ("min", self.min),
            ("rmse", self.rmse),
            ("sse", self.sse),
            ("std", self.std),
        ]
    }
}

/// Everything [`ape`] computed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ApeResult {
    pub options: ApeOptions,
    pub stats: ApeStats,
    /// Translation error of every associated pose \[m\], in association order.
    pub errors: Vec<f64>,
    /// Stamps of the associated estimate poses (the estimate's own clock, as evo saves them).
    pub est_timestamps: Vec<f64>,
    pub association: Association,
    /// Umeyama result, when an alignment was requested (for `-s` alone only its scale was
    /// applied).
    pub alignment: Option<Sim3>,
    pub n_ref: usize,
    pub n_est: usize,
    /// Things evo would only log (unsorted stamps).
    pub warnings: Vec<String>,
}

impl ApeResult {
    /// evo's result title, e.g. "APE w.r.t. translation part (m)\n(with SE(3) Umeyama alignment)".
    pub fn title(&self) -> String {
        let mut t = format!(
            "APE w.r.t. translation part (m)\n{}",
            self.options.alignment.evo_title_suffix()
        );
        if let (Some(n), true) = (
            self.options.n_to_align,
            self.options.alignment != Alignment::None,
        ) {
            let _ = write!(t, " (aligned poses: {n})");
        }
        t
    }

    /// The text `evo_ape` prints: title, blank line, the statistics with 6 decimals.
    pub fn evo_text(&self) -> String {
        let mut s = format!("{}\n\n", self.title());
        for (name, v) in self.stats.named() {
            let _ = writeln!(s, "{name:>10}\t{v:.6}");
        }
        s
    }
}

/// APE of `estimate` against `reference` (translation part), as `evo_ape tum`.
pub fn ape(
    reference: &[PoseSample],
    estimate: &[PoseSample],
    options: &ApeOptions,
) -> Result<ApeResult> {
    if options.max_diff_s.is_nan() || options.max_diff_s < 0.0 || !options.offset_s.is_finite() {
        return Err(ExpError::Ape(format!(
            "invalid time association options: max_diff {} s, offset {} s",
            options.max_diff_s, options.offset_s
        )));
    }
    let association = associate(reference, estimate, options.max_diff_s, options.offset_s);
    if association.is_empty() {
        return Err(ExpError::Ape(format!(
            "found no matching timestamps between reference ({} poses) and estimate ({} poses) \
             with max. time diff {} s and time offset {} s",
            reference.len(),
            estimate.len(),
            options.max_diff_s,
            options.offset_s
        )));
    }
    let mut warnings = Vec::new();
    if association.linear_search {
        warnings.push(format!(
            "the {} timestamps are not sorted; used evo's linear nearest-stamp search",
            if association.est_is_short {
                "reference"
            } else {
                "estimate"
            }
        ));
    }
    let p_ref: Vec<Vector3<f64>> = association
        .ref_indices
        .iter()
        .map(|&i| reference[i].position_m)
        .collect();
    let mut p_est: Vec<Vector3<f64>> = association
        .est_indices
        .iter()
        .map(|&i| estimate[i].position_m)
        .collect();

    let alignment = match options.alignment {
        Alignment::None => None,
        a => {
            let n = options.n_to_align.unwrap_or(p_est.len());
            if n == 0 || n > p_est.len() {
                return Err(ExpError::Ape(format!(
                    "n_to_align = {n} but {} poses are associated",
                    p_est.len()
                )));
            }
            let sim = umeyama(&p_est[..n], &p_ref[..n], a != Alignment::Se3)?;
            for p in &mut p_est {
                *p = match a {
                    Alignment::ScaleOnly => sim.scale * *p,
                    Alignment::Se3 | Alignment::Sim3 => sim.transform_point(p),
                    Alignment::None => unreachable!("handled above"),
                };
            }
            Some(sim)
        }
    };

    let errors: Vec<f64> = p_est
        .iter()
        .zip(&p_ref)
        .map(|(e, r)| (e - r).norm())
        .collect();
    let stats = ApeStats::from_errors(&errors)?;
    Ok(ApeResult {
        options: *options,
        stats,
        errors,
        est_timestamps: association
            .est_indices
            .iter()
            .map(|&i| estimate[i].t_s)
            .collect(),
        association,
        alignment,
        n_ref: reference.len(),
        n_est: estimate.len(),
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use icd_data::align::skew_part;
    use nalgebra::{Matrix3, UnitQuaternion};

    fn pose(t: f64, p: [f64; 3]) -> PoseSample {
        PoseSample {
            t_s: t,
            position_m: Vector3::from(p),
            orientation: UnitQuaternion::identity(),
        }
    }

    #[test]
    fn binary_search_rules_by_hand() {
        // long stamps (exact binary values): 0, 0.5, 0.5, 1.0; max_diff 0.25.
        let long = [0.0, 0.5, 0.5, 1.0];
        // 0.25: exact tie between 0 and 0.5 → the lower (index 0).
        // 0.5: on the duplicate → the last duplicate (index 2).
        // 0.75: tie between 0.5 (dup, index 2) and 1.0 → index 2.
        // 1.25: at last + max_diff → index 3; 1.5 and -0.5: outside.
        let short = [0.25, 0.5, 0.75, 1.25, 1.5, -0.5];
        let (s, l, linear) = matching_time_indices(&short, &long, 0.25, 0.0);
        assert!(!linear);
        assert_eq!(s, vec![0, 1, 2, 3]);
        assert_eq!(l, vec![0, 2, 2, 3]);
    }

    #[test]
    fn linear_search_takes_first_minimum_in_file_order() {
        let long = [1.0, 0.0, 0.5]; // unsorted
        let (s, l, linear) = matching_time_indices(&[0.25, 0.75, 0.5], &long, 0.25, 0.0);
        assert!(linear);
        assert_eq!(s, vec![0, 1, 2]);
        // 0.25: |1-0.25|, |0-0.25|=0.25, |0.5-0.25|=0.25 → index 1 (first minimum).
        // 0.75: |1-0.75|=0.25 first → index 0.
        assert_eq!(l, vec![1, 0, 2]);
    }

    #[test]
    fn short_side_and_offset_direction() {
        let r: Vec<_> = (0..5)
            .map(|i| pose(i as f64, [i as f64, 0.0, 0.0]))
            .collect();
        // Estimate clock 0.25 s behind: with offset +0.25 its stamps match the reference.
        let e: Vec<_> = (0..5)
            .map(|i| pose(i as f64 - 0.25, [i as f64, 0.0, 0.0]))
            .collect();
        let a = associate(&r, &e, 0.01, 0.25);
        assert!(a.est_is_short); // equal counts: estimate is short
        assert_eq!(a.ref_indices, vec![0, 1, 2, 3, 4]);
        assert!(associate(&r, &e, 0.01, 0.0).is_empty());
        // Estimate longer: it becomes the long side, the offset is added to its stamps.
        let mut e6 = e.clone();
        e6.push(pose(10.0, [0.0; 3]));
        let a = associate(&r, &e6, 0.01, 0.25);
        assert!(!a.est_is_short);
        assert_eq!(a.est_indices, vec![0, 1, 2, 3, 4]);
    }

    #[test]
    fn refined_rotation_makes_rt_c_symmetric_on_a_nearly_straight_stretch() {
        // The first 25 associated pairs of the `rates` fixture span 0.8 s of a nearly straight
        // flight: the second singular value of the cross-covariance is 3e-4 of the first, and
        // nalgebra's SVD alone leaves skew(Rᵀ C) at 4e-14·‖C‖ (numpy/LAPACK, i.e. evo: 8e-15).
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ape");
        let r = crate::evaluation::tum::read_tum(&dir.join("rates_ref.tum")).unwrap();
        let e = crate::evaluation::tum::read_tum(&dir.join("rates_est.tum")).unwrap();
        let a = associate(&r, &e, DEFAULT_MAX_DIFF_S, 0.0);
        let src: Vec<_> = a.est_indices[..25]
            .iter()
            .map(|&i| e[i].position_m)
            .collect();
        let dst: Vec<_> = a.ref_indices[..25]
            .iter()
            .map(|&i| r[i].position_m)
            .collect();
        let sim = umeyama(&src, &dst, false).unwrap();
        let n = src.len() as f64;
        let (mx, my) = (
            src.iter().sum::<Vector3<f64>>() / n,
            dst.iter().sum::<Vector3<f64>>() / n,
        );
        let mut cov = Matrix3::zeros();
        for (x, y) in src.iter().zip(&dst) {
            cov += (y - my) * (x - mx).transpose();
        }
        cov /= n;
        let asym = skew_part(&(sim.rotation.transpose() * cov)).norm();
        assert!(
            asym <= 1e-15 * cov.norm(),
            "asymmetry {asym:e} vs ‖C‖ {:e}",
            cov.norm()
        );
        assert!(
            (sim.rotation.transpose() * sim.rotation - Matrix3::identity()).norm() < 1e-15 * 8.0
        );
    }

    #[test]
    fn stats_by_hand() {
        // errors 3, 4, 0, 5: sse 50, rmse sqrt(12.5), mean 3, median 3.5, std sqrt(3.5).
        let s = ApeStats::from_errors(&[3.0, 4.0, 0.0, 5.0]).unwrap();
        assert_eq!(s.sse, 50.0);
        assert!((s.rmse - 12.5f64.sqrt()).abs() < 1e-15);
        assert_eq!(s.mean, 3.0);
        assert_eq!(s.median, 3.5);
        assert!((s.std - 3.5f64.sqrt()).abs() < 1e-15);
        assert_eq!((s.min, s.max), (0.0, 5.0));
    }

    #[test]
    fn no_match_is_an_error_not_a_panic() {
        let r = vec![pose(0.0, [0.0; 3])];
        let e = vec![pose(1.0, [0.0; 3])];
        let err = ape(&r, &e, &ApeOptions::default()).unwrap_err();
        assert!(err.to_string().contains("no matching timestamps"), "{err}");
    }

    #[test]
    fn evo_text_layout() {
        let r: Vec<_> = (0..3)
            .map(|i| pose(i as f64, [i as f64, 0.0, 0.0]))
            .collect();
        let e: Vec<_> = (0..3)
            .map(|i| pose(i as f64, [i as f64, 3.0, 4.0]))
            .collect();
        let res = ape(&r, &e, &ApeOptions::default()).unwrap();
        assert_eq!(
            res.evo_text(),
            "APE w.r.t. translation part (m)\n(not aligned)\n\n       max\t5.000000\n      mean\t5.000000\n    \
             median\t5.000000\n       min\t5.000000\n      rmse\t5.000000\n       sse\t75.000000\n       std\t0.000000\n"
        );
    }
}
