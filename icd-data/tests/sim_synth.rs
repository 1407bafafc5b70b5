//! `synth` end to end: files, labels, determinism, errors; camera tracks against the ground
//! truth poses (epipolar geometry), blackouts and motion blur.

use icd_data::formats::SIMULATED_BANNER;
use icd_data::sim::camera::EquidistantCamera;
use icd_data::sim::racing::sequence_spec;
use icd_data::sim::synth::{
    Sensors, SimConfig, SimRun, SynthOptions, TrajectorySource, simulate_builtin, synthesize,
};
use icd_data::{CameraFrame, interpolate_pose};
use nalgebra::{Isometry3, Vector3};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::fs;
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("icd-sim-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&d);
    d
}

fn opts(seqs: &[&str], seed: u64, jobs: usize) -> SynthOptions {
    SynthOptions {
        source: TrajectorySource::Builtin,
        seed,
        ideal: false,
        config: SimConfig::default(),
        sequences: Some(seqs.iter().map(|s| s.to_string()).collect()),
        jobs,
        progress: false,
    }
}

fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut m = BTreeMap::new();
    for seq in fs::read_dir(dir).unwrap() {
        let seq = seq.unwrap().path();
        if seq.is_dir() {
            for f in fs::read_dir(&seq).unwrap() {
                let f = f.unwrap().path();
                let key = format!(
                    "{}/{}",
                    seq.file_name().unwrap().to_string_lossy(),
                    f.file_name().unwrap().to_string_lossy()
                );
                m.insert(key, fs::read(&f).unwrap());
            }
        }
    }
    m
}

