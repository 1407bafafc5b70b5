//! Identification of simulator parameters from real ground truth: linear rotor drag
//! (`icd-data identify-drag`) and the lap-to-lap variation of real laps (`icd-data identify-laps`).
//!
//! This module measures; it never changes a simulator default by itself. The identified values
//! are copied into [`super::racing::RacingConfig`]'s defaults with their provenance (sim.json
//! `parameter_sources`), so new data cannot silently change the simulator, and a test on the real
//! data checks that the defaults still match what these functions measure.
//!
//! **Drag.** A quadrotor with linear rotor drag obeys `a = −g e_z + c R e_z − R D Rᵀ v`
//! (Faessler, Franchi, Scaramuzza, RA-L 2018, arXiv 1712.02402, eq. 2 with D = diag(d_x, d_y, d_z)),
//! so its body-frame specific force is `f = Rᵀ (a + g e_z) = c e_z − D v_body`: along the body x
//! and y axes, `f_x = −d_x v_x` and `f_y = −d_y v_y`. Real ground truth has no IMU, but its
//! spline gives `a`, `v` and `R`, hence the specific force the accelerometer would read. The fit is
//! the ordinary least-squares line `f_i = b_i + s_i v_i` per body axis i (with an intercept, so
//! a constant offset such as a small tilt of the IMU against the rotor plane does not bias the
//! slope); `d_i = −s_i`. Along z the collective thrust `c` is unknown and varies with the
//! manoeuvre, so `f_z = c − d_z v_z` does not identify `d_z`: the z fit is reported for
//! information only, and the simulator uses `d_z = 0`. That choice has no effect on any
//! simulated signal: in the flatness solution `d_z` only changes how the z force splits into
//! thrust and drag (`c = z_bᵀ(a + g e_z + d_z v)`), never the attitude or the specific force.
//!
//! **Laps.** Successive laps are matched by position, not by time: for each sample of lap k
//! (50 Hz), the closest point of the trajectory one lap later (searched within ±35 % of the
//! median lap time, moving in the same direction) is its matched-phase partner. The offset to
//! that point (perpendicular to the path, since it is the closest point) is the position spread,
//! its horizontal and vertical parts are reported separately, and the partner's speed minus the
//! sample's speed is the speed spread. Samples whose partner is farther than
//! [`LapConfig::max_match_m`] are not counted (take-off, landing, a different line) and the
//! matched fraction says how much of the flight was repeated laps.

use super::racing::Environment;
use super::spline::{FitReport, SplineConfig, SplineTrajectory};
use super::trajectory::Trajectory;
use crate::dataset::read_groundtruth;
use crate::error::{DataError, Result};
use crate::stats::median;
use crate::types::ImuSample;
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// An ordinary least-squares line `y = intercept + slope · x` and its quality.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LinearFit {
    pub samples: usize,
    pub slope: f64,
    pub intercept: f64,
    /// Pearson correlation of x and y.
    pub corr: f64,
    /// Coefficient of determination of the line (`corr²` for a line with intercept).
    pub r2: f64,
    pub x_std: f64,
    pub y_std: f64,
}

/// Least-squares line of `y` on `x` (two-pass, so large means do not cost digits). `None` with
/// fewer than three points or a constant `x`.
pub fn fit_line(x: &[f64], y: &[f64]) -> Option<LinearFit> {
    let n = x.len().min(y.len());
    if n < 3 {
        return None;
    }
    let mx = x[..n].iter().sum::<f64>() / n as f64;
    let my = y[..n].iter().sum::<f64>() / n as f64;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for (a, b) in x[..n].iter().zip(&y[..n]) {
        let (dx, dy) = (a - mx, b - my);
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    if !(sxx > 0.0) {
        return None;
    }
    let slope = sxy / sxx;
    let corr = if syy > 0.0 {
        sxy / (sxx * syy).sqrt()
    } else {
        0.0
    };
    Some(LinearFit {
        samples: n,
        slope,
        intercept: my - slope * mx,
        corr,
        r2: corr * corr,
        x_std: (sxx / n as f64).sqrt(),
        y_std: (syy / n as f64).sqrt(),
    })
}

/// Body-frame velocity and specific force at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyMotion {
    pub t_s: f64,
    /// `Rᵀ v` \[m/s\].
    pub velocity_body_m_s: Vector3<f64>,
    /// `Rᵀ (a + g e_z)` \[m/s²\]: what an ideal accelerometer reads.
    pub specific_force_body_m_s2: Vector3<f64>,
}

/// Samples a trajectory's body-frame velocity and specific force at `rate_hz` over its domain.
pub fn body_motion(traj: &dyn Trajectory, rate_hz: f64) -> Vec<BodyMotion> {
    let (t0, t1) = (traj.start_s(), traj.end_s());
    let n = ((t1 - t0) * rate_hz).floor().max(0.0) as usize;
    (0..=n)
        .map(|k| {
            let s = traj.state(t0 + k as f64 / rate_hz);
            BodyMotion {
                t_s: s.t_s,
                velocity_body_m_s: s.orientation.inverse_transform_vector(&s.velocity_m_s),
                specific_force_body_m_s2: s.specific_force_body_m_s2(),
            }
        })
        .collect()
}

