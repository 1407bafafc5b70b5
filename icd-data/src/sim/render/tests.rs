//! The renderer against independent truth: hand-computed ray–plane intersections, projection
//! of 3-D points between two poses with the forward lens model, determinism, robustness.

use super::*;
use crate::sim::camera::{CameraSimConfig, EquidistantCamera, davis_calibration};
use crate::sim::racing::CameraRig;
use crate::types::{CameraCalibration, DistortionModel};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};
use std::f64::consts::TAU;

fn room(lo: [f64; 3], hi: [f64; 3]) -> Room {
    Room { lo_m: lo, hi_m: hi }
}

fn pinhole(w: u32, h: u32, f: f64) -> CameraCalibration {
    let mut c = davis_calibration(CameraRig::Forward, &CameraSimConfig::default());
    c.width_px = w;
    c.height_px = h;
    c.fx = f;
    c.fy = f;
    c.cx = (w as f64 - 1.0) / 2.0;
    c.cy = (h as f64 - 1.0) / 2.0;
    c.distortion_model = DistortionModel::None;
    c.distortion = [0.0; 4];
    c
}

/// `T_world_cam` from the camera axes (x right, y down, z optical) in world coordinates.
fn pose(o: [f64; 3], x: [f64; 3], y: [f64; 3], z: [f64; 3]) -> Isometry3<f64> {
    let m = Matrix3::from_columns(&[Vector3::from(x), Vector3::from(y), Vector3::from(z)]);
    let r = Rotation3::from_matrix_unchecked(m);
    Isometry3::from_parts(
        Translation3::from(Vector3::from(o)),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// Settings whose room faces carry waves only (no envelope, rectangles or blobs), of
/// 0.15–1.5 m: the geometry tests compare a pixel (a box filter over 1–2 cm at 1 m) with the
/// texture at its centre, which agree to a grey level only for waves several pixels long.
fn waves_only() -> RenderConfig {
    RenderConfig {
        envelope_waves: 0,
        wavelength_min_m: 0.15,
        wavelength_max_m: 1.5,
        hangar: SurfaceLook {
            patches_per_m2: 0.0,
            blobs_per_m2: 0.0,
            ..SurfaceLook::default()
        },
        ..RenderConfig::default()
    }
}

/// The texture of a face written out by hand from its parameters (waves only).
fn waves_by_hand(t: &FaceTexture, u: f64, v: f64) -> f64 {
    t.mean_grey
        + t.waves
            .iter()
            .map(|w| {
                let k = TAU / w.wavelength_m;
                w.amplitude
                    * (k * (u * w.direction_rad.cos() + v * w.direction_rad.sin()) + w.phase_rad)
                        .cos()
            })
            .sum::<f64>()
}

#[test]
fn rendered_pixels_equal_the_texture_at_the_hand_computed_ray_plane_intersection() {
    let config = waves_only();
    let scene = RoomScene::with_room(room([0.0, 0.0, 0.0], [10.0, 8.0, 4.0]), &config, 5).unwrap();
    let cam = pinhole(64, 48, 60.0);
    let (cx, cy, f) = (cam.cx, cam.cy, cam.fx);
    // 1 m from a face a sub-pixel ray covers 1/(60·2) m < the 1 cm texel: the finest level,
    // no pre-filtering, so the pixel is the texture itself.
    let cases = [
        // Facing the wall x = 10 from x = 9: camera x = −y, y = −z, z = +x.
        (
            Face::XMax,
            pose(
                [9.0, 4.0, 2.0],
                [0.0, -1.0, 0.0],
                [0.0, 0.0, -1.0],
                [1.0, 0.0, 0.0],
            ),
        ),
        // Looking down at the floor from 1 m: camera x = +x, y = −y, z = −z.
        (
            Face::Floor,
            pose(
                [5.0, 4.0, 1.0],
                [1.0, 0.0, 0.0],
                [0.0, -1.0, 0.0],
                [0.0, 0.0, -1.0],
            ),
        ),
    ];
    for (face, t_wc) in cases {
        let img = render_frame(&scene, &cam, &t_wc).unwrap();
        let r = t_wc.rotation.to_rotation_matrix();
        let o = t_wc.translation.vector;
        let (mut worst, mut sum, mut n) = (0.0f64, 0.0, 0);
        let mut spread = (f64::INFINITY, f64::NEG_INFINITY);
        for y in 0..48 {
            for x in 0..64 {
                let d = r * Vector3::new((x as f64 - cx) / f, (y as f64 - cy) / f, 1.0);
                let (u, v) = match face {
                    // x = 10: t = (10 − 9) / d.x; (u, v) = (y, z).
                    Face::XMax => {
                        let t = (10.0 - o.x) / d.x;
                        (o.y + t * d.y, o.z + t * d.z)
                    }
                    // z = 0: t = (0 − 1) / d.z; (u, v) = (x, y).
                    _ => {
                        let t = (0.0 - o.z) / d.z;
                        (o.x + t * d.x, o.y + t * d.y)
                    }
                };
                let expected = waves_by_hand(scene.texture(face), u, v);
                let got = img.get(x, y) as f64;
                worst = worst.max((got - expected).abs());
                sum += (got - expected).abs();
                n += 1;
                spread = (spread.0.min(got), spread.1.max(got));
            }
        }
        assert!(
            worst <= 1.25 && sum / n as f64 <= 0.4,
            "{face:?}: worst {worst:.2}, mean {:.2} grey levels",
            sum / n as f64
        );
        // The view is textured (the comparison would be empty on a flat image).
        assert!(spread.1 - spread.0 > 40.0, "{face:?}: {spread:?}");
    }
}

#[test]
fn the_raster_follows_the_exact_texture_and_the_texture_stays_in_range() {
    let scene = RoomScene::with_room(
        room([-4.0, -3.0, 0.0], [4.0, 3.0, 3.0]),
        &RenderConfig::default(),
        11,
    )
    .unwrap();
    let mut lcg = 12345u64;
    let mut next = || {
        lcg = lcg
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (lcg >> 11) as f64 / (1u64 << 53) as f64
    };
    for t in &scene.faces {
        let (su, sv) = t.size_m;
        let (mut inside, mut total, mut worst) = (0usize, 0usize, 0.0f64);
        for _ in 0..20_000 {
            let (u, v) = (next() * su, next() * sv);
            let exact = t.value(u, v);
            total += 1;
            inside += usize::from((30.0..=225.0).contains(&exact));
            // Footprint 0: the finest level, bilinear between 1-cm texels.
            let raster = f64::from(t.sample(u as f32, v as f32, 0.0)) / 256.0;
            worst = worst.max((raster - exact).abs());
        }
        assert!(
            inside as f64 >= 0.99 * total as f64,
            "{:?}: {inside}/{total} in 30..=225",
            t.name
        );
        // Bilinear between texels of h: at most h²/8 × the curvature, Σ a k² for the waves
        // (the envelope only lowers it), and for the 5-cm soft edges of the rectangles and
        // blobs ~1 grey level (h²/8 × the smoothstep's 6/edge² × their contrast).
        let h = t.texel_m();
        let waves: f64 = t
            .waves
            .iter()
            .map(|w| w.amplitude * (TAU / w.wavelength_m).powi(2))
            .sum();
        let bound = h * h / 8.0 * waves + 1.0;
        assert!(
            worst < bound,
            "{:?}: raster off by {worst} > {bound}",
            t.name
        );
        // Wavelengths span the band, stratified; patches at several sizes.
        let mut l: Vec<f64> = t.waves.iter().map(|w| w.wavelength_m).collect();
        l.sort_by(f64::total_cmp);
        assert!(l[0] < 0.2 && l[l.len() - 1] > 1.1, "{l:?}");
        assert!(t.patches.len() >= 4);
        // Pre-filtering: sampled with a 0.5 m footprint the short waves are gone.
        let var = |fp: f32, next: &mut dyn FnMut() -> f64| {
            let s: Vec<f64> = (0..4000)
                .map(|_| {
                    let (u, v) = (next() * su, next() * sv);
                    f64::from(t.sample(u as f32, v as f32, fp)) / 256.0
                })
                .collect();
            let m = s.iter().sum::<f64>() / s.len() as f64;
            s.iter().map(|x| (x - m).powi(2)).sum::<f64>() / s.len() as f64
        };
        let (sharp, blurred) = (var(0.0, &mut next), var(0.5, &mut next));
        assert!(blurred < 0.6 * sharp, "{:?}: {sharp} vs {blurred}", t.name);
    }
}

/// Bilinear interpolation of an image at a sub-pixel position (pixel centres at integers).
fn bilinear(img: &crate::image::GrayImage, p: Vector2<f64>) -> f64 {
    let (x0, y0) = (p.x.floor() as usize, p.y.floor() as usize);
    let (ax, ay) = (p.x - x0 as f64, p.y - y0 as f64);
    let g = |x: usize, y: usize| img.get(x, y) as f64;
    (g(x0, y0) * (1.0 - ax) + g(x0 + 1, y0) * ax) * (1.0 - ay)
        + (g(x0, y0 + 1) * (1.0 - ax) + g(x0 + 1, y0 + 1) * ax) * ay
}

/// Where a world ray from inside the box leaves it (by hand: the nearest exit plane).
fn exit_point(room: &Room, o: &Vector3<f64>, d: &Vector3<f64>) -> Vector3<f64> {
    let t = (0..3)
        .map(|a| {
            if d[a] > 0.0 {
                (room.hi_m[a] - o[a]) / d[a]
            } else if d[a] < 0.0 {
                (room.lo_m[a] - o[a]) / d[a]
            } else {
                f64::INFINITY
            }
        })
        .fold(f64::INFINITY, f64::min);
    o + d * t
}

#[test]
fn a_textured_point_appears_where_its_projection_into_a_second_pose_predicts() {
    let config = waves_only();
    let scene = RoomScene::with_room(room([-6.0, -5.0, 0.0], [6.0, 5.0, 4.0]), &config, 3).unwrap();
    let cam = davis_calibration(CameraRig::Forward, &CameraSimConfig::default());
    let lens = EquidistantCamera::from_calibration(&cam);
    let t_bc = cam.imu_from_cam();
    let body = |p: [f64; 3], yaw: f64, pitch: f64| {
        Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_euler_angles(0.0, pitch, yaw),
        ) * t_bc
    };
    let a_pose = body([-1.0, 0.5, 1.5], 0.3, 0.05);
    let b_pose = body([-0.6, 0.8, 1.4], 0.42, 0.1);
    let (a, b) = (
        render_frame(&scene, &cam, &a_pose).unwrap(),
        render_frame(&scene, &cam, &b_pose).unwrap(),
    );
    let b_inv = b_pose.inverse();
    let mut diffs = Vec::new();
    let mut shifted = Vec::new();
    for y in 4..256 {
        for x in 4..342 {
            let gx = (a.get(x + 1, y) as f64 - a.get(x - 1, y) as f64) / 2.0;
            let gy = (a.get(x, y + 1) as f64 - a.get(x, y - 1) as f64) / 2.0;
            // Steep but locally linear texture: a misplaced point changes its grey level, and
            // the bilinear interpolation of B below is exact enough to tell.
            let c = |dx: usize, dy: usize| a.get(x + dx, y + dy) as f64;
            let gxx = a.get(x + 1, y) as f64 + a.get(x - 1, y) as f64 - 2.0 * c(0, 0);
            let gyy = a.get(x, y + 1) as f64 + a.get(x, y - 1) as f64 - 2.0 * c(0, 0);
            if gx.hypot(gy) < 6.0 || gxx.abs() + gyy.abs() > 2.0 {
                continue;
            }
            // The textured point seen at pixel (x, y) of A: its ray (the lens model's inverse)
            // meets the box; project it into B with the forward model.
            let xy = lens.undistort(x as f64, y as f64);
            let d = a_pose.rotation * Vector3::new(xy.x, xy.y, 1.0).normalize();
            let p_world = exit_point(&scene.room, &a_pose.translation.vector, &d);
            let p_b = b_inv.transform_point(&p_world.into());
            if p_b.z < 0.3 {
                continue;
            }
            let q = lens.distort(p_b.x / p_b.z, p_b.y / p_b.z);
            if !(q.x > 3.0 && q.x < 342.0 && q.y > 3.0 && q.y < 256.0) {
                continue;
            }
            diffs.push((bilinear(&b, q) - a.get(x, y) as f64).abs());
            shifted.push((bilinear(&b, q + Vector2::new(1.0, 0.0)) - a.get(x, y) as f64).abs());
        }
    }
    let pct = |v: &mut Vec<f64>, p: f64| {
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * p) as usize]
    };
    assert!(diffs.len() > 500, "only {} points", diffs.len());
    let (med, p90) = (pct(&mut diffs, 0.5), pct(&mut diffs, 0.9));
    let shifted_med = pct(&mut shifted, 0.5);
    eprintln!(
        "{} points: |A − B(predicted)| median {med:.2}, p90 {p90:.2}; one pixel off: median {shifted_med:.2}",
        diffs.len()
    );
    assert!(med <= 0.75 && p90 <= 1.5, "median {med}, p90 {p90}");
    // The comparison is sensitive: one pixel off the prediction is far worse.
    assert!(
        shifted_med > 2.0 && shifted_med > 5.0 * med,
        "{shifted_med}"
    );
}