#[test]
fn synth_writes_labelled_complete_and_deterministic_sequences() {
    let seqs = ["indoor_forward_5", "outdoor_45_1"];
    let (a, b, c) = (tmp("det-a"), tmp("det-b"), tmp("det-c"));
    let sa = synthesize(&a, &opts(&seqs, 7, 2)).unwrap();
    synthesize(&b, &opts(&seqs, 7, 1)).unwrap();
    synthesize(&c, &opts(&seqs, 8, 2)).unwrap();
    // A subset is not the paper's dataset: no normalisation file, and the summary says why.
    assert!(sa.normalization.is_err() && !a.join("normalization.json").exists());

    let (fa, fb, fc) = (files(&a), files(&b), files(&c));
    assert_eq!(fa.len(), 14, "{:?}", fa.keys().collect::<Vec<_>>());
    assert!(
        fa == fb,
        "same seed, different thread count must give byte-identical files"
    );
    assert_ne!(
        fa["indoor_forward_5/imu.txt"],
        fc["indoor_forward_5/imu.txt"]
    );
    assert_ne!(
        fa["indoor_forward_5/features.txt"],
        fc["indoor_forward_5/features.txt"]
    );

    for (name, bytes) in &fa {
        let text = std::str::from_utf8(bytes).unwrap();
        if name.ends_with(".txt") {
            assert!(
                text.starts_with(SIMULATED_BANNER),
                "{name} lacks the banner"
            );
        }
        if name.ends_with("sim.json") {
            let v: serde_json::Value = serde_json::from_str(text).unwrap();
            assert_eq!(v["simulated"], true);
            assert_eq!(v["seed"], 7);
            assert!(v["parameter_sources"].as_object().unwrap().len() > 10);
        }
    }
    // Exact spans: IMU at t0 + k/1000 through t0 + duration, ground truth at 500 Hz.
    let ds = icd_data::dataset::load_dataset(&a).unwrap();
    for name in seqs {
        let spec = sequence_spec(name).unwrap();
        let s = ds.get(name).unwrap();
        assert!(s.source.simulated);
        assert_eq!(s.imu.len(), (spec.duration_s * 1000.0).round() as usize + 1);
        assert_eq!(
            s.groundtruth.len(),
            (spec.duration_s * 500.0).round() as usize + 1
        );
        let (t0, t1) = s.overlap_s().unwrap();
        assert!((t1 - t0 - spec.duration_s).abs() < 1e-6);
        let frames = s.frames.as_ref().unwrap();
        assert_eq!(frames.len(), (spec.duration_s * 30.0).floor() as usize + 1);
        for f in frames {
            assert!(f.features.len() <= 150);
            let ids: HashSet<u64> = f.features.iter().map(|o| o.id).collect();
            assert_eq!(ids.len(), f.features.len());
        }
        let mean =
            frames.iter().map(|f| f.features.len()).sum::<usize>() as f64 / frames.len() as f64;
        assert!(mean > 50.0, "{name}: {mean} features per frame");
        let calib = s.camera.as_ref().unwrap();
        assert_eq!((calib.width_px, calib.height_px), (346, 260));
    }
    let state = fs::read_to_string(a.join("indoor_forward_5/groundtruth_state.txt")).unwrap();
    assert!(
        state
            .lines()
            .any(|l| l == "# timestamp vx vy vz bax bay baz bgx bgy bgz")
    );
    for d in [a, b, c] {
        fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn bad_inputs_fail_with_clear_errors_and_leave_nothing_behind() {
    // Missing trajectory directory.
    let out = tmp("bad-out");
    let mut o = opts(&["indoor_forward_5"], 1, 2);
    o.source = TrajectorySource::GroundTruthDir(PathBuf::from("/nonexistent/gt"));
    o.sequences = None;
    let e = synthesize(&out, &o).unwrap_err().to_string();
    assert!(e.contains("/nonexistent/gt"), "{e}");
    assert!(!out.exists());

    // A ground-truth directory with one corrupt file: nothing is written for any sequence.
    let gt = tmp("bad-gt");
    for (name, body) in [
        ("seq_ok", "# timestamp tx ty tz qx qy qz qw\n"),
        (
            "seq_bad",
            "# timestamp tx ty tz qx qy qz qw\n0.0 1 2 3 0 0 0 1\n0.002 1 2 x 0 0 0 1\n",
        ),
    ] {
        let mut text = body.to_string();
        if name == "seq_ok" {
            for k in 0..2000 {
                let t = k as f64 * 0.002;
                text.push_str(&format!("{t:.6} {:.6} 0.0 1.0 0 0 0 1\n", t.sin()));
            }
        }
        fs::create_dir_all(gt.join(name)).unwrap();
        fs::write(gt.join(name).join("groundtruth.txt"), text).unwrap();
    }
    o.source = TrajectorySource::GroundTruthDir(gt.clone());
    let e = synthesize(&out, &o).unwrap_err().to_string();
    assert!(
        e.contains("seq_bad") && e.contains(":3"),
        "error must name file and line: {e}"
    );
    assert!(!out.exists() || fs::read_dir(&out).unwrap().next().is_none());

    // A ground-truth file whose timestamps span 1e9 s: a clear error naming the file instead
    // of a spline with 5e10 knot intervals (allocation failure).
    let span = tmp("bad-span");
    let mut text = "# timestamp tx ty tz qx qy qz qw\n".to_string();
    for k in 0..8 {
        text.push_str(&format!(
            "{:.6} {k}.0 0.0 1.0 0 0 0 1\n",
            1e9 * k as f64 / 7.0
        ));
    }
    fs::create_dir_all(span.join("seq_span")).unwrap();
    fs::write(span.join("seq_span/groundtruth.txt"), text).unwrap();
    o.source = TrajectorySource::GroundTruthDir(span.clone());
    let e = synthesize(&out, &o).unwrap_err().to_string();
    assert!(
        e.contains("seq_span/groundtruth.txt") && e.contains("more than the limit"),
        "error must name the file and the bound: {e}"
    );
    assert!(!out.exists() || fs::read_dir(&out).unwrap().next().is_none());
    fs::remove_dir_all(&span).unwrap();

    // Output path is a regular file.
    let file = tmp("bad-file");
    fs::write(&file, "x").unwrap();
    let e = synthesize(&file, &opts(&["indoor_forward_5"], 1, 1))
        .unwrap_err()
        .to_string();
    assert!(e.contains(&*file.to_string_lossy()), "{e}");

    // A real (non-simulated) sequence directory is never overwritten.
    let real = tmp("bad-real");
    fs::create_dir_all(real.join("indoor_forward_5")).unwrap();
    fs::write(real.join("indoor_forward_5/imu.txt"), "real").unwrap();
    let e = synthesize(&real, &opts(&["indoor_forward_5"], 1, 1))
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a simulated sequence"), "{e}");
    assert_eq!(
        fs::read_to_string(real.join("indoor_forward_5/imu.txt")).unwrap(),
        "real"
    );

    // Unknown built-in name.
    assert!(synthesize(&out, &opts(&["indoor_forward_99"], 1, 1)).is_err());

    // The command line exits non-zero with a message instead of panicking.
    let bin = env!("CARGO_BIN_EXE_icd-data");
    let r = std::process::Command::new(bin)
        .args(["synth", "--out"])
        .arg(&file)
        .args(["--sequences", "indoor_forward_5"])
        .output()
        .unwrap();
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("error"));
    let r = std::process::Command::new(bin)
        .args(["synth", "--out"])
        .arg(&out)
        .args(["--trajectories", "/nonexistent/gt"])
        .output()
        .unwrap();
    assert!(!r.status.success() && String::from_utf8_lossy(&r.stderr).contains("/nonexistent/gt"));
    let r = std::process::Command::new(bin)
        .args(["synth", "--out"])
        .arg(&out)
        .args(["--blackout", "5:2"])
        .output()
        .unwrap();
    assert!(!r.status.success());
    // The whole cause chain is printed (typed library error, anyhow only in the binary), and
    // bad input exits with 2.
    let r = std::process::Command::new(bin)
        .args(["synth", "--out"])
        .arg(&out)
        .args(["--blackout", "x:2"])
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(2));
    assert_eq!(
        String::from_utf8_lossy(&r.stderr),
        "error: --blackout \"x:2\": bad start: invalid float literal\n"
    );
    let r = std::process::Command::new(bin)
        .args(["synth", "--out"])
        .arg(&file)
        .args(["--sequences", "indoor_forward_5"])
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.starts_with(&format!(
            "error: synth into {}: {}: ",
            file.display(),
            file.display()
        )),
        "{err}"
    );

    for d in [gt, real] {
        fs::remove_dir_all(d).unwrap();
    }
    let _ = fs::remove_dir_all(&out);
    fs::remove_file(file).unwrap();
}

