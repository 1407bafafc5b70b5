//! Monocular reprojection with inverse depth anchored at the feature's first observation
//! (VINS `factor/projectionTwoFrameOneCamFactor.cpp`, without the time-offset term).
//!
//! Chain: `P_ci = pts_i/ρ`, `P_bi = ric·P_ci + tic`, `P_w = R_i·P_bi + p_i`,
//! `P_bj = R_jᵀ(P_w − p_j)`, `P_cj = ricᵀ(P_bj − tic)`, residual
//! `r = sqrt_info·((P_cj/z).xy − pts_j.xy)`.
//!
//! Weight: `sqrt_info = 1/σ` on the normalised plane; VINS's `FOCAL_LENGTH/1.5 = 460/1.5` is the
//! default (`EstimatorConfig`). The Huber loss (`ceres::HuberLoss(1.0)`) is applied by the
//! solver to the whitened residual.
//!
//! Deviation: the time offset `td` is not estimated (VINS `estimate_td`); the camera timestamps
//! are shifted by the calibrated offset once, so `pts_td = pts`.

use crate::geometry::skew;
use crate::state::FrameState;
use nalgebra::{Isometry3, Matrix2x3, Matrix3, SMatrix, Vector2, Vector3};

/// Camera-to-body extrinsics `T_imu_cam` as VINS's `ric`, `tic`. Held constant (VINS
/// `estimate_extrinsic 0`).
#[derive(Debug, Clone, Copy)]
pub struct Extrinsics {
    pub ric: Matrix3<f64>,
    pub tic: Vector3<f64>,
}

impl Extrinsics {
    pub fn from_isometry(imu_from_cam: &Isometry3<f64>) -> Self {
        Self {
            ric: imu_from_cam.rotation.to_rotation_matrix().into_inner(),
            tic: imu_from_cam.translation.vector,
        }
    }
}

/// One observation `j` of a feature anchored at slot `i`.
#[derive(Debug, Clone, Copy)]
pub struct ProjectionFactor {
    pub i: usize,
    pub j: usize,
    /// Index into the problem's inverse depths.
    pub landmark: usize,
    /// Normalised coordinates `[x, y, 1]` in the anchor and target frames.
    pub pts_i: Vector3<f64>,
    pub pts_j: Vector3<f64>,
    pub sqrt_info: f64,
}

/// Whitened residual and Jacobians w.r.t. `[δp_i, δθ_i]`, `[δp_j, δθ_j]` and `ρ`.
#[derive(Debug, Clone, Copy)]
pub struct ProjectionJacobians {
    pub residual: Vector2<f64>,
    pub j_i: SMatrix<f64, 2, 6>,
    pub j_j: SMatrix<f64, 2, 6>,
    pub j_rho: Vector2<f64>,
}

/// Points closer than this in front of the target camera are not evaluated \[m\].
pub const MIN_DEPTH_M: f64 = 1e-3;

/// The rotation matrices of one frame, computed once per evaluation of the window and shared by
/// every projection that touches the frame (instead of one quaternion-to-matrix conversion and
/// up to three quaternion rotations per projection).
#[derive(Debug, Clone, Copy)]
pub struct FramePose {
    pub p: Vector3<f64>,
    /// `R_i` (body to world).
    pub r: Matrix3<f64>,
    /// `ricᵀ·R_iᵀ` (world to camera rotation).
    pub ric_t_r_t: Matrix3<f64>,
}

impl FramePose {
    pub fn new(x: &FrameState, ext: &Extrinsics) -> Self {
        let r = x.q.to_rotation_matrix().into_inner();
        Self {
            p: x.p,
            r,
            ric_t_r_t: ext.ric.transpose() * r.transpose(),
        }
    }
}

/// What every projection from anchor frame `i` into target frame `j` shares, computed once per
/// evaluation of the window for each frame pair that has projections (a window has ~10² pairs
/// but ~10³ projections): the rigid transform camera i → camera j and the rotation body i →
/// camera j. With it a projection's point costs one 3×3 product instead of four
/// (`point_in_target_at`), and its Jacobians two fewer.
#[derive(Debug, Clone, Copy)]
pub struct PairPose {
    /// `R_cj_ci = ricᵀ·R_jᵀ·R_i·ric`.
    pub r_cj_ci: Matrix3<f64>,
    /// `t_cj_ci = ricᵀ·(R_jᵀ·(R_i·tic + p_i − p_j) − tic)`.
    pub t_cj_ci: Vector3<f64>,
    /// `ricᵀ·R_jᵀ·R_i` (body i → camera j).
    pub r_cj_bi: Matrix3<f64>,
}

