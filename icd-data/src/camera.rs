//! Camera models: pinhole with Kalibr/OpenCV `radtan` distortion (EuRoC), pinhole with Kalibr
//! `equidistant` (Kannala–Brandt) distortion (UZH-FPV), and plain pinhole. One implementation
//! for the crates that lift or project pixels: icd-slam's visual front-end and the renderer's
//! rays (`sim::render`). The simulator's own `sim::camera::EquidistantCamera` predates it and
//! is kept, so the simulated datasets stay byte-identical.
//!
//! Conventions: a camera-frame point `p_cam = (X, Y, Z)` (Z forward) has normalized coordinates
//! `xy = (X/Z, Y/Z)`; the lens maps `xy` to distorted normalized coordinates `xy_d`, and the
//! intrinsics map those to pixels `u = fx·x_d + cx`, `v = fy·y_d + cy` (x right, y down, pixel
//! centres at integers, as OpenCV). `undistort` is the inverse of `distort`, the lift VINS's
//! `liftProjective` performs (without VINS's fixed number of fixed-point steps: it solves to
//! machine accuracy with Newton's method).
//!
//! Both lens polynomials fold back on themselves at a large enough radius (the forward model
//! stops being injective). The model computes that radius once, at construction, and treats
//! everything beyond it as outside the calibrated field: `project` returns `None` there and
//! `undistort` never returns a point beyond it, so the inverse can never land on a wrong branch.

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Vector2, Vector3};

use crate::{CameraCalibration, DistortionModel};

/// Lens distortion of a [`CameraModel`], with its coefficients.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LensDistortion {
    /// No distortion: `xy_d = xy`.
    None,
    /// Radial–tangential (OpenCV's `distortPoints` with k3 = 0, Kalibr `radtan`, EuRoC
    /// `radial-tangential`), with r² = x² + y²:
    /// `x_d = x (1 + k1 r² + k2 r⁴) + 2 p1 x y + p2 (r² + 2 x²)`,
    /// `y_d = y (1 + k1 r² + k2 r⁴) + p1 (r² + 2 y²) + 2 p2 x y`.
    Radtan { k1: f64, k2: f64, p1: f64, p2: f64 },
    /// Equidistant / Kannala–Brandt (Kalibr `equidistant`, OpenCV's `fisheye` module), with
    /// θ = atan(r) the angle from the optical axis:
    /// `θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)`, `xy_d = (θ_d / r) xy`.
    Equidistant { k1: f64, k2: f64, k3: f64, k4: f64 },
}

/// A calibrated monocular camera: pinhole intrinsics plus a lens distortion model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    width_px: u32,
    height_px: u32,
    distortion: LensDistortion,
    /// Radius in the normalized plane (radtan) or angle θ from the axis (equidistant) at which
    /// the lens polynomial stops increasing; `f64::INFINITY` (radtan, none) or π/2
    /// (equidistant) when it increases over the whole forward hemisphere.
    fold_limit: f64,
}

/// Newton iterations allowed in the 1-D and 2-D lens inversions; quadratic convergence from the
/// initial guesses used below needs fewer than 10 on every calibration tested.
const MAX_NEWTON_ITERATIONS: usize = 50;

impl CameraModel {
    /// A camera from intrinsics \[px\], a distortion model and the image size \[px\].
    pub fn new(
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        distortion: LensDistortion,
        width_px: u32,
        height_px: u32,
    ) -> CameraModel {
        let fold_limit = match distortion {
            LensDistortion::None => f64::INFINITY,
            LensDistortion::Radtan { k1, k2, .. } => radtan_fold_radius(k1, k2),
            LensDistortion::Equidistant { k1, k2, k3, k4 } => {
                equidistant_fold_angle(&[k1, k2, k3, k4])
            }
        };
        CameraModel {
            fx,
            fy,
            cx,
            cy,
            width_px,
            height_px,
            distortion,
            fold_limit,
        }
    }

    /// The camera described by a dataset calibration (intrinsics, lens, image size; the
    /// extrinsics stay with the calibration). With `DistortionModel::None` the coefficients are
    /// ignored.
    pub fn from_calibration(c: &CameraCalibration) -> CameraModel {
        let [a, b, p, q] = c.distortion;
        let distortion = match c.distortion_model {
            DistortionModel::None => LensDistortion::None,
            DistortionModel::Radtan => LensDistortion::Radtan {
                k1: a,
                k2: b,
                p1: p,
                p2: q,
            },
            DistortionModel::Equidistant => LensDistortion::Equidistant {
                k1: a,
                k2: b,
                k3: p,
                k4: q,
            },
        };
        CameraModel::new(c.fx, c.fy, c.cx, c.cy, distortion, c.width_px, c.height_px)
    }

    pub fn fx(&self) -> f64 {
        self.fx
    }
    pub fn fy(&self) -> f64 {
        self.fy
    }
    pub fn cx(&self) -> f64 {
        self.cx
    }
    pub fn cy(&self) -> f64 {
        self.cy
    }
    pub fn width_px(&self) -> u32 {
        self.width_px
    }
    pub fn height_px(&self) -> u32 {
        self.height_px
    }
    pub fn distortion(&self) -> LensDistortion {
        self.distortion
    }

