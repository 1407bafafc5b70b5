//! Smooth trajectories fitted to real ground truth.
//!
//! Position: a uniform cubic B-spline (C²: acceleration continuous, so the simulated
//! accelerometer has no steps) fitted by least squares to every ground-truth sample.
//! Orientation: a cumulative cubic B-spline on SO(3), `R(t) = C_i Π_{j=1..3} exp(B̃_j(u) Ω_j)`
//! with `Ω_j = log(C_{i+j-1}ᵀ C_{i+j})` (the form used by OpenVINS' `BsplineSE3`, here on SO(3)
//! with its own position spline so each part has exact, cheap derivatives). Its control
//! rotations are fitted to every sample by Gauss–Newton.
//!
//! Both splines share one uniform knot vector whose spacing divides the sequence duration
//! exactly, so the fitted trajectory covers exactly the ground truth's \[first, last\] time.
//! The knot spacing (default 0.02 s) keeps the FPV dynamics (the real GT changes acceleration
//! over ~0.1 s) while averaging ten 500-Hz samples per knot interval, so the files' 1e-6
//! quantisation does not reach the derivatives (least squares over 10 samples, amplified by
//! 1/h² ≈ 2500 for acceleration: ~1e-3 m/s²).

use super::trajectory::{KinematicState, Trajectory, exp_so3, log_so3};
use crate::error::{DataError, Result};
use crate::types::PoseSample;
use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Settings of the ground-truth fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SplineConfig {
    /// Target knot spacing \[s\]; the actual spacing divides the duration exactly.
    pub knot_spacing_s: f64,
    /// Weight of the second-difference penalty on control points, relative to one sample.
    /// A tiny value only makes the normal equations definite where data is thin; it does not
    /// smooth the data measurably.
    pub smoothing_weight: f64,
    /// Gauss–Newton iterations of the rotation fit (it converges in 3–4).
    pub rotation_iterations: usize,
}

impl Default for SplineConfig {
    fn default() -> Self {
        SplineConfig {
            knot_spacing_s: 0.02,
            smoothing_weight: 1e-6,
            rotation_iterations: 6,
        }
    }
}

/// Largest number of knot intervals a fit may use. Memory and time grow linearly with it
/// (~200 bytes per interval for control points, normal equations and right-hand sides, plus
/// one Cholesky pass per Gauss–Newton step): 500 000 intervals are ~100 MB and 10 000 s at the
/// default 0.02 s spacing, 50× the longest UZH-FPV or EuRoC sequence (~180 s). A longer span
/// is a broken file (e.g. one timestamp in nanoseconds, or a ~1e9 s jump), not a flight, and
/// without the bound it would try to allocate terabytes.
pub const MAX_SPLINE_SEGMENTS: usize = 500_000;

/// Fit residuals (saved in sim.json).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    pub samples: usize,
    pub knots: usize,
    pub knot_spacing_s: f64,
    pub position_rms_m: f64,
    pub position_max_m: f64,
    pub rotation_rms_deg: f64,
    pub rotation_max_deg: f64,
}

/// A pose trajectory fitted to samples.
#[derive(Debug, Clone)]
pub struct SplineTrajectory {
    start_s: f64,
    end_s: f64,
    h_s: f64,
    segments: usize,
    /// `segments + 3` control points.
    pos_ctrl: Vec<Vector3<f64>>,
    rot_ctrl: Vec<Rotation3<f64>>,
    /// `rot_incr[i] = log(C_iᵀ C_{i+1})`.
    rot_incr: Vec<Vector3<f64>>,
}

