//! Absolute position error after SE(3) (Umeyama, no scale) alignment, for the runner's summary
//! and the estimator's tests.
//!
//! Owns only this quick self-check. Ground truth is *interpolated* at the estimate's
//! timestamps, whereas `evo_ape` associates nearest stamps within 10 ms; the official numbers
//! come from `experiments ape` (evo-compatible). It must not be used to produce report tables.

use icd_data::{PoseSample, interpolate_pose};
use nalgebra::{Matrix3, Vector3};

/// Mean, RMSE and max of the aligned position error, and the number of associated poses.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct ApeStats {
    pub mean: f64,
    pub rmse: f64,
    pub max: f64,
    pub n: usize,
}

/// Umeyama rotation and translation with `y ≈ R·x + t` (no scale). `None` for fewer than 3
/// points or a degenerate (collinear / coincident) point set. The alignment itself is
/// `icd_data::align::umeyama`, the one shared with `experiments::ape` (evo semantics).
pub fn umeyama(x: &[Vector3<f64>], y: &[Vector3<f64>]) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    if x.len() < 3 || x.len() != y.len() {
        return None;
    }
    let sim = icd_data::align::umeyama(x, y, false).ok()?;
    Some((sim.rotation, sim.translation))
}

/// APE of `est` against `gt` (interpolated at the estimate's stamps).
pub fn ape(est: &[PoseSample], gt: &[PoseSample]) -> Option<ApeStats> {
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for e in est {
        if let Some(g) = interpolate_pose(gt, e.t_s) {
            xs.push(e.position_m);
            ys.push(g.position_m);
        }
    }
    let (r, t) = umeyama(&xs, &ys)?;
    let errs: Vec<f64> = xs
        .iter()
        .zip(&ys)
        .map(|(x, y)| (r * x + t - y).norm())
        .collect();
    let n = errs.len();
    Some(ApeStats {
        mean: errs.iter().sum::<f64>() / n as f64,
        rmse: (errs.iter().map(|e| e * e).sum::<f64>() / n as f64).sqrt(),
        max: errs.iter().cloned().fold(0.0, f64::max),
        n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    #[test]
    fn alignment_removes_a_rigid_transform() {
        let r = UnitQuaternion::from_euler_angles(0.1, -0.2, 1.0);
        let t = Vector3::new(1.0, -2.0, 0.5);
        let gt: Vec<PoseSample> = (0..50)
            .map(|k| {
                let s = k as f64 * 0.1;
                PoseSample {
                    t_s: s,
                    position_m: Vector3::new(s.sin(), s * 0.3, (2.0 * s).cos()),
                    orientation: UnitQuaternion::identity(),
                }
            })
            .collect();
        let est: Vec<PoseSample> = gt
            .iter()
            .map(|p| PoseSample {
                position_m: r * p.position_m + t,
                ..*p
            })
            .collect();
        let a = ape(&est, &gt).unwrap();
        assert!(a.max < 1e-9 && a.n == 50);
        // A 0.1 m offset on one point shows up in the max.
        let mut bad = est.clone();
        bad[10].position_m += Vector3::new(0.1, 0.0, 0.0);
        assert!(ape(&bad, &gt).unwrap().max > 0.09);
        assert!(ape(&est[..2], &gt).is_none());
    }
}
