//! The IMU log as the runner feeds it to the estimator.
//!
//! Owns the clean-up of the log before a run ([`CleanImu`]: corrupt samples dropped and
//! counted), the cursor that cuts it into frame intervals, each ending with a sample at the
//! frame time (the exact one or one interpolated linearly; [`ImuCursor`]), and the history
//! the estimator receives at its start. It must not integrate anything (the estimator and the
//! initializer do).

use crate::SlamError;
use crate::estimator::{Estimator, IMU_HISTORY_S};
use icd_data::{ImuSample, Sequence};

/// A reading this close to a drone IMU's per-axis full scale (±16 g, ±2000 °/s:
/// `icd_data::formats::uzh`'s bounds) is saturated: the true value is somewhere beyond it.
const SATURATION_FRACTION: f64 = 0.995;

/// The IMU samples of a sequence that can be integrated, and how many were dropped.
pub(super) struct CleanImu {
    pub(super) samples: Vec<ImuSample>,
    /// Samples dropped as corrupt (non-finite, not after their predecessor).
    pub(super) rejected: usize,
    /// Samples dropped as saturated (an axis at the full scale): the interval is integrated
    /// across them as a gap, with the unknown motion's covariance.
    pub(super) saturated: usize,
}

/// True when an axis of `s` reads at a drone IMU's full scale.
fn saturated(s: &ImuSample) -> bool {
    use icd_data::formats::uzh::{MAX_ACC_M_S2, MAX_GYRO_RAD_S};
    // The readers' bounds are on the norm (16 g ≈ 157 m/s² per axis, 160 on the norm).
    let acc = 16.0 * 9.80665 * SATURATION_FRACTION;
    let gyro = MAX_GYRO_RAD_S * SATURATION_FRACTION;
    debug_assert!(acc < MAX_ACC_M_S2);
    s.acc_m_s2.iter().any(|a| a.abs() >= acc) || s.gyro_rad_s.iter().any(|w| w.abs() >= gyro)
}

impl CleanImu {
    /// Corrupt IMU samples (non-finite, not after their predecessor) and saturated ones are
    /// dropped up front and counted; the intervals are integrated from the neighbouring
    /// samples. An error for fewer than two valid samples.
    pub(super) fn of(seq: &Sequence) -> Result<Self, SlamError> {
        let (mut rejected, mut n_saturated) = (0usize, 0usize);
        let mut clean: Vec<ImuSample> = Vec::with_capacity(seq.imu.len());
        for s in &seq.imu {
            if saturated(s) {
                n_saturated += 1;
                continue;
            }
            let finite = s.t_s.is_finite()
                && s.acc_m_s2
                    .iter()
                    .chain(s.gyro_rad_s.iter())
                    .all(|x| x.is_finite());
            if finite && clean.last().is_none_or(|l| s.t_s > l.t_s + 1e-9) {
                clean.push(*s);
            } else {
                rejected += 1;
            }
        }
        if clean.len() < 2 {
            return Err(SlamError::Input(format!(
                "sequence {} has fewer than 2 valid IMU samples",
                seq.name
            )));
        }
        Ok(Self {
            samples: clean,
            rejected,
            saturated: n_saturated,
        })
    }

    /// Time of the first sample.
    pub(super) fn t_start(&self) -> f64 {
        self.samples[0].t_s
    }

    /// Time of the last sample.
    pub(super) fn t_end(&self) -> f64 {
        self.samples[self.samples.len() - 1].t_s
    }

    /// Hands the estimator the IMU before its start at `t0`: the displacement factor's windows
    /// reach a second back.
    pub(super) fn prime_history(&self, est: &mut Estimator, t0: f64) {
        let imu = &self.samples;
        let lo = imu.partition_point(|s| s.t_s < t0 - IMU_HISTORY_S);
        let hi = imu.partition_point(|s| s.t_s < t0 - 1e-9);
        est.prime_imu_history(&imu[lo..hi]);
    }
}

/// Walks the IMU log frame interval by frame interval: each interval is the samples strictly
/// inside it plus one at its end time (the exact sample or one interpolated linearly).
pub(super) struct ImuCursor<'a> {
    imu: &'a [ImuSample],
    next: usize,
}

impl<'a> ImuCursor<'a> {
    /// The sample at `t` and a cursor positioned after it.
    pub(super) fn start(imu: &'a [ImuSample], t: f64) -> Option<(Self, ImuSample)> {
        let hi = imu.partition_point(|s| s.t_s <= t + 1e-9);
        if hi == 0 || hi >= imu.len() {
            return None;
        }
        let a = &imu[hi - 1];
        let at = if (a.t_s - t).abs() <= 1e-9 {
            *a
        } else {
            interpolate_imu(a, &imu[hi], t)
        };
        Some((Self { imu, next: hi }, at))
    }

    /// Samples in (previous end, `t`) followed by the sample at `t`; `None` past the log's end.
    pub(super) fn advance(&mut self, t: f64) -> Option<Vec<ImuSample>> {
        let mut out = Vec::new();
        while self.next < self.imu.len() && self.imu[self.next].t_s < t - 1e-9 {
            out.push(self.imu[self.next]);
            self.next += 1;
        }
        if self.next >= self.imu.len() {
            return None;
        }
        let n = &self.imu[self.next];
        if (n.t_s - t).abs() <= 1e-9 {
            out.push(*n);
            self.next += 1;
        } else {
            out.push(interpolate_imu(&self.imu[self.next - 1], n, t));
        }
        Some(out)
    }
}

/// Linear interpolation of an IMU sample at `t` between `a` and `b`.
pub(super) fn interpolate_imu(a: &ImuSample, b: &ImuSample, t: f64) -> ImuSample {
    let s = (t - a.t_s) / (b.t_s - a.t_s);
    ImuSample {
        t_s: t,
        gyro_rad_s: a.gyro_rad_s.lerp(&b.gyro_rad_s, s),
        acc_m_s2: a.acc_m_s2.lerp(&b.acc_m_s2, s),
    }
}
