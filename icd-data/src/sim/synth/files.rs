//! One simulated sequence on disk: [`write_sequence`] writes its directory (IMU, ground truth,
//! ground-truth state, frame times, feature tracks, calibration, `sim.json`; every file
//! atomic and labelled simulated), [`read_state`] reads `groundtruth_state.txt` back.
//!
//! Formats only; it must not simulate anything.

use super::*;

/// Writes one simulated sequence into `dir` (created if needed). Every file is atomic.
pub fn write_sequence(dir: &Path, seq: &SimulatedSequence) -> Result<()> {
    fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    let id_line = format!(
        "# sequence {} (seed {}{}), trajectory: {}",
        seq.name,
        seq.meta.seed,
        if seq.meta.ideal {
            ", ideal sensors"
        } else {
            ""
        },
        match &seq.meta.trajectory {
            TrajectoryMeta::BuiltinLap { .. } => "built-in racing lap".to_string(),
            TrajectoryMeta::GroundTruthSpline { file, .. } =>
                format!("spline fitted to {}", file.display()),
        }
    );
    let header = [SIMULATED_BANNER, id_line.as_str()];
    uzh::write_imu(&dir.join("imu.txt"), &seq.imu, &header)?;
    uzh::write_groundtruth(&dir.join("groundtruth.txt"), &seq.groundtruth, &header)?;
    write_state(&dir.join("groundtruth_state.txt"), seq, &header)?;
    let times: Vec<f64> = seq.frames.iter().map(|f| f.t_s).collect();
    let names: Vec<String> = (0..seq.frames.len())
        .map(|i| format!("sim/frame_{i:06}"))
        .collect();
    let no_image = "# no image files exist: image_name is a placeholder; the simulated camera's feature tracks are in features.txt";
    uzh::write_images(
        &dir.join("images.txt"),
        &times,
        &names,
        &[SIMULATED_BANNER, id_line.as_str(), no_image],
    )?;
    write_features(&dir.join("features.txt"), &seq.frames, &header)?;
    let calibration = SequenceCalibration {
        camera: Some(seq.camera.clone()),
        imu: Some(seq.imu_nominal),
        imu_sensor_model: seq.imu_sensor_noise.clone(),
    };
    write_calibration(&dir.join(CALIBRATION_FILE), &calibration)?;
    let json = serde_json::to_string_pretty(&seq.meta)
        .map_err(|e| DataError::Config(format!("sim.json: {e}")))?;
    write_atomic(&dir.join("sim.json"), json.as_bytes())
}

fn write_state(path: &Path, seq: &SimulatedSequence, header: &[&str]) -> Result<()> {
    let mut s = comment_block(header, seq.groundtruth.len() * 120);
    s.push_str("# timestamp vx vy vz bax bay baz bgx bgy bgz\n");
    let t0 = seq.imu.first().map_or(0.0, |m| m.t_s);
    let rate = seq.meta.config.imu.rate_hz;
    for (p, v) in seq.groundtruth.iter().zip(&seq.velocities) {
        let k = (((p.t_s - t0) * rate).round() as usize).min(seq.biases.len().saturating_sub(1));
        let b = seq.biases.get(k).copied().unwrap_or(BiasSample {
            accel_m_s2: Vector3::zeros(),
            gyro_rad_s: Vector3::zeros(),
        });
        // `{t:.6} {v_xyz:.7}×3 {ba_xyz:.9}×3 {bg_xyz:.9}×3`.
        push_fixed(&mut s, p.t_s, 6);
        let (ba, bg) = (&b.accel_m_s2, &b.gyro_rad_s);
        push_fields(
            &mut s,
            &[
                (v.x, 7),
                (v.y, 7),
                (v.z, 7),
                (ba.x, 9),
                (ba.y, 9),
                (ba.z, 9),
                (bg.x, 9),
                (bg.y, 9),
                (bg.z, 9),
            ],
        );
    }
    write_atomic(path, s.as_bytes())
}

/// One row of `groundtruth_state.txt`: the simulator's truth beside the pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateSample {
    pub t_s: f64,
    /// True world velocity \[m/s\].
    pub velocity_m_s: Vector3<f64>,
    /// Accelerometer and gyroscope biases in effect \[m/s², rad/s\].
    pub accel_bias_m_s2: Vector3<f64>,
    pub gyro_bias_rad_s: Vector3<f64>,
}

/// Reads a simulated sequence's `groundtruth_state.txt`
/// (`timestamp vx vy vz bax bay baz bgx bgy bgz`), strictly: ten finite columns, strictly
/// increasing times; errors name file and line.
pub fn read_state(path: &Path) -> Result<Vec<StateSample>> {
    use crate::formats::{ReadOptions, TableScan, TextFile, parse_f64};
    const COLUMNS: [&str; 10] = [
        "timestamp",
        "vx",
        "vy",
        "vz",
        "bax",
        "bay",
        "baz",
        "bgx",
        "bgy",
        "bgz",
    ];
    let file = TextFile::read(path)?;
    let mut scan = TableScan::new(&file, ReadOptions::default());
    scan.first_data_line()?;
    let mut out: Vec<StateSample> = Vec::new();
    let mut prev_line = 0usize;
    scan.for_each_row(|no, f| {
        if f.len() != COLUMNS.len() {
            return Err(file.parse_error(
                no,
                format!(
                    "expected {} columns ({}), found {}",
                    COLUMNS.len(),
                    COLUMNS.join(" "),
                    f.len()
                ),
            ));
        }
        let mut v = [0.0; 10];
        for (k, x) in v.iter_mut().enumerate() {
            *x = parse_f64(&file, no, f[k], COLUMNS[k])?;
        }
        if let Some(p) = out.last()
            && !(v[0] > p.t_s)
        {
            return Err(file.invalid(
                no,
                format!(
                    "timestamp {} s is not after {} s (line {prev_line})",
                    v[0], p.t_s
                ),
            ));
        }
        prev_line = no;
        out.push(StateSample {
            t_s: v[0],
            velocity_m_s: Vector3::new(v[1], v[2], v[3]),
            accel_bias_m_s2: Vector3::new(v[4], v[5], v[6]),
            gyro_bias_rad_s: Vector3::new(v[7], v[8], v[9]),
        });
        Ok(())
    })?;
    Ok(out)
}
