//! Where the scene stands (SIMULATED): the simulator's landmark map made visible, around a
//! sequence's ground-truth trajectory.
//!
//! Owns the placement ([`SceneLayout::for_trajectory`]: the room box and the solids in it). It
//! must not texture or render.
//!
//! * **Room** — the same box as the landmark map of `icd-data synth` ([`crate::sim::camera::LandmarkMap::build`],
//!   with the sequence's `camera.map` settings from `sim.json`), so rendered corners and
//!   emulated feature tracks lie on the same surfaces. Indoor: the hangar, walls
//!   `indoor_wall_margin_m` outside the trajectory's horizontal extent, the floor
//!   `floor_below_lowest_m` below its lowest point, the ceiling `indoor_ceiling_height_m` above
//!   the floor (at least 2 m above the highest point). Outdoor: the ground at the same height,
//!   the tree line `outdoor_margin_m` outside the flight area on all four sides, the sky
//!   [`super::RenderConfig::sky_height_m`] above the ground.
//! * **Racing gates** — [`super::RenderConfig::gates`] square frames the trajectory flies
//!   through: at evenly spaced times of the sequence the opening is centred on the drone, its
//!   plane across the horizontal velocity; two posts from the floor, a top bar and (where
//!   there is room above the floor) a bottom bar. A gate is kept only if no ground-truth
//!   position of the whole sequence comes closer than `gate_clearance_m` to one of its bars
//!   (the later laps fly near, not into, them) and it is 3 m from every other gate; else the
//!   time is moved by ±0.7, ±1.4 s, and the gate left out after that.
//! * **Outdoor structures** — `outdoor_structures` boxes (poles, trunks, sheds) of the landmark
//!   map's distribution: half-width 0.3–1.5 m, height 3–10 m, 3–25 m outside the flight area
//!   on a random side, random yaw (the same distribution as the map's, not the same draws).
//!
//! Randomness: ChaCha8 from the texture seed on stream 40 (structures); gates are
//! deterministic from the trajectory.

use super::RenderConfig;
use super::scene::{Room, SceneLayout, Solid, SolidKind};
use crate::error::{DataError, Result};
use crate::sim::camera::LandmarkMapConfig;
use crate::sim::racing::Environment;
use crate::types::{PoseSample, interpolate_pose};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::TAU;

/// The bounding box of the ground-truth positions.
pub fn trajectory_box(groundtruth: &[PoseSample]) -> Result<(Vector3<f64>, Vector3<f64>)> {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for p in groundtruth {
        lo = lo.inf(&p.position_m);
        hi = hi.sup(&p.position_m);
    }
    if !(lo.iter().chain(hi.iter()).all(|x| x.is_finite())) {
        return Err(DataError::Config(
            "render: the ground truth has no finite positions".into(),
        ));
    }
    Ok((lo, hi))
}

impl SceneLayout {
    /// The layout around `groundtruth` (module docs); `seed` draws the outdoor structures.
    pub fn for_trajectory(
        environment: Environment,
        map: &LandmarkMapConfig,
        groundtruth: &[PoseSample],
        config: &RenderConfig,
        seed: u64,
    ) -> Result<SceneLayout> {
        let (lo, hi) = trajectory_box(groundtruth)?;
        let floor = lo.z - map.floor_below_lowest_m;
        let room = match environment {
            Environment::Indoor => {
                let m = map.indoor_wall_margin_m;
                let ceiling = floor + map.indoor_ceiling_height_m.max(hi.z - floor + 2.0);
                Room {
                    lo_m: [lo.x - m, lo.y - m, floor],
                    hi_m: [hi.x + m, hi.y + m, ceiling],
                }
            }
            Environment::Outdoor => {
                let m = map.outdoor_margin_m;
                Room {
                    lo_m: [lo.x - m, lo.y - m, floor],
                    hi_m: [
                        hi.x + m,
                        hi.y + m,
                        floor + config.sky_height_m.max(hi.z - floor + 2.0),
                    ],
                }
            }
        };
        let mut solids = Vec::new();
        let gate_times_s = place_gates(groundtruth, floor, config, &mut solids);
        if environment == Environment::Outdoor {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(40);
            for _ in 0..map.outdoor_structures {
                solids.push(structure(&mut rng, &lo, &hi, floor));
            }
        }
        Ok(SceneLayout {
            environment,
            room,
            solids,
            gate_times_s,
            treeline_height_m: map.outdoor_treeline_height_m,
        })
    }
}

