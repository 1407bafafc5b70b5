//! One-second IMU windows with ground-truth displacement and velocities; normalisation statistics.
//!
//! This module owns how a split becomes network inputs and targets:
//!
//! * **Samples per window** `T = round(rate × window_s)`, where `rate` is the sequence's nominal
//!   IMU rate ([`nominal_imu_rate_hz`]: 1 / mean of the steps near the median step); `T` must be even (the velocity
//!   head has `T/2` steps) and the same for every sequence of one [`WindowSet`].
//! * **Sample choice**: a window that should start at `t_start` takes the `T` consecutive IMU
//!   samples beginning with the first sample at or after `t_start`; its span is
//!   `[t_first, t_first + window_s]` (sample `k` stands for `[t_k, t_k + 1/rate)`). A window
//!   whose `T` samples span more than `window_s + 1.5` periods (more than two samples missing,
//!   the same threshold as a reported gap), or whose first sample is more than 1.5 periods after
//!   `t_start` (data missing at its start), is skipped rather than stretched.
//! * **Targets**: `displacement_m = p(t_first + window_s) − p(t_first)` and `T/2` mean
//!   velocities over sub-intervals `Δt = window_s / (T/2)`, from linearly interpolated ground
//!   truth, so `Σ v_k Δt = displacement` (exactly in `f64`, to `f32` rounding in the output);
//!   for the `body` formulation also `displacement_body_m = R_endᵀ · displacement_m` and the
//!   orientation `R_end` (slerp of the ground truth) at the window's end.
//! * **Ground truth of another frame or clock** ([`WindowConfig::gt_alignment`]): the ground
//!   truth is read at IMU time + the sequence's offset, and its attitude is turned into the
//!   IMU's by `R_gt_imu` (`icd-data mounting` estimates both). The IMU samples are untouched.
//! * **Boundaries**: window `k` of a split range should start at `start + k·stride_s` (train /
//!   validation) or `start + k·test_stride_s` (test), and none crosses the range's end. This
//!   grid is the one every evaluation of a network runs on too ([`grid_inputs`]); with a clock
//!   offset the ranges are on the IMU's clock where the shifted ground truth exists
//!   ([`SplitSpec::apply_aligned`]), so the first window starts where the ground truth does.
//! * **Validation**: when the split has no explicit validation ranges, the last
//!   `validation_fraction` of every training range is held out as one contiguous block. Whole
//!   blocks, not random windows: neighbouring windows overlap by 80 %, so a randomly held-out
//!   window would be almost identical to its training neighbours and validation would leak.
//!
//! [`window_ending_at`] applies the same sample rule to one window at inference (the estimator
//! at 10 Hz); [`grid_inputs`] gives a range's inputs on the training grid (Table I at 1 Hz, the
//! reports' test windows). [`NormalizationStats`] are computed on training windows only.
//!
//! From a dataset directory to normalised training inputs:
//!
//! ```no_run
//! use icd_data::dataset::load_dataset;
//! use icd_data::split::SplitSpec;
//! use icd_data::windows::{NormalizationStats, WindowConfig, build_windows};
//!
//! # fn main() -> icd_data::error::Result<()> {
//! let dataset = load_dataset("datasets/builtin-sim".as_ref())?;
//! // The paper split if its test sequences exist, else an error asking for one.
//! let (spec, _rule) = SplitSpec::resolve(None, &[], &dataset.names())?;
//! let split = spec.apply(&dataset)?;
//! let set = build_windows(&dataset, &split, &WindowConfig::default())?;
//! let stats = NormalizationStats::compute(&set.train)?; // training windows only
//! let mut x = set.train[0].imu.clone(); // 6 × T, acc then gyro, channel-major
//! stats.apply_in_place(&mut x)?;
//! # Ok(())
//! # }
//! ```

