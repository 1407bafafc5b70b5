//! Built-in drone-racing laps: the embedded default trajectories (no external files).
//!
//! Each of the 16 UZH-FPV sequences with ground truth gets a lap curve with the real
//! sequence's name and exact duration, flown repeatedly as on a race track. The lap is a
//! trigonometric series in a lap phase θ(t) (per axis): a closed base lap of harmonics 1–3,
//! whose shape is drawn from a per-sequence seed, plus the lap-to-lap variation measured on the
//! real lap flights ([`LapVariationConfig`]): deformation terms at k + μ cycles per lap
//! (k = 0…3, μ ∈ \[0.3, 0.7\]), which shift by 2πμ from one lap to the next, so no two laps are
//! the same, and a pace θ̇ = Ω(1 + Σ ε sin(ν t + φ)) with rates at k + μ cycles per lap
//! (k = 0…2). Everything is C^∞ with exact derivatives of every order (no joins between
//! laps), which the IMU needs: the accelerometer is a second and the gyroscope a third
//! derivative of position. The extent is fitted to the real sequence's over the flown
//! trajectory, Ω to its mean speed, and among a few candidate shapes the one whose max speed,
//! p99 ‖a‖ and p99 ‖ω‖ are closest to the real motion statistics (`../shared/data/README.md`)
//! is kept, so each simulated flight stays within the real sequence's envelope.
//!
//! Attitude follows quadrotor differential flatness with linear rotor drag (Faessler,
//! Franchi, Scaramuzza, RA-L 2018, arXiv 1712.02402, §IV; [`flat_attitude`]):
//! `a = −g e_z + c R e_z − R D Rᵀ v`, with D identified from the real ground truth
//! ([`RotorDragConfig`]), and the heading (body x) follows the horizontal velocity (an FPV
//! pilot flies where the camera looks). The accelerometer of such a lap reads
//! `c e_z − D v_body`: its horizontal axes carry the velocity, as a real quadrotor's do. The
//! body rate is computed analytically from the jerk and the acceleration.

use super::trajectory::{KinematicState, Trajectory, vee};
use crate::types::GRAVITY_M_S2;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// Where a sequence was flown: decides the scene (landmark map) and the exposure time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Environment {
    /// The UZH-FPV hangar: a closed room, landmarks on floor, walls and ceiling.
    Indoor,
    /// The outdoor field: ground plane, sparse structures and a distant tree line.
    Outdoor,
}

/// Camera mounting of the sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraRig {
    /// Optical axis along the body x axis (forward), image x to the right.
    Forward,
    /// Optical axis pitched 45° down from body x. Measured on the real data: the Davis frame's
    /// z axis expressed in the Snapdragon body frame is (0.713, −0.013, −0.701) on indoor_45_4
    /// and (0.993, −0.112, −0.019) on indoor_forward_3.
    Down45,
}

impl Environment {
    /// From a UZH-FPV sequence name (`indoor_…` / `outdoor_…`).
    pub fn from_name(name: &str) -> Self {
        if name.starts_with("outdoor") {
            Environment::Outdoor
        } else {
            Environment::Indoor
        }
    }
}

impl CameraRig {
    /// From a UZH-FPV sequence name (`…_45_…` / `…_forward_…`).
    pub fn from_name(name: &str) -> Self {
        if name.contains("_45") {
            CameraRig::Down45
        } else {
            CameraRig::Forward
        }
    }
}

/// Motion statistics of a real sequence (finite differences of the v3 ground truth at 500 Hz,
/// table in `../shared/data/README.md`): the envelope the built-in lap is fitted into.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MotionEnvelope {
    pub max_speed_m_s: f64,
    pub mean_speed_m_s: f64,
    pub p99_acc_m_s2: f64,
    pub p99_gyro_rad_s: f64,
    /// Bounding-box extent x × y × z \[m\].
    pub extent_m: [f64; 3],
}

/// One real sequence: name, exact ground-truth duration and motion statistics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SequenceSpec {
    pub name: &'static str,
    /// `t_last − t_first` of the real v3 ground truth \[s\].
    pub duration_s: f64,
    pub envelope: MotionEnvelope,
}

impl SequenceSpec {
    pub fn environment(&self) -> Environment {
        Environment::from_name(self.name)
    }
    pub fn rig(&self) -> CameraRig {
        CameraRig::from_name(self.name)
    }
}

const fn spec(
    name: &'static str,
    duration_s: f64,
    max_speed_m_s: f64,
    mean_speed_m_s: f64,
    p99_acc_m_s2: f64,
    p99_gyro_rad_s: f64,
    extent_m: [f64; 3],
) -> SequenceSpec {
    SequenceSpec {
        name,
        duration_s,
        envelope: MotionEnvelope {
            max_speed_m_s,
            mean_speed_m_s,
            p99_acc_m_s2,
            p99_gyro_rad_s,
            extent_m,
        },
    }
}