    /// The pinhole intrinsic matrix K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]].
    pub fn intrinsic_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Whether a pixel lies inside the image, `0 ≤ u ≤ width − 1`, `0 ≤ v ≤ height − 1`.
    pub fn in_image(&self, uv_px: &Vector2<f64>) -> bool {
        uv_px.x >= 0.0
            && uv_px.y >= 0.0
            && uv_px.x <= f64::from(self.width_px) - 1.0
            && uv_px.y <= f64::from(self.height_px) - 1.0
    }

    /// Pixel of a camera-frame point. `None` for points on or behind the image plane (Z ≤ 0),
    /// beyond the lens model's fold (see the module doc), or non-finite input.
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        let (x, y, z) = (p_cam.x, p_cam.y, p_cam.z);
        if !(x.is_finite() && y.is_finite() && z.is_finite()) || z <= 0.0 {
            return None;
        }
        let xy_d = match self.distortion {
            LensDistortion::Equidistant { k1, k2, k3, k4 } => {
                // θ from atan2 of the 3-D point rather than atan(r) of the normalized one: exact
                // at grazing angles, where X/Z loses precision.
                let r_xy = x.hypot(y);
                let theta = r_xy.atan2(z);
                if theta >= self.fold_limit {
                    return None;
                }
                if r_xy == 0.0 {
                    Vector2::zeros()
                } else {
                    let theta_d = equidistant_theta_d(theta, &[k1, k2, k3, k4]);
                    Vector2::new(x, y) * (theta_d / r_xy)
                }
            }
            _ => {
                let xy = Vector2::new(x / z, y / z);
                if xy.norm() >= self.fold_limit {
                    return None;
                }
                self.distort_normalized(&xy)
            }
        };
        let uv = self.pixel_from_distorted(&xy_d);
        (uv.x.is_finite() && uv.y.is_finite()).then_some(uv)
    }

    /// Pixel of a normalized image-plane point `xy = (X/Z, Y/Z)`: lens distortion, then the
    /// intrinsics (OpenCV's `projectPoints` with identity pose). A pure function of the model;
    /// it does not check the fold (see `project` for that).
    pub fn distort(&self, xy_normalized: &Vector2<f64>) -> Vector2<f64> {
        self.pixel_from_distorted(&self.distort_normalized(xy_normalized))
    }

    /// Normalized image-plane point of a pixel: the inverse of [`CameraModel::distort`], as
    /// VINS's `liftProjective` (the ray is `(x, y, 1)`). Radtan: Newton's method on the full 2-D
    /// distortion with its analytic Jacobian, started from the exact inverse of the radial part;
    /// equidistant: Newton's method on θ. Both solve to machine accuracy. `None` for non-finite
    /// input, pixels whose ray lies beyond the lens model's fold (no valid inverse), or if the
    /// iteration does not converge.
    pub fn undistort(&self, uv_pixel: &Vector2<f64>) -> Option<Vector2<f64>> {
        if !uv_pixel.x.is_finite() || !uv_pixel.y.is_finite() {
            return None;
        }
        let xy_d = Vector2::new(
            (uv_pixel.x - self.cx) / self.fx,
            (uv_pixel.y - self.cy) / self.fy,
        );
        if !xy_d.x.is_finite() || !xy_d.y.is_finite() {
            return None;
        }
        let xy = match self.distortion {
            LensDistortion::None => xy_d,
            LensDistortion::Radtan { k1, k2, p1, p2 } => {
                self.undistort_radtan(&xy_d, k1, k2, p1, p2)?
            }
            LensDistortion::Equidistant { k1, k2, k3, k4 } => {
                self.undistort_equidistant(&xy_d, &[k1, k2, k3, k4])?
            }
        };
        (xy.x.is_finite() && xy.y.is_finite()).then_some(xy)
    }

    /// Undistorted pixel coordinates `K · (x, y, 1)` of a pixel (OpenCV's `undistortPoints` with
    /// `P = K`): the coordinates in which a fundamental matrix `F = K1⁻ᵀ E K0⁻¹` holds.
    pub fn undistort_pixel(&self, uv_pixel: &Vector2<f64>) -> Option<Vector2<f64>> {
        let xy = self.undistort(uv_pixel)?;
        Some(self.pixel_from_distorted(&xy))
    }

    /// The pixel lifted and reprojected into a virtual distortion-free pinhole with focal length
    /// `focal_px` and principal point at the image centre `(width/2, height/2)`, as VINS's
    /// `rejectWithF` prepares points for `cv::findFundamentalMat` (there `FOCAL_LENGTH = 460`,
    /// so that its 1-px `F_THRESHOLD` means the same angle for every camera).
    pub fn to_virtual_pinhole(
        &self,
        uv_pixel: &Vector2<f64>,
        focal_px: f64,
    ) -> Option<Vector2<f64>> {
        let xy = self.undistort(uv_pixel)?;
        Some(Vector2::new(
            focal_px * xy.x + f64::from(self.width_px) / 2.0,
            focal_px * xy.y + f64::from(self.height_px) / 2.0,
        ))
    }

    /// Jacobian d pixel / d normalized xy of [`CameraModel::distort`] at `xy_normalized`.
    pub fn distort_jacobian(&self, xy_normalized: &Vector2<f64>) -> Matrix2<f64> {
        let j = self.distort_normalized_jacobian(xy_normalized);
        Matrix2::new(
            self.fx * j.m11,
            self.fx * j.m12,
            self.fy * j.m21,
            self.fy * j.m22,
        )
    }

    /// Jacobian d pixel / d p_cam of [`CameraModel::project`]; `None` where `project` is `None`.
    pub fn project_jacobian(&self, p_cam: &Vector3<f64>) -> Option<Matrix2x3<f64>> {
        self.project(p_cam)?;
        let inv_z = 1.0 / p_cam.z;
        let xy = Vector2::new(p_cam.x * inv_z, p_cam.y * inv_z);
        // d xy / d p_cam of the perspective division.
        let d_xy_d_p = Matrix2x3::new(inv_z, 0.0, -xy.x * inv_z, 0.0, inv_z, -xy.y * inv_z);
        let j = self.distort_jacobian(&xy) * d_xy_d_p;
        j.iter().all(|v| v.is_finite()).then_some(j)
    }

    /// The radius (radtan, none) or angle θ (equidistant) beyond which the lens model folds and
    /// is treated as outside the calibrated field; see the module doc.
    pub fn fold_limit(&self) -> f64 {
        self.fold_limit
    }

    fn pixel_from_distorted(&self, xy_d: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new(self.fx * xy_d.x + self.cx, self.fy * xy_d.y + self.cy)
    }

    /// Lens distortion in the normalized plane, `xy → xy_d`.
    fn distort_normalized(&self, xy: &Vector2<f64>) -> Vector2<f64> {
        match self.distortion {
            LensDistortion::None => *xy,
            LensDistortion::Radtan { k1, k2, p1, p2 } => radtan_distort(xy, k1, k2, p1, p2),
            LensDistortion::Equidistant { k1, k2, k3, k4 } => {
                let k = [k1, k2, k3, k4];
                let r = xy.norm();
                if r == 0.0 {
                    return *xy;
                }
                let theta = r.atan();
                xy * (equidistant_theta_d(theta, &k) / r)
            }
        }
    }

    /// d xy_d / d xy of the lens distortion.
    fn distort_normalized_jacobian(&self, xy: &Vector2<f64>) -> Matrix2<f64> {
        match self.distortion {
            LensDistortion::None => Matrix2::identity(),
            LensDistortion::Radtan { k1, k2, p1, p2 } => radtan_jacobian(xy, k1, k2, p1, p2),
            LensDistortion::Equidistant { k1, k2, k3, k4 } => {
                let k = [k1, k2, k3, k4];
                let (x, y) = (xy.x, xy.y);
                let r2 = x * x + y * y;
                let r = r2.sqrt();
                // xy_d = s(r) xy with s = θ_d(atan r) / r, so d xy_d / d xy = s I + (s'/r) xy xyᵀ.
                let (s, ds_over_r) = if r < 1e-6 {
                    // Series: θ_d / r = 1 + (k1 − 1/3) r² + O(r⁴), so s'/r → 2 (k1 − 1/3).
                    (1.0 + (k1 - 1.0 / 3.0) * r2, 2.0 * (k1 - 1.0 / 3.0))
                } else {
                    let theta = r.atan();
                    let theta_d = equidistant_theta_d(theta, &k);
                    let dtheta_d = equidistant_dtheta_d(theta, &k);
                    let s = theta_d / r;
                    // s' = (θ_d'(θ) θ'(r) r − θ_d) / r², θ'(r) = 1 / (1 + r²).
                    let ds = (dtheta_d / (1.0 + r2) * r - theta_d) / r2;
                    (s, ds / r)
                };
                Matrix2::new(
                    s + ds_over_r * x * x,
                    ds_over_r * x * y,
                    ds_over_r * x * y,
                    s + ds_over_r * y * y,
                )
            }
        }
    }

    fn undistort_radtan(
        &self,
        xy_d: &Vector2<f64>,
        k1: f64,
        k2: f64,
        p1: f64,
        p2: f64,
    ) -> Option<Vector2<f64>> {
        let rho = xy_d.norm();
        if rho == 0.0 && p1 == 0.0 && p2 == 0.0 {
            return Some(Vector2::zeros());
        }
        // Initial guess: the exact inverse of the radial part r (1 + k1 r² + k2 r⁴) = ρ on the
        // increasing branch [0, fold); the tangential terms (|p| ~ 1e-4 on real lenses) are then
        // a small correction the 2-D Newton removes in two or three steps.
        let radial = |r: f64| {
            let r2 = r * r;
            (
                r * (1.0 + k1 * r2 + k2 * r2 * r2),
                1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2,
            )
        };
        let hi = if self.fold_limit.is_finite() {
            self.fold_limit
        } else {
            let mut hi = rho.max(1.0);
            let mut doublings = 0;
            while radial(hi).0 < rho {
                hi *= 2.0;
                doublings += 1;
                if doublings > 60 {
                    return None;
                }
            }
            hi
        };
        let mut xy = if rho == 0.0 {
            Vector2::zeros()
        } else {
            let r0 = solve_increasing(radial, rho, 0.0, hi, rho.min(hi))?;
            xy_d * (r0 / rho)
        };
        for _ in 0..MAX_NEWTON_ITERATIONS {
            let residual = radtan_distort(&xy, k1, k2, p1, p2) - xy_d;
            let step = radtan_jacobian(&xy, k1, k2, p1, p2)
                .try_inverse()
                .map(|j_inv| j_inv * residual)?;
            xy -= step;
            if step.amax() <= 1e-15 * (1.0 + xy.amax()) {
                break;
            }
        }
        let residual = radtan_distort(&xy, k1, k2, p1, p2) - xy_d;
        let converged = residual.amax() <= 1e-12 * (1.0 + rho);
        // The solution must lie on the branch the calibration describes: inside the fold and
        // where the map is locally orientation-preserving.
        let on_branch =
            xy.norm() < self.fold_limit && radtan_jacobian(&xy, k1, k2, p1, p2).determinant() > 0.0;
        (converged && on_branch).then_some(xy)
    }

    fn undistort_equidistant(&self, xy_d: &Vector2<f64>, k: &[f64; 4]) -> Option<Vector2<f64>> {
        let rho = xy_d.norm();
        if rho == 0.0 {
            return Some(Vector2::zeros());
        }
        let f = |theta: f64| {
            (
                equidistant_theta_d(theta, k),
                equidistant_dtheta_d(theta, k),
            )
        };
        // θ_d is increasing on [0, fold_limit); the fold limit is at most π/2, the edge of the
        // forward hemisphere, which no normalized point (x, y, 1) reaches.
        let theta = solve_increasing(f, rho, 0.0, self.fold_limit, rho.min(self.fold_limit))?;
        if theta >= self.fold_limit || theta >= std::f64::consts::FRAC_PI_2 {
            return None;
        }
        Some(xy_d * (theta.tan() / rho))
    }
}

