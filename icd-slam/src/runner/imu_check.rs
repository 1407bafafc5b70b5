//! The estimator's IMU noise checked against the truth on a simulation: the IMU factor between
//! consecutive camera frames evaluated at the *true* states (ground-truth pose, the simulator's
//! true velocity and biases, `groundtruth_state.txt`), whitened by the noise a run would use.
//!
//! Owns [`ImuConsistency`] and [`imu_consistency_at_truth`]. Unlike the χ² of a run (at the
//! estimate, `estimator::ImuChi2`, lowered by what the window fits), this is the test of the
//! noise model itself: each 3-block of the residual has 3 degrees of freedom, so a model that
//! matches the sensor gives a mean χ² per degree of freedom of about 1. It must not run the
//! estimator.

use super::config::{RunConfig, estimator_config};
use super::imu::{CleanImu, ImuCursor};
use crate::SlamError;
use crate::factors::imu::ImuFactor;
use crate::preintegration::Preintegration;
use crate::state::FrameState;
use icd_data::sim::synth::StateSample;
use icd_data::{Sequence, interpolate_pose};

/// Mean χ² per degree of freedom of the IMU factors at the true states, per residual block.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ImuConsistency {
    /// IMU factors evaluated (consecutive camera frames with truth on both ends).
    pub factors: usize,
    /// `[p, θ, v, b_a, b_g]`, each `r_bᵀ·P_bb⁻¹·r_b / 3` averaged over the factors.
    pub per_dof_blocks: [f64; 5],
    /// Over the 9 motion degrees of freedom (`p, θ, v`).
    pub per_dof_motion: f64,
}

/// The true state at `t` from the pose track and the state samples (velocity and biases
/// interpolated linearly: at 12 m/s and 5 g a nearest-sample velocity would be 0.05 m/s off,
/// more than the 1-s velocity σ of a consumer accelerometer).
fn true_state(seq: &Sequence, states: &[StateSample], t: f64) -> Option<FrameState> {
    let pose = interpolate_pose(&seq.groundtruth, t)?;
    let k = states.partition_point(|s| s.t_s < t);
    let (a, b) = (states.get(k.checked_sub(1)?)?, states.get(k)?);
    let w = if b.t_s > a.t_s {
        (t - a.t_s) / (b.t_s - a.t_s)
    } else {
        0.0
    };
    (b.t_s - a.t_s <= 0.02).then(|| FrameState {
        t,
        p: pose.position_m,
        q: pose.orientation,
        v: a.velocity_m_s.lerp(&b.velocity_m_s, w),
        ba: a.accel_bias_m_s2.lerp(&b.accel_bias_m_s2, w),
        bg: a.gyro_bias_rad_s.lerp(&b.gyro_bias_rad_s, w),
    })
}

