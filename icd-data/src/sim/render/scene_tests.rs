//! The scene against independent truth: blob centres at the lens model's projection, solids
//! where a hand-written slab test says they are, the room the landmark map's, gates the
//! trajectory flies through without touching, the outdoor sky and ground.

use super::*;
use crate::sim::camera::{
    CameraSimConfig, EquidistantCamera, LandmarkMap, LandmarkMapConfig, davis_calibration,
};
use crate::sim::racing::{CameraRig, Environment};
use crate::types::PoseSample;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};
use rand::SeedableRng;

/// `T_world_cam` from the camera axes (x right, y down, z optical) in world coordinates.
fn pose(o: [f64; 3], x: [f64; 3], y: [f64; 3], z: [f64; 3]) -> Isometry3<f64> {
    let m = Matrix3::from_columns(&[Vector3::from(x), Vector3::from(y), Vector3::from(z)]);
    Isometry3::from_parts(
        Translation3::from(Vector3::from(o)),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)),
    )
}

fn uniform_look(grey: f64) -> SurfaceLook {
    SurfaceLook::uniform(grey)
}

/// The wall x = 10 seen head-on from 1.5 m by the calibrated Davis camera (equidistant lens,
/// no blur, no noise): each blob's intensity centroid is where the lens model projects its
/// centre, within 0.1 px. Blobs of 3 cm (≈ 3.5 px radius) on a uniform wall; those within
/// 25 cm of another are left out.
#[test]
fn blob_centres_appear_at_the_lens_models_projection() {
    let config = RenderConfig {
        envelope_waves: 0,
        blob_radius_min_m: 0.03,
        blob_radius_max_m: 0.03,
        hangar: SurfaceLook {
            wave_std_grey: 0.0,
            patches_per_m2: 0.0,
            blobs_per_m2: 4.0,
            blob_contrast_grey: 60.0,
            ..SurfaceLook::default()
        },
        supersampling: 4,
        ..RenderConfig::default()
    };
    let room = Room {
        lo_m: [0.0, 0.0, 0.0],
        hi_m: [10.0, 8.0, 4.0],
    };
    let scene = RoomScene::with_room(room, &config, 21).unwrap();
    let cam = davis_calibration(CameraRig::Forward, &CameraSimConfig::default());
    let lens = EquidistantCamera::from_calibration(&cam);
    let t_wc = pose(
        [8.5, 4.0, 2.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, -1.0],
        [1.0, 0.0, 0.0],
    );
    let img = render_frame(&scene, &cam, &t_wc).unwrap();
    let wall = scene.texture(Face::XMax);
    let inv = t_wc.inverse();
    let mut errors = Vec::new();
    // Face XMax: (u, v) = (y, z) from the room's low corner.
    let project = |u: f64, v: f64| {
        let p = inv.transform_point(&Vector3::new(10.0, u, v).into());
        lens.distort(p.x / p.z, p.y / p.z)
    };
    let centres: Vec<Vector2<f64>> = wall.blobs.iter().map(|b| project(b.u_m, b.v_m)).collect();
    for (k, b) in wall.blobs.iter().enumerate() {
        let q = centres[k];
        let radius_px = (project(b.u_m + b.radius_m, b.v_m) - q).norm();
        let half = (radius_px + 3.0).ceil() as i64;
        // Alone in its window (another blob's disc could reach into it), on the wall away from
        // its edges (the floor and the side walls carry blobs too), inside the image.
        let alone = centres
            .iter()
            .enumerate()
            .all(|(j, c)| j == k || (c - q).norm() > 2.0 * (half as f64 + radius_px));
        let on_wall = b.u_m > 0.2 && b.u_m < 7.8 && b.v_m > 0.2 && b.v_m < 3.8;
        let in_image = q.x > 20.0 && q.x < 326.0 && q.y > 20.0 && q.y < 240.0;
        if !(alone && on_wall && in_image) {
            continue;
        }
        // Centroid of |I − background| over a window that holds the whole disc.
        let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for y in (q.y as i64 - half)..=(q.y as i64 + half) {
            for x in (q.x as i64 - half)..=(q.x as i64 + half) {
                let w = (f64::from(img.get(x as usize, y as usize)) - wall.mean_grey).abs();
                sw += w;
                sx += w * x as f64;
                sy += w * y as f64;
            }
        }
        errors.push((Vector2::new(sx / sw, sy / sw) - q).norm());
    }
    assert!(errors.len() >= 10, "only {} blobs in view", errors.len());
    let worst = errors.iter().copied().fold(0.0, f64::max);
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    eprintln!(
        "{} blobs: centroid − projection mean {mean:.3} px, worst {worst:.3} px",
        errors.len()
    );
    assert!(worst <= 0.1, "worst {worst:.3} px");
}

