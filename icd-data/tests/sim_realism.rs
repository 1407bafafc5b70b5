#![allow(clippy::needless_range_loop)] // axis loops index parallel per-axis arrays
//! The built-in laps (SIMULATED) against the real flights they stand for, with the numbers
//! measured on the real UZH-FPV ground truth by `icd-data identify-drag` / `identify-laps`:
//! * rotor drag: on a short stretch of the default dataset's indoor_forward_3 and 9, with the
//!   default sensor model, the body-frame accelerometer (21-sample mean minus the true bias)
//!   follows the body velocity with corr ≤ −0.6 and a slope within 25 % of the real one, per
//!   horizontal axis;
//! * lap-to-lap variation: successive built-in laps differ at matched phase at least as much as
//!   the real lap flights do, by the same measurement;
//! * when `../shared/data` exists, the identification still gives the values the simulator's
//!   defaults and these tests were fixed from.

use icd_data::dataset::shared_data_dir;
use icd_data::sim::identify::{
    DragIdentificationConfig, ImuTruth, LapConfig, LapSpread, SIDESLIP_MIN_SPEED_M_S,
    SIGNATURE_HALF_WINDOW, drag_fit, identify_drag, identify_laps, imu_body_motion, path_samples,
    pool_spreads, sideslip, sideslip_samples, successive_lap_spread,
};
use icd_data::sim::imu_model::{ImuErrors, generate_imu};
use icd_data::sim::racing::{Environment, RacingConfig, UZH_FPV_SEQUENCES, sequence_spec};
use icd_data::sim::spline::SplineConfig;
use icd_data::sim::synth::{DEFAULT_SEED, SimConfig, builtin_lap};
use icd_data::sim::trajectory::{KinematicState, Trajectory};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Real drag slopes −s (1/s) per body axis x, y of the two test flights, from
/// `icd-data identify-drag --trajectories ../shared/data/uzh-fpv-gt` (the table:
/// 0.26 / 0.38 and 0.23 / 0.33).
const REAL_SLOPES: [(&str, [f64; 2]); 2] = [
    ("indoor_forward_3", [0.260, 0.384]),
    ("indoor_forward_9", [0.235, 0.330]),
];

/// The real lap flights indoor_forward_3, 6, 9, 10 pooled (`icd-data identify-laps
/// --sequences indoor_forward_3,5,6,7,9,10`): RMS distance to the closest point of the next
/// lap, its horizontal and vertical parts \[m\], RMS relative speed difference there, relative
/// lap-time spread.
const REAL_SPREAD: [f64; 5] = [0.747, 0.625, 0.408, 0.174, 0.032];
/// Heading lead of the real lap flights: slope of sideslip on course rate \[s\].
const REAL_HEADING_LEAD_S: f64 = 0.38;

const LAP_FLIGHTS: [&str; 6] = [
    "indoor_forward_3",
    "indoor_forward_5",
    "indoor_forward_6",
    "indoor_forward_7",
    "indoor_forward_9",
    "indoor_forward_10",
];

/// A trajectory restricted to `[start, end]` of another (the IMU model samples its domain).
struct Stretch<'a> {
    inner: &'a dyn Trajectory,
    start: f64,
    end: f64,
}

impl Trajectory for Stretch<'_> {
    fn start_s(&self) -> f64 {
        self.start
    }
    fn end_s(&self) -> f64 {
        self.end
    }
    fn state(&self, t_s: f64) -> KinematicState {
        self.inner.state(t_s.clamp(self.start, self.end))
    }
}

