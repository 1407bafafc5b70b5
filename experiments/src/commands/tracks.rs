//! `experiments tracks`: one frame of a sequence with the front-end's tracks drawn over its
//! image (people want to see what the tracker does).
//!
//! The observations come from `icd_slam::frontend::prepare_frames` (features.txt or the images,
//! as `--frontend` says); track lengths and previous positions are counted from the frames
//! before the drawn one.

use crate::error::{ExpError, Result};
use crate::figures::{TrackPoint, TracksFigure, plot_frame_tracks};
use icd_slam::frontend::{FrontendChoice, TrackerConfig, prepare_frames, stream::decode};
use std::collections::HashMap;
use std::path::Path;

/// What to draw.
#[derive(Debug, Clone)]
pub struct TracksRequest<'a> {
    pub data: &'a Path,
    pub sequence: &'a str,
    /// Frame index; `None` = the last frame.
    pub frame: Option<usize>,
    pub frontend: FrontendChoice,
    pub tracker: TrackerConfig,
    pub read: icd_data::dataset::ReadOptions,
    pub out: &'a Path,
}

/// Draws the figure; returns the number of points drawn.
pub fn draw_tracks(req: &TracksRequest) -> Result<usize> {
    let dir = req.data.join(req.sequence);
    let mut seq = icd_data::dataset::load_sequence_with(&dir, &req.read)?;
    let report = prepare_frames(&mut seq, req.frontend, &req.tracker)
        .map_err(|e| ExpError::Input(format!("camera input of {}: {e}", req.sequence)))?;
    let frames = seq.frames.as_deref().unwrap_or_default();
    let camera = seq.camera.as_ref().ok_or_else(|| {
        ExpError::Input(format!("sequence {} has no camera calibration", seq.name))
    })?;
    if frames.is_empty() {
        return Err(ExpError::Input(format!(
            "sequence {} has no camera frames",
            seq.name
        )));
    }
    let k = req.frame.unwrap_or(frames.len() - 1);
    if k >= frames.len() {
        return Err(ExpError::Input(format!(
            "--frame {k}: sequence {} has {} frames (0 to {})",
            seq.name,
            frames.len(),
            frames.len() - 1
        )));
    }
    // Track length = consecutive frames up to k in which the id appears.
    let mut length: HashMap<u64, u32> = HashMap::new();
    for f in &frames[..=k] {
        let mut next = HashMap::with_capacity(f.features.len());
        for o in &f.features {
            next.insert(o.id, length.get(&o.id).copied().unwrap_or(0) + 1);
        }
        length = next;
    }
    let previous: HashMap<u64, (f64, f64)> = match k.checked_sub(1) {
        Some(p) => frames[p]
            .features
            .iter()
            .map(|o| (o.id, (o.u_px, o.v_px)))
            .collect(),
        None => HashMap::new(),
    };
    let points: Vec<TrackPoint> = frames[k]
        .features
        .iter()
        .map(|o| TrackPoint {
            u_px: o.u_px,
            v_px: o.v_px,
            previous_px: previous.get(&o.id).copied(),
            length: length[&o.id],
        })
        .collect();
    // With images, frame k is cam0's image k.
    let image = match (&seq.images, report.input) {
        (Some(images), "images") => Some(
            decode(&images.cam0.frames[k], &images.cam0.calibration)
                .map_err(|e| ExpError::Input(e.to_string()))?,
        ),
        _ => None,
    };
    let t_rel = frames[k].t_s - frames[0].t_s;
    let settings = match &report.tracker {
        Some(t) => format!(
            "tracked from the images (≤ {} features, {:.0}-px spacing, CLAHE {}, forward–backward ≤ {} px)",
            t.max_features,
            t.min_distance_px(camera.width_px as usize),
            if t.equalize { "on" } else { "off" },
            t.flow_back_max_px
        ),
        None => "observations from features.txt".to_string(),
    };
    let fig = TracksFigure {
        title: format!(
            "{}: frame {k} of {} with its tracks",
            seq.name,
            frames.len()
        ),
        subtitle: format!(
            "t = {t_rel:.2} s, {} points, {settings}; lines: motion since the previous frame",
            points.len()
        ),
        simulated: seq.source.simulated,
        width_px: camera.width_px,
        height_px: camera.height_px,
        image: image.as_ref(),
        points,
    };
    plot_frame_tracks(req.out, &fig)?;
    Ok(fig.points.len())
}