/// Per body axis, the line of specific force on velocity along the same axis.
pub fn drag_fit(samples: &[BodyMotion]) -> Option<[LinearFit; 3]> {
    let axis = |i: usize| {
        let v: Vec<f64> = samples.iter().map(|s| s.velocity_body_m_s[i]).collect();
        let f: Vec<f64> = samples
            .iter()
            .map(|s| s.specific_force_body_m_s2[i])
            .collect();
        fit_line(&v, &f)
    };
    Some([axis(0)?, axis(1)?, axis(2)?])
}

/// Where the truth is known at one IMU sample: the simulator's orientation, world velocity and
/// accelerometer bias there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuTruth {
    pub imu_index: usize,
    pub orientation: UnitQuaternion<f64>,
    pub velocity_m_s: Vector3<f64>,
    pub accel_bias_m_s2: Vector3<f64>,
}

/// Samples of measured body specific force on body velocity: at each truth point, the mean of
/// the `2·half_window + 1` accelerometer samples centred on it minus the true bias (the mean
/// averages the white noise and the motor vibration down; 21 samples at 1 kHz span 21 ms, over
/// which the flight's specific force is constant to ~1 %), against `Rᵀ v`. Truth points whose
/// window leaves the IMU stream are skipped.
pub fn imu_body_motion(
    imu: &[ImuSample],
    truth: &[ImuTruth],
    half_window: usize,
) -> Vec<BodyMotion> {
    truth
        .iter()
        .filter(|p| p.imu_index >= half_window && p.imu_index + half_window < imu.len())
        .map(|p| {
            let w = &imu[p.imu_index - half_window..=p.imu_index + half_window];
            let mean = w.iter().map(|s| s.acc_m_s2).sum::<Vector3<f64>>() / w.len() as f64;
            BodyMotion {
                t_s: imu[p.imu_index].t_s,
                velocity_body_m_s: p.orientation.inverse_transform_vector(&p.velocity_m_s),
                specific_force_body_m_s2: mean - p.accel_bias_m_s2,
            }
        })
        .collect()
}

/// Half width of the accelerometer mean of [`simulated_drag_signature`]: 21 samples.
pub const SIGNATURE_HALF_WINDOW: usize = 10;

/// Rate of the truth points of [`simulated_drag_signature`] \[Hz\].
pub const SIGNATURE_RATE_HZ: f64 = 100.0;

/// The drag signature of one simulated sequence as its files show it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceSignature {
    pub name: String,
    pub duration_s: f64,
    /// Lines of measured body specific force on true body velocity, per body axis.
    pub axes: [LinearFit; 3],
}

/// What `identify-drag --data` measures on a simulated dataset: per sequence, the line of the
/// 21-sample accelerometer mean minus the true bias (`imu.txt`, `groundtruth_state.txt`) on the
/// true body velocity (`groundtruth_state.txt` rotated by `groundtruth.txt`), at 100 Hz.
pub fn simulated_drag_signature(dir: &Path, jobs: usize) -> Result<Vec<SequenceSignature>> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| DataError::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("groundtruth_state.txt").is_file())
        .collect();
    if dir.join("groundtruth_state.txt").is_file() {
        dirs = vec![dir.to_path_buf()];
    }
    dirs.sort();
    if dirs.is_empty() {
        return Err(DataError::Layout {
            path: dir.to_path_buf(),
            message: "no simulated sequence (a directory with groundtruth_state.txt) found".into(),
        });
    }
    parallel_map(&dirs, jobs, |d| {
        let imu = crate::formats::uzh::read_imu(&d.join("imu.txt"))?;
        let poses = read_groundtruth(&d.join("groundtruth.txt"))?;
        let states = super::synth::read_state(&d.join("groundtruth_state.txt"))?;
        let (Some(first), Some(last)) = (imu.first(), imu.last()) else {
            return Err(DataError::Layout {
                path: d.join("imu.txt"),
                message: "no IMU samples".into(),
            });
        };
        let rate = (imu.len() - 1) as f64 / (last.t_s - first.t_s);
        let stride = ((rate / SIGNATURE_RATE_HZ).round() as usize).max(1);
        // The simulator writes pose and state rows at the same times, on IMU sample times.
        let truth: Vec<ImuTruth> = poses
            .iter()
            .zip(&states)
            .filter_map(|(p, st)| {
                let k = ((p.t_s - first.t_s) * rate).round() as usize;
                (k.is_multiple_of(stride)
                    && imu.get(k).is_some_and(|s| (s.t_s - p.t_s).abs() < 1e-5))
                .then_some(ImuTruth {
                    imu_index: k,
                    orientation: p.orientation,
                    velocity_m_s: st.velocity_m_s,
                    accel_bias_m_s2: st.accel_bias_m_s2,
                })
            })
            .collect();
        let samples = imu_body_motion(&imu, &truth, SIGNATURE_HALF_WINDOW);
        let axes = drag_fit(&samples).ok_or_else(|| DataError::Layout {
            path: d.clone(),
            message: "too short or motionless for a drag fit".into(),
        })?;
        Ok(SequenceSignature {
            name: d.file_name().map_or_else(
                || d.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            ),
            duration_s: last.t_s - first.t_s,
            axes,
        })
    })
}