#[test]
fn same_seed_same_bytes_other_seed_other_texture() {
    let config = RenderConfig::default();
    let r = room([-5.0, -4.0, 0.0], [5.0, 4.0, 3.5]);
    let cam = davis_calibration(CameraRig::Down45, &CameraSimConfig::default());
    let p = Isometry3::from_parts(
        Translation3::new(0.5, -0.5, 1.2),
        UnitQuaternion::from_euler_angles(0.1, 0.0, 2.0),
    ) * cam.imu_from_cam();
    let one = render_frame(&RoomScene::with_room(r, &config, 9).unwrap(), &cam, &p).unwrap();
    let again = render_frame(&RoomScene::with_room(r, &config, 9).unwrap(), &cam, &p).unwrap();
    let other = render_frame(&RoomScene::with_room(r, &config, 10).unwrap(), &cam, &p).unwrap();
    assert_eq!(one, again);
    let mean_abs = one
        .data
        .iter()
        .zip(&other.data)
        .map(|(a, b)| (*a as f64 - *b as f64).abs())
        .sum::<f64>()
        / one.data.len() as f64;
    assert!(mean_abs > 10.0, "{mean_abs}");
    assert_eq!((one.width, one.height), (346, 260));
}

#[test]
fn cameras_outside_the_room_or_with_bad_poses_see_mid_grey_and_never_panic() {
    let config = RenderConfig {
        texel_m: 0.05,
        ..RenderConfig::default()
    };
    let scene = RoomScene::with_room(room([-3.0, -2.0, 0.0], [3.0, 2.0, 3.0]), &config, 1).unwrap();
    let cam = davis_calibration(CameraRig::Forward, &CameraSimConfig::default());
    let rays = CameraRays::new(&cam, 2).unwrap();
    let uniform = |img: &crate::image::GrayImage| img.data.iter().all(|&v| v == MID_GREY);
    let at = |x: f64, y: f64, z: f64| {
        Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity())
    };
    for p in [
        at(10.0, 0.0, 1.0),
        at(0.0, 0.0, -0.5),
        at(3.0, 0.0, 1.0), // on a wall: not strictly inside
        at(f64::NAN, 0.0, 1.0),
        at(f64::INFINITY, 0.0, 1.0),
        at(1e300, -1e300, 1.0),
    ] {
        assert!(uniform(&render_frame_with(&scene, &rays, &p)), "{p:?}");
    }
    // Poses all over and around the room, every orientation: no panic, and inside the room
    // the image is textured.
    let mut lcg = 99u64;
    let mut next = || {
        lcg = lcg
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (lcg >> 11) as f64 / (1u64 << 53) as f64
    };
    for _ in 0..30 {
        let o = Vector3::new(next() * 8.0 - 4.0, next() * 6.0 - 3.0, next() * 4.0 - 0.5);
        let q = UnitQuaternion::from_euler_angles(next() * TAU, next() * TAU, next() * TAU);
        let img = render_frame_with(&scene, &rays, &Isometry3::from_parts(o.into(), q));
        assert_eq!(uniform(&img), !scene.room.contains(&o), "{o:?}");
    }
    // Calibrations that cannot be lifted are errors, not panics.
    let mut bad = cam.clone();
    bad.fx = 0.0;
    assert!(render_frame(&scene, &bad, &at(0.0, 0.0, 1.0)).is_err());
    let mut huge = cam.clone();
    huge.width_px = u32::MAX;
    assert!(CameraRays::new(&huge, 2).is_err());
    assert!(CameraRays::new(&cam, 0).is_err());
    // A degenerate room or settings are errors too.
    assert!(RoomScene::with_room(room([0.0; 3], [0.0, 1.0, 1.0]), &config, 1).is_err());
    let nan = RenderConfig {
        texel_m: f64::NAN,
        ..RenderConfig::default()
    };
    assert!(RoomScene::with_room(room([0.0; 3], [1.0; 3]), &nan, 1).is_err());
}

