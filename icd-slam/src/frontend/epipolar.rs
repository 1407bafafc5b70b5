//! Two-view geometry of the visual front-end: essential and fundamental matrices, epipolar
//! distances, RANSAC on the fundamental matrix (the outlier rejection of VINS's `rejectWithF`),
//! and homography fitting.
//!
//! Convention throughout: a correspondence is `(x0, x1)` with `x0` in view 0 (previous frame or
//! left camera) and `x1` in view 1, and a fundamental/essential matrix `F` satisfies
//! `x1ᵀ F x0 = 0` (homogeneous `x = (u, v, 1)`), the same order as OpenCV's
//! `findFundamentalMat(points1 = x0, points2 = x1)`. A homography maps `x1 ~ H x0`.

use nalgebra::{DMatrix, Matrix3, Rotation3, SMatrix, SVector, Vector2, Vector3};

/// VINS-Fusion's `FOCAL_LENGTH`: `rejectWithF` reprojects lifted points into a virtual pinhole
/// with this focal length \[px\] and the image centre as principal point (see
/// `CameraModel::to_virtual_pinhole`) before RANSAC, so one pixel threshold fits every camera.
pub const VINS_FOCAL_LENGTH_PX: f64 = 460.0;
/// VINS-Fusion's `F_THRESHOLD` \[px in the virtual pinhole\] for `cv::findFundamentalMat`.
pub const VINS_F_THRESHOLD_PX: f64 = 1.0;
/// The RANSAC confidence VINS-Fusion passes to `cv::findFundamentalMat`.
pub const VINS_F_CONFIDENCE: f64 = 0.99;
/// Iteration cap of [`fundamental_ransac`], OpenCV's default `maxIters` for
/// `findFundamentalMat`.
pub const MAX_RANSAC_ITERATIONS: usize = 1000;

/// Sample size of the 8-point algorithm.
const EIGHT: usize = 8;
/// A linear system is treated as degenerate when its second-smallest singular value is below
/// this fraction of the largest (a null space of dimension ≥ 2: collinear points, coincident
/// points, a homography-degenerate scene for F). Exact generic data gives ratios ≳ 1e-3;
/// degenerate data gives ~1e-16.
const DEGENERATE_SINGULAR_RATIO: f64 = 1e-9;

/// Essential matrix `E = [t]ₓ R` of the relative pose `p_c1 = R p_c0 + t` (`R = r_c1_c0`,
/// `t = t_c1_c0`: pose of camera 0 in camera 1), so that normalized image points satisfy
/// `x1ᵀ E x0 = 0` (x = (X/Z, Y/Z, 1)). Scale follows `t`.
pub fn essential_from_relative(r_c1_c0: &Rotation3<f64>, t_c1_c0: &Vector3<f64>) -> Matrix3<f64> {
    t_c1_c0.cross_matrix() * r_c1_c0.matrix()
}

/// Fundamental matrix `F = K1⁻ᵀ E K0⁻¹` for undistorted pixel coordinates (`K · (x, y, 1)`, as
/// `CameraModel::undistort_pixel` gives), same `x1ᵀ F x0 = 0` convention. `None` if a `K` is
/// singular.
pub fn fundamental_from_essential(
    e: &Matrix3<f64>,
    k0: &Matrix3<f64>,
    k1: &Matrix3<f64>,
) -> Option<Matrix3<f64>> {
    let k0_inv = k0.try_inverse()?;
    let k1_inv = k1.try_inverse()?;
    Some(k1_inv.transpose() * e * k0_inv)
}

/// Distance of `x1` from its epipolar line `l1 = F x0`, in the units of `x1` (pixels for a
/// fundamental matrix on pixels, normalized units for an essential matrix). 0 if `x0` is the
/// epipole and the constraint holds trivially; infinite if `l1` is degenerate otherwise.
pub fn epipolar_line_distance(f: &Matrix3<f64>, x0: &Vector2<f64>, x1: &Vector2<f64>) -> f64 {
    point_line_distance(&(f * x0.push(1.0)), x1)
}

/// Symmetric epipolar distance: the larger of the distances of `x1` from `F x0` and of `x0`
/// from `Fᵀ x1`, in the units of the inputs. This is the inlier test of OpenCV's
/// `findFundamentalMat` RANSAC (maximum of the two squared one-sided distances against the
/// squared threshold), used by [`fundamental_ransac`].
pub fn epipolar_distance(f: &Matrix3<f64>, x0: &Vector2<f64>, x1: &Vector2<f64>) -> f64 {
    epipolar_distance_sq(f, x0, x1).sqrt()
}

/// Sampson distance, the first-order approximation of the geometric (reprojection) distance of
/// a correspondence to the epipolar constraint: `|x1ᵀ F x0| / √((F x0)₁² + (F x0)₂² +
/// (Fᵀ x1)₁² + (Fᵀ x1)₂²)`, in the units of the inputs. It satisfies
/// `1/sampson² = 1/d1² + 1/d0²` with the two one-sided line distances.
pub fn sampson_distance(f: &Matrix3<f64>, x0: &Vector2<f64>, x1: &Vector2<f64>) -> f64 {
    let h0 = x0.push(1.0);
    let h1 = x1.push(1.0);
    let l1 = f * h0;
    let l0 = f.transpose() * h1;
    let e = h1.dot(&l1);
    let g2 = l1.x * l1.x + l1.y * l1.y + l0.x * l0.x + l0.y * l0.y;
    if e == 0.0 {
        0.0
    } else if g2 > 0.0 {
        e.abs() / g2.sqrt()
    } else {
        f64::INFINITY
    }
}