/// Cubic uniform B-spline basis b0..b3 at u ∈ [0, 1] and its first two u-derivatives.
fn basis(u: f64) -> ([f64; 4], [f64; 4], [f64; 4]) {
    let (u2, u3) = (u * u, u * u * u);
    let om = 1.0 - u;
    (
        [
            om * om * om / 6.0,
            (3.0 * u3 - 6.0 * u2 + 4.0) / 6.0,
            (-3.0 * u3 + 3.0 * u2 + 3.0 * u + 1.0) / 6.0,
            u3 / 6.0,
        ],
        [
            -0.5 * om * om,
            1.5 * u2 - 2.0 * u,
            -1.5 * u2 + u + 0.5,
            0.5 * u2,
        ],
        [om, 3.0 * u - 2.0, 1.0 - 3.0 * u, u],
    )
}

/// Segment index and cubic B-spline basis values of one pose time.
type PoseBasis = (usize, [f64; 4]);

/// Banded symmetric positive-definite matrix with half-bandwidth 3 (cubic B-spline normal
/// equations), stored as `band[i][d] = A[i][i+d]`, and its in-place Cholesky factorisation.
struct Band3 {
    band: Vec<[f64; 4]>,
}

impl Band3 {
    fn new(n: usize) -> Self {
        Band3 {
            band: vec![[0.0; 4]; n],
        }
    }
    /// `A[i][j] += v` for `i <= j <= i + 3` (upper triangle only).
    fn add(&mut self, i: usize, j: usize, v: f64) {
        debug_assert!(i <= j && j - i <= 3);
        self.band[i][j - i] += v;
    }
    /// A = L Lᵀ, L stored in the same band layout as `L[i+d][i]` at `band[i][d]`.
    fn cholesky(mut self) -> Option<Self> {
        let n = self.band.len();
        for j in 0..n {
            let mut d = self.band[j][0];
            for k in j.saturating_sub(3)..j {
                let l = self.band[k][j - k];
                d -= l * l;
            }
            if !(d > 0.0) {
                return None;
            }
            let d = d.sqrt();
            self.band[j][0] = d;
            for i in (j + 1)..(j + 4).min(n) {
                let mut s = self.band[j][i - j];
                for k in i.saturating_sub(3)..j {
                    s -= self.band[k][i - k] * self.band[k][j - k];
                }
                self.band[j][i - j] = s / d;
            }
        }
        Some(self)
    }
    fn solve(&self, rhs: &mut [Vector3<f64>]) {
        let n = self.band.len();
        for i in 0..n {
            let mut s = rhs[i];
            for k in i.saturating_sub(3)..i {
                s -= rhs[k] * self.band[k][i - k];
            }
            rhs[i] = s / self.band[i][0];
        }
        for i in (0..n).rev() {
            let mut s = rhs[i];
            for k in (i + 1)..(i + 4).min(n) {
                s -= rhs[k] * self.band[i][k - i];
            }
            rhs[i] = s / self.band[i][0];
        }
    }
}

impl SplineTrajectory {
    /// Segment index and local parameter for a time (clamped to the domain).
    fn locate(&self, t_s: f64) -> (usize, f64) {
        let s = ((t_s - self.start_s) / self.h_s).clamp(0.0, self.segments as f64);
        let i = (s.floor() as usize).min(self.segments - 1);
        (i, s - i as f64)
    }

    /// Fits position and orientation splines to `poses` (sorted, strictly increasing times).
    pub fn fit(poses: &[PoseSample], config: &SplineConfig) -> Result<(Self, FitReport)> {
        let mut traj = Self::layout(poses, config)?;
        let (located, chol) = traj.normal_equations(poses, config.smoothing_weight)?;
        traj.fit_positions(poses, &located, &chol);
        let gt_rot: Vec<Rotation3<f64>> = poses
            .iter()
            .map(|p| p.orientation.to_rotation_matrix())
            .collect();
        traj.init_rotations(poses)?;
        traj.refine_rotations(poses, &gt_rot, &located, &chol, config.rotation_iterations);
        let report = traj.fit_report(poses, &gt_rot)?;
        Ok((traj, report))
    }