/// [`ImuConsistency`] of `seq` (a simulation with its `states`) under the IMU noise `cfg` would
/// give the estimator ([`estimator_config`]), over the intervals between every `stride`-th
/// camera frame (1: the window's IMU factors; 30 at 30 Hz: 1-s integrals, the span the noise
/// model is matched over). An error when the sequence has no frames or no interval could be
/// evaluated.
pub fn imu_consistency_at_truth(
    seq: &Sequence,
    states: &[StateSample],
    cfg: &RunConfig,
    stride: usize,
) -> Result<ImuConsistency, SlamError> {
    let camera = seq.camera.as_ref().ok_or_else(|| {
        SlamError::Input(format!(
            "{}: no camera calibration for the frame times",
            seq.name
        ))
    })?;
    let noise = estimator_config(cfg, seq, camera).noise;
    let frames = seq
        .frames
        .as_ref()
        .ok_or_else(|| SlamError::Input(format!("{}: no camera frames", seq.name)))?;
    let imu = CleanImu::of(seq)?;
    let times: Vec<f64> = frames
        .iter()
        .step_by(stride.max(1))
        .map(|f| f.t_s)
        .filter(|t| *t > imu.t_start() && *t < imu.t_end())
        .collect();
    let Some((mut cursor, mut at)) = times
        .first()
        .and_then(|t| ImuCursor::start(&imu.samples, *t))
    else {
        return Err(SlamError::Input(format!(
            "{}: no frame inside the IMU log",
            seq.name
        )));
    };
    let (mut sum, mut n) = ([0.0; 5], 0usize);
    for w in times.windows(2) {
        let Some(samples) = cursor.advance(w[1]) else {
            break;
        };
        let start = at;
        at = *samples
            .last()
            .expect("advance ends with the frame-time sample");
        let (Some(xi), Some(xj)) = (true_state(seq, states, w[0]), true_state(seq, states, w[1]))
        else {
            continue;
        };
        let mut pre = Preintegration::new(start.acc_m_s2, start.gyro_rad_s, xi.ba, xi.bg, noise);
        let mut t = start.t_s;
        for s in &samples {
            pre.push(s.t_s - t, s.acc_m_s2, s.gyro_rad_s)?;
            t = s.t_s;
        }
        let Some(f) = ImuFactor::new(0, 1, &pre) else {
            continue;
        };
        let b = f.block_chi2(&[xi, xj]);
        if b.iter().all(|x| x.is_finite()) {
            sum.iter_mut().zip(b).for_each(|(s, x)| *s += x);
            n += 1;
        }
    }
    if n == 0 {
        return Err(SlamError::Input(format!(
            "{}: no frame interval with truth on both ends",
            seq.name
        )));
    }
    let per_dof_blocks = sum.map(|s| s / (3.0 * n as f64));
    Ok(ImuConsistency {
        factors: n,
        per_dof_blocks,
        per_dof_motion: per_dof_blocks[..3].iter().sum::<f64>() / 3.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runner::Mode;
    use crate::synthetic::{LissajousTrajectory, SimulatedImu, analytic_sequence};
    use nalgebra::Vector3;

    /// On the analytic sequence with white IMU noise of the calibration's densities and known
    /// constant biases, the noise model matches the sensor exactly: each motion block's χ² per
    /// degree of freedom at the truth is 1 within the sampling error, the bias blocks are zero
    /// (constant biases), and doubling the model's noise divides the χ² by four.
    #[test]
    fn a_matching_noise_model_gives_unit_chi2_at_the_truth() {
        let seq = analytic_sequence(60.0, SimulatedImu::Noisy, 0.0, 3);
        let tr = LissajousTrajectory::gentle();
        let states: Vec<StateSample> = (0..=30_000)
            .map(|k| {
                let t = k as f64 / 500.0;
                StateSample {
                    t_s: t,
                    velocity_m_s: tr.state(t).v,
                    accel_bias_m_s2: Vector3::new(0.05, -0.03, 0.04),
                    gyro_bias_rad_s: Vector3::new(0.002, -0.001, 0.0015),
                }
            })
            .collect();
        let mut cfg = RunConfig::new(Mode::Baseline);
        let c = imu_consistency_at_truth(&seq, &states, &cfg, 1).unwrap();
        assert!(c.factors > 300, "{c:?}");
        for b in &c.per_dof_blocks[..3] {
            assert!((0.85..1.15).contains(b), "{c:?}");
        }
        assert!(
            c.per_dof_blocks[3] < 1e-12 && c.per_dof_blocks[4] < 1e-12,
            "{c:?}"
        );
        cfg.imu_noise_scale = 2.0;
        let loose = imu_consistency_at_truth(&seq, &states, &cfg, 1).unwrap();
        let ratio = c.per_dof_motion / loose.per_dof_motion;
        assert!((ratio - 4.0).abs() < 0.05, "{ratio}");
        // No frames: an error, not a panic.
        let no_frames = Sequence {
            frames: None,
            ..seq.clone()
        };
        assert!(imu_consistency_at_truth(&no_frames, &states, &cfg, 1).is_err());
        // 1-s integrals (every 20th frame at 20 Hz): the attitude block stays at 1, while VINS's
        // discrete covariance overstates the position and velocity variance over long
        // intervals (measured 0.71 and 0.57 here, 119 factors): the reference for reading
        // this check on 1-s intervals.
        let long =
            imu_consistency_at_truth(&seq, &states, &RunConfig::new(Mode::Baseline), 20).unwrap();
        let [p, th, v, _, _] = long.per_dof_blocks;
        assert!((0.8..1.25).contains(&th), "{long:?}");
        assert!(
            (0.45..1.0).contains(&p) && (0.45..1.0).contains(&v),
            "{long:?}"
        );
    }
}