/// Observations of each track id: (frame index, x, y).
fn tracks(frames: &[CameraFrame]) -> HashMap<u64, Vec<(usize, f64, f64)>> {
    let mut m: HashMap<u64, Vec<(usize, f64, f64)>> = HashMap::new();
    for (i, f) in frames.iter().enumerate() {
        for o in &f.features {
            m.entry(o.id).or_default().push((i, o.x, o.y));
        }
    }
    m
}

#[test]
fn ideal_feature_tracks_obey_epipolar_geometry_of_the_groundtruth_poses() {
    // The last case has Kalibr's Davis clock offset: a frame stamped t_cam was taken at IMU
    // time t_cam + timeshift_cam_imu (calibration.json carries the value).
    let cases = [
        ("indoor_forward_6", 0.0),
        ("indoor_45_9", 0.0),
        ("outdoor_forward_5", 0.0),
        ("indoor_forward_3", 0.0055),
    ];
    for (name, shift) in cases {
        let mut cfg = SimConfig::default().into_ideal();
        cfg.camera.time_offset_s = shift;
        let seq = simulate_builtin(
            sequence_spec(name).unwrap(),
            &SimRun {
                seed: 3,
                config: &cfg,
                sensors: Sensors::Ideal,
            },
        )
        .unwrap();
        assert_eq!(seq.camera.timeshift_cam_imu_s, shift);
        let cam = EquidistantCamera::from_calibration(&seq.camera);
        let t_bc: Isometry3<f64> = seq.camera.imu_from_cam();
        let cam_pose = |t: f64| {
            interpolate_pose(&seq.groundtruth, t + shift)
                .unwrap()
                .isometry()
                * t_bc
        };
        let mut checked = 0;
        let mut worst = 0.0f64;
        for (i, f) in seq.frames.iter().enumerate().skip(2).take(300) {
            let prev = &seq.frames[i - 1];
            let by_id: HashMap<u64, _> = prev.features.iter().map(|o| (o.id, o)).collect();
            let rel = cam_pose(f.t_s).inverse() * cam_pose(prev.t_s); // T_c2_c1
            let (r, t) = (rel.rotation, rel.translation.vector);
            if t.norm() < 1e-3 {
                continue;
            }
            let tn = t.normalize();
            for o in &f.features {
                // Pixel and normalised coordinates describe the same ray.
                let px = cam.distort(o.x, o.y);
                assert!((px.x - o.u_px).abs() < 1e-6 && (px.y - o.v_px).abs() < 1e-6);
                if let Some(p) = by_id.get(&o.id) {
                    let b1 = r * Vector3::new(p.x, p.y, 1.0).normalize();
                    let b2 = Vector3::new(o.x, o.y, 1.0).normalize();
                    // Coplanarity of b2, R b1 and t (angle units).
                    let e = b2.dot(&tn.cross(&b1)).abs();
                    worst = worst.max(e);
                    checked += 1;
                    // Velocity from the previous frame of the same id.
                    let vx = (o.x - p.x) / (f.t_s - prev.t_s);
                    assert!((vx - o.vx_per_s).abs() < 1e-9 * (1.0 + vx.abs()));
                }
            }
        }
        eprintln!("{name}: {checked} track pairs, worst epipolar residual {worst:.2e}");
        assert!(checked > 1000, "{name}: {checked}");
        // Ground truth is interpolated linearly between 500-Hz samples: ~1e-5 m of error.
        assert!(worst < 2e-4, "{name}: epipolar residual {worst}");
    }
}