/// The 16 UZH-FPV sequences with ground truth (durations sum to 618.968 s).
#[rustfmt::skip]
pub const UZH_FPV_SEQUENCES: [SequenceSpec; 16] = [
    // name, duration [s], max speed [m/s], mean speed [m/s], p99 |a| [m/s²], p99 |ω| [rad/s],
    // extent x y z [m]
    spec("indoor_forward_3",   49.498,   9.3,  5.6,  13.1,  3.2, [19.0, 14.0, 2.6]),
    spec("indoor_forward_5",   19.298,   4.7,  2.8,   3.3,  1.2, [19.0, 14.0, 1.9]),
    spec("indoor_forward_6",   30.198,  11.8,  6.9,  20.7,  4.1, [19.0, 16.0, 2.9]),
    spec("indoor_forward_7",   66.698,  12.1,  4.7,  17.4,  5.8, [21.0, 12.0, 3.4]),
    spec("indoor_forward_9",   28.798,   7.9,  4.3,   8.1,  2.0, [20.0, 12.0, 2.2]),
    spec("indoor_forward_10",  29.898,   8.5,  4.4,  11.5,  2.0, [19.0, 13.0, 2.2]),
    spec("indoor_45_2",        49.398,   7.0,  4.2,   7.5,  2.0, [22.0, 9.0, 2.1]),
    spec("indoor_45_4",        43.198,   5.9,  3.8,   6.4,  1.5, [21.0, 10.0, 2.0]),
    spec("indoor_45_9",        21.398,  10.4,  6.0,  17.2,  2.7, [21.0, 9.0, 2.7]),
    spec("indoor_45_12",       40.298,   4.1,  2.7,   3.6,  1.1, [21.0, 9.0, 2.0]),
    spec("indoor_45_13",       37.398,   7.7,  4.3,   8.2,  1.8, [21.0, 9.0, 2.1]),
    spec("indoor_45_14",       36.998,  11.7,  5.8,  17.2,  3.0, [21.0, 11.0, 1.9]),
    spec("outdoor_forward_1",  42.598,   8.4,  5.4,   8.6,  1.5, [32.0, 38.0, 4.9]),
    spec("outdoor_forward_3",  85.698,  11.3,  7.9,  12.2,  1.9, [32.0, 43.0, 4.8]),
    spec("outdoor_forward_5",  17.598,  20.4,  8.0,  11.7,  1.9, [46.0, 65.0, 4.8]),
    spec("outdoor_45_1",       19.998,  11.9,  6.6,  11.9,  2.1, [26.0, 32.0, 3.2]),
];

/// Looks a sequence up by name.
pub fn sequence_spec(name: &str) -> Option<&'static SequenceSpec> {
    UZH_FPV_SEQUENCES.iter().find(|s| s.name == name)
}

/// Settings of the built-in generator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RacingConfig {
    /// Candidate lap shapes drawn per sequence; the one closest to the real envelope is kept.
    /// 64: enough for a close fit and for a flyable lap on slow sequences, cheap (each
    /// candidate is scored at 25 Hz over the sequence).
    pub candidate_shapes: usize,
    /// Height of the lowest point of the lap above the floor / ground \[m\]. Racing gates put
    /// the lowest passes ~0.5 m above the floor.
    pub min_height_m: f64,
    /// Smallest allowed horizontal speed \[m/s\]: the heading follows the horizontal velocity,
    /// which is undefined at hover; a racing lap never stops (slow turns keep the yaw rate
    /// bounded, and the envelope score rejects laps whose yaw rate spikes).
    pub min_horizontal_speed_m_s: f64,
    /// Smallest allowed mass-normalised collective thrust \[g\]: a quadrotor cannot pull down,
    /// and the thrust axis is undefined in free fall.
    pub min_thrust_g: f64,
    /// Largest allowed mass-normalised collective thrust \[g\]: racing quadrotors have a
    /// thrust-to-weight ratio of ~4–8; 5 g keeps every lap flyable.
    pub max_thrust_g: f64,
    /// Linear rotor drag identified from the real ground truth.
    pub rotor_drag: RotorDragConfig,
    /// Lap-to-lap variation measured on the real lap flights.
    pub lap_variation: LapVariationConfig,
    /// How far the heading leads the course \[s\]: body x points along the horizontal chord to
    /// the position `2 · heading_lead_s` later, which on a turn of course rate χ̇ leads the
    /// velocity direction by `heading_lead_s · χ̇` (the chord of an arc points along the tangent
    /// at its middle). Measured (`icd-data identify-laps`, lap flights indoor_forward_3, 6, 9, 10
    /// pooled): the real sideslip ψ − χ follows the course rate with a slope of 0.38 s
    /// (correlation 0.81; sideslip std 27°): FPV pilots turn the camera into a turn before the
    /// velocity follows. 0 makes body x follow the horizontal velocity.
    pub heading_lead_s: f64,
}

/// Linear rotor drag `D = diag(d_x, d_y, d_z)` \[1/s\] in the body frame (Faessler et al. RA-L
/// 2018): `a = −g e_z + c R e_z − R D Rᵀ v`. Values from `icd-data identify-drag --trajectories
/// ../shared/data/uzh-fpv-gt` (the least-squares line of body specific force on body
/// velocity, [`super::identify`]), pooled over the real sequences of each environment: the
/// pool of all 16 sequences (d_x 0.301, d_y 0.346) mixes indoor flights with faster outdoor
/// ones whose linear slope along x is larger (the slope grows with speed), and would put
/// indoor_forward_9's x slope 28 % off. `d_z = 0`: not identifiable (unknown thrust) and
/// without effect on the simulated IMU.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RotorDragConfig {
    /// Indoor sequences (12 real flights pooled, 453 s): R² 0.77 (x), 0.78 (y).
    pub indoor_1_s: [f64; 3],
    /// Outdoor sequences (4 real flights pooled, 166 s): R² 0.86 (x), 0.95 (y).
    pub outdoor_1_s: [f64; 3],
}

impl Default for RotorDragConfig {
    fn default() -> Self {
        RotorDragConfig {
            indoor_1_s: [0.252, 0.383, 0.0],
            outdoor_1_s: [0.372, 0.315, 0.0],
        }
    }
}

