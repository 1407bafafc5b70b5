//! TUM trajectory format: `timestamp tx ty tz qx qy qz qw` per line, exactly 8 single-space
//! separated fields (evo parses with `csv.reader(delimiter=' ')`, so no double spaces, no tabs,
//! no trailing space). Lines starting with `#` are comments.
//!
//! The reader is more lenient than the writer about separators (runs of blanks, commas, CRLF)
//! but strict about content: exactly 8 columns, finite numbers, increasing timestamps, unit
//! quaternions.

use super::uzh::{GroundtruthLayout, push_pose_fields, read_pose_table};
use super::{Loaded, ReadOptions, comment_block, write_atomic};
use crate::error::Result;
use crate::types::PoseSample;
use std::path::Path;

/// Writes a TUM trajectory that `evo_ape tum` accepts. Comment lines must start with `#`.
pub fn write_tum(path: &Path, poses: &[PoseSample], comment_lines: &[&str]) -> Result<()> {
    let mut s = comment_block(comment_lines, poses.len() * 110);
    for p in poses {
        push_pose_fields(&mut s, p);
    }
    write_atomic(path, s.as_bytes())
}

/// Reads a TUM trajectory (8 columns, seconds), strictly.
pub fn read_tum(path: &Path) -> Result<Vec<PoseSample>> {
    Ok(read_tum_with(path, &ReadOptions::default())?.data)
}

/// [`read_tum`] with options, returning timing statistics and problems found.
pub fn read_tum_with(path: &Path, opts: &ReadOptions) -> Result<Loaded<Vec<PoseSample>>> {
    read_pose_table(path, opts, Some(GroundtruthLayout::V3))
}
