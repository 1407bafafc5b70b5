//! `NetworkVelocitySource` against the predictor itself: for a random exported network on the
//! analytic sequence, every measurement the runner asks for equals, bit for bit, what a
//! separately loaded `IcdNetPredictor::predict_one` gives on `window_ending_at` for the same
//! time; measurements come at 10 Hz and only inside the active interval. Plus the load / rate
//! errors.

mod common;

use icd_data::windows::window_ending_at;
use icd_model::{IcdNetPredictor, VarianceCalibration};
use icd_slam::SlamError;
use icd_slam::measurement::{DisplacementMeasurement, MeasurementFrame, VelocityMeasurementSource};
use icd_slam::network::{NetworkVelocitySource, NnVariance};
use icd_slam::runner::{Mode, RunConfig, deterministic, run_sequence};
use icd_slam::synthetic::{SimulatedImu, analytic_sequence};
use nalgebra::{UnitQuaternion, Vector3};

/// Records every query the runner makes and what the source answered.
struct Recorder<'s, 'a> {
    inner: &'s mut NetworkVelocitySource<'a>,
    log: Vec<(f64, Option<DisplacementMeasurement>)>,
    active: Option<(f64, f64)>,
}

impl VelocityMeasurementSource for Recorder<'_, '_> {
    fn measurement(&mut self, t_end: f64) -> Option<DisplacementMeasurement> {
        let m = self.inner.measurement(t_end);
        self.log.push((t_end, m));
        m
    }
    fn set_active_interval(&mut self, active: (f64, f64)) {
        self.active = Some(active);
        self.inner.set_active_interval(active);
    }
}