impl RotorDragConfig {
    /// The coefficients of an environment.
    pub fn for_environment(&self, env: Environment) -> [f64; 3] {
        match env {
            Environment::Indoor => self.indoor_1_s,
            Environment::Outdoor => self.outdoor_1_s,
        }
    }
}

/// How much successive laps differ, as measured by `icd-data identify-laps --trajectories
/// ../shared/data/uzh-fpv-gt --sequences indoor_forward_3,5,6,7,9,10` ([`super::identify`]):
/// the real lap flights among them (indoor_forward_3, 6, 9, 10; 5 has no repeated lap and 7
/// is free flight, 39 % of it matched) pooled, take-off lap excluded. The generator sizes its
/// lap deformation so that `realization_margin` × these are the expected RMS differences
/// between successive laps at matched phase, and its pace terms to the lap-time spread.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LapVariationConfig {
    /// RMS horizontal distance between a point of a lap and the closest point of the next lap
    /// \[m\] (real: 0.625; per flight 0.50–1.09).
    pub horizontal_m: f64,
    /// RMS vertical distance between them \[m\] (real: 0.408; per flight 0.36–0.49).
    pub vertical_m: f64,
    /// Relative standard deviation of the time from a point of a lap to the matched point of
    /// the next (real: 0.032), the pilot's lap-to-lap pace. The pace terms are sized to it
    /// alone; the relative speed difference at matched phase (real RMS 0.174) needs no term of
    /// its own: the deformation moves the matched point along a lap whose speed changes with
    /// curvature, which gives the built-in laps more than that already (measured 0.19–0.22
    /// with the pace terms off).
    pub lap_time_rel_std: f64,
    /// Range of the fractional cycles per lap of each deformation and pace term: a term at
    /// `k + μ` cycles per lap shifts by the phase 2πμ from one lap to the next, so it changes
    /// every lap (μ ∉ {0, 1}) without repeating within a few laps. \[0.3, 0.7\] keeps
    /// |sin πμ| ≥ 0.81: every term contributes to the lap-to-lap difference.
    pub detune_range: [f64; 2],
    /// Deformation terms per axis, at k + μ cycles per lap for k = 0 … n − 1. Four, like the
    /// base lap's harmonics 1–3 plus a slow drift of the whole lap (k = 0).
    pub deformation_terms: usize,
    /// Factor on `horizontal_m` and `vertical_m` for the expected deformation: the spread a
    /// sequence actually shows (2–6 laps of four quasi-periodic terms, measured by the same
    /// closest-point matching) scatters by about ±10 % around its expected value, and the
    /// built-in laps must vary at least as much as the real ones. 1.15: the pooled spread of
    /// the 16 built-in sequences comes out 12 % above the real one.
    pub realization_margin: f64,
    /// Pace terms, at k + μ cycles per lap for k = 0 … n − 1.
    pub pace_terms: usize,
}

impl Default for LapVariationConfig {
    fn default() -> Self {
        LapVariationConfig {
            horizontal_m: 0.625,
            vertical_m: 0.408,
            lap_time_rel_std: 0.032,
            detune_range: [0.3, 0.7],
            deformation_terms: 4,
            realization_margin: 1.15,
            pace_terms: 3,
        }
    }
}

impl Default for RacingConfig {
    fn default() -> Self {
        RacingConfig {
            candidate_shapes: 64,
            min_height_m: 0.5,
            min_horizontal_speed_m_s: 0.5,
            min_thrust_g: 0.3,
            max_thrust_g: 5.0,
            rotor_drag: RotorDragConfig::default(),
            lap_variation: LapVariationConfig::default(),
            heading_lead_s: 0.38,
        }
    }
}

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
    /// `[d_x, d_y, d_z]` \[1/s\], see [`RotorDragConfig`].
    pub rotor_drag_1_s: [f64; 3],
    /// L \[s\]: body x points along the horizontal chord `p(t + L) − p(t)` (L = 0: along the
    /// horizontal velocity), see [`RacingConfig::heading_lead_s`].
    pub heading_lookahead_s: f64,
}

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
            p99_acc_m_s2: percentile(&mut accs, 0.99),
            p99_gyro_rad_s: percentile(&mut gyros, 0.99),
            min_horizontal_speed_m_s: min_h,
            min_thrust_g: min_thr,
            max_thrust_g: max_thr,
            lap_time_s: TAU / self.phase_rate_rad_s,
            laps: self.phase_rate_rad_s * self.tau(duration_s) / TAU,
        }
    }
}

/// Mass-normalised collective thrust of the flatness solution with drag:
/// `c = z_bᵀ (a + g e_z + d_z v)` (the body-z row of `a + g e_z = c z_b − R D Rᵀ v`).
pub fn collective_thrust(f: &FlatOutputs, r: &Rotation3<f64>, drag_1_s: &Vector3<f64>) -> f64 {
    let z = r.matrix().column(2).into_owned();
    z.dot(&(f.a + Vector3::z() * GRAVITY_M_S2 + f.v * drag_1_s.z))
}

/// A [`LapTrajectory`] whose attitude ([`flat_attitude`]) is proven defined at every time of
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

/// Proves that [`flat_attitude`] is `Some` on all of `[lap.start_s, lap.end_s]`, not just at
/// sample times.
///
/// With h the heading vector ([`LapTrajectory::heading`]: the chord p_xy(t + L) − p_xy(t), or
/// v_xy when L = 0), y_h = e_z × h, β = a + g e_z + d_y v, α = a + g e_z + d_x v,
/// w = y_h × α (∥ x_b) and q = β × w (∥ y_b), [`flat_attitude_with_heading`] fails only when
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
/// [`CERTIFY_MIN_STEP_S`] (or a non-finite value) is a failure.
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