use crate::dataset::{Dataset, nominal_imu_rate_hz};
use crate::error::{DataError, Result};
use crate::formats;
use crate::mounting::GroundTruthAlignment;
use crate::split::{DatasetSplit, Role, SequenceSplit, SplitDurations, SplitSpec, TimeRange};
use crate::types::{ImuSample, Sequence, interpolate_pose};
use nalgebra::UnitQuaternion;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Number of IMU channels, in the order of [`ImuWindow::imu`]: acc x y z, gyro x y z.
pub const CHANNELS: usize = 6;

/// Channel names in window order.
pub const CHANNEL_NAMES: [&str; CHANNELS] =
    ["acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z"];

/// Slack on a window's sample span before it counts as broken by a gap \[nominal periods\]:
/// `T` samples normally span `window_s − 1` period; up to `window_s + 1.5` periods is accepted.
const GAP_SLACK_PERIODS: f64 = 1.5;

/// Comparisons of times against range edges tolerate this (float rounding of `start + k·stride`).
const EDGE_TOLERANCE_S: f64 = 1e-9;

/// Smallest accepted window length and stride \[s\].
pub const MIN_STRIDE_S: f64 = 1e-4;

/// How windows are cut.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WindowConfig {
    /// Window length \[s\]. Default 1.0 (the paper's one-second windows).
    pub window_s: f64,
    /// Step between training / validation window starts \[s\]. Default 0.2: 5 windows per
    /// second, 80 % overlap. The estimator runs the network at 10 Hz, but denser training
    /// windows are near-duplicates, and the paper profile must train in ~20 min on 2 cores.
    pub stride_s: f64,
    /// Step between test windows \[s\]. Default 1.0: Table I runs the network at 1 Hz.
    pub test_stride_s: f64,
    /// Fraction of each training range held out (at its end) for validation when the split
    /// has no explicit validation ranges. Default 0.1.
    pub validation_fraction: f64,
    /// Seed of the training-order shuffle ([`shuffled_order`]); windows themselves are cut
    /// deterministically. Default 0.
    pub seed: u64,
    /// How the ground truth relates to the IMU when it is not the IMU's own pose on the IMU's
    /// clock ([`GroundTruthAlignment`], e.g. ansfl-quadrotor's airframe attitude and per-flight
    /// clock offsets). Default none: the ground truth is the IMU's (UZH-FPV, EuRoC, simulator).
    pub gt_alignment: Option<GroundTruthAlignment>,
}

impl Default for WindowConfig {
    fn default() -> Self {
        WindowConfig {
            window_s: 1.0,
            stride_s: 0.2,
            test_stride_s: 1.0,
            validation_fraction: 0.1,
            seed: 0,
            gt_alignment: None,
        }
    }
}

impl WindowConfig {
    /// Checks the values are usable.
    pub fn validate(&self) -> Result<()> {
        // A stride below 0.1 ms is finer than any IMU period: every start would repeat a window.
        let ok = |v: f64| v.is_finite() && v >= MIN_STRIDE_S;
        if !ok(self.window_s) || !ok(self.stride_s) || !ok(self.test_stride_s) {
            return Err(DataError::Config(format!(
                "window_s ({}), stride_s ({}) and test_stride_s ({}) must be at least {MIN_STRIDE_S} s",
                self.window_s, self.stride_s, self.test_stride_s
            )));
        }
        if !(0.0..1.0).contains(&self.validation_fraction) {
            return Err(DataError::Config(format!(
                "validation_fraction must be in [0, 1), got {}",
                self.validation_fraction
            )));
        }
        if let Some(a) = &self.gt_alignment {
            a.validate()?;
        }
        Ok(())
    }
}

