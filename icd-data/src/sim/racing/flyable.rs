//! Certified laps: [`FlyableLap`], a lap whose attitude is proven defined on its whole domain
//! ([`certify_attitude`]), and the only [`Trajectory`] made of a lap.
//!
//! It proves and samples a given lap; it must not draw or fit one.

use super::lap::LapTrajectory;
use crate::sim::trajectory::{KinematicState, Trajectory};
use crate::types::GRAVITY_M_S2;
use nalgebra::{UnitQuaternion, Vector3};

/// A [`LapTrajectory`] whose attitude ([`flat_attitude`](super::flat_attitude)) is proven defined at every time of
/// its domain: the only [`Trajectory`] made of a lap. A `LapTrajectory` has public fields (it
/// is also written to sim.json), so any hand-built one may hover, fall freely or point its
/// thrust along its heading somewhere; [`FlyableLap::new`] rejects those with an error instead
/// of a panic at sensor-sampling time.
#[derive(Debug, Clone, PartialEq)]
pub struct FlyableLap {
    // Private: a `FlyableLap` exists only if `certify_attitude` accepted this lap.
    lap: LapTrajectory,
}

impl FlyableLap {
    /// Certifies `lap` (see [`certify_attitude`]); `Err` names the first time where the
    /// attitude is undefined or too close to a singularity.
    pub fn new(lap: LapTrajectory) -> crate::error::Result<Self> {
        certify_attitude(&lap).map_err(crate::error::DataError::Config)?;
        Ok(FlyableLap { lap })
    }

    /// The certified lap.
    pub fn lap(&self) -> &LapTrajectory {
        &self.lap
    }

    /// The lap, giving up the certificate.
    pub fn into_lap(self) -> LapTrajectory {
        self.lap
    }
}

/// Smallest step of [`certify_attitude`] \[s\]: a lap that needs a finer one passes within
/// ~1e-6 of a singular attitude, where its body rate is far beyond any real flight.
const CERTIFY_MIN_STEP_S: f64 = 1e-6;

/// Step budget of [`certify_attitude`]: built-in laps need ~1e4 steps (~5 ms each over ≤ 86 s);
/// the budget only stops absurd hand-built domains (e.g. `end_s = 1e12`) from looping for hours.
const CERTIFY_MAX_STEPS: usize = 10_000_000;

