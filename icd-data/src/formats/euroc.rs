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
//! Ground truth next to a flat `imu0.csv` is usually a TUM file (`groundtruth.txt`).

use super::uzh::read_imu_table;
use super::{Loaded, ReadOptions, TimeUnit};
use crate::error::Result;
use crate::types::ImuSample;
use std::path::Path;

/// Reads an EuRoC `imu0/data.csv` (or a flat `imu0.csv`) strictly.
pub fn read_imu(path: &Path) -> Result<Vec<ImuSample>> {
    Ok(read_imu_with(path, &ReadOptions::default())?.data)
}

/// [`read_imu`] with options, returning timing statistics and problems found.
pub fn read_imu_with(path: &Path, opts: &ReadOptions) -> Result<Loaded<Vec<ImuSample>>> {
    read_imu_table(path, opts, TimeUnit::Nanoseconds)
}