/// Ground-truth files of a trajectory directory (`<sequence>/groundtruth.txt`), sorted by name,
/// restricted to `only` when given (each must exist).
pub fn trajectory_files(dir: &Path, only: Option<&[String]>) -> Result<Vec<(String, PathBuf)>> {
    let mut found = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))? {
        let e = e.map_err(|e| DataError::io(dir, e))?;
        let file = e.path().join("groundtruth.txt");
        if e.path().is_dir() && file.is_file() {
            found.push((e.file_name().to_string_lossy().into_owned(), file));
        }
    }
    found.sort();
    if let Some(only) = only {
        for n in only {
            if !found.iter().any(|(f, _)| f == n) {
                return Err(DataError::Layout {
                    path: dir.to_path_buf(),
                    message: format!("no sequence {n:?} with groundtruth.txt"),
                });
            }
        }
        found.retain(|(n, _)| only.contains(n));
    }
    if found.is_empty() {
        return Err(DataError::Layout {
            path: dir.to_path_buf(),
            message: "no <sequence>/groundtruth.txt found".into(),
        });
    }
    Ok(found)
}

/// Runs `f` on every item with `jobs` worker threads, keeping the order; the first error wins.
fn parallel_map<T: Sync, U: Send>(
    items: &[T],
    jobs: usize,
    f: impl Fn(&T) -> Result<U> + Sync,
) -> Result<Vec<U>> {
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<Result<U>>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..jobs.clamp(1, items.len().max(1)) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    if i >= items.len() {
                        break;
                    }
                    let r = f(&items[i]);
                    out.lock().expect("no panic while holding the lock")[i] = Some(r);
                }
            });
        }
    });
    out.into_inner()
        .expect("threads joined")
        .into_iter()
        .map(|r| r.expect("every item ran"))
        .collect()
}

/// Fits the spline the simulator would use to one ground-truth file.
fn fit_file(file: &Path, spline: &SplineConfig) -> Result<(SplineTrajectory, FitReport)> {
    let poses = read_groundtruth(file)?;
    SplineTrajectory::fit(&poses, spline).map_err(|e| DataError::Layout {
        path: file.to_path_buf(),
        message: e.to_string(),
    })
}

/// Settings of the drag identification.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DragIdentificationConfig {
    /// Rate at which the fitted spline is sampled \[Hz\]. 100 Hz: the spline's knots are 0.02 s
    /// apart, so denser samples add no information, only correlated copies.
    pub sample_rate_hz: f64,
    pub spline: SplineConfig,
}

impl Default for DragIdentificationConfig {
    fn default() -> Self {
        DragIdentificationConfig {
            sample_rate_hz: 100.0,
            spline: SplineConfig::default(),
        }
    }
}

/// The drag fit of one sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceDrag {
    pub name: String,
    pub duration_s: f64,
    pub spline_fit: FitReport,
    /// Lines of body specific force on body velocity, per body axis x, y, z.
    pub axes: [LinearFit; 3],
}

/// How much the per-sequence drag coefficient `d = −slope` of one axis varies across sequences.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DragSpread {
    pub mean_1_s: f64,
    /// Standard deviation over sequences (population).
    pub std_1_s: f64,
    pub min_1_s: f64,
    pub min_sequence: String,
    pub max_1_s: f64,
    pub max_sequence: String,
}

/// The pooled drag fit of the sequences flown in one environment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvironmentDrag {
    pub environment: Environment,
    pub sequences: usize,
    pub duration_s: f64,
    pub axes: [LinearFit; 3],
    /// `[−slope_x, −slope_y, 0]` \[1/s\].
    pub drag_1_s: [f64; 3],
}

/// What `identify-drag --trajectories` measures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DragIdentification {
    pub source: PathBuf,
    pub config: DragIdentificationConfig,
    pub sequences: Vec<SequenceDrag>,
    /// One least-squares line per axis over the samples of all sequences pooled (each sequence
    /// weighted by its duration).
    pub overall: [LinearFit; 3],
    /// One line per axis over the pooled samples of each environment's sequences (`indoor`,
    /// `outdoor`: the name's first word), in that order; environments without sequences are
    /// left out.
    pub by_environment: Vec<EnvironmentDrag>,
    /// Spread of the per-sequence `d_x`, `d_y`.
    pub spread: [DragSpread; 2],
    /// `[d_x, d_y, d_z]` \[1/s\] of the overall fit: `−slope` on x and y, and `d_z = 0` (not
    /// identifiable, see the module documentation).
    pub drag_1_s: [f64; 3],
    pub method: String,
}

