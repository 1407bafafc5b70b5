//! Lap-to-lap variation of real lap flights: each sample matched to the closest point one lap
//! later ([`successive_lap_spread`]), pooled over flights ([`pool_spreads`]), and the heading's
//! sideslip against the course rate ([`sideslip`]); [`identify_laps`] runs them over files.
//!
//! It measures; it must not change a simulator default.

use super::{LinearFit, check_sample_rate, fit_file, fit_line, parallel_map, trajectory_files};
use crate::error::Result;
use crate::sim::spline::SplineConfig;
use crate::sim::trajectory::Trajectory;
use crate::stats::median;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Settings of the lap matching (see the module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LapConfig {
    /// Rate at which the trajectory is sampled \[Hz\].
    pub sample_rate_hz: f64,
    /// Shortest and longest lap time searched in the first pass \[s\].
    pub min_lap_s: f64,
    pub max_lap_s: f64,
    /// The second pass searches the partner within ±this fraction of the median lap time.
    pub lap_time_window: f64,
    /// A partner farther than this is not a repeated lap \[m\].
    pub max_match_m: f64,
    /// The path must first get farther than this from a sample before a return counts \[m\].
    pub leave_m: f64,
    /// A flight counts as laps (and enters the pooled spread) when at least this fraction of
    /// its samples after the first lap have a partner one lap on; below, it is mostly not a
    /// repeated circuit (free flight, a changing line) and only reported.
    pub min_matched_fraction: f64,
    /// Laps at the start not compared with their successor (in lap times): a real flight starts
    /// from rest, and its first lap, accelerating from hover, is not a racing lap.
    pub skip_first_laps: f64,
    /// Smallest cosine between the velocities of a sample and its partner (same direction of
    /// travel; a track that crosses itself is not a lap repeat there).
    pub min_direction_cos: f64,
}

impl Default for LapConfig {
    fn default() -> Self {
        LapConfig {
            sample_rate_hz: 50.0,
            min_lap_s: 3.0,
            max_lap_s: 40.0,
            lap_time_window: 0.35,
            max_match_m: 3.0,
            leave_m: 6.0,
            skip_first_laps: 1.0,
            min_matched_fraction: 0.8,
            min_direction_cos: 0.5,
        }
    }
}

/// How two successive laps differ at matched phase.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LapSpread {
    /// Median time to the matched point one lap later \[s\].
    pub lap_time_s: f64,
    /// Standard deviation of that time over the matched samples, relative to the median.
    pub lap_time_rel_std: f64,
    /// Samples with a partner, and their fraction of the samples that could have one (those
    /// whose whole search window lies before the end of the path).
    pub matched: usize,
    pub matched_fraction: f64,
    /// RMS and median of the distance to the partner \[m\].
    pub position_rms_m: f64,
    pub position_median_m: f64,
    /// RMS of its horizontal and vertical parts \[m\].
    pub horizontal_rms_m: f64,
    pub vertical_rms_m: f64,
    /// RMS of partner speed minus sample speed \[m/s\], and of that difference over the mean
    /// of the two speeds.
    pub speed_diff_rms_m_s: f64,
    pub relative_speed_diff_rms: f64,
    /// Mean speed of the matched samples \[m/s\].
    pub mean_speed_m_s: f64,
}

/// One sample of a path: time, position, velocity.
pub type PathSample = (f64, Vector3<f64>, Vector3<f64>);

/// Samples a trajectory's position and velocity at `rate_hz` over its domain.
pub fn path_samples(traj: &dyn Trajectory, rate_hz: f64) -> Vec<PathSample> {
    let (t0, t1) = (traj.start_s(), traj.end_s());
    let n = ((t1 - t0) * rate_hz).floor().max(0.0) as usize;
    (0..=n)
        .map(|k| {
            let s = traj.state(t0 + k as f64 / rate_hz);
            (s.t_s, s.position_m, s.velocity_m_s)
        })
        .collect()
}

/// One matched pair: the sample, its partner one lap later.
#[derive(Debug, Clone, Copy)]
struct Match {
    lap_time_s: f64,
    offset: Vector3<f64>,
    speed: f64,
    partner_speed: f64,
}

