//! Validation shared by the readers, and the "problems found" report.
//!
//! Two kinds of findings:
//! * **errors** ([`crate::DataError`]) for input that cannot be trusted: a non-finite number,
//!   a timestamp that does not increase, a quaternion that is not unit norm, a wrong column
//!   count. The reader stops at the first one and names file and line. A timestamp that
//!   repeats or goes back is the one error with an opt-in repair
//!   ([`super::ReadOptions::drop_nonincreasing_samples`]): the sample is dropped and reported.
//! * **problems** ([`Problem`]) for input that is usable but worth knowing about: gaps in a
//!   stream (more than [`GAP_FACTOR`] nominal periods between samples), lines skipped or
//!   timestamps repaired by [`super::ReadOptions::clean_spreadsheet_damage`], samples dropped
//!   by `drop_nonincreasing_samples`, an `images.txt` without `features.txt` or image files, images without a calibration. The repairs among
//!   them ([`ProblemKind::is_repair`]) are also kept with the loaded sequence. They are collected, never printed by the library; `inspect`
//!   shows them.
//!
//! The nominal period of a stream is based on the median step, which is robust to the odd
//! dropped sample and to jitter, unlike `samples / duration`; the rate refines it by averaging
//! the steps close to the median ([`nominal_rate_hz`]).

use super::TextFile;
use crate::error::Result;
use nalgebra::{Quaternion, UnitQuaternion};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

/// Angular rate above which a reading is implausible \[rad/s\]: 2000 °/s, the largest full
/// scale of common MEMS gyroscopes.
pub const MAX_GYRO_RAD_S: f64 = 35.0;

/// Specific force above which a reading is implausible \[m/s²\]: 16 g, a common accelerometer
/// full scale.
pub const MAX_ACC_M_S2: f64 = 160.0;

/// A step longer than this many nominal periods is reported as a gap.
pub const GAP_FACTOR: f64 = 3.0;

/// Largest accepted deviation of a quaternion's norm from 1 before it is renormalised.
/// Published files carry 5–15 digits; their norms are within 1e-5 of 1. A larger error means
/// a wrong column order or a corrupted line.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// Individual gap problems reported per stream; beyond that one summary problem is added.
const MAX_GAPS_LISTED: usize = 20;

/// What kind of problem was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProblemKind {
    /// More than [`GAP_FACTOR`] nominal periods between two consecutive samples.
    Gap,
    /// A junk line skipped by `clean_spreadsheet_damage`.
    SkippedLine,
    /// Integer-nanosecond timestamps found in scientific notation and repaired.
    ScientificTimestamp,
    /// A sample whose timestamp repeats or goes back, dropped by `drop_nonincreasing_samples`.
    DroppedSample,
    /// An IMU sample beyond the sensor's full scale (a bit flip, a corrupted packet), dropped
    /// by `drop_implausible_samples`.
    DroppedImplausible,
    /// `images.txt` (or another image list) without `features.txt`, and none of the image
    /// files it names exists: no camera frames or images were loaded.
    ImagesWithoutFeatures,
    /// Camera images on disk but no calibration for them (no `sensor.yaml`, Kalibr chain or
    /// `calibration.json` camera): that camera's images were not loaded.
    ImagesWithoutCalibration,
    /// The last entries of an image list have no image file (a copy trimmed to fewer images
    /// than its list names): they were dropped.
    ImagesMissingAtEnd,
    /// Values beyond a sensor's plausible range, or columns that look swapped.
    Implausible,
    /// Any other usable-but-odd finding (e.g. an unrecognised header).
    Note,
}

/// A finding that does not stop loading. `line` is 1-based, where one line is at fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Problem {
    pub file: PathBuf,
    pub line: Option<usize>,
    pub kind: ProblemKind,
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{l}: {}", self.file.display(), self.message),
            None => write!(f, "{}: {}", self.file.display(), self.message),
        }
    }
}

/// Timing summary of one stream (IMU, ground truth, camera frames).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StreamStats {
    pub samples: usize,
    pub start_s: f64,
    pub end_s: f64,
    pub duration_s: f64,
    /// Median time between consecutive samples \[s\] (0 with fewer than two samples).
    pub median_period_s: f64,
    /// Nominal rate \[Hz\], see [`nominal_rate_hz`] (0 with fewer than two samples).
    pub rate_hz: f64,
    /// Number of steps longer than [`GAP_FACTOR`] median periods.
    pub gaps: usize,
    /// Longest step between consecutive samples \[s\].
    pub max_step_s: f64,
}

