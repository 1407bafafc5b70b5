//! The simulator's feature-track file `features.txt`: one line per observation,
//! `timestamp feature_id x y u v vx vy` (VINS-Fusion front-end output form: undistorted
//! normalized coordinates, distorted pixels, normalized-plane velocity \[1/s\]).
//! Frames (including frames with no features, e.g. blackouts) are listed in `images.txt`;
//! an observation's timestamp must be one of those frame times.

use super::fixed::{push_fields, push_fixed, push_u64};
use super::{ReadOptions, TableScan, TextFile, comment_block, parse_f64, parse_u64, write_atomic};
use crate::error::Result;
use crate::types::{CameraFrame, FeatureObservation};
use std::collections::HashSet;
use std::path::Path;

/// Two times closer than this are the same frame. Both files are written with 1 µs
/// resolution, so equal frames parse to equal values; the margin only absorbs rounding.
const FRAME_TIME_TOLERANCE_S: f64 = 0.5e-6;

/// Column header of `features.txt`.
pub const FEATURES_HEADER: &str = "# timestamp feature_id x y u v vx vy";

/// Writes `features.txt` for the given frames.
pub fn write_features(path: &Path, frames: &[CameraFrame], comment_lines: &[&str]) -> Result<()> {
    let n: usize = frames.iter().map(|f| f.features.len()).sum();
    let mut s = comment_block(comment_lines, n * 90 + FEATURES_HEADER.len() + 1);
    s.push_str(FEATURES_HEADER);
    s.push('\n');
    // Row layout: `{t:.6} {id} {x:.7} {y:.7} {u:.3} {v:.3} {vx:.5} {vy:.5}`. The frame time is
    // formatted once per frame, not once per observation.
    let mut t = String::new();
    for f in frames {
        t.clear();
        push_fixed(&mut t, f.t_s, 6);
        for o in &f.features {
            s.push_str(&t);
            s.push(' ');
            push_u64(&mut s, o.id);
            push_fields(
                &mut s,
                &[
                    (o.x, 7),
                    (o.y, 7),
                    (o.u_px, 3),
                    (o.v_px, 3),
                    (o.vx_per_s, 5),
                    (o.vy_per_s, 5),
                ],
            );
        }
    }
    write_atomic(path, s.as_bytes())
}

/// Reads `features.txt` and attaches each observation to its frame. `frame_times_s` are the
/// frame times from `images.txt` (strictly increasing); every frame is returned, with no
/// features when none were observed. Errors (naming the line): wrong column count, non-finite
/// values, observation times that decrease or match no frame, a feature id twice in a frame.
pub fn read_features(path: &Path, frame_times_s: &[f64]) -> Result<Vec<CameraFrame>> {
    let file = TextFile::read(path)?;
    let mut frames: Vec<CameraFrame> = frame_times_s
        .iter()
        .map(|&t_s| CameraFrame {
            t_s,
            features: Vec::new(),
        })
        .collect();
    let mut scan = TableScan::new(&file, ReadOptions::default());
    // A features file with a header and no observations is valid (e.g. all frames blacked out).
    if let Err(e) = scan.first_data_line() {
        return match e {
            crate::DataError::Layout { .. } if scan.header.is_some() => Ok(frames),
            e => Err(e),
        };
    }
    const NAMES: [&str; 6] = ["x", "y", "u", "v", "vx", "vy"];
    let mut frame = 0usize;
    let mut ids_in_frame: HashSet<u64> = HashSet::new();
    scan.for_each_row(|no, f| {
        if f.len() != 8 {
            let names = &FEATURES_HEADER[2..];
            let msg = format!("expected 8 columns ({names}), found {}", f.len());
            return Err(file.parse_error(no, msg));
        }
        let t = parse_f64(&file, no, f[0], "timestamp")?;
        let id = parse_u64(&file, no, f[1], "feature_id")?;
        let mut v = [0.0; 6];
        for (k, x) in v.iter_mut().enumerate() {
            *x = parse_f64(&file, no, f[2 + k], NAMES[k])?;
        }
        // Observations come frame by frame: advance to the frame at t, never back.
        let start = frame;
        while frame < frames.len() && frames[frame].t_s < t - FRAME_TIME_TOLERANCE_S {
            frame += 1;
        }
        if frame != start {
            ids_in_frame.clear();
        }
        match frames.get(frame) {
            Some(fr) if (fr.t_s - t).abs() <= FRAME_TIME_TOLERANCE_S => {}
            _ => {
                let before = frames
                    .get(frame)
                    .is_some_and(|fr| t < fr.t_s - FRAME_TIME_TOLERANCE_S);
                let what = if frame == start && before {
                    "is earlier than the previous observation's frame, or matches no frame of images.txt"
                } else {
                    "matches no frame time of images.txt"
                };
                return Err(file.invalid(no, format!("observation time {t} s {what}")));
            }
        }
        if !ids_in_frame.insert(id) {
            let msg = format!("feature id {id} appears twice in the frame at {t} s");
            return Err(file.invalid(no, msg));
        }
        frames[frame].features.push(FeatureObservation {
            id,
            x: v[0],
            y: v[1],
            u_px: v[2],
            v_px: v[3],
            vx_per_s: v[4],
            vy_per_s: v[5],
        });
        Ok(())
    })?;
    Ok(frames)
}
