//! File formats: strict readers (each error names file, line and problem) and atomic writers.
//!
//! Camera calibration files (EuRoC `sensor.yaml`, Kalibr `camchain-imucam-*.yaml`) are read by
//! [`camera_yaml`] through a strict reader of the YAML subset they are written in (`yaml`).
//!
//! Readers are hand-written line parsers rather than polars: polars' CSV reader silently shifts
//! columns on a double space and cannot name the offending line (measured on
//! polars 0.55), and a 20-line tokenizer is as fast.
//! Writers go through [`write_atomic`], so a crash or an error never leaves a partial file.
//!
//! This module also owns what every reader shares: the line tokenizer (`TextFile`,
//! `split_fields`), number parsing with line-accurate errors, the reader options
//! ([`ReadOptions`]) and the "problems found" that are reported rather than rejected
//! ([`Problem`], see [`validate`]).

pub mod camera_yaml;
pub mod euroc;
pub mod features;
pub(crate) mod fixed;
pub mod tum;
pub mod uzh;
pub mod validate;
pub(crate) mod yaml;

use crate::error::{DataError, Result};
use serde::{Deserialize, Serialize};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

pub use validate::{Problem, ProblemKind, StreamStats};

/// Options of every reader. The default is strict: anything unusual is an error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReadOptions {
    /// Repair what a spreadsheet round trip does to a CSV log (default `false`): skip junk
    /// lines (empty fields such as `,,,,,,`, or text rows such as `Step: 0.005`) and accept
    /// integer-nanosecond timestamps written in scientific notation (`1.40363657975856E+018`),
    /// whose digits are taken exactly (no `f64` rounding; the precision lost by the
    /// spreadsheet stays lost). Every repair is reported as a [`Problem`].
    pub clean_spreadsheet_damage: bool,
    /// Drop IMU and ground-truth samples whose timestamp repeats or goes back (default
    /// `false`: such a file is an error), keeping the first of a repeated time and every
    /// sample after the last kept one. Each dropped sample is reported as a [`Problem`] with
    /// its line. Real logs have them: `ansfl-quadrotor/horizontal_path_13/imu.txt` repeats
    /// the timestamp of line 4805 on line 4806.
    pub drop_nonincreasing_samples: bool,
    /// Drop IMU samples beyond a drone IMU's full scale (|ω| > 35 rad/s = 2000 °/s or |f| >
    /// 160 m/s² ≈ 16 g; default `false`: such a sample is an error naming its line). Each
    /// dropped sample is reported as a [`Problem`]; the interval is integrated from its
    /// neighbours. Real logs have them: bit errors, corrupted USB packets.
    pub drop_implausible_samples: bool,
}

impl ReadOptions {
    /// True when no repair is enabled.
    pub fn is_strict(&self) -> bool {
        *self == ReadOptions::default()
    }
}

/// The command-line form of [`ReadOptions`], shared by every command that loads data
/// (`#[command(flatten)]` it into a clap parser). Both repairs are opt-in; without them a
/// damaged file is an error naming file and line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::Args)]
pub struct ReadArgs {
    /// Repair spreadsheet damage (junk lines, timestamps in scientific notation) and report it,
    /// instead of rejecting the file.
    #[arg(long)]
    pub clean_spreadsheet_damage: bool,
    /// Drop IMU / ground-truth samples whose timestamp repeats or goes back, and report each
    /// (file:line), instead of rejecting the file.
    #[arg(long)]
    pub drop_nonincreasing_samples: bool,
    /// Drop IMU samples beyond a drone IMU's full scale (|ω| > 2000 °/s, |f| > 16 g) and report
    /// each (file:line), instead of rejecting the file.
    #[arg(long)]
    pub drop_implausible_samples: bool,
}

impl ReadArgs {
    /// The reader options these flags select.
    pub fn options(&self) -> ReadOptions {
        ReadOptions {
            clean_spreadsheet_damage: self.clean_spreadsheet_damage,
            drop_nonincreasing_samples: self.drop_nonincreasing_samples,
            drop_implausible_samples: self.drop_implausible_samples,
        }
    }
}