#[test]
fn lifted_rays_project_back_to_their_pixels_for_every_lens_model() {
    let davis = davis_calibration(CameraRig::Forward, &CameraSimConfig::default());
    let mut radtan = pinhole(752, 480, 458.654);
    radtan.distortion_model = DistortionModel::Radtan;
    radtan.distortion = [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05];
    radtan.cx = 367.215;
    radtan.cy = 248.375;
    let radtan_project = |c: &CameraCalibration, p: &Vector3<f64>| {
        let (x, y) = (p.x / p.z, p.y / p.z);
        let [k1, k2, p1, p2] = c.distortion;
        let r2 = x * x + y * y;
        let radial = 1.0 + k1 * r2 + k2 * r2 * r2;
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        Vector2::new(c.fx * xd + c.cx, c.fy * yd + c.cy)
    };
    let lens = EquidistantCamera::from_calibration(&davis);
    for (c, project) in [
        (
            &davis,
            &(|_: &CameraCalibration, p: &Vector3<f64>| lens.distort(p.x / p.z, p.y / p.z))
                as &dyn Fn(&CameraCalibration, &Vector3<f64>) -> Vector2<f64>,
        ),
        (&radtan, &radtan_project),
    ] {
        for (u, v) in [
            (0.0, 0.0),
            (c.cx, c.cy),
            (c.width_px as f64 - 1.0, c.height_px as f64 - 1.0),
            (10.5, c.height_px as f64 / 3.0),
        ] {
            let b = lift_pixel(c, u, v).expect("inside the image");
            assert!((b.norm() - 1.0).abs() < 1e-12);
            let back = project(c, &b);
            assert!(
                (back - Vector2::new(u, v)).norm() < 1e-6,
                "{u} {v} {back:?}"
            );
        }
    }
    // The principal point looks along the optical axis.
    let b = lift_pixel(&davis, davis.cx, davis.cy).unwrap();
    assert!((b - Vector3::z()).norm() < 1e-12);
}