fn radtan_distort(xy: &Vector2<f64>, k1: f64, k2: f64, p1: f64, p2: f64) -> Vector2<f64> {
    let (x, y) = (xy.x, xy.y);
    let r2 = x * x + y * y;
    let radial = 1.0 + k1 * r2 + k2 * r2 * r2;
    Vector2::new(
        x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    )
}

/// d xy_d / d xy of [`radtan_distort`] (symmetric: the map is a gradient field).
fn radtan_jacobian(xy: &Vector2<f64>, k1: f64, k2: f64, p1: f64, p2: f64) -> Matrix2<f64> {
    let (x, y) = (xy.x, xy.y);
    let r2 = x * x + y * y;
    let radial = 1.0 + k1 * r2 + k2 * r2 * r2;
    // d radial / d r² = k1 + 2 k2 r², and d r² / dx = 2x.
    let d_radial = k1 + 2.0 * k2 * r2;
    let off = 2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y;
    Matrix2::new(
        radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x,
        off,
        off,
        radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x,
    )
}

/// Smallest radius r > 0 where d/dr [r (1 + k1 r² + k2 r⁴)] = 1 + 3 k1 r² + 5 k2 r⁴ vanishes,
/// or infinity if it stays positive.
fn radtan_fold_radius(k1: f64, k2: f64) -> f64 {
    // Roots in s = r² of 5 k2 s² + 3 k1 s + 1 = 0.
    let (a, b) = (5.0 * k2, 3.0 * k1);
    let mut roots = [f64::INFINITY; 2];
    if a == 0.0 {
        if b < 0.0 {
            roots[0] = -1.0 / b;
        }
    } else {
        let disc = b * b - 4.0 * a;
        if disc >= 0.0 {
            // The product of the roots is 1/a; the stable pair q/a, 1/q.
            let q = -0.5 * (b + b.signum() * disc.sqrt());
            roots = [q / a, 1.0 / q];
        }
    }
    roots
        .iter()
        .copied()
        .filter(|s| s.is_finite() && *s > 0.0)
        .fold(f64::INFINITY, f64::min)
        .sqrt()
}