fn temp_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("icd-slam-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// What one run through the runner asked for and got.
struct Run {
    log: Vec<(f64, Option<DisplacementMeasurement>)>,
    active: (f64, f64),
    nn_measurements: usize,
    nn_active_s: Option<(f64, f64)>,
    errors: usize,
    /// Forward passes and windows predicted during the run.
    batches: usize,
    windows_predicted: usize,
    /// The source's answer at an off-schedule time (computed on demand after the run).
    off_schedule: Option<DisplacementMeasurement>,
}

fn run_icd(root: &std::path::Path, seq: &icd_data::Sequence, chunk: usize) -> Run {
    let mut source = NetworkVelocitySource::from_dir(root, seq, 10.0).unwrap();
    source.chunk = chunk;
    let mut cfg = deterministic(RunConfig::new(Mode::Icd));
    cfg.nn_active_fraction = 0.6667;
    let mut rec = Recorder {
        inner: &mut source,
        log: Vec::new(),
        active: None,
    };
    let out = run_sequence(seq, &cfg, Some(&mut rec)).unwrap();
    let (log, active) = (
        rec.log,
        rec.active
            .expect("the runner announces the active interval"),
    );
    let (batches, windows_predicted) = (source.batches, source.windows_predicted);
    // Direct queries: outside the active interval, or before a full window exists: nothing.
    assert!(source.measurement(active.1 + 0.05).is_none());
    source.set_active_interval((f64::NEG_INFINITY, f64::INFINITY));
    assert!(source.measurement(0.5).is_none());
    let off_schedule = source.measurement(4.53);
    Run {
        log,
        active,
        nn_measurements: out.summary.nn_measurements,
        nn_active_s: out.summary.nn_active_s,
        batches,
        windows_predicted,
        errors: source.errors.len(),
        off_schedule,
    }
}

/// The measurement `m` is the prediction `p` bit for bit (displacement and variance); `what`
/// prefixes the failure message.
fn assert_measures_exactly(what: &str, m: &DisplacementMeasurement, p: &icd_model::Prediction) {
    assert_eq!(
        m.displacement_m.as_slice(),
        p.displacement_m.as_slice(),
        "{what}displacement at t = {}",
        m.t_end
    );
    assert_eq!(
        m.variance_m2.as_slice(),
        p.variance_m2.as_slice(),
        "{what}variance at t = {}",
        m.t_end
    );
}

/// Equal up to f32 rounding of a re-associated sum: the displacement is Σ v_i·Δt over 500
/// steps with cancellation, so besides 1e-5 relative allow 1 µm absolute (measured: ~3e-8 m),
/// negligible against any predicted σ.
fn close(a: &[f64], b: &[f64]) -> bool {
    a.iter()
        .zip(b)
        .all(|(x, y)| (x - y).abs() <= 1e-6 + 1e-5 * y.abs())
}

/// The same measurements with one window per forward pass (`chunk = 1`: bitwise
/// `predict_one`) and batched (`chunk = 64`, the default: one forward pass here). A batched
/// matrix product may round differently from a single-row one (flex's GEMM blocks by batch
/// size; measured ~2e-7 relative), so the batched source is checked bitwise against `predict`
/// over the same windows, and against `predict_one` to f32 rounding.
#[test]
fn network_source_returns_the_predictors_outputs_at_10_hz_inside_the_active_interval() {
    let root = temp_dir("network");
    common::export_random_model(&root, 1000, 1000.0, 3);
    let seq = analytic_sequence(6.0, SimulatedImu::NoiseFree, 0.0, 4);
    // Independent truth: a second predictor loaded from the same directory.
    let reference = IcdNetPredictor::load(&root).unwrap();
    let single = run_icd(&root, &seq, 1);
    let batched = run_icd(&root, &seq, 64);

    let (t0, t1) = (seq.imu[0].t_s, seq.imu.last().unwrap().t_s);
    for run in [&single, &batched] {
        let active = run.active;
        assert_eq!(active, (t0, t0 + 0.6667 * (t1 - t0)));
        assert_eq!(run.nn_active_s, Some(active));
        // The runner starts asking after the Procrustes frames (~0.6 s); a full 1-s window
        // exists from t = 1 s (the IMU starts at 0), so earlier queries, at every frame, get
        // nothing.
        for (t, m) in &run.log {
            assert!(
                *t >= active.0 && *t <= active.1,
                "query at t = {t} outside {active:?}"
            );
            assert_eq!(m.is_some(), *t >= 1.0, "t = {t}");
        }
        let got: Vec<DisplacementMeasurement> = run.log.iter().filter_map(|(_, m)| *m).collect();
        assert_eq!(run.nn_measurements, got.len());
        assert_eq!(got[0].t_end, 1.0);
        // Every 0.1 s from 1 s until the active interval ends (~4.0 s): every 10-Hz slot.
        let slots = ((active.1 - 1.0) / 0.1 + 1e-6).floor() as usize + 1;
        assert!(slots >= 30, "{active:?}");
        assert_eq!(got.len(), slots);
        for (k, m) in got.iter().enumerate() {
            assert_eq!(m.window_s, 1.0);
            if k > 0 {
                let dt = m.t_end - got[k - 1].t_end;
                assert!(
                    (dt - 0.1).abs() < 1e-6,
                    "10 Hz: step {dt} at t = {}",
                    m.t_end
                );
            }
        }
        // No window predicted that was not asked for.
        assert_eq!(run.windows_predicted, got.len());
        assert_eq!(run.errors, 0);
    }
    let times: Vec<f64> = single.log.iter().map(|(t, _)| *t).collect();
    assert_eq!(
        times,
        batched.log.iter().map(|(t, _)| *t).collect::<Vec<_>>(),
        "the schedule depends only on frame times"
    );
    let got = |r: &Run| -> Vec<DisplacementMeasurement> {
        r.log.iter().filter_map(|(_, m)| *m).collect()
    };
    let (one, many) = (got(&single), got(&batched));
    let windows: Vec<Vec<f32>> = one
        .iter()
        .map(|m| window_ending_at(&seq, m.t_end, 1.0, 1000).unwrap().imu)
        .collect();
    let refs: Vec<&[f32]> = windows.iter().map(Vec::as_slice).collect();
    let batch_truth = reference.predict(&refs).unwrap();
    for ((a, b), (w, pb)) in one.iter().zip(&many).zip(windows.iter().zip(&batch_truth)) {
        let p = reference.predict_one(w).unwrap();
        // chunk = 1: exactly predict_one on window_ending_at.
        assert_measures_exactly("", a, &p);
        // chunk = 64: exactly predict over the same windows in the same order, and predict_one
        // up to f32 rounding.
        assert_measures_exactly("batched ", b, pb);
        assert!(
            close(b.displacement_m.as_slice(), &p.displacement_m),
            "t = {}: {} vs {:?}",
            b.t_end,
            b.displacement_m,
            p.displacement_m
        );
        assert!(
            close(b.variance_m2.as_slice(), &p.variance_m2),
            "t = {}",
            b.t_end
        );
    }
    // Windows really differ from one another (the mapping check above is not vacuous).
    assert!(
        one.windows(2)
            .all(|w| w[0].displacement_m != w[1].displacement_m)
    );
    // One forward pass per window vs one for the whole sequence: the lookahead foresaw the
    // runner's schedule.
    assert_eq!(single.batches, one.len());
    assert_eq!(batched.batches, 1);
    // An off-schedule time is computed on demand: predict_one exactly with chunk = 1; batched
    // (with the frames after it) to f32 rounding.
    let p = reference
        .predict_one(&window_ending_at(&seq, 4.53, 1.0, 1000).unwrap().imu)
        .unwrap();
    assert_eq!(
        single.off_schedule.unwrap().displacement_m.as_slice(),
        p.displacement_m.as_slice()
    );
    assert!(close(
        batched.off_schedule.unwrap().displacement_m.as_slice(),
        &p.displacement_m
    ));
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn missing_weights_and_rate_mismatch_are_clear_errors() {
    let seq = analytic_sequence(2.0, SimulatedImu::NoiseFree, 0.0, 1);
    let root = temp_dir("network-errors");
    let missing = root.join("no-such-run");
    let e = NetworkVelocitySource::from_dir(&missing, &seq, 10.0)
        .err()
        .unwrap();
    assert!(matches!(e, SlamError::Weights { .. }), "{e}");
    assert!(e.to_string().contains(missing.to_str().unwrap()), "{e}");
    // A 200-Hz network (T = 200) on the 1-kHz analytic IMU.
    let slow = root.join("run200");
    common::export_random_model(&slow, 200, 200.0, 1);
    let e = NetworkVelocitySource::from_dir(&slow, &seq, 10.0)
        .err()
        .unwrap();
    let msg = e.to_string();
    assert!(
        msg.contains("IMU rate mismatch") && msg.contains("T = 1000") && msg.contains("T = 200"),
        "{msg}"
    );
    // Corrupt weights: an error naming the file, not a panic.
    std::fs::write(slow.join("export").join("model.bpk"), b"not burnpack").unwrap();
    let e = NetworkVelocitySource::from_dir(&slow, &seq, 10.0)
        .err()
        .unwrap();
    assert!(e.to_string().contains("model.bpk"), "{e}");
    let _ = std::fs::remove_dir_all(&root);
}

/// A `paper` export records its validation-fitted scale without applying it: `Calibrated`
/// then gives the raw σ² (what the export says to use), `Fitted` the raw σ² × the recorded
/// scale — checked against a separately loaded predictor's raw variance.
#[test]
fn fitted_variance_applies_a_recorded_but_unapplied_scale() {
    let root = temp_dir("network-fitted");
    let scale = [2.0, 3.0, 5.0];
    common::export_random_model_with_calibration(
        &root,
        1000,
        1000.0,
        2,
        VarianceCalibration {
            scale,
            fitted_on: "validation".into(),
            windows: 10,
            applied: false,
        },
    );
    let seq = analytic_sequence(3.0, SimulatedImu::NoiseFree, 0.0, 4);
    let reference = IcdNetPredictor::load(&root).unwrap();
    let t = 2.0;
    let p = reference
        .predict_one(&window_ending_at(&seq, t, 1.0, 1000).unwrap().imu)
        .unwrap();
    assert_eq!(p.variance_m2, p.raw_variance_m2);
    let at = |variance| {
        let mut s = NetworkVelocitySource::from_dir(&root, &seq, 10.0).unwrap();
        s.chunk = 1;
        s.variance = variance;
        let m = s.measurement(t).unwrap();
        (m, s.summary_json(None)["variance_scale"].clone())
    };
    let (cal, cal_scale) = at(NnVariance::Calibrated);
    let (raw, _) = at(NnVariance::Raw);
    let (fit, fit_scale) = at(NnVariance::Fitted);
    assert_eq!(cal.variance_m2, raw.variance_m2);
    assert_eq!(raw.variance_m2.as_slice(), p.raw_variance_m2.as_slice());
    for (k, s) in scale.iter().enumerate() {
        assert_eq!(fit.variance_m2[k], p.raw_variance_m2[k] * s);
    }
    assert_eq!(fit.displacement_m, raw.displacement_m);
    assert_eq!(cal_scale, serde_json::json!([1.0, 1.0, 1.0]));
    assert_eq!(fit_scale, serde_json::json!(scale));
    let _ = std::fs::remove_dir_all(&root);
}

/// Records the runner's attitude-carrying queries of a body-network source.
struct AttitudeRecorder<'s, 'a> {
    inner: &'s mut NetworkVelocitySource<'a>,
    log: Vec<(f64, UnitQuaternion<f64>, Option<DisplacementMeasurement>)>,
}

impl VelocityMeasurementSource for AttitudeRecorder<'_, '_> {
    fn measurement(&mut self, t_end: f64) -> Option<DisplacementMeasurement> {
        self.inner.measurement(t_end)
    }
    fn measurement_at_attitude(
        &mut self,
        t_end: f64,
        q: &UnitQuaternion<f64>,
    ) -> Option<DisplacementMeasurement> {
        let m = self.inner.measurement_at_attitude(t_end, q);
        self.log.push((t_end, *q, m));
        m
    }
    fn set_active_interval(&mut self, active: (f64, f64)) {
        self.inner.set_active_interval(active);
    }
    fn frame(&self) -> MeasurementFrame {
        self.inner.frame()
    }
}

/// A `body` export through the runner: body-frame measurements, each one
/// exactly `predict_body_one` on the window and the attitude the runner handed over; that
/// attitude is the estimator's own at the window's end (the analytic truth's tilt to 1e-4 rad
/// on noise-free data, not the previous frame's); σ² calibrated by default and raw on request; and the
/// whole run is bit-identical with the ground truth removed from the sequence (VI start), so
/// nothing in that mode reads ground truth.
#[test]
fn body_network_uses_the_estimators_attitude_and_no_groundtruth() {
    let root = temp_dir("network-body");
    // Variances inflated 1e6× by the calibration: random weights must not steer the estimate
    // (this test checks plumbing); the raw/calibrated switch is checked on the source.
    let scale = [1e6, 2e6, 4e6];
    common::export_random_body_model(
        &root,
        1000,
        1000.0,
        5,
        Some(VarianceCalibration {
            scale,
            fitted_on: "test".into(),
            windows: 1,
            applied: true,
        }),
    );
    let seq = analytic_sequence(6.0, SimulatedImu::NoiseFree, 0.0, 4);
    let reference = IcdNetPredictor::load(&root).unwrap();
    let mut cfg = deterministic(RunConfig::new(Mode::Icd));
    cfg.init_from_groundtruth = false;
    let run = |seq: &icd_data::Sequence| {
        let mut source = NetworkVelocitySource::from_dir(&root, seq, 10.0).unwrap();
        assert_eq!(source.frame(), MeasurementFrame::Body);
        let mut rec = AttitudeRecorder {
            inner: &mut source,
            log: Vec::new(),
        };
        let out = run_sequence(seq, &cfg, Some(&mut rec)).unwrap();
        (out, rec.log, source.errors.len())
    };
    let (out, log, errors) = run(&seq);
    assert_eq!(errors, 0);
    let got: Vec<_> = log.iter().filter(|(_, _, m)| m.is_some()).collect();
    assert!(got.len() >= 15, "{} body measurements", got.len());
    assert_eq!(out.summary.nn_measurements, got.len());
    assert!(
        out.summary.groundtruth_at_run_time.is_empty(),
        "{:?}",
        out.summary.groundtruth_at_run_time
    );
    let (traj_t, traj_q): (Vec<f64>, Vec<UnitQuaternion<f64>>) = {
        let gt = &seq.groundtruth;
        (
            gt.iter().map(|s| s.t_s).collect(),
            gt.iter().map(|s| s.orientation).collect(),
        )
    };
    for (t, q, m) in &got {
        let m = m.unwrap();
        assert_eq!(m.frame, MeasurementFrame::Body);
        let w = window_ending_at(&seq, *t, 1.0, 1000).unwrap().imu;
        let c = q.quaternion();
        let p = reference
            .predict_body_one(&w, [c.i, c.j, c.k, c.w])
            .unwrap();
        assert_eq!(m.displacement_m.as_slice(), p.displacement_m.as_slice());
        assert_eq!(m.variance_m2.as_slice(), p.variance_m2.as_slice());
        for ((v, raw), s) in p.variance_m2.iter().zip(p.raw_variance_m2).zip(scale) {
            assert!((v / raw / s - 1.0).abs() < 1e-9);
        }
        // The estimator's attitude at t (VI start: its SLAM world differs from the truth's
        // by a yaw only, which the network never sees) — compare the gravity direction.
        let k = traj_t.partition_point(|x| *x < *t).min(traj_t.len() - 1);
        let truth = traj_q[k];
        let g = |q: &UnitQuaternion<f64>| q.inverse() * Vector3::z();
        let tilt = g(q).angle(&g(&truth));
        // Measured ≤ 1e-7 rad (noise-free data); the newest frame's attitude, one 50-ms frame
        // earlier, would be off by up to ~0.01 rad here.
        assert!(tilt < 1e-4, "t = {t}: tilt error {tilt} rad");
    }
    // Raw σ² on request, directly on the source.
    let mut raw = NetworkVelocitySource::from_dir(&root, &seq, 10.0).unwrap();
    raw.variance = NnVariance::Raw;
    let (t, q, m) = got[0];
    let r = raw.measurement_at_attitude(*t, q).unwrap();
    assert_eq!(r.displacement_m, m.unwrap().displacement_m);
    let p = reference
        .predict_body_one(
            &window_ending_at(&seq, *t, 1.0, 1000).unwrap().imu,
            [q.i, q.j, q.k, q.w],
        )
        .unwrap();
    assert_eq!(r.variance_m2.as_slice(), p.raw_variance_m2.as_slice());
    // Without an attitude a body network has nothing to say.
    assert!(raw.measurement(*t).is_none());
    // Ground truth removed: the same run, bit for bit.
    let mut blind = seq.clone();
    blind.groundtruth.clear();
    let (out_blind, log_blind, _) = run(&blind);
    assert_eq!(out.trajectory, out_blind.trajectory);
    assert_eq!(log.len(), log_blind.len());
    assert!(out_blind.summary.ape.is_none());
    let _ = std::fs::remove_dir_all(&root);
}