/// A camera at the room's centre looking at the wall x = 10 (x right = −y, y down = −z),
/// turned about its own y axis by `angle` (the image moves horizontally).
fn turning_pose(angle: f64) -> Isometry3<f64> {
    let base = pose(
        [5.0, 4.0, 2.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, -1.0],
        [1.0, 0.0, 0.0],
    );
    base * Isometry3::rotation(Vector3::new(0.0, angle, 0.0))
}

/// `sharp` box-filtered along rows over `len` px (64 sub-positions, linear interpolation),
/// on the central columns `c0..c1` of every row.
fn row_box_filter(sharp: &[f32], w: usize, h: usize, len: f64, c0: usize, c1: usize) -> Vec<f64> {
    let at = |row: &[f32], x: f64| {
        let x = x.clamp(0.0, (w - 1) as f64);
        let i = (x.floor() as usize).min(w - 2);
        let f = x - i as f64;
        f64::from(row[i]) * (1.0 - f) + f64::from(row[i + 1]) * f
    };
    let mut out = Vec::new();
    for y in 0..h {
        let row = &sharp[y * w..(y + 1) * w];
        for x in c0..c1 {
            let m = (0..64)
                .map(|k| at(row, x as f64 + ((k as f64 + 0.5) / 64.0 - 0.5) * len))
                .sum::<f64>()
                / 64.0;
            out.push(m);
        }
    }
    out
}