/// Arc length of a lap curve as a function of the phase, from θ₀ over a span of phase
/// (trapezoid, [`ArcTable::PER_LAP`] points per 2π: ≥ 32 points per cycle of a series whose
/// highest wave number is below 4, a relative error below 1e-3 on the distance flown).
struct ArcTable {
    theta0: f64,
    step: f64,
    cumulative: Vec<f64>,
}

impl ArcTable {
    const PER_LAP: usize = 128;

    fn new(lap: &LapTrajectory, span_rad: f64) -> Self {
        let step = TAU / Self::PER_LAP as f64;
        let n = ((span_rad / step).ceil() as usize).max(1);
        let speed = |i: usize| lap.theta_derivatives(lap.phase0_rad + i as f64 * step)[1].norm();
        let mut cumulative = Vec::with_capacity(n + 1);
        cumulative.push(0.0);
        let mut prev = speed(0);
        for i in 1..=n {
            let cur = speed(i);
            let last = *cumulative.last().expect("non-empty");
            cumulative.push(last + 0.5 * (prev + cur) * step);
            prev = cur;
        }
        ArcTable {
            theta0: lap.phase0_rad,
            step,
            cumulative,
        }
    }

    /// Arc length from θ₀ to `theta` (linear between table points, clamped to the table).
    fn at(&self, theta: f64) -> f64 {
        let x = ((theta - self.theta0) / self.step).max(0.0);
        let last = self.cumulative.len() - 1;
        let i = (x.floor() as usize).min(last - 1);
        let f = (x - i as f64).min(1.0);
        self.cumulative[i] * (1.0 - f) + self.cumulative[i + 1] * f
    }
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

/// q-quantile by sorting (nearest rank); non-finite values sort last.
pub fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let idx = ((v.len() as f64 - 1.0) * q).round() as usize;
    v[idx.min(v.len() - 1)]
}

/// Draws the closed base lap (harmonics 1–3) with the given extent over one lap (unit phase
/// rate; Ω is set afterwards).
fn draw_base_shape(
    rng: &mut ChaCha8Rng,
    envelope: &MotionEnvelope,
    min_height_m: f64,
) -> LapTrajectory {
    // Horizontal axes: a dominant first harmonic (the oval of a race track) and weaker second
    // and third harmonics (figure-eights, chicanes, hairpins). Vertical: up to three
    // harmonics of comparable size (dives and climbs over and under gates).
    let amp = |rng: &mut ChaCha8Rng, k: usize, axis: usize| -> f64 {
        match (axis, k) {
            (2, _) => rng.random_range(0.2..1.0),
            (_, 1) => 1.0,
            (_, 2) => rng.random_range(0.0..0.7),
            _ => rng.random_range(0.0..0.4),
        }
    };
    let mut terms: Vec<ShapeTerm> = (1..=3)
        .map(|k| ShapeTerm {
            wave_number: k as f64,
            cos_m: [0.0; 3],
            sin_m: [0.0; 3],
        })
        .collect();
    for (k0, term) in terms.iter_mut().enumerate() {
        for axis in 0..3 {
            let a = amp(rng, k0 + 1, axis);
            let phase: f64 = rng.random_range(0.0..TAU);
            term.cos_m[axis] = a * phase.cos();
            term.sin_m[axis] = a * phase.sin();
        }
    }
    let mut lap = LapTrajectory {
        start_s: 0.0,
        end_s: 1.0,
        center_m: [0.0; 3],
        terms,
        phase0_rad: rng.random_range(0.0..TAU),
        phase_rate_rad_s: 1.0,
        pace: Vec::new(),
        rotor_drag_1_s: [0.0; 3],
        heading_lookahead_s: 0.0,
    };
    // Scale each axis to the real extent over one lap (the flown trajectory is fitted to it
    // again once the deformation is added, see `fit_extent`).
    let (lo, hi) = phase_range(&lap, 0.0, TAU, 512);
    for a in 0..3 {
        let s = envelope.extent_m[a] / (hi[a] - lo[a]).max(1e-9);
        for t in &mut lap.terms {
            t.cos_m[a] *= s;
            t.sin_m[a] *= s;
        }
    }
    place(&mut lap, 0.0, TAU, min_height_m);
    lap
}

/// Bounding box of the positions over phases `[θ₀ + from, θ₀ + to]`, `n` samples.
fn phase_range(lap: &LapTrajectory, from: f64, to: f64, n: usize) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for i in 0..=n {
        let th = lap.phase0_rad + from + (to - from) * i as f64 / n as f64;
        let p = lap.theta_derivatives(th)[0];
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    (lo, hi)
}

/// Centres the positions over phases `[θ₀ + from, θ₀ + to]` horizontally and puts their lowest
/// point `min_height_m` above the floor (z = 0).
fn place(lap: &mut LapTrajectory, from: f64, to: f64, min_height_m: f64) {
    let n = (((to - from) / TAU) * 256.0).ceil().max(256.0) as usize;
    let (lo, hi) = phase_range(lap, from, to, n);
    lap.center_m[0] -= 0.5 * (lo[0] + hi[0]);
    lap.center_m[1] -= 0.5 * (lo[1] + hi[1]);
    lap.center_m[2] += min_height_m - lo[2];
}