fn spread(values: &[(String, f64)]) -> DragSpread {
    let n = values.len() as f64;
    let mean = values.iter().map(|v| v.1).sum::<f64>() / n;
    let std = (values.iter().map(|v| (v.1 - mean).powi(2)).sum::<f64>() / n).sqrt();
    let min = values
        .iter()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .expect("non-empty");
    let max = values
        .iter()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .expect("non-empty");
    DragSpread {
        mean_1_s: mean,
        std_1_s: std,
        min_1_s: min.1,
        min_sequence: min.0.clone(),
        max_1_s: max.1,
        max_sequence: max.0.clone(),
    }
}

/// Fits linear rotor drag to every `<sequence>/groundtruth.txt` under `dir` (or those named in
/// `only`), per sequence and over all of them.
pub fn identify_drag(
    dir: &Path,
    only: Option<&[String]>,
    config: &DragIdentificationConfig,
    jobs: usize,
) -> Result<DragIdentification> {
    if !(config.sample_rate_hz > 0.0 && config.sample_rate_hz.is_finite()) {
        return Err(DataError::Config(format!(
            "sample_rate_hz must be positive, got {}",
            config.sample_rate_hz
        )));
    }
    let files = trajectory_files(dir, only)?;
    let per = parallel_map(&files, jobs, |(name, file)| {
        let (traj, spline_fit) = fit_file(file, &config.spline)?;
        let samples = body_motion(&traj, config.sample_rate_hz);
        let axes = drag_fit(&samples).ok_or_else(|| DataError::Layout {
            path: file.clone(),
            message: "too short or motionless for a drag fit".into(),
        })?;
        Ok((
            SequenceDrag {
                name: name.clone(),
                duration_s: traj.end_s() - traj.start_s(),
                spline_fit,
                axes,
            },
            samples,
        ))
    })?;
    let pooled: Vec<BodyMotion> = per.iter().flat_map(|(_, s)| s.iter().copied()).collect();
    let overall = drag_fit(&pooled).expect("every sequence gave a fit");
    let by_environment = [Environment::Indoor, Environment::Outdoor]
        .into_iter()
        .filter_map(|env| {
            let mine: Vec<&(SequenceDrag, Vec<BodyMotion>)> = per
                .iter()
                .filter(|(q, _)| Environment::from_name(&q.name) == env)
                .collect();
            let samples: Vec<BodyMotion> =
                mine.iter().flat_map(|(_, s)| s.iter().copied()).collect();
            let axes = drag_fit(&samples)?;
            Some(EnvironmentDrag {
                environment: env,
                sequences: mine.len(),
                duration_s: mine.iter().map(|(q, _)| q.duration_s).sum(),
                drag_1_s: [-axes[0].slope, -axes[1].slope, 0.0],
                axes,
            })
        })
        .collect();
    let sequences: Vec<SequenceDrag> = per.into_iter().map(|(s, _)| s).collect();
    let d = |axis: usize| -> Vec<(String, f64)> {
        sequences
            .iter()
            .map(|s| (s.name.clone(), -s.axes[axis].slope))
            .collect()
    };
    Ok(DragIdentification {
        source: dir.to_path_buf(),
        config: config.clone(),
        by_environment,
        spread: [spread(&d(0)), spread(&d(1))],
        drag_1_s: [-overall[0].slope, -overall[1].slope, 0.0],
        overall,
        sequences,
        method: format!(
            "each ground truth fitted with the simulator's C² position / SO(3) splines (knots {} s), sampled at {} Hz; body velocity Rᵀv and the specific force the IMU would read Rᵀ(a + g e_z); per body axis the least-squares line f_i = b_i + s_i·v_i, d_i = −s_i; overall = one line over all samples pooled, by environment = over the samples of the indoor (outdoor) sequences pooled; d_z = 0 because the unknown collective thrust makes f_z = c − d_z v_z unidentifiable",
            config.spline.knot_spacing_s, config.sample_rate_hz
        ),
    })
}