#[test]
fn exposure_zero_is_the_idealised_render_bit_for_bit() {
    let scene = RoomScene::with_room(
        room([0.0, 0.0, 0.0], [10.0, 8.0, 4.0]),
        &RenderConfig::default(),
        3,
    )
    .unwrap();
    let cam = davis_calibration(CameraRig::Forward, &CameraSimConfig::default());
    let rays = CameraRays::new(&cam, 2).unwrap();
    let p = turning_pose(0.3);
    let mut acc = vec![0.0f32; rays.width() * rays.height()];
    let ex = expose_frame(
        &scene,
        &rays,
        &|_| p,
        1.0,
        &ExposureConfig::default(),
        &mut acc,
    );
    assert_eq!(ex.subframes, 1);
    let img = finish_frame(&acc, rays.width(), rays.height()).unwrap();
    assert_eq!(img, render_frame_with(&scene, &rays, &p));
}

/// A camera turning at ω = 2 rad/s about its y axis moves the central image by ω·f px/s; over
/// a 50-ms exposure at f = 80 px that is a streak of 8 px. The blurred frame equals the sharp
/// mid-exposure frame box-filtered along its rows over the streak length: the best-fitting
/// length is within 10 % of 8 px, and lengths 25 % off fit worse. The sub-frame count keeps
/// the instants ≤ 0.5 px apart.
#[test]
fn the_blur_streak_is_the_image_speed_times_the_exposure() {
    let config = waves_only();
    let scene = RoomScene::with_room(room([0.0, 0.0, 0.0], [10.0, 8.0, 4.0]), &config, 7).unwrap();
    let (w, h, f) = (96usize, 64usize, 80.0);
    let cam = pinhole(w as u32, h as u32, f);
    let rays = CameraRays::new(&cam, 2).unwrap();
    let (omega, exposure) = (2.0, 0.05);
    let expected_px = omega * f * exposure;
    let pose_at = |t: f64| turning_pose(omega * t);
    let ex_config = ExposureConfig {
        exposure_s: Some(exposure),
        ..ExposureConfig::default()
    };
    let mut blurred = vec![0.0f32; w * h];
    let ex = expose_frame(&scene, &rays, &pose_at, 0.0, &ex_config, &mut blurred);
    assert!(ex.inside_room && !ex.capped);
    assert!(ex.subframes as f64 >= expected_px / 0.5, "{ex:?}");
    let mut sharp = vec![0.0f32; w * h];
    assert!(accumulate_frame(
        &scene,
        &rays,
        &pose_at(0.0),
        1.0,
        &mut sharp
    ));
    // Central columns: there the image motion of a turn is a horizontal shift (to 1 %).
    let (c0, c1) = (w / 2 - 12, w / 2 + 12);
    let measured: Vec<f64> = (0..h)
        .flat_map(|y| (c0..c1).map(move |x| (y, x)))
        .map(|(y, x)| f64::from(blurred[y * w + x]))
        .collect();
    let misfit = |len: f64| {
        row_box_filter(&sharp, w, h, len, c0, c1)
            .iter()
            .zip(&measured)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
    };
    let candidates: Vec<f64> = (0..=40)
        .map(|k| expected_px * (0.5 + k as f64 * 0.025))
        .collect();
    let best = candidates
        .iter()
        .copied()
        .min_by(|a, b| misfit(*a).total_cmp(&misfit(*b)))
        .unwrap();
    assert!(
        (best / expected_px - 1.0).abs() <= 0.1,
        "best-fitting streak {best:.2} px, expected {expected_px:.2} px"
    );
    assert!(misfit(expected_px) < 0.5 * misfit(0.75 * expected_px));
    assert!(misfit(expected_px) < 0.5 * misfit(1.25 * expected_px));
    // A standing camera needs one instant whatever the exposure.
    let still = |_: f64| turning_pose(0.0);
    let mut acc = vec![0.0f32; w * h];
    assert_eq!(
        expose_frame(&scene, &rays, &still, 0.0, &ex_config, &mut acc).subframes,
        1
    );
}

