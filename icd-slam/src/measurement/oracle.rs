//! The oracle measurement source and measurements recorded in advance.
//!
//! Owns [`OracleVelocitySource`] (ground truth plus seeded Gaussian noise of a stated σ, in the
//! ground-truth world or the body frame at the window's end) and [`MeasurementTable`] (rows
//! looked up by exact query time, holding no ground truth). It must not run the network or
//! build factors.

use super::{DisplacementMeasurement, MeasurementFrame, VelocityMeasurementSource};
use icd_data::interpolate_pose;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// What the oracle reports as the displacement of the window ending at `t`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OracleKind {
    /// `v_true(t)·Δt`: the ground-truth velocity at the frame (ground-truth velocity
    /// plus Gaussian noise); the velocity factor is then an unbiased measurement of
    /// `v_i`. The default.
    Velocity,
    /// `p(t) − p(t − Δt)`: what a perfect network would output. Under acceleration its mean
    /// velocity lags the frame's velocity, so the factor is biased by design of the paper.
    Displacement,
}

/// The oracle: ground truth plus Gaussian noise of standard deviation `sigma_m` on the
/// displacement (so `sigma_m/Δt` on the velocity), reported with variance `sigma_m²`, in
/// `frame` (the ground-truth world, or the ground-truth body frame at the window's end; the
/// noise is drawn in that frame). Seeded, so runs repeat exactly.
pub struct OracleVelocitySource {
    pub kind: OracleKind,
    pub frame: MeasurementFrame,
    /// Ground-truth poses, sorted by time.
    groundtruth: Vec<icd_data::PoseSample>,
    pub window_s: f64,
    pub sigma_m: f64,
    /// Measurements are produced only for `t_end` in this interval.
    pub active: (f64, f64),
    rng: ChaCha8Rng,
}

