//! The window's feature tracks (VINS `estimator/feature_manager.cpp`).
//!
//! Owns every track (its observations on the normalised plane, by window slot, the first one
//! the anchor; its inverse depth in the anchor), the blacklist of tracks rejected as outliers,
//! and what is computed from tracks alone: the keyframe decision
//! (`addFeatureCheckParallax`), linear triangulation, the features that enter the
//! optimisation, their projection factors, outlier detection by mean reprojection error and
//! the bookkeeping when a slot leaves the window (`removeBackShiftDepth`, `removeSecondNew`).
//! It must not change frame states or build frame factors (the window does); it reads the
//! states and camera poses it is given.

use crate::factors::projection::{Extrinsics, ProjectionFactor};
use crate::state::FrameState;
use icd_data::CameraFrame;
use nalgebra::{Matrix3, Matrix4, Vector3};
use std::collections::{HashMap, HashSet};

/// A camera pose `T_cam_world` as (rotation, translation).
pub(super) type CamPose = (Matrix3<f64>, Vector3<f64>);

/// Camera pose `T_cam_world` (rotation, translation) of a frame state.
pub(super) fn cam_from_world(s: &FrameState, extrinsics: &Extrinsics) -> CamPose {
    let r_wc = s.q.to_rotation_matrix().into_inner() * extrinsics.ric;
    let t_wc = s.q * extrinsics.tic + s.p;
    (r_wc.transpose(), -r_wc.transpose() * t_wc)
}

#[derive(Debug, Clone)]
struct Feature {
    /// `(slot, [x, y, 1])`, sorted by slot; the first is the anchor.
    obs: Vec<(usize, Vector3<f64>)>,
    inv_depth: Option<f64>,
}

/// The feature tracks of the window and the outlier blacklist.
#[derive(Debug, Clone, Default)]
pub(super) struct FeatureManager {
    tracks: HashMap<u64, Feature>,
    rejected: HashSet<u64>,
}

/// A feature found by outlier detection, with whether its error (not only its depth) is bad.
pub(super) type Outlier = (u64, bool);

impl FeatureManager {
    /// Drops every track and the blacklist (a new window).
    pub(super) fn clear(&mut self) {
        self.tracks.clear();
        self.rejected.clear();
    }

    /// Number of tracks held.
    pub(super) fn len(&self) -> usize {
        self.tracks.len()
    }

    /// Adds the frame's features to the tracks and returns true for a keyframe
    /// (`FeatureManager::addFeatureCheckParallax`).
    pub(super) fn add_frame_check_parallax(
        &mut self,
        slot: usize,
        frame: &CameraFrame,
        min_parallax: f64,
    ) -> bool {
        let (mut last_track, mut long_track, mut new_feat) = (0usize, 0usize, 0usize);
        for f in &frame.features {
            if self.rejected.contains(&f.id) || !(f.x.is_finite() && f.y.is_finite()) {
                continue;
            }
            let pts = Vector3::new(f.x, f.y, 1.0);
            match self.tracks.get_mut(&f.id) {
                Some(feat) => {
                    feat.obs.push((slot, pts));
                    last_track += 1;
                    if feat.obs.len() >= 4 {
                        long_track += 1;
                    }
                }
                None => {
                    self.tracks.insert(
                        f.id,
                        Feature {
                            obs: vec![(slot, pts)],
                            inv_depth: None,
                        },
                    );
                    new_feat += 1;
                }
            }
        }
        if slot < 2
            || last_track < 20
            || long_track < 40
            || new_feat as f64 > 0.5 * last_track as f64
        {
            return true;
        }
        // Mean parallax between slots slot−2 and slot−1 (not rotation-compensated, as VINS).
        let (a, b) = (slot - 2, slot - 1);
        let (mut sum, mut n) = (0.0, 0usize);
        for feat in self.tracks.values() {
            let pa = feat.obs.iter().find(|(s, _)| *s == a);
            let pb = feat.obs.iter().find(|(s, _)| *s == b);
            if let (Some((_, pa)), Some((_, pb))) = (pa, pb) {
                sum += (pa.xy() - pb.xy()).norm();
                n += 1;
            }
        }
        n == 0 || sum / n as f64 >= min_parallax
    }