impl PairPose {
    pub fn new(pi: &FramePose, pj: &FramePose, ext: &Extrinsics) -> Self {
        let r_cj_bi = pj.ric_t_r_t * pi.r;
        Self {
            r_cj_ci: r_cj_bi * ext.ric,
            t_cj_ci: pj.ric_t_r_t * (pi.r * ext.tic + (pi.p - pj.p)) - ext.ric.tr_mul(&ext.tic),
            r_cj_bi,
        }
    }
}

impl ProjectionFactor {
    /// Whitened residual of the point `P_cj` in the target camera; `None` closer than
    /// `MIN_DEPTH_M`.
    #[inline]
    fn residual_of(&self, p_cj: &Vector3<f64>) -> Option<Vector2<f64>> {
        let z = p_cj.z;
        if z < MIN_DEPTH_M {
            return None;
        }
        Some(self.sqrt_info * (Vector2::new(p_cj.x / z, p_cj.y / z) - self.pts_j.xy()))
    }

    /// `d(xy/z)/dP_cj`, scaled by the weight (VINS `reduce`).
    #[inline]
    fn reduce(&self, p_cj: &Vector3<f64>) -> Matrix2x3<f64> {
        let z = p_cj.z;
        self.sqrt_info
            * Matrix2x3::new(
                1.0 / z,
                0.0,
                -p_cj.x / (z * z),
                0.0,
                1.0 / z,
                -p_cj.y / (z * z),
            )
    }

    /// `P_cj` from the pair's transform, or `None` for a non-positive inverse depth.
    #[inline]
    fn point_in_target_pair(&self, pair: &PairPose, rho: f64) -> Option<Vector3<f64>> {
        if !(rho > 0.0 && rho.is_finite()) {
            return None;
        }
        Some(pair.r_cj_ci * (self.pts_i / rho) + pair.t_cj_ci)
    }

    /// [`Self::residual`] from the pair's cached transform (what the solver's cost uses).
    #[inline]
    pub fn residual_pair(&self, pair: &PairPose, rho: f64) -> Option<Vector2<f64>> {
        self.residual_of(&self.point_in_target_pair(pair, rho)?)
    }

    /// [`Self::linearize`] from the pair's cached transform and the target frame's pose (what the
    /// solver's linearisation uses). Same chain as [`Self::linearize_at`]; the products that only
    /// depend on the frames come from `pair`, and the depth column is
    /// `reduce·R_cj_ci·(−pts_i/ρ²)` (`= reduce·ricᵀR_jᵀR_i·ric·(−pts_i/ρ²)`).
    #[inline]
    pub fn linearize_pair(
        &self,
        pair: &PairPose,
        pj: &FramePose,
        rho: f64,
        ext: &Extrinsics,
    ) -> Option<ProjectionJacobians> {
        let p_cj = self.point_in_target_pair(pair, rho)?;
        let residual = self.residual_of(&p_cj)?;
        let reduce = self.reduce(&p_cj);
        let p_ci = self.pts_i / rho;
        let p_bi = ext.ric * p_ci + ext.tic;
        let p_bj = ext.ric * p_cj + ext.tic;
        let a = reduce * pj.ric_t_r_t;
        let a_ri = reduce * pair.r_cj_bi;
        let mut j_i = SMatrix::<f64, 2, 6>::zeros();
        j_i.fixed_view_mut::<2, 3>(0, 0).copy_from(&a);
        j_i.fixed_view_mut::<2, 3>(0, 3)
            .copy_from(&(a_ri * -skew(&p_bi)));
        let mut j_j = SMatrix::<f64, 2, 6>::zeros();
        j_j.fixed_view_mut::<2, 3>(0, 0).copy_from(&(-a));
        j_j.fixed_view_mut::<2, 3>(0, 3)
            .copy_from(&(reduce * ext.ric.transpose() * skew(&p_bj)));
        let j_rho = reduce * (pair.r_cj_ci * (-p_ci / rho));
        Some(ProjectionJacobians {
            residual,
            j_i,
            j_j,
            j_rho,
        })
    }

    /// The point in the target camera, or `None` for a non-positive inverse depth.
    pub fn point_in_target(
        &self,
        xi: &FrameState,
        xj: &FrameState,
        rho: f64,
        ext: &Extrinsics,
    ) -> Option<Vector3<f64>> {
        self.point_in_target_at(&FramePose::new(xi, ext), &FramePose::new(xj, ext), rho, ext)
            .map(|(_, p)| p)
    }