/// Shot and read noise against their definition: a uniform grey level 100 with a full well of
/// 10 000 e⁻ (3 922 e⁻) and 20 e⁻ read noise has a variance of (3 922 + 400)·(255/10 000)² ≈
/// 2.81 grey levels², within 3 % over 200 000 pixels, and an unchanged mean; the same stream
/// gives the same noise, another stream other noise; the DAVIS346 figures give 55 dB.
#[test]
fn pixel_noise_has_the_configured_shot_and_read_noise() {
    use rand::SeedableRng;
    let noise = PixelNoise {
        full_well_e: 10_000.0,
        read_noise_e: 20.0,
    };
    let mut acc = vec![100.0f32; 200_000];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    add_pixel_noise(&mut acc, &noise, &mut rng);
    let n = acc.len() as f64;
    let mean = acc.iter().map(|&g| f64::from(g)).sum::<f64>() / n;
    let var = acc
        .iter()
        .map(|&g| (f64::from(g) - mean).powi(2))
        .sum::<f64>()
        / n;
    let electrons = 100.0 / 255.0 * noise.full_well_e;
    let want = (electrons + noise.read_noise_e.powi(2)) * (255.0 / noise.full_well_e).powi(2);
    assert!((var / want - 1.0).abs() < 0.03, "variance {var} vs {want}");
    assert!((mean - 100.0).abs() < 0.02, "{mean}");
    let mut again = vec![100.0f32; 1000];
    let mut other = vec![100.0f32; 1000];
    add_pixel_noise(
        &mut again,
        &noise,
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(4),
    );
    add_pixel_noise(
        &mut other,
        &noise,
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(5),
    );
    assert_eq!(&again[..], &acc[..1000]);
    assert_ne!(again, other);
    let d = PixelNoise::davis346();
    assert!((20.0 * (d.full_well_e / d.read_noise_e).log10() - 55.0).abs() < 1e-9);
    // Settings without meaning are refused.
    for bad in [
        ExposureConfig {
            exposure_s: Some(-1.0),
            ..ExposureConfig::default()
        },
        ExposureConfig {
            blur_step_px: 0.0,
            ..ExposureConfig::default()
        },
        ExposureConfig {
            noise: Some(PixelNoise {
                full_well_e: 0.0,
                read_noise_e: 1.0,
            }),
            ..ExposureConfig::default()
        },
    ] {
        assert!(bad.validate().is_err(), "{bad:?}");
    }
}

