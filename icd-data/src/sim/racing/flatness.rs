//! Quadrotor differential flatness with linear rotor drag (Faessler, Franchi, Scaramuzza,
//! RA-L 2018, arXiv 1712.02402, §IV): attitude, exact body rate and collective thrust from the
//! position derivatives ([`FlatOutputs`]) and a heading vector.
//!
//! Pointwise formulas only; it must not know about laps, their phase or their fitting.

use crate::so3::vee;
use crate::types::GRAVITY_M_S2;
use nalgebra::{Matrix3, Rotation3, Vector3};

/// An attitude `R_world_body` and its body-frame rate \[rad/s\].
pub type AttitudeAndRate = (Rotation3<f64>, Vector3<f64>);

/// Position and its first three time derivatives.
#[derive(Debug, Clone, Copy)]
pub struct FlatOutputs {
    pub p: Vector3<f64>,
    pub v: Vector3<f64>,
    pub a: Vector3<f64>,
    pub j: Vector3<f64>,
}

/// Mass-normalised collective thrust of the flatness solution with drag:
/// `c = z_bᵀ (a + g e_z + d_z v)` (the body-z row of `a + g e_z = c z_b − R D Rᵀ v`).
pub fn collective_thrust(f: &FlatOutputs, r: &Rotation3<f64>, drag_1_s: &Vector3<f64>) -> f64 {
    let z = r.matrix().column(2).into_owned();
    z.dot(&(f.a + Vector3::z() * GRAVITY_M_S2 + f.v * drag_1_s.z))
}

/// Derivative of `u/‖u‖` given `u` and `u̇`: `(I − n nᵀ) u̇ / ‖u‖`.
fn normalized_with_rate(
    u: &Vector3<f64>,
    du: &Vector3<f64>,
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let nu = u.norm();
    if nu < 1e-9 {
        return None;
    }
    let n = u / nu;
    Some((n, (du - n * n.dot(du)) / nu))
}

/// Quadrotor attitude from the flat outputs under linear rotor drag with body x following the
/// horizontal velocity: [`flat_attitude_with_heading`] with the heading vector `v_xy`.
pub fn flat_attitude(
    f: &FlatOutputs,
    drag_1_s: &Vector3<f64>,
) -> Option<(Rotation3<f64>, Vector3<f64>)> {
    let h = Vector3::new(f.v.x, f.v.y, 0.0);
    let dh = Vector3::new(f.a.x, f.a.y, 0.0);
    flat_attitude_with_heading(f, drag_1_s, &h, &dh)
}

/// Quadrotor attitude from the flat outputs under linear rotor drag, and its exact body rate.
///
/// Faessler et al. (RA-L 2018, §IV): projecting `a + g e_z = c z_b − R D Rᵀ v` on the body
/// axes gives `x_bᵀ α = 0` with α = a + g e_z + d_x v and `y_bᵀ β = 0` with
/// β = a + g e_z + d_y v. The heading constraint (the paper's eq. 18–20) keeps body x in the
/// vertical plane of the heading direction x_c = h/‖h‖ (`heading`, with derivative
/// `heading_rate`), i.e. `x_bᵀ y_c = 0` with y_c = e_z × x_c, so the yaw of body x is the
/// heading's; hence x_b ∥ y_c × α, y_b ∥ β × x_b, z_b = x_b × y_b; without drag this is
/// z_b ∥ a + g e_z. The
/// body-frame specific force is then exactly `c e_z − D v_body` ([`collective_thrust`] gives c).
/// Each unit vector's derivative follows from the normalisation rule, with α̇ = j + d_x a and
/// β̇ = j + d_y a; then ω = vee(Rᵀ Ṙ). Returns `None` where the attitude is undefined (zero
/// heading vector; α along y_c, e.g. free fall; β along body x).
pub fn flat_attitude_with_heading(
    f: &FlatOutputs,
    drag_1_s: &Vector3<f64>,
    heading: &Vector3<f64>,
    heading_rate: &Vector3<f64>,
) -> Option<(Rotation3<f64>, Vector3<f64>)> {
    let u = f.a + Vector3::z() * GRAVITY_M_S2;
    let (alpha, dalpha) = (u + f.v * drag_1_s.x, f.j + f.a * drag_1_s.x);
    let (beta, dbeta) = (u + f.v * drag_1_s.y, f.j + f.a * drag_1_s.y);
    let (xc, dxc) = normalized_with_rate(heading, heading_rate)?;
    let (yc, dyc) = (Vector3::z().cross(&xc), Vector3::z().cross(&dxc));
    let w = yc.cross(&alpha);
    if w.norm() < 1e-6 * alpha.norm() {
        return None;
    }
    let dw = dyc.cross(&alpha) + yc.cross(&dalpha);
    let (x, dx) = normalized_with_rate(&w, &dw)?;
    let s = beta.cross(&x);
    if s.norm() < 1e-6 * beta.norm() {
        return None;
    }
    let ds = dbeta.cross(&x) + beta.cross(&dx);
    let (y, dy) = normalized_with_rate(&s, &ds)?;
    let z = x.cross(&y);
    let dz = dx.cross(&y) + x.cross(&dy);
    let r = Matrix3::from_columns(&[x, y, z]);
    let dr = Matrix3::from_columns(&[dx, dy, dz]);
    let omega = vee(&(r.transpose() * dr));
    Some((Rotation3::from_matrix_unchecked(r), omega))
}
