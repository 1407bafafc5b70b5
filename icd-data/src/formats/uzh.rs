//! UZH-FPV text formats.
//!
//! * `imu.txt`: `# id timestamp ang_vel_x ang_vel_y ang_vel_z lin_acc_x lin_acc_y lin_acc_z`
//!   (s, rad/s, m/s², gravity included).
//! * `groundtruth.txt`: v3 `# timestamp tx ty tz qx qy qz qw`; older releases `# id timestamp …`.
//! * `images.txt`: `# id timestamp image_name` (also the Snapdragon release's `left_images.txt`
//!   and `right_images.txt`); names are relative to the sequence directory (`img/image_0_0.png`).
//!
//! Writers emit exactly the published layout (space-separated, `#` header, LF), with an
//! optional leading comment block (the simulator's banner).
//!
//! Readers accept what is found in the wild: headers with or without `#` (a first line
//! `timestamp tx ty …` is a header, not data), CRLF or LF, runs of spaces/tabs or commas as
//! separators, any number of decimals, and for `groundtruth.txt` the v3, the older `id`-first
//! and the TUM layouts (and EuRoC's `state_groundtruth_estimate0/data.csv`, see
//! [`read_groundtruth`]). They validate column count, finiteness, strictly increasing
//! timestamps and unit quaternions; a failure names file, line and problem.

use super::fixed::{push_fields, push_fixed, push_u64};
use super::validate::{
    FullScaleCheck, SampleOrder, check_increasing, check_rotation_step, stream_stats,
    unit_quaternion,
};
use super::{
    Loaded, ReadOptions, TableScan, TextFile, TimeParser, TimeUnit, comment_block, parse_f64,
    parse_u64, write_atomic,
};
use super::{Problem, ProblemKind};
use crate::error::{DataError, Result};
use crate::types::{ImuSample, PoseSample};
use nalgebra::Vector3;
use std::path::Path;

const IMU_COLUMNS: [&str; 6] = [
    "ang_vel_x",
    "ang_vel_y",
    "ang_vel_z",
    "lin_acc_x",
    "lin_acc_y",
    "lin_acc_z",
];

/// Reads a UZH-FPV `imu.txt` (`id timestamp ang_vel_xyz lin_acc_xyz`, gyro first; the `id`
/// column may be absent), strictly.
pub fn read_imu(path: &Path) -> Result<Vec<ImuSample>> {
    Ok(read_imu_with(path, &ReadOptions::default())?.data)
}

/// [`read_imu`] with options, returning timing statistics and problems found.
pub fn read_imu_with(path: &Path, opts: &ReadOptions) -> Result<Loaded<Vec<ImuSample>>> {
    read_imu_table(path, opts, TimeUnit::Seconds)
}

