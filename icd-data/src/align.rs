//! Umeyama (1991) alignment of matched position pairs, SE(3) or Sim(3), with the semantics of
//! evo 1.38.1 (`core/geometry.py::umeyama_alignment`): x = source (estimate), y = destination
//! (reference), reflection fixed on the smallest singular value, failure when fewer than two
//! singular values exceed machine epsilon.
//!
//! The one implementation of the workspace: `experiments::ape` (evo-compatible APE, tested
//! against evo's numbers to 1e-9) and `icd_slam::ape` (the runner's quick self-check) both
//! call it. It lives here because the crate order icd-data → icd-train → icd-slam →
//! experiments lets both reach this crate and neither reach the other.

use nalgebra::{Matrix3, Matrix4, Vector3};
use serde::Serialize;

/// Why an alignment is not possible (sizes differ, no points, degenerate geometry).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct AlignError(pub String);

/// A similarity transform `p ↦ s·R·p + t`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sim3 {
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
    pub scale: f64,
}

impl Sim3 {
    pub fn identity() -> Self {
        Sim3 {
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
            scale: 1.0,
        }
    }
    /// `s·R·p + t`.
    pub fn transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * (self.scale * p) + self.translation
    }
    /// The 4×4 matrix `[s·R t; 0 1]` (evo's `lie.sim3(r, t, s)`).
    pub fn matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(self.rotation * self.scale));
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }
}

/// Umeyama (1991) least-squares similarity mapping `src` onto `dst`: minimises
/// `Σ‖dst_i − (c·R·src_i + t)‖²` with `c = 1` unless `with_scale`.
/// Fails, as evo does, when fewer than two singular values of the cross-covariance exceed
/// machine epsilon (collinear or coincident points: the rotation is not determined).
pub fn umeyama(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    with_scale: bool,
) -> Result<Sim3, AlignError> {
    if src.len() != dst.len() {
        return Err(AlignError(format!(
            "Umeyama needs point sets of equal size ({} vs {})",
            src.len(),
            dst.len()
        )));
    }
    if src.is_empty() {
        return Err(AlignError("Umeyama needs at least one point pair".into()));
    }
    let n = src.len() as f64;
    let mean_x = src.iter().sum::<Vector3<f64>>() / n;
    let mean_y = dst.iter().sum::<Vector3<f64>>() / n;
    let sigma_x = src.iter().map(|x| (x - mean_x).norm_squared()).sum::<f64>() / n;
    let mut cov = Matrix3::zeros();
    for (x, y) in src.iter().zip(dst) {
        cov += (y - mean_y) * (x - mean_x).transpose();
    }
    cov /= n;
    // `SVD::new` sorts the singular values in descending order, so the reflection fix below
    // flips the direction of the smallest one, as in Umeyama's eq. 43 and numpy's SVD.
    let svd = nalgebra::linalg::SVD::new(cov, true, true);
    let (u, v_t) = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => (u, v_t),
        _ => return Err(AlignError("SVD of the cross-covariance failed".into())),
    };
    let d = svd.singular_values;
    let rank = d.iter().filter(|&&s| s > f64::EPSILON).count();
    if rank < 2 {
        return Err(AlignError(format!(
            "degenerate cross-covariance (rank {rank} < 2: the {} associated positions are \
             coincident or collinear), Umeyama alignment is not possible",
            src.len()
        )));
    }
    let mut s = Matrix3::identity();
    if u.determinant() * v_t.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let rotation = refine_rotation(u * s * v_t, &cov);
    let scale = if with_scale {
        // tr(D·S) = tr(Rᵀ·C) for the exact rotation; the refined rotation gives it more
        // accurately than the SVD's singular values and signs.
        (rotation.transpose() * cov).trace() / sigma_x
    } else {
        1.0
    };
    if !scale.is_finite() || scale <= 0.0 {
        return Err(AlignError(format!(
            "Umeyama scale is not positive ({scale})"
        )));
    }
    let translation = mean_y - scale * (rotation * mean_x);
    Ok(Sim3 {
        rotation,
        translation,
        scale,
    })
}