/// Fundamental matrix by RANSAC, for the role of `cv::findFundamentalMat(x0, x1, FM_RANSAC,
/// threshold_px, confidence)` in VINS's `rejectWithF`: minimal samples of 8 correspondences
/// solved with the Hartley-normalised 8-point algorithm and the rank-2 constraint (OpenCV uses
/// the 7-point solver), inliers by [`epipolar_distance`] ≤ `threshold_px` (OpenCV's test),
/// models ranked by the MSAC cost Σ min(d², threshold²) rather than the bare inlier count (a
/// count cannot tell an exact model from one that stretches to take in an extra outlier), the
/// iteration count adapted to the best model's inlier ratio for `confidence` (at most
/// [`MAX_RANSAC_ITERATIONS`]), and every new best model refitted by least squares on its
/// inliers (local optimisation, also at a half and a quarter of the threshold; kept only where
/// the cost drops), so the returned model is a refit on its inliers. Deterministic for a
/// `seed`.
///
/// For VINS's semantics pass points mapped by `CameraModel::to_virtual_pinhole(uv,
/// VINS_FOCAL_LENGTH_PX)` and `VINS_F_THRESHOLD_PX`, `VINS_F_CONFIDENCE`.
///
/// Returns `F` (unit Frobenius norm, largest-magnitude entry positive) and the inlier mask.
/// `None` for mismatched lengths, fewer than 8 correspondences, non-finite points, a threshold
/// that is not positive and finite, a confidence outside (0, 1), or when no sample gives a
/// model with at least 8 inliers — which includes degenerate data such as collinear points or
/// correspondences related by a homography (a pure rotation, a stationary camera or a planar
/// scene), where F is not determined; a tracker should then keep its tracks, as no epipolar
/// test is possible.
pub fn fundamental_ransac(
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
    threshold_px: f64,
    confidence: f64,
    seed: u64,
) -> Option<(Matrix3<f64>, Vec<bool>)> {
    let n = x0.len();
    if n != x1.len() || n < EIGHT || !all_finite(x0) || !all_finite(x1) {
        return None;
    }
    if !(threshold_px > 0.0 && threshold_px.is_finite() && confidence > 0.0 && confidence < 1.0) {
        return None;
    }
    let threshold_sq = threshold_px * threshold_px;
    let score = |f: &Matrix3<f64>| -> Score {
        let mut s = Score {
            inliers: 0,
            cost: 0.0,
        };
        for (a, b) in x0.iter().zip(x1) {
            let d2 = epipolar_distance_sq(f, a, b);
            if d2 <= threshold_sq {
                s.inliers += 1;
                s.cost += d2;
            } else {
                s.cost += threshold_sq;
            }
        }
        s
    };

    // Local optimisation: least-squares refits on the points within the threshold and within
    // half and a quarter of it (the tighter sets shed an outlier a contaminated sample pulled
    // in), each kept only if it lowers the cost; repeated while one does.
    let refit_on_inliers = |mut f: Matrix3<f64>, mut s: Score| -> (Matrix3<f64>, Score) {
        for _ in 0..5 {
            let mut improved = false;
            for fraction in [1.0, 0.25, 0.0625] {
                let inliers: Vec<usize> = (0..n)
                    .filter(|&i| {
                        epipolar_distance_sq(&f, &x0[i], &x1[i]) <= fraction * threshold_sq
                    })
                    .collect();
                let Some(refit) = eight_point(x0, x1, &inliers) else {
                    continue;
                };
                let rs = score(&refit);
                if rs.better_than(&s) {
                    // Only a real gain (a changed inlier set or cost) is worth another round.
                    improved |= rs.inliers != s.inliers || rs.cost < s.cost * (1.0 - 1e-6);
                    (f, s) = (refit, rs);
                }
            }
            if !improved {
                break;
            }
        }
        (f, s)
    };

    let mut rng = SplitMix64::new(seed);
    let mut indices: Vec<usize> = (0..n).collect();
    let mut best: Option<(Matrix3<f64>, Score)> = None;
    let mut max_iterations = MAX_RANSAC_ITERATIONS;
    let mut iteration = 0;
    while iteration < max_iterations {
        iteration += 1;
        // Partial Fisher–Yates: the first 8 entries become a uniform sample without repeats.
        for k in 0..EIGHT {
            let j = k + rng.below(n - k);
            indices.swap(k, j);
        }
        let Some(f) = eight_point(x0, x1, &indices[..EIGHT]) else {
            continue;
        };
        let s = score(&f);
        if best.as_ref().is_none_or(|(_, b)| s.better_than(b)) {
            // Local optimisation (LO-RANSAC): refit the new best on its inliers, which turns a
            // sample with a near-miss into the model its inliers support.
            let (f, s) = refit_on_inliers(f, s);
            max_iterations = max_iterations.min(ransac_iterations_needed(
                s.inliers as f64 / n as f64,
                confidence,
            ));
            best = Some((f, s));
        }
    }
    let (f, s) = best?;
    if s.inliers < EIGHT {
        return None;
    }
    let mask = x0
        .iter()
        .zip(x1)
        .map(|(a, b)| epipolar_distance_sq(&f, a, b) <= threshold_sq)
        .collect();
    Some((f, mask))
}

/// Least-squares fundamental matrix from all correspondences (Hartley-normalised 8-point with
/// the rank-2 constraint), unit Frobenius norm with its largest-magnitude entry positive. `None`
/// for mismatched lengths, fewer than 8 or non-finite points, or degenerate data.
pub fn fundamental_eight_point(x0: &[Vector2<f64>], x1: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    if x0.len() != x1.len() || !all_finite(x0) || !all_finite(x1) {
        return None;
    }
    let all: Vec<usize> = (0..x0.len()).collect();
    eight_point(x0, x1, &all)
}

/// Homography `x1 ~ H x0` fitted to all correspondences: Hartley-normalised DLT (algebraic least
/// squares), then Levenberg–Marquardt on the one-sided transfer error
/// [`homography_transfer_error`] (kept only where it lowers that error). Scaled so that
/// `H[(2, 2)] = 1` when that entry is not negligible, else to unit Frobenius norm. `None` for
/// mismatched lengths, fewer than 4 or non-finite points, or degenerate configurations (three
/// of four points collinear, all points collinear, coincident points).
pub fn fit_homography(x0: &[Vector2<f64>], x1: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    let (t0, t1, h_hat) = homography_dlt_normalized(x0, x1)?;
    let h_hat = if x0.len() > 4 {
        let n0: Vec<Vector2<f64>> = x0.iter().map(|p| apply_similarity(&t0, p)).collect();
        let n1: Vec<Vector2<f64>> = x1.iter().map(|p| apply_similarity(&t1, p)).collect();
        refine_homography_transfer(&h_hat, &n0, &n1)
    } else {
        h_hat
    };
    let h = t1.try_inverse()? * h_hat * t0;
    scale_homography(&h)
}

/// One-sided transfer error `‖x1 − π(H x0)‖` in the units of `x1`; infinite when `H x0` is at
/// infinity.
pub fn homography_transfer_error(h: &Matrix3<f64>, x0: &Vector2<f64>, x1: &Vector2<f64>) -> f64 {
    let p = h * x0.push(1.0);
    if p.z.abs() <= f64::MIN_POSITIVE {
        return f64::INFINITY;
    }
    let d = (x1 - p.xy() / p.z).norm();
    if d.is_finite() { d } else { f64::INFINITY }
}