/// Settings of the lap matching (see the module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LapConfig {
    /// Rate at which the trajectory is sampled \[Hz\].
    pub sample_rate_hz: f64,
    /// Shortest and longest lap time searched in the first pass \[s\].
    pub min_lap_s: f64,
    pub max_lap_s: f64,
    /// The second pass searches the partner within ±this fraction of the median lap time.
    pub lap_time_window: f64,
    /// A partner farther than this is not a repeated lap \[m\].
    pub max_match_m: f64,
    /// The path must first get farther than this from a sample before a return counts \[m\].
    pub leave_m: f64,
    /// A flight counts as laps (and enters the pooled spread) when at least this fraction of
    /// its samples after the first lap have a partner one lap on; below, it is mostly not a
    /// repeated circuit (free flight, a changing line) and only reported.
    pub min_matched_fraction: f64,
    /// Laps at the start not compared with their successor (in lap times): a real flight starts
    /// from rest, and its first lap, accelerating from hover, is not a racing lap.
    pub skip_first_laps: f64,
    /// Smallest cosine between the velocities of a sample and its partner (same direction of
    /// travel; a track that crosses itself is not a lap repeat there).
    pub min_direction_cos: f64,
}

impl Default for LapConfig {
    fn default() -> Self {
        LapConfig {
            sample_rate_hz: 50.0,
            min_lap_s: 3.0,
            max_lap_s: 40.0,
            lap_time_window: 0.35,
            max_match_m: 3.0,
            leave_m: 6.0,
            skip_first_laps: 1.0,
            min_matched_fraction: 0.8,
            min_direction_cos: 0.5,
        }
    }
}

/// How two successive laps differ at matched phase.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LapSpread {
    /// Median time to the matched point one lap later \[s\].
    pub lap_time_s: f64,
    /// Standard deviation of that time over the matched samples, relative to the median.
    pub lap_time_rel_std: f64,
    /// Samples with a partner, and their fraction of the samples that could have one (those
    /// whose whole search window lies before the end of the path).
    pub matched: usize,
    pub matched_fraction: f64,
    /// RMS and median of the distance to the partner \[m\].
    pub position_rms_m: f64,
    pub position_median_m: f64,
    /// RMS of its horizontal and vertical parts \[m\].
    pub horizontal_rms_m: f64,
    pub vertical_rms_m: f64,
    /// RMS of partner speed minus sample speed \[m/s\], and of that difference over the mean
    /// of the two speeds.
    pub speed_diff_rms_m_s: f64,
    pub relative_speed_diff_rms: f64,
    /// Mean speed of the matched samples \[m/s\].
    pub mean_speed_m_s: f64,
}

/// One sample of a path: time, position, velocity.
pub type PathSample = (f64, Vector3<f64>, Vector3<f64>);

/// Samples a trajectory's position and velocity at `rate_hz` over its domain.
pub fn path_samples(traj: &dyn Trajectory, rate_hz: f64) -> Vec<PathSample> {
    let (t0, t1) = (traj.start_s(), traj.end_s());
    let n = ((t1 - t0) * rate_hz).floor().max(0.0) as usize;
    (0..=n)
        .map(|k| {
            let s = traj.state(t0 + k as f64 / rate_hz);
            (s.t_s, s.position_m, s.velocity_m_s)
        })
        .collect()
}

/// One matched pair: the sample, its partner one lap later.
#[derive(Debug, Clone, Copy)]
struct Match {
    lap_time_s: f64,
    offset: Vector3<f64>,
    speed: f64,
    partner_speed: f64,
}