    /// Checks the poses and the knot spacing and lays out the knots: `segments` intervals of
    /// equal length over the pose times, controls zero / identity.
    fn layout(poses: &[PoseSample], config: &SplineConfig) -> Result<Self> {
        if poses.len() < 8 {
            return Err(DataError::Config(format!(
                "spline fit needs at least 8 poses, got {}",
                poses.len()
            )));
        }
        if poses.windows(2).any(|w| !(w[1].t_s > w[0].t_s)) {
            return Err(DataError::Config(
                "spline fit: pose times must increase strictly".into(),
            ));
        }
        if !(config.knot_spacing_s > 0.0) {
            return Err(DataError::Config(
                "spline knot_spacing_s must be > 0".into(),
            ));
        }
        let start_s = poses[0].t_s;
        let end_s = poses[poses.len() - 1].t_s;
        let duration = end_s - start_s;
        let wanted = (duration / config.knot_spacing_s).round();
        // `wanted` is finite and ≥ 0 here (strictly increasing finite times, spacing > 0) unless
        // it overflows; the comparison also rejects that (NaN/∞ fail `<=`).
        if !(wanted <= MAX_SPLINE_SEGMENTS as f64) {
            return Err(DataError::Config(format!(
                "spline fit: the ground truth spans {duration:.6e} s ({:.6} … {:.6} s), which needs {wanted:.3e} knot intervals of {} s, more than the limit of {MAX_SPLINE_SEGMENTS} ({:.0} s); timestamps in the wrong unit, or a corrupt time on one line?",
                start_s,
                end_s,
                config.knot_spacing_s,
                MAX_SPLINE_SEGMENTS as f64 * config.knot_spacing_s
            )));
        }
        let segments = (wanted as usize).max(1);
        let h_s = duration / segments as f64;
        let n = segments + 3;
        Ok(SplineTrajectory {
            start_s,
            end_s,
            h_s,
            segments,
            pos_ctrl: vec![Vector3::zeros(); n],
            rot_ctrl: vec![Rotation3::identity(); n],
            rot_incr: vec![Vector3::zeros(); n - 1],
        })
    }

    /// The factorised normal equations `BᵀB + λ DᵀD` (D: second differences of the controls),
    /// shared by the position solve and every rotation Gauss–Newton step (same basis), and the
    /// segment and basis values of every pose.
    fn normal_equations(
        &self,
        poses: &[PoseSample],
        lambda: f64,
    ) -> Result<(Vec<PoseBasis>, Band3)> {
        let traj = self;
        let n = traj.pos_ctrl.len();
        let mut a = Band3::new(n);
        let located: Vec<PoseBasis> = poses
            .iter()
            .map(|p| {
                let (i, u) = traj.locate(p.t_s);
                (i, basis(u).0)
            })
            .collect();
        for (i, b) in &located {
            for r in 0..4 {
                for c in r..4 {
                    a.add(i + r, i + c, b[r] * b[c]);
                }
            }
        }
        for k in 0..n - 2 {
            let d = [1.0, -2.0, 1.0];
            for r in 0..3 {
                for c in r..3 {
                    a.add(k + r, k + c, lambda * d[r] * d[c]);
                }
            }
        }
        let chol = a
            .cholesky()
            .ok_or_else(|| DataError::Config("spline normal equations are singular".into()))?;

        Ok((located, chol))
    }

    /// Position: one linear solve, positions relative to the first sample for round-off.
    fn fit_positions(&mut self, poses: &[PoseSample], located: &[PoseBasis], chol: &Band3) {
        let traj = self;
        let n = traj.pos_ctrl.len();
        let p0 = poses[0].position_m;
        let mut rhs = vec![Vector3::zeros(); n];
        for ((i, b), p) in located.iter().zip(poses) {
            for r in 0..4 {
                rhs[i + r] += (p.position_m - p0) * b[r];
            }
        }
        chol.solve(&mut rhs);
        traj.pos_ctrl = rhs.into_iter().map(|c| c + p0).collect();
    }

