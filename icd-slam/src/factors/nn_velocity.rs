//! ICD-Net's velocity residual, its measurement sources and the world-to-SLAM alignment.
//!
//! Owns: the [`VelocityFactor`] `r = v_i − R_W→SLAM·d/Δt`, the [`VelocityMeasurementSource`]
//! trait through which the network and the oracle plug in identically, the
//! [`OracleVelocitySource`] (ground-truth velocity plus Gaussian noise of a stated σ), and the
//! Procrustes alignment [`procrustes_rotation`]. It must not run the network (icd-model does)
//! or decide when factors enter the window (the estimator does).
//!
//! Reading of the paper (DESIGN.md §2): `d` is the network's displacement over the **1-s window
//! ending at frame i**, so `Δt = 1 s` and `d/Δt` is the mean velocity of that second, used as a
//! measurement of `v_i`. Information: the paper uses `diag(1/σ²_d)` directly
//! ([`VarianceScaling::Paper`], the default). [`VarianceScaling::Propagated`] uses the variance of
//! `d/Δt`, `σ²_d/Δt²`; at `Δt = 1 s` the two coincide numerically, and the choice is explicit so a
//! different window length cannot silently change the weighting. `scale` multiplies the variance
//! in both modes (1 by default) for sensitivity studies.

use super::{FrameFactor, Linearization};
use crate::preintegration::O_V;
use crate::state::{FRAME_DIM, FrameState};
use icd_data::interpolate_pose;
use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// The frame a displacement measurement is expressed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MeasurementFrame {
    /// The ground-truth (gravity-aligned) world of the IMU data: the paper's network output. The
    /// runner maps it into the SLAM world with the Procrustes `R_W→SLAM`, which needs
    /// ground-truth rotations at run time.
    World,
    /// The body frame at the window's end, `R_endᵀ(p_end − p_start)`: needs no ground truth.
    Body,
}

/// One displacement measurement: over `[t_end − window_s, t_end]`, in `frame`, with per-axis
/// variance (in the same frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisplacementMeasurement {
    pub t_end: f64,
    pub window_s: f64,
    pub displacement_m: Vector3<f64>,
    pub variance_m2: Vector3<f64>,
    pub frame: MeasurementFrame,
}

/// Anything that yields displacement measurements for windows ending at a time: the network
/// (icd-model inference over the IMU log) or the oracle.
pub trait VelocityMeasurementSource {
    /// The measurement for the window ending at `t_end`, or `None` when unavailable (outside
    /// the data, or outside the interval where the network factors are active).
    fn measurement(&mut self, t_end: f64) -> Option<DisplacementMeasurement>;

    /// The measurement for the window ending at `t_end`, given the estimator's attitude of the
    /// body at `t_end` (`q_slam_body`: body → SLAM world, gravity-aligned like VINS's world,
    /// from the IMU propagation of the newest frame). A body-frame network needs it for its
    /// gravity input (icd-model's `predict_body_one`); sources that do not use it keep the
    /// default, [`measurement`](Self::measurement). The runner always calls this one.
    fn measurement_at_attitude(
        &mut self,
        t_end: f64,
        _q_slam_body: &UnitQuaternion<f64>,
    ) -> Option<DisplacementMeasurement> {
        self.measurement(t_end)
    }

    /// Told once by the runner, before the first query, which `t_end` interval it will query
    /// (`RunConfig::nn_active_fraction` of the IMU span). The runner gates its queries itself;
    /// a source may use this to bound precomputation. Default: ignored.
    fn set_active_interval(&mut self, _active: (f64, f64)) {}

    /// The frame of this source's measurements (decides whether the runner needs the
    /// ground-truth Procrustes alignment). Default: the paper's world frame.
    fn frame(&self) -> MeasurementFrame {
        MeasurementFrame::World
    }

    /// How this source uses ground truth while the estimator runs, for the run summary
    /// (`None`: it does not, e.g. the network).
    fn groundtruth_use(&self) -> Option<String> {
        None
    }
}

/// How a displacement variance becomes a velocity information (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VarianceScaling {
    /// `Ω = diag(1/σ²_d)` as in the paper.
    Paper,
    /// `Ω = diag(Δt²/σ²_d)`, the variance of `d/Δt`.
    Propagated,
}

