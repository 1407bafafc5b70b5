//! The simulator's feature-track file `features.txt`: one line per observation,
//! `timestamp feature_id x y u v vx vy` (VINS-Fusion front-end output form: undistorted
//! normalized coordinates, distorted pixels, normalized-plane velocity [1/s]).
//! Frames (including frames with no features, e.g. blackouts) are listed in `images.txt`;
//! an observation's timestamp must be one of those frame times.

use super::write_atomic;
use crate::error::Result;
use crate::types::CameraFrame;
use std::fmt::Write as _;
use std::path::Path;

/// Column header of `features.txt`.
pub const FEATURES_HEADER: &str = "# timestamp feature_id x y u v vx vy";

/// Writes `features.txt` for the given frames.
pub fn write_features(path: &Path, frames: &[CameraFrame], comment_lines: &[&str]) -> Result<()> {
    let n: usize = frames.iter().map(|f| f.features.len()).sum();
    let mut s = String::with_capacity(n * 90 + 200);
    for line in comment_lines {
        debug_assert!(line.starts_with('#'));
        s.push_str(line);
        s.push('\n');
    }
    s.push_str(FEATURES_HEADER);
    s.push('\n');
    for f in frames {
        for o in &f.features {
            let _ = writeln!(
                s,
                "{:.6} {} {:.7} {:.7} {:.3} {:.3} {:.5} {:.5}",
                f.t_s, o.id, o.x, o.y, o.u_px, o.v_px, o.vx_per_s, o.vy_per_s
            );
        }
    }
    write_atomic(path, s.as_bytes())
}