/// One network example: `T` raw IMU samples and the ground-truth motion over the window.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuWindow {
    pub sequence: String,
    /// Time of the first sample \[s\].
    pub t_start_s: f64,
    /// `t_start_s + window_s` \[s\].
    pub t_end_s: f64,
    /// `T`.
    pub samples: usize,
    /// `6 × T`, channel-major: `[acc_x(T), acc_y, acc_z, gyro_x, gyro_y, gyro_z]`, body frame,
    /// raw (not normalised). Accelerometer first: the paper's (f, ω).
    pub imu: Vec<f32>,
    /// World-frame `p(t_end) − p(t_start)` \[m\].
    pub displacement_m: [f32; 3],
    /// `(T/2) × 3`, step-major `[v0x v0y v0z v1x …]`: mean world velocity over each
    /// sub-interval `Δt = window_s / (T/2)` \[m/s\].
    pub velocities_m_s: Vec<f32>,
    /// `R_world_body` at `t_start_s` as `[x, y, z, w]` (for analysis). The body is the IMU:
    /// with a [`GroundTruthAlignment`] the ground truth's attitude times `R_gt_imu`.
    pub start_orientation: [f32; 4],
    /// `R_world_body` at `t_end_s` as `[x, y, z, w]`, as `start_orientation`: the orientation
    /// the `body` formulation's gravity input starts from (icd-model's `body` module).
    pub end_orientation: [f32; 4],
    /// The displacement in the body frame at the window's end, `R_endᵀ(p(t_end) − p(t_start))`
    /// \[m\] (the `body` formulation's target; its velocities are `R_endᵀ` times
    /// `velocities_m_s`).
    pub displacement_body_m: [f32; 3],
}

/// All windows of a dataset split.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowSet {
    /// `T`, shared by every window.
    pub samples: usize,
    /// Mean nominal IMU rate of the sequences used \[Hz\].
    pub rate_hz: f64,
    pub window_s: f64,
    pub train: Vec<ImuWindow>,
    pub validation: Vec<ImuWindow>,
    pub test: Vec<ImuWindow>,
}

/// IMU input of one inference window (no ground truth needed).
#[derive(Debug, Clone, PartialEq)]
pub struct ImuInput {
    /// Time of the first sample \[s\].
    pub t_start_s: f64,
    /// `t_start_s + window_s` \[s\]: the displacement the network predicts is `p(t_end) − p(t_start)`.
    pub t_end_s: f64,
    /// `6 × T`, channel-major, as [`ImuWindow::imu`].
    pub imu: Vec<f32>,
}

/// `T = round(rate × window_s)`, checked to be even and at least 2.
pub fn samples_per_window(sequence: &str, rate_hz: f64, window_s: f64) -> Result<usize> {
    let t = (rate_hz * window_s).round();
    if !(t >= 2.0 && t.is_finite()) {
        return Err(DataError::Config(format!(
            "sequence {sequence}: {rate_hz:.3} Hz × {window_s} s gives fewer than 2 samples per window"
        )));
    }
    let t = t as usize;
    if !t.is_multiple_of(2) {
        return Err(DataError::Config(format!(
            "sequence {sequence}: {rate_hz:.3} Hz × {window_s} s = {t} samples per window, but T must be even (the network predicts T/2 velocities); choose another window_s"
        )));
    }
    Ok(t)
}

/// `T` for one sequence: [`samples_per_window`] at its [`nominal_imu_rate_hz`] — what the
/// estimator passes to [`window_ending_at`] so inference windows match training windows.
pub fn samples_for(seq: &Sequence, window_s: f64) -> Result<usize> {
    let rate = nominal_imu_rate_hz(seq).ok_or_else(|| {
        DataError::Config(format!("sequence {}: fewer than two IMU samples", seq.name))
    })?;
    samples_per_window(&seq.name, rate, window_s)
}

/// Channel-major copy of `T` samples: acc x y z, then gyro x y z.
fn channel_major(samples: &[ImuSample]) -> Vec<f32> {
    let t = samples.len();
    let mut out = vec![0.0f32; CHANNELS * t];
    for (k, s) in samples.iter().enumerate() {
        out[k] = s.acc_m_s2.x as f32;
        out[t + k] = s.acc_m_s2.y as f32;
        out[2 * t + k] = s.acc_m_s2.z as f32;
        out[3 * t + k] = s.gyro_rad_s.x as f32;
        out[4 * t + k] = s.gyro_rad_s.y as f32;
        out[5 * t + k] = s.gyro_rad_s.z as f32;
    }
    out
}