#[test]
fn blackouts_empty_frames_and_end_every_track() {
    let mut cfg = SimConfig::default();
    cfg.camera.blackouts_s = vec![(4.0, 7.5)];
    let seq = simulate_builtin(
        sequence_spec("indoor_forward_9").unwrap(),
        &SimRun {
            seed: 1,
            config: &cfg,
            sensors: Sensors::Modelled,
        },
    )
    .unwrap();
    let t0 = seq.imu[0].t_s;
    let mut max_before = 0;
    let mut min_after = u64::MAX;
    let mut blackout_frames = 0;
    for f in &seq.frames {
        let rel = f.t_s - t0;
        if (4.0..7.5).contains(&rel) {
            assert!(f.features.is_empty());
            blackout_frames += 1;
        } else if rel < 4.0 {
            max_before = max_before.max(f.features.iter().map(|o| o.id).max().unwrap_or(0));
        } else {
            assert!(
                !f.features.is_empty() || rel > 7.6,
                "tracking resumes after the blackout"
            );
            min_after = min_after.min(f.features.iter().map(|o| o.id).min().unwrap_or(u64::MAX));
        }
    }
    assert_eq!(blackout_frames, 105); // 3.5 s at 30 Hz
    assert!(min_after > max_before, "no track survives a blackout");
    assert_eq!(seq.meta.camera_stats.blackout_frames, 105);
}

#[test]
fn motion_blur_shortens_tracks_and_outliers_appear_at_their_rate() {
    let spec = sequence_spec("indoor_forward_7").unwrap();
    let mean_track = |exposure: f64| {
        let mut cfg = SimConfig::default();
        cfg.camera.exposure_indoor_s = exposure;
        let seq = simulate_builtin(
            spec,
            &SimRun {
                seed: 2,
                config: &cfg,
                sensors: Sensors::Modelled,
            },
        )
        .unwrap();
        let t = tracks(&seq.frames);
        (
            t.values().map(|v| v.len()).sum::<usize>() as f64 / t.len() as f64,
            seq,
        )
    };
    let (short_exp, seq) = mean_track(0.002);
    let (long_exp, _) = mean_track(0.02);
    eprintln!("mean track length: exposure 2 ms {short_exp:.1} frames, 20 ms {long_exp:.1} frames");
    assert!(
        long_exp < 0.7 * short_exp,
        "blur must shorten tracks: {long_exp} vs {short_exp}"
    );
    let st = seq.meta.camera_stats;
    let rate = st.outliers as f64 / st.observations as f64;
    assert!((rate - 0.01).abs() < 0.002, "outlier rate {rate}");
}

#[test]
fn cli_ideal_and_config_file_reach_the_output() {
    let out = tmp("cli");
    let cfg = tmp("cli-cfg.toml");
    fs::write(
        &cfg,
        "[camera]\nrate_hz = 20.0\nblackouts_s = [[1.0, 2.0]]\n[imu]\nrate_hz = 1000.0\n",
    )
    .unwrap();
    let bin = env!("CARGO_BIN_EXE_icd-data");
    let r = std::process::Command::new(bin)
        .args([
            "synth",
            "--ideal",
            "--seed",
            "5",
            "--sequences",
            "indoor_forward_5",
            "--out",
        ])
        .arg(&out)
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let meta: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(out.join("indoor_forward_5/sim.json")).unwrap())
            .unwrap();
    assert_eq!(meta["ideal"], true);
    assert_eq!(meta["seed"], 5);
    assert_eq!(
        meta["config"]["imu"]["accel_noise_density_m_s2_sqrt_hz"],
        0.0
    );
    assert_eq!(meta["config"]["camera"]["rate_hz"], 20.0);
    assert_eq!(meta["config"]["camera"]["pixel_noise_px"], 0.0);
    let s = icd_data::dataset::load_sequence(&out.join("indoor_forward_5")).unwrap();
    let frames = s.frames.unwrap();
    assert_eq!(frames.len(), (19.298f64 * 20.0).floor() as usize + 1);
    assert!(
        frames[20..40].iter().all(|f| f.features.is_empty()) && !frames[41].features.is_empty()
    );
    // An unknown key is an error, not silently ignored.
    fs::write(&cfg, "[camera]\nrate = 20.0\n").unwrap();
    let r = std::process::Command::new(bin)
        .args(["synth", "--out"])
        .arg(&out)
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(!r.status.success() && String::from_utf8_lossy(&r.stderr).contains("rate"));
    fs::remove_dir_all(out).unwrap();
    fs::remove_file(cfg).unwrap();
}