/// The first return of the path to `samples[i]` within `samples[lo..hi]`: after the path has
/// left the sample's neighbourhood (farther than [`LapConfig::leave_m`]), the first stretch that
/// comes within [`LapConfig::max_match_m`] moving in the same direction, and its closest sample,
/// refined onto the polyline segments next to it. The first return rather than the closest
/// point overall: a lap two laps on can pass closer than the next one.
fn partner(
    samples: &[PathSample],
    i: usize,
    lo: usize,
    hi: usize,
    cfg: &LapConfig,
) -> Option<Match> {
    let (ti, pi, vi) = samples[i];
    let hi = hi.min(samples.len());
    let vn = vi.norm();
    if lo >= hi || !(vn > 0.0) {
        return None;
    }
    let max2 = cfg.max_match_m * cfg.max_match_m;
    let leave2 = cfg.leave_m * cfg.leave_m;
    let mut left = false;
    let mut best: Option<(usize, f64)> = None;
    for (j, (_, pj, vj)) in samples.iter().enumerate().take(hi).skip(i + 1) {
        let d2 = (pj - pi).norm_squared();
        if !left {
            left = d2 > leave2;
            continue;
        }
        let near = d2 <= max2 && vi.dot(vj) >= cfg.min_direction_cos * vn * vj.norm();
        match (near, best) {
            (true, _) if j < lo => {}
            (true, Some((_, b))) if d2 >= b => {}
            (true, _) => best = Some((j, d2)),
            (false, Some(_)) => break,
            (false, None) => {}
        }
    }
    let (j, _) = best?;
    // The closest point on the two segments around sample j (linear in time between samples).
    let mut out: Option<(f64, Match)> = None;
    for (a, b) in [
        (j.saturating_sub(1), j),
        (j, (j + 1).min(samples.len() - 1)),
    ] {
        let ((ta, pa, va), (tb, pb, vb)) = (samples[a], samples[b]);
        let seg = pb - pa;
        let s = if seg.norm_squared() > 0.0 {
            ((pi - pa).dot(&seg) / seg.norm_squared()).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = pa + seg * s;
        let d = (q - pi).norm();
        if out.as_ref().is_none_or(|(bd, _)| d < *bd) {
            out = Some((
                d,
                Match {
                    lap_time_s: ta + s * (tb - ta) - ti,
                    offset: q - pi,
                    speed: vn,
                    partner_speed: (va + (vb - va) * s).norm(),
                },
            ));
        }
    }
    let (d, m) = out?;
    (d <= cfg.max_match_m).then_some(m)
}

/// How successive laps of a path differ at matched phase (`None` when the path holds no
/// repeated lap, e.g. it is shorter than two laps).
pub fn successive_lap_spread(samples: &[PathSample], cfg: &LapConfig) -> Option<LapSpread> {
    if samples.len() < 4 {
        return None;
    }
    let dt = (samples[samples.len() - 1].0 - samples[0].0) / (samples.len() - 1) as f64;
    let idx = |s: f64| (s / dt).round() as usize;
    // Pass 1: a lap time from the whole search range.
    let mut times: Vec<f64> = (0..samples.len())
        .filter_map(|i| {
            partner(
                samples,
                i,
                i + idx(cfg.min_lap_s),
                i + idx(cfg.max_lap_s) + 1,
                cfg,
            )
            .map(|m| m.lap_time_s)
        })
        .collect();
    let lap = median(&mut times).unwrap_or(f64::NAN);
    if !lap.is_finite() {
        return None;
    }
    // Pass 2: partners within the window around that lap time.
    let (lo, hi) = (
        idx(lap * (1.0 - cfg.lap_time_window)),
        idx(lap * (1.0 + cfg.lap_time_window)),
    );
    // Only samples whose whole search window lies inside the path can have a partner; the
    // first `skip_first_laps` laps (take-off from rest) are not compared.
    let first = idx(cfg.skip_first_laps * lap).min(samples.len());
    let candidates = samples.len().saturating_sub(hi + 1).saturating_sub(first);
    let matches: Vec<Match> = (first..first + candidates)
        .filter_map(|i| partner(samples, i, i + lo.max(1), i + hi + 1, cfg))
        .collect();
    if matches.is_empty() {
        return None;
    }
    let n = matches.len() as f64;
    let rms =
        |f: &dyn Fn(&Match) -> f64| (matches.iter().map(|m| f(m).powi(2)).sum::<f64>() / n).sqrt();
    let mut lap_times: Vec<f64> = matches.iter().map(|m| m.lap_time_s).collect();
    let lap_time = median(&mut lap_times).expect("matches is non-empty");
    let lap_mean = lap_times.iter().sum::<f64>() / n;
    let lap_std = (lap_times
        .iter()
        .map(|t| (t - lap_mean).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let mut dist: Vec<f64> = matches.iter().map(|m| m.offset.norm()).collect();
    Some(LapSpread {
        lap_time_s: lap_time,
        lap_time_rel_std: lap_std / lap_time,
        matched: matches.len(),
        matched_fraction: matches.len() as f64 / candidates as f64,
        position_rms_m: rms(&|m| m.offset.norm()),
        position_median_m: median(&mut dist).expect("matches is non-empty"),
        horizontal_rms_m: rms(&|m| m.offset.xy().norm()),
        vertical_rms_m: rms(&|m| m.offset.z),
        speed_diff_rms_m_s: rms(&|m| m.partner_speed - m.speed),
        relative_speed_diff_rms: rms(&|m| {
            (m.partner_speed - m.speed) / (0.5 * (m.partner_speed + m.speed)).max(1e-9)
        }),
        mean_speed_m_s: matches
            .iter()
            .map(|m| 0.5 * (m.speed + m.partner_speed))
            .sum::<f64>()
            / n,
    })
}

/// Pools the spreads of several paths, weighting each by its matched samples (RMS values are
/// pooled as RMS; medians and lap times as matched-sample-weighted means).
pub fn pool_spreads(spreads: &[LapSpread]) -> Option<LapSpread> {
    let n: f64 = spreads.iter().map(|s| s.matched as f64).sum();
    if !(n > 0.0) {
        return None;
    }
    let mean = |f: &dyn Fn(&LapSpread) -> f64| {
        spreads.iter().map(|s| s.matched as f64 * f(s)).sum::<f64>() / n
    };
    let rms = |f: &dyn Fn(&LapSpread) -> f64| mean(&|s| f(s).powi(2)).sqrt();
    Some(LapSpread {
        lap_time_s: mean(&|s| s.lap_time_s),
        lap_time_rel_std: rms(&|s| s.lap_time_rel_std),
        matched: n as usize,
        matched_fraction: mean(&|s| s.matched_fraction),
        position_rms_m: rms(&|s| s.position_rms_m),
        position_median_m: mean(&|s| s.position_median_m),
        horizontal_rms_m: rms(&|s| s.horizontal_rms_m),
        vertical_rms_m: rms(&|s| s.vertical_rms_m),
        speed_diff_rms_m_s: rms(&|s| s.speed_diff_rms_m_s),
        relative_speed_diff_rms: rms(&|s| s.relative_speed_diff_rms),
        mean_speed_m_s: mean(&|s| s.mean_speed_m_s),
    })
}

/// Heading against course: the sideslip `ψ − χ` (ψ the yaw of body x, χ the direction of the
/// horizontal velocity) and its least-squares line on the course rate χ̇. A pilot who turns
/// the camera into a turn before the drone's velocity follows gives a positive slope: the
/// heading leads the course by that many seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sideslip {
    pub mean_deg: f64,
    pub std_deg: f64,
    /// Line of sideslip \[rad\] on course rate \[rad/s\]: slope in seconds.
    pub on_course_rate: LinearFit,
}

/// Samples of (course rate χ̇ \[rad/s\], sideslip ψ − χ \[rad\]) at `rate_hz` where the horizontal
/// speed is at least `min_speed_m_s` (the course is undefined at hover).
pub fn sideslip_samples(
    traj: &dyn Trajectory,
    rate_hz: f64,
    min_speed_m_s: f64,
) -> Vec<(f64, f64)> {
    let (t0, t1) = (traj.start_s(), traj.end_s());
    let n = ((t1 - t0) * rate_hz).floor().max(0.0) as usize;
    (0..=n)
        .filter_map(|k| {
            let s = traj.state(t0 + k as f64 / rate_hz);
            let (v, a) = (s.velocity_m_s, s.acceleration_m_s2);
            let vh2 = v.x * v.x + v.y * v.y;
            if vh2 < min_speed_m_s * min_speed_m_s {
                return None;
            }
            let x = s.orientation * Vector3::x();
            let slip = (x.y.atan2(x.x) - v.y.atan2(v.x) + std::f64::consts::PI)
                .rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            Some(((v.x * a.y - v.y * a.x) / vh2, slip))
        })
        .collect()
}

/// [`Sideslip`] of a set of samples from [`sideslip_samples`].
pub fn sideslip(samples: &[(f64, f64)]) -> Option<Sideslip> {
    let rate: Vec<f64> = samples.iter().map(|s| s.0).collect();
    let slip: Vec<f64> = samples.iter().map(|s| s.1).collect();
    let fit = fit_line(&rate, &slip)?;
    let n = slip.len() as f64;
    let mean = slip.iter().sum::<f64>() / n;
    Some(Sideslip {
        mean_deg: mean.to_degrees(),
        std_deg: fit.y_std.to_degrees(),
        on_course_rate: fit,
    })
}

/// Smallest horizontal speed of a sideslip sample \[m/s\].
pub const SIDESLIP_MIN_SPEED_M_S: f64 = 2.0;

/// The lap spread of one sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceLaps {
    pub name: String,
    pub duration_s: f64,
    /// `None` when the flight holds no repeated lap.
    pub spread: Option<LapSpread>,
    /// `None` when it is never faster than [`SIDESLIP_MIN_SPEED_M_S`].
    pub sideslip: Option<Sideslip>,
}

/// What `identify-laps --trajectories` measures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LapIdentification {
    pub source: PathBuf,
    pub config: LapConfig,
    pub spline: SplineConfig,
    pub sequences: Vec<SequenceLaps>,
    /// The lap flights (matched fraction at least [`LapConfig::min_matched_fraction`]), pooled
    /// ([`pool_spreads`]).
    pub pooled: Option<LapSpread>,
    /// Their names.
    pub pooled_sequences: Vec<String>,
    /// The sideslip of the lap flights, pooled.
    pub pooled_sideslip: Option<Sideslip>,
    pub method: String,
}

