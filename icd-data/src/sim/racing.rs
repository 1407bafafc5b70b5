//! Built-in drone-racing laps: the embedded default trajectories (no external files).
//!
//! Each of the 16 UZH-FPV sequences with ground truth gets a closed lap curve with the real
//! sequence's name and exact duration. The lap is a truncated Fourier series in a lap phase
//! θ(t) = θ₀ + Ω·t (per axis, harmonics 1–3): closed, C^∞, with exact derivatives of every
//! order, and flown repeatedly as on a race track. Its shape is drawn from a per-sequence seed;
//! the size is fixed to the real sequence's extent, Ω to its mean speed, and among a few
//! candidate shapes the one whose max speed, p99 ‖a‖ and p99 ‖ω‖ are closest to the real motion
//! statistics (`../shared/data/README.md`) is kept, so each simulated flight stays within the
//! real sequence's envelope.
//!
//! Attitude follows quadrotor differential flatness: the thrust axis (body z) is parallel to
//! `a + g·e_z` (a rotor craft can only push along its z axis), and the heading (body x)
//! follows the horizontal velocity (an FPV pilot flies where the camera looks). The body
//! rate is computed analytically from the jerk and the horizontal acceleration.

use super::trajectory::{KinematicState, Trajectory, vee};
use crate::types::GRAVITY_M_S2;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use rand::RngExt;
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
    /// candidate is evaluated at 50 Hz over the sequence).
    pub candidate_shapes: usize,
    /// Height of the lowest point of the lap above the floor / ground \[m\]. Racing gates put
    /// the lowest passes ~0.5 m above the floor.
    pub min_height_m: f64,
    /// Smallest allowed horizontal speed \[m/s\]: the heading follows the horizontal velocity,
    /// which is undefined at hover; a racing lap never stops (slow turns keep the yaw rate
    /// bounded, and the envelope score rejects laps whose yaw rate spikes).
    pub min_horizontal_speed_m_s: f64,
    /// Smallest allowed mass-normalised thrust \[g\]: a quadrotor cannot pull down, and the thrust
    /// axis is undefined in free fall.
    pub min_thrust_g: f64,
    /// Largest allowed mass-normalised thrust \[g\]: racing quadrotors have a thrust-to-weight
    /// ratio of ~4–8; 5 g keeps every lap flyable.
    pub max_thrust_g: f64,
    /// Lap-to-lap pace variation ε (phase rate Ω(1 + ε sin νt)): human FPV pilots do not fly
    /// every lap at the same speed; ±15 % is an assumption of the order of lap-time spreads
    /// within a race.
    pub pace_variation: f64,
    /// Period of the pace variation in laps.
    pub pace_period_laps: f64,
}