/// Index of the first IMU sample at or after `t_s` (with [`EDGE_TOLERANCE_S`]).
fn first_at_or_after(imu: &[ImuSample], t_s: f64) -> usize {
    imu.partition_point(|s| s.t_s < t_s - EDGE_TOLERANCE_S)
}

/// The `T` samples starting at index `i`, if they exist and are not broken by a gap.
fn window_samples(
    imu: &[ImuSample],
    i: usize,
    samples: usize,
    window_s: f64,
) -> Option<&[ImuSample]> {
    let w = imu.get(i..i.checked_add(samples)?)?;
    let period = window_s / samples as f64;
    let span = w[samples - 1].t_s - w[0].t_s;
    (span <= window_s + GAP_SLACK_PERIODS * period).then_some(w)
}

/// Index of the first sample of the window starting at `t_start_s`: the first IMU sample at or
/// after it, when `samples` gap-free samples follow and it is at most 1.5 periods after
/// `t_start_s` (later means data missing at the start). The one rule every window follows.
fn window_start(imu: &[ImuSample], t_start_s: f64, samples: usize, window_s: f64) -> Option<usize> {
    window_from(
        imu,
        first_at_or_after(imu, t_start_s),
        t_start_s,
        samples,
        window_s,
    )
}

/// [`window_start`] with the first sample at or after `t_start_s` already found (`i`).
fn window_from(
    imu: &[ImuSample],
    i: usize,
    t_start_s: f64,
    samples: usize,
    window_s: f64,
) -> Option<usize> {
    if samples < 2 || !window_s.is_finite() || window_s <= 0.0 {
        return None;
    }
    let w = window_samples(imu, i, samples, window_s)?;
    let period = window_s / samples as f64;
    (w[0].t_s - t_start_s <= GAP_SLACK_PERIODS * period).then_some(i)
}

/// The [`ImuInput`] of the `samples` samples from index `i` (checked by [`window_start`]).
fn imu_input(seq: &Sequence, i: usize, samples: usize, window_s: f64) -> ImuInput {
    let w = &seq.imu[i..i + samples];
    ImuInput {
        t_start_s: w[0].t_s,
        t_end_s: w[0].t_s + window_s,
        imu: channel_major(w),
    }
}

/// The `samples` IMU samples of the window that ends at `t_end_s`: the training rule (first
/// sample at or after the start, `T` consecutive samples) applied to
/// `t_start = t_end_s − window_s`, so inference sees exactly what training saw. `None` when the
/// sequence does not have the samples, when a gap breaks them, or when the first sample is
/// more than 1.5 periods after `t_start` (data missing at the start).
pub fn window_ending_at(
    seq: &Sequence,
    t_end_s: f64,
    window_s: f64,
    samples: usize,
) -> Option<ImuInput> {
    let i = window_start(&seq.imu, t_end_s - window_s, samples, window_s)?;
    Some(imu_input(seq, i, samples, window_s))
}

/// The grid every window set is cut on, one definition for icd-train's windows
/// ([`build_windows`]) and every evaluation of a network (experiments): slot `k` is the window
/// starting at `range.0 + k·stride_s` ([`window_start`]; times from the range start, no
/// accumulated rounding). The slots stop before the first window that would cross `range.1`.
/// A slot is the index of its first sample, or `None` where the IMU cannot fill it (gap,
/// missing data) or where it would repeat the previous slot's window (a stride shorter than
/// the sample period), so the slots stay on the grid.
fn grid_slots(
    imu: &[ImuSample],
    range: (f64, f64),
    stride_s: f64,
    window_s: f64,
    samples: usize,
) -> Vec<Option<usize>> {
    let mut slots = Vec::new();
    if !(stride_s.is_finite() && stride_s > 0.0) {
        return slots;
    }
    let mut last: Option<usize> = None;
    for k in 0usize.. {
        let t0 = range.0 + k as f64 * stride_s;
        if t0 + window_s > range.1 + EDGE_TOLERANCE_S {
            break;
        }
        let i = first_at_or_after(imu, t0);
        let Some(first) = imu.get(i) else {
            break;
        };
        if first.t_s + window_s > range.1 + EDGE_TOLERANCE_S {
            break;
        }
        let slot = window_from(imu, i, t0, samples, window_s).filter(|&i| last != Some(i));
        last = slot.or(last);
        slots.push(slot);
    }
    slots
}

