//! `render` end to end (SIMULATED): a short simulated sequence gets one PNG per frame, its
//! `images.txt` names them, and it loads with both its feature tracks and its image stream;
//! each image is the frame rendered at the ground-truth pose of `t_cam + timeshift`.

use icd_data::dataset::load_sequence;
use icd_data::formats::SIMULATED_BANNER;
use icd_data::image::{png_dimensions, read_png_gray};
use icd_data::sim::render::{
    CameraRays, RENDER_JSON, RenderConfig, render_frame_with, render_sequence_images,
    scene_for_sequence,
};
use icd_data::sim::synth::{Sensors, SimConfig, SimRun, simulate_from_poses, write_sequence};
use icd_data::{PoseSample, interpolate_pose};
use nalgebra::{UnitQuaternion, Vector3};
use std::fs;
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("icd-render-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&d);
    d
}

/// A 2-s arc of a circle at 2.4 m/s, heading along the motion, at 500 Hz.
fn arc_poses() -> Vec<PoseSample> {
    (0..=1000)
        .map(|k| {
            let t = k as f64 / 500.0;
            let phi = 1.2 * t;
            PoseSample {
                t_s: 50.0 + t,
                position_m: Vector3::new(2.0 * phi.cos(), 2.0 * phi.sin(), 1.5 + 0.2 * t),
                orientation: UnitQuaternion::from_euler_angles(
                    0.1 * phi.sin(),
                    0.05,
                    phi + std::f64::consts::FRAC_PI_2,
                ),
            }
        })
        .collect()
}

/// Writes a short simulated sequence (spline through [`arc_poses`]) into `root/name`.
fn short_sequence(root: &Path, name: &str, time_offset_s: f64) -> PathBuf {
    let mut config = SimConfig::default();
    config.camera.time_offset_s = time_offset_s;
    let run = SimRun {
        seed: 4,
        config: &config,
        sensors: Sensors::Modelled,
    };
    let seq = simulate_from_poses(name, &arc_poses(), Path::new("arc"), &run).unwrap();
    let dir = root.join(name);
    write_sequence(&dir, &seq).unwrap();
    dir
}

#[test]
fn a_rendered_sequence_loads_with_its_tracks_and_one_image_per_frame() {
    let root = tmp("e2e");
    let shift = 0.004;
    let dir = short_sequence(&root, "indoor_forward_arc", shift);
    let before = load_sequence(&dir).unwrap();
    assert!(
        before.images.is_none(),
        "placeholders only before rendering"
    );
    let frames_before = before.frames.clone().unwrap();

    // The idealised render (one instant, no noise): each image is then one exact frame.
    let mut config = RenderConfig::default();
    config.exposure.exposure_s = Some(0.0);
    config.exposure.noise = None;
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let started = std::time::Instant::now();
    let summary = render_sequence_images(&dir, &config, 2, &|done, total| {
        assert!(done <= total);
        calls.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    })
    .unwrap();
    eprintln!(
        "{} frames in {:.2} s ({:.1} ms render + {:.1} ms write per frame, one core)",
        summary.frames,
        started.elapsed().as_secs_f64(),
        summary.render_ms_per_frame,
        summary.write_ms_per_frame
    );
    assert_eq!(summary.frames, frames_before.len());
    assert_eq!(calls.into_inner(), summary.frames);
    assert_eq!(
        (
            summary.frames_outside_groundtruth,
            summary.frames_outside_room
        ),
        (0, 0)
    );

    let seq = load_sequence(&dir).unwrap();
    // The tracks are still there, unchanged, and the images beside them.
    assert_eq!(seq.frames.as_ref().unwrap(), &frames_before);
    let images = seq
        .images
        .as_ref()
        .expect("rendered images load as a stream");
    let cam = seq.camera.clone().unwrap();
    assert_eq!(images.cam0.calibration, cam);
    assert!(images.cam1.is_none());
    assert_eq!(images.cam0.frames.len(), frames_before.len());
    for (e, f) in images.cam0.frames.iter().zip(&frames_before) {
        assert_eq!(e.t_s, f.t_s);
        assert!(e.path.is_file(), "{}", e.path.display());
        assert_eq!(
            png_dimensions(&e.path).unwrap(),
            (cam.width_px as usize, cam.height_px as usize)
        );
    }
    assert!(seq.source.simulated);

    // Labelled: images.txt still says SIMULATED and that the images are rendered.
    let list = fs::read_to_string(dir.join("images.txt")).unwrap();
    let mut lines = list.lines();
    assert_eq!(lines.next(), Some(SIMULATED_BANNER));
    assert!(list.contains("images rendered") && list.contains("no motion blur"));
    assert!(list.contains("no noise"));
    assert!(!list.contains("no image files exist"));
    let record: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(dir.join(RENDER_JSON)).unwrap()).unwrap();
    assert_eq!(record["simulated"], serde_json::Value::Bool(true));
    assert_eq!(record["frames"].as_u64(), Some(summary.frames as u64));

    // Each image is the scene seen from T_world_imu(t_cam + timeshift) T_imu_cam.
    let built = scene_for_sequence(&dir, &config).unwrap();
    assert_eq!(built.texture_seed, summary.texture_seed);
    let scene = built.scene;
    let rays = CameraRays::new(&cam, config.supersampling).unwrap();
    assert_eq!(cam.timeshift_cam_imu_s, shift);
    for k in [
        0,
        images.cam0.frames.len() / 2,
        images.cam0.frames.len() - 1,
    ] {
        let e = &images.cam0.frames[k];
        let t = (e.t_s + shift).clamp(seq.groundtruth[0].t_s, seq.groundtruth.last().unwrap().t_s);
        let pose = interpolate_pose(&seq.groundtruth, t).unwrap();
        let expected = render_frame_with(&scene, &rays, &(pose.isometry() * cam.imu_from_cam()));
        let got = read_png_gray(&e.path).unwrap();
        assert_eq!(got.bit_depth, 8);
        assert!(got.image == expected, "frame {k}");
        // A different instant gives a different image: the camera moves.
        if k > 0 {
            let previous = read_png_gray(&images.cam0.frames[k - 1].path).unwrap();
            assert!(previous.image != got.image);
        }
    }
    let _ = fs::remove_dir_all(&root);
}

