//! Unit tests of the built-in laps: certification of hand-built laps, derivatives against
//! finite differences, the attitude and thrust of the flatness solution, and the envelope fit.

use super::*;
use crate::sim::trajectory::{Trajectory, central_difference_rate};
use crate::types::GRAVITY_M_S2;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::TAU;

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
    let t_bad: f64 = e["configuration: lap attitude undefined or nearly singular at t = ".len()..]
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