/// Adds the lap-to-lap variation: per world axis and k = 0…3, a deformation term at
/// κ = k + μ cycles per lap (μ in `detune_range`), and three pace terms at k + μ cycles per lap
/// (k = 0, 1, 2) of the nominal lap rate `omega0`. A term `A cos(κθ + φ)` changes between
/// successive laps (θ and θ + 2π) by `−2A sin(πμ) sin(κθ + πμ + φ)`, of mean square
/// `2 A² sin²(πμ)`; with one amplitude per axis, the RMS difference of that axis is
/// `A √(Σ 2 sin² πμ_k)`, which is set to the measured RMS: horizontal on x and y (the part of a
/// lap-to-lap offset across a horizontal path), vertical on z. A pace term at ρ = k + μ cycles
/// per lap changes the time of one lap, started at a random phase, by the lap average of
/// `−ε sin`, of RMS `ε |sin πρ| / (πρ √2)`; the pace amplitude ε makes the root sum of squares
/// of these the measured relative lap-time spread.
fn add_lap_variation(
    lap: &mut LapTrajectory,
    v: &LapVariationConfig,
    omega0: f64,
    rng: &mut ChaCha8Rng,
) {
    let [lo, hi] = v.detune_range;
    let detune = |rng: &mut ChaCha8Rng| -> f64 {
        if hi > lo {
            rng.random_range(lo..hi)
        } else {
            lo
        }
    };
    let rms_factor = |mus: &[f64]| -> f64 {
        mus.iter()
            .map(|m| 2.0 * (std::f64::consts::PI * m).sin().powi(2))
            .sum::<f64>()
            .sqrt()
    };
    for axis in 0..3 {
        let target = v.realization_margin
            * if axis == 2 {
                v.vertical_m
            } else {
                v.horizontal_m
            };
        let mus: Vec<f64> = (0..v.deformation_terms).map(|_| detune(rng)).collect();
        let phases: Vec<f64> = (0..v.deformation_terms)
            .map(|_| rng.random_range(0.0..TAU))
            .collect();
        let f = rms_factor(&mus);
        let amp = if f > 0.0 { target / f } else { 0.0 };
        for (k, (mu, ph)) in mus.iter().zip(&phases).enumerate() {
            let mut term = ShapeTerm {
                wave_number: k as f64 + mu,
                cos_m: [0.0; 3],
                sin_m: [0.0; 3],
            };
            term.cos_m[axis] = amp * ph.cos();
            term.sin_m[axis] = amp * ph.sin();
            lap.terms.push(term);
        }
    }
    let rhos: Vec<f64> = (0..v.pace_terms).map(|k| k as f64 + detune(rng)).collect();
    let f = rhos
        .iter()
        .map(|r| {
            let x = std::f64::consts::PI * r;
            (x.sin() / x).powi(2) / 2.0
        })
        .sum::<f64>()
        .sqrt();
    let eps = if f > 0.0 { v.lap_time_rel_std / f } else { 0.0 };
    lap.pace = rhos
        .iter()
        .map(|rho| PaceTerm {
            amplitude: eps,
            rate_rad_s: rho * omega0,
            phase_rad: rng.random_range(0.0..TAU),
        })
        .collect();
}

/// Sets Ω so that the distance flown over `duration_s` is `mean_speed · duration_s`: it is the
/// arc length from θ₀ to θ₀ + Ω τ(T), increasing in Ω (τ does not depend on Ω: the pace rates
/// are fixed), so bisection on a tabulated arc length is exact and cheap. `Err` when Ω would
/// leave [0.5, 2] × `omega0` (the nominal rate of the base lap: the variation changes the
/// distance per lap and the pace by well under ±50 %).
fn solve_phase_rate(
    lap: &mut LapTrajectory,
    duration_s: f64,
    mean_speed_m_s: f64,
    omega0: f64,
) -> std::result::Result<(), String> {
    let tau = lap.tau(duration_s);
    let (mut lo, mut hi) = (0.5 * omega0, 2.0 * omega0);
    let arc = ArcTable::new(lap, hi * tau);
    let target = mean_speed_m_s * duration_s;
    if !(arc.at(lap.phase0_rad + hi * tau) >= target && arc.at(lap.phase0_rad + lo * tau) <= target)
    {
        return Err("mean speed out of the phase-rate bracket".into());
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if arc.at(lap.phase0_rad + mid * tau) < target {
            lo = mid
        } else {
            hi = mid
        }
    }
    lap.phase_rate_rad_s = 0.5 * (lo + hi);
    Ok(())
}

/// Fits the flown trajectory to the real extent: scales each axis's base harmonics (not the
/// deformation, whose size is measured) so that the range of positions over the flown phases
/// is the envelope's extent, re-places the lap and re-solves Ω. The range is close to
/// affine in the scale (≈ scale·(base range) + deformation), so after one proportional step a
/// secant step per axis converges in a few rounds; it stops when every axis is within 5 mm.
fn fit_extent(
    lap: &mut LapTrajectory,
    spec: &SequenceSpec,
    min_height_m: f64,
    omega0: f64,
) -> std::result::Result<(), String> {
    const ROUNDS: usize = 8;
    const TOLERANCE_M: f64 = 0.005;
    let env = &spec.envelope;
    let base: Vec<ShapeTerm> = lap.terms.iter().take(3).copied().collect();
    let mut scale = [1.0f64; 3];
    let mut previous: Option<([f64; 3], [f64; 3])> = None;
    for round in 0..=ROUNDS {
        for (t, b) in lap.terms.iter_mut().zip(&base) {
            for a in 0..3 {
                t.cos_m[a] = b.cos_m[a] * scale[a];
                t.sin_m[a] = b.sin_m[a] * scale[a];
            }
        }
        solve_phase_rate(lap, spec.duration_s, env.mean_speed_m_s, omega0)?;
        let span = lap.phase_rate_rad_s * lap.tau(spec.duration_s);
        place(lap, 0.0, span, min_height_m);
        let n = ((span / TAU) * 256.0).ceil().max(256.0) as usize;
        let (lo, hi) = phase_range(lap, 0.0, span, n);
        let range: [f64; 3] = std::array::from_fn(|a| hi[a] - lo[a]);
        if (0..3).all(|a| (range[a] - env.extent_m[a]).abs() < TOLERANCE_M) {
            return Ok(());
        }
        if round == ROUNDS {
            break;
        }
        let next: [f64; 3] = std::array::from_fn(|a| match previous {
            Some((s0, r0)) if (range[a] - r0[a]).abs() > 1e-9 => {
                scale[a] + (env.extent_m[a] - range[a]) * (scale[a] - s0[a]) / (range[a] - r0[a])
            }
            _ => scale[a] * env.extent_m[a] / range[a].max(1e-9),
        });
        if next.iter().any(|s| !(*s > 0.0)) {
            return Err(format!(
                "the lap deformation alone spans more than the extent {:?} m",
                env.extent_m
            ));
        }
        previous = Some((scale, range));
        scale = next;
    }
    Err(format!(
        "flown extent did not converge to {:?} m in {ROUNDS} rounds",
        env.extent_m
    ))
}

