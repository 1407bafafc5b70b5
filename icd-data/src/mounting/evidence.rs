//! The evidence the mounting is fitted to: per ground-truth step the gyro's and the ground
//! truth's rotation increments, the IMU integrals of each step (zero-order hold, attitude
//! carried by the gyro inside the step) and the accelerometer blocks of the position second
//! differences.
//!
//! It integrates and collects; it must not fit or weight anything (see `fit`).

use super::MountingOptions;
use crate::error::{DataError, Result};
use crate::so3;
use crate::types::{GRAVITY_M_S2, ImuSample, PoseSample, Sequence};
use nalgebra::{Matrix3, Rotation3, Vector3};

/// Gyro evidence of one ground-truth step.
pub(super) struct GyroBlock {
    pub(super) seq: usize,
    pub(super) phi_gt: Vector3<f64>,
    pub(super) phi_imu: Vector3<f64>,
    pub(super) dt: f64,
}

/// IMU integrals of one ground-truth step `a`, with `ΔR(s) = R_imu(t_a)ᵀ R_imu(s)` from the gyro:
/// `u0 = Σ ΔR f dt`, `u1 = Σ (s − t_a) ΔR f dt`, `m0 = Σ ΔR dt`, `m1 = Σ (s − t_a) ΔR dt`.
#[derive(Clone)]
pub(super) struct StepIntegrals {
    pub(super) r_world_gt: Matrix3<f64>,
    pub(super) u0: Vector3<f64>,
    pub(super) u1: Vector3<f64>,
    pub(super) m0: Matrix3<f64>,
    pub(super) m1: Matrix3<f64>,
}

/// Accelerometer evidence of one second difference: `lhs = Σ_a R_a R (c0 u0 + c1 u1 − (c0 m0 + c1 m1) b_a)`.
pub(super) struct AccelBlock {
    pub(super) seq: usize,
    pub(super) lhs: Vector3<f64>,
    /// (step index, c0, c1): on `[t_a, t_a+1]` the triangle weight is `c0 + c1 (s − t_a)`.
    pub(super) terms: Vec<(usize, f64, f64)>,
}

/// [`so3::exp_rotation`] as a matrix (the Rodrigues form the estimate is defined with).
pub(super) fn exp_so3(phi: &Vector3<f64>) -> Matrix3<f64> {
    *so3::exp_rotation(phi).matrix()
}

/// nalgebra's own logarithm (`acos` of the trace): the mounting estimate is defined with it;
/// [`so3::log`] agrees to round-off, not bit for bit.
pub(super) fn log_so3(r: &Matrix3<f64>) -> Vector3<f64> {
    Rotation3::from_matrix_unchecked(*r).scaled_axis()
}

/// Zero-order-hold pieces of the IMU samples over `[a, b]` (IMU clock shifted by `offset_s`):
/// `(sample, piece start, piece end)`.
pub(super) fn pieces(
    imu: &[ImuSample],
    period: f64,
    a: f64,
    b: f64,
    offset_s: f64,
) -> Vec<(usize, f64, f64)> {
    let t = |j: usize| imu[j].t_s + offset_s;
    // The last sample at or before `a` covers `a`.
    let first = imu
        .partition_point(|s| s.t_s + offset_s <= a)
        .saturating_sub(1);
    let mut out = Vec::new();
    for j in first..imu.len() {
        let s = t(j);
        if s >= b {
            break;
        }
        let e = if j + 1 < imu.len() {
            t(j + 1)
        } else {
            s + period
        };
        let (lo, hi) = (s.max(a), e.min(b));
        if hi > lo {
            out.push((j, lo, hi));
        }
    }
    out
}

/// The gyro's rotation over `[a, b]`, or `None` if the IMU does not cover it without a gap.
pub(super) fn gyro_increment(
    imu: &[ImuSample],
    period: f64,
    a: f64,
    b: f64,
    offset_s: f64,
) -> Option<Matrix3<f64>> {
    let p = pieces(imu, period, a, b, offset_s);
    let covered: f64 = p.iter().map(|(_, lo, hi)| hi - lo).sum();
    let longest = p.iter().map(|(_, lo, hi)| hi - lo).fold(0.0, f64::max);
    if (covered - (b - a)).abs() > 1e-9 || longest > 2.5 * period {
        return None;
    }
    let mut r = Matrix3::<f64>::identity();
    for (j, lo, hi) in p {
        r *= exp_so3(&(imu[j].gyro_rad_s * (hi - lo)));
    }
    Some(r)
}