#[derive(Debug, Clone, Copy)]
struct Score {
    inliers: usize,
    /// Σ min(d², threshold²), the MSAC cost.
    cost: f64,
}

impl Score {
    /// MSAC order: lower truncated cost wins, then more inliers.
    fn better_than(&self, other: &Score) -> bool {
        self.cost < other.cost || (self.cost == other.cost && self.inliers > other.inliers)
    }
}

/// Iterations for probability `confidence` of drawing one all-inlier sample of 8 at inlier
/// ratio `w`: ⌈ln(1 − confidence) / ln(1 − w⁸)⌉, capped.
fn ransac_iterations_needed(w: f64, confidence: f64) -> usize {
    let p_good = w.powi(EIGHT as i32);
    if p_good >= 1.0 {
        return 1;
    }
    let denom = (-p_good).ln_1p();
    if denom.is_nan() || denom >= 0.0 {
        return MAX_RANSAC_ITERATIONS;
    }
    let k = ((1.0 - confidence).ln() / denom).ceil();
    if k.is_finite() && k >= 1.0 {
        (k as usize).min(MAX_RANSAC_ITERATIONS)
    } else {
        MAX_RANSAC_ITERATIONS
    }
}

fn all_finite(p: &[Vector2<f64>]) -> bool {
    p.iter().all(|v| v.x.is_finite() && v.y.is_finite())
}

fn point_line_distance(l: &Vector3<f64>, p: &Vector2<f64>) -> f64 {
    point_line_distance_sq(l, p).sqrt()
}

fn point_line_distance_sq(l: &Vector3<f64>, p: &Vector2<f64>) -> f64 {
    let e = l.x * p.x + l.y * p.y + l.z;
    let g2 = l.x * l.x + l.y * l.y;
    if e == 0.0 {
        0.0
    } else if g2 > 0.0 {
        e * e / g2
    } else {
        f64::INFINITY
    }
}

fn epipolar_distance_sq(f: &Matrix3<f64>, x0: &Vector2<f64>, x1: &Vector2<f64>) -> f64 {
    let d1 = point_line_distance_sq(&(f * x0.push(1.0)), x1);
    let d0 = point_line_distance_sq(&(f.transpose() * x1.push(1.0)), x0);
    d1.max(d0)
}