/// The IMU table reader behind UZH-FPV `imu.txt` (seconds, optional id column) and EuRoC
/// `imu0/data.csv` (integer ns, no id). Both store the gyroscope before the accelerometer.
pub(crate) fn read_imu_table(
    path: &Path,
    opts: &ReadOptions,
    unit: TimeUnit,
) -> Result<Loaded<Vec<ImuSample>>> {
    let file = TextFile::read(path)?;
    let mut scan = TableScan::new(&file, *opts);
    let (_, first) = scan.first_data_line()?;
    // The id column is there when the header says so, or (headerless) when there are 8 columns.
    let with_id = match &scan.header {
        Some((_, names)) if names.first().is_some_and(|n| n == "id") => true,
        Some((_, names)) if names.first().is_some_and(|n| n.starts_with("timestamp")) => false,
        _ => first.len() == 8 && unit == TimeUnit::Seconds,
    };
    let expected = if with_id { 8 } else { 7 };
    let layout = if with_id {
        "id timestamp ang_vel_x ang_vel_y ang_vel_z lin_acc_x lin_acc_y lin_acc_z"
    } else {
        "timestamp gyro_x gyro_y gyro_z acc_x acc_y acc_z"
    };
    if let Some((hl, names)) = &scan.header
        && names.len() != expected
    {
        return Err(file.parse_error(
            *hl,
            format!(
                "header has {} columns; an IMU file has {expected} ({layout})",
                names.len()
            ),
        ));
    }
    let mut times = TimeParser::new(unit, *opts);
    let mut order = SampleOrder::new(*opts);
    let mut full_scale = FullScaleCheck::new(*opts);
    let mut out: Vec<ImuSample> = Vec::with_capacity(file.text.len() / 80);
    let mut lines: Vec<usize> = Vec::with_capacity(file.text.len() / 80);
    let off = usize::from(with_id);
    scan.for_each_row(|no, f| {
        if f.len() != expected {
            return Err(file.parse_error(
                no,
                format!("expected {expected} columns ({layout}), found {}", f.len()),
            ));
        }
        if with_id {
            parse_u64(&file, no, f[0], "id")?;
        }
        let t_s = times.parse(&file, no, f[off])?;
        let mut v = [0.0; 6];
        for (k, x) in v.iter_mut().enumerate() {
            *x = parse_f64(&file, no, f[off + 1 + k], IMU_COLUMNS[k])?;
        }
        let sample = ImuSample {
            t_s,
            gyro_rad_s: Vector3::new(v[0], v[1], v[2]),
            acc_m_s2: Vector3::new(v[3], v[4], v[5]),
        };
        if !full_scale.admit(&file, no, sample.gyro_rad_s.norm(), sample.acc_m_s2.norm())? {
            return Ok(());
        }
        // A dropped line is still parsed in full: a malformed line is an error either way.
        if !order.admit(&file, no, t_s, previous(&out, &lines, |s| s.t_s))? {
            return Ok(());
        }
        out.push(sample);
        lines.push(no);
        Ok(())
    })?;
    let mut problems = scan.problems;
    problems.extend(times.into_problem(&file));
    problems.extend(order.into_problems(&file));
    problems.extend(full_scale.into_problems(&file));
    let plausibility = imu_plausibility(path, &out, &lines);
    let mut loaded = with_stream_stats(path, out, &lines, |s| s.t_s, problems);
    loaded.problems.extend(plausibility);
    Ok(loaded)
}

/// The time and line of the last row kept, for [`check_increasing`]: derived from what was
/// read so far rather than tracked beside it.
fn previous<T>(rows: &[T], lines: &[usize], t_s: impl Fn(&T) -> f64) -> Option<(f64, usize)> {
    Some((t_s(rows.last()?), *lines.last()?))
}

/// What every timed reader returns: its rows, the timing statistics of their times, and the
/// problems found so far followed by the stream's gaps.
fn with_stream_stats<T>(
    path: &Path,
    rows: Vec<T>,
    lines: &[usize],
    t_s: impl Fn(&T) -> f64,
    mut problems: Vec<Problem>,
) -> Loaded<Vec<T>> {
    let t: Vec<f64> = rows.iter().map(t_s).collect();
    let (stats, gaps) = stream_stats(path, &t, lines);
    problems.extend(gaps);
    Loaded {
        data: rows,
        stats,
        problems,
    }
}

/// Usable-but-suspicious IMU content, as problems: gyro/accelerometer columns that look
/// swapped (the "gyroscope" reading ~g in the median while the "accelerometer" reads ~0).
/// Readings beyond the full scale are not usable: `FullScaleCheck` refuses (or drops) them.
fn imu_plausibility(path: &Path, samples: &[ImuSample], _lines: &[usize]) -> Vec<Problem> {
    let mut problems = Vec::new();
    if !samples.is_empty() {
        // Medians: a few wild readings must not hide (or fake) a swap.
        let median = |f: &dyn Fn(&ImuSample) -> f64| {
            let mut v: Vec<f64> = samples.iter().map(f).collect();
            let mid = v.len() / 2;
            *v.select_nth_unstable_by(mid, f64::total_cmp).1
        };
        let gyro = median(&|s| s.gyro_rad_s.norm());
        let acc = median(&|s| s.acc_m_s2.norm());
        if (7.0..13.0).contains(&gyro) && acc < 3.0 {
            problems.push(Problem {
                file: path.to_path_buf(),
                line: None,
                kind: ProblemKind::Implausible,
                message: format!(
                    "the gyroscope columns have median |ω| = {gyro:.2} (gravity-like) and the accelerometer columns median |f| = {acc:.2}: are gyro and accelerometer swapped? (this format stores the gyroscope first)"
                ),
            });
        }
    }
    problems
}