    /// `(P_bi, P_cj)` from cached frame poses; `None` for a non-positive inverse depth.
    fn point_in_target_at(
        &self,
        pi: &FramePose,
        pj: &FramePose,
        rho: f64,
        ext: &Extrinsics,
    ) -> Option<(Vector3<f64>, Vector3<f64>)> {
        if !(rho > 0.0 && rho.is_finite()) {
            return None;
        }
        let p_bi = ext.ric * (self.pts_i / rho) + ext.tic;
        let p_w = pi.r * p_bi + pi.p;
        // P_cj = ricᵀ(R_jᵀ(P_w − p_j) − tic).
        Some((
            p_bi,
            pj.ric_t_r_t * (p_w - pj.p) - ext.ric.transpose() * ext.tic,
        ))
    }

    /// Whitened residual only (for cost evaluation and outlier rejection).
    pub fn residual(
        &self,
        xi: &FrameState,
        xj: &FrameState,
        rho: f64,
        ext: &Extrinsics,
    ) -> Option<Vector2<f64>> {
        self.residual_at(&FramePose::new(xi, ext), &FramePose::new(xj, ext), rho, ext)
    }

    /// [`Self::residual`] from cached frame poses.
    pub fn residual_at(
        &self,
        pi: &FramePose,
        pj: &FramePose,
        rho: f64,
        ext: &Extrinsics,
    ) -> Option<Vector2<f64>> {
        let (_, p) = self.point_in_target_at(pi, pj, rho, ext)?;
        self.residual_of(&p)
    }

    /// Residual and analytic Jacobians; `None` if the point is behind the target camera.
    pub fn linearize(
        &self,
        xi: &FrameState,
        xj: &FrameState,
        rho: f64,
        ext: &Extrinsics,
    ) -> Option<ProjectionJacobians> {
        self.linearize_at(&FramePose::new(xi, ext), &FramePose::new(xj, ext), rho, ext)
    }