/// Hartley's normalisation: the similarity moving the points' centroid to the origin and their
/// mean distance from it to √2. `None` if the points coincide.
fn hartley_normalization<'a>(
    points: impl Iterator<Item = &'a Vector2<f64>> + Clone,
) -> Option<Matrix3<f64>> {
    let (mut sum, mut count) = (Vector2::zeros(), 0usize);
    for p in points.clone() {
        sum += p;
        count += 1;
    }
    if count == 0 {
        return None;
    }
    let c = sum / count as f64;
    let mean_dist = points.map(|p| (p - c).norm()).sum::<f64>() / count as f64;
    if !mean_dist.is_finite() || mean_dist <= 0.0 {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean_dist;
    Some(Matrix3::new(
        s,
        0.0,
        -s * c.x,
        0.0,
        s,
        -s * c.y,
        0.0,
        0.0,
        1.0,
    ))
}

fn apply_similarity(t: &Matrix3<f64>, p: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(
        t.m11 * p.x + t.m12 * p.y + t.m13,
        t.m21 * p.x + t.m22 * p.y + t.m23,
    )
}

/// Right singular vector of the smallest singular value of `a` (rows padded to at least 9),
/// `None` if the second-smallest singular value is negligible (null space of dimension ≥ 2).
fn null_vector_9(a: DMatrix<f64>) -> Option<SVector<f64, 9>> {
    if a.nrows() <= 9 {
        // Fixed size (no allocation in the RANSAC loop): the rows, zero-padded to 9.
        let mut sq = SMatrix::<f64, 9, 9>::zeros();
        sq.view_mut((0, 0), (a.nrows(), 9)).copy_from(&a);
        let svd = sq.svd(false, true);
        return smallest_right_singular_vector(svd.singular_values.as_slice(), &svd.v_t?);
    }
    let svd = a.svd(false, true);
    let v_t = svd.v_t?;
    let v_t = SMatrix::<f64, 9, 9>::from_iterator(v_t.iter().copied());
    smallest_right_singular_vector(svd.singular_values.as_slice(), &v_t)
}

fn smallest_right_singular_vector(sv: &[f64], v_t: &SMatrix<f64, 9, 9>) -> Option<SVector<f64, 9>> {
    if sv.len() != 9 || !sv.iter().all(|s| s.is_finite()) {
        return None;
    }
    let mut order: [usize; 9] = std::array::from_fn(|i| i);
    order.sort_by(|&i, &j| sv[i].total_cmp(&sv[j]));
    let (smallest, second, largest) = (order[0], order[1], order[8]);
    if sv[second] <= DEGENERATE_SINGULAR_RATIO * sv[largest] {
        return None;
    }
    Some(v_t.row(smallest).transpose())
}

/// Hartley-normalised 8-point algorithm on the correspondences `indices` (at least 8), with the
/// rank-2 constraint; the result has unit Frobenius norm, largest-magnitude entry positive.
fn eight_point(
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
    indices: &[usize],
) -> Option<Matrix3<f64>> {
    if indices.len() < EIGHT {
        return None;
    }
    let t0 = hartley_normalization(indices.iter().map(|&i| &x0[i]))?;
    let t1 = hartley_normalization(indices.iter().map(|&i| &x1[i]))?;
    let mut a = DMatrix::<f64>::zeros(indices.len(), 9);
    for (row, &i) in indices.iter().enumerate() {
        let p = apply_similarity(&t0, &x0[i]);
        let q = apply_similarity(&t1, &x1[i]);
        // x1ᵀ F x0 = Σ F_rc q_r p_c with F row-major in the unknown vector.
        let coeffs = [
            q.x * p.x,
            q.x * p.y,
            q.x,
            q.y * p.x,
            q.y * p.y,
            q.y,
            p.x,
            p.y,
            1.0,
        ];
        for (c, v) in coeffs.iter().enumerate() {
            a[(row, c)] = *v;
        }
    }
    let f = null_vector_9(a)?;
    let f_hat = Matrix3::from_row_slice(f.as_slice());
    // Rank 2: the closest singular matrix in Frobenius norm.
    let mut svd = f_hat.svd(true, true);
    let (imin, _) = svd.singular_values.argmin();
    svd.singular_values[imin] = 0.0;
    let f_hat = svd.recompose().ok()?;
    normalize_sign_and_scale(&(t1.transpose() * f_hat * t0))
}

fn normalize_sign_and_scale(m: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let norm = m.norm();
    if !norm.is_finite() || norm <= 0.0 {
        return None;
    }
    let (imax, _) = m.iamax_full();
    let sign = if m[imax] < 0.0 { -1.0 } else { 1.0 };
    Some(m * (sign / norm))
}

/// Normalised DLT: returns the two Hartley similarities and `Ĥ` in normalized coordinates
/// (`x̂1 ~ Ĥ x̂0`), after the degeneracy checks.
fn homography_dlt_normalized(
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
) -> Option<(Matrix3<f64>, Matrix3<f64>, Matrix3<f64>)> {
    let n = x0.len();
    if n != x1.len() || n < 4 || !all_finite(x0) || !all_finite(x1) {
        return None;
    }
    let t0 = hartley_normalization(x0.iter())?;
    let t1 = hartley_normalization(x1.iter())?;
    let mut a = DMatrix::<f64>::zeros(2 * n, 9);
    for i in 0..n {
        let p = apply_similarity(&t0, &x0[i]);
        let q = apply_similarity(&t1, &x1[i]);
        // Two rows of q × (H p) = 0.
        let r0 = [0.0, 0.0, 0.0, -p.x, -p.y, -1.0, q.y * p.x, q.y * p.y, q.y];
        let r1 = [p.x, p.y, 1.0, 0.0, 0.0, 0.0, -q.x * p.x, -q.x * p.y, -q.x];
        for c in 0..9 {
            a[(2 * i, c)] = r0[c];
            a[(2 * i + 1, c)] = r1[c];
        }
    }
    let h = null_vector_9(a)?;
    let h_hat = Matrix3::from_row_slice(h.as_slice());
    // A rank-deficient solution maps the plane onto a line: three of four points collinear.
    let norm = h_hat.norm();
    let det = h_hat.determinant();
    if det.is_nan() || det.abs() <= 1e-8 * norm * norm * norm {
        return None;
    }
    Some((t0, t1, h_hat))
}

/// Levenberg–Marquardt on Σ ‖x1 − π(Ĥ x0)‖² over the 8 entries of `Ĥ / Ĥ₂₂`, in Hartley
/// coordinates (the similarity on x1 is isotropic, so this minimises the pixel transfer error
/// too). Returns the input if it cannot improve it.
fn refine_homography_transfer(
    h_hat: &Matrix3<f64>,
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
) -> Matrix3<f64> {
    let norm = h_hat.norm();
    if h_hat.m33.is_nan() || h_hat.m33.abs() <= 1e-3 * norm {
        return *h_hat;
    }
    let h0 = h_hat / h_hat.m33;
    let to_params = |h: &Matrix3<f64>| {
        SVector::<f64, 8>::from_column_slice(&[
            h.m11, h.m12, h.m13, h.m21, h.m22, h.m23, h.m31, h.m32,
        ])
    };
    let from_params =
        |p: &SVector<f64, 8>| Matrix3::new(p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], 1.0);
    let cost = |h: &Matrix3<f64>| -> f64 {
        let mut c = 0.0;
        for (a, b) in x0.iter().zip(x1) {
            let w = h.m31 * a.x + h.m32 * a.y + h.m33;
            if w.is_nan() || w.abs() <= 1e-12 {
                return f64::INFINITY;
            }
            let u = (h.m11 * a.x + h.m12 * a.y + h.m13) / w;
            let v = (h.m21 * a.x + h.m22 * a.y + h.m23) / w;
            c += (u - b.x).powi(2) + (v - b.y).powi(2);
        }
        c
    };
    let mut p = to_params(&h0);
    let mut c = cost(&h0);
    if !c.is_finite() {
        return *h_hat;
    }
    let mut lambda = 1e-6;
    for _ in 0..20 {
        let h = from_params(&p);
        let mut jtj = SMatrix::<f64, 8, 8>::zeros();
        let mut jtr = SVector::<f64, 8>::zeros();
        for (a, b) in x0.iter().zip(x1) {
            let w = h.m31 * a.x + h.m32 * a.y + 1.0;
            let u = (h.m11 * a.x + h.m12 * a.y + h.m13) / w;
            let v = (h.m21 * a.x + h.m22 * a.y + h.m23) / w;
            let (ax, ay) = (a.x / w, a.y / w);
            let iw = 1.0 / w;
            let ju = SVector::<f64, 8>::from_column_slice(&[
                ax,
                ay,
                iw,
                0.0,
                0.0,
                0.0,
                -u * ax,
                -u * ay,
            ]);
            let jv = SVector::<f64, 8>::from_column_slice(&[
                0.0,
                0.0,
                0.0,
                ax,
                ay,
                iw,
                -v * ax,
                -v * ay,
            ]);
            jtj += ju * ju.transpose() + jv * jv.transpose();
            jtr += ju * (u - b.x) + jv * (v - b.y);
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut damped = jtj;
            for d in 0..8 {
                damped[(d, d)] += lambda * jtj[(d, d)].max(1e-12);
            }
            let Some(chol) = damped.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let step = chol.solve(&(-jtr));
            let candidate = p + step;
            let cc = cost(&from_params(&candidate));
            if cc < c {
                let rel = (c - cc) / c.max(f64::MIN_POSITIVE);
                p = candidate;
                c = cc;
                lambda = (lambda * 0.1).max(1e-12);
                improved = rel > 1e-12;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    from_params(&p)
}

fn scale_homography(h: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let norm = h.norm();
    if !norm.is_finite() || norm <= 0.0 || !h.iter().all(|v| v.is_finite()) {
        return None;
    }
    if h.m33.abs() > 1e-12 * norm {
        Some(h / h.m33)
    } else {
        Some(h / norm)
    }
}

/// SplitMix64 (Steele, Lea & Flood): a tiny, well-mixed 64-bit generator; RANSAC needs only
/// reproducible, uniform-enough indices.
struct SplitMix64(u64);

impl SplitMix64 {
    fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (`n ≥ 1`) by the multiply-high reduction; bias < n / 2⁶⁴.
    fn below(&mut self, n: usize) -> usize {
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }
}

#[cfg(test)]
mod tests {
    use icd_data::camera::CameraModel;
    use icd_data::{CameraCalibration, DistortionModel};

    /// EuRoC V1_01 cam0 and cam1, from `mav0/cam{0,1}/sensor.yaml` of the EuRoC sequence
    /// (shared data `euroc/V1_01_easy_first5s_images`).
    fn euroc_cam(intrinsics: [f64; 4], distortion: [f64; 4]) -> CameraModel {
        let [fx, fy, cx, cy] = intrinsics;
        CameraModel::from_calibration(&CameraCalibration {
            width_px: 752,
            height_px: 480,
            fx,
            fy,
            cx,
            cy,
            distortion_model: DistortionModel::Radtan,
            distortion,
            t_imu_cam_translation_m: [0.0; 3],
            t_imu_cam_quaternion_xyzw: [0.0, 0.0, 0.0, 1.0],
            timeshift_cam_imu_s: 0.0,
            rate_hz: 20.0,
        })
    }

    fn euroc_cam0() -> CameraModel {
        euroc_cam(
            [458.654, 457.296, 367.215, 248.375],
            [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05],
        )
    }

    fn euroc_cam1() -> CameraModel {
        euroc_cam(
            [457.587, 456.134, 379.999, 255.238],
            [-0.28368365, 0.07451284, -0.00010473, -3.55590700e-05],
        )
    }
    use super::*;
    use nalgebra::Matrix4;

    /// Knuth's MMIX LCG, for test data only.
    struct Lcg(u64);
    impl Lcg {
        fn uniform(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn range(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.uniform()
        }
        fn gaussian(&mut self) -> f64 {
            let u1 = self.uniform().max(1e-300);
            let u2 = self.uniform();
            (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
        }
    }

    fn k_matrix(f: f64, cx: f64, cy: f64) -> Matrix3<f64> {
        Matrix3::new(f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0)
    }

    fn pix(k: &Matrix3<f64>, p: &Vector3<f64>) -> Vector2<f64> {
        let h = k * p;
        h.xy() / h.z
    }

    struct Scene {
        r: Rotation3<f64>,
        t: Vector3<f64>,
        /// Points in camera 0.
        points: Vec<Vector3<f64>>,
    }

    /// Random points 2–10 m in front of camera 0 that are also in front of camera 1, pose of
    /// camera 0 in camera 1 `(r, t)`.
    fn scene(rng: &mut Lcg, n: usize, r: Rotation3<f64>, t: Vector3<f64>) -> Scene {
        let mut points = Vec::new();
        while points.len() < n {
            let z = rng.range(2.0, 10.0);
            let p = Vector3::new(rng.range(-0.7, 0.7) * z, rng.range(-0.5, 0.5) * z, z);
            if (r * p + t).z > 0.5 {
                points.push(p);
            }
        }
        Scene { r, t, points }
    }

    fn generic_pose() -> (Rotation3<f64>, Vector3<f64>) {
        (
            Rotation3::from_euler_angles(0.05, -0.12, 0.08),
            Vector3::new(-0.4, 0.1, 0.15),
        )
    }

    #[test]
    fn essential_convention_holds_and_the_transpose_does_not() {
        let mut rng = Lcg(1);
        let (r, t) = generic_pose();
        let s = scene(&mut rng, 100, r, t);
        let e = essential_from_relative(&s.r, &s.t);
        let (mut max_ok, mut min_wrong): (f64, f64) = (0.0, f64::INFINITY);
        for p0 in &s.points {
            let p1 = s.r * p0 + s.t;
            let (x0, x1) = (p0 / p0.z, p1 / p1.z);
            max_ok = max_ok.max((x1.transpose() * e * x0)[0].abs());
            min_wrong = min_wrong.min(epipolar_line_distance(&e.transpose(), &x0.xy(), &x1.xy()));
            // One-sided distances in normalized units vanish too.
            assert!(epipolar_distance(&e, &x0.xy(), &x1.xy()) < 1e-14);
        }
        assert!(max_ok < 1e-15, "{max_ok}");
        assert!(
            min_wrong > 1e-6,
            "transposed E should not satisfy the constraint"
        );
        // E = [t]x R has singular values (|t|, |t|, 0).
        let sv = e.singular_values();
        let mut s = [sv[0], sv[1], sv[2]];
        s.sort_by(f64::total_cmp);
        assert!(s[0] < 1e-15 && (s[1] - t.norm()).abs() < 1e-14 && (s[2] - t.norm()).abs() < 1e-14);
    }

    #[test]
    fn line_and_sampson_distances_measure_known_offsets() {
        let mut rng = Lcg(2);
        let (r, t) = generic_pose();
        let s = scene(&mut rng, 50, r, t);
        let k0 = k_matrix(450.0, 376.0, 240.0);
        let k1 = k_matrix(430.0, 360.0, 250.0);
        let f = fundamental_from_essential(&essential_from_relative(&r, &t), &k0, &k1).unwrap();
        for p0 in &s.points {
            let (u0, u1) = (pix(&k0, p0), pix(&k1, &(r * p0 + t)));
            assert!(epipolar_distance(&f, &u0, &u1) < 1e-9);
            assert!(sampson_distance(&f, &u0, &u1) < 1e-9);
            // Move u1 by d px along the normal of its epipolar line: the line distance is d.
            let l = f * u0.push(1.0);
            let normal = Vector2::new(l.x, l.y).normalize();
            let d = rng.range(0.1, 5.0);
            let moved = u1 + normal * d;
            let d1 = epipolar_line_distance(&f, &u0, &moved);
            assert!((d1 - d).abs() < 1e-9, "{d1} vs {d}");
            // 1/sampson² = 1/d1² + 1/d0² for the same residual.
            let d0 = point_line_distance(&(f.transpose() * moved.push(1.0)), &u0);
            let sampson = sampson_distance(&f, &u0, &moved);
            let lhs = 1.0 / (sampson * sampson);
            let rhs = 1.0 / (d1 * d1) + 1.0 / (d0 * d0);
            assert!((lhs - rhs).abs() <= 1e-9 * rhs);
            assert!((epipolar_distance(&f, &u0, &moved) - d1.max(d0)).abs() < 1e-12);
        }
        // A degenerate line is never a silent NaN.
        assert_eq!(
            epipolar_line_distance(&Matrix3::zeros(), &u(1.0, 2.0), &u(3.0, 4.0)),
            0.0
        );
        let f_bad = Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        assert_eq!(
            epipolar_line_distance(&f_bad, &u(1.0, 2.0), &u(3.0, 4.0)),
            f64::INFINITY
        );
    }

    fn u(x: f64, y: f64) -> Vector2<f64> {
        Vector2::new(x, y)
    }

    /// Same up to scale and sign (both unit Frobenius).
    fn f_distance(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
        let (a, b) = (a / a.norm(), b / b.norm());
        (a - b).norm().min((a + b).norm())
    }

    #[test]
    fn eight_point_recovers_true_f_from_exact_matches() {
        let mut rng = Lcg(3);
        let (r, t) = generic_pose();
        let s = scene(&mut rng, 60, r, t);
        let k = k_matrix(460.0, 376.0, 240.0);
        let f_true = fundamental_from_essential(&essential_from_relative(&r, &t), &k, &k).unwrap();
        let x0: Vec<_> = s.points.iter().map(|p| pix(&k, p)).collect();
        let x1: Vec<_> = s.points.iter().map(|p| pix(&k, &(r * p + t))).collect();
        for n in [8, 9, 60] {
            let f = fundamental_eight_point(&x0[..n], &x1[..n]).unwrap();
            let d = f_distance(&f, &f_true);
            assert!(d < 1e-9, "n = {n}: {d}");
            assert!(f.determinant().abs() < 1e-12);
        }
    }

    /// Matches of a scene plus gross outliers: the first `outlier_ratio · n` matches get the
    /// view-1 point of another random match (a mismatch, as a tracker makes, inside the region
    /// the data covers), at least `min_outlier_px` from the true epipolar line so the truth is
    /// unambiguous. Returns (x0, x1, is_inlier, F_true).
    #[allow(clippy::type_complexity)]
    fn matches_with_outliers(
        rng: &mut Lcg,
        n: usize,
        outlier_ratio: f64,
        noise_px: f64,
        min_outlier_px: f64,
    ) -> (
        Vec<Vector2<f64>>,
        Vec<Vector2<f64>>,
        Vec<bool>,
        Matrix3<f64>,
    ) {
        let (r, t) = generic_pose();
        let s = scene(rng, n, r, t);
        let k = k_matrix(460.0, 376.0, 240.0);
        let f_true = fundamental_from_essential(&essential_from_relative(&r, &t), &k, &k).unwrap();
        let n_out = (n as f64 * outlier_ratio).round() as usize;
        let mut noisy = |p: Vector2<f64>| {
            p + Vector2::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)) * noise_px
        };
        let x0: Vec<_> = s.points.iter().map(|p| noisy(pix(&k, p))).collect();
        let mut x1: Vec<_> = s
            .points
            .iter()
            .map(|p| noisy(pix(&k, &(r * p + t))))
            .collect();
        let clean1 = x1.clone();
        let mut truth = vec![true; n];
        for i in 0..n_out {
            loop {
                let j = (rng.uniform() * n as f64) as usize % n;
                if epipolar_distance(&f_true, &x0[i], &clean1[j]) > min_outlier_px {
                    x1[i] = clean1[j];
                    break;
                }
            }
            truth[i] = false;
        }
        (x0, x1, truth, f_true)
    }

    #[test]
    fn ransac_recovers_the_inlier_set_exactly_with_30_percent_outliers() {
        for seed in 0..200 {
            let mut rng = Lcg(100 + seed);
            let (x0, x1, truth, f_true) = matches_with_outliers(&mut rng, 200, 0.3, 0.0, 5.0);
            let (f, mask) = fundamental_ransac(&x0, &x1, 1.0, 0.99, seed).expect("model");
            assert_eq!(mask, truth, "seed {seed}");
            assert!(f_distance(&f, &f_true) < 1e-9);
            let max_d = (0..x0.len())
                .filter(|&i| truth[i])
                .map(|i| epipolar_distance(&f, &x0[i], &x1[i]))
                .fold(0.0, f64::max);
            assert!(max_d < 1e-7, "{max_d}");
        }
    }

    #[test]
    fn ransac_with_subpixel_noise_keeps_the_true_matches() {
        // ±0.25 px uniform noise: true matches stay well inside 1 px. Gross outliers ≥ 10 px from
        // their true lines: with noise F is uncertain away from the data, and an outlier only a
        // few px off can legitimately fit a model within 1 px. At confidence 0.99 about 1 run in
        // 100 may miss the best model (measured: 6 in 2000, each off by a few borderline
        // points).
        let runs = 300;
        let mut imperfect = 0;
        for seed in 0..runs {
            let mut rng = Lcg(200 + seed);
            let (x0, x1, truth, f_true) = matches_with_outliers(&mut rng, 150, 0.3, 0.25, 10.0);
            let (f, mask) = fundamental_ransac(&x0, &x1, 1.0, 0.99, seed).expect("model");
            let wrong = mask.iter().zip(&truth).filter(|(m, t)| m != t).count();
            if wrong > 0 {
                imperfect += 1;
                continue;
            }
            let mut d: Vec<f64> = (0..x0.len())
                .filter(|&i| truth[i])
                .map(|i| epipolar_distance(&f, &x0[i], &x1[i]))
                .collect();
            d.sort_by(f64::total_cmp);
            assert!(d[d.len() / 2] < 0.3, "median {}", d[d.len() / 2]);
            assert!(f_distance(&f, &f_true) < 1e-2);
        }
        println!("noisy RANSAC: {imperfect} of {runs} runs not exactly the true inlier set");
        assert!(imperfect * 100 <= runs, "{imperfect} of {runs}");
    }

    #[test]
    fn ransac_is_deterministic_for_a_seed() {
        let mut rng = Lcg(7);
        let (x0, x1, _, _) = matches_with_outliers(&mut rng, 120, 0.4, 0.3, 2.0);
        let a = fundamental_ransac(&x0, &x1, 1.0, 0.99, 42).unwrap();
        let b = fundamental_ransac(&x0, &x1, 1.0, 0.99, 42).unwrap();
        assert_eq!(a, b);
    }

    /// `T_BS` (body from sensor) of EuRoC V1_01 cam0 and cam1, from `mav0/cam{0,1}/sensor.yaml`.
    fn euroc_t_bs() -> (Matrix4<f64>, Matrix4<f64>) {
        let c0 = Matrix4::new(
            0.0148655429818,
            -0.999880929698,
            0.00414029679422,
            -0.0216401454975,
            0.999557249008,
            0.0149672133247,
            0.025715529948,
            -0.064676986768,
            -0.0257744366974,
            0.00375618835797,
            0.999660727178,
            0.00981073058949,
            0.0,
            0.0,
            0.0,
            1.0,
        );
        let c1 = Matrix4::new(
            0.0125552670891,
            -0.999755099723,
            0.0182237714554,
            -0.0198435579556,
            0.999598781151,
            0.0130119051815,
            0.0251588363115,
            0.0453689425024,
            -0.0253898008918,
            0.0179005838253,
            0.999517347078,
            0.00786212447038,
            0.0,
            0.0,
            0.0,
            1.0,
        );
        (c0, c1)
    }

    #[test]
    fn euroc_stereo_matches_satisfy_calibrated_epipolar_geometry_and_vins_ransac() {
        let (cam0, cam1) = (euroc_cam0(), euroc_cam1());
        let (b_c0, b_c1) = euroc_t_bs();
        let c1_c0 = b_c1.try_inverse().unwrap() * b_c0;
        // The sensor.yaml rotations are orthonormal only to ~1e-9; re-orthonormalise.
        let r = Rotation3::from_matrix(&c1_c0.fixed_view::<3, 3>(0, 0).into_owned());
        let t: Vector3<f64> = c1_c0.fixed_view::<3, 1>(0, 3).into_owned();
        assert!((t.norm() - 0.110).abs() < 0.001, "baseline {}", t.norm());
        let e = essential_from_relative(&r, &t);
        let f = fundamental_from_essential(&e, &cam0.intrinsic_matrix(), &cam1.intrinsic_matrix())
            .unwrap();

        let mut rng = Lcg(11);
        let (mut v0, mut v1, mut truth, mut d_px) = (vec![], vec![], vec![], vec![]);
        while v0.len() < 150 {
            let z = rng.range(1.0, 8.0);
            let p0 = Vector3::new(rng.range(-1.0, 1.0) * z, rng.range(-0.7, 0.7) * z, z);
            let (Some(a), Some(b)) = (cam0.project(&p0), cam1.project(&(r * p0 + t))) else {
                continue;
            };
            if !cam0.in_image(&a) || !cam1.in_image(&b) {
                continue;
            }
            // Distorted pixels as a tracker reports them; the calibrated check on undistorted
            // pixel coordinates.
            let (ua, ub) = (
                cam0.undistort_pixel(&a).unwrap(),
                cam1.undistort_pixel(&b).unwrap(),
            );
            d_px.push(epipolar_distance(&f, &ua, &ub));
            let outlier = v0.len() % 4 == 0;
            let b = if outlier {
                Vector2::new(b.x + rng.range(-40.0, 40.0), b.y + rng.range(8.0, 40.0))
            } else {
                b
            };
            v0.push(cam0.to_virtual_pinhole(&a, VINS_FOCAL_LENGTH_PX).unwrap());
            v1.push(cam1.to_virtual_pinhole(&b, VINS_FOCAL_LENGTH_PX).unwrap());
            truth.push(!outlier);
        }
        d_px.sort_by(f64::total_cmp);
        println!(
            "EuRoC stereo, calibrated F: median {:.2e} px, max {:.2e} px",
            d_px[d_px.len() / 2],
            d_px[d_px.len() - 1]
        );
        assert!(d_px[d_px.len() - 1] < 1e-6);
        let (_, mask) =
            fundamental_ransac(&v0, &v1, VINS_F_THRESHOLD_PX, VINS_F_CONFIDENCE, 5).unwrap();
        // Outliers were moved ≥ 8 px vertically across nearly horizontal epipolar lines.
        assert_eq!(mask, truth);
    }

    #[test]
    fn fundamental_ransac_rejects_degenerate_input_without_panicking() {
        let mut rng = Lcg(9);
        let (x0, x1, _, _) = matches_with_outliers(&mut rng, 30, 0.0, 0.0, 3.0);
        assert!(fundamental_ransac(&x0[..7], &x1[..7], 1.0, 0.99, 0).is_none());
        assert!(fundamental_ransac(&[], &[], 1.0, 0.99, 0).is_none());
        assert!(fundamental_ransac(&x0, &x1[..29], 1.0, 0.99, 0).is_none());
        assert!(fundamental_ransac(&x0, &x1, 0.0, 0.99, 0).is_none());
        assert!(fundamental_ransac(&x0, &x1, f64::NAN, 0.99, 0).is_none());
        assert!(fundamental_ransac(&x0, &x1, 1.0, 1.0, 0).is_none());
        assert!(fundamental_ransac(&x0, &x1, 1.0, 0.0, 0).is_none());
        let mut nan = x0.clone();
        nan[3].x = f64::NAN;
        assert!(fundamental_ransac(&nan, &x1, 1.0, 0.99, 0).is_none());
        // Collinear points in view 0.
        let line0: Vec<_> = (0..20)
            .map(|i| u(10.0 + 7.0 * f64::from(i), 20.0 + 3.0 * f64::from(i)))
            .collect();
        let line1: Vec<_> = (0..20)
            .map(|_| u(rng.range(0.0, 700.0), rng.range(0.0, 400.0)))
            .collect();
        assert!(fundamental_ransac(&line0, &line1, 1.0, 0.99, 0).is_none());
        assert!(fundamental_eight_point(&line0, &line1).is_none());
        // All points coincide.
        let same = vec![u(5.0, 5.0); 12];
        assert!(fundamental_ransac(&same, &same, 1.0, 0.99, 0).is_none());
        // Pure rotation (x1 = H x0): F is not determined.
        let k = k_matrix(460.0, 376.0, 240.0);
        let rot = Rotation3::from_euler_angles(0.02, 0.03, -0.01);
        let s = scene(&mut rng, 40, Rotation3::identity(), Vector3::zeros());
        let p0: Vec<_> = s.points.iter().map(|p| pix(&k, p)).collect();
        let p1: Vec<_> = s.points.iter().map(|p| pix(&k, &(rot * p))).collect();
        assert!(fundamental_ransac(&p0, &p1, 1.0, 0.99, 0).is_none());
        assert!(fundamental_eight_point(&p0, &p1).is_none());
    }

    #[test]
    fn ransac_iteration_count_follows_the_standard_formula() {
        // 30 % outliers, 0.99: ln(0.01) / ln(1 − 0.7⁸) = 77.6.
        assert_eq!(ransac_iterations_needed(0.7, 0.99), 78);
        assert_eq!(ransac_iterations_needed(1.0, 0.99), 1);
        assert_eq!(ransac_iterations_needed(0.0, 0.99), MAX_RANSAC_ITERATIONS);
        assert_eq!(ransac_iterations_needed(0.2, 0.99), MAX_RANSAC_ITERATIONS);
    }

    /// Plane-induced homography `x1 ~ K1 (R + t nᵀ / d) K0⁻¹ x0` for the plane `nᵀ p0 = d`.
    fn plane_homography_scene(
        rng: &mut Lcg,
        n: usize,
    ) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>, Matrix3<f64>) {
        let (r, t) = generic_pose();
        let normal = Vector3::new(0.1, -0.2, 1.0).normalize();
        let d = 4.0;
        let k0 = k_matrix(450.0, 376.0, 240.0);
        let k1 = k_matrix(470.0, 360.0, 250.0);
        let h_true = k1 * (r.matrix() + t * normal.transpose() / d) * k0.try_inverse().unwrap();
        let (mut x0, mut x1) = (vec![], vec![]);
        while x0.len() < n {
            let a = u(rng.range(0.0, 752.0), rng.range(0.0, 480.0));
            let ray = k0.try_inverse().unwrap() * a.push(1.0);
            let p0 = ray * (d / normal.dot(&ray));
            let p1 = r * p0 + t;
            if p1.z > 0.1 {
                x0.push(a);
                x1.push(pix(&k1, &p1));
            }
        }
        (x0, x1, h_true / h_true.m33)
    }

    #[test]
    fn homography_from_exact_points_matches_plane_induced_truth() {
        let mut rng = Lcg(21);
        for n in [4, 5, 10, 100] {
            let (x0, x1, h_true) = plane_homography_scene(&mut rng, n);
            let h = fit_homography(&x0, &x1).unwrap();
            let rel = (h - h_true).norm() / h_true.norm();
            assert!(rel < 1e-9, "n = {n}: {rel:e}");
            let max_e = x0
                .iter()
                .zip(&x1)
                .map(|(a, b)| homography_transfer_error(&h, a, b))
                .fold(0.0, f64::max);
            assert!(max_e < 1e-9, "n = {n}: {max_e:e} px");
        }
    }

    #[test]
    fn homography_from_noisy_points_is_sensible_and_refinement_helps() {
        let mut rng = Lcg(22);
        let sigma = 0.5;
        let (x0, clean1, h_true) = plane_homography_scene(&mut rng, 200);
        let x1: Vec<_> = clean1
            .iter()
            .map(|p| p + Vector2::new(rng.gaussian(), rng.gaussian()) * sigma)
            .collect();
        let rms = |h: &Matrix3<f64>, target: &[Vector2<f64>]| {
            (x0.iter()
                .zip(target)
                .map(|(a, b)| homography_transfer_error(h, a, b).powi(2))
                .sum::<f64>()
                / x0.len() as f64)
                .sqrt()
        };
        let h = fit_homography(&x0, &x1).unwrap();
        let (t0, t1, h_hat) = homography_dlt_normalized(&x0, &x1).unwrap();
        let h_dlt = t1.try_inverse().unwrap() * h_hat * t0;
        let (fit_rms, dlt_rms, truth_rms) = (rms(&h, &x1), rms(&h_dlt, &x1), rms(&h_true, &x1));
        let clean_rms = rms(&h, &clean1);
        println!(
            "noisy homography (σ = {sigma} px/axis): transfer RMS refined {fit_rms:.4}, DLT \
             {dlt_rms:.4}, truth {truth_rms:.4}; refined vs noise-free points {clean_rms:.4} px"
        );
        // Least squares fits the data at least as well as the true H and at most as well as
        // the noise allows (2 axes: E‖n‖² = 2σ²).
        assert!(fit_rms <= truth_rms + 1e-12);
        assert!(fit_rms <= dlt_rms + 1e-12);
        assert!(fit_rms > 0.8 * sigma * std::f64::consts::SQRT_2);
        assert!(clean_rms < 0.2, "{clean_rms}");
    }

    #[test]
    fn homography_rejects_degenerate_input_without_panicking() {
        let mut rng = Lcg(23);
        let (x0, x1, _) = plane_homography_scene(&mut rng, 10);
        assert!(fit_homography(&x0[..3], &x1[..3]).is_none());
        assert!(fit_homography(&[], &[]).is_none());
        assert!(fit_homography(&x0, &x1[..9]).is_none());
        let mut nan = x1.clone();
        nan[0].y = f64::INFINITY;
        assert!(fit_homography(&x0, &nan).is_none());
        // Three of four collinear.
        let a = [u(0.0, 0.0), u(10.0, 10.0), u(20.0, 20.0), u(0.0, 30.0)];
        let b = [u(1.0, 2.0), u(11.0, 12.0), u(21.0, 22.0), u(1.0, 32.0)];
        assert!(fit_homography(&a, &b).is_none());
        // All collinear.
        let c: Vec<_> = (0..10)
            .map(|i| u(f64::from(i), 2.0 * f64::from(i)))
            .collect();
        let d: Vec<_> = (0..10)
            .map(|i| u(f64::from(i) + 3.0, 2.0 * f64::from(i) - 1.0))
            .collect();
        assert!(fit_homography(&c, &d).is_none());
        // Coincident.
        assert!(fit_homography(&[u(1.0, 1.0); 6], &[u(2.0, 2.0); 6]).is_none());
        // A point mapped to infinity has infinite transfer error, not NaN.
        let h = Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, -1.0);
        assert_eq!(
            homography_transfer_error(&h, &u(1.0, 5.0), &u(0.0, 0.0)),
            f64::INFINITY
        );
    }

    #[test]
    #[ignore = "timing; run with --ignored --nocapture in release"]
    fn time_ransac() {
        let mut rng = Lcg(31);
        let (x0, x1, _, _) = matches_with_outliers(&mut rng, 150, 0.3, 0.3, 3.0);
        let reps = 50;
        let t = std::time::Instant::now();
        for s in 0..reps {
            std::hint::black_box(fundamental_ransac(&x0, &x1, 1.0, 0.99, s));
        }
        println!(
            "fundamental_ransac, 150 matches, 30 % outliers: {:.3} ms/call",
            t.elapsed().as_secs_f64() * 1e3 / reps as f64
        );
        let (h0, h1, _) = plane_homography_scene(&mut rng, 150);
        let t = std::time::Instant::now();
        for _ in 0..reps {
            std::hint::black_box(fit_homography(&h0, &h1));
        }
        println!(
            "fit_homography, 150 points: {:.3} ms/call",
            t.elapsed().as_secs_f64() * 1e3 / reps as f64
        );
    }
}