/// The inference inputs on the training windows' grid over `range` (`[start, end]`
/// \[s\]), one entry per slot: slot `k` starts at the first IMU sample at or after
/// `range.0 + k·stride_s`, the slots stop before the first window that would cross `range.1`,
/// and a slot is `None` where the IMU cannot fill it (gap, data missing at its start). What a
/// network evaluation runs on, so that it sees the windows [`build_windows`] cut for the same
/// range and stride.
pub fn grid_inputs(
    seq: &Sequence,
    range: (f64, f64),
    stride_s: f64,
    window_s: f64,
    samples: usize,
) -> Vec<Option<ImuInput>> {
    grid_slots(&seq.imu, range, stride_s, window_s, samples)
        .into_iter()
        .map(|slot| slot.map(|i| imu_input(seq, i, samples, window_s)))
        .collect()
}

/// How one sequence's ground truth is read: its clock offset and `R_gt_imu`.
#[derive(Debug, Clone, Copy)]
struct GtFrame {
    /// IMU time + `offset_s` = ground-truth time \[s\].
    offset_s: f64,
    rotation_gt_imu: UnitQuaternion<f64>,
}

impl GtFrame {
    const IDENTITY: GtFrame = GtFrame {
        offset_s: 0.0,
        rotation_gt_imu: UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
            1.0, 0.0, 0.0, 0.0,
        )),
    };
}

fn xyzw(q: &UnitQuaternion<f64>) -> [f32; 4] {
    let q = q.quaternion();
    [q.i as f32, q.j as f32, q.k as f32, q.w as f32]
}

/// The training example starting at sample `i`, or `None` (gap, or ground truth missing).
fn make_window(
    seq: &Sequence,
    i: usize,
    samples: usize,
    window_s: f64,
    frame: GtFrame,
) -> Option<ImuWindow> {
    let w = window_samples(&seq.imu, i, samples, window_s)?;
    let t0 = w[0].t_s;
    let half = samples / 2;
    let dt = window_s / half as f64;
    // Positions at the T/2 + 1 sub-interval edges; the last edge is exactly t0 + window_s.
    // Times are the IMU's; the ground truth is read at IMU time + offset.
    let mut pos = Vec::with_capacity(half + 1);
    let mut start = UnitQuaternion::identity();
    let mut end = UnitQuaternion::identity();
    for k in 0..=half {
        let t = t0 + window_s * k as f64 / half as f64;
        let p = interpolate_pose(&seq.groundtruth, t + frame.offset_s)?;
        if k == 0 {
            start = p.orientation * frame.rotation_gt_imu;
        }
        if k == half {
            end = p.orientation * frame.rotation_gt_imu;
        }
        pos.push(p.position_m);
    }
    let mut velocities_m_s = Vec::with_capacity(3 * half);
    for k in 0..half {
        let v = (pos[k + 1] - pos[k]) / dt;
        velocities_m_s.extend([v.x as f32, v.y as f32, v.z as f32]);
    }
    let d = pos[half] - pos[0];
    let db = end.inverse_transform_vector(&d);
    Some(ImuWindow {
        sequence: seq.name.clone(),
        t_start_s: t0,
        t_end_s: t0 + window_s,
        samples,
        imu: channel_major(w),
        displacement_m: [d.x as f32, d.y as f32, d.z as f32],
        velocities_m_s,
        start_orientation: xyzw(&start),
        end_orientation: xyzw(&end),
        displacement_body_m: [db.x as f32, db.y as f32, db.z as f32],
    })
}

