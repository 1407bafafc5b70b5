//! Identification of simulator parameters from real ground truth: linear rotor drag
//! (`icd-data identify-drag`) and the lap-to-lap variation of real laps (`icd-data identify-laps`).
//!
//! This module measures; it never changes a simulator default by itself. The identified values
//! are copied into [`super::racing::RacingConfig`]'s defaults with their provenance (sim.json
//! `parameter_sources`), so new data cannot silently change the simulator, and a test on the real
//! data checks that the defaults still match what these functions measure.
//!
//! **Drag.** A quadrotor with linear rotor drag obeys `a = −g e_z + c R e_z − R D Rᵀ v`
//! (Faessler, Franchi, Scaramuzza, RA-L 2018, arXiv 1712.02402, eq. 2 with D = diag(d_x, d_y, d_z)),
//! so its body-frame specific force is `f = Rᵀ (a + g e_z) = c e_z − D v_body`: along the body x
//! and y axes, `f_x = −d_x v_x` and `f_y = −d_y v_y`. Real ground truth has no IMU, but its
//! spline gives `a`, `v` and `R`, hence the specific force the accelerometer would read. The fit is
//! the ordinary least-squares line `f_i = b_i + s_i v_i` per body axis i (with an intercept, so
//! a constant offset such as a small tilt of the IMU against the rotor plane does not bias the
//! slope); `d_i = −s_i`. Along z the collective thrust `c` is unknown and varies with the
//! manoeuvre, so `f_z = c − d_z v_z` does not identify `d_z`: the z fit is reported for
//! information only, and the simulator uses `d_z = 0`. That choice has no effect on any
//! simulated signal: in the flatness solution `d_z` only changes how the z force splits into
//! thrust and drag (`c = z_bᵀ(a + g e_z + d_z v)`), never the attitude or the specific force.
//!
//! **Laps.** Successive laps are matched by position, not by time: for each sample of lap k
//! (50 Hz), the closest point of the trajectory one lap later (searched within ±35 % of the
//! median lap time, moving in the same direction) is its matched-phase partner. The offset to
//! that point (perpendicular to the path, since it is the closest point) is the position spread,
//! its horizontal and vertical parts are reported separately, and the partner's speed minus the
//! sample's speed is the speed spread. Samples whose partner is farther than
//! [`LapConfig::max_match_m`] are not counted (take-off, landing, a different line) and the
//! matched fraction says how much of the flight was repeated laps.
//!
//! Files: this one holds the shared line fit and file helpers; `drag` the rotor-drag
//! identification (real ground truth and simulated datasets), `laps` the lap-to-lap spread and
//! the heading sideslip. Every public item is re-exported here.

use crate::dataset::read_groundtruth;
use crate::error::{DataError, Result};
use crate::sim::spline::{FitReport, SplineConfig, SplineTrajectory};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

mod drag;
mod laps;

pub use drag::*;
pub use laps::*;

/// An ordinary least-squares line `y = intercept + slope · x` and its quality.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LinearFit {
    pub samples: usize,
    pub slope: f64,
    pub intercept: f64,
    /// Pearson correlation of x and y.
    pub corr: f64,
    /// Coefficient of determination of the line (`corr²` for a line with intercept).
    pub r2: f64,
    pub x_std: f64,
    pub y_std: f64,
}

/// Least-squares line of `y` on `x` (two-pass, so large means do not cost digits). `None` with
/// fewer than three points or a constant `x`.
pub fn fit_line(x: &[f64], y: &[f64]) -> Option<LinearFit> {
    let n = x.len().min(y.len());
    if n < 3 {
        return None;
    }
    let mx = x[..n].iter().sum::<f64>() / n as f64;
    let my = y[..n].iter().sum::<f64>() / n as f64;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for (a, b) in x[..n].iter().zip(&y[..n]) {
        let (dx, dy) = (a - mx, b - my);
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    if !(sxx > 0.0) {
        return None;
    }
    let slope = sxy / sxx;
    let corr = if syy > 0.0 {
        sxy / (sxx * syy).sqrt()
    } else {
        0.0
    };
    Some(LinearFit {
        samples: n,
        slope,
        intercept: my - slope * mx,
        corr,
        r2: corr * corr,
        x_std: (sxx / n as f64).sqrt(),
        y_std: (syy / n as f64).sqrt(),
    })
}

/// Ground-truth files of a trajectory directory (`<sequence>/groundtruth.txt`), sorted by name,
/// restricted to `only` when given (each must exist).
pub fn trajectory_files(dir: &Path, only: Option<&[String]>) -> Result<Vec<(String, PathBuf)>> {
    let mut found = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))? {
        let e = e.map_err(|e| DataError::io(dir, e))?;
        let file = e.path().join("groundtruth.txt");
        if e.path().is_dir() && file.is_file() {
            found.push((e.file_name().to_string_lossy().into_owned(), file));
        }
    }
    found.sort();
    if let Some(only) = only {
        for n in only {
            if !found.iter().any(|(f, _)| f == n) {
                return Err(DataError::Layout {
                    path: dir.to_path_buf(),
                    message: format!("no sequence {n:?} with groundtruth.txt"),
                });
            }
        }
        found.retain(|(n, _)| only.contains(n));
    }
    if found.is_empty() {
        return Err(DataError::Layout {
            path: dir.to_path_buf(),
            message: "no <sequence>/groundtruth.txt found".into(),
        });
    }
    Ok(found)
}