    /// Orientation start: control k is the ground truth at its knot time.
    fn init_rotations(&mut self, poses: &[PoseSample]) -> Result<()> {
        let traj = self;
        let n = traj.rot_ctrl.len();
        let (start_s, end_s, h_s) = (traj.start_s, traj.end_s, traj.h_s);
        for k in 0..n {
            // Control k sits at the knot t_{k-1} (= start + (k-1) h) of the standard layout.
            let t = start_s + (k as f64 - 1.0) * h_s;
            let q = crate::types::interpolate_pose(poses, t.clamp(start_s, end_s))
                .ok_or_else(|| {
                    DataError::Config(format!("spline fit: no pose to interpolate at {t} s"))
                })?
                .orientation;
            traj.rot_ctrl[k] = q.to_rotation_matrix();
        }
        // Keep neighbouring controls on the same side of the double cover is automatic for
        // rotation matrices; only increments are needed.
        traj.update_increments();
        Ok(())
    }

    /// Gauss–Newton on the body-frame residuals log(R(t)ᵀ R_gt). To first order a right
    /// perturbation δ_k of the controls moves R(t) by Σ_k b_k(u) δ_k (the cumulative form's
    /// increments telescope), so each step solves the same banded system.
    fn refine_rotations(
        &mut self,
        poses: &[PoseSample],
        gt_rot: &[Rotation3<f64>],
        located: &[PoseBasis],
        chol: &Band3,
        iterations: usize,
    ) {
        let traj = self;
        let n = traj.rot_ctrl.len();
        for _ in 0..iterations {
            let mut rhs = vec![Vector3::zeros(); n];
            for ((i, b), (p, g)) in located.iter().zip(poses.iter().zip(gt_rot)) {
                let r = traj.rotation(p.t_s);
                let res = log_so3(&(r.transpose() * g));
                for j in 0..4 {
                    rhs[i + j] += res * b[j];
                }
            }
            chol.solve(&mut rhs);
            let mut max_step = 0.0f64;
            for (c, d) in traj.rot_ctrl.iter_mut().zip(&rhs) {
                // Through a unit quaternion: re-orthonormalises without an iterative solver.
                *c = UnitQuaternion::from_rotation_matrix(&(*c * exp_so3(d))).to_rotation_matrix();
                max_step = max_step.max(d.norm());
            }
            traj.update_increments();
            if max_step < 1e-10 {
                break;
            }
        }
    }

    /// Residuals of the fit at the poses; `Err` when the fit diverged (non-finite result).
    fn fit_report(&self, poses: &[PoseSample], gt_rot: &[Rotation3<f64>]) -> Result<FitReport> {
        let traj = self;
        let n = traj.pos_ctrl.len();
        let h_s = traj.h_s;
        let (mut sp, mut mp, mut sr, mut mr) = (0.0, 0.0f64, 0.0, 0.0f64);
        for (p, g) in poses.iter().zip(gt_rot) {
            let (i, u) = traj.locate(p.t_s);
            let ep = (traj.position_at(i, u).0 - p.position_m).norm();
            let er = log_so3(&(traj.rotation(p.t_s).transpose() * g))
                .norm()
                .to_degrees();
            sp += ep * ep;
            sr += er * er;
            mp = mp.max(ep);
            mr = mr.max(er);
        }
        if !(sp.is_finite() && sr.is_finite())
            || traj
                .pos_ctrl
                .iter()
                .any(|c| !c.iter().all(|x| x.is_finite()))
        {
            return Err(DataError::Config(
                "spline fit diverged (non-finite result)".into(),
            ));
        }
        let m = poses.len() as f64;
        Ok(FitReport {
            samples: poses.len(),
            knots: n,
            knot_spacing_s: h_s,
            position_rms_m: (sp / m).sqrt(),
            position_max_m: mp,
            rotation_rms_deg: (sr / m).sqrt(),
            rotation_max_deg: mr,
        })
    }

