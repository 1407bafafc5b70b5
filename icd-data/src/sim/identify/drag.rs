//! Rotor-drag identification: body motion sampled from a spline fitted to real ground truth,
//! the least-squares line of body specific force on body velocity per axis
//! ([`identify_drag`]), pooled per environment, and the same signature measured on a simulated
//! dataset's accelerometer ([`simulated_drag_signature`]).
//!
//! It measures; it must not change a simulator default.

use super::{LinearFit, check_sample_rate, fit_file, fit_line, parallel_map, trajectory_files};
use crate::dataset::read_groundtruth;
use crate::error::{DataError, Result};
use crate::sim::racing::Environment;
use crate::sim::spline::{FitReport, SplineConfig};
use crate::sim::trajectory::Trajectory;
use crate::types::ImuSample;
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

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
        let states = crate::sim::synth::read_state(&d.join("groundtruth_state.txt"))?;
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
    check_sample_rate(config.sample_rate_hz)?;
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