#[test]
fn rendering_is_deterministic_across_threads_and_refuses_real_directories() {
    let root = tmp("det");
    let a = short_sequence(&root.join("a"), "indoor_forward_arc", 0.0);
    let b = short_sequence(&root.join("b"), "indoor_forward_arc", 0.0);
    let config = RenderConfig::default();
    render_sequence_images(&a, &config, 2, &|_, _| {}).unwrap();
    render_sequence_images(&b, &config, 1, &|_, _| {}).unwrap();
    let read_all = |d: &Path| -> Vec<(String, Vec<u8>)> {
        let mut v: Vec<_> = fs::read_dir(d.join("img"))
            .unwrap()
            .map(|e| {
                let p = e.unwrap().path();
                (
                    p.file_name().unwrap().to_string_lossy().into_owned(),
                    fs::read(&p).unwrap(),
                )
            })
            .collect();
        v.sort();
        v.push(("images.txt".into(), fs::read(d.join("images.txt")).unwrap()));
        v.push((RENDER_JSON.into(), fs::read(d.join(RENDER_JSON)).unwrap()));
        v
    };
    let (fa, fb) = (read_all(&a), read_all(&b));
    // By default the exposure is the simulator's (8 ms indoors, with its source) and the
    // DAVIS346's pixel noise is on.
    let record: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(a.join(RENDER_JSON)).unwrap()).unwrap();
    assert_eq!(record["exposure_s"].as_f64(), Some(0.008));
    let source = record["exposure_source"].as_str().unwrap();
    assert!(source.contains("exposure_indoor_s"), "{source}");
    let list = fs::read_to_string(a.join("images.txt")).unwrap();
    assert!(list.contains("8.0-ms exposure") && list.contains("shot and read noise"));
    assert!(fa.len() > 50);
    assert!(
        fa == fb,
        "same seed, different thread count: identical files"
    );
    // Rendering again (e.g. with another seed) rewrites the same names.
    let other = RenderConfig {
        seed: 77,
        ..RenderConfig::default()
    };
    render_sequence_images(&b, &other, 2, &|_, _| {}).unwrap();
    let fc = read_all(&b);
    assert_eq!(fc.len(), fa.len());
    assert_ne!(fa[0].1, fc[0].1, "another seed, another texture");
    assert_eq!(
        load_sequence(&b).unwrap().images.unwrap().cam0.frames.len(),
        fa.len() - 2
    );

    // Not simulated (no sim.json, or "simulated": false): refused, nothing written.
    fs::remove_file(a.join("sim.json")).unwrap();
    let e = render_sequence_images(&a, &config, 1, &|_, _| {}).unwrap_err();
    assert!(e.to_string().contains("not a simulated sequence"), "{e}");
    fs::write(a.join("sim.json"), r#"{"simulated": false}"#).unwrap();
    let e = render_sequence_images(&a, &config, 1, &|_, _| {}).unwrap_err();
    assert!(e.to_string().contains("refusing"), "{e}");
    let bad = RenderConfig {
        supersampling: 0,
        ..RenderConfig::default()
    };
    assert!(render_sequence_images(&b, &bad, 1, &|_, _| {}).is_err());
    let _ = fs::remove_dir_all(&root);
}