/// A solid (a gate post turned by 30°) between the camera and a uniform wall: every pixel
/// whose 2 × 2 rays all meet the box by a hand-written slab test in f64 shows the solid's
/// grey, every pixel whose rays all miss shows the wall's.
#[test]
fn solids_cover_exactly_the_pixels_whose_rays_meet_them() {
    let config = RenderConfig {
        hangar: uniform_look(50.0),
        gate: uniform_look(200.0),
        ..RenderConfig::default()
    };
    let post = Solid {
        kind: SolidKind::Gate,
        center_m: [6.0, 4.3, 2.0],
        yaw_rad: 0.5,
        half_extents_m: [0.05, 0.2, 1.0],
    };
    let layout = SceneLayout {
        environment: Environment::Indoor,
        room: Room {
            lo_m: [0.0, 0.0, 0.0],
            hi_m: [10.0, 8.0, 4.0],
        },
        solids: vec![post],
        gate_times_s: vec![],
        treeline_height_m: 0.0,
    };
    let scene = RoomScene::build(&layout, &config, 3).unwrap();
    let cam = davis_calibration(CameraRig::Forward, &CameraSimConfig::default());
    let t_wc = pose(
        [4.0, 4.0, 2.1],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, -1.0],
        [1.0, 0.0, 0.0],
    );
    let img = render_frame(&scene, &cam, &t_wc).unwrap();
    let o = t_wc.translation.vector;
    let meets = |u: f64, v: f64| -> bool {
        let Some(b) = lift_pixel(&cam, u, v) else {
            return false;
        };
        let d = t_wc.rotation * b;
        // The ray in the post's frame, then the slab test.
        let p = post.to_local(&o);
        let (s, c) = post.yaw_rad.sin_cos();
        let dl = [c * d.x + s * d.y, -s * d.x + c * d.y, d.z];
        let (mut near, mut far) = (f64::NEG_INFINITY, f64::INFINITY);
        for k in 0..3 {
            let h = post.half_extents_m[k];
            let (t1, t2) = ((-h - p[k]) / dl[k], (h - p[k]) / dl[k]);
            near = near.max(t1.min(t2));
            far = far.min(t1.max(t2));
        }
        near > 0.0 && near <= far
    };
    let (mut inside, mut outside) = (0, 0);
    for y in 0..260usize {
        for x in 0..346usize {
            let hits = [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)]
                .iter()
                .filter(|(dx, dy)| meets(x as f64 + dx, y as f64 + dy))
                .count();
            let g = img.get(x, y);
            // The f64 ray cast (the evaluation's true landmark) agrees.
            let hit = lift_pixel(&cam, x as f64, y as f64)
                .and_then(|b| scene.cast(&o, &(t_wc.rotation * b)))
                .unwrap();
            match hits {
                4 => {
                    assert!(post.distance_m(&hit) < 1e-9, "({x}, {y}): {hit:?}");
                    assert_eq!(g, 200, "pixel ({x}, {y}) should show the post");
                    inside += 1;
                }
                0 => {
                    let r = &layout.room;
                    let on_face = (0..3).any(|a| {
                        (hit[a] - r.lo_m[a]).abs() < 1e-9 || (hit[a] - r.hi_m[a]).abs() < 1e-9
                    });
                    assert!(
                        on_face && post.distance_m(&hit) > 1e-6,
                        "({x}, {y}): {hit:?}"
                    );
                    assert_eq!(g, 50, "pixel ({x}, {y}) should show the wall");
                    outside += 1;
                }
                _ => {}
            }
        }
    }
    assert!(inside > 1000 && outside > 50_000, "{inside} / {outside}");
}

/// A 12-s lap: a circle of 5 m radius at 1.5 m height (2.6 m/s), heading along the motion.
fn circle_laps() -> Vec<PoseSample> {
    (0..=6000)
        .map(|k| {
            let t = k as f64 / 500.0;
            let phi = t * std::f64::consts::TAU / 12.0;
            PoseSample {
                t_s: t,
                position_m: Vector3::new(5.0 * phi.cos(), 5.0 * phi.sin(), 1.5 + 0.3 * phi.sin()),
                orientation: UnitQuaternion::from_euler_angles(
                    0.0,
                    0.0,
                    phi + std::f64::consts::FRAC_PI_2,
                ),
            }
        })
        .collect()
}

