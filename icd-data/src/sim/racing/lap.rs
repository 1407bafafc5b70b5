//! The lap curve itself ([`LapTrajectory`]): a trigonometric position series in a lap phase
//! θ(t) with a varying pace, its exact derivatives of every order through the chain rule, the
//! heading vector, the attitude of the flatness solution along it, and the as-flown statistics
//! ([`LapStats`]).
//!
//! It evaluates a given lap; it must not draw, fit or certify one (see `fitting` and
//! `flyable`).

use super::flatness::{
    AttitudeAndRate, FlatOutputs, collective_thrust, flat_attitude_with_heading,
};
use crate::stats::percentile;
use crate::types::GRAVITY_M_S2;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// Statistics of a lap as flown, for comparison with the envelope (saved in sim.json).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LapStats {
    pub max_speed_m_s: f64,
    pub mean_speed_m_s: f64,
    pub p99_acc_m_s2: f64,
    pub p99_gyro_rad_s: f64,
    pub min_horizontal_speed_m_s: f64,
    /// Mass-normalised collective thrust `c` \[g\].
    pub min_thrust_g: f64,
    pub max_thrust_g: f64,
    /// Mean lap time `2π/Ω` \[s\].
    pub lap_time_s: f64,
    /// Laps flown over the sequence (phase advance / 2π).
    pub laps: f64,
}

/// One term `a cos κθ + b sin κθ` of a lap's position series (`a`, `b` per world axis \[m\]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ShapeTerm {
    /// κ, cycles per lap: an integer for the closed base lap, `k + μ` for a deformation term.
    pub wave_number: f64,
    pub cos_m: [f64; 3],
    pub sin_m: [f64; 3],
}

/// One term `ε sin(ν t + φ)` of the pace: the phase rate is `Ω (1 + Σ ε sin(ν t + φ))`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PaceTerm {
    /// ε, relative.
    pub amplitude: f64,
    /// ν \[rad/s\].
    pub rate_rad_s: f64,
    /// φ \[rad\].
    pub phase_rad: f64,
}

/// A lap `p(θ) = c + Σ a cos κθ + b sin κθ` flown at the phase θ(t) = θ₀ + Ω τ(t), with
/// `τ(t) = t + Σ (ε/ν)(cos φ − cos(ν t + φ))` (so θ̇ = Ω (1 + Σ ε sin(ν t + φ))), and the
/// rotor drag the attitude is computed with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LapTrajectory {
    pub start_s: f64,
    pub end_s: f64,
    pub center_m: [f64; 3],
    /// Base harmonics (κ = 1, 2, 3) followed by the deformation terms.
    pub terms: Vec<ShapeTerm>,
    pub phase0_rad: f64,
    /// Ω \[rad/s\]: mean phase rate; mean lap time 2π/Ω.
    pub phase_rate_rad_s: f64,
    pub pace: Vec<PaceTerm>,
    /// `[d_x, d_y, d_z]` \[1/s\], see [`RotorDragConfig`](super::RotorDragConfig).
    pub rotor_drag_1_s: [f64; 3],
    /// L \[s\]: body x points along the horizontal chord `p(t + L) − p(t)` (L = 0: along the
    /// horizontal velocity), see [`RacingConfig::heading_lead_s`](super::RacingConfig::heading_lead_s).
    pub heading_lookahead_s: f64,
}

impl LapTrajectory {
    /// `p(θ)` and its first three θ-derivatives. The n-th θ-derivative of
    /// `a cos κθ + b sin κθ` is `κ^n (a cos(κθ + nπ/2) + b sin(κθ + nπ/2))`.
    pub fn theta_derivatives(&self, theta: f64) -> [Vector3<f64>; 4] {
        let mut g = [
            Vector3::from(self.center_m),
            Vector3::zeros(),
            Vector3::zeros(),
            Vector3::zeros(),
        ];
        for term in &self.terms {
            let k = term.wave_number;
            let (a, b) = (Vector3::from(term.cos_m), Vector3::from(term.sin_m));
            // cos/sin of κθ + nπ/2 cycle through (c, s), (−s, c), (−c, −s), (s, −c).
            let (s, c) = (k * theta).sin_cos();
            let cs = [(c, s), (-s, c), (-c, -s), (s, -c)];
            let mut scale = 1.0;
            for (gn, (cn, sn)) in g.iter_mut().zip(cs) {
                *gn += (a * cn + b * sn) * scale;
                scale *= k;
            }
        }
        g
    }

    /// θ(t) and its first three time derivatives.
    pub fn phase(&self, t_s: f64) -> [f64; 4] {
        let tr = t_s - self.start_s;
        let om = self.phase_rate_rad_s;
        let mut out = [self.phase0_rad + om * self.tau(tr), om, 0.0, 0.0];
        for p in &self.pace {
            let (s, c) = (p.rate_rad_s * tr + p.phase_rad).sin_cos();
            let (e, nu) = (p.amplitude, p.rate_rad_s);
            out[1] += om * e * s;
            out[2] += om * e * nu * c;
            out[3] -= om * e * nu * nu * s;
        }
        out
    }