/// `r = sqrt_info ⊙ (v_i − v_meas)` with `v_meas = R_W→SLAM·d/Δt`.
#[derive(Debug, Clone)]
pub struct VelocityFactor {
    pub slot: usize,
    pub v_meas: Vector3<f64>,
    pub sqrt_info: Vector3<f64>,
}

impl VelocityFactor {
    /// Builds the factor; `None` for a non-positive or non-finite variance or window.
    pub fn new(
        slot: usize,
        m: &DisplacementMeasurement,
        r_slam_world: &Matrix3<f64>,
        scaling: VarianceScaling,
        scale: f64,
    ) -> Option<Self> {
        // The paper's factor reads a world-frame displacement; a body-frame one would need the
        // window-end attitude, which is the displacement factor's job.
        if !(m.window_s > 0.0)
            || !m.displacement_m.iter().all(|x| x.is_finite())
            || m.frame != MeasurementFrame::World
        {
            return None;
        }
        let var_v = match scaling {
            VarianceScaling::Paper => m.variance_m2 * scale,
            VarianceScaling::Propagated => m.variance_m2 * (scale / (m.window_s * m.window_s)),
        };
        if !var_v.iter().all(|x| x.is_finite() && *x > 0.0) {
            return None;
        }
        Some(Self {
            slot,
            v_meas: r_slam_world * m.displacement_m / m.window_s,
            sqrt_info: var_v.map(|x| 1.0 / x.sqrt()),
        })
    }
}

impl VelocityFactor {
    /// Whitened residual `Σ^-½·(v_i − v_meas)`; its Jacobian is `diag(sqrt_info)` on `v_i`.
    fn residual(&self, states: &[FrameState]) -> Vector3<f64> {
        (states[self.slot].v - self.v_meas).component_mul(&self.sqrt_info)
    }
}

impl FrameFactor for VelocityFactor {
    fn frames(&self) -> Vec<usize> {
        vec![self.slot]
    }
    fn linearize(&self, states: &[FrameState]) -> Option<Linearization> {
        let r = self.residual(states);
        let mut j = DMatrix::zeros(3, FRAME_DIM);
        for k in 0..3 {
            j[(k, O_V + k)] = self.sqrt_info[k];
        }
        Some(Linearization {
            residual: DVector::from_column_slice(r.as_slice()),
            jacobians: vec![j],
        })
    }
    fn name(&self) -> &'static str {
        "nn_velocity"
    }
    fn cost(&self, states: &[FrameState]) -> Option<f64> {
        let r = self.residual(states);
        Some(0.5 * r.norm_squared())
    }
    /// `J` is diagonal on the velocity block: three entries of `JᵀJ` and `Jᵀr` (the generic
    /// path allocates a 3×15 Jacobian and two dynamic products per evaluation).
    fn accumulate(
        &self,
        states: &[FrameState],
        hxx: &mut DMatrix<f64>,
        gx: &mut DVector<f64>,
    ) -> Option<f64> {
        let r = self.residual(states);
        let o = self.slot * FRAME_DIM + O_V;
        for k in 0..3 {
            let s = self.sqrt_info[k];
            gx[o + k] += s * r[k];
            hxx[(o + k, o + k)] += s * s;
        }
        Some(0.5 * r.norm_squared())
    }
}

/// What the oracle reports as the displacement of the window ending at `t`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OracleKind {
    /// `v_true(t)·Δt`: the ground-truth velocity at the frame (the issue's "ground-truth
    /// velocity plus Gaussian noise"); the velocity factor is then an unbiased measurement of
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
/// times, `runner::frame_times_imu`). Holds no ground truth: a run fed by it proves that nothing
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