impl OracleVelocitySource {
    pub fn new(
        groundtruth: &[icd_data::PoseSample],
        window_s: f64,
        sigma_m: f64,
        seed: u64,
    ) -> Self {
        let active = (f64::NEG_INFINITY, f64::INFINITY);
        Self {
            kind: OracleKind::Velocity,
            frame: MeasurementFrame::World,
            groundtruth: groundtruth.to_vec(),
            window_s,
            sigma_m,
            active,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    fn position(&self, t: f64) -> Option<Vector3<f64>> {
        let gt = &self.groundtruth;
        let hi = gt.partition_point(|s| s.t_s <= t);
        if hi == 0 || hi > gt.len() {
            return None;
        }
        if hi == gt.len() {
            let s = &gt[hi - 1];
            return ((t - s.t_s).abs() < 1e-9).then_some(s.position_m);
        }
        let (a, b) = (&gt[hi - 1], &gt[hi]);
        Some(
            a.position_m
                .lerp(&b.position_m, (t - a.t_s) / (b.t_s - a.t_s)),
        )
    }

    /// Measurements for every time in `times` (in order, each drawing its noise), as a table
    /// that needs no ground truth afterwards.
    pub fn precompute(&mut self, times: &[f64]) -> MeasurementTable {
        let rows = times
            .iter()
            .filter_map(|&t| self.measurement(t).map(|m| (t, m)))
            .collect();
        MeasurementTable {
            rows,
            frame: self.frame,
            groundtruth_use: Some(
                "oracle measurements precomputed from ground truth (none read during the run)"
                    .into(),
            ),
        }
    }
}

impl VelocityMeasurementSource for OracleVelocitySource {
    fn set_active_interval(&mut self, active: (f64, f64)) {
        self.active = active;
    }

    fn measurement(&mut self, t_end: f64) -> Option<DisplacementMeasurement> {
        if t_end < self.active.0 || t_end > self.active.1 {
            return None;
        }
        let d = match self.kind {
            OracleKind::Displacement => {
                self.position(t_end)? - self.position(t_end - self.window_s)?
            }
            OracleKind::Velocity => {
                // Central difference over ±2 ms of the (500 Hz) ground truth.
                let h = 2e-3;
                (self.position(t_end + h)? - self.position(t_end - h)?) / (2.0 * h) * self.window_s
            }
        };
        let d = match self.frame {
            MeasurementFrame::World => d,
            MeasurementFrame::Body => {
                interpolate_pose(&self.groundtruth, t_end)?
                    .orientation
                    .inverse()
                    * d
            }
        };
        let n: Vector3<f64> = Vector3::from_fn(|_, _| StandardNormal.sample(&mut self.rng));
        Some(DisplacementMeasurement {
            t_end,
            window_s: self.window_s,
            displacement_m: d + n * self.sigma_m,
            variance_m2: Vector3::repeat(self.sigma_m * self.sigma_m),
            frame: self.frame,
        })
    }

    fn frame(&self) -> MeasurementFrame {
        self.frame
    }

    fn groundtruth_use(&self) -> Option<String> {
        Some(format!(
            "oracle measurements from ground truth ({:?} kind, {:?} frame)",
            self.kind, self.frame
        ))
    }
}

/// Measurements recorded in advance, looked up by the exact query time (the runner's frame
/// times, [`super::frame_times_imu`]). Holds no ground truth: a run fed by it proves that nothing
/// else needs ground truth.
#[derive(Debug, Clone)]
pub struct MeasurementTable {
    /// `(t_end, measurement)` sorted by time.
    pub rows: Vec<(f64, DisplacementMeasurement)>,
    pub frame: MeasurementFrame,
    /// Where the rows came from, if from ground truth (reported, not used).
    pub groundtruth_use: Option<String>,
}

impl VelocityMeasurementSource for MeasurementTable {
    fn measurement(&mut self, t_end: f64) -> Option<DisplacementMeasurement> {
        let k = self.rows.partition_point(|(t, _)| *t < t_end - 1e-9);
        self.rows
            .get(k)
            .filter(|(t, _)| (t - t_end).abs() <= 1e-9)
            .map(|(_, m)| *m)
    }

    fn frame(&self) -> MeasurementFrame {
        self.frame
    }

    fn groundtruth_use(&self) -> Option<String> {
        self.groundtruth_use.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factors::nn_velocity::{VarianceScaling, VelocityFactor};
    use icd_data::PoseSample;
    use nalgebra::{Matrix3, UnitQuaternion};

    #[test]
    fn oracle_is_the_true_mean_velocity_plus_stated_noise() {
        let gt: Vec<_> = (0..=300)
            .map(|k| {
                let t = k as f64 * 0.01;
                PoseSample {
                    t_s: t,
                    position_m: Vector3::new(2.0 * t, -t, 0.5 * t * t),
                    orientation: UnitQuaternion::identity(),
                }
            })
            .collect();
        let mut exact = OracleVelocitySource::new(&gt, 1.0, 0.0, 1);
        exact.kind = OracleKind::Displacement;
        let m = exact.measurement(2.5).unwrap();
        // z: 0.5(2.5² − 1.5²) = 2.0.
        assert!((m.displacement_m - Vector3::new(2.0, -1.0, 2.0)).norm() < 1e-9);
        assert!(exact.measurement(0.5).is_none());
        // Velocity kind: v(2.5)·1 s = (2, −1, 2.5).
        exact.kind = OracleKind::Velocity;
        let m = exact.measurement(2.5).unwrap();
        assert!(
            (m.displacement_m - Vector3::new(2.0, -1.0, 2.5)).norm() < 1e-6,
            "{}",
            m.displacement_m
        );
        let mut noisy = OracleVelocitySource::new(&gt, 1.0, 0.1, 2);
        let errs: Vec<f64> = (0..2000)
            .filter_map(|k| noisy.measurement(1.0 + (k % 200) as f64 * 0.01))
            .map(|m| m.displacement_m.x - 2.0)
            .collect();
        let var = errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64;
        assert!((var.sqrt() - 0.1).abs() < 0.006, "σ = {}", var.sqrt());
        assert!(
            (noisy.measurement(2.0).unwrap().variance_m2 - Vector3::repeat(0.01)).norm() < 1e-15
        );
    }

    /// The body-frame oracle reports `R(t)ᵀ(p(t) − p(t − Δt))` with the ground-truth attitude
    /// at the window's end; a precomputed table answers exactly the times it was made for.
    #[test]
    fn body_frame_oracle_and_table() {
        let q_at = |t: f64| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.4 * t);
        let gt: Vec<_> = (0..=300)
            .map(|k| {
                let t = k as f64 * 0.01;
                PoseSample {
                    t_s: t,
                    position_m: Vector3::new(2.0 * t, -t, 0.5 * t * t),
                    orientation: q_at(t),
                }
            })
            .collect();
        let mut o = OracleVelocitySource::new(&gt, 1.0, 0.0, 1);
        o.kind = OracleKind::Displacement;
        o.frame = MeasurementFrame::Body;
        let m = o.measurement(2.5).unwrap();
        let expect = q_at(2.5).inverse() * Vector3::new(2.0, -1.0, 2.0);
        assert!(
            (m.displacement_m - expect).norm() < 1e-9,
            "{}",
            m.displacement_m
        );
        assert_eq!(m.frame, MeasurementFrame::Body);
        assert_eq!(o.frame(), MeasurementFrame::Body);
        let mut table = o.precompute(&[0.5, 1.5, 2.5]);
        // 0.5 s has no full window before it: no row.
        assert_eq!(table.rows.len(), 2);
        assert_eq!(table.measurement(2.5), Some(m));
        assert!(table.measurement(2.4).is_none());
        assert!(table.measurement(0.5).is_none());
        assert_eq!(table.frame(), MeasurementFrame::Body);
        assert!(table.groundtruth_use().unwrap().contains("precomputed"));
        // The paper's velocity factor refuses body-frame measurements.
        let r = Matrix3::identity();
        let body = DisplacementMeasurement {
            variance_m2: Vector3::repeat(0.01),
            ..m
        };
        assert!(VelocityFactor::new(0, &body, &r, VarianceScaling::Paper, 1.0).is_none());
        let world = DisplacementMeasurement {
            frame: MeasurementFrame::World,
            ..body
        };
        assert!(VelocityFactor::new(0, &world, &r, VarianceScaling::Paper, 1.0).is_some());
    }
}