impl Default for RacingConfig {
    fn default() -> Self {
        RacingConfig {
            candidate_shapes: 64,
            min_height_m: 0.5,
            min_horizontal_speed_m_s: 0.5,
            min_thrust_g: 0.3,
            max_thrust_g: 5.0,
            pace_variation: 0.15,
            pace_period_laps: 2.5,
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
    pub min_thrust_g: f64,
    pub max_thrust_g: f64,
    pub lap_time_s: f64,
}

/// A closed lap `p(θ) = c + Σ_k a_k cos kθ + b_k sin kθ` flown at constant phase rate Ω.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LapTrajectory {
    pub start_s: f64,
    pub end_s: f64,
    pub center_m: [f64; 3],
    /// `cos_coeffs[k-1]`, `sin_coeffs[k-1]` for harmonic k \[m\].
    pub cos_coeffs: Vec<[f64; 3]>,
    pub sin_coeffs: Vec<[f64; 3]>,
    pub phase0_rad: f64,
    /// Ω \[rad/s\]: mean phase rate; mean lap time 2π/Ω.
    pub phase_rate_rad_s: f64,
    /// Pace variation ε: the phase rate is `Ω (1 + ε sin(ν t + φ))` (the pilot is faster on
    /// some laps than on others).
    pub pace_variation: f64,
    /// ν \[rad/s\].
    pub pace_rate_rad_s: f64,
    /// φ \[rad\].
    pub pace_phase_rad: f64,
}

/// Position and its first three time derivatives.
#[derive(Debug, Clone, Copy)]
pub struct FlatOutputs {
    pub p: Vector3<f64>,
    pub v: Vector3<f64>,
    pub a: Vector3<f64>,
    pub j: Vector3<f64>,
}

impl LapTrajectory {
    /// Position and derivatives up to jerk at `t_s`, exact. The n-th θ-derivative of
    /// `a cos kθ + b sin kθ` is `k^n (a cos(kθ + nπ/2) + b sin(kθ + nπ/2))`; time derivatives
    /// follow by the chain rule through θ(t) = θ₀ + Ω t + (Ωε/ν)(cos φ − cos(ν t + φ)):
    /// ṗ = p_θ θ̇, p̈ = p_θθ θ̇² + p_θ θ̈, p⃛ = p_θθθ θ̇³ + 3 p_θθ θ̇ θ̈ + p_θ θ⃛.
    pub fn flat_outputs(&self, t_s: f64) -> FlatOutputs {
        let tr = t_s - self.start_s;
        let (om, eps) = (self.phase_rate_rad_s, self.pace_variation);
        let nu = self.pace_rate_rad_s;
        let arg = nu * tr + self.pace_phase_rad;
        let drift = if nu > 0.0 {
            om * eps / nu * (self.pace_phase_rad.cos() - arg.cos())
        } else {
            0.0
        };
        let theta = self.phase0_rad + om * tr + drift;
        let th1 = om * (1.0 + eps * arg.sin());
        let th2 = om * eps * nu * arg.cos();
        let th3 = -om * eps * nu * nu * arg.sin();
        let mut g = [
            Vector3::from(self.center_m),
            Vector3::zeros(),
            Vector3::zeros(),
            Vector3::zeros(),
        ];
        for (k0, (a, b)) in self.cos_coeffs.iter().zip(&self.sin_coeffs).enumerate() {
            let k = (k0 + 1) as f64;
            let (a, b) = (Vector3::from(*a), Vector3::from(*b));
            // cos/sin of kθ + nπ/2 cycle through (c, s), (−s, c), (−c, −s), (s, −c).
            let (s, c) = (k * theta).sin_cos();
            let cs = [(c, s), (-s, c), (-c, -s), (s, -c)];
            let mut scale = 1.0;
            for (gn, (cn, sn)) in g.iter_mut().zip(cs) {
                *gn += (a * cn + b * sn) * scale;
                scale *= k;
            }
        }
        FlatOutputs {
            p: g[0],
            v: g[1] * th1,
            a: g[2] * (th1 * th1) + g[1] * th2,
            j: g[3] * (th1 * th1 * th1) + g[2] * (3.0 * th1 * th2) + g[1] * th3,
        }
    }

    /// τ(t) = t + (ε/ν)(cos φ − cos(ν t + φ)), so that θ(t) = θ₀ + Ω τ(t).
    pub fn tau(&self, t_rel_s: f64) -> f64 {
        let nu = self.pace_rate_rad_s;
        if nu > 0.0 {
            t_rel_s
                + self.pace_variation / nu
                    * (self.pace_phase_rad.cos() - (nu * t_rel_s + self.pace_phase_rad).cos())
        } else {
            t_rel_s
        }
    }