#[test]
fn the_hangar_is_the_landmark_maps_and_the_gates_are_flown_through_untouched() {
    let gt = circle_laps();
    let map = LandmarkMapConfig::default();
    let config = RenderConfig::default();
    let layout = SceneLayout::for_trajectory(Environment::Indoor, &map, &gt, &config, 1).unwrap();
    // Every landmark of the simulator's map (same bounds, same settings) lies on a face of
    // the rendered room.
    let (lo, hi) = layout::trajectory_box(&gt).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let landmarks = LandmarkMap::build(Environment::Indoor, lo, hi, &map, &mut rng);
    let r = layout.room;
    for p in &landmarks.points {
        let on_face =
            (0..3).any(|a| (p[a] - r.lo_m[a]).abs() < 1e-9 || (p[a] - r.hi_m[a]).abs() < 1e-9);
        let within = (0..3).all(|a| p[a] >= r.lo_m[a] - 1e-9 && p[a] <= r.hi_m[a] + 1e-9);
        assert!(on_face && within, "landmark {p:?} not on the room {r:?}");
    }
    // Gates: as many as asked, each centred on the trajectory at its time, no bar within the
    // clearance of any ground-truth position.
    assert_eq!(layout.gate_times_s.len(), config.gates, "{layout:?}");
    let gates: Vec<&Solid> = layout
        .solids
        .iter()
        .filter(|s| s.kind == SolidKind::Gate)
        .collect();
    assert!(gates.len() >= 3 * config.gates);
    for p in &gt {
        for g in &gates {
            assert!(g.distance_m(&p.position_m) >= config.gate_clearance_m);
        }
    }
    for t in &layout.gate_times_s {
        let p = crate::types::interpolate_pose(&gt, *t).unwrap().position_m;
        // The opening's posts stand half the opening plus half a bar from the centre.
        let nearest = gates
            .iter()
            .map(|g| g.distance_m(&p))
            .fold(f64::INFINITY, f64::min);
        assert!(
            (nearest - config.gate_opening_m / 2.0).abs() < 1e-6,
            "gate at t = {t}: nearest bar {nearest} m"
        );
    }
}

#[test]
fn outdoors_the_sky_is_above_the_tree_line_and_the_ground_is_textured() {
    let gt = circle_laps();
    let map = LandmarkMapConfig::default();
    let config = RenderConfig::default();
    let layout = SceneLayout::for_trajectory(Environment::Outdoor, &map, &gt, &config, 2).unwrap();
    assert_eq!(
        layout
            .solids
            .iter()
            .filter(|s| s.kind == SolidKind::Structure)
            .count(),
        map.outdoor_structures
    );
    let scene = RoomScene::build(&layout, &config, 2).unwrap();
    let cam = davis_calibration(CameraRig::Forward, &CameraSimConfig::default());
    // Straight up: sky only within 30° of the zenith (poles and the tree line stand lower).
    // Straight down from 1.5 m: ground, textured.
    let up = pose(
        [0.0, 0.0, 1.5],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
    );
    let down = pose(
        [0.0, 0.0, 1.5],
        [1.0, 0.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, -1.0],
    );
    let sky = render_frame(&scene, &cam, &up).unwrap();
    let mut zenith = 0;
    for y in 0..260 {
        for x in 0..346 {
            let b = lift_pixel(&cam, x as f64, y as f64).unwrap();
            if b.z > 30f64.to_radians().cos() {
                zenith += 1;
                let g = f64::from(sky.get(x, y));
                assert!((g - config.sky_grey).abs() <= 1.0, "({x}, {y}): {g}");
            }
        }
    }
    assert!(zenith > 10_000, "{zenith}");
    let ground = render_frame(&scene, &cam, &down).unwrap();
    let (lo, hi) = ground
        .data
        .iter()
        .fold((255u8, 0u8), |(a, b), &g| (a.min(g), b.max(g)));
    assert!(hi - lo > 40, "ground {lo}..{hi}");
    // The tree line's skyline: below its height the tree texture, above it the sky.
    let wall = scene.texture(Face::XMax);
    let s = wall.skyline.as_ref().unwrap();
    assert!((wall.value(10.0, s.height_at(10.0) + 1.0) - config.sky_grey).abs() < 1e-9);
    assert!((wall.value(10.0, 0.5 * s.height_at(10.0)) - config.sky_grey).abs() > 1e-6);
}