    /// Linear DLT triangulation over all observations of features without depth; `poses[k]`
    /// is slot k's camera pose. A failed or too-near triangulation gets `init_depth`
    /// (VINS `INIT_DEPTH`).
    pub(super) fn triangulate(&mut self, poses: &[CamPose], init_depth: f64) {
        for feat in self.tracks.values_mut() {
            if feat.inv_depth.is_some() || feat.obs.len() < 2 {
                continue;
            }
            let mut a = nalgebra::DMatrix::zeros(2 * feat.obs.len(), 4);
            for (k, (slot, pts)) in feat.obs.iter().enumerate() {
                let (r, t) = &poses[*slot];
                let mut p = Matrix4::zeros();
                p.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
                p.fixed_view_mut::<3, 1>(0, 3).copy_from(t);
                a.row_mut(2 * k).copy_from(&(p.row(2) * pts.x - p.row(0)));
                a.row_mut(2 * k + 1)
                    .copy_from(&(p.row(2) * pts.y - p.row(1)));
            }
            let svd = a.svd(false, true);
            let Some(vt) = svd.v_t else { continue };
            let h = vt.row(vt.nrows() - 1);
            if h[3].abs() < 1e-12 {
                feat.inv_depth = Some(1.0 / init_depth);
                continue;
            }
            let x = Vector3::new(h[0] / h[3], h[1] / h[3], h[2] / h[3]);
            let (r, t) = &poses[feat.obs[0].0];
            let depth = (r * x + t).z;
            let depth = if depth.is_finite() && depth >= 0.1 {
                depth
            } else {
                init_depth
            };
            feat.inv_depth = Some(1.0 / depth);
        }
    }

    /// Features that enter the optimisation: at least `min_observations` and a depth, sorted
    /// by id (the landmark order of every problem built from them).
    pub(super) fn used(&self, min_observations: usize) -> Vec<u64> {
        let mut ids: Vec<u64> = self
            .tracks
            .iter()
            .filter(|(_, f)| f.obs.len() >= min_observations && f.inv_depth.is_some())
            .map(|(id, _)| *id)
            .collect();
        ids.sort_unstable();
        ids
    }

    /// True when the feature's anchor is `slot`.
    pub(super) fn anchored_at(&self, id: u64, slot: usize) -> bool {
        self.tracks[&id].obs[0].0 == slot
    }

    /// The inverse depths of `ids`, `default` for a feature without one.
    pub(super) fn inv_depths(&self, ids: &[u64], default: f64) -> Vec<f64> {
        ids.iter()
            .map(|id| self.tracks[id].inv_depth.unwrap_or(default))
            .collect()
    }

    /// Stores solved inverse depths (`rhos[k]` of `ids[k]`).
    pub(super) fn set_inv_depths(&mut self, ids: &[u64], rhos: &[f64]) {
        for (id, rho) in ids.iter().zip(rhos) {
            if let Some(f) = self.tracks.get_mut(id) {
                f.inv_depth = Some(*rho);
            }
        }
    }

    /// Forgets every depth (re-triangulated when needed) and the blacklist: after a failed
    /// window both were judged against wrong states.
    pub(super) fn forget_depths_and_rejections(&mut self) {
        for f in self.tracks.values_mut() {
            f.inv_depth = None;
        }
        // Rejections were judged against the failed window's states.
        self.rejected.clear();
    }

    /// Projection factors of `ids` (landmark k = `ids[k]`) from the anchor to every other
    /// observation; with `only_anchor`, only of features anchored in that slot.
    pub(super) fn projection_factors(
        &self,
        ids: &[u64],
        only_anchor: Option<usize>,
        sqrt_info: f64,
    ) -> Vec<ProjectionFactor> {
        let mut out = Vec::with_capacity(ids.iter().map(|id| self.tracks[id].obs.len()).sum());
        for (lm, id) in ids.iter().enumerate() {
            let f = &self.tracks[id];
            let (a, pts_a) = f.obs[0];
            if only_anchor.is_some_and(|s| s != a) {
                continue;
            }
            for &(j, pts_j) in &f.obs[1..] {
                out.push(ProjectionFactor {
                    i: a,
                    j,
                    landmark: lm,
                    pts_i: pts_a,
                    pts_j,
                    sqrt_info,
                });
            }
        }
        out
    }