pub(super) fn step_integrals(
    imu: &[ImuSample],
    period: f64,
    a: &PoseSample,
    b: &PoseSample,
) -> Option<StepIntegrals> {
    let p = pieces(imu, period, a.t_s, b.t_s, 0.0);
    let covered: f64 = p.iter().map(|(_, lo, hi)| hi - lo).sum();
    if (covered - (b.t_s - a.t_s)).abs() > 1e-9
        || p.iter().any(|(_, lo, hi)| hi - lo > 2.5 * period)
    {
        return None;
    }
    let mut r = Matrix3::<f64>::identity();
    let (mut u0, mut u1) = (Vector3::zeros(), Vector3::zeros());
    let (mut m0, mut m1) = (Matrix3::zeros(), Matrix3::zeros());
    for (j, lo, hi) in p {
        let s = &imu[j];
        let dt = hi - lo;
        // The piece's midpoint rotation and time stand for the piece (second-order accurate).
        let mid = r * exp_so3(&(s.gyro_rad_s * (0.5 * dt)));
        let tau = 0.5 * (lo + hi) - a.t_s;
        let rf = mid * s.acc_m_s2 * dt;
        u0 += rf;
        u1 += rf * tau;
        m0 += mid * dt;
        m1 += mid * (dt * tau);
        r *= exp_so3(&(s.gyro_rad_s * dt));
    }
    Some(StepIntegrals {
        r_world_gt: *a.orientation.to_rotation_matrix().matrix(),
        u0,
        u1,
        m0,
        m1,
    })
}

/// Median step of a sorted time series.
pub(super) fn median_step(t: impl Iterator<Item = f64>) -> Option<f64> {
    let t: Vec<f64> = t.collect();
    let mut d: Vec<f64> = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0)
        .collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some(d[d.len() / 2])
}

pub(super) struct Evidence {
    pub(super) gyro: Vec<GyroBlock>,
    pub(super) accel: Vec<AccelBlock>,
    pub(super) steps: Vec<StepIntegrals>,
}

pub(super) fn collect(seqs: &[&Sequence], opts: &MountingOptions) -> Result<Evidence> {
    let mut ev = Evidence {
        gyro: Vec::new(),
        accel: Vec::new(),
        steps: Vec::new(),
    };
    for (si, seq) in seqs.iter().enumerate() {
        let gt = &seq.groundtruth;
        let imu = &seq.imu;
        let (Some(gt_step), Some(imu_period)) = (
            median_step(gt.iter().map(|p| p.t_s)),
            median_step(imu.iter().map(|s| s.t_s)),
        ) else {
            return Err(DataError::Config(format!(
                "sequence {}: too few samples to estimate the IMU mounting",
                seq.name
            )));
        };
        let m = ((opts.baseline_s / gt_step).round() as usize).max(1);
        // Step integrals for every ground-truth step (None where the IMU has a gap).
        let mut local: Vec<Option<usize>> = Vec::with_capacity(gt.len());
        for k in 0..gt.len().saturating_sub(1) {
            let (a, b) = (&gt[k], &gt[k + 1]);
            let regular = (b.t_s - a.t_s) < 1.5 * gt_step;
            let st = regular
                .then(|| step_integrals(imu, imu_period, a, b))
                .flatten();
            match st {
                Some(st) => {
                    let phi_gt = log_so3(
                        &(a.orientation.to_rotation_matrix().matrix().transpose()
                            * b.orientation.to_rotation_matrix().matrix()),
                    );
                    let inc = gyro_increment(imu, imu_period, a.t_s, b.t_s, 0.0)
                        .expect("covered, as the step integrals were");
                    ev.gyro.push(GyroBlock {
                        seq: si,
                        phi_gt,
                        phi_imu: log_so3(&inc),
                        dt: b.t_s - a.t_s,
                    });
                    local.push(Some(ev.steps.len()));
                    ev.steps.push(st);
                }
                None => local.push(None),
            }
        }
        for k in 0..gt.len().saturating_sub(2 * m) {
            let (t0, t1, t2) = (gt[k].t_s, gt[k + m].t_s, gt[k + 2 * m].t_s);
            if (t2 - t0) > (2 * m) as f64 * gt_step * 1.25 {
                continue;
            }
            let mut terms = Vec::with_capacity(2 * m);
            let mut ok = true;
            for a in k..k + 2 * m {
                let Some(idx) = local[a] else {
                    ok = false;
                    break;
                };
                let ta = gt[a].t_s;
                // tri(s) = s − t0 before t1, t2 − s after.
                if a < k + m {
                    terms.push((idx, ta - t0, 1.0));
                } else {
                    terms.push((idx, t2 - ta, -1.0));
                }
            }
            if !ok {
                continue;
            }
            let d2 = gt[k].position_m - 2.0 * gt[k + m].position_m + gt[k + 2 * m].position_m;
            let tri_area = 0.5 * (t1 - t0).powi(2) + 0.5 * (t2 - t1).powi(2);
            let lhs = d2 + Vector3::new(0.0, 0.0, GRAVITY_M_S2 * tri_area);
            ev.accel.push(AccelBlock {
                seq: si,
                lhs,
                terms,
            });
        }
    }
    if ev.gyro.len() < 10 || ev.accel.is_empty() {
        return Err(DataError::Config(format!(
            "too little overlapping IMU and ground truth to estimate the mounting ({} gyro steps, {} accelerometer segments)",
            ev.gyro.len(),
            ev.accel.len()
        )));
    }
    Ok(ev)
}