/// What every window of one sequence shares: the sequence, `T` samples over `window_s`, and the
/// ground-truth frame.
struct WindowCutter<'a> {
    seq: &'a Sequence,
    samples: usize,
    window_s: f64,
    frame: GtFrame,
}

impl WindowCutter<'_> {
    /// The windows of the grid ([`grid_slots`]) over `[start_s, end_s]` whose ground truth
    /// exists.
    fn cut(&self, start_s: f64, end_s: f64, stride_s: f64, out: &mut Vec<ImuWindow>) {
        let WindowCutter {
            seq,
            samples,
            window_s,
            frame,
        } = *self;
        let slots = grid_slots(&seq.imu, (start_s, end_s), stride_s, window_s, samples);
        out.extend(
            slots
                .into_iter()
                .flatten()
                .filter_map(|i| make_window(seq, i, samples, window_s, frame)),
        );
    }
}

/// Cuts the windows of a split. Errors: invalid config, a split sequence missing from the
/// dataset, an odd or mismatched `T` (naming the sequence), or a split with no time at all.
pub fn build_windows(
    dataset: &Dataset,
    split: &DatasetSplit,
    cfg: &WindowConfig,
) -> Result<WindowSet> {
    cfg.validate()?;
    let explicit_validation = split.has_validation();
    let mut shared: Option<(usize, String, f64)> = None;
    let mut rates = Vec::new();
    let (mut train, mut validation, mut test) = (Vec::new(), Vec::new(), Vec::new());
    for ss in &split.sequences {
        if ss.ranges.is_empty() {
            continue;
        }
        let seq = dataset.get(&ss.name).ok_or_else(|| {
            DataError::Config(format!("split sequence {} is not in the dataset", ss.name))
        })?;
        let rate = nominal_imu_rate_hz(seq).ok_or_else(|| {
            DataError::Config(format!("sequence {}: fewer than two IMU samples", seq.name))
        })?;
        let t = samples_per_window(&seq.name, rate, cfg.window_s)?;
        match &shared {
            None => shared = Some((t, seq.name.clone(), rate)),
            Some((t0, n0, r0)) if *t0 != t => {
                return Err(DataError::Config(format!(
                    "sequence {} has T = {t} samples per window ({rate:.2} Hz) but sequence {n0} has T = {t0} ({r0:.2} Hz); one window set needs one IMU rate",
                    seq.name
                )));
            }
            Some(_) => {}
        }
        rates.push(rate);
        let frame = match &cfg.gt_alignment {
            None => GtFrame::IDENTITY,
            Some(a) => GtFrame {
                offset_s: a.offset_s(&seq.name)?,
                rotation_gt_imu: a.rotation(),
            },
        };
        let cutter = WindowCutter {
            seq,
            samples: t,
            window_s: cfg.window_s,
            frame,
        };
        for r in ss
            .ranges
            .iter()
            .flat_map(|r| held_out(r, explicit_validation, cfg))
        {
            match r.role {
                Role::Test => cutter.cut(r.start_s, r.end_s, cfg.test_stride_s, &mut test),
                Role::Validation => cutter.cut(r.start_s, r.end_s, cfg.stride_s, &mut validation),
                Role::Train => cutter.cut(r.start_s, r.end_s, cfg.stride_s, &mut train),
            }
        }
    }
    let (samples, _, _) = shared
        .ok_or_else(|| DataError::Config("the split assigns no time to any sequence".into()))?;
    Ok(WindowSet {
        samples,
        rate_hz: rates.iter().sum::<f64>() / rates.len() as f64,
        window_s: cfg.window_s,
        train,
        validation,
        test,
    })
}

