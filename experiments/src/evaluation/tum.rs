//! Strict TUM trajectory reader with evo's acceptance rules.
//!
//! evo (`tools/file_interface.py`) skips a UTF-8 BOM and every line that starts with `#`, then
//! splits the rest with `csv.reader(delimiter=' ')` and requires 8 fields per row:
//! `timestamp tx ty tz qx qy qz qw` (seconds, metres, Hamilton quaternion, w last). So a double
//! space, a leading or trailing space, a tab or an empty line makes evo fail; this reader fails
//! on the same lines, but says which line and why. It is stricter than evo in one way: values
//! must be finite numbers (evo would carry a NaN through to NaN statistics).
//!
//! `icd_data::formats::tum::read_tum` differs on purpose: it accepts runs of blanks and commas
//! but requires increasing stamps and unit quaternions, which suits data ingestion. APE must
//! accept exactly what `evo_ape` accepts, so estimator trajectories are read here.
//!
//! Timestamps are not required to increase: evo accepts unsorted and duplicated stamps (it then
//! switches to a linear search), and [`crate::evaluation::ape`] reproduces that. The quaternion is
//! normalised, as evo does when it builds rotation matrices; a zero quaternion is an error.

use crate::error::{ExpError, Result};
use icd_data::PoseSample;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use std::path::Path;

const FIELD_NAMES: [&str; 8] = ["timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"];

/// Reads a TUM trajectory file. Errors name the file, the 1-based line and the problem.
pub fn read_tum(path: &Path) -> Result<Vec<PoseSample>> {
    let bytes = std::fs::read(path).map_err(|e| ExpError::io(path, e))?;
    let text = std::str::from_utf8(&bytes).map_err(|e| {
        // Name the line of the first invalid byte, counting newlines before it.
        let line = bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1;
        ExpError::parse(path, line, "not valid UTF-8 text")
    })?;
    parse_tum(text, path)
}

/// Parses TUM text; `path` is only used in error messages.
pub fn parse_tum(text: &str, path: &Path) -> Result<Vec<PoseSample>> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut poses = Vec::new();
    // `split('\n')` rather than `lines()`: a final newline must not count as an empty line,
    // but an empty line anywhere else must be reported, as evo fails on it.
    let mut lines: Vec<&str> = text.split('\n').collect();
    if lines.last() == Some(&"") {
        lines.pop();
    }
    for (i, raw) in lines.iter().enumerate() {
        let line_no = i + 1;
        let line = raw.strip_suffix('\r').unwrap_or(raw);
        if line.starts_with('#') {
            continue;
        }
        poses.push(parse_line(line, line_no, path)?);
    }
    if poses.is_empty() {
        return Err(ExpError::File {
            path: path.into(),
            message: "no poses (only comments or empty): a TUM trajectory needs at least one \
                      `timestamp tx ty tz qx qy qz qw` line"
                .into(),
        });
    }
    Ok(poses)
}

