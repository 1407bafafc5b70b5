//! The slide: which state leaves the window after a frame and how (VINS
//! `estimator/estimator.cpp`, `slideWindow` and the marginalization in `optimization`).
//!
//! Owns [`MarginFlag`] and the two slides: MARGIN_OLD marginalizes slot 0 with its IMU,
//! visual, NN (displacement or the paper's velocity) and smoothness factors into the new
//! prior and re-anchors its features; MARGIN_SECOND_NEW drops slot n−1's visual and NN
//! measurements, merges its IMU interval into the previous one and marginalizes it out of the
//! prior. It must not decide the flag (the keyframe decision is the feature manager's) or
//! optimise.

use super::Estimator;
use super::features::cam_from_world;
use crate::SlamError;
use crate::factors::FrameFactor;
use crate::factors::imu::ImuFactor;
use crate::marginalization::marginalize;
use crate::solver::{Problem, Variables};

/// Which state leaves the window after this frame (VINS `MarginalizationFlag`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MarginFlag {
    Old,
    SecondNew,
}

impl Estimator {
    /// MARGIN_OLD: marginalize slot 0 and re-anchor its features in their next observation.
    pub(super) fn slide_old(&mut self) -> Result<(), SlamError> {
        let ids: Vec<u64> = self
            .used_features()
            .into_iter()
            .filter(|id| self.features.anchored_at(*id, 0))
            .collect();
        let mut ff: Vec<Box<dyn FrameFactor + '_>> = Vec::new();
        if let Some(p) = &self.prior {
            ff.push(Box::new(p));
        }
        if let Some(f) = self.pre.first().and_then(|p| ImuFactor::new(0, 1, p)) {
            let blocks = f.block_chi2(&self.frames);
            if let Some(c) = f.cost(&self.frames)
                && c.is_finite()
                && blocks.iter().all(|b| b.is_finite())
            {
                self.imu_chi2.sum += 2.0 * c;
                self.imu_chi2.count += 1;
                for (s, b) in self.imu_chi2.block_sum.iter_mut().zip(blocks) {
                    *s += b;
                }
            }
            ff.push(Box::new(f));
        }
        // Every NN factor anchored at slot 0 (those ending there, and the anchored ones ending
        // later) leaves with it.
        for k in 0..self.frames.len() {
            ff.extend(self.nn_factors(k, Some(0)));
        }
        if self.frames.len() > 1
            && let Some(f) = self.smoothness_factor(0)
        {
            ff.push(Box::new(f));
        }
        let problem = Problem {
            frame_factors: ff,
            projections: self.projection_factors(&ids, Some(0)),
            extrinsics: self.extrinsics,
            huber: Some(self.config.huber),
        };
        let vars = Variables {
            frames: self.frames.clone(),
            inv_depths: self.features.inv_depths(&ids, 0.2),
        };
        let new_prior = marginalize(&problem, &vars, &[0])?;
        drop(problem);
        self.prior = new_prior.filter(|p| p.is_finite()).map(|mut p| {
            p.remap_slots(|s| s - 1);
            p
        });

        // Re-anchor (removeBackShiftDepth) with the old slot-0 pose, then shift slots.
        let old_cams: Vec<_> = self
            .frames
            .iter()
            .map(|s| cam_from_world(s, &self.extrinsics))
            .collect();
        self.features.shift_out_oldest(&old_cams);
        let t0 = self.frames[0].t;
        self.frames.remove(0);
        self.pre.remove(0);
        self.nn_meas.remove(0);
        for entries in &mut self.nn_meas {
            entries.retain(|e| (e.anchor_t - t0).abs() > 1e-6);
        }
        Ok(())
    }

    /// MARGIN_SECOND_NEW: drop slot n−1 (its visual measurements are discarded, its IMU
    /// interval is merged into the previous one, the prior loses it by marginalization).
    pub(super) fn slide_second_new(&mut self) -> Result<(), SlamError> {
        let s = self.frames.len() - 2;
        if let Some(prior) = self.prior.take() {
            if prior.index_of(s).is_some() {
                let problem = Problem {
                    frame_factors: vec![Box::new(&prior)],
                    projections: vec![],
                    extrinsics: self.extrinsics,
                    huber: None,
                };
                let vars = Variables {
                    frames: self.frames.clone(),
                    inv_depths: vec![],
                };
                let p = marginalize(&problem, &vars, &[s])?;
                self.prior = p.filter(|p| p.is_finite());
            } else {
                self.prior = Some(prior);
            }
            if let Some(p) = self.prior.as_mut() {
                p.remap_slots(|k| if k > s { k - 1 } else { k });
            }
        }
        let merged = self.pre.remove(s);
        self.pre[s - 1].append(&merged);
        self.frames.remove(s);
        let dropped = self.nn_meas.remove(s);
        self.reattach_after_second_new(s, dropped);
        self.features.remove_slot(s);
        Ok(())
    }

    /// After slot `s` left by MARGIN_SECOND_NEW (the next frame is now slot `s`): its
    /// measurements move to the next frame when `NnFactorConfig::reattach_dropped` (else they
    /// are lost, as in VINS, and counted), and the next frame's measurements anchored at the
    /// dropped state are re-anchored.
    fn reattach_after_second_new(&mut self, s: usize, dropped: Vec<super::nn::NnEntry>) {
        let reattach = self.config.nn.is_some_and(|nn| {
            nn.reattach_dropped && nn.factor == super::NnFactorKind::Displacement
        });
        let next = self.frames[s];
        let mut moved = Vec::new();
        for e in std::mem::take(&mut self.nn_meas[s]) {
            moved.extend(self.reattach(e, &next));
        }
        if reattach {
            for e in dropped {
                let kept = self.reattach(e, &next);
                self.nn_reattached += kept.is_some() as usize;
                moved.extend(kept);
            }
        } else {
            self.nn_dropped_second_new += dropped.len();
        }
        self.nn_meas[s] = moved;
    }
}