/// One split range as [`build_windows`] cuts it: a training range of a split without explicit
/// validation ranges (and `validation_fraction > 0`) becomes its first part (train) followed by
/// its last `validation_fraction` (validation); every other range is kept as it is.
fn held_out(r: &TimeRange, explicit_validation: bool, cfg: &WindowConfig) -> Vec<TimeRange> {
    if r.role != Role::Train || explicit_validation || cfg.validation_fraction == 0.0 {
        return vec![*r];
    }
    let cut = r.end_s - cfg.validation_fraction * (r.end_s - r.start_s);
    vec![
        TimeRange { end_s: cut, ..*r },
        TimeRange {
            start_s: cut,
            role: Role::Validation,
            ..*r
        },
    ]
}

/// The split with the validation hold-out of [`build_windows`] applied: the ranges its train,
/// validation and test windows are cut from, in the same order. Without explicit validation
/// ranges the last `validation_fraction` of every training range is a validation range of its
/// own (one contiguous block per training range); with them, the split is returned unchanged.
/// Windows never cross a range, so each validation range is a contiguous stretch of windows.
pub fn with_validation_holdout(split: &DatasetSplit, cfg: &WindowConfig) -> DatasetSplit {
    let explicit_validation = split.has_validation();
    DatasetSplit {
        sequences: split
            .sequences
            .iter()
            .map(|ss| SequenceSplit {
                ranges: ss
                    .ranges
                    .iter()
                    .flat_map(|r| held_out(r, explicit_validation, cfg))
                    .collect(),
                ..ss.clone()
            })
            .collect(),
    }
}

/// The split's durations after the validation hold-out of [`build_windows`]: when the split
/// has no explicit validation ranges, `validation_fraction` of every training range moves from
/// `train_s` to `validation_s` (what the windows actually use). Otherwise the split's own.
pub fn effective_durations(split: &DatasetSplit, cfg: &WindowConfig) -> SplitDurations {
    let mut d = split.durations();
    if !split.has_validation() {
        let held = cfg.validation_fraction * d.train_s;
        d.train_s -= held;
        d.validation_s += held;
    }
    d
}

/// A deterministic permutation of `0..n` for one epoch: ChaCha8 seeded with `seed` and
/// `epoch`, so the same seed gives the same order on every platform.
pub fn shuffled_order(n: usize, seed: u64, epoch: u64) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..n).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ epoch.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    idx.shuffle(&mut rng);
    idx
}

/// Channels whose standard deviation is below this are only centred, not scaled (a
/// noise-free simulated gyro axis can be constant).
pub const MIN_STD: f64 = 1e-6;

/// Per-channel mean and standard deviation, in [`ImuWindow::imu`] channel order.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NormalizationStats {
    pub mean: [f64; CHANNELS],
    pub std: [f64; CHANNELS],
}

impl NormalizationStats {
    /// Statistics over every sample of the given windows (pass the TRAINING windows only).
    /// Samples shared by overlapping windows count once per window. The standard deviation is
    /// the population one, floored at [`MIN_STD`].
    pub fn compute(windows: &[ImuWindow]) -> Result<NormalizationStats> {
        let mut n = 0usize;
        let mut sum = [0.0f64; CHANNELS];
        for w in windows {
            let t = w.samples;
            if w.imu.len() != CHANNELS * t || t == 0 {
                return Err(DataError::Config(format!(
                    "window of {} at {} s has {} values, expected 6 × {t}",
                    w.sequence,
                    w.t_start_s,
                    w.imu.len()
                )));
            }
            for (c, s) in sum.iter_mut().enumerate() {
                *s += w.imu[c * t..(c + 1) * t]
                    .iter()
                    .map(|&x| x as f64)
                    .sum::<f64>();
            }
            n += t;
        }
        if n == 0 {
            return Err(DataError::Config(
                "normalisation statistics need at least one window".into(),
            ));
        }
        let mean = sum.map(|s| s / n as f64);
        // Second pass around the mean: no cancellation between E[x²] and mean².
        let mut sq = [0.0f64; CHANNELS];
        for w in windows {
            let t = w.samples;
            for (c, s) in sq.iter_mut().enumerate() {
                *s += w.imu[c * t..(c + 1) * t]
                    .iter()
                    .map(|&x| (x as f64 - mean[c]).powi(2))
                    .sum::<f64>();
            }
        }
        let std = sq.map(|s| (s / n as f64).sqrt().max(MIN_STD));
        let stats = NormalizationStats { mean, std };
        stats.check()?;
        Ok(stats)
    }