/// The first return of the path to `samples[i]` within `samples[lo..hi]`: after the path has
/// left the sample's neighbourhood (farther than [`LapConfig::leave_m`]), the first stretch that
/// comes within [`LapConfig::max_match_m`] moving in the same direction, and its closest sample,
/// refined onto the polyline segments next to it. The first return rather than the closest
/// point overall: a lap two laps on can pass closer than the next one.
fn partner(
    samples: &[PathSample],
    i: usize,
    lo: usize,
    hi: usize,
    cfg: &LapConfig,
) -> Option<Match> {
    let (ti, pi, vi) = samples[i];
    let hi = hi.min(samples.len());
    let vn = vi.norm();
    if lo >= hi || !(vn > 0.0) {
        return None;
    }
    let max2 = cfg.max_match_m * cfg.max_match_m;
    let leave2 = cfg.leave_m * cfg.leave_m;
    let mut left = false;
    let mut best: Option<(usize, f64)> = None;
    for (j, (_, pj, vj)) in samples.iter().enumerate().take(hi).skip(i + 1) {
        let d2 = (pj - pi).norm_squared();
        if !left {
            left = d2 > leave2;
            continue;
        }
        let near = d2 <= max2 && vi.dot(vj) >= cfg.min_direction_cos * vn * vj.norm();
        match (near, best) {
            (true, _) if j < lo => {}
            (true, Some((_, b))) if d2 >= b => {}
            (true, _) => best = Some((j, d2)),
            (false, Some(_)) => break,
            (false, None) => {}
        }
    }
    let (j, _) = best?;
    // The closest point on the two segments around sample j (linear in time between samples).
    let mut out: Option<(f64, Match)> = None;
    for (a, b) in [
        (j.saturating_sub(1), j),
        (j, (j + 1).min(samples.len() - 1)),
    ] {
        let ((ta, pa, va), (tb, pb, vb)) = (samples[a], samples[b]);
        let seg = pb - pa;
        let s = if seg.norm_squared() > 0.0 {
            ((pi - pa).dot(&seg) / seg.norm_squared()).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = pa + seg * s;
        let d = (q - pi).norm();
        if out.as_ref().is_none_or(|(bd, _)| d < *bd) {
            out = Some((
                d,
                Match {
                    lap_time_s: ta + s * (tb - ta) - ti,
                    offset: q - pi,
                    speed: vn,
                    partner_speed: (va + (vb - va) * s).norm(),
                },
            ));
        }
    }
    let (d, m) = out?;
    (d <= cfg.max_match_m).then_some(m)
}

/// How successive laps of a path differ at matched phase (`None` when the path holds no
/// repeated lap, e.g. it is shorter than two laps).
pub fn successive_lap_spread(samples: &[PathSample], cfg: &LapConfig) -> Option<LapSpread> {
    if samples.len() < 4 {
        return None;
    }
    let dt = (samples[samples.len() - 1].0 - samples[0].0) / (samples.len() - 1) as f64;
    let idx = |s: f64| (s / dt).round() as usize;
    // Pass 1: a lap time from the whole search range.
    let mut times: Vec<f64> = (0..samples.len())
        .filter_map(|i| {
            partner(
                samples,
                i,
                i + idx(cfg.min_lap_s),
                i + idx(cfg.max_lap_s) + 1,
                cfg,
            )
            .map(|m| m.lap_time_s)
        })
        .collect();
    let lap = median(&mut times).unwrap_or(f64::NAN);
    if !lap.is_finite() {
        return None;
    }
    // Pass 2: partners within the window around that lap time.
    let (lo, hi) = (
        idx(lap * (1.0 - cfg.lap_time_window)),
        idx(lap * (1.0 + cfg.lap_time_window)),
    );
    // Only samples whose whole search window lies inside the path can have a partner; the
    // first `skip_first_laps` laps (take-off from rest) are not compared.
    let first = idx(cfg.skip_first_laps * lap).min(samples.len());
    let candidates = samples.len().saturating_sub(hi + 1).saturating_sub(first);
    let matches: Vec<Match> = (first..first + candidates)
        .filter_map(|i| partner(samples, i, i + lo.max(1), i + hi + 1, cfg))
        .collect();
    if matches.is_empty() {
        return None;
    }
    let n = matches.len() as f64;
    let rms =
        |f: &dyn Fn(&Match) -> f64| (matches.iter().map(|m| f(m).powi(2)).sum::<f64>() / n).sqrt();
    let mut lap_times: Vec<f64> = matches.iter().map(|m| m.lap_time_s).collect();
    let lap_time = median(&mut lap_times).expect("matches is non-empty");
    let lap_mean = lap_times.iter().sum::<f64>() / n;
    let lap_std = (lap_times
        .iter()
        .map(|t| (t - lap_mean).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let mut dist: Vec<f64> = matches.iter().map(|m| m.offset.norm()).collect();
    Some(LapSpread {
        lap_time_s: lap_time,
        lap_time_rel_std: lap_std / lap_time,
        matched: matches.len(),
        matched_fraction: matches.len() as f64 / candidates as f64,
        position_rms_m: rms(&|m| m.offset.norm()),
        position_median_m: median(&mut dist).expect("matches is non-empty"),
        horizontal_rms_m: rms(&|m| m.offset.xy().norm()),
        vertical_rms_m: rms(&|m| m.offset.z),
        speed_diff_rms_m_s: rms(&|m| m.partner_speed - m.speed),
        relative_speed_diff_rms: rms(&|m| {
            (m.partner_speed - m.speed) / (0.5 * (m.partner_speed + m.speed)).max(1e-9)
        }),
        mean_speed_m_s: matches
            .iter()
            .map(|m| 0.5 * (m.speed + m.partner_speed))
            .sum::<f64>()
            / n,
    })
}

/// Pools the spreads of several paths, weighting each by its matched samples (RMS values are
/// pooled as RMS; medians and lap times as matched-sample-weighted means).
pub fn pool_spreads(spreads: &[LapSpread]) -> Option<LapSpread> {
    let n: f64 = spreads.iter().map(|s| s.matched as f64).sum();
    if !(n > 0.0) {
        return None;
    }
    let mean = |f: &dyn Fn(&LapSpread) -> f64| {
        spreads.iter().map(|s| s.matched as f64 * f(s)).sum::<f64>() / n
    };
    let rms = |f: &dyn Fn(&LapSpread) -> f64| mean(&|s| f(s).powi(2)).sqrt();
    Some(LapSpread {
        lap_time_s: mean(&|s| s.lap_time_s),
        lap_time_rel_std: rms(&|s| s.lap_time_rel_std),
        matched: n as usize,
        matched_fraction: mean(&|s| s.matched_fraction),
        position_rms_m: rms(&|s| s.position_rms_m),
        position_median_m: mean(&|s| s.position_median_m),
        horizontal_rms_m: rms(&|s| s.horizontal_rms_m),
        vertical_rms_m: rms(&|s| s.vertical_rms_m),
        speed_diff_rms_m_s: rms(&|s| s.speed_diff_rms_m_s),
        relative_speed_diff_rms: rms(&|s| s.relative_speed_diff_rms),
        mean_speed_m_s: mean(&|s| s.mean_speed_m_s),
    })
}

/// Heading against course: the sideslip `ψ − χ` (ψ the yaw of body x, χ the direction of the
/// horizontal velocity) and its least-squares line on the course rate χ̇. A pilot who turns
/// the camera into a turn before the drone's velocity follows gives a positive slope: the
/// heading leads the course by that many seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sideslip {
    pub mean_deg: f64,
    pub std_deg: f64,
    /// Line of sideslip \[rad\] on course rate \[rad/s\]: slope in seconds.
    pub on_course_rate: LinearFit,
}

/// Samples of (course rate χ̇ \[rad/s\], sideslip ψ − χ \[rad\]) at `rate_hz` where the horizontal
/// speed is at least `min_speed_m_s` (the course is undefined at hover).
pub fn sideslip_samples(
    traj: &dyn Trajectory,
    rate_hz: f64,
    min_speed_m_s: f64,
) -> Vec<(f64, f64)> {
    let (t0, t1) = (traj.start_s(), traj.end_s());
    let n = ((t1 - t0) * rate_hz).floor().max(0.0) as usize;
    (0..=n)
        .filter_map(|k| {
            let s = traj.state(t0 + k as f64 / rate_hz);
            let (v, a) = (s.velocity_m_s, s.acceleration_m_s2);
            let vh2 = v.x * v.x + v.y * v.y;
            if vh2 < min_speed_m_s * min_speed_m_s {
                return None;
            }
            let x = s.orientation * Vector3::x();
            let slip = (x.y.atan2(x.x) - v.y.atan2(v.x) + std::f64::consts::PI)
                .rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            Some(((v.x * a.y - v.y * a.x) / vh2, slip))
        })
        .collect()
}

/// [`Sideslip`] of a set of samples from [`sideslip_samples`].
pub fn sideslip(samples: &[(f64, f64)]) -> Option<Sideslip> {
    let rate: Vec<f64> = samples.iter().map(|s| s.0).collect();
    let slip: Vec<f64> = samples.iter().map(|s| s.1).collect();
    let fit = fit_line(&rate, &slip)?;
    let n = slip.len() as f64;
    let mean = slip.iter().sum::<f64>() / n;
    Some(Sideslip {
        mean_deg: mean.to_degrees(),
        std_deg: fit.y_std.to_degrees(),
        on_course_rate: fit,
    })
}

/// Smallest horizontal speed of a sideslip sample \[m/s\].
pub const SIDESLIP_MIN_SPEED_M_S: f64 = 2.0;

/// The lap spread of one sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceLaps {
    pub name: String,
    pub duration_s: f64,
    /// `None` when the flight holds no repeated lap.
    pub spread: Option<LapSpread>,
    /// `None` when it is never faster than [`SIDESLIP_MIN_SPEED_M_S`].
    pub sideslip: Option<Sideslip>,
}

/// What `identify-laps --trajectories` measures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LapIdentification {
    pub source: PathBuf,
    pub config: LapConfig,
    pub spline: SplineConfig,
    pub sequences: Vec<SequenceLaps>,
    /// The lap flights (matched fraction at least [`LapConfig::min_matched_fraction`]), pooled
    /// ([`pool_spreads`]).
    pub pooled: Option<LapSpread>,
    /// Their names.
    pub pooled_sequences: Vec<String>,
    /// The sideslip of the lap flights, pooled.
    pub pooled_sideslip: Option<Sideslip>,
    pub method: String,
}

