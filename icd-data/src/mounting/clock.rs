//! The IMU clock-offset scan: the gyro residual of the gyro-only closed form as a function of a
//! constant offset of the IMU clock, to show whether the two streams are aligned in time.
//!
//! It measures; it must not apply an offset to the data.

use super::MountingOptions;
use super::evidence::{gyro_increment, log_so3, median_step};
use super::fit::{rms, wahba};
use crate::types::Sequence;

/// Gyro residual RMS of the gyro-only closed form with the IMU clock shifted by `tau`, pooled.
pub(super) fn offset_residual(seqs: &[&Sequence], tau: f64) -> Option<f64> {
    let mut pairs = Vec::new();
    for seq in seqs {
        let gt = &seq.groundtruth;
        let Some(period) = median_step(seq.imu.iter().map(|s| s.t_s)) else {
            continue;
        };
        for w in gt.windows(2) {
            if let Some(inc) = gyro_increment(&seq.imu, period, w[0].t_s, w[1].t_s, tau) {
                let phi_gt = log_so3(
                    &(w[0].orientation.to_rotation_matrix().matrix().transpose()
                        * w[1].orientation.to_rotation_matrix().matrix()),
                );
                pairs.push((phi_gt, log_so3(&inc)));
            }
        }
    }
    if pairs.len() < 10 {
        return None;
    }
    let r = wahba(pairs.iter().copied());
    let res: Vec<f64> = pairs.iter().map(|(a, b)| (a - r * b).norm()).collect();
    Some(rms(&res))
}

/// The clock offset minimising [`offset_residual`]: a scan at `offset_step_s` over
/// `±max_offset_s`, refined ten times finer around the best. Returns (τ, RMS at τ, RMS at 0).
pub(super) fn offset_scan(seqs: &[&Sequence], opts: &MountingOptions) -> (f64, f64, f64) {
    let mut best = (0.0, f64::INFINITY);
    let steps = (opts.max_offset_s / opts.offset_step_s).round() as i64;
    for i in -steps..=steps {
        let tau = i as f64 * opts.offset_step_s;
        if let Some(e) = offset_residual(seqs, tau)
            && e < best.1
        {
            best = (tau, e);
        }
    }
    let centre = best.0;
    for i in -10..=10 {
        let tau = centre + i as f64 * opts.offset_step_s / 10.0;
        if let Some(e) = offset_residual(seqs, tau)
            && e < best.1
        {
            best = (tau, e);
        }
    }
    (
        best.0,
        best.1,
        offset_residual(seqs, 0.0).unwrap_or(f64::NAN),
    )
}