    /// Features of `ids` with non-positive depth or mean reprojection error above `threshold`
    /// (`outliersRejection`, `solve_flag == 2` removal); `factors` are their projection factors.
    pub(super) fn find_outliers(
        &self,
        ids: &[u64],
        factors: &[ProjectionFactor],
        frames: &[FrameState],
        extrinsics: &Extrinsics,
        threshold: f64,
    ) -> Vec<Outlier> {
        // Indexed by landmark (the factors' `landmark` is the position in `ids`); `n = 0` for a
        // landmark without factors.
        let mut err: Vec<(f64, usize)> = vec![(0.0, 0); ids.len()];
        let rhos: Vec<f64> = ids
            .iter()
            .map(|id| self.tracks[id].inv_depth.unwrap_or(0.0))
            .collect();
        for p in factors {
            let rho = rhos[p.landmark];
            let e = match p.residual(&frames[p.i], &frames[p.j], rho, extrinsics) {
                Some(r) => r.norm() / p.sqrt_info,
                None => f64::INFINITY,
            };
            let entry = &mut err[p.landmark];
            entry.0 += e;
            entry.1 += 1;
        }
        let mut outliers = Vec::new();
        for (lm, id) in ids.iter().enumerate() {
            let bad_depth = self.tracks[id].inv_depth.is_none_or(|r| !(r > 0.0));
            // VINS averages over every observation including the anchor (zero error there).
            let (s, n) = err[lm];
            let bad_err = n > 0 && s / (n as f64 + 1.0) > threshold;
            if bad_depth || bad_err {
                outliers.push((*id, bad_err));
            }
        }
        outliers
    }

    /// Drops the outliers' tracks; those with a bad error are blacklisted.
    pub(super) fn remove_outliers(&mut self, outliers: &[Outlier]) -> usize {
        for &(id, bad_err) in outliers {
            self.tracks.remove(&id);
            if bad_err {
                self.rejected.insert(id);
            }
        }
        outliers.len()
    }

    /// Slot 0 leaves the window (MARGIN_OLD, `removeBackShiftDepth`): features anchored there
    /// move their anchor to the next observation, the depth carried through the world point
    /// with the old camera poses `old_cams` (slot k's before the shift); every slot index
    /// drops by one. A feature left with fewer than two observations is dropped.
    pub(super) fn shift_out_oldest(&mut self, old_cams: &[CamPose]) {
        let (r0, t0) = old_cams[0];
        self.tracks.retain(|_, f| {
            if f.obs[0].0 == 0 {
                let (_, pts0) = f.obs.remove(0);
                if f.obs.len() < 2 {
                    return false;
                }
                if let Some(rho) = f.inv_depth {
                    // World point from the old anchor, depth in the new anchor.
                    let x_w = r0.transpose() * (pts0 / rho - t0);
                    let (r1, t1) = &old_cams[f.obs[0].0];
                    let z = (r1 * x_w + t1).z;
                    f.inv_depth = (z > 0.1 && z.is_finite()).then(|| 1.0 / z);
                }
            }
            for o in &mut f.obs {
                o.0 -= 1;
            }
            true
        });
    }

    /// Slot `s` leaves the window (MARGIN_SECOND_NEW, `removeSecondNew`): its observations
    /// are discarded, later slots move down by one; a feature anchored there loses its depth.
    pub(super) fn remove_slot(&mut self, s: usize) {
        self.tracks.retain(|_, f| {
            let anchor_removed = f.obs[0].0 == s;
            f.obs.retain(|o| o.0 != s);
            for o in &mut f.obs {
                if o.0 > s {
                    o.0 -= 1;
                }
            }
            if anchor_removed {
                f.inv_depth = None;
            }
            !f.obs.is_empty()
        });
    }
}
