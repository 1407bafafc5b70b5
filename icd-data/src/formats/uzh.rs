//! UZH-FPV text formats.
//!
//! * `imu.txt`: `# id timestamp ang_vel_x ang_vel_y ang_vel_z lin_acc_x lin_acc_y lin_acc_z`
//!   (s, rad/s, m/s², gravity included).
//! * `groundtruth.txt`: v3 `# timestamp tx ty tz qx qy qz qw`; older releases `# id timestamp …`.
//! * `images.txt`: `# id timestamp image_name`.
//!
//! This file holds the writers; the writers emit exactly the published layout (space-separated,
//! `#` header, LF), with an optional leading comment block (the simulator's banner).

use super::write_atomic;
use crate::error::Result;
use crate::types::{ImuSample, PoseSample};
use std::fmt::Write as _;
use std::path::Path;

fn header_block(comment_lines: &[&str]) -> String {
    let mut s = String::new();
    for line in comment_lines {
        debug_assert!(line.starts_with('#'));
        s.push_str(line);
        s.push('\n');
    }
    s
}

/// Writes `imu.txt` in the UZH-FPV layout. Ids count from 0.
pub fn write_imu(path: &Path, samples: &[ImuSample], comment_lines: &[&str]) -> Result<()> {
    let mut s = header_block(comment_lines);
    s.reserve(samples.len() * 110);
    s.push_str("# id timestamp ang_vel_x ang_vel_y ang_vel_z lin_acc_x lin_acc_y lin_acc_z\n");
    for (i, m) in samples.iter().enumerate() {
        let (g, a) = (&m.gyro_rad_s, &m.acc_m_s2);
        // 1 µs and 1e-7 resolution: far below the sensor noise, and enough for the
        // noise-free integration check (1 cm over 10 s).
        let _ = writeln!(
            s,
            "{i} {:.6} {:.7} {:.7} {:.7} {:.7} {:.7} {:.7}",
            m.t_s, g.x, g.y, g.z, a.x, a.y, a.z
        );
    }
    write_atomic(path, s.as_bytes())
}

/// Writes a v3 `groundtruth.txt` (`# timestamp tx ty tz qx qy qz qw`).
pub fn write_groundtruth(path: &Path, poses: &[PoseSample], comment_lines: &[&str]) -> Result<()> {
    let mut s = header_block(comment_lines);
    s.reserve(poses.len() * 110);
    s.push_str("# timestamp tx ty tz qx qy qz qw\n");
    for p in poses {
        push_pose_fields(&mut s, p);
    }
    write_atomic(path, s.as_bytes())
}

/// Appends `t tx ty tz qx qy qz qw\n` with single spaces (also the TUM layout).
pub(crate) fn push_pose_fields(s: &mut String, p: &PoseSample) {
    let q = p.orientation.quaternion();
    let _ = writeln!(
        s,
        "{:.6} {:.7} {:.7} {:.7} {:.9} {:.9} {:.9} {:.9}",
        p.t_s, p.position_m.x, p.position_m.y, p.position_m.z, q.i, q.j, q.k, q.w
    );
}

/// Writes `images.txt` (`# id timestamp image_name`) for the given frame times.
pub fn write_images(path: &Path, frame_times_s: &[f64], image_names: &[String], comment_lines: &[&str]) -> Result<()> {
    assert_eq!(frame_times_s.len(), image_names.len(), "one name per frame");
    let mut s = header_block(comment_lines);
    s.push_str("# id timestamp image_name\n");
    for (i, (t, name)) in frame_times_s.iter().zip(image_names).enumerate() {
        let _ = writeln!(s, "{i} {t:.6} {name}");
    }
    write_atomic(path, s.as_bytes())
}