    fn update_increments(&mut self) {
        for k in 0..self.rot_ctrl.len() - 1 {
            self.rot_incr[k] = log_so3(&(self.rot_ctrl[k].transpose() * self.rot_ctrl[k + 1]));
        }
    }

    /// Position, velocity, acceleration in segment i at u.
    fn position_at(&self, i: usize, u: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let (b, db, ddb) = basis(u);
        let (mut p, mut v, mut a) = (Vector3::zeros(), Vector3::zeros(), Vector3::zeros());
        for j in 0..4 {
            let c = &self.pos_ctrl[i + j];
            p += c * b[j];
            v += c * db[j];
            a += c * ddb[j];
        }
        (p, v / self.h_s, a / (self.h_s * self.h_s))
    }

    /// Cumulative basis B̃_1..3 and its time derivative.
    fn cumulative(&self, u: f64) -> ([f64; 3], [f64; 3]) {
        let (b, db, _) = basis(u);
        (
            [b[1] + b[2] + b[3], b[2] + b[3], b[3]],
            [
                (db[1] + db[2] + db[3]) / self.h_s,
                (db[2] + db[3]) / self.h_s,
                db[3] / self.h_s,
            ],
        )
    }

    /// Orientation at t (clamped).
    pub fn rotation(&self, t_s: f64) -> Rotation3<f64> {
        let (i, u) = self.locate(t_s);
        let (bt, _) = self.cumulative(u);
        let mut r = self.rot_ctrl[i];
        for j in 0..3 {
            r *= exp_so3(&(self.rot_incr[i + j] * bt[j]));
        }
        r
    }

    /// Orientation and body rate: with A_j = exp(B̃_j Ω_j), Rᵀ Ṙ accumulates as
    /// ω ← A_jᵀ ω + dB̃_j/dt Ω_j for j = 1, 2, 3 (each A_j turns about a fixed axis).
    fn rotation_and_rate(&self, i: usize, u: f64) -> (Rotation3<f64>, Vector3<f64>) {
        let (bt, dbt) = self.cumulative(u);
        let mut r = self.rot_ctrl[i];
        let mut w = Vector3::zeros();
        for j in 0..3 {
            let om = &self.rot_incr[i + j];
            let aj = exp_so3(&(om * bt[j]));
            r *= aj;
            w = aj.transpose() * w + om * dbt[j];
        }
        (r, w)
    }
}