#[test]
fn degradation_scales_every_imu_error_linearly() {
    let spec = sequence_spec("indoor_forward_5").unwrap();
    let run = |k: f64| {
        let cfg = SimConfig::default().with_degradation(k).unwrap();
        simulate_builtin(
            spec,
            &SimRun {
                seed: 4,
                config: &cfg,
                sensors: Sensors::Modelled,
            },
        )
        .unwrap()
    };
    let (s0, s1, s2) = (run(0.0), run(1.0), run(2.0));
    assert_eq!(s2.meta.config.degradation_applied, 2.0);
    // Same random draws, scaled: (m2 − m0) = 2 (m1 − m0) up to the 16-bit quantisation.
    let lsb_a = s1.meta.config.imu.accel_lsb_m_s2;
    let lsb_g = s1.meta.config.imu.gyro_lsb_rad_s;
    let mut dev = 0.0f64;
    for ((a, b), c) in s0.imu.iter().zip(&s1.imu).zip(&s2.imu) {
        let ea = (c.acc_m_s2 - a.acc_m_s2) - (b.acc_m_s2 - a.acc_m_s2) * 2.0;
        let eg = (c.gyro_rad_s - a.gyro_rad_s) - (b.gyro_rad_s - a.gyro_rad_s) * 2.0;
        assert!(ea.amax() <= 3.0 * lsb_a + 1e-12 && eg.amax() <= 3.0 * lsb_g + 1e-12);
        dev = dev.max((b.acc_m_s2 - a.acc_m_s2).amax());
    }
    assert!(dev > 1.0, "the default model must differ from k = 0: {dev}");
    assert!(SimConfig::default().with_degradation(-1.0).is_err());
}

#[test]
fn synth_from_real_groundtruth_keeps_the_real_time_span() {
    let Some(data) = icd_data::dataset::shared_data_dir() else {
        eprintln!("SKIPPED: ../shared/data not present (set ICD_SHARED_DATA)");
        return;
    };
    let gt_dir = data.join("uzh-fpv-gt");
    let out = tmp("realgt");
    let mut o = opts(&["indoor_45_9", "outdoor_forward_5"], 1, 2);
    o.source = TrajectorySource::GroundTruthDir(gt_dir.clone());
    synthesize(&out, &o).unwrap();
    for name in ["indoor_45_9", "outdoor_forward_5"] {
        let real = icd_data::dataset::read_groundtruth(&gt_dir.join(name).join("groundtruth.txt"))
            .unwrap();
        let s = icd_data::dataset::load_sequence(&out.join(name)).unwrap();
        assert!(s.source.simulated);
        let (t0, t1) = (real[0].t_s, real.last().unwrap().t_s);
        assert!((s.imu[0].t_s - t0).abs() < 1e-6 && (s.imu.last().unwrap().t_s - t1).abs() < 1e-6);
        assert!((s.groundtruth[0].t_s - t0).abs() < 1e-6);
        assert!((s.groundtruth.last().unwrap().t_s - t1).abs() < 1e-6);
        assert_eq!(s.groundtruth.len(), real.len());
        // The written ground truth is the fitted spline: within 1 cm of the real poses.
        for (a, b) in s.groundtruth.iter().zip(&real).step_by(97) {
            assert!((a.position_m - b.position_m).norm() < 0.01);
            assert!(a.orientation.angle_to(&b.orientation).to_degrees() < 0.5);
        }
        let meta: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(out.join(name).join("sim.json")).unwrap())
                .unwrap();
        assert_eq!(meta["trajectory"]["kind"], "ground_truth_spline");
        assert!(
            meta["trajectory"]["file"]
                .as_str()
                .unwrap()
                .ends_with("groundtruth.txt")
        );
        let expect_rig = if name.contains("_45") {
            "down45"
        } else {
            "forward"
        };
        assert_eq!(meta["camera_rig"], expect_rig);
    }
    fs::remove_dir_all(out).unwrap();
}
