//! The alignment of world-frame NN measurements to the SLAM world.
//!
//! Owns [`procrustes_rotation`] (`R_W→SLAM` from rotation pairs) and [`FrameAlignment`], the
//! runner's state of that alignment over the first frames of a window: world-frame
//! measurements wait for `frames_needed` rotation pairs (the estimator's orientation against
//! the ground-truth one), body-frame ones for the same number of frames without any pair.
//! It must not read ground truth itself (the caller hands over the pose at the frame) or set
//! the estimator's rotation (the caller applies what [`FrameAlignment::observe`] returns).

use super::MeasurementFrame;
use icd_data::PoseSample;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// `R_W→SLAM` from rotation pairs by Procrustes (orthogonal Procrustes / Kabsch):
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

/// `R_W→SLAM` restricted to a rotation about gravity: both worlds are gravity-aligned (the
/// estimator's by its initialization, the ground truth's by its motion-capture frame), so the
/// only unknown between them is a yaw. With `M` as in [`procrustes_rotation`], the yaw that
/// maximises `tr(R_z(ψ)ᵀ·M)` is `ψ = atan2(M₁₀ − M₀₁, M₀₀ + M₁₁)`. Why: the full rotation also
/// absorbs the estimator's *tilt* error over the first frames (up to 0.05 rad after the
/// visual-inertial initializer, which the window later corrects), and a world-frame
/// displacement of ~10 m rotated by it is ~0.5 m off vertically for the rest of the run.
/// `None` as for [`procrustes_rotation`].
pub fn yaw_procrustes_rotation(pairs: &[(Matrix3<f64>, Matrix3<f64>)]) -> Option<Rotation3<f64>> {
    if pairs.is_empty() {
        return None;
    }
    let m: Matrix3<f64> = pairs.iter().map(|(a, b)| a * b).sum();
    let (s, c) = (m[(1, 0)] - m[(0, 1)], m[(0, 0)] + m[(1, 1)]);
    if !(s.is_finite() && c.is_finite()) || s.hypot(c) == 0.0 {
        return None;
    }
    Some(Rotation3::from_axis_angle(&Vector3::z_axis(), s.atan2(c)))
}

/// Which rotation [`FrameAlignment`] fits between the ground-truth world and the SLAM world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WorldAlignment {
    /// A full rotation ([`procrustes_rotation`]): the paper's.
    Rotation,
    /// A yaw about gravity ([`yaw_procrustes_rotation`]).
    Yaw,
}

/// Whether the NN measurements of a run may enter the window yet, and the rotation pairs that
/// decide it for world-frame measurements.
#[derive(Debug, Clone)]
pub struct FrameAlignment {
    /// The frame of the run's measurements (`None`: no source, never aligned).
    frame: Option<MeasurementFrame>,
    frames_needed: usize,
    pairs: Vec<(Matrix3<f64>, Matrix3<f64>)>,
    aligned: bool,
    fit: WorldAlignment,
}

impl FrameAlignment {
    /// Alignment of measurements in `frame` after `frames_needed` frames
    /// (`RunConfig::procrustes_frames`), a full rotation (the paper's).
    pub fn new(frame: Option<MeasurementFrame>, frames_needed: usize) -> Self {
        Self {
            frame,
            frames_needed,
            pairs: Vec::new(),
            aligned: false,
            fit: WorldAlignment::Rotation,
        }
    }

    /// The same with the rotation `fit` fits.
    pub fn with_fit(mut self, fit: WorldAlignment) -> Self {
        self.fit = fit;
        self
    }

    /// True once measurements may enter the window.
    pub fn is_aligned(&self) -> bool {
        self.aligned
    }