/// Median of the steps between consecutive, increasing times; `None` with fewer than two.
pub fn median_period_s(times_s: &[f64]) -> Option<f64> {
    if times_s.len() < 2 {
        return None;
    }
    let mut d: Vec<f64> = times_s.windows(2).map(|w| w[1] - w[0]).collect();
    let mid = d.len() / 2;
    // select_nth is O(n); the steps are finite (validated), so total_cmp is a plain order.
    let (_, m, _) = d.select_nth_unstable_by(mid, f64::total_cmp);
    Some(*m)
}

/// Nominal rate \[Hz\]: `1 /` the mean of the "regular" steps, those within ±50 % of the
/// median step. The median alone is quantised by the time resolution (at Unix-epoch
/// magnitudes an `f64` resolves 0.24 µs, so a 5 ms median reads 199.995 Hz); averaging the
/// regular steps telescopes that error away, while gaps and glitches stay excluded.
pub fn nominal_rate_hz(times_s: &[f64]) -> Option<f64> {
    let median = median_period_s(times_s)?;
    rate_around_median(times_s, median)
}

/// [`nominal_rate_hz`] with the median step already known.
fn rate_around_median(times_s: &[f64], median: f64) -> Option<f64> {
    if median <= 0.0 {
        return None;
    }
    let (mut sum, mut n) = (0.0, 0usize);
    for w in times_s.windows(2) {
        let d = w[1] - w[0];
        if d >= 0.5 * median && d <= 1.5 * median {
            sum += d;
            n += 1;
        }
    }
    // The median step itself is regular, so n ≥ 1.
    (n > 0 && sum > 0.0).then(|| n as f64 / sum)
}

/// Timing statistics of a stream and its gap problems. `lines[i]` is the 1-based line of
/// sample `i` in `file` (for the report); it may be empty when lines are unknown.
pub fn stream_stats(file: &Path, times_s: &[f64], lines: &[usize]) -> (StreamStats, Vec<Problem>) {
    let mut problems = Vec::new();
    let (start_s, end_s) = match (times_s.first(), times_s.last()) {
        (Some(&a), Some(&b)) => (a, b),
        _ => (0.0, 0.0),
    };
    let period = median_period_s(times_s).unwrap_or(0.0);
    let mut gaps = 0;
    let mut max_step_s: f64 = 0.0;
    for (i, w) in times_s.windows(2).enumerate() {
        let step = w[1] - w[0];
        max_step_s = max_step_s.max(step);
        if period > 0.0 && step > GAP_FACTOR * period {
            gaps += 1;
            if gaps <= MAX_GAPS_LISTED {
                let line = lines.get(i + 1).copied();
                problems.push(Problem {
                    file: file.to_path_buf(),
                    line,
                    kind: ProblemKind::Gap,
                    message: format!(
                        "gap of {step:.6} s ({:.1} nominal periods of {period:.6} s) between t = {:.6} s and t = {:.6} s",
                        step / period,
                        w[0],
                        w[1]
                    ),
                });
            }
        }
    }
    if gaps > MAX_GAPS_LISTED {
        problems.push(Problem {
            file: file.to_path_buf(),
            line: None,
            kind: ProblemKind::Gap,
            message: format!(
                "{gaps} gaps in all ({} more not listed)",
                gaps - MAX_GAPS_LISTED
            ),
        });
    }
    let stats = StreamStats {
        samples: times_s.len(),
        start_s,
        end_s,
        duration_s: end_s - start_s,
        median_period_s: period,
        rate_hz: rate_around_median(times_s, period).unwrap_or(0.0),
        gaps,
        max_step_s,
    };
    (stats, problems)
}

impl ProblemKind {
    /// True for the findings that record a change made to the data while reading (the
    /// opt-in repairs), which a run's data source lists.
    pub fn is_repair(self) -> bool {
        matches!(
            self,
            ProblemKind::SkippedLine
                | ProblemKind::ScientificTimestamp
                | ProblemKind::DroppedSample
                | ProblemKind::DroppedImplausible
        )
    }
}

/// IMU readings beyond the full scale of drone MEMS IMUs ([`MAX_GYRO_RAD_S`],
/// [`MAX_ACC_M_S2`]): an error naming the line and the repair, or with
/// [`super::ReadOptions::drop_implausible_samples`] a dropped sample reported with its line.
/// A reading at the full scale (a saturated sensor) is plausible and kept: the estimator must
/// cope with it.
pub(crate) struct FullScaleCheck {
    drop: bool,
    log: DropLog,
}

impl FullScaleCheck {
    pub fn new(opts: super::ReadOptions) -> Self {
        FullScaleCheck {
            drop: opts.drop_implausible_samples,
            log: DropLog::new(ProblemKind::DroppedImplausible),
        }
    }