fn parse_line(line: &str, line_no: usize, path: &Path) -> Result<PoseSample> {
    let err = |m: String| ExpError::parse(path, line_no, m);
    if line.is_empty() {
        return Err(err(
            "empty line; TUM rows need 8 single-space separated fields \
                        (evo rejects empty lines too)"
                .into(),
        ));
    }
    if line.contains('\t') {
        return Err(err(
            "tab character; TUM fields are separated by single spaces (evo splits on ' ')".into(),
        ));
    }
    let fields: Vec<&str> = line.split(' ').collect();
    if fields.len() != 8 {
        let hint = if line.ends_with(' ') {
            " (trailing space)"
        } else if line.starts_with(' ') {
            " (leading space)"
        } else if line.contains("  ") {
            " (double space)"
        } else {
            ""
        };
        return Err(err(format!(
            "expected 8 fields `timestamp tx ty tz qx qy qz qw`, found {}{hint}",
            fields.len()
        )));
    }
    let mut v = [0.0f64; 8];
    for (k, f) in fields.iter().enumerate() {
        if f.is_empty() {
            return Err(err(format!(
                "empty field {} ({}) (double space?)",
                k + 1,
                FIELD_NAMES[k]
            )));
        }
        let x: f64 = f.parse().map_err(|_| {
            err(format!(
                "field {} ({}) is not a number: {f:?}",
                k + 1,
                FIELD_NAMES[k]
            ))
        })?;
        if !x.is_finite() {
            return Err(err(format!(
                "field {} ({}) is not finite: {f:?}",
                k + 1,
                FIELD_NAMES[k]
            )));
        }
        v[k] = x;
    }
    let q = Quaternion::new(v[7], v[4], v[5], v[6]);
    if q.norm() < 1e-12 {
        return Err(err(
            "quaternion (qx qy qz qw) is zero; it is not a rotation".into(),
        ));
    }
    Ok(PoseSample {
        t_s: v[0],
        position_m: Vector3::new(v[1], v[2], v[3]),
        orientation: UnitQuaternion::from_quaternion(q),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<Vec<PoseSample>> {
        parse_tum(s, Path::new("t.tum"))
    }

    fn line_of(e: ExpError) -> (usize, String) {
        match e {
            ExpError::Parse { line, message, .. } => (line, message),
            other => panic!("expected a parse error, got {other}"),
        }
    }

    #[test]
    fn reads_comments_bom_crlf_and_normalises_quaternions() {
        let s = "\u{feff}# header\r\n1.5 1 2 3 0 0 0 2\r\n#c\n2.5 -1 0 0.5 0 0 1 0\n";
        let p = parse(s).unwrap();
        assert_eq!(p.len(), 2);
        assert_eq!(p[0].t_s, 1.5);
        assert_eq!(p[0].position_m, Vector3::new(1.0, 2.0, 3.0));
        assert!((p[0].orientation.w - 1.0).abs() < 1e-15);
        assert!((p[1].orientation.k - 1.0).abs() < 1e-15);
    }

    #[test]
    fn rejects_what_evo_rejects_and_names_the_line() {
        let ok = "0 0 0 0 0 0 0 1\n";
        let cases = [
            (format!("{ok}1 0 0 0 0 0 0 1 \n"), 2, "trailing space"),
            (format!("{ok}1  0 0 0 0 0 0 1\n"), 2, "double space"),
            (format!("{ok}1\t0 0 0 0 0 0 1\n"), 2, "tab"),
            (format!("{ok}\n{ok}"), 2, "empty line"),
            (format!("{ok}{ok}1 0 0 0 0 0 1\n"), 3, "found 7"),
            (
                format!("{ok}1 0 x 0 0 0 0 1\n"),
                2,
                "field 3 (ty) is not a number",
            ),
            (format!("{ok}1 0 0 nan 0 0 0 1\n"), 2, "not finite"),
            (format!("{ok}1 0 0 0 0 0 0 0\n"), 2, "quaternion"),
        ];
        for (text, line, needle) in cases {
            let (l, m) = line_of(parse(&text).unwrap_err());
            assert_eq!(l, line, "{text:?}: {m}");
            assert!(m.contains(needle), "{text:?}: {m}");
        }
    }

    #[test]
    fn comment_only_file_is_an_error_naming_the_file() {
        let e = parse("# nothing\n").unwrap_err();
        assert!(matches!(e, ExpError::File { .. }));
        assert!(e.to_string().starts_with("t.tum: no poses"));
    }

    #[test]
    fn round_trips_the_workspace_writer() {
        let dir = std::env::temp_dir().join(format!("exp-tum-{}", std::process::id()));
        let path = dir.join("x.tum");
        let poses = vec![PoseSample {
            t_s: 12.25,
            position_m: Vector3::new(0.5, -1.25, 2.0),
            orientation: UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3),
        }];
        icd_data::formats::tum::write_tum(&path, &poses, &["# test"]).unwrap();
        let back = read_tum(&path).unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].t_s, 12.25);
        assert!((back[0].position_m - poses[0].position_m).norm() < 1e-7);
        assert!(back[0].orientation.angle_to(&poses[0].orientation) < 1e-8);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