/// A text file read whole into memory, for line-by-line parsing with 1-based line numbers.
///
/// Reading the whole file and splitting in memory is what makes the readers fast
/// (≥ 1 M lines/s, see `examples/bench_parse.rs`): no per-line allocation, no buffered-reader
/// overhead. Invalid UTF-8 (binary garbage) is rejected up front, naming the line it is on.
pub(crate) struct TextFile {
    pub path: PathBuf,
    pub text: String,
}

impl TextFile {
    pub fn read(path: &Path) -> Result<TextFile> {
        let bytes = fs::read(path).map_err(|e| DataError::io(path, e))?;
        match String::from_utf8(bytes) {
            Ok(mut text) => {
                // A UTF-8 byte-order mark (Windows editors, spreadsheet exports) is not data.
                if text.starts_with('\u{feff}') {
                    text.drain(..'\u{feff}'.len_utf8());
                }
                Ok(TextFile {
                    path: path.to_path_buf(),
                    text,
                })
            }
            Err(e) => {
                let good = e.utf8_error().valid_up_to();
                let bytes = e.as_bytes();
                let line = bytes[..good].iter().filter(|&&b| b == b'\n').count() + 1;
                Err(DataError::Parse {
                    path: path.to_path_buf(),
                    line,
                    message: format!(
                        "not a text file: invalid UTF-8 byte 0x{:02x} at byte offset {good} (binary data?)",
                        bytes[good]
                    ),
                })
            }
        }
    }

    /// Non-blank lines as `(1-based line number, line without CR/LF and surrounding blanks)`.
    pub fn lines(&self) -> impl Iterator<Item = (usize, &str)> {
        self.text
            .split('\n')
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty())
    }

    pub fn parse_error(&self, line: usize, message: impl Into<String>) -> DataError {
        DataError::Parse {
            path: self.path.clone(),
            line,
            message: message.into(),
        }
    }

    pub fn invalid(&self, line: usize, message: impl Into<String>) -> DataError {
        DataError::Invalid {
            path: self.path.clone(),
            line,
            message: message.into(),
        }
    }

    pub fn layout(&self, message: impl Into<String>) -> DataError {
        DataError::Layout {
            path: self.path.clone(),
            message: message.into(),
        }
    }
}

/// Splits one line into fields. A line containing a comma is comma-separated (fields trimmed,
/// empty fields kept so they can be reported); otherwise fields are separated by runs of
/// spaces or tabs. `out` is cleared first; reusing it avoids an allocation per line.
pub(crate) fn split_fields<'a>(line: &'a str, out: &mut Vec<&'a str>) {
    out.clear();
    if line.contains(',') {
        out.extend(line.split(',').map(str::trim));
    } else {
        out.extend(line.split_ascii_whitespace());
    }
}

/// True when the line looks like a column header rather than data: it starts with a letter
/// (`timestamp tx ty …`, `id timestamp …`) and its first field is not a number. `nan` or
/// `inf` start with a letter but are numbers: such a line is data (and then rejected as not
/// finite), never silently taken for a header.
pub(crate) fn looks_like_header(line: &str) -> bool {
    if !line.chars().next().is_some_and(|c| c.is_ascii_alphabetic()) {
        return false;
    }
    let first = line
        .split(|c: char| c == ',' || c.is_ascii_whitespace())
        .next()
        .unwrap_or("");
    first.parse::<f64>().is_err()
}

/// The names of a header line (`#` removed, split like data), lower-cased.
pub(crate) fn header_names(line: &str) -> Vec<String> {
    let body = line.trim_start_matches('#').trim();
    let mut v = Vec::new();
    split_fields(body, &mut v);
    v.iter().map(|s| s.to_ascii_lowercase()).collect()
}

/// Parses a finite `f64` field, with an error message naming the column.
pub(crate) fn parse_f64(file: &TextFile, line: usize, field: &str, column: &str) -> Result<f64> {
    if field.is_empty() {
        return Err(file.parse_error(line, format!("column {column} is empty")));
    }
    match field.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(v) => Err(file.parse_error(
            line,
            format!("column {column}: {v} is not a finite number (`{field}`)"),
        )),
        Err(_) => Err(file.parse_error(
            line,
            format!("column {column}: `{}` is not a number", shorten(field)),
        )),
    }
}