pub use super::validate::{MAX_ACC_M_S2, MAX_GYRO_RAD_S};

/// Layout of a ground-truth file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GroundtruthLayout {
    /// UZH-FPV v3 and TUM: `timestamp tx ty tz qx qy qz qw` (seconds).
    V3,
    /// Older UZH-FPV releases: `id timestamp tx ty tz qx qy qz qw` (seconds).
    WithId,
    /// EuRoC `state_groundtruth_estimate0/data.csv`: `timestamp[ns], p xyz, q wxyz, v xyz,
    /// b_w xyz, b_a xyz` (17 columns; velocity and biases are validated and dropped).
    EurocState,
}

impl GroundtruthLayout {
    fn columns(self) -> usize {
        match self {
            GroundtruthLayout::V3 => 8,
            GroundtruthLayout::WithId => 9,
            GroundtruthLayout::EurocState => 17,
        }
    }

    fn describe(self) -> &'static str {
        match self {
            GroundtruthLayout::V3 => "timestamp tx ty tz qx qy qz qw",
            GroundtruthLayout::WithId => "id timestamp tx ty tz qx qy qz qw",
            GroundtruthLayout::EurocState => {
                "EuRoC state: timestamp[ns] p_xyz q_wxyz v_xyz bw_xyz ba_xyz"
            }
        }
    }
}

/// Reads a ground-truth trajectory, detecting the layout from the header (if any) or else the
/// column count: 8 → v3/TUM, 9 → `id` first, 17 → EuRoC state estimate (ns). Strict options.
pub fn read_groundtruth(path: &Path) -> Result<Vec<PoseSample>> {
    Ok(read_groundtruth_with(path, &ReadOptions::default())?.data)
}

/// [`read_groundtruth`] with options, returning timing statistics and problems found.
pub fn read_groundtruth_with(path: &Path, opts: &ReadOptions) -> Result<Loaded<Vec<PoseSample>>> {
    read_pose_table(path, opts, None)
}