/// True when the statistics satisfy the flyability limits of `config`.
fn flyable(st: &LapStats, config: &RacingConfig) -> bool {
    st.min_horizontal_speed_m_s >= config.min_horizontal_speed_m_s
        && st.min_thrust_g >= config.min_thrust_g
        && st.max_thrust_g <= config.max_thrust_g
        && st.p99_gyro_rad_s.is_finite()
}

/// Builds the built-in lap for one sequence: draws `candidate_shapes` base shapes, each with
/// its lap-to-lap deformation and pace terms and the environment's rotor drag, sets Ω so the
/// mean speed equals the envelope's, rejects unflyable ones (thrust, heading singularities)
/// and scores the rest by how close (in log ratio) their max speed, p99 ‖a‖ and p99 ‖ω‖ are to
/// the envelope's. From the best score on, each candidate is fitted to the real extent
/// ([`fit_extent`]), checked again and certified ([`FlyableLap::new`]); the first that passes
/// is returned.
pub fn build_lap(
    spec: &SequenceSpec,
    start_s: f64,
    config: &RacingConfig,
    rng: &mut ChaCha8Rng,
) -> crate::error::Result<(FlyableLap, LapStats)> {
    let env = &spec.envelope;
    let drag = config.rotor_drag.for_environment(spec.environment());
    let mut scored: Vec<(f64, LapTrajectory, f64)> = Vec::new();
    for _ in 0..config.candidate_shapes.max(1) {
        let mut lap = draw_base_shape(rng, env, config.min_height_m);
        lap.rotor_drag_1_s = drag;
        lap.heading_lookahead_s = 2.0 * config.heading_lead_s.max(0.0);
        let omega0 = env.mean_speed_m_s * TAU / ArcTable::new(&lap, TAU).at(lap.phase0_rad + TAU);
        // The variation has its own stream (one draw of the shape stream), so the shapes
        // drawn do not depend on the variation settings.
        let mut variation_rng = ChaCha8Rng::seed_from_u64(rng.random());
        add_lap_variation(&mut lap, &config.lap_variation, omega0, &mut variation_rng);
        if solve_phase_rate(&mut lap, spec.duration_s, env.mean_speed_m_s, omega0).is_err() {
            continue;
        }
        let st = lap.stats(spec.duration_s, 25.0);
        if !flyable(&st, config) {
            continue;
        }
        let lr = |x: f64, y: f64| (x / y).ln().powi(2);
        let score = lr(st.max_speed_m_s, env.max_speed_m_s)
            + lr(st.p99_acc_m_s2, env.p99_acc_m_s2)
            + lr(st.p99_gyro_rad_s, env.p99_gyro_rad_s);
        scored.push((score, lap, omega0));
    }
    // Best score first (stable: the first drawn wins ties).
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut why = None;
    for (_, mut lap, omega0) in scored {
        if let Err(e) = fit_extent(&mut lap, spec, config.min_height_m, omega0) {
            why = why.or(Some(e));
            continue;
        }
        let st = lap.stats(spec.duration_s, 50.0);
        if !flyable(&st, config) {
            why = why.or(Some(format!(
                "outside the flyability limits after the extent fit: {st:?}"
            )));
            continue;
        }
        lap.start_s = start_s;
        lap.end_s = start_s + spec.duration_s;
        match FlyableLap::new(lap) {
            Ok(l) => return Ok((l, st)),
            Err(e) => why = why.or(Some(e.to_string())),
        }
    }
    Err(crate::error::DataError::Config(format!(
        "{}: no flyable lap among {} candidate shapes (relax racing limits){}",
        spec.name,
        config.candidate_shapes,
        why.map_or(String::new(), |e| format!("; best rejected: {e}"))
    )))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::trajectory::central_difference_rate;

    fn lap(name: &str, seed: u64) -> FlyableLap {
        let spec = sequence_spec(name).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        build_lap(spec, 100.0, &RacingConfig::default(), &mut rng)
            .unwrap()
            .0
    }

    /// A horizontal circle of radius `r_m` at `z = 2 m`, phase rate `omega` (no pace variation).
    fn circle(r_m: f64, omega: f64, end_s: f64) -> LapTrajectory {
        LapTrajectory {
            start_s: 0.0,
            end_s,
            center_m: [0.0, 0.0, 2.0],
            terms: vec![ShapeTerm {
                wave_number: 1.0,
                cos_m: [r_m, 0.0, 0.0],
                sin_m: [0.0, r_m, 0.0],
            }],
            phase0_rad: 0.0,
            phase_rate_rad_s: omega,
            pace: Vec::new(),
            rotor_drag_1_s: [0.0; 3],
            heading_lookahead_s: 0.0,
        }
    }

    #[test]
    fn hand_built_laps_are_certified_or_rejected_instead_of_panicking() {
        // A flat circle: speed rΩ, centripetal rΩ² (1.6 g at r = 4 m, Ω = 2 rad/s), heading
        // tangent: certified, and the body turns at exactly Ω about world z.
        let (r_m, omega) = (4.0, 2.0);
        let l = FlyableLap::new(circle(r_m, omega, 10.0)).unwrap();
        for i in 0..50 {
            let s = l.state(0.2 * i as f64 + 0.01);
            assert!((s.velocity_m_s.norm() - r_m * omega).abs() < 1e-12);
            let w_world = s.orientation * s.angular_velocity_rad_s;
            assert!(
                (w_world - Vector3::z() * omega).norm() < 1e-9,
                "{w_world:?}"
            );
        }
        // With rotor drag the circle is still flown at a constant attitude relative to the
        // velocity: the body still turns at exactly Ω, and the drag tilts it backwards, so the
        // accelerometer reads −d_x v along body x (the velocity is along body x in a flat turn
        // whose heading is the velocity).
        let mut dragged = circle(r_m, omega, 10.0);
        dragged.rotor_drag_1_s = [0.3, 0.4, 0.0];
        let l = FlyableLap::new(dragged).unwrap();
        for i in 0..50 {
            let s = l.state(0.2 * i as f64 + 0.01);
            let w_world = s.orientation * s.angular_velocity_rad_s;
            assert!(
                (w_world - Vector3::z() * omega).norm() < 1e-9,
                "{w_world:?}"
            );
            let v_body = s.orientation.inverse_transform_vector(&s.velocity_m_s);
            let f = s.specific_force_body_m_s2();
            assert!((f.x + 0.3 * v_body.x).abs() < 1e-9 && (f.y + 0.4 * v_body.y).abs() < 1e-9);
            assert!(v_body.x > 0.9 * r_m * omega, "{v_body:?}");
        }
        // With a look-ahead L the heading is the chord to the position L later, which on a
        // circle leads the velocity by ΩL/2: the body still turns at Ω, its x axis is ΩL/2
        // ahead of the velocity (sideslip), and the drag model still holds on both axes.
        let mut leading = circle(r_m, omega, 10.0);
        leading.rotor_drag_1_s = [0.3, 0.4, 0.0];
        leading.heading_lookahead_s = 0.5;
        let l = FlyableLap::new(leading).unwrap();
        for i in 0..50 {
            let s = l.state(0.2 * i as f64 + 0.01);
            let w_world = s.orientation * s.angular_velocity_rad_s;
            assert!(
                (w_world - Vector3::z() * omega).norm() < 1e-9,
                "{w_world:?}"
            );
            // The velocity direction turned by ΩL/2 is the heading: the yaw of body x.
            let v = s.velocity_m_s;
            let x = s.orientation * Vector3::x();
            let slip = (x.y.atan2(x.x) - v.y.atan2(v.x)).rem_euclid(TAU);
            assert!((slip - omega * 0.5 / 2.0).abs() < 1e-9, "{slip}");
            let v_body = s.orientation.inverse_transform_vector(&v);
            let f = s.specific_force_body_m_s2();
            assert!((f.x + 0.3 * v_body.x).abs() < 1e-9 && (f.y + 0.4 * v_body.y).abs() < 1e-9);
            // The velocity lags the heading of a left turn: it points to the body's right.
            assert!(v_body.y < -0.1 * r_m * omega, "sideslip: {v_body:?}");
        }
        // Back and forth along x: the horizontal velocity vanishes at θ = 0 and π, so the
        // heading is undefined there. Rejected with the time, whether or not a 50-Hz sample
        // would land on it (θ = π at t = π/1.3 s, between samples).
        let mut shuttle = circle(4.0, 1.3, 10.0);
        shuttle.terms[0].sin_m = [0.0; 3];
        shuttle.phase0_rad = 0.5;
        let e = FlyableLap::new(shuttle.clone()).unwrap_err().to_string();
        assert!(
            e.contains("nearly singular at t = ") && e.contains("hover"),
            "{e}"
        );
        let t_bad: f64 = e
            ["configuration: lap attitude undefined or nearly singular at t = ".len()..]
            .split(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        let t_zero = (std::f64::consts::PI - 0.5) / 1.3;
        assert!(
            t_bad <= t_zero && t_zero - t_bad < 0.05,
            "{t_bad} vs {t_zero}"
        );
        // Stopping before the singular instant makes the same shuttle certifiable.
        shuttle.end_s = t_zero - 0.1;
        assert!(FlyableLap::new(shuttle).is_ok());
        // A vertical loop of radius g/Ω² is in free fall at its top (a = −g e_z, no thrust,
        // body z undefined).
        let r_loop = GRAVITY_M_S2 / 4.0;
        let mut looping = circle(r_loop, 2.0, 10.0);
        looping.terms[0].cos_m = [0.0, 0.0, r_loop];
        looping.terms[0].sin_m = [r_loop, 0.0, 0.0];
        looping.phase0_rad = -1.0;
        let e = FlyableLap::new(looping).unwrap_err().to_string();
        assert!(e.contains("at t = 0.4"), "{e}");
        // Degenerate inputs: not a number, an empty domain, a lap standing still.
        let mut nan = circle(4.0, 2.0, 10.0);
        nan.phase_rate_rad_s = f64::NAN;
        assert!(FlyableLap::new(nan).is_err());
        assert!(FlyableLap::new(circle(4.0, 2.0, -1.0)).is_err());
        assert!(FlyableLap::new(circle(4.0, 0.0, 10.0)).is_err());
        let e = FlyableLap::new(circle(4.0, 2.0, 1e12))
            .unwrap_err()
            .to_string();
        assert!(e.contains("not certified within"), "{e}");
    }

    #[test]
    fn table_durations_sum_to_the_paper_total() {
        let total: f64 = UZH_FPV_SEQUENCES.iter().map(|s| s.duration_s).sum();
        assert!((total - 618.968).abs() < 1e-9, "{total}");
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let l = lap("indoor_forward_6", 3);
        let h = 1e-4;
        for i in 0..50 {
            let t = 100.0 + 0.37 * i as f64;
            let f = l.lap().flat_outputs(t);
            let (m, p) = (l.lap().flat_outputs(t - h), l.lap().flat_outputs(t + h));
            assert!(((p.p - m.p) / (2.0 * h) - f.v).norm() < 1e-5 * (1.0 + f.v.norm()));
            assert!(((p.v - m.v) / (2.0 * h) - f.a).norm() < 1e-5 * (1.0 + f.a.norm()));
            assert!(((p.a - m.a) / (2.0 * h) - f.j).norm() < 1e-5 * (1.0 + f.j.norm()));
        }
    }

    #[test]
    fn body_rate_matches_finite_difference_of_attitude_and_thrust_is_along_body_z() {
        let l = lap("indoor_forward_7", 11);
        for i in 0..200 {
            let t = 100.0 + 0.3 + 0.31 * i as f64;
            let s = l.state(t);
            let fd = central_difference_rate(|t| l.state(t).orientation, t, 1e-5);
            let err = (fd - s.angular_velocity_rad_s).norm();
            assert!(
                err < 1e-6 * (1.0 + s.angular_velocity_rad_s.norm()),
                "t={t} err={err}"
            );
            // Specific force in the body frame is thrust along body z plus linear drag:
            // f = c e_z − D v_body (Faessler et al. eq. 2 in the body frame), with c from the
            // flatness solution.
            let f = s.specific_force_body_m_s2();
            let d = Vector3::from(l.lap().rotor_drag_1_s);
            assert!(d.x > 0.1 && d.y > 0.1, "indoor drag {d:?}");
            let v_body = s.orientation.inverse_transform_vector(&s.velocity_m_s);
            let c = collective_thrust(
                &l.lap().flat_outputs(t),
                &s.orientation.to_rotation_matrix(),
                &d,
            );
            let model = Vector3::new(0.0, 0.0, c) - d.component_mul(&v_body);
            assert!(
                (f - model).norm() < 1e-9 * (1.0 + f.norm()),
                "{f:?} vs {model:?}"
            );
            assert!(c > 0.0);
            // The heading follows the horizontal chord to the position L later: body x is in
            // its vertical plane (x_b ⟂ e_z × x_c) and points along it.
            let look = l.lap().heading_lookahead_s;
            assert!(look > 0.5, "{look}");
            let ahead = l.lap().flat_outputs(t + look).p - s.position_m;
            let xc = Vector3::new(ahead.x, ahead.y, 0.0).normalize();
            let bx = s.orientation * Vector3::x();
            assert!(
                bx.dot(&Vector3::z().cross(&xc)).abs() < 1e-9,
                "{bx:?} {xc:?}"
            );
            assert!(bx.dot(&xc) > 0.0);
        }
    }

    #[test]
    fn laps_respect_the_real_envelope_and_extent() {
        for spec in &UZH_FPV_SEQUENCES {
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let (l, st) = build_lap(spec, 0.0, &RacingConfig::default(), &mut rng).unwrap();
            let e = &spec.envelope;
            assert!(
                (st.mean_speed_m_s / e.mean_speed_m_s - 1.0).abs() < 0.02,
                "{} {st:?}",
                spec.name
            );
            // Within a factor of two of the real sequence on the other statistics.
            for (got, want) in [
                (st.max_speed_m_s, e.max_speed_m_s),
                (st.p99_acc_m_s2, e.p99_acc_m_s2),
                (st.p99_gyro_rad_s, e.p99_gyro_rad_s),
            ] {
                assert!(
                    got / want < 2.0 && got / want > 0.5,
                    "{} {st:?} vs {e:?}",
                    spec.name
                );
            }
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for i in 0..1000 {
                let z = l
                    .lap()
                    .flat_outputs(spec.duration_s * i as f64 / 1000.0)
                    .p
                    .z;
                lo = lo.min(z);
                hi = hi.max(z);
            }
            assert!((hi - lo - e.extent_m[2]).abs() < 0.05 && (lo - 0.5).abs() < 0.05);
        }
    }
}

#[cfg(test)]
mod seed_tests {
    use super::*;

    /// Every sequence gets a flyable lap for a range of seeds (construction never fails on
    /// the defaults).
    #[test]
    fn every_sequence_is_flyable_for_many_seeds() {
        for seed in 0..2u64 {
            for spec in &UZH_FPV_SEQUENCES {
                let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
                let (_, st) = build_lap(spec, 0.0, &RacingConfig::default(), &mut rng)
                    .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
                assert!(st.min_horizontal_speed_m_s >= 0.5 && st.max_thrust_g <= 5.0);
                let rel = st.mean_speed_m_s / spec.envelope.mean_speed_m_s - 1.0;
                assert!(
                    rel.abs() < 0.02,
                    "{} seed {seed}: mean speed off by {rel}",
                    spec.name
                );
            }
        }
    }
}
