//! TUM trajectory format: `timestamp tx ty tz qx qy qz qw` per line, exactly 8 single-space
//! separated fields (evo parses with `csv.reader(delimiter=' ')`, so no double spaces, no tabs,
//! no trailing space). Lines starting with `#` are comments.

use super::write_atomic;
use super::uzh::push_pose_fields;
use crate::error::Result;
use crate::types::PoseSample;
use std::path::Path;

/// Writes a TUM trajectory that `evo_ape tum` accepts. Comment lines must start with `#`.
pub fn write_tum(path: &Path, poses: &[PoseSample], comment_lines: &[&str]) -> Result<()> {
    let mut s = String::with_capacity(poses.len() * 110);
    for line in comment_lines {
        debug_assert!(line.starts_with('#'));
        s.push_str(line);
        s.push('\n');
    }
    for p in poses {
        push_pose_fields(&mut s, p);
    }
    write_atomic(path, s.as_bytes())
}