/// The pose reader behind `groundtruth.txt`, TUM files and EuRoC state ground truth.
/// `forced` fixes the layout (TUM) instead of detecting it.
pub(crate) fn read_pose_table(
    path: &Path,
    opts: &ReadOptions,
    forced: Option<GroundtruthLayout>,
) -> Result<Loaded<Vec<PoseSample>>> {
    let file = TextFile::read(path)?;
    let mut scan = TableScan::new(&file, *opts);
    let (first_line, first) = scan.first_data_line()?;
    let from_header = scan.header.as_ref().and_then(|(_, names)| {
        let n0 = names.first()?;
        if n0 == "id" {
            Some(GroundtruthLayout::WithId)
        } else if names.iter().any(|n| n.starts_with("p_rs_r_x"))
            || (n0.contains("[ns]") && names.len() == 17)
        {
            Some(GroundtruthLayout::EurocState)
        } else if n0.starts_with("timestamp") && names.len() == 8 {
            Some(GroundtruthLayout::V3)
        } else {
            None
        }
    });
    let layout = match forced.or(from_header) {
        Some(l) => l,
        None => match first.len() {
            8 => GroundtruthLayout::V3,
            9 => GroundtruthLayout::WithId,
            17 => GroundtruthLayout::EurocState,
            n => {
                return Err(file.parse_error(
                    first_line,
                    format!(
                        "expected 8 columns (timestamp tx ty tz qx qy qz qw), 9 (id timestamp …) or 17 (EuRoC state), found {n}"
                    ),
                ));
            }
        },
    };
    let expected = layout.columns();
    let unit = if layout == GroundtruthLayout::EurocState {
        TimeUnit::Nanoseconds
    } else {
        TimeUnit::Seconds
    };
    let mut times = TimeParser::new(unit, *opts);
    let mut order = SampleOrder::new(*opts);
    let mut out: Vec<PoseSample> = Vec::with_capacity(file.text.len() / 80);
    let mut lines: Vec<usize> = Vec::with_capacity(file.text.len() / 80);
    const NAMES: [&str; 7] = ["tx", "ty", "tz", "qx", "qy", "qz", "qw"];
    const EUROC_NAMES: [&str; 16] = [
        "p_x", "p_y", "p_z", "q_w", "q_x", "q_y", "q_z", "v_x", "v_y", "v_z", "bw_x", "bw_y",
        "bw_z", "ba_x", "ba_y", "ba_z",
    ];
    scan.for_each_row(|no, f| {
        if f.len() != expected {
            return Err(file.parse_error(
                no,
                format!(
                    "expected {expected} columns ({}), found {}",
                    layout.describe(),
                    f.len()
                ),
            ));
        }
        let (t_s, position, xyzw) = match layout {
            GroundtruthLayout::V3 | GroundtruthLayout::WithId => {
                let off = usize::from(layout == GroundtruthLayout::WithId);
                if off == 1 {
                    parse_u64(&file, no, f[0], "id")?;
                }
                let t = times.parse(&file, no, f[off])?;
                let mut v = [0.0; 7];
                for (k, x) in v.iter_mut().enumerate() {
                    *x = parse_f64(&file, no, f[off + 1 + k], NAMES[k])?;
                }
                (t, Vector3::new(v[0], v[1], v[2]), [v[3], v[4], v[5], v[6]])
            }
            GroundtruthLayout::EurocState => {
                let t = times.parse(&file, no, f[0])?;
                let mut v = [0.0; 16];
                for (k, x) in v.iter_mut().enumerate() {
                    *x = parse_f64(&file, no, f[1 + k], EUROC_NAMES[k])?;
                }
                (t, Vector3::new(v[0], v[1], v[2]), [v[4], v[5], v[6], v[3]])
            }
        };
        let orientation = unit_quaternion(&file, no, xyzw)?;
        if !order.admit(&file, no, t_s, previous(&out, &lines, |s| s.t_s))? {
            return Ok(());
        }
        if let Some(last) = out.last() {
            check_rotation_step(&file, no, &last.orientation, &orientation)?;
        }
        out.push(PoseSample {
            t_s,
            position_m: position,
            orientation,
        });
        lines.push(no);
        Ok(())
    })?;
    let mut problems = scan.problems;
    problems.extend(times.into_problem(&file));
    problems.extend(order.into_problems(&file));
    Ok(with_stream_stats(path, out, &lines, |s| s.t_s, problems))
}

/// One line of `images.txt`.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageEntry {
    pub id: u64,
    pub t_s: f64,
    pub image_name: String,
    /// 1-based line of the entry in the file, for errors about the image it names.
    pub line: usize,
}

/// Reads `images.txt` (`id timestamp image_name`): ids are non-negative integers, timestamps
/// strictly increase, the image name is required (trailing blanks, as in the published files,
/// are ignored).
pub fn read_images(path: &Path) -> Result<Loaded<Vec<ImageEntry>>> {
    let file = TextFile::read(path)?;
    let mut scan = TableScan::new(&file, ReadOptions::default());
    scan.first_data_line()?;
    // Same seconds-vs-nanoseconds sanity check as imu.txt and groundtruth.txt: a camera
    // timestamp in integer nanoseconds would otherwise pass (it still increases) and put the
    // frames ~1e9 s away from the IMU.
    let mut times = TimeParser::new(TimeUnit::Seconds, ReadOptions::default());
    let mut out = Vec::new();
    let mut lines = Vec::new();
    scan.for_each_row(|no, f| {
        if f.len() != 3 {
            return Err(file.parse_error(
                no,
                format!(
                    "expected 3 columns (id timestamp image_name), found {}",
                    f.len()
                ),
            ));
        }
        let id = parse_u64(&file, no, f[0], "id")?;
        let t_s = times.parse(&file, no, f[1])?;
        check_increasing(
            &file,
            no,
            t_s,
            previous(&out, &lines, |e: &ImageEntry| e.t_s),
        )?;
        out.push(ImageEntry {
            id,
            t_s,
            image_name: f[2].to_string(),
            line: no,
        });
        lines.push(no);
        Ok(())
    })?;
    Ok(with_stream_stats(
        path,
        out,
        &lines,
        |e| e.t_s,
        scan.problems,
    ))
}