impl Trajectory for SplineTrajectory {
    fn start_s(&self) -> f64 {
        self.start_s
    }
    fn end_s(&self) -> f64 {
        self.end_s
    }
    fn state(&self, t_s: f64) -> KinematicState {
        let t = t_s.clamp(self.start_s, self.end_s);
        let (i, u) = self.locate(t);
        let (p, v, a) = self.position_at(i, u);
        let (r, w) = self.rotation_and_rate(i, u);
        KinematicState {
            t_s: t,
            position_m: p,
            velocity_m_s: v,
            acceleration_m_s2: a,
            orientation: UnitQuaternion::from_rotation_matrix(&r),
            angular_velocity_rad_s: w,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::trajectory::central_difference_rate;

    /// An analytic trajectory sampled at 500 Hz and quantised like the real files.
    pub(super) fn samples(duration: f64) -> Vec<PoseSample> {
        let n = (duration * 500.0).round() as usize;
        (0..=n)
            .map(|k| {
                let t = 10.0 + k as f64 / 500.0;
                let p = Vector3::new(
                    5.0 * (0.8 * t).sin(),
                    3.0 * (1.1 * t).cos(),
                    1.0 + 0.5 * (2.0 * t).sin(),
                );
                let q = UnitQuaternion::from_scaled_axis(Vector3::new(
                    0.2 * (1.3 * t).sin(),
                    0.15 * t.cos(),
                    0.9 * t,
                ));
                let qc = q.quaternion().coords.map(|c: f64| (c * 1e6).round() / 1e6);
                PoseSample {
                    t_s: (t * 1e6).round() / 1e6,
                    position_m: p.map(|c| (c * 1e6).round() / 1e6),
                    orientation: UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(qc)),
                }
            })
            .collect()
    }

    #[test]
    fn fit_reproduces_analytic_motion_and_derivatives() {
        let poses = samples(12.0);
        let (s, rep) = SplineTrajectory::fit(&poses, &SplineConfig::default()).unwrap();
        assert!(
            rep.position_max_m < 1e-4 && rep.rotation_max_deg < 0.01,
            "{rep:?}"
        );
        assert_eq!(s.start_s(), poses[0].t_s);
        assert_eq!(s.end_s(), poses.last().unwrap().t_s);
        for k in 1..100 {
            let t = 10.0 + 0.12 * k as f64 + 0.003;
            let st = s.state(t);
            let v = Vector3::new(
                4.0 * (0.8 * t).cos(),
                -3.3 * (1.1 * t).sin(),
                1.0 * (2.0 * t).cos(),
            );
            let a = Vector3::new(
                -3.2 * (0.8 * t).sin(),
                -3.63 * (1.1 * t).cos(),
                -2.0 * (2.0 * t).sin(),
            );
            assert!(
                (st.velocity_m_s - v).norm() < 2e-3,
                "{t} {:?} {v:?}",
                st.velocity_m_s
            );
            assert!(
                (st.acceleration_m_s2 - a).norm() < 0.02,
                "{t} {:?} {a:?}",
                st.acceleration_m_s2
            );
            let fd = central_difference_rate(|t| s.state(t).orientation, t, 1e-5);
            assert!(
                (fd - st.angular_velocity_rad_s).norm() < 1e-5,
                "{fd:?} {:?}",
                st.angular_velocity_rad_s
            );
            // Against the analytic rate of the generating rotation.
            let q = |t: f64| {
                UnitQuaternion::from_scaled_axis(Vector3::new(
                    0.2 * (1.3 * t).sin(),
                    0.15 * t.cos(),
                    0.9 * t,
                ))
            };
            let w_true = central_difference_rate(q, t, 1e-5);
            assert!(
                (w_true - st.angular_velocity_rad_s).norm() < 2e-3,
                "{w_true:?} {:?} {rep:?}",
                st.angular_velocity_rad_s
            );
        }
    }

    #[test]
    fn absurd_time_spans_are_rejected_before_allocating() {
        // Eight poses over 1e9 s: 5e10 knot intervals at the default spacing.
        let mut poses = samples(1.0)[..8].to_vec();
        for (k, p) in poses.iter_mut().enumerate() {
            p.t_s = 1e9 * k as f64 / 7.0;
        }
        let e = SplineTrajectory::fit(&poses, &SplineConfig::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("1.000000e9 s") && e.contains("500000"), "{e}");
        // The bound counts intervals, not seconds: on a 1 s spacing 1000 s fit and 500 001 s
        // (500 001 intervals) do not.
        let cfg = SplineConfig {
            knot_spacing_s: 1.0,
            ..SplineConfig::default()
        };
        let span = |d: f64| {
            let mut p = samples(1.0)[..8].to_vec();
            for (k, q) in p.iter_mut().enumerate() {
                q.t_s = d * k as f64 / 7.0;
            }
            p
        };
        assert!(SplineTrajectory::fit(&span(1000.0), &cfg).is_ok());
        let e = SplineTrajectory::fit(&span(500_001.0), &cfg).unwrap_err();
        assert!(e.to_string().contains("more than the limit"), "{e}");
    }

    #[test]
    fn rejects_too_few_or_unsorted_poses() {
        let mut poses = samples(1.0);
        assert!(SplineTrajectory::fit(&poses[..5], &SplineConfig::default()).is_err());
        poses.swap(3, 4);
        assert!(SplineTrajectory::fit(&poses, &SplineConfig::default()).is_err());
    }
}