/// Proves that [`flat_attitude`](super::flat_attitude) is `Some` on all of `[lap.start_s, lap.end_s]`, not just at
/// sample times.
///
/// With h the heading vector ([`LapTrajectory::heading`]: the chord p_xy(t + L) − p_xy(t), or
/// v_xy when L = 0), y_h = e_z × h, β = a + g e_z + d_y v, α = a + g e_z + d_x v,
/// w = y_h × α (∥ x_b) and q = β × w (∥ y_b), [`flat_attitude_with_heading`](super::flat_attitude_with_heading) fails only when
/// ‖h‖ < 1e-9, ‖y_c × α‖ < 1e-6 ‖α‖ or ‖β × x_b‖ < 1e-6 ‖β‖; with ‖w‖ ≥ 2e-6 H L and
/// ‖q‖ ≥ 2e-6 B H L (H, L, B upper bounds of ‖h‖, ‖α‖, ‖β‖) neither of the last two can
/// happen. The series bounds the derivatives on the
/// whole time axis: with G_n = Σ κ^n (‖a‖ + ‖b‖) and the phase-rate bounds θ̇ ≤ Ω(1 + Σ|ε|) = T₁,
/// |θ̈| ≤ Ω Σ|ε|ν = T₂, |θ⃛| ≤ Ω Σ|ε|ν² = T₃: ‖v‖ ≤ V = G₁T₁, ‖a‖ ≤ A = G₂T₁² + G₁T₂,
/// ‖j‖ ≤ J = G₃T₁³ + 3G₂T₁T₂ + G₁T₃; B = A + g + |d_y|V, ‖β̇‖ ≤ J + |d_y|A, L = A + g + |d_x|V,
/// ‖α̇‖ ≤ J + |d_x|A; the heading vector has ‖h‖ ≤ H and ‖ḣ‖ ≤ Ḣ with (H, Ḣ) = (V L, A L) for
/// the chord (mean-value theorem) or (V, A) for the velocity; ‖ẇ‖ ≤ Ḣ L + H (J + |d_x|A) = W
/// and ‖q̇‖ ≤ (J + |d_y|A) H L + B W = Q. So from a time t, for a step δ with
/// ‖h(t)‖ − Ḣδ ≥ 2e-9, ‖w(t)‖ − Wδ ≥ 2e-6·HL and ‖q(t)‖ − Qδ ≥ 2e-6·BHL, all conditions hold on \[t, t + δ\] with a factor-2 margin for
/// round-off. Walking the domain with the largest such δ covers it completely; a δ below
/// `CERTIFY_MIN_STEP_S` (or a non-finite value) is a failure.
pub fn certify_attitude(lap: &LapTrajectory) -> Result<(), String> {
    let harmonic_sum = |n: i32| -> f64 {
        lap.terms
            .iter()
            .map(|t| {
                t.wave_number.abs().powi(n)
                    * (Vector3::from(t.cos_m).norm() + Vector3::from(t.sin_m).norm())
            })
            .sum()
    };
    let (g1, g2, g3) = (harmonic_sum(1), harmonic_sum(2), harmonic_sum(3));
    let om = lap.phase_rate_rad_s.abs();
    let (mut e0, mut e1, mut e2) = (0.0, 0.0, 0.0);
    for p in &lap.pace {
        let (e, nu) = (p.amplitude.abs(), p.rate_rad_s.abs());
        e0 += e;
        e1 += e * nu;
        e2 += e * nu * nu;
    }
    let (t1, t2, t3) = (om * (1.0 + e0), om * e1, om * e2);
    let v_max = g1 * t1;
    let a_max = g2 * t1 * t1 + g1 * t2;
    let j_max = g3 * t1 * t1 * t1 + 3.0 * g2 * t1 * t2 + g1 * t3;
    let (dx, dy) = (lap.rotor_drag_1_s[0].abs(), lap.rotor_drag_1_s[1].abs());
    let b_max = a_max + GRAVITY_M_S2 + dy * v_max;
    let l_max = a_max + GRAVITY_M_S2 + dx * v_max;
    let look = lap.heading_lookahead_s;
    let (h_max, h_rate) = if look > 0.0 {
        (v_max * look, a_max * look)
    } else {
        (v_max, a_max)
    };
    let w_rate = h_rate * l_max + h_max * (j_max + dx * a_max);
    let q_rate = (j_max + dy * a_max) * h_max * l_max + b_max * w_rate;
    let w_floor = 2e-6 * h_max * l_max;
    let q_floor = w_floor * b_max;
    if !(lap.end_s >= lap.start_s) {
        return Err(format!(
            "lap domain [{}, {}] s is empty or not a number",
            lap.start_s, lap.end_s
        ));
    }
    let mut t = lap.start_s;
    for _ in 0..CERTIFY_MAX_STEPS {
        let f = lap.flat_outputs(t);
        let u = f.a + Vector3::z() * GRAVITY_M_S2;
        let (h, _) = lap.heading(t, &f);
        let beta = u + f.v * lap.rotor_drag_1_s[1];
        let alpha = u + f.v * lap.rotor_drag_1_s[0];
        let w = Vector3::z().cross(&h).cross(&alpha);
        let q = beta.cross(&w);
        let step = ((h.norm() - 2e-9) / h_rate)
            .min((w.norm() - w_floor) / w_rate)
            .min((q.norm() - q_floor) / q_rate);
        if !(step >= CERTIFY_MIN_STEP_S) {
            return Err(format!(
                "lap attitude undefined or nearly singular at t = {t:.6} s (horizontal speed {:.3e} m/s, heading vector {:.3e}, thrust {:.3e} m/s², thrust-heading sine {:.3e}): the heading follows the horizontal path and body z the thrust, so a lap must never hover, fall freely or thrust along its heading",
                f.v.xy().norm(),
                h.norm(),
                alpha.norm(),
                w.norm() / (alpha.norm() * h.norm())
            ));
        }
        t += step;
        if t >= lap.end_s {
            return Ok(());
        }
    }
    Err(format!(
        "lap [{}, {}] s not certified within {CERTIFY_MAX_STEPS} steps (stopped at t = {t:.6} s): domain too long or attitude too close to singular",
        lap.start_s, lap.end_s
    ))
}

impl Trajectory for FlyableLap {
    fn start_s(&self) -> f64 {
        self.lap.start_s
    }
    fn end_s(&self) -> f64 {
        self.lap.end_s
    }
    fn state(&self, t_s: f64) -> KinematicState {
        let t = t_s.clamp(self.lap.start_s, self.lap.end_s);
        let (f, att) = self.lap.attitude(t);
        // Cannot fail: `t` is in the domain, and `FlyableLap::new` (the only constructor) ran
        // `certify_attitude`, which proves the attitude is defined on the whole domain.
        let (r, w) = att.expect("attitude certified on the whole domain");
        KinematicState {
            t_s: t,
            position_m: f.p,
            velocity_m_s: f.v,
            acceleration_m_s2: f.a,
            orientation: UnitQuaternion::from_rotation_matrix(&r),
            angular_velocity_rad_s: w,
        }
    }
}
