//! The paper's bootstrap anchoring: ICD-Net displacements chained into a track of "NN
//! positions" in the SLAM world.
//!
//! Paper, §"Data Preprocessing" (Bootstrap Phase / Transition to Pure Neural Network):
//! the network runs at 10 Hz on 1-s windows, so each prediction `Δp_NN^i` is the displacement
//! over the second ending at sample `i`. For the first 10 samples
//! `p_NN^i = p_SLAM^{i−10} + R_W→SLAM·Δp_NN^i` ("the SLAM position one second ago"); after 10
//! samples `p_NN^i = p_NN^{i−10} + R_W→SLAM·Δp_NN^i`, "a continuous sliding window of neural
//! network positions". At exactly 10 Hz, sample `i − 10` is the one 1 s earlier; the runner's
//! samples sit on camera frames (≥ 0.1 s apart, skipped when a window is unavailable), so this
//! module looks the anchor up **by time** (`t_i − Δt`, `Δt` the window) — the paper's "one
//! second ago" — interpolating linearly between the two bracketing track samples. On a regular
//! 10-Hz schedule the two readings give the same anchor (tested).
//!
//! How the track enters the estimator: the paper writes only that the NN positions "are used
//! later in the optimization"; the only NN residuals it defines are the velocity residual
//! `v_i − R_W→SLAM·d_NN/Δt` and the smoothness residual, and neither contains a position. So the
//! estimator keeps the velocity factor (`factors::nn_velocity`) unchanged, and the track is
//! *recorded and published* beside the estimate (`RunOutput::nn_trajectory`, `EST.nn.tum`): the
//! network-only position the paper's system carries, which keeps moving through a camera
//! blackout. A position factor built from it is not implemented (README, "left").
//!
//! Owns: the anchoring rule and the track. It must not run the network, align frames (the
//! runner's Procrustes step gives `R_W→SLAM`) or know where SLAM positions come from (the caller
//! passes a lookup; the runner uses its published newest-frame trajectory, i.e. what SLAM had
//! reported at that time).
//!
//! Edge cases (not in the paper, chosen here): a sample whose anchor time has no SLAM estimate
//! yet (before the first published frame) is dropped and does not count towards the 10; after
//! the bootstrap, an anchor time the NN track does not cover (a gap of more than the window,
//! e.g. network windows unavailable for over a second) is re-anchored to SLAM and labelled so.

use nalgebra::{Matrix3, Vector3};

/// Bootstrap length of the paper: "the first 10 samples at 10 Hz".
pub const PAPER_BOOTSTRAP_SAMPLES: usize = 10;

/// Which position a track sample was anchored to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Anchor {
    /// `p_SLAM(t − Δt)`: the bootstrap (or a re-anchor after a gap in the track).
    Slam,
    /// `p_NN(t − Δt)`: the track itself.
    Nn,
}

/// One NN position: `position_m = anchor(anchor_t_s) + R_W→SLAM·d_NN`, in the SLAM world.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct NnPosition {
    pub t_s: f64,
    pub position_m: Vector3<f64>,
    pub anchor: Anchor,
    pub anchor_t_s: f64,
}

/// The NN position track (module docs).
#[derive(Debug, Clone)]
pub struct NnPositionTrack {
    /// Samples anchored to SLAM before switching to the track (10 in the paper).
    pub bootstrap_samples: usize,
    /// An anchor time this close \[s\] outside the track's first/last sample uses that sample
    /// (frame times jitter around the 10-Hz grid). Default 0.05 s = half a 10-Hz period.
    pub tolerance_s: f64,
    samples: Vec<NnPosition>,
}

impl Default for NnPositionTrack {
    fn default() -> Self {
        Self::new(PAPER_BOOTSTRAP_SAMPLES, 0.05)
    }
}

impl NnPositionTrack {
    pub fn new(bootstrap_samples: usize, tolerance_s: f64) -> Self {
        Self {
            bootstrap_samples,
            tolerance_s,
            samples: Vec::new(),
        }
    }