/// Measures the successive-lap spread of every `<sequence>/groundtruth.txt` under `dir` (or
/// those named in `only`) on the simulator's spline fit.
pub fn identify_laps(
    dir: &Path,
    only: Option<&[String]>,
    config: &LapConfig,
    spline: &SplineConfig,
    jobs: usize,
) -> Result<LapIdentification> {
    check_sample_rate(config.sample_rate_hz)?;
    let files = trajectory_files(dir, only)?;
    let per = parallel_map(&files, jobs, |(name, file)| {
        let (traj, _) = fit_file(file, spline)?;
        let slip = sideslip_samples(&traj, config.sample_rate_hz, SIDESLIP_MIN_SPEED_M_S);
        Ok((
            SequenceLaps {
                name: name.clone(),
                duration_s: traj.end_s() - traj.start_s(),
                spread: successive_lap_spread(&path_samples(&traj, config.sample_rate_hz), config),
                sideslip: sideslip(&slip),
            },
            slip,
        ))
    })?;
    let sequences: Vec<SequenceLaps> = per.iter().map(|(s, _)| s.clone()).collect();
    let laps: Vec<&SequenceLaps> = sequences
        .iter()
        .filter(|s| {
            s.spread
                .is_some_and(|l| l.matched_fraction >= config.min_matched_fraction)
        })
        .collect();
    let spreads: Vec<LapSpread> = laps.iter().filter_map(|s| s.spread).collect();
    let pooled_slip: Vec<(f64, f64)> = per
        .iter()
        .filter(|(s, _)| laps.iter().any(|l| l.name == s.name))
        .flat_map(|(_, slip)| slip.iter().copied())
        .collect();
    Ok(LapIdentification {
        source: dir.to_path_buf(),
        config: config.clone(),
        spline: spline.clone(),
        pooled: pool_spreads(&spreads),
        pooled_sequences: laps.iter().map(|s| s.name.clone()).collect(),
        pooled_sideslip: sideslip(&pooled_slip),
        sequences,
        method: format!(
            "spline fit of each ground truth sampled at {} Hz; each sample's partner one lap later is the closest point (same direction of travel, within ±{:.0} % of the median lap time, at most {} m away) of the path one lap on; spread = distance to it (horizontal / vertical parts), speed spread = partner speed − sample speed; the first {} lap(s) (take-off) are not compared; pooled over the flights with at least {:.0} % of their samples matched",
            config.sample_rate_hz,
            100.0 * config.lap_time_window,
            config.max_match_m,
            config.skip_first_laps,
            100.0 * config.min_matched_fraction
        ),
    })
}