/// Writes `imu.txt` in the UZH-FPV layout. Ids count from 0.
pub fn write_imu(path: &Path, samples: &[ImuSample], comment_lines: &[&str]) -> Result<()> {
    let mut s = comment_block(comment_lines, samples.len() * 110);
    s.push_str("# id timestamp ang_vel_x ang_vel_y ang_vel_z lin_acc_x lin_acc_y lin_acc_z\n");
    for (i, m) in samples.iter().enumerate() {
        let (g, a) = (&m.gyro_rad_s, &m.acc_m_s2);
        // `{i} {t:.6} {gyro:.7}×3 {acc:.7}×3`: 1 µs and 1e-7 resolution, far below the sensor
        // noise, and enough for the noise-free integration check (1 cm over 10 s).
        push_u64(&mut s, i as u64);
        push_fields(
            &mut s,
            &[
                (m.t_s, 6),
                (g.x, 7),
                (g.y, 7),
                (g.z, 7),
                (a.x, 7),
                (a.y, 7),
                (a.z, 7),
            ],
        );
    }
    write_atomic(path, s.as_bytes())
}

/// Writes a v3 `groundtruth.txt` (`# timestamp tx ty tz qx qy qz qw`).
pub fn write_groundtruth(path: &Path, poses: &[PoseSample], comment_lines: &[&str]) -> Result<()> {
    let mut s = comment_block(comment_lines, poses.len() * 110);
    s.push_str("# timestamp tx ty tz qx qy qz qw\n");
    for p in poses {
        push_pose_fields(&mut s, p);
    }
    write_atomic(path, s.as_bytes())
}

/// Appends `t tx ty tz qx qy qz qw\n` with single spaces (also the TUM layout).
pub(crate) fn push_pose_fields(s: &mut String, p: &PoseSample) {
    // `{t:.6} {t_xyz:.7}×3 {q_xyzw:.9}×4`.
    let q = p.orientation.quaternion();
    push_fixed(s, p.t_s, 6);
    push_fields(
        s,
        &[
            (p.position_m.x, 7),
            (p.position_m.y, 7),
            (p.position_m.z, 7),
            (q.i, 9),
            (q.j, 9),
            (q.k, 9),
            (q.w, 9),
        ],
    );
}

/// Writes `images.txt` (`# id timestamp image_name`) for the given frame times; one image
/// name per frame time, or a configuration error.
pub fn write_images(
    path: &Path,
    frame_times_s: &[f64],
    image_names: &[String],
    comment_lines: &[&str],
) -> Result<()> {
    if frame_times_s.len() != image_names.len() {
        return Err(DataError::Config(format!(
            "{}: {} frame times but {} image names (one name per frame)",
            path.display(),
            frame_times_s.len(),
            image_names.len()
        )));
    }
    let mut s = comment_block(comment_lines, frame_times_s.len() * 40);
    s.push_str("# id timestamp image_name\n");
    for (i, (t, name)) in frame_times_s.iter().zip(image_names).enumerate() {
        push_u64(&mut s, i as u64);
        s.push(' ');
        push_fixed(&mut s, *t, 6);
        s.push(' ');
        s.push_str(name);
        s.push('\n');
    }
    write_atomic(path, s.as_bytes())
}