    /// Statistics over `duration_s` from the start, sampled at `rate_hz`.
    pub fn stats(&self, duration_s: f64, rate_hz: f64) -> LapStats {
        let n = ((duration_s * rate_hz).round() as usize).max(16);
        let mut speeds = Vec::with_capacity(n);
        let mut accs = Vec::with_capacity(n);
        let mut gyros = Vec::with_capacity(n);
        let (mut min_h, mut min_thr, mut max_thr) = (f64::INFINITY, f64::INFINITY, 0.0f64);
        for i in 0..=n {
            let t = self.start_s + duration_s * i as f64 / n as f64;
            let f = self.flat_outputs(t);
            speeds.push(f.v.norm());
            accs.push(f.a.norm());
            min_h = min_h.min(f.v.xy().norm());
            let thr = (f.a + Vector3::z() * GRAVITY_M_S2).norm() / GRAVITY_M_S2;
            min_thr = min_thr.min(thr);
            max_thr = max_thr.max(thr);
            if let Some((_, w)) = flat_attitude(&f) {
                gyros.push(w.norm());
            } else {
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
        }
    }
}

/// A [`LapTrajectory`] whose attitude ([`flat_attitude`]) is proven defined at every time of
/// its domain: the only [`Trajectory`] made of a lap. A `LapTrajectory` has public fields (it
/// is also read back from sim.json), so any hand-built one may hover, fall freely or point its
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
/// `flat_attitude` fails only when ‖u‖ < 1e-9 (u = a + g e_z, thrust), ‖h‖ < 1e-9
/// (h = v_xy, heading) or ‖z × x_c‖ < 1e-6 (thrust along the heading), where
/// ‖z × x_c‖ = ‖u × h‖ / (‖u‖ ‖h‖). The Fourier series bounds the derivatives on the whole
/// time axis: with G_n = Σ_k k^n (‖a_k‖ + ‖b_k‖) and the phase-rate bounds θ̇ ≤ Ω(1+ε) = T₁,
/// |θ̈| ≤ Ωεν = T₂, |θ⃛| ≤ Ωεν² = T₃ (from θ̇ = Ω(1 + ε sin(νt + φ))):
/// ‖v‖ ≤ V = G₁T₁, ‖a‖ ≤ A = G₂T₁² + G₁T₂, ‖j‖ ≤ J = G₃T₁³ + 3G₂T₁T₂ + G₁T₃, ‖u‖ ≤ U = A + g,
/// and ‖d(u × h)/dt‖ = ‖j × h + u × a_xy‖ ≤ JV + UA. So from a time t, for a step δ
/// with ‖h(t)‖ − Aδ ≥ 2e-9, ‖u(t)‖ − Jδ ≥ 2e-9 and ‖u × h‖(t) − (JV + UA)δ ≥ 2e-6·UV, all three
/// conditions hold on \[t, t + δ\] with a factor-2 margin for round-off. Walking the domain with
/// the largest such δ covers it completely; a δ below [`CERTIFY_MIN_STEP_S`] (or a non-finite
/// value) is a failure.
pub fn certify_attitude(lap: &LapTrajectory) -> Result<(), String> {
    let harmonic_sum = |n: i32| -> f64 {
        lap.cos_coeffs
            .iter()
            .zip(&lap.sin_coeffs)
            .enumerate()
            .map(|(k0, (a, b))| {
                ((k0 + 1) as f64).powi(n) * (Vector3::from(*a).norm() + Vector3::from(*b).norm())
            })
            .sum()
    };
    let (g1, g2, g3) = (harmonic_sum(1), harmonic_sum(2), harmonic_sum(3));
    let om = lap.phase_rate_rad_s.abs();
    let eps = lap.pace_variation.abs();
    let nu = lap.pace_rate_rad_s.abs();
    let (t1, t2, t3) = (om * (1.0 + eps), om * eps * nu, om * eps * nu * nu);
    let v_max = g1 * t1;
    let a_max = g2 * t1 * t1 + g1 * t2;
    let j_max = g3 * t1 * t1 * t1 + 3.0 * g2 * t1 * t2 + g1 * t3;
    let u_max = a_max + GRAVITY_M_S2;
    let cross_rate = j_max * v_max + u_max * a_max;
    let cross_floor = 2e-6 * u_max * v_max;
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
        let h = Vector3::new(f.v.x, f.v.y, 0.0);
        let step = ((h.norm() - 2e-9) / a_max)
            .min((u.norm() - 2e-9) / j_max)
            .min((u.cross(&h).norm() - cross_floor) / cross_rate);
        if !(step >= CERTIFY_MIN_STEP_S) {
            return Err(format!(
                "lap attitude undefined or nearly singular at t = {t:.6} s (horizontal speed {:.3e} m/s, thrust {:.3e} m/s², thrust-heading sine {:.3e}): the heading follows the horizontal velocity and body z the thrust, so a lap must never hover, fall freely or thrust along its heading",
                h.norm(),
                u.norm(),
                u.cross(&h).norm() / (u.norm() * h.norm())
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
        let f = self.lap.flat_outputs(t);
        // Cannot fail: `t` is in the domain, and `FlyableLap::new` (the only constructor) ran
        // `certify_attitude`, which proves `flat_attitude` is `Some` on the whole domain.
        let (r, w) = flat_attitude(&f).expect("attitude certified on the whole domain");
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

/// Arc length of a lap curve as a function of the phase θ (trapezoid on 4096 points per lap,
/// periodic beyond one lap).
struct ArcLength {
    cumulative: Vec<f64>,
    per_lap: f64,
}

impl ArcLength {
    const N: usize = 4096;

    fn new(lap: &LapTrajectory) -> Self {
        let mut unit = lap.clone();
        unit.phase_rate_rad_s = 1.0;
        unit.pace_variation = 0.0;
        unit.phase0_rad = 0.0;
        let h = TAU / Self::N as f64;
        let speed = |i: usize| unit.flat_outputs(unit.start_s + i as f64 * h).v.norm();
        let mut cumulative = Vec::with_capacity(Self::N + 1);
        cumulative.push(0.0);
        let mut prev = speed(0);
        for i in 1..=Self::N {
            let cur = speed(i);
            let last = *cumulative.last().expect("non-empty");
            cumulative.push(last + 0.5 * (prev + cur) * h);
            prev = cur;
        }
        let per_lap = cumulative[Self::N];
        ArcLength {
            cumulative,
            per_lap,
        }
    }

    fn at(&self, theta: f64) -> f64 {
        let laps = (theta / TAU).floor();
        let x = (theta - laps * TAU) / TAU * Self::N as f64;
        let i = (x.floor() as usize).min(Self::N - 1);
        let f = x - i as f64;
        laps * self.per_lap + self.cumulative[i] * (1.0 - f) + self.cumulative[i + 1] * f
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

/// Quadrotor attitude from the flat outputs and its exact body rate.
///
/// z_b ∥ a + g e_z; the heading vector x_c = v_xy/‖v_xy‖; y_b ∥ z_b × x_c; x_b = y_b × z_b.
/// Each unit vector's derivative follows from the normalisation rule, with
/// d/dt (a + g e_z) = jerk and d/dt v_xy = a_xy; then ω = vee(Rᵀ Ṙ). Returns `None` where the
/// attitude is undefined (free fall, zero horizontal speed, heading parallel to thrust).
pub fn flat_attitude(f: &FlatOutputs) -> Option<(Rotation3<f64>, Vector3<f64>)> {
    let u = f.a + Vector3::z() * GRAVITY_M_S2;
    let (z, dz) = normalized_with_rate(&u, &f.j)?;
    let h = Vector3::new(f.v.x, f.v.y, 0.0);
    let dh = Vector3::new(f.a.x, f.a.y, 0.0);
    let (xc, dxc) = normalized_with_rate(&h, &dh)?;
    let w = z.cross(&xc);
    let dw = dz.cross(&xc) + z.cross(&dxc);
    if w.norm() < 1e-6 {
        return None;
    }
    let (y, dy) = normalized_with_rate(&w, &dw)?;
    let x = y.cross(&z);
    let dx = dy.cross(&z) + y.cross(&dz);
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

/// Draws a lap shape with the given extent (unit phase rate; Ω is set afterwards).
fn draw_shape(rng: &mut ChaCha8Rng, envelope: &MotionEnvelope, min_height_m: f64) -> LapTrajectory {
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
    let mut cos_coeffs = vec![[0.0; 3]; 3];
    let mut sin_coeffs = vec![[0.0; 3]; 3];
    for k in 0..3 {
        for axis in 0..3 {
            let a = amp(rng, k + 1, axis);
            let phase: f64 = rng.random_range(0.0..TAU);
            cos_coeffs[k][axis] = a * phase.cos();
            sin_coeffs[k][axis] = a * phase.sin();
        }
    }
    let mut lap = LapTrajectory {
        start_s: 0.0,
        end_s: 1.0,
        center_m: [0.0; 3],
        cos_coeffs,
        sin_coeffs,
        phase0_rad: rng.random_range(0.0..TAU),
        phase_rate_rad_s: 1.0,
        pace_variation: 0.0,
        pace_rate_rad_s: 0.0,
        pace_phase_rad: 0.0,
    };
    // Scale each axis to the real extent and place the lap: centred horizontally, lowest point
    // `min_height_m` above the floor (z = 0).
    let n = 2048;
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for i in 0..n {
        let p = lap.flat_outputs(TAU * i as f64 / n as f64).p;
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    for a in 0..3 {
        let s = envelope.extent_m[a] / (hi[a] - lo[a]).max(1e-9);
        for k in 0..3 {
            lap.cos_coeffs[k][a] *= s;
            lap.sin_coeffs[k][a] *= s;
        }
        let mid = 0.5 * (hi[a] + lo[a]) * s;
        lap.center_m[a] = if a == 2 {
            min_height_m + 0.5 * envelope.extent_m[2] - mid
        } else {
            -mid
        };
    }
    lap
}

/// Builds the built-in lap for one sequence: draws `candidate_shapes` shapes, sets Ω so the mean
/// speed equals the envelope's, rejects unflyable ones (thrust, heading singularities) and keeps
/// the one whose max speed, p99 ‖a‖ and p99 ‖ω‖ are closest (in log ratio) to the envelope
/// among those [`FlyableLap::new`] certifies.
pub fn build_lap(
    spec: &SequenceSpec,
    start_s: f64,
    config: &RacingConfig,
    rng: &mut ChaCha8Rng,
) -> crate::error::Result<(FlyableLap, LapStats)> {
    let env = &spec.envelope;
    let mut flyable: Vec<(f64, LapTrajectory, LapStats)> = Vec::new();
    for _ in 0..config.candidate_shapes.max(1) {
        let mut lap = draw_shape(rng, env, config.min_height_m);
        // Ω such that the mean speed over the sequence equals the envelope's: the distance
        // flown is the arc length of the lap curve from θ(0) to θ(T), which increases
        // monotonically with Ω (θ(T) = θ₀ + Ω τ(T), τ independent of Ω for a fixed pace
        // rate ν), so bisection on a tabulated arc length is exact and cheap.
        lap.pace_variation = config.pace_variation;
        lap.pace_phase_rad = rng.random_range(0.0..TAU);
        let arc = ArcLength::new(&lap);
        let omega0 = env.mean_speed_m_s * TAU / arc.per_lap;
        lap.pace_rate_rad_s = omega0 / config.pace_period_laps.max(1e-3);
        let tau = lap.tau(spec.duration_s);
        let target = env.mean_speed_m_s * spec.duration_s;
        let (mut lo, mut hi) = (0.2 * omega0, 5.0 * omega0);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            let d = arc.at(lap.phase0_rad + mid * tau) - arc.at(lap.phase0_rad);
            if d < target { lo = mid } else { hi = mid }
        }
        lap.phase_rate_rad_s = 0.5 * (lo + hi);
        let st = lap.stats(spec.duration_s, 50.0);
        if !(st.min_horizontal_speed_m_s >= config.min_horizontal_speed_m_s
            && st.min_thrust_g >= config.min_thrust_g
            && st.max_thrust_g <= config.max_thrust_g
            && st.p99_gyro_rad_s.is_finite())
        {
            continue;
        }
        let lr = |x: f64, y: f64| (x / y).ln().powi(2);
        let score = lr(st.max_speed_m_s, env.max_speed_m_s)
            + lr(st.p99_acc_m_s2, env.p99_acc_m_s2)
            + lr(st.p99_gyro_rad_s, env.p99_gyro_rad_s);
        flyable.push((score, lap, st));
    }
    // Best score first (stable: the first drawn wins ties). The statistics were sampled at
    // 50 Hz; the best lap that is also certified between the samples is kept.
    flyable.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut why = None;
    for (_, mut lap, st) in flyable {
        lap.start_s = start_s;
        lap.end_s = start_s + spec.duration_s;
        match FlyableLap::new(lap) {
            Ok(l) => return Ok((l, st)),
            Err(e) => why = why.or(Some(e)),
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
    use rand::SeedableRng;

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
            cos_coeffs: vec![[r_m, 0.0, 0.0]],
            sin_coeffs: vec![[0.0, r_m, 0.0]],
            phase0_rad: 0.0,
            phase_rate_rad_s: omega,
            pace_variation: 0.0,
            pace_rate_rad_s: 0.0,
            pace_phase_rad: 0.0,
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
        // Back and forth along x: the horizontal velocity vanishes at θ = 0 and π, so the
        // heading is undefined there. Rejected with the time, whether or not a 50-Hz sample
        // would land on it (θ = π at t = π/1.3 s, between samples).
        let mut shuttle = circle(4.0, 1.3, 10.0);
        shuttle.sin_coeffs = vec![[0.0, 0.0, 0.0]];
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
        looping.cos_coeffs = vec![[0.0, 0.0, r_loop]];
        looping.sin_coeffs = vec![[r_loop, 0.0, 0.0]];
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
            // Specific force in the body frame has no x/y component (thrust only).
            let f = s.specific_force_body_m_s2();
            assert!(f.x.abs() < 1e-9 && f.y.abs() < 1e-9 && f.z > 0.0, "{f:?}");
            // Heading follows the horizontal velocity: body y is perpendicular to the
            // horizontal velocity direction (y_b ∥ z_b × x_c), body x points along it.
            let xc = Vector3::new(s.velocity_m_s.x, s.velocity_m_s.y, 0.0).normalize();
            let by = s.orientation * Vector3::y();
            assert!(by.dot(&xc).abs() < 1e-9, "{}", by.dot(&xc));
            assert!((s.orientation * Vector3::x()).dot(&xc) > 0.0);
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
    use rand::SeedableRng;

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