/// Parses an unsigned integer id field.
pub(crate) fn parse_u64(file: &TextFile, line: usize, field: &str, column: &str) -> Result<u64> {
    field.parse::<u64>().map_err(|_| {
        file.parse_error(
            line,
            format!(
                "column {column}: `{}` is not a non-negative integer",
                shorten(field)
            ),
        )
    })
}

/// Keeps error messages readable when a field is a screenful of garbage.
pub(crate) fn shorten(s: &str) -> String {
    if s.chars().count() <= 40 {
        s.to_string()
    } else {
        format!("{}…", s.chars().take(40).collect::<String>())
    }
}

/// Writes `contents` to `path` atomically: the bytes go to a temporary file in the same
/// directory, which is flushed and then renamed over `path`. Readers never see a partial file.
pub fn write_atomic(path: &Path, contents: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    let tmp = temp_path(path);
    let result = (|| {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(contents)?;
        f.sync_all()?;
        fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = fs::remove_file(&tmp);
        DataError::io(path, e)
    })
}

/// Writes `value` as pretty JSON with a final newline, atomically. `what` names the content
/// in the (unlikely) serialisation error.
pub(crate) fn write_json<T: Serialize>(path: &Path, value: &T, what: &str) -> Result<()> {
    let mut s = serde_json::to_string_pretty(value).map_err(|e| DataError::Layout {
        path: path.to_path_buf(),
        message: format!("cannot serialise {what}: {e}"),
    })?;
    s.push('\n');
    write_atomic(path, s.as_bytes())
}

/// Reads a JSON file. A malformed file is a parse error at the line serde stopped at, with
/// `invalid` (e.g. "not a valid calibration.json") leading the message.
pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &Path, invalid: &str) -> Result<T> {
    let text = fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| DataError::Parse {
        path: path.to_path_buf(),
        line: e.line(),
        message: format!("{invalid}: {e}"),
    })
}

/// `dir/.name.PID.tmp`: hidden, unique per process, and on the same file system as the target.
fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// The leading `#` comment lines of a written file, one per line, in a string with room for
/// `capacity` more bytes (the writer's rows). Comment lines must start with `#`: readers skip
/// `#` lines, and anything else would be read as data.
pub(crate) fn comment_block(comment_lines: &[&str], capacity: usize) -> String {
    let mut s =
        String::with_capacity(capacity + comment_lines.iter().map(|l| l.len() + 1).sum::<usize>());
    for line in comment_lines {
        debug_assert!(line.starts_with('#'));
        s.push_str(line);
        s.push('\n');
    }
    s
}

/// Header line every simulated file starts with, so the data is labelled wherever it goes.
pub const SIMULATED_BANNER: &str =
    "# SIMULATED DATA written by the icd-data simulator (not a real recording); see sim.json";

/// What a reader returns besides its data: timing statistics of the stream and the problems
/// found (gaps, repairs). See [`validate`].
#[derive(Debug, Clone)]
pub struct Loaded<T> {
    pub data: T,
    pub stats: StreamStats,
    pub problems: Vec<Problem>,
}

/// At most this many skipped lines are listed one by one; the rest are summarised.
const MAX_SKIPPED_LISTED: usize = 50;

/// One pass over a table file: comments, header and junk handling shared by every reader.
///
/// * `#` lines are comments; a comment whose first name is `timestamp…` or `id` is the header
///   (the last one before the data wins, so a banner comment may precede it).
/// * A first non-comment line that starts with a letter is a header without `#`.
/// * Any later line starting with a letter, and any line whose fields are all empty, is junk:
///   an error, or with `clean_spreadsheet_damage` skipped and reported. With that option a line
///   with some empty fields is skipped too (strictly it fails as "column … is empty").
///
/// `row` gets the 1-based line number and the fields of each data line.
pub(crate) struct TableScan<'f> {
    pub file: &'f TextFile,
    pub opts: ReadOptions,
    pub problems: Vec<Problem>,
    /// Header names (lower-case, `#` removed) and the header's line, when one was found.
    pub header: Option<(usize, Vec<String>)>,
    skipped: usize,
}