    /// Called after each processed frame (`processed` frames so far, `q_newest` the newest
    /// state's orientation, `groundtruth` the ground-truth pose at the frame, read only for
    /// world-frame measurements). Returns `R_W→SLAM` when the world alignment is found at
    /// this frame. Body-frame measurements need no rotation; they wait the same number of
    /// frames, so that both frames start their factors at the same time.
    pub fn observe(
        &mut self,
        processed: usize,
        q_newest: &UnitQuaternion<f64>,
        groundtruth: impl FnOnce() -> Option<PoseSample>,
    ) -> Option<Matrix3<f64>> {
        if self.aligned {
            return None;
        }
        match self.frame {
            None => None,
            Some(MeasurementFrame::Body) => {
                self.aligned = processed >= self.frames_needed;
                None
            }
            Some(MeasurementFrame::World) => {
                if let Some(g) = groundtruth() {
                    self.pairs.push((
                        q_newest.to_rotation_matrix().into_inner(),
                        g.orientation.inverse().to_rotation_matrix().into_inner(),
                    ));
                }
                let fit = match self.fit {
                    WorldAlignment::Rotation => procrustes_rotation,
                    WorldAlignment::Yaw => yaw_procrustes_rotation,
                };
                if self.pairs.len() >= self.frames_needed
                    && let Some(r) = fit(&self.pairs)
                {
                    self.aligned = true;
                    return Some(r.into_inner());
                }
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factors::test_support::{random_state, rng};
    use crate::geometry::exp_so3;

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

    /// The yaw fit recovers a pure yaw from noisy pairs, and from pairs whose SLAM attitudes
    /// carry a common tilt error it still returns the yaw (the full fit absorbs the tilt).
    #[test]
    fn yaw_procrustes_recovers_the_yaw_and_ignores_a_tilt_error() {
        let yaw = exp_so3(&Vector3::new(0.0, 0.0, -2.4))
            .to_rotation_matrix()
            .into_inner();
        let tilt = exp_so3(&Vector3::new(0.04, -0.03, 0.0))
            .to_rotation_matrix()
            .into_inner();
        let mut g = rng(8);
        let pairs: Vec<_> = (0..10)
            .map(|k| {
                let r_gt_imu = random_state(&mut g, k as f64)
                    .q
                    .to_rotation_matrix()
                    .into_inner();
                (tilt * yaw * r_gt_imu, r_gt_imu.transpose())
            })
            .collect();
        let angle = |r: &Rotation3<f64>| {
            UnitQuaternion::from_rotation_matrix(r).angle_to(&UnitQuaternion::from_matrix(&yaw))
        };
        let r_yaw = yaw_procrustes_rotation(&pairs).unwrap();
        let r_full = procrustes_rotation(&pairs).unwrap();
        assert!(angle(&r_yaw) < 2e-3, "yaw fit off by {}", angle(&r_yaw));
        assert!(
            angle(&r_full) > 0.04,
            "the full fit takes the tilt: {}",
            angle(&r_full)
        );
        // A tilted direction stays tilted only in the full fit.
        let z = Vector3::z();
        assert!(((r_yaw * z) - z).norm() < 1e-12);
        assert!(yaw_procrustes_rotation(&[]).is_none());
    }

    /// World-frame measurements align after `frames_needed` pairs (frames without ground truth
    /// add none), body-frame ones after as many frames, and a run without a source never.
    #[test]
    fn alignment_waits_for_its_frames() {
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3);
        let pose = |t| PoseSample {
            t_s: t,
            position_m: Vector3::zeros(),
            orientation: UnitQuaternion::identity(),
        };
        let mut world = FrameAlignment::new(Some(MeasurementFrame::World), 2);
        assert!(world.observe(1, &q, || Some(pose(0.0))).is_none());
        assert!(world.observe(2, &q, || None).is_none());
        let r = world.observe(3, &q, || Some(pose(0.1))).unwrap();
        assert!((r - q.to_rotation_matrix().into_inner()).norm() < 1e-12);
        assert!(world.is_aligned());
        assert!(world.observe(4, &q, || Some(pose(0.2))).is_none());
        let mut body = FrameAlignment::new(Some(MeasurementFrame::Body), 2);
        assert!(body.observe(1, &q, || unreachable!()).is_none());
        assert!(!body.is_aligned());
        assert!(body.observe(2, &q, || unreachable!()).is_none());
        assert!(body.is_aligned());
        let mut none = FrameAlignment::new(None, 0);
        assert!(none.observe(5, &q, || unreachable!()).is_none());
        assert!(!none.is_aligned());
    }
}
