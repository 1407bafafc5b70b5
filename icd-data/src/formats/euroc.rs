//! EuRoC ASL (MAV) formats.
//!
//! * `imu0/data.csv`: `#timestamp [ns],w_RS_S_x,w_RS_S_y,w_RS_S_z,a_RS_S_x,a_RS_S_y,a_RS_S_z`
//!   (integer nanoseconds, rad/s, m/s², gyro first). Timestamps are parsed as integers: an
//!   `f64` holds a 19-digit nanosecond count only to ~256 ns. A spreadsheet round trip writes
//!   them as `1.40363657975856E+018` and appends junk rows; that is rejected, naming the first
//!   bad line, unless [`ReadOptions::clean_spreadsheet_damage`] is set.
//! * `state_groundtruth_estimate0/data.csv`: ns, position, quaternion **w x y z**, velocity,
//!   biases; read by [`super::uzh::read_groundtruth`] (layout detected from header / 17 columns).
//!
//! * `camN/data.csv`: `#timestamp [ns],filename`, one line per camera image; the file names
//!   are relative to `camN/data/` ([`read_camera_list`]). The calibration beside it,
//!   `camN/sensor.yaml`, is read by [`super::camera_yaml`].
//!
//! Ground truth next to a flat `imu0.csv` is usually a TUM file (`groundtruth.txt`).

use super::uzh::read_imu_table;
use super::validate::{check_increasing, stream_stats};
use super::{Loaded, ReadOptions, TableScan, TextFile, TimeParser, TimeUnit};
use crate::error::Result;
use crate::types::ImuSample;
use std::path::Path;

/// One line of a camera's `data.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraListEntry {
    pub t_s: f64,
    /// File name as listed, relative to the camera's `data/` directory.
    pub file_name: String,
    /// 1-based line in `data.csv`.
    pub line: usize,
}

/// Reads a camera's `data.csv` (`#timestamp [ns],filename`) strictly: two columns, integer
/// nanosecond timestamps that strictly increase, a file name on every line. Does not look at
/// the image files (the sequence loader checks they exist).
pub fn read_camera_list(path: &Path) -> Result<Loaded<Vec<CameraListEntry>>> {
    let file = TextFile::read(path)?;
    let mut scan = TableScan::new(&file, ReadOptions::default());
    scan.first_data_line()?;
    let mut times = TimeParser::new(TimeUnit::Nanoseconds, ReadOptions::default());
    let mut out: Vec<CameraListEntry> = Vec::new();
    scan.for_each_row(|no, f| {
        if f.len() != 2 {
            return Err(file.parse_error(
                no,
                format!(
                    "expected 2 columns (timestamp [ns], filename), found {}",
                    f.len()
                ),
            ));
        }
        let t_s = times.parse(&file, no, f[0])?;
        if f[1].is_empty() {
            return Err(file.parse_error(no, "column filename is empty"));
        }
        check_increasing(&file, no, t_s, out.last().map(|e| (e.t_s, e.line)))?;
        out.push(CameraListEntry {
            t_s,
            file_name: f[1].to_string(),
            line: no,
        });
        Ok(())
    })?;
    let t: Vec<f64> = out.iter().map(|e| e.t_s).collect();
    let lines: Vec<usize> = out.iter().map(|e| e.line).collect();
    let (stats, gaps) = stream_stats(path, &t, &lines);
    let mut problems = scan.problems;
    problems.extend(gaps);
    Ok(Loaded {
        data: out,
        stats,
        problems,
    })
}

/// Reads an EuRoC `imu0/data.csv` (or a flat `imu0.csv`) strictly.
pub fn read_imu(path: &Path) -> Result<Vec<ImuSample>> {
    Ok(read_imu_with(path, &ReadOptions::default())?.data)
}

/// [`read_imu`] with options, returning timing statistics and problems found.
pub fn read_imu_with(path: &Path, opts: &ReadOptions) -> Result<Loaded<Vec<ImuSample>>> {
    read_imu_table(path, opts, TimeUnit::Nanoseconds)
}