impl<'f> TableScan<'f> {
    pub fn new(file: &'f TextFile, opts: ReadOptions) -> Self {
        TableScan {
            file,
            opts,
            problems: Vec::new(),
            header: None,
            skipped: 0,
        }
    }

    /// Finds the header (if any) without consuming data: layout detection needs it, and the
    /// first data line's column count, before parsing. Returns `(line, fields)` of the first
    /// data line, or an error for an empty / header-only file.
    pub fn first_data_line(&mut self) -> Result<(usize, Vec<&'f str>)> {
        let mut fields = Vec::new();
        let mut seen_data_or_header = false;
        for (no, line) in self.file.lines() {
            if line.starts_with('#') {
                let names = header_names(line);
                if names
                    .first()
                    .is_some_and(|n| n.starts_with("timestamp") || n == "id")
                {
                    self.header = Some((no, names));
                }
                continue;
            }
            if !seen_data_or_header && looks_like_header(line) {
                self.header = Some((no, header_names(line)));
                seen_data_or_header = true;
                continue;
            }
            split_fields(line, &mut fields);
            if self.opts.clean_spreadsheet_damage && fields.iter().any(|f| f.is_empty()) {
                continue;
            }
            return Ok((no, fields));
        }
        Err(match &self.header {
            Some((l, _)) => self
                .file
                .layout(format!("header only (line {l}), no data lines")),
            None => self
                .file
                .layout("no data lines (empty file or comments only)"),
        })
    }

    /// Calls `row` for every data line (after the header). Fields are reused between calls.
    pub fn for_each_row(
        &mut self,
        mut row: impl FnMut(usize, &[&'f str]) -> Result<()>,
    ) -> Result<usize> {
        let file = self.file;
        let mut fields: Vec<&'f str> = Vec::with_capacity(24);
        let header_line = self.header.as_ref().map(|(l, _)| *l).unwrap_or(0);
        let mut rows = 0usize;
        for (no, line) in file.lines() {
            if line.starts_with('#') || no <= header_line {
                continue;
            }
            split_fields(line, &mut fields);
            let all_empty = fields.iter().all(|f| f.is_empty());
            let some_empty = fields.iter().any(|f| f.is_empty());
            let text = looks_like_header(line);
            if all_empty || text || (self.opts.clean_spreadsheet_damage && some_empty) {
                if !self.opts.clean_spreadsheet_damage {
                    let what = if all_empty {
                        "a line of empty fields"
                    } else {
                        "a text line in the data"
                    };
                    return Err(file.parse_error(
                        no,
                        format!(
                            "{what} (`{}`; spreadsheet residue?) — remove it or read with the clean-spreadsheet-damage option",
                            shorten(line)
                        ),
                    ));
                }
                self.skipped += 1;
                if self.skipped <= MAX_SKIPPED_LISTED {
                    self.problems.push(Problem {
                        file: file.path.clone(),
                        line: Some(no),
                        kind: ProblemKind::SkippedLine,
                        message: format!("skipped junk line `{}`", shorten(line)),
                    });
                }
                continue;
            }
            row(no, &fields)?;
            rows += 1;
        }
        if self.skipped > MAX_SKIPPED_LISTED {
            self.problems.push(Problem {
                file: file.path.clone(),
                line: None,
                kind: ProblemKind::SkippedLine,
                message: format!("{} junk lines skipped in all", self.skipped),
            });
        }
        Ok(rows)
    }
}

/// Largest plausible timestamp in seconds (~ year 5138 as Unix time). A larger value in a
/// seconds column is almost surely nanoseconds.
const MAX_SECONDS: f64 = 1e11;

/// Unit of a file's timestamp column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum TimeUnit {
    /// Decimal seconds (UZH-FPV, TUM).
    Seconds,
    /// Integer nanoseconds (EuRoC ASL).
    Nanoseconds,
}

/// Parses timestamps of one file, remembering repairs for a single summary problem.
pub(crate) struct TimeParser {
    pub unit: TimeUnit,
    pub clean: bool,
    repaired: usize,
    first_repaired_line: usize,
}

impl TimeParser {
    pub fn new(unit: TimeUnit, opts: ReadOptions) -> Self {
        TimeParser {
            unit,
            clean: opts.clean_spreadsheet_damage,
            repaired: 0,
            first_repaired_line: 0,
        }
    }