/// `R_W→SLAM` from rotation pairs by Procrustes (DESIGN.md §2):
/// `M = Σ_k R^k_IMU→SLAM · R^k_GT→IMU`, `M = U·S·Vᵀ`, `R = U·diag(1, 1, det(U·Vᵀ))·Vᵀ`.
/// Pairs are `(R_slam_imu, R_imu_gt)` (i.e. the estimator's orientation and the inverse of the
/// ground-truth orientation at the same instant). `None` for no pairs or a degenerate SVD.
pub fn procrustes_rotation(pairs: &[(Matrix3<f64>, Matrix3<f64>)]) -> Option<Rotation3<f64>> {
    if pairs.is_empty() {
        return None;
    }
    let m: Matrix3<f64> = pairs.iter().map(|(a, b)| a * b).sum();
    if !m.iter().all(|x| x.is_finite()) {
        return None;
    }
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let d = (u * vt).determinant().signum();
    let r = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt;
    Some(Rotation3::from_matrix_unchecked(r))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factors::test_support::{
        check_direct_accumulate, check_frame_factor, random_state, rng,
    };
    use crate::geometry::exp_so3;
    use icd_data::PoseSample;
    use nalgebra::UnitQuaternion;

    #[test]
    fn jacobian_and_weighting() {
        let m = DisplacementMeasurement {
            t_end: 3.0,
            window_s: 1.0,
            displacement_m: Vector3::new(1.0, 2.0, 3.0),
            variance_m2: Vector3::new(0.04, 0.01, 0.25),
            frame: MeasurementFrame::World,
        };
        let r = exp_so3(&Vector3::new(0.0, 0.0, 0.7))
            .to_rotation_matrix()
            .into_inner();
        let f = VelocityFactor::new(0, &m, &r, VarianceScaling::Paper, 1.0).unwrap();
        let mut g = rng(1);
        let states = [random_state(&mut g, 0.0), random_state(&mut g, 0.1)];
        check_frame_factor(&f, &states[..1]);
        check_direct_accumulate(&f, &states);
        let f1 = VelocityFactor {
            slot: 1,
            ..f.clone()
        };
        check_direct_accumulate(&f1, &states);
        assert!((f.sqrt_info - Vector3::new(5.0, 10.0, 2.0)).norm() < 1e-12);
        assert!((f.v_meas - r * m.displacement_m).norm() < 1e-12);
        // A half-second window: the paper weighting ignores Δt, the propagated one does not.
        let half = DisplacementMeasurement { window_s: 0.5, ..m };
        let p = VelocityFactor::new(0, &half, &r, VarianceScaling::Paper, 1.0).unwrap();
        let q = VelocityFactor::new(0, &half, &r, VarianceScaling::Propagated, 1.0).unwrap();
        assert!((p.sqrt_info - Vector3::new(5.0, 10.0, 2.0)).norm() < 1e-12);
        // Var(d/Δt) = σ²/Δt²: a shorter window gives a *less* certain velocity.
        assert!((q.sqrt_info - Vector3::new(2.5, 5.0, 1.0)).norm() < 1e-12);
        assert!((p.v_meas - r * m.displacement_m * 2.0).norm() < 1e-12);
        let bad = DisplacementMeasurement {
            variance_m2: Vector3::new(0.0, 1.0, 1.0),
            ..m
        };
        assert!(VelocityFactor::new(0, &bad, &r, VarianceScaling::Paper, 1.0).is_none());
    }

    /// The recovered rotation equals the true one from noisy pairs, and is a proper rotation
    /// even when the plain SVD solution would be a reflection.
    #[test]
    fn procrustes_recovers_the_alignment() {
        let truth = exp_so3(&Vector3::new(0.1, -0.2, 1.3))
            .to_rotation_matrix()
            .into_inner();
        let mut g = rng(5);
        let pairs: Vec<_> = (0..20)
            .map(|k| {
                let r_gt_imu = random_state(&mut g, k as f64)
                    .q
                    .to_rotation_matrix()
                    .into_inner();
                let noise = exp_so3(&(random_state(&mut g, 0.0).p * 0.005))
                    .to_rotation_matrix()
                    .into_inner();
                // R_slam_imu = truth · R_gt_imu (+ noise); pair = (R_slam_imu, R_imu_gt).
                (truth * r_gt_imu * noise, r_gt_imu.transpose())
            })
            .collect();
        let r = procrustes_rotation(&pairs).unwrap();
        let err =
            UnitQuaternion::from_rotation_matrix(&r).angle_to(&UnitQuaternion::from_matrix(&truth));
        assert!(err < 0.01, "{err}");
        assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
        assert!(procrustes_rotation(&[]).is_none());
        let refl = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
        let r = procrustes_rotation(&[(refl, Matrix3::identity())]).unwrap();
        assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
    }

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