    /// [`Self::linearize`] from cached frame poses.
    pub fn linearize_at(
        &self,
        pi: &FramePose,
        pj: &FramePose,
        rho: f64,
        ext: &Extrinsics,
    ) -> Option<ProjectionJacobians> {
        let (p_bi, p_cj) = self.point_in_target_at(pi, pj, rho, ext)?;
        let residual = self.residual_of(&p_cj)?;
        let reduce = self.reduce(&p_cj);
        let ric_t = ext.ric.transpose();
        // P_bj = ric·P_cj + tic (the chain of the module doc, inverted).
        let p_bj = ext.ric * p_cj + ext.tic;
        // reduce·ricᵀ·R_jᵀ, and the same times R_i: shared by the position, rotation and depth
        // columns.
        let a = reduce * pj.ric_t_r_t;
        let a_ri = a * pi.r;
        let mut j_i = SMatrix::<f64, 2, 6>::zeros();
        j_i.fixed_view_mut::<2, 3>(0, 0).copy_from(&a);
        j_i.fixed_view_mut::<2, 3>(0, 3)
            .copy_from(&(a_ri * -skew(&p_bi)));
        let mut j_j = SMatrix::<f64, 2, 6>::zeros();
        j_j.fixed_view_mut::<2, 3>(0, 0).copy_from(&(-a));
        j_j.fixed_view_mut::<2, 3>(0, 3)
            .copy_from(&(reduce * ric_t * skew(&p_bj)));
        let j_rho = a_ri * (ext.ric * (-self.pts_i / (rho * rho)));
        Some(ProjectionJacobians {
            residual,
            j_i,
            j_j,
            j_rho,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factors::test_support::{random_state, rng};
    use crate::state::FrameTangent;
    use crate::synthetic::forward_camera;
    use nalgebra::{DMatrix, DVector};

    /// Builds a visible observation of a world point from two random poses.
    fn setup(seed: u64) -> (FrameState, FrameState, f64, ProjectionFactor, Extrinsics) {
        let mut r = rng(seed);
        let ext = Extrinsics::from_isometry(&forward_camera());
        let xi = random_state(&mut r, 0.0);
        let mut xj = random_state(&mut r, 0.1);
        // Put frame j near frame i so the point is in front of both cameras.
        xj.p = xi.p + (xj.p - xi.p) * 0.1;
        xj.q = xi.q
            * crate::geometry::exp_so3(&(crate::geometry::log_so3(&(xi.q.inverse() * xj.q)) * 0.1));
        let pts_i = Vector3::new(0.1, -0.2, 1.0);
        let rho = 0.25;
        let f = ProjectionFactor {
            i: 0,
            j: 1,
            landmark: 0,
            pts_i,
            pts_j: Vector3::new(0.0, 0.0, 1.0),
            sqrt_info: 460.0 / 1.5,
        };
        let pc = f.point_in_target(&xi, &xj, rho, &ext).unwrap();
        assert!(pc.z > 1.0);
        // Observation slightly off the true projection, so the residual is non-zero.
        let f = ProjectionFactor {
            pts_j: Vector3::new(pc.x / pc.z + 0.01, pc.y / pc.z - 0.02, 1.0),
            ..f
        };
        (xi, xj, rho, f, ext)
    }

    #[test]
    fn jacobians_match_finite_differences() {
        for seed in 0..5 {
            let (xi, xj, rho, f, ext) = setup(seed);
            let lin = f.linearize(&xi, &xj, rho, &ext).unwrap();
            let mut j = DMatrix::zeros(2, 13);
            j.view_mut((0, 0), (2, 6)).copy_from(&lin.j_i);
            j.view_mut((0, 6), (2, 6)).copy_from(&lin.j_j);
            j.view_mut((0, 12), (2, 1)).copy_from(&lin.j_rho);
            let fun = |d: &DVector<f64>| {
                let mut di = FrameTangent::zeros();
                let mut dj = FrameTangent::zeros();
                di.fixed_rows_mut::<6>(0).copy_from(&d.rows(0, 6));
                dj.fixed_rows_mut::<6>(0).copy_from(&d.rows(6, 6));
                let r = f
                    .residual(&xi.retract(&di), &xj.retract(&dj), rho + d[12], &ext)
                    .unwrap();
                DVector::from_column_slice(r.as_slice())
            };
            crate::assert_jacobian!("projection", fun, j);
        }
    }

    /// The pair-cached path (what the solver uses) against the uncached one and against finite
    /// differences of its own residual.
    #[test]
    fn pair_path_matches_the_uncached_path_and_finite_differences() {
        for seed in 0..5 {
            let (xi, xj, rho, f, ext) = setup(seed);
            let (pi, pj) = (FramePose::new(&xi, &ext), FramePose::new(&xj, &ext));
            let pair = PairPose::new(&pi, &pj, &ext);
            let r0 = f.residual(&xi, &xj, rho, &ext).unwrap();
            let r1 = f.residual_pair(&pair, rho).unwrap();
            assert!((r0 - r1).norm() < 1e-9 * (1.0 + r0.norm()), "{r0} {r1}");
            let l0 = f.linearize(&xi, &xj, rho, &ext).unwrap();
            let l1 = f.linearize_pair(&pair, &pj, rho, &ext).unwrap();
            let close = |a: &[f64], b: &[f64]| {
                let scale = a.iter().map(|x| x.abs()).fold(1.0, f64::max);
                a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-10 * scale)
            };
            assert!(close(l0.residual.as_slice(), l1.residual.as_slice()));
            assert!(
                close(l0.j_i.as_slice(), l1.j_i.as_slice()),
                "{} {}",
                l0.j_i,
                l1.j_i
            );
            assert!(
                close(l0.j_j.as_slice(), l1.j_j.as_slice()),
                "{} {}",
                l0.j_j,
                l1.j_j
            );
            assert!(close(l0.j_rho.as_slice(), l1.j_rho.as_slice()));

            let mut j = DMatrix::zeros(2, 13);
            j.view_mut((0, 0), (2, 6)).copy_from(&l1.j_i);
            j.view_mut((0, 6), (2, 6)).copy_from(&l1.j_j);
            j.view_mut((0, 12), (2, 1)).copy_from(&l1.j_rho);
            let fun = |d: &DVector<f64>| {
                let mut di = FrameTangent::zeros();
                let mut dj = FrameTangent::zeros();
                di.fixed_rows_mut::<6>(0).copy_from(&d.rows(0, 6));
                dj.fixed_rows_mut::<6>(0).copy_from(&d.rows(6, 6));
                let pi = FramePose::new(&xi.retract(&di), &ext);
                let pj = FramePose::new(&xj.retract(&dj), &ext);
                let r = f
                    .residual_pair(&PairPose::new(&pi, &pj, &ext), rho + d[12])
                    .unwrap();
                DVector::from_column_slice(r.as_slice())
            };
            crate::assert_jacobian!("projection (pair)", fun, j);
            // Refused like the uncached path.
            assert!(f.residual_pair(&pair, -0.1).is_none());
            assert!(f.linearize_pair(&pair, &pj, f64::NAN, &ext).is_none());
        }
    }

    #[test]
    fn exact_observation_has_zero_residual_and_bad_depth_is_refused() {
        let (xi, xj, rho, f, ext) = setup(11);
        let pc = f.point_in_target(&xi, &xj, rho, &ext).unwrap();
        let exact = ProjectionFactor {
            pts_j: pc / pc.z,
            ..f
        };
        assert!(exact.residual(&xi, &xj, rho, &ext).unwrap().norm() < 1e-9);
        assert!(f.linearize(&xi, &xj, -0.1, &ext).is_none());
        assert!(f.linearize(&xi, &xj, f64::NAN, &ext).is_none());
    }
}