    /// The timestamp in seconds.
    pub fn parse(&mut self, file: &TextFile, line: usize, field: &str) -> Result<f64> {
        match self.unit {
            TimeUnit::Seconds => {
                let t = parse_f64(file, line, field, "timestamp")?;
                if t.abs() > MAX_SECONDS {
                    return Err(file.parse_error(
                        line,
                        format!(
                            "timestamp {field} is not plausible in seconds (> {MAX_SECONDS:e} s, year 5000+): nanoseconds in a seconds column?"
                        ),
                    ));
                }
                Ok(t)
            }
            TimeUnit::Nanoseconds => {
                if let Ok(ns) = field.parse::<u64>() {
                    return Ok(ns_to_s(ns));
                }
                let floating = !field.is_empty()
                    && field.bytes().all(|b| {
                        b.is_ascii_digit() || matches!(b, b'.' | b'e' | b'E' | b'+' | b'-')
                    });
                if !floating {
                    return Err(file.parse_error(
                        line,
                        format!(
                            "column timestamp: `{}` is not an integer nanosecond timestamp",
                            shorten(field)
                        ),
                    ));
                }
                // Only the spreadsheet form is repaired: an exponent, or a fraction of zeros
                // (`1403636579758560000.0`). `1403636579.758` is seconds in a ns column.
                let has_exponent = field.contains(['e', 'E']);
                let zero_fraction = field
                    .split_once('.')
                    .is_some_and(|(_, f)| f.bytes().all(|b| b == b'0'));
                if !has_exponent && !zero_fraction {
                    return Err(file.parse_error(
                        line,
                        format!(
                            "timestamp `{}` has a fraction, but this column is integer nanoseconds (seconds in a nanosecond column?)",
                            shorten(field)
                        ),
                    ));
                }
                if !self.clean {
                    return Err(file.parse_error(
                        line,
                        format!(
                            "timestamp `{field}` is in floating/scientific notation (spreadsheet damage?): EuRoC timestamps are integer nanoseconds and this form loses their precision; re-export them as integers or read with the clean-spreadsheet-damage option"
                        ),
                    ));
                }
                let ns = parse_decimal_exact_u64(field).ok_or_else(|| {
                    file.parse_error(
                        line,
                        format!(
                            "column timestamp: `{}` is not a valid nanosecond timestamp",
                            shorten(field)
                        ),
                    )
                })?;
                if self.repaired == 0 {
                    self.first_repaired_line = line;
                }
                self.repaired += 1;
                Ok(ns_to_s(ns))
            }
        }
    }