/// Measures the successive-lap spread of every `<sequence>/groundtruth.txt` under `dir` (or
/// those named in `only`) on the simulator's spline fit.
pub fn identify_laps(
    dir: &Path,
    only: Option<&[String]>,
    config: &LapConfig,
    spline: &SplineConfig,
    jobs: usize,
) -> Result<LapIdentification> {
    if !(config.sample_rate_hz > 0.0 && config.sample_rate_hz.is_finite()) {
        return Err(DataError::Config(format!(
            "sample_rate_hz must be positive, got {}",
            config.sample_rate_hz
        )));
    }
    let files = trajectory_files(dir, only)?;
    let per = parallel_map(&files, jobs, |(name, file)| {
        let (traj, _) = fit_file(file, spline)?;
        let slip = sideslip_samples(&traj, config.sample_rate_hz, SIDESLIP_MIN_SPEED_M_S);
        Ok((
            SequenceLaps {
                name: name.clone(),
                duration_s: traj.end_s() - traj.start_s(),
                spread: successive_lap_spread(&path_samples(&traj, config.sample_rate_hz), config),
                sideslip: sideslip(&slip),
            },
            slip,
        ))
    })?;
    let sequences: Vec<SequenceLaps> = per.iter().map(|(s, _)| s.clone()).collect();
    let laps: Vec<&SequenceLaps> = sequences
        .iter()
        .filter(|s| {
            s.spread
                .is_some_and(|l| l.matched_fraction >= config.min_matched_fraction)
        })
        .collect();
    let spreads: Vec<LapSpread> = laps.iter().filter_map(|s| s.spread).collect();
    let pooled_slip: Vec<(f64, f64)> = per
        .iter()
        .filter(|(s, _)| laps.iter().any(|l| l.name == s.name))
        .flat_map(|(_, slip)| slip.iter().copied())
        .collect();
    Ok(LapIdentification {
        source: dir.to_path_buf(),
        config: config.clone(),
        spline: spline.clone(),
        pooled: pool_spreads(&spreads),
        pooled_sequences: laps.iter().map(|s| s.name.clone()).collect(),
        pooled_sideslip: sideslip(&pooled_slip),
        sequences,
        method: format!(
            "spline fit of each ground truth sampled at {} Hz; each sample's partner one lap later is the closest point (same direction of travel, within ±{:.0} % of the median lap time, at most {} m away) of the path one lap on; spread = distance to it (horizontal / vertical parts), speed spread = partner speed − sample speed; the first {} lap(s) (take-off) are not compared; pooled over the flights with at least {:.0} % of their samples matched",
            config.sample_rate_hz,
            100.0 * config.lap_time_window,
            config.max_match_m,
            config.skip_first_laps,
            100.0 * config.min_matched_fraction
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_fit_recovers_slope_intercept_and_correlation() {
        let x: Vec<f64> = (0..100).map(|i| i as f64 * 0.1).collect();
        let y: Vec<f64> = x.iter().map(|x| 2.0 - 0.3 * x).collect();
        let f = fit_line(&x, &y).unwrap();
        assert!((f.slope + 0.3).abs() < 1e-12 && (f.intercept - 2.0).abs() < 1e-12);
        assert!((f.corr + 1.0).abs() < 1e-12 && (f.r2 - 1.0).abs() < 1e-12);
        // y = x + alternating ±1: corr = σ_x / √(σ_x² + 1), slope 1 (the noise is orthogonal).
        let y2: Vec<f64> = x
            .iter()
            .enumerate()
            .map(|(i, x)| x + if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let f2 = fit_line(&x, &y2).unwrap();
        let sx = f2.x_std;
        let want = sx / (sx * sx + 1.0).sqrt();
        assert!((f2.corr - want).abs() < 0.01, "{} vs {want}", f2.corr);
        assert!(fit_line(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]).is_none());
        assert!(fit_line(&[1.0, 2.0], &[1.0, 2.0]).is_none());
    }

    /// A circle of radius r at speed ω r, offset by `dz(lap)` in height on lap k: the spread
    /// between successive laps is |dz(k+1) − dz(k)| vertical, zero horizontal, and the lap time
    /// 2π/ω.
    #[test]
    fn lap_spread_of_circles_with_known_offsets() {
        let (r, om) = (5.0, 1.0);
        let rate = 50.0;
        let laps = 6.0;
        let n = (laps * std::f64::consts::TAU / om * rate) as usize;
        // Height steps by 0.2 m per lap, linearly in phase: successive laps are 0.2 m apart.
        let samples: Vec<PathSample> = (0..n)
            .map(|k| {
                let t = k as f64 / rate;
                let th = om * t;
                let dz = 0.2 * th / std::f64::consts::TAU;
                (
                    t,
                    Vector3::new(r * th.cos(), r * th.sin(), 2.0 + dz),
                    Vector3::new(
                        -r * om * th.sin(),
                        r * om * th.cos(),
                        0.2 * om / std::f64::consts::TAU,
                    ),
                )
            })
            .collect();
        let s = successive_lap_spread(&samples, &LapConfig::default()).unwrap();
        assert!(
            (s.lap_time_s - std::f64::consts::TAU / om).abs() < 0.01,
            "{s:?}"
        );
        // The closest point is 0.2 m straight up (the path's slope is 0.0064, negligible).
        assert!((s.position_rms_m - 0.2).abs() < 0.002, "{s:?}");
        assert!(
            (s.vertical_rms_m - 0.2).abs() < 0.002 && s.horizontal_rms_m < 0.01,
            "{s:?}"
        );
        assert!(s.relative_speed_diff_rms < 1e-3, "{s:?}");
        assert!(s.matched_fraction > 0.95, "{s:?}");
    }
}