#[test]
fn default_laps_carry_the_real_drag_signature_in_the_accelerometer() {
    let config = SimConfig::default();
    for (name, real) in REAL_SLOPES {
        let spec = sequence_spec(name).unwrap();
        let (lap, _) = builtin_lap(spec, DEFAULT_SEED, &config).unwrap();
        // 20 s from 5 s in, through the default IMU model (noise, biases, scale, misalignment,
        // vibration, quantisation).
        let stretch = Stretch {
            inner: &lap,
            start: 5.0,
            end: 25.0,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let errors = ImuErrors::draw(&config.imu, &mut rng);
        let (imu, biases) = generate_imu(&stretch, &config.imu, &errors, &mut rng);
        let truth: Vec<ImuTruth> = (0..imu.len())
            .step_by(10)
            .map(|k| {
                let s = stretch.state(imu[k].t_s);
                ImuTruth {
                    imu_index: k,
                    orientation: s.orientation,
                    velocity_m_s: s.velocity_m_s,
                    accel_bias_m_s2: biases[k].accel_m_s2,
                }
            })
            .collect();
        let samples = imu_body_motion(&imu, &truth, SIGNATURE_HALF_WINDOW);
        assert!(samples.len() > 1900, "{}", samples.len());
        let fit = drag_fit(&samples).unwrap();
        for axis in 0..2 {
            let (corr, slope) = (fit[axis].corr, -fit[axis].slope);
            eprintln!(
                "{name} axis {axis}: corr {corr:.3}, slope {slope:.3} 1/s (real {:.3}); v_body std {:.2} m/s",
                real[axis], fit[axis].x_std
            );
            assert!(corr <= -0.6, "{name} axis {axis}: corr {corr}");
            assert!(
                (slope / real[axis] - 1.0).abs() <= 0.25,
                "{name} axis {axis}: slope {slope} vs real {}",
                real[axis]
            );
        }
    }
}

/// The spread of each built-in sequence that has repeated laps, and of all of them pooled.
fn builtin_spreads() -> (Vec<(&'static str, LapSpread)>, LapSpread) {
    let config = SimConfig::default();
    let per: Vec<(&str, LapSpread)> = UZH_FPV_SEQUENCES
        .iter()
        .filter_map(|spec| {
            let (lap, _) = builtin_lap(spec, DEFAULT_SEED, &config).unwrap();
            successive_lap_spread(&path_samples(&lap, 50.0), &LapConfig::default())
                .map(|s| (spec.name, s))
        })
        .collect();
    let spreads: Vec<LapSpread> = per.iter().map(|(_, s)| *s).collect();
    let pooled = pool_spreads(&spreads).unwrap();
    (per, pooled)
}

#[test]
fn successive_builtin_laps_differ_at_least_as_much_as_real_laps() {
    let (per, pooled) = builtin_spreads();
    assert!(
        per.len() >= 10,
        "{} sequences with repeated laps",
        per.len()
    );
    for (name, s) in &per {
        eprintln!(
            "{name:18} lap {:.2} s: rms {:.3} m (horizontal {:.3}, vertical {:.3}), dv/v {:.3}, lap time {:.3}",
            s.lap_time_s,
            s.position_rms_m,
            s.horizontal_rms_m,
            s.vertical_rms_m,
            s.relative_speed_diff_rms,
            s.lap_time_rel_std
        );
        // Every lap of a sequence is flown, and matched, as a repeat of the previous one, and
        // none is a copy of it (before the lap variation, successive laps coincided exactly).
        // A single sequence compares 1–5 laps, so it scatters around the pooled value (real
        // flights: 0.65–1.20 m); the requirement is on the pool.
        assert!(s.matched_fraction > 0.95, "{name}: {s:?}");
        assert!(s.position_rms_m >= 0.5 * REAL_SPREAD[0], "{name}: {s:?}");
    }
    let got = [
        pooled.position_rms_m,
        pooled.horizontal_rms_m,
        pooled.vertical_rms_m,
        pooled.relative_speed_diff_rms,
        pooled.lap_time_rel_std,
    ];
    eprintln!("built-in pooled {got:.3?}, real {REAL_SPREAD:?}");
    for (g, r) in got.iter().zip(REAL_SPREAD) {
        assert!(*g >= r, "built-in {got:?} vs real {REAL_SPREAD:?}");
    }
    // Not exaggerated either: within 40 % of the real spread in position.
    assert!(got[0] < 1.4 * REAL_SPREAD[0], "{got:?}");
}

#[test]
fn builtin_heading_leads_the_course_like_the_real_pilots() {
    let config = SimConfig::default();
    let mut samples = Vec::new();
    for name in [
        "indoor_forward_3",
        "indoor_forward_6",
        "indoor_forward_9",
        "indoor_forward_10",
    ] {
        let (lap, _) = builtin_lap(sequence_spec(name).unwrap(), DEFAULT_SEED, &config).unwrap();
        samples.extend(sideslip_samples(&lap, 50.0, SIDESLIP_MIN_SPEED_M_S));
    }
    let s = sideslip(&samples).unwrap();
    eprintln!("built-in sideslip {s:?}");
    let lead = s.on_course_rate.slope;
    assert!(
        (lead / REAL_HEADING_LEAD_S - 1.0).abs() < 0.25 && s.on_course_rate.corr > 0.7,
        "{s:?}"
    );
}

#[test]
fn identification_on_the_real_groundtruth_gives_the_simulator_defaults() {
    let Some(data) = shared_data_dir() else {
        eprintln!("SKIPPED: ../shared/data not present (set ICD_SHARED_DATA)");
        return;
    };
    let dir = data.join("uzh-fpv-gt");
    let drag = identify_drag(&dir, None, &DragIdentificationConfig::default(), 2).unwrap();
    let defaults = RacingConfig::default();
    for e in &drag.by_environment {
        let want = defaults.rotor_drag.for_environment(e.environment);
        for axis in 0..2 {
            assert!(
                (e.drag_1_s[axis] - want[axis]).abs() < 0.0006,
                "{:?} axis {axis}: identified {} vs default {}",
                e.environment,
                e.drag_1_s[axis],
                want[axis]
            );
        }
    }
    assert_eq!(drag.by_environment.len(), 2);
    assert_eq!(drag.by_environment[0].environment, Environment::Indoor);
    for (name, real) in REAL_SLOPES {
        let q = drag.sequences.iter().find(|q| q.name == name).unwrap();
        for axis in 0..2 {
            assert!(
                (-q.axes[axis].slope - real[axis]).abs() < 0.0006,
                "{name} {axis}: {q:?}"
            );
        }
    }
    let only: Vec<String> = LAP_FLIGHTS.iter().map(|s| s.to_string()).collect();
    let laps = identify_laps(
        &dir,
        Some(&only),
        &LapConfig::default(),
        &SplineConfig::default(),
        2,
    )
    .unwrap();
    assert_eq!(
        laps.pooled_sequences,
        [
            "indoor_forward_10",
            "indoor_forward_3",
            "indoor_forward_6",
            "indoor_forward_9"
        ]
    );
    let p = laps.pooled.unwrap();
    let got = [
        p.position_rms_m,
        p.horizontal_rms_m,
        p.vertical_rms_m,
        p.relative_speed_diff_rms,
        p.lap_time_rel_std,
    ];
    for (g, r) in got.iter().zip(REAL_SPREAD) {
        assert!(
            (g - r).abs() < 0.0006,
            "measured {got:?} vs constants {REAL_SPREAD:?}"
        );
    }
    let v = &defaults.lap_variation;
    assert!((v.horizontal_m - got[1]).abs() < 0.0006 && (v.vertical_m - got[2]).abs() < 0.0006);
    assert!((v.lap_time_rel_std - got[4]).abs() < 0.0006);
    let lead = laps.pooled_sideslip.unwrap().on_course_rate.slope;
    assert!((lead - REAL_HEADING_LEAD_S).abs() < 0.005, "{lead}");
    assert!((defaults.heading_lead_s - REAL_HEADING_LEAD_S).abs() < 1e-12);
}