    /// `Ok(true)` to keep the sample of `line` with angular rate `gyro` \[rad/s\] and specific
    /// force `acc` \[m/s²\], `Ok(false)` to drop it, an error without the repair.
    pub fn admit(&mut self, file: &TextFile, line: usize, gyro: f64, acc: f64) -> Result<bool> {
        // Non-finite values are refused earlier by the number parser; NaN-safe anyway.
        let what = if gyro.is_nan() || gyro > MAX_GYRO_RAD_S {
            format!(
                "|angular rate| = {gyro:.4e} rad/s is beyond a drone IMU's full scale ({MAX_GYRO_RAD_S} rad/s, 2000 °/s)"
            )
        } else if acc.is_nan() || acc > MAX_ACC_M_S2 {
            format!(
                "|specific force| = {acc:.4e} m/s² is beyond a drone IMU's full scale ({MAX_ACC_M_S2} m/s², 16 g)"
            )
        } else {
            return Ok(true);
        };
        if !self.drop {
            return Err(file.invalid(
                line,
                format!(
                    "{what}: a corrupted sample, or the wrong units or columns for the whole file? --drop-implausible-samples drops such samples and reports each"
                ),
            ));
        }
        self.log
            .record(file, line, || format!("dropped IMU sample: {what}"));
        Ok(false)
    }

    /// The dropped samples, with a summary line when more were dropped than listed.
    pub fn into_problems(self, file: &TextFile) -> Vec<Problem> {
        self.log.into_problems(file, |n| {
            format!("{n} implausible IMU samples dropped in all ({MAX_DROPPED_LISTED} listed)")
        })
    }
}

/// At most this many dropped samples are listed one by one per file; the rest are summarised.
const MAX_DROPPED_LISTED: usize = 50;

/// What a repair dropped from one file: one problem of `kind` per sample up to
/// [`MAX_DROPPED_LISTED`], then a summary of the count.
struct DropLog {
    kind: ProblemKind,
    dropped: usize,
    problems: Vec<Problem>,
}

impl DropLog {
    fn new(kind: ProblemKind) -> Self {
        DropLog {
            kind,
            dropped: 0,
            problems: Vec::new(),
        }
    }

    /// Counts one dropped sample at `line`; `message` is asked for only while it is listed.
    fn record(&mut self, file: &TextFile, line: usize, message: impl FnOnce() -> String) {
        self.dropped += 1;
        if self.dropped <= MAX_DROPPED_LISTED {
            self.problems.push(Problem {
                file: file.path.clone(),
                line: Some(line),
                kind: self.kind,
                message: message(),
            });
        }
    }

    /// The listed samples, then `summary(count)` when more were dropped than listed.
    fn into_problems(
        mut self,
        file: &TextFile,
        summary: impl FnOnce(usize) -> String,
    ) -> Vec<Problem> {
        if self.dropped > MAX_DROPPED_LISTED {
            self.problems.push(Problem {
                file: file.path.clone(),
                line: None,
                kind: self.kind,
                message: summary(self.dropped),
            });
        }
        self.problems
    }
}

/// Strictly increasing timestamps for one file: an error at the first violation, or with
/// [`super::ReadOptions::drop_nonincreasing_samples`] the offending sample is dropped and
/// reported (its line, its time and the kept sample it does not follow).
pub(crate) struct SampleOrder {
    drop: bool,
    log: DropLog,
}

impl SampleOrder {
    pub fn new(opts: super::ReadOptions) -> Self {
        SampleOrder {
            drop: opts.drop_nonincreasing_samples,
            log: DropLog::new(ProblemKind::DroppedSample),
        }
    }

    /// `Ok(true)` to keep the sample at `line`, `Ok(false)` to drop it; `prev` is the time and
    /// line of the last kept sample.
    pub fn admit(
        &mut self,
        file: &TextFile,
        line: usize,
        t_s: f64,
        prev: Option<(f64, usize)>,
    ) -> Result<bool> {
        match check_increasing(file, line, t_s, prev) {
            Ok(()) => Ok(true),
            Err(crate::DataError::Invalid {
                path,
                line,
                message,
            }) if !self.drop => Err(crate::DataError::Invalid {
                path,
                line,
                message: format!(
                    "{message} — or read with the drop-nonincreasing-samples option to drop such samples"
                ),
            }),
            Err(e) if !self.drop => Err(e),
            Err(_) => {
                self.log.record(file, line, || {
                    let (p, pl) = prev.expect("only a later sample can fail the order");
                    let what = if t_s == p {
                        "repeats the timestamp"
                    } else {
                        "goes back from the timestamp"
                    };
                    format!("dropped sample at t = {t_s} s: {what} {p} s of line {pl}")
                });
                Ok(false)
            }
        }
    }

    /// The problems: one per dropped sample (up to a limit), then a summary.
    pub fn into_problems(self, file: &TextFile) -> Vec<Problem> {
        self.log
            .into_problems(file, |n| format!("{n} samples dropped in all"))
    }
}