    /// Position and derivatives up to jerk at `t_s`, exact: by the chain rule through θ(t),
    /// ṗ = p_θ θ̇, p̈ = p_θθ θ̇² + p_θ θ̈, p⃛ = p_θθθ θ̇³ + 3 p_θθ θ̇ θ̈ + p_θ θ⃛.
    pub fn flat_outputs(&self, t_s: f64) -> FlatOutputs {
        let [theta, th1, th2, th3] = self.phase(t_s);
        let g = self.theta_derivatives(theta);
        FlatOutputs {
            p: g[0],
            v: g[1] * th1,
            a: g[2] * (th1 * th1) + g[1] * th2,
            j: g[3] * (th1 * th1 * th1) + g[2] * (3.0 * th1 * th2) + g[1] * th3,
        }
    }

    /// The heading vector (horizontal, not normalised) and its time derivative at `t_s`:
    /// `p_xy(t + L) − p_xy(t)` and `v_xy(t + L) − v_xy(t)`, or `v_xy`, `a_xy` when L = 0.
    pub fn heading(&self, t_s: f64, f: &FlatOutputs) -> (Vector3<f64>, Vector3<f64>) {
        let horizontal = |v: Vector3<f64>| Vector3::new(v.x, v.y, 0.0);
        if self.heading_lookahead_s > 0.0 {
            let ahead = self.flat_outputs(t_s + self.heading_lookahead_s);
            (horizontal(ahead.p - f.p), horizontal(ahead.v - f.v))
        } else {
            (horizontal(f.v), horizontal(f.a))
        }
    }

    /// Attitude and body rate at `t_s` ([`flat_attitude_with_heading`] with this lap's drag and
    /// heading), with the flat outputs.
    pub fn attitude(&self, t_s: f64) -> (FlatOutputs, Option<AttitudeAndRate>) {
        let f = self.flat_outputs(t_s);
        let (h, dh) = self.heading(t_s, &f);
        let att = flat_attitude_with_heading(&f, &Vector3::from(self.rotor_drag_1_s), &h, &dh);
        (f, att)
    }

    /// τ(t) = t + Σ (ε/ν)(cos φ − cos(ν t + φ)), so that θ(t) = θ₀ + Ω τ(t) (a term with ν = 0
    /// is a constant rate change ε sin φ).
    pub fn tau(&self, t_rel_s: f64) -> f64 {
        let mut tau = t_rel_s;
        for p in &self.pace {
            tau += if p.rate_rad_s != 0.0 {
                p.amplitude / p.rate_rad_s
                    * (p.phase_rad.cos() - (p.rate_rad_s * t_rel_s + p.phase_rad).cos())
            } else {
                p.amplitude * p.phase_rad.sin() * t_rel_s
            };
        }
        tau
    }

    /// Statistics over `duration_s` from the start, sampled at `rate_hz`.
    pub fn stats(&self, duration_s: f64, rate_hz: f64) -> LapStats {
        let n = ((duration_s * rate_hz).round() as usize).max(16);
        let mut speeds = Vec::with_capacity(n + 1);
        let mut accs = Vec::with_capacity(n + 1);
        let mut gyros = Vec::with_capacity(n + 1);
        let (mut min_h, mut min_thr, mut max_thr) = (f64::INFINITY, f64::INFINITY, 0.0f64);
        let drag = Vector3::from(self.rotor_drag_1_s);
        for i in 0..=n {
            let t = self.start_s + duration_s * i as f64 / n as f64;
            let (f, att) = self.attitude(t);
            speeds.push(f.v.norm());
            accs.push(f.a.norm());
            min_h = min_h.min(f.v.xy().norm());
            if let Some((r, w)) = att {
                let thr = collective_thrust(&f, &r, &drag) / GRAVITY_M_S2;
                min_thr = min_thr.min(thr);
                max_thr = max_thr.max(thr);
                gyros.push(w.norm());
            } else {
                min_thr = f64::NEG_INFINITY;
                gyros.push(f64::INFINITY);
            }
        }
        LapStats {
            max_speed_m_s: speeds.iter().cloned().fold(0.0, f64::max),
            mean_speed_m_s: speeds.iter().sum::<f64>() / speeds.len() as f64,
            p99_acc_m_s2: percentile(&mut accs, 0.99).expect("at least 17 samples"),
            p99_gyro_rad_s: percentile(&mut gyros, 0.99).expect("at least 17 samples"),
            min_horizontal_speed_m_s: min_h,
            min_thrust_g: min_thr,
            max_thrust_g: max_thr,
            lap_time_s: TAU / self.phase_rate_rad_s,
            laps: self.phase_rate_rad_s * self.tau(duration_s) / TAU,
        }
    }
}
