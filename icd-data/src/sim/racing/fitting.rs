//! Drawing and fitting a built-in lap ([`build_lap`]): candidate base shapes from the
//! sequence's seed, the lap-to-lap deformation and pace terms, the phase rate that gives the
//! real mean speed, the extent fit, and the envelope score that picks the candidate.
//!
//! Every random draw of the built-in laps happens here, in a fixed order (the shape stream,
//! then one draw seeding the variation stream per candidate); it must not evaluate attitudes
//! itself (see `lap` and `flyable`).

use super::catalogue::{MotionEnvelope, SequenceSpec};
use super::config::{LapVariationConfig, RacingConfig};
use super::flyable::FlyableLap;
use super::lap::{LapStats, LapTrajectory, PaceTerm, ShapeTerm};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::TAU;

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
/// (`fit_extent`), checked again and certified ([`FlyableLap::new`]); the first that passes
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