/// Checks that `t_s` is strictly after the previous sample's time.
pub(crate) fn check_increasing(
    file: &TextFile,
    line: usize,
    t_s: f64,
    prev: Option<(f64, usize)>,
) -> Result<()> {
    if let Some((p, pl)) = prev
        && t_s.partial_cmp(&p) != Some(std::cmp::Ordering::Greater)
    {
        let what = if t_s == p {
            "duplicate timestamp"
        } else {
            "timestamp goes backwards"
        };
        return Err(file.invalid(
            line,
            format!(
                "{what}: {t_s} s is not after {p} s (line {pl}); timestamps must strictly increase"
            ),
        ));
    }
    Ok(())
}

/// Validates `(qx, qy, qz, qw)` as a unit quaternion (within [`QUATERNION_NORM_TOLERANCE`])
/// and returns it renormalised.
pub(crate) fn unit_quaternion(
    file: &TextFile,
    line: usize,
    xyzw: [f64; 4],
) -> Result<UnitQuaternion<f64>> {
    let [x, y, z, w] = xyzw;
    let q = Quaternion::new(w, x, y, z);
    let n = q.norm();
    if (n - 1.0).abs() >= QUATERNION_NORM_TOLERANCE {
        return Err(file.invalid(
            line,
            format!(
                "quaternion (x y z w) = ({x} {y} {z} {w}) has norm {n:.6}, not 1 (tolerance {QUATERNION_NORM_TOLERANCE}); wrong column order or corrupted line?"
            ),
        ));
    }
    Ok(UnitQuaternion::new_normalize(q))
}

/// Largest rotation accepted between two consecutive poses \[rad\] (π − 1e-3, i.e. 179.94°).
/// A half-turn between samples is physically implausible at any ground-truth rate (it would
/// take > 1,800 °/s at 10 Hz) and makes interpolation between them ambiguous (slerp has no
/// unique path), so it marks a corrupted line.
pub const MAX_ROTATION_STEP_RAD: f64 = std::f64::consts::PI - 1e-3;

/// Checks the rotation from the previous pose (`q` and `−q` are the same rotation: no jump).
pub(crate) fn check_rotation_step(
    file: &TextFile,
    line: usize,
    prev: &UnitQuaternion<f64>,
    q: &UnitQuaternion<f64>,
) -> Result<()> {
    let angle = prev.angle_to(q);
    if angle > MAX_ROTATION_STEP_RAD {
        return Err(file.invalid(
            line,
            format!(
                "orientation turns by {:.2}° since the previous line: a half-turn between consecutive poses is not physical (corrupted line?)",
                angle.to_degrees()
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_period_ignores_one_dropout() {
        // 1 kHz with one 5 ms hole: the median stays 1 ms, the mean would not.
        let mut t: Vec<f64> = (0..100).map(|i| i as f64 * 1e-3).collect();
        t.extend((0..100).map(|i| 0.104 + i as f64 * 1e-3));
        let (s, p) = stream_stats(Path::new("x"), &t, &[]);
        assert!((s.median_period_s - 1e-3).abs() < 1e-12);
        assert!((s.rate_hz - 1000.0).abs() < 1e-6);
        assert_eq!(s.gaps, 1);
        assert_eq!(p.len(), 1);
        assert!((s.max_step_s - 0.005).abs() < 1e-12);
        assert!(
            p[0].message
                .contains("between t = 0.099000 s and t = 0.104000 s"),
            "{}",
            p[0].message
        );
    }

    #[test]
    fn nominal_rate_averages_out_quantisation_but_not_gaps() {
        // Steps alternating 4 and 6 ms (a jittery 200 Hz clock) plus one 50 ms gap: the median
        // is 4 or 6 ms, the mean of the regular steps exactly 5 ms.
        let mut t = vec![0.0];
        for i in 0..200 {
            let step = if i == 100 {
                0.05
            } else if i % 2 == 0 {
                0.004
            } else {
                0.006
            };
            t.push(t[t.len() - 1] + step);
        }
        t.push(t[t.len() - 1] + 0.004); // the gap replaced a 4 ms step: 100 of each
        let r = nominal_rate_hz(&t).unwrap();
        assert!((r - 200.0).abs() < 1e-6, "{r}");
        let m = median_period_s(&t).unwrap();
        assert!((m - 0.004).abs() < 1e-12 || (m - 0.006).abs() < 1e-12);
    }

    #[test]
    fn a_step_of_exactly_three_periods_is_not_a_gap() {
        let t = [0.0, 1.0, 2.0, 5.0, 6.0, 7.0, 11.0];
        let (s, _) = stream_stats(Path::new("x"), &t, &[]);
        assert_eq!(s.gaps, 1, "only the 4-period step counts");
    }
}