/// `vee` of the skew-symmetric part of `m`: zero exactly when `m` is symmetric (at the Umeyama
/// optimum `Rᵀ·C` is symmetric, so this measures how far a rotation is from it).
pub fn skew_part(m: &Matrix3<f64>) -> Vector3<f64> {
    0.5 * Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    )
}

/// Newton refinement of the Umeyama rotation. At the optimum `Rᵀ·C = V·S·D·Vᵀ` is symmetric.
/// nalgebra's SVD leaves an asymmetry of ~1e-13·‖C‖ where LAPACK (numpy, hence evo) leaves
/// ~1e-15·‖C‖; when the second singular value is small (a short, nearly straight stretch, e.g.
/// with `n_to_align`) that error divided by it becomes a rotation error of ~1e-10 rad and
/// metre-level lever arms turn it into ~1e-9 m. Two or three steps of
/// `R ← R·exp([w]×)`, with `w` solving the linearised `skew(Rᵀ C) = 0`, bring the asymmetry
/// to rounding level. A step that does not reduce the asymmetry is not taken.
fn refine_rotation(mut r: Matrix3<f64>, cov: &Matrix3<f64>) -> Matrix3<f64> {
    for _ in 0..4 {
        let m = r.transpose() * cov;
        let g = skew_part(&m);
        if g.norm() <= 4.0 * f64::EPSILON * m.norm() {
            break;
        }
        // R = R0·(I + [w]×) gives Rᵀ C = M − [w]× M, so skew(Rᵀ C) = g − J w.
        let mut jac = Matrix3::zeros();
        for k in 0..3 {
            let e = Vector3::ith(k, 1.0);
            jac.set_column(k, &skew_part(&(e.cross_matrix() * m)));
        }
        let Some(w) = jac.lu().solve(&g) else { break };
        if w.norm().is_nan() || w.norm() >= 1e-6 {
            break; // not a small correction: the SVD result is not near a regular optimum
        }
        let next = r * nalgebra::Rotation3::new(w).into_inner();
        if skew_part(&(next.transpose() * cov)).norm() >= g.norm() {
            break;
        }
        r = next;
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn recovers_a_known_similarity_and_rejects_collinear_points() {
        let rot = Rotation3::from_euler_angles(0.3, -0.4, 1.1).into_inner();
        let t = Vector3::new(1.0, -2.0, 0.5);
        let src: Vec<_> = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [0.0, 0.0, 3.0],
            [1.0, 1.0, 1.0],
        ]
        .iter()
        .map(|p| Vector3::from(*p))
        .collect();
        let dst: Vec<_> = src.iter().map(|p| 2.5 * (rot * p) + t).collect();
        let sim = umeyama(&src, &dst, true).unwrap();
        assert!((sim.rotation - rot).norm() < 1e-12 && (sim.scale - 2.5).abs() < 1e-12);
        assert!((sim.translation - t).norm() < 1e-12);
        for (s, d) in src.iter().zip(&dst) {
            assert!((sim.transform_point(s) - d).norm() < 1e-12);
        }
        let se3 = umeyama(&src, &dst, false).unwrap();
        assert_eq!(se3.scale, 1.0);
        assert!((se3.rotation - rot).norm() < 1e-12);
        let line: Vec<_> = (0..4).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        assert!(
            umeyama(&line, &line, false)
                .unwrap_err()
                .0
                .contains("degenerate")
        );
        assert!(umeyama(&src, &dst[..2], false).is_err());
        assert!(umeyama(&[], &[], false).is_err());
    }

    #[test]
    fn planar_mirror_gives_a_proper_rotation_not_a_reflection() {
        // Planar points onto themselves: the cross-covariance has rank 2, so the sign of the
        // SVD's third axis is arbitrary and the determinant correction must give the identity,
        // not the reflection through the plane.
        let src: Vec<_> = [
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, -2.0, 0.0],
        ]
        .iter()
        .map(|p| Vector3::from(*p))
        .collect();
        let sim = umeyama(&src, &src, false).unwrap();
        assert!((sim.rotation.determinant() - 1.0).abs() < 1e-12);
        assert!((sim.rotation - Matrix3::identity()).norm() < 1e-12);
    }
}