/// Vignetting `cos^k θ`: 1 on the optical axis, and at a corner of a pinhole camera the thin
/// lens's cos⁴ of the corner ray's angle (within the 2 × 2 rays' averaging); 0 = no fall-off.
#[test]
fn vignetting_gains_follow_cos_to_the_k() {
    let cam = pinhole(65, 49, 40.0);
    let rays = CameraRays::new(&cam, 2).unwrap();
    let g = rays.vignetting_gains(4.0);
    let at = |x: usize, y: usize| f64::from(g[y * 65 + x]);
    // The centre pixel's rays are ±¼ px off the axis: 1 − 4·(0.35/40)²/2 ≈ 0.9998.
    assert!((at(32, 24) - 1.0).abs() < 5e-4, "{}", at(32, 24));
    let r = (32f64.powi(2) + 24f64.powi(2)).sqrt();
    let want = (r / 40.0).atan().cos().powi(4);
    assert!((at(0, 0) - want).abs() < 5e-3, "{} vs {want}", at(0, 0));
    assert!(
        rays.vignetting_gains(0.0)
            .iter()
            .all(|&x| (x - 1.0).abs() < 1e-6)
    );
    let bad = RenderConfig {
        vignetting_exponent: Some(-1.0),
        ..RenderConfig::default()
    };
    assert!(bad.validate().is_err());
}