    /// The summary problem of the repairs made, if any.
    pub fn into_problem(self, file: &TextFile) -> Option<Problem> {
        (self.repaired > 0).then(|| Problem {
            file: file.path.clone(),
            line: Some(self.first_repaired_line),
            kind: ProblemKind::ScientificTimestamp,
            message: format!(
                "{} timestamps were in floating/scientific notation (first on line {}); their digits were taken exactly, but the precision the spreadsheet removed is lost",
                self.repaired, self.first_repaired_line
            ),
        })
    }
}

/// Nanoseconds to seconds, splitting whole seconds off first so the integer part is exact.
pub(crate) fn ns_to_s(ns: u64) -> f64 {
    (ns / 1_000_000_000) as f64 + (ns % 1_000_000_000) as f64 * 1e-9
}

/// Exact decimal → integer: `1.40363657975856E+018` → 1403636579758560000 with integer
/// arithmetic on the digits (an `f64` would round to a multiple of 256 ns). Rounds half up
/// when the value has a fraction. `None` for anything that is not a non-negative decimal that
/// fits in `u64`.
pub(crate) fn parse_decimal_exact_u64(s: &str) -> Option<u64> {
    let (mantissa, exp) = match s.find(['e', 'E']) {
        Some(i) => (&s[..i], s[i + 1..].parse::<i32>().ok()?),
        None => (s, 0),
    };
    let mantissa = mantissa.strip_prefix('+').unwrap_or(mantissa);
    let (int, frac) = match mantissa.split_once('.') {
        Some((a, b)) => (a, b),
        None => (mantissa, ""),
    };
    if (int.is_empty() && frac.is_empty())
        || !int.bytes().chain(frac.bytes()).all(|b| b.is_ascii_digit())
    {
        return None;
    }
    let digits: String = int.chars().chain(frac.chars()).collect();
    let digits = digits.trim_start_matches('0');
    if digits.len() > 38 {
        return None;
    }
    let mut value: u128 = if digits.is_empty() {
        0
    } else {
        digits.parse().ok()?
    };
    let shift = exp as i64 - frac.len() as i64;
    if shift >= 0 {
        // One checked power rather than a loop of `shift` steps: `0e2000000000` must not
        // spin for two billion iterations (zero times any power is still zero).
        if value != 0 {
            value = value.checked_mul(10u128.checked_pow(u32::try_from(shift).ok()?)?)?;
        }
    } else {
        let div = 10u128.checked_pow(u32::try_from(-shift).ok()?)?;
        value = (value + div / 2) / div;
    }
    u64::try_from(value).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_whole_file_and_leaves_no_temp() {
        let dir = std::env::temp_dir().join(format!("icd-atomic-{}", std::process::id()));
        let path = dir.join("a.txt");
        write_atomic(&path, b"first").unwrap();
        write_atomic(&path, b"second").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"second");
        let leftovers: Vec<_> = fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
            .collect();
        assert!(leftovers.is_empty());
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn scientific_timestamps_are_converted_digit_exactly() {
        assert_eq!(
            parse_decimal_exact_u64("1.40363657975856E+018"),
            Some(1_403_636_579_758_560_000)
        );
        assert_eq!(
            parse_decimal_exact_u64("1403636579758560000"),
            Some(1_403_636_579_758_560_000)
        );
        assert_eq!(parse_decimal_exact_u64("1.5e0"), Some(2), "rounds half up");
        assert_eq!(parse_decimal_exact_u64("12.34e1"), Some(123));
        assert_eq!(parse_decimal_exact_u64("1e30"), None, "does not fit u64");
        assert_eq!(
            parse_decimal_exact_u64("0e2000000000"),
            Some(0),
            "instant, not a long loop"
        );
        assert_eq!(parse_decimal_exact_u64("1e2000000000"), None);
        assert_eq!(parse_decimal_exact_u64("1.2.3"), None);
        assert_eq!(parse_decimal_exact_u64("-1e3"), None);
        assert_eq!(parse_decimal_exact_u64(""), None);
        // Through f64 the last digit would be lost (1403636579758560000): the point of the exact path.
        assert_eq!(
            parse_decimal_exact_u64("1.403636579758560001E+018"),
            Some(1_403_636_579_758_560_001)
        );
        assert_ne!(
            "1.403636579758560001E+018".parse::<f64>().unwrap() as u64,
            1_403_636_579_758_560_001
        );
    }

    #[test]
    fn nanoseconds_to_seconds_keeps_the_fraction() {
        let t = ns_to_s(1_403_636_579_758_560_000);
        assert!((t - 1_403_636_579.758_56).abs() < 3e-7);
        assert_eq!(ns_to_s(1_500_000_000), 1.5);
    }

    #[test]
    fn fields_split_on_commas_or_runs_of_blanks() {
        let mut v = Vec::new();
        split_fields("1  2\t3 ", &mut v);
        assert_eq!(v, ["1", "2", "3"]);
        split_fields("1, 2,,3", &mut v);
        assert_eq!(v, ["1", "2", "", "3"]);
        assert!(looks_like_header("timestamp tx"));
        assert!(looks_like_header("Step: 0.005"));
        assert!(
            !looks_like_header("nan 0 0"),
            "a NaN data line is data, not a header"
        );
        assert!(!looks_like_header("inf,1,2"));
        assert!(!looks_like_header("-1.0 2"));
        assert_eq!(
            header_names("#timestamp [ns],w_x"),
            ["timestamp [ns]", "w_x"]
        );
    }
}