    /// Refuses statistics no drone IMU can produce: non-finite, or a mean or spread beyond
    /// the full scale ([`crate::formats::uzh::MAX_GYRO_RAD_S`], `MAX_ACC_M_S2`). The readers
    /// refuse such samples already; this guards windows built by other means (one sample of
    /// 1e30 rad/s would otherwise erase its channel for every window, silently).
    pub fn check(&self) -> Result<()> {
        use crate::formats::uzh::{MAX_ACC_M_S2, MAX_GYRO_RAD_S};
        for (c, name) in CHANNEL_NAMES.iter().enumerate() {
            // Window order: acc x y z, then gyro x y z.
            let limit = if c < 3 { MAX_ACC_M_S2 } else { MAX_GYRO_RAD_S };
            let (m, s) = (self.mean[c], self.std[c]);
            if !(m.is_finite() && s.is_finite() && m.abs() <= limit && s <= limit) {
                return Err(DataError::Config(format!(
                    "normalisation statistics of channel {name}: mean {m:e}, std {s:e} are beyond the sensor's full scale ({limit}): a corrupted sample in the training windows (read with --drop-implausible-samples to drop such samples)"
                )));
            }
        }
        Ok(())
    }

    /// `x ← (x − mean) / std` per channel of a `6 × T` channel-major buffer.
    pub fn apply_in_place(&self, imu: &mut [f32]) -> Result<()> {
        if imu.is_empty() || !imu.len().is_multiple_of(CHANNELS) {
            return Err(DataError::Config(format!(
                "an IMU window has 6 × T values; got {} values",
                imu.len()
            )));
        }
        let t = imu.len() / CHANNELS;
        for (c, chunk) in imu.chunks_exact_mut(t).enumerate() {
            let (m, s) = (self.mean[c], self.std[c]);
            for x in chunk {
                *x = ((*x as f64 - m) / s) as f32;
            }
        }
        Ok(())
    }

    /// Writes the statistics as JSON, atomically.
    pub fn save_json(&self, path: &Path) -> Result<()> {
        formats::write_json(path, self, "normalisation statistics")
    }

    /// Reads statistics written by [`Self::save_json`]; rejects non-finite values and
    /// non-positive standard deviations.
    pub fn load_json(path: &Path) -> Result<NormalizationStats> {
        let s: NormalizationStats = formats::read_json(path, "not valid normalisation statistics")?;
        for (c, name) in CHANNEL_NAMES.iter().enumerate() {
            if !s.mean[c].is_finite() || !s.std[c].is_finite() || s.std[c] <= 0.0 {
                return Err(DataError::Layout {
                    path: path.to_path_buf(),
                    message: format!(
                        "channel {} has mean {} and std {}; need finite values and std > 0",
                        name, s.mean[c], s.std[c]
                    ),
                });
            }
        }
        Ok(s)
    }
}

/// Normalisation statistics of a dataset's training windows under `spec` with `cfg` — what
/// the simulator writes to `DIR/normalization.json` (with the paper split and
/// `WindowConfig::default()`).
pub fn training_normalization(
    dataset: &Dataset,
    spec: &SplitSpec,
    cfg: &WindowConfig,
) -> Result<NormalizationStats> {
    let split = spec.apply_aligned(dataset, cfg.gt_alignment.as_ref())?;
    let set = build_windows(dataset, &split, cfg)?;
    NormalizationStats::compute(&set.train)
}