/// One outdoor structure (module docs).
fn structure(rng: &mut ChaCha8Rng, lo: &Vector3<f64>, hi: &Vector3<f64>, ground: f64) -> Solid {
    let half: f64 = rng.random_range(0.3..1.5);
    let height: f64 = rng.random_range(3.0..10.0);
    let off: f64 = rng.random_range(3.0..25.0);
    let side: u32 = rng.random_range(0..4);
    let a: f64 = rng.random();
    let (x, y) = match side {
        0 => (lo.x + a * (hi.x - lo.x), lo.y - off),
        1 => (lo.x + a * (hi.x - lo.x), hi.y + off),
        2 => (lo.x - off, lo.y + a * (hi.y - lo.y)),
        _ => (hi.x + off, lo.y + a * (hi.y - lo.y)),
    };
    Solid {
        kind: SolidKind::Structure,
        center_m: [x, y, ground + height / 2.0],
        yaw_rad: rng.random_range(0.0..TAU),
        half_extents_m: [half, half, height / 2.0],
    }
}

/// The bars of a gate whose opening is centred on `p`, its plane across `yaw` (the frame's
/// x axis is the flight direction).
fn gate_bars(p: &Vector3<f64>, yaw: f64, floor: f64, config: &RenderConfig) -> Vec<Solid> {
    let (a, b) = (config.gate_opening_m / 2.0, config.gate_bar_m);
    let (s, c) = yaw.sin_cos();
    let at = |lateral: f64, z: f64| [p.x - s * lateral, p.y + c * lateral, z];
    let top = p.z + a + b;
    let bar = |center: [f64; 3], half: [f64; 3]| Solid {
        kind: SolidKind::Gate,
        center_m: center,
        yaw_rad: yaw,
        half_extents_m: half,
    };
    let post_half = [b / 2.0, b / 2.0, (top - floor) / 2.0];
    let post_z = (top + floor) / 2.0;
    let mut bars = vec![
        bar(at(a + b / 2.0, post_z), post_half),
        bar(at(-(a + b / 2.0), post_z), post_half),
        bar(at(0.0, p.z + a + b / 2.0), [b / 2.0, a + b, b / 2.0]),
    ];
    if p.z - a - b > floor + 0.05 {
        bars.push(bar(at(0.0, p.z - a - b / 2.0), [b / 2.0, a, b / 2.0]));
    }
    bars
}

/// Places the gates (module docs) into `solids`; returns the times their openings are centred
/// on.
fn place_gates(
    gt: &[PoseSample],
    floor: f64,
    config: &RenderConfig,
    solids: &mut Vec<Solid>,
) -> Vec<f64> {
    let (Some(first), Some(last)) = (gt.first(), gt.last()) else {
        return Vec::new();
    };
    let (t0, t1) = (first.t_s, last.t_s);
    let span = t1 - t0;
    // The positions the check runs over: every ground-truth pose, at most every 10 ms.
    let stride = (gt.len() as f64 / (span / 0.01).max(1.0)).floor().max(1.0) as usize;
    let positions: Vec<Vector3<f64>> = gt.iter().step_by(stride).map(|p| p.position_m).collect();
    let at = |t: f64| interpolate_pose(gt, t.clamp(t0, t1)).map(|p| p.position_m);
    let mut centres: Vec<Vector3<f64>> = Vec::new();
    let mut times = Vec::new();
    for k in 0..config.gates {
        let nominal = t0 + (k as f64 + 0.5) / config.gates as f64 * span;
        for shift in [0.0, 0.7, -0.7, 1.4, -1.4] {
            let t = nominal + shift;
            if !(t > t0 + 0.1 && t < t1 - 0.1) {
                continue;
            }
            let (Some(p), Some(a), Some(b)) = (at(t), at(t - 0.05), at(t + 0.05)) else {
                continue;
            };
            let v = (b - a) / 0.1;
            if v.xy().norm() < 1.0 || centres.iter().any(|c| (c - p).norm() < 3.0) {
                continue;
            }
            let bars = gate_bars(&p, v.y.atan2(v.x), floor, config);
            let clear = positions.iter().all(|x| {
                bars.iter()
                    .all(|bar| bar.distance_m(x) >= config.gate_clearance_m)
            });
            if clear {
                centres.push(p);
                times.push(t);
                solids.extend(bars);
                break;
            }
        }
    }
    times
}