/// The rate at which both identifications sample the fitted spline must be a positive, finite
/// number of hertz.
pub(super) fn check_sample_rate(sample_rate_hz: f64) -> Result<()> {
    if !(sample_rate_hz > 0.0 && sample_rate_hz.is_finite()) {
        return Err(DataError::Config(format!(
            "sample_rate_hz must be positive, got {sample_rate_hz}"
        )));
    }
    Ok(())
}

/// Runs `f` on every item with `jobs` worker threads, keeping the order; the first error wins.
pub(super) fn parallel_map<T: Sync, U: Send>(
    items: &[T],
    jobs: usize,
    f: impl Fn(&T) -> Result<U> + Sync,
) -> Result<Vec<U>> {
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<Result<U>>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..jobs.clamp(1, items.len().max(1)) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    if i >= items.len() {
                        break;
                    }
                    let r = f(&items[i]);
                    out.lock().expect("no panic while holding the lock")[i] = Some(r);
                }
            });
        }
    });
    out.into_inner()
        .expect("threads joined")
        .into_iter()
        .map(|r| r.expect("every item ran"))
        .collect()
}

/// Fits the spline the simulator would use to one ground-truth file.
pub(super) fn fit_file(
    file: &Path,
    spline: &SplineConfig,
) -> Result<(SplineTrajectory, FitReport)> {
    let poses = read_groundtruth(file)?;
    SplineTrajectory::fit(&poses, spline).map_err(|e| DataError::Layout {
        path: file.to_path_buf(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn line_fit_recovers_slope_intercept_and_correlation() {
        let x: Vec<f64> = (0..100).map(|i| i as f64 * 0.1).collect();
        let y: Vec<f64> = x.iter().map(|x| 2.0 - 0.3 * x).collect();
        let f = fit_line(&x, &y).unwrap();
        assert!((f.slope + 0.3).abs() < 1e-12 && (f.intercept - 2.0).abs() < 1e-12);
        assert!((f.corr + 1.0).abs() < 1e-12 && (f.r2 - 1.0).abs() < 1e-12);
        // y = x + alternating ±1: corr = σ_x / √(σ_x² + 1), slope 1 (the noise is orthogonal).
        let y2: Vec<f64> = x
            .iter()
            .enumerate()
            .map(|(i, x)| x + if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let f2 = fit_line(&x, &y2).unwrap();
        let sx = f2.x_std;
        let want = sx / (sx * sx + 1.0).sqrt();
        assert!((f2.corr - want).abs() < 0.01, "{} vs {want}", f2.corr);
        assert!(fit_line(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]).is_none());
        assert!(fit_line(&[1.0, 2.0], &[1.0, 2.0]).is_none());
    }

    /// A circle of radius r at speed ω r, offset by `dz(lap)` in height on lap k: the spread
    /// between successive laps is |dz(k+1) − dz(k)| vertical, zero horizontal, and the lap time
    /// 2π/ω.
    #[test]
    fn lap_spread_of_circles_with_known_offsets() {
        let (r, om) = (5.0, 1.0);
        let rate = 50.0;
        let laps = 6.0;
        let n = (laps * std::f64::consts::TAU / om * rate) as usize;
        // Height steps by 0.2 m per lap, linearly in phase: successive laps are 0.2 m apart.
        let samples: Vec<PathSample> = (0..n)
            .map(|k| {
                let t = k as f64 / rate;
                let th = om * t;
                let dz = 0.2 * th / std::f64::consts::TAU;
                (
                    t,
                    Vector3::new(r * th.cos(), r * th.sin(), 2.0 + dz),
                    Vector3::new(
                        -r * om * th.sin(),
                        r * om * th.cos(),
                        0.2 * om / std::f64::consts::TAU,
                    ),
                )
            })
            .collect();
        let s = successive_lap_spread(&samples, &LapConfig::default()).unwrap();
        assert!(
            (s.lap_time_s - std::f64::consts::TAU / om).abs() < 0.01,
            "{s:?}"
        );
        // The closest point is 0.2 m straight up (the path's slope is 0.0064, negligible).
        assert!((s.position_rms_m - 0.2).abs() < 0.002, "{s:?}");
        assert!(
            (s.vertical_rms_m - 0.2).abs() < 0.002 && s.horizontal_rms_m < 0.01,
            "{s:?}"
        );
        assert!(s.relative_speed_diff_rms < 1e-3, "{s:?}");
        assert!(s.matched_fraction > 0.95, "{s:?}");
    }
}