fn equidistant_theta_d(theta: f64, k: &[f64; 4]) -> f64 {
    let t2 = theta * theta;
    theta * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))
}

fn equidistant_dtheta_d(theta: f64, k: &[f64; 4]) -> f64 {
    let t2 = theta * theta;
    1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])))
}

/// Smallest θ in (0, π/2) where dθ_d/dθ vanishes, or π/2 if it stays positive.
fn equidistant_fold_angle(k: &[f64; 4]) -> f64 {
    const STEPS: usize = 1024;
    let half_pi = std::f64::consts::FRAC_PI_2;
    let mut prev = 0.0;
    for i in 1..=STEPS {
        let theta = half_pi * i as f64 / STEPS as f64;
        let slope = equidistant_dtheta_d(theta, k);
        if slope.is_nan() || slope <= 0.0 {
            // Bisection on the sign change in (prev, theta].
            let (mut lo, mut hi) = (prev, theta);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if mid <= lo || mid >= hi {
                    break;
                }
                if equidistant_dtheta_d(mid, k) > 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            return lo;
        }
        prev = theta;
    }
    half_pi
}

/// Solves `f(x) = target` for an increasing `f` on `[lo, hi]` (`f_and_df` returns the value and
/// derivative) by Newton's method safeguarded with bisection: a Newton step leaving the current
/// bracket is replaced by the bracket's midpoint, so the iterate never leaves `[lo, hi]` (the
/// increasing branch). `None` if `target` is not bracketed or nothing converges.
fn solve_increasing(
    f_and_df: impl Fn(f64) -> (f64, f64),
    target: f64,
    mut lo: f64,
    mut hi: f64,
    x0: f64,
) -> Option<f64> {
    let (f_lo, _) = f_and_df(lo);
    let (f_hi, _) = f_and_df(hi);
    if !(f_lo <= target && target <= f_hi) {
        return None;
    }
    let mut x = x0.clamp(lo, hi);
    for _ in 0..MAX_NEWTON_ITERATIONS + 100 {
        let (fx, dfx) = f_and_df(x);
        let g = fx - target;
        if g == 0.0 {
            return Some(x);
        }
        if g < 0.0 {
            lo = x;
        } else {
            hi = x;
        }
        let newton = x - g / dfx;
        let next = if dfx > 0.0 && newton > lo && newton < hi {
            newton
        } else {
            0.5 * (lo + hi)
        };
        if (next - x).abs() <= 2.0 * f64::EPSILON * x.abs().max(f64::MIN_POSITIVE)
            || hi - lo <= 2.0 * f64::EPSILON * hi.abs()
        {
            return Some(next);
        }
        x = next;
    }
    None
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Largest deviation of an analytic Jacobian from central finite differences, relative to
    /// the Jacobian's largest entry (at least 1), as factrs/sophus test their Jacobians: `f`
    /// maps an `N`-vector to an `M`-vector, `jacobian` is d f / d x at `x`; the step is
    /// 1e-6 (1 + |x_c|) per column.
    pub(crate) fn jacobian_fd_error<const M: usize, const N: usize>(
        f: impl Fn(&nalgebra::SVector<f64, N>) -> nalgebra::SVector<f64, M>,
        x: &nalgebra::SVector<f64, N>,
        jacobian: &nalgebra::SMatrix<f64, M, N>,
    ) -> f64 {
        let scale = jacobian.amax().max(1.0);
        let mut worst: f64 = 0.0;
        for c in 0..N {
            let h = 1e-6 * (1.0 + x[c].abs());
            let mut xp = *x;
            let mut xm = *x;
            xp[c] += h;
            xm[c] -= h;
            let fd = (f(&xp) - f(&xm)) / (2.0 * h);
            for r in 0..M {
                worst = worst.max((fd[r] - jacobian[(r, c)]).abs() / scale);
            }
        }
        worst
    }

    /// Asserts [`jacobian_fd_error`] ≤ `tol`.
    pub(crate) fn assert_jacobian_central_fd<const M: usize, const N: usize>(
        f: impl Fn(&nalgebra::SVector<f64, N>) -> nalgebra::SVector<f64, M>,
        x: &nalgebra::SVector<f64, N>,
        jacobian: &nalgebra::SMatrix<f64, M, N>,
        tol: f64,
    ) {
        let err = jacobian_fd_error(f, x, jacobian);
        assert!(
            err <= tol,
            "Jacobian at x = {x:?}: relative error {err:e} > {tol:e} vs central FD\n{jacobian}"
        );
    }

    /// A calibration with the given intrinsics and lens; extrinsics identity.
    pub(crate) fn calibration(
        model: DistortionModel,
        intrinsics: [f64; 4],
        distortion: [f64; 4],
        size_px: [u32; 2],
    ) -> CameraCalibration {
        let [fx, fy, cx, cy] = intrinsics;
        CameraCalibration {
            width_px: size_px[0],
            height_px: size_px[1],
            fx,
            fy,
            cx,
            cy,
            distortion_model: model,
            distortion,
            t_imu_cam_translation_m: [0.0; 3],
            t_imu_cam_quaternion_xyzw: [0.0, 0.0, 0.0, 1.0],
            timeshift_cam_imu_s: 0.0,
            rate_hz: 20.0,
        }
    }

    /// EuRoC V1_01 cam0, from `mav0/cam0/sensor.yaml` of the EuRoC sequence (shared data
    /// `euroc/V1_01_easy_first5s_images`).
    pub(crate) fn euroc_cam0() -> CameraModel {
        CameraModel::from_calibration(&calibration(
            DistortionModel::Radtan,
            [458.654, 457.296, 367.215, 248.375],
            [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05],
            [752, 480],
        ))
    }

    /// EuRoC V1_01 cam1, from `mav0/cam1/sensor.yaml`.
    pub(crate) fn euroc_cam1() -> CameraModel {
        CameraModel::from_calibration(&calibration(
            DistortionModel::Radtan,
            [457.587, 456.134, 379.999, 255.238],
            [-0.28368365, 0.07451284, -0.00010473, -3.55590700e-05],
            [752, 480],
        ))
    }

    /// UZH-FPV Snapdragon cam0 (`snappy_cam/stereo_l`), from
    /// `calib/indoor_forward_snapdragon/camchain-imucam-..indoor_forward_calib_snapdragon_imu.yaml`.
    fn snapdragon_cam0() -> CameraModel {
        CameraModel::from_calibration(&calibration(
            DistortionModel::Equidistant,
            [
                278.66723066149086,
                278.48991409740296,
                319.75221200593535,
                241.96858910358173,
            ],
            [
                -0.013721808247486035,
                0.020727425669427896,
                -0.012786476702685545,
                0.0025242267320687625,
            ],
            [640, 480],
        ))
    }

    /// UZH-FPV Snapdragon cam1 (`snappy_cam/stereo_r`), same file.
    fn snapdragon_cam1() -> CameraModel {
        CameraModel::from_calibration(&calibration(
            DistortionModel::Equidistant,
            [
                277.61640629770613,
                277.63749695723294,
                314.8944703346039,
                236.04310050462587,
            ],
            [
                -0.008456929295619607,
                0.011407590938612062,
                -0.006951788325762078,
                0.0015368127092821786,
            ],
            [640, 480],
        ))
    }

    /// UZH-FPV Davis 346 (equidistant), from the UZH-FPV Davis Kalibr camchain (numbers as
    /// quoted in the front-end issue; the file itself is not in the shared data).
    fn davis() -> CameraModel {
        CameraModel::from_calibration(&calibration(
            DistortionModel::Equidistant,
            [172.990, 172.983, 163.336, 134.995],
            [-0.02758, -0.00659, 0.00086, -0.00031],
            [346, 260],
        ))
    }

    fn all_real_cameras() -> Vec<(&'static str, CameraModel)> {
        vec![
            ("EuRoC cam0 (radtan)", euroc_cam0()),
            ("EuRoC cam1 (radtan)", euroc_cam1()),
            ("Snapdragon cam0 (equidistant)", snapdragon_cam0()),
            ("Snapdragon cam1 (equidistant)", snapdragon_cam1()),
            ("Davis (equidistant)", davis()),
        ]
    }

    /// Every pixel on a 4-px grid, every pixel of the four borders, and the four exact corners.
    fn dense_pixel_grid(w: u32, h: u32) -> Vec<Vector2<f64>> {
        let (wm, hm) = (f64::from(w - 1), f64::from(h - 1));
        let mut pts = Vec::new();
        for v in (0..h).step_by(4) {
            for u in (0..w).step_by(4) {
                pts.push(Vector2::new(f64::from(u), f64::from(v)));
            }
        }
        for u in 0..w {
            pts.push(Vector2::new(f64::from(u), 0.0));
            pts.push(Vector2::new(f64::from(u), hm));
        }
        for v in 0..h {
            pts.push(Vector2::new(0.0, f64::from(v)));
            pts.push(Vector2::new(wm, f64::from(v)));
        }
        // Just outside the pixel centres of the corners too (a tracked point can sit at −0.5).
        for (u, v) in [(0.0, 0.0), (wm, 0.0), (0.0, hm), (wm, hm)] {
            pts.push(Vector2::new(u, v));
            let out = |c: f64| if c == 0.0 { -0.5 } else { c + 0.5 };
            pts.push(Vector2::new(out(u), out(v)));
        }
        pts
    }

    #[test]
    fn round_trip_pixel_normalized_pixel_over_dense_grid_of_real_calibrations() {
        for (name, cam) in all_real_cameras() {
            let pts = dense_pixel_grid(cam.width_px(), cam.height_px());
            let mut max_err: f64 = 0.0;
            let mut worst = Vector2::zeros();
            for uv in &pts {
                let xy = cam
                    .undistort(uv)
                    .unwrap_or_else(|| panic!("{name}: undistort failed at {uv:?}"));
                let back = cam.distort(&xy);
                let err = (back - uv).norm();
                if err > max_err {
                    max_err = err;
                    worst = *uv;
                }
            }
            println!(
                "{name}: {} pixels, max round-trip error {max_err:.3e} px (at {:?})",
                pts.len(),
                worst.as_slice()
            );
            assert!(max_err <= 1e-3, "{name}: {max_err} px");
            // Machine-level, not just the 1e-3 px.
            assert!(max_err <= 1e-9, "{name}: {max_err} px");
        }
    }

    #[test]
    fn round_trip_point_pixel_point_over_field() {
        // Independent of the inverse's own initial guess: rays sampled in 3-D, projected, lifted.
        for (name, cam) in all_real_cameras() {
            let mut max_err: f64 = 0.0;
            let mut count = 0;
            for i in -40..=40 {
                for j in -40..=40 {
                    let p = Vector3::new(f64::from(i) * 0.04, f64::from(j) * 0.03, 1.0);
                    let Some(uv) = cam.project(&p) else { continue };
                    if !cam.in_image(&uv) {
                        continue;
                    }
                    count += 1;
                    let xy = cam.undistort(&uv).expect("lift");
                    max_err = max_err.max((xy - p.xy()).norm());
                }
            }
            println!("{name}: {count} rays, max normalized error {max_err:.3e}");
            assert!(count > 500);
            assert!(max_err <= 1e-12, "{name}: {max_err}");
        }
    }

    #[test]
    fn forward_models_are_monotone_over_the_image_field() {
        // The lens map must be injective over everything the image sees (else Newton could land
        // on a wrong branch): positive Jacobian determinant at the lift of every grid pixel, and
        // along each ray from the centre to 1.5 times the corner radius the distorted radius
        // keeps increasing.
        for (name, cam) in all_real_cameras() {
            let mut max_r: f64 = 0.0;
            let mut min_det = f64::INFINITY;
            for uv in dense_pixel_grid(cam.width_px(), cam.height_px()) {
                let xy = cam.undistort(&uv).expect("lift");
                max_r = max_r.max(xy.norm());
                min_det = min_det.min(cam.distort_normalized_jacobian(&xy).determinant());
            }
            assert!(min_det > 0.0, "{name}: det {min_det}");
            assert!(max_r * 1.5 < cam.fold_limit().tan().max(cam.fold_limit()));
            for a in 0..360 {
                let dir = Vector2::new(
                    f64::from(a).to_radians().cos(),
                    f64::from(a).to_radians().sin(),
                );
                let mut prev = 0.0;
                for s in 1..=300 {
                    let r = 1.5 * max_r * f64::from(s) / 300.0;
                    let rd = cam.distort_normalized(&(dir * r)).norm();
                    assert!(rd > prev, "{name}: not monotone along {a}° at r = {r}");
                    prev = rd;
                }
            }
            println!(
                "{name}: max normalized radius in image {max_r:.3}, min det {min_det:.3}, \
                 fold limit {:.3}",
                cam.fold_limit()
            );
        }
    }

    #[test]
    fn strong_barrel_lens_never_lifts_onto_the_folded_branch() {
        // r_d = r − 0.5 r³ peaks at r = √(2/3), r_d = 0.5443: pixels inside that radius have two
        // preimages, pixels outside none.
        let cam = CameraModel::new(
            400.0,
            400.0,
            320.0,
            240.0,
            LensDistortion::Radtan {
                k1: -0.5,
                k2: 0.0,
                p1: 0.0,
                p2: 0.0,
            },
            640,
            480,
        );
        let r_fold = (2.0f64 / 3.0).sqrt();
        assert!((cam.fold_limit() - r_fold).abs() < 1e-12);
        let rd_max = r_fold * (1.0 - 0.5 * r_fold * r_fold);
        for i in 1..100 {
            let rd = rd_max * f64::from(i) / 100.0;
            let xy = cam
                .undistort(&Vector2::new(320.0 + 400.0 * rd, 240.0))
                .expect("inside");
            assert!(xy.norm() < r_fold, "wrong branch at rd = {rd}");
            assert!((xy.x - xy.x * xy.x * xy.x * 0.5 - rd).abs() < 1e-13);
        }
        assert!(
            cam.undistort(&Vector2::new(320.0 + 400.0 * rd_max * 1.01, 240.0))
                .is_none()
        );
        // A 3-D point beyond the fold would alias back into the image: project refuses it.
        assert!(cam.project(&Vector3::new(1.0, 0.0, 1.0)).is_none());
        assert!(cam.project(&Vector3::new(0.5, 0.0, 1.0)).is_some());
    }

    #[test]
    fn equidistant_fold_is_detected() {
        // θ_d = θ (1 − 0.3 θ²): dθ_d/dθ = 1 − 0.9 θ² vanishes at θ = 1/√0.9 = 1.054 < π/2.
        let cam = CameraModel::new(
            300.0,
            300.0,
            320.0,
            240.0,
            LensDistortion::Equidistant {
                k1: -0.3,
                k2: 0.0,
                k3: 0.0,
                k4: 0.0,
            },
            640,
            480,
        );
        let fold = 1.0 / 0.9f64.sqrt();
        assert!(
            (cam.fold_limit() - fold).abs() < 1e-12,
            "{}",
            cam.fold_limit()
        );
        let td_max = fold * (1.0 - 0.3 * fold * fold);
        assert!(
            cam.undistort(&Vector2::new(320.0 + 300.0 * td_max * 1.01, 240.0))
                .is_none()
        );
        let xy = cam
            .undistort(&Vector2::new(320.0 + 300.0 * td_max * 0.99, 240.0))
            .unwrap();
        assert!(xy.x.atan() < fold);
    }

    #[test]
    fn distort_jacobian_matches_central_differences() {
        let points = [
            Vector2::new(0.0, 0.0),
            Vector2::new(1e-8, -2e-8),
            Vector2::new(0.1, -0.05),
            Vector2::new(-0.7, 0.45),
            Vector2::new(0.9, 0.6),
            Vector2::new(-1.1, -0.8),
        ];
        let mut cams = all_real_cameras();
        cams.push((
            "pinhole",
            CameraModel::new(500.0, 490.0, 320.0, 240.0, LensDistortion::None, 640, 480),
        ));
        for (_, cam) in &cams {
            for xy in &points {
                assert_jacobian_central_fd(|v| cam.distort(v), xy, &cam.distort_jacobian(xy), 1e-7);
            }
        }
    }

    #[test]
    fn project_jacobian_matches_central_differences() {
        let points = [
            Vector3::new(0.0, 0.0, 2.0),
            Vector3::new(0.3, -0.2, 1.5),
            Vector3::new(-2.0, 1.2, 2.5),
            Vector3::new(0.8, 0.6, 0.9),
        ];
        for (name, cam) in all_real_cameras() {
            for p in &points {
                let j = cam
                    .project_jacobian(p)
                    .unwrap_or_else(|| panic!("{name} {p:?}"));
                assert_jacobian_central_fd(|v| cam.project(v).unwrap(), p, &j, 1e-7);
            }
        }
    }

    #[test]
    fn jacobian_check_helper_catches_a_wrong_jacobian() {
        let cam = euroc_cam0();
        let xy = Vector2::new(0.3, 0.2);
        let mut j = cam.distort_jacobian(&xy);
        j[(0, 1)] += 1e-3 * j.amax();
        let err = jacobian_fd_error(|v| cam.distort(v), &xy, &j);
        assert!(err > 1e-4, "{err}");
        assert!(jacobian_fd_error(|v| cam.distort(v), &xy, &cam.distort_jacobian(&xy)) < 1e-8);
    }

    #[test]
    fn project_rejects_points_behind_or_on_the_image_plane_and_bad_input() {
        for (_, cam) in all_real_cameras() {
            assert!(cam.project(&Vector3::new(0.1, 0.2, -1.0)).is_none());
            assert!(cam.project(&Vector3::new(0.1, 0.2, 0.0)).is_none());
            assert!(cam.project(&Vector3::new(f64::NAN, 0.2, 1.0)).is_none());
            assert!(
                cam.project(&Vector3::new(0.0, 0.0, f64::INFINITY))
                    .is_none()
            );
            assert!(
                cam.project_jacobian(&Vector3::new(0.1, 0.2, -1.0))
                    .is_none()
            );
            assert!(cam.undistort(&Vector2::new(f64::NAN, 3.0)).is_none());
            assert!(cam.undistort(&Vector2::new(f64::INFINITY, 3.0)).is_none());
            // The principal point lifts to the optical axis (up to the tangential offset).
            let c = cam.undistort(&Vector2::new(cam.cx(), cam.cy())).unwrap();
            assert!(c.norm() < 1e-3);
        }
        // A degenerate calibration gives None, not a panic or NaN.
        let bad = CameraModel::new(0.0, 0.0, 0.0, 0.0, LensDistortion::None, 1, 1);
        assert!(bad.undistort(&Vector2::new(1.0, 1.0)).is_none());
    }

    #[test]
    fn from_calibration_maps_models_and_pinhole_is_exact() {
        let c = calibration(
            DistortionModel::None,
            [500.0, 490.0, 320.0, 240.0],
            [0.3, 0.2, 0.1, 0.05],
            [640, 480],
        );
        let cam = CameraModel::from_calibration(&c);
        assert_eq!(cam.distortion(), LensDistortion::None);
        let p = Vector3::new(0.4, -0.3, 2.0);
        let uv = cam.project(&p).unwrap();
        assert!((uv - Vector2::new(500.0 * 0.2 + 320.0, 490.0 * -0.15 + 240.0)).norm() < 1e-12);
        assert!((cam.undistort(&uv).unwrap() - Vector2::new(0.2, -0.15)).norm() < 1e-15);
        let k = cam.intrinsic_matrix();
        let h = k * Vector3::new(0.2, -0.15, 1.0);
        assert!((h.xy() - uv).norm() < 1e-12);

        assert_eq!(
            euroc_cam0().distortion(),
            LensDistortion::Radtan {
                k1: -0.28340811,
                k2: 0.07395907,
                p1: 0.00019359,
                p2: 1.76187114e-05
            }
        );
        assert!(matches!(
            davis().distortion(),
            LensDistortion::Equidistant { k1, k4, .. } if k1 == -0.02758 && k4 == -0.00031
        ));
    }

    #[test]
    fn radtan_matches_hand_computed_value() {
        // Independent arithmetic of the OpenCV/Kalibr formula at one point.
        let cam = euroc_cam0();
        let (x, y) = (0.5f64, -0.25f64);
        let (k1, k2, p1, p2) = (-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05);
        let r2 = 0.3125f64;
        let rad = 1.0 + k1 * r2 + k2 * r2 * r2;
        let xd = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 0.5);
        let yd = y * rad + p1 * (r2 + 0.125) + 2.0 * p2 * x * y;
        let uv = cam.distort(&Vector2::new(x, y));
        assert!((uv.x - (458.654 * xd + 367.215)).abs() < 1e-12);
        assert!((uv.y - (457.296 * yd + 248.375)).abs() < 1e-12);
    }

    #[test]
    fn equidistant_matches_hand_computed_value() {
        let cam = davis();
        let p = Vector3::new(0.6, 0.8, 1.0); // r = 1, θ = π/4
        let t = std::f64::consts::FRAC_PI_4;
        let td = t
            * (1.0 - 0.02758 * t.powi(2) - 0.00659 * t.powi(4) + 0.00086 * t.powi(6)
                - 0.00031 * t.powi(8));
        let uv = cam.project(&p).unwrap();
        assert!((uv.x - (172.990 * 0.6 * td + 163.336)).abs() < 1e-12);
        assert!((uv.y - (172.983 * 0.8 * td + 134.995)).abs() < 1e-12);
    }

    #[test]
    fn virtual_pinhole_matches_vins_formula() {
        let cam = euroc_cam0();
        let uv = Vector2::new(10.0, 470.0);
        let xy = cam.undistort(&uv).unwrap();
        let v = cam.to_virtual_pinhole(&uv, 460.0).unwrap();
        assert!((v - Vector2::new(460.0 * xy.x + 376.0, 460.0 * xy.y + 240.0)).norm() < 1e-12);
        let up = cam.undistort_pixel(&uv).unwrap();
        assert!(
            (up - Vector2::new(458.654 * xy.x + 367.215, 457.296 * xy.y + 248.375)).norm() < 1e-12
        );
    }

    #[test]
    #[ignore = "timing; run with --ignored --nocapture in release"]
    fn time_undistort() {
        for (name, cam) in all_real_cameras() {
            let pts = dense_pixel_grid(cam.width_px(), cam.height_px());
            let t = std::time::Instant::now();
            let mut acc = 0.0;
            for _ in 0..20 {
                for uv in &pts {
                    acc += cam.undistort(uv).unwrap().x;
                }
            }
            let ns = t.elapsed().as_nanos() as f64 / (20 * pts.len()) as f64;
            println!("{name}: undistort {ns:.0} ns/point ({acc:.1})");
        }
    }
}