    /// The track so far, in time order.
    pub fn positions(&self) -> &[NnPosition] {
        &self.samples
    }

    /// The track's position at `t`: linear between the bracketing samples, or the first / last
    /// sample within `tolerance_s`; `None` where the track does not reach.
    pub fn position_at(&self, t: f64) -> Option<Vector3<f64>> {
        let (first, last) = (self.samples.first()?, self.samples.last()?);
        if t <= first.t_s {
            return (first.t_s - t <= self.tolerance_s).then_some(first.position_m);
        }
        if t >= last.t_s {
            return (t - last.t_s <= self.tolerance_s).then_some(last.position_m);
        }
        let hi = self.samples.partition_point(|s| s.t_s <= t);
        let (a, b) = (&self.samples[hi - 1], &self.samples[hi]);
        let s = (t - a.t_s) / (b.t_s - a.t_s);
        Some(a.position_m.lerp(&b.position_m, s))
    }

    /// Adds the prediction for the window `[t_end − window_s, t_end]`: `d_nn_world` is the
    /// network's displacement in its (ground-truth) world, `r_slam_world` the Procrustes
    /// `R_W→SLAM`, `slam_position(t)` the SLAM position estimate at `t` (used for the bootstrap).
    /// Returns the new sample, or `None` when it cannot be anchored (non-finite input, time not
    /// after the last sample, no SLAM position at the anchor time during the bootstrap).
    pub fn push(
        &mut self,
        t_end: f64,
        window_s: f64,
        d_nn_world: &Vector3<f64>,
        r_slam_world: &Matrix3<f64>,
        slam_position: impl Fn(f64) -> Option<Vector3<f64>>,
    ) -> Option<NnPosition> {
        if !(t_end.is_finite() && window_s > 0.0 && d_nn_world.iter().all(|x| x.is_finite())) {
            return None;
        }
        if self.samples.last().is_some_and(|l| t_end <= l.t_s) {
            return None;
        }
        let tau = t_end - window_s;
        let from_track = if self.samples.len() >= self.bootstrap_samples {
            self.position_at(tau)
        } else {
            None
        };
        let (anchor, p0) = match from_track {
            Some(p) => (Anchor::Nn, p),
            None => (Anchor::Slam, slam_position(tau)?),
        };
        if !p0.iter().all(|x| x.is_finite()) {
            return None;
        }
        let s = NnPosition {
            t_s: t_end,
            position_m: p0 + r_slam_world * d_nn_world,
            anchor,
            anchor_t_s: tau,
        };
        self.samples.push(s);
        Some(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::exp_so3;

    /// Analytic motion in the network's (ground-truth) world.
    fn p_gt(t: f64) -> Vector3<f64> {
        Vector3::new(2.0 * t, (1.3 * t).sin(), 0.5 * t * t - 0.1 * t)
    }

    /// Exact displacements at exactly 10 Hz: the track equals the true positions (in the SLAM
    /// world), the first 10 samples are anchored to SLAM 1 s earlier and the rest to sample
    /// `i − 10` of the track (the paper's index rule). SLAM is exact before the first sample and
    /// off by 100 m afterwards, so any SLAM anchor after the switch-over would show.
    #[test]
    fn exact_displacements_reproduce_the_true_positions() {
        let r = exp_so3(&Vector3::new(0.2, -0.1, 0.9))
            .to_rotation_matrix()
            .into_inner();
        let t_first = 3.0;
        let slam = |t: f64| {
            Some(
                r * p_gt(t)
                    + if t > t_first - 0.05 {
                        Vector3::repeat(100.0)
                    } else {
                        Vector3::zeros()
                    },
            )
        };
        let mut track = NnPositionTrack::default();
        for i in 0..60 {
            let t = t_first + 0.1 * i as f64;
            let d = p_gt(t) - p_gt(t - 1.0);
            let s = track.push(t, 1.0, &d, &r, slam).expect("anchored");
            assert!(
                (s.position_m - r * p_gt(t)).norm() < 1e-9,
                "sample {i}: {} vs {}",
                s.position_m,
                r * p_gt(t)
            );
            assert_eq!(
                s.anchor,
                if i < 10 { Anchor::Slam } else { Anchor::Nn },
                "sample {i}"
            );
            if i >= 10 {
                // Time lookup = the paper's index rule at 10 Hz.
                let back = track.positions()[i - 10];
                assert!((s.anchor_t_s - back.t_s).abs() < 1e-9);
            }
        }
        assert_eq!(track.positions().len(), 60);
    }

    /// A SLAM error at the anchors of the bootstrap is inherited by the whole track (the paper's
    /// chaining has no correction after it); noisy displacements accumulate as a random walk
    /// per 1-s chain.
    #[test]
    fn bootstrap_error_is_carried_and_noise_accumulates() {
        let r = Matrix3::identity();
        let offset = Vector3::new(0.3, -0.2, 0.1);
        let mut track = NnPositionTrack::default();
        for i in 0..40 {
            let t = 5.0 + 0.1 * i as f64;
            let d = p_gt(t) - p_gt(t - 1.0);
            let s = track
                .push(t, 1.0, &d, &r, |u| Some(p_gt(u) + offset))
                .unwrap();
            assert!((s.position_m - p_gt(t) - offset).norm() < 1e-9);
        }
        // +0.01 m on every displacement: sample i carries (⌊i/10⌋ + 1)·0.01 m.
        let mut track = NnPositionTrack::default();
        for i in 0..35 {
            let t = 5.0 + 0.1 * i as f64;
            let d = p_gt(t) - p_gt(t - 1.0) + Vector3::new(0.01, 0.0, 0.0);
            let s = track.push(t, 1.0, &d, &r, |u| Some(p_gt(u))).unwrap();
            let expect = (i / 10 + 1) as f64 * 0.01;
            assert!(
                (s.position_m.x - p_gt(t).x - expect).abs() < 1e-9,
                "sample {i}"
            );
        }
    }

    /// Irregular frame times: the anchor is interpolated at `t − 1 s`, so exact displacements on
    /// *linear* motion still give exact positions; a missing SLAM anchor drops the sample
    /// (not counted towards the bootstrap); a gap longer than the window re-anchors to SLAM.
    #[test]
    fn irregular_schedule_missing_anchor_and_gap() {
        let lin = |t: f64| Vector3::new(1.5 * t, -0.5 * t, 2.0);
        let r = Matrix3::identity();
        let slam = |t: f64| (t >= 1.0).then(|| lin(t));
        let mut track = NnPositionTrack::default();
        // Anchor time 0.5 s < 1.0 s: no SLAM position, dropped.
        assert!(
            track
                .push(1.5, 1.0, &(lin(1.5) - lin(0.5)), &r, slam)
                .is_none()
        );
        assert!(track.positions().is_empty());
        let mut t = 2.0;
        let mut k = 0;
        while t < 6.0 {
            let s = track
                .push(t, 1.0, &(lin(t) - lin(t - 1.0)), &r, slam)
                .unwrap();
            assert!((s.position_m - lin(t)).norm() < 1e-9);
            assert_eq!(s.anchor, if k < 10 { Anchor::Slam } else { Anchor::Nn });
            k += 1;
            t += if k % 3 == 0 { 0.1333 } else { 0.0667 } + 0.0333;
        }
        // 2 s without samples: t − 1 s is not covered by the track, back to SLAM.
        let t_gap = track.positions().last().unwrap().t_s + 2.0;
        let s = track
            .push(t_gap, 1.0, &(lin(t_gap) - lin(t_gap - 1.0)), &r, slam)
            .unwrap();
        assert_eq!(s.anchor, Anchor::Slam);
        // Times must increase; non-finite input is refused.
        assert!(
            track
                .push(t_gap, 1.0, &Vector3::zeros(), &r, slam)
                .is_none()
        );
        assert!(
            track
                .push(
                    t_gap + 0.1,
                    1.0,
                    &Vector3::new(f64::NAN, 0.0, 0.0),
                    &r,
                    slam
                )
                .is_none()
        );
    }
}
