//! The visual front-end: camera images in, the feature observations the estimator reads out.
//!
//! One code path serves both inputs: the simulator's (or a previous run's) `features.txt`
//! tracks, and camera images tracked here with VINS-Fusion's `feature_tracker` semantics. Both
//! end as `Sequence::frames` (`[id, x, y, u, v, vx, vy]` per observation), so the estimator
//! after it is unchanged.
//!
//! Reading order:
//! 1. [`camera`] — pinhole + radial–tangential (EuRoC) and + equidistant (UZH-FPV, Kalibr)
//!    models: projection, undistortion, Jacobians (icd-data's, shared with the renderer).
//! 2. [`clahe`], [`pyramid`], [`corners`], [`lk`] — the image primitives: CLAHE, the Gaussian
//!    pyramid with Scharr derivatives, Shi–Tomasi corners, pyramidal Lucas–Kanade.
//! 3. [`epipolar`] — essential / fundamental matrices, RANSAC, homographies (outlier rejection
//!    and the tests' independent truth).
//! 4. [`tracker`] — the per-frame tracking state machine (`FeatureTracker::trackImage`).
//! 5. [`stream`] — a sequence's images through the tracker, with the gyro prediction.
//!
//! 6. [`output`] — the `icd-slam frontend` command's sequence directory (atomic writes
//!    through icd-data's writers).
//!
//! It must not know about the estimator's state or factors.

mod border;
pub use icd_data::camera;
pub mod clahe;
pub mod corners;
pub mod epipolar;
pub mod lk;
pub mod output;
pub mod pyramid;
pub mod stream;
pub mod tracker;

pub use stream::{FrontendError, FrontendOutput, FrontendTiming, track_stream};
pub use tracker::{FeatureTracker, TrackedFrame, TrackerConfig};

use icd_data::Sequence;
use serde::Serialize;

/// Where a run's camera observations come from (`--frontend`, the same values in `icd-slam` and
/// `experiments`; the doc lines are their help).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum FrontendChoice {
    /// `features.txt` when the sequence has it, else its camera images.
    Auto,
    /// Track the camera images (EuRoC `mav0/cam0`, UZH-FPV `images.txt` + `img/`), even when
    /// `features.txt` exists.
    Images,
    /// Read `features.txt` only.
    Tracks,
}

/// What the front-end did for a run, recorded in its summary.
#[derive(Debug, Clone, Serialize)]
pub struct FrontendReport {
    /// `"tracks"` (features.txt) or `"images"` (tracked here).
    pub input: &'static str,
    pub choice: FrontendChoice,
    pub frames: usize,
    pub mean_features_per_frame: f64,
    /// The tracker's settings, with images.
    pub tracker: Option<TrackerConfig>,
    /// Decode + track time per frame \[ms\], with images.
    pub ms_per_frame: Option<f64>,
}

/// Makes `seq.frames` from the chosen input. With images, `seq.camera` becomes cam0's
/// calibration (the model the observations were lifted with). Errors say what the sequence lacks for the choice.
pub fn prepare_frames(
    seq: &mut Sequence,
    choice: FrontendChoice,
    config: &TrackerConfig,
) -> Result<FrontendReport, FrontendError> {
    let use_images = match choice {
        FrontendChoice::Tracks => false,
        FrontendChoice::Images => true,
        FrontendChoice::Auto => seq.frames.is_none(),
    };
    if !use_images {
        let frames = seq.frames.as_ref().ok_or_else(|| {
            FrontendError::Input(format!(
                "sequence {} has no feature tracks (features.txt); --frontend images tracks its camera images",
                seq.name
            ))
        })?;
        return Ok(FrontendReport {
            input: "tracks",
            choice,
            frames: frames.len(),
            mean_features_per_frame: mean_features(frames),
            tracker: None,
            ms_per_frame: None,
        });
    }
    let images = seq.images.as_ref().ok_or_else(|| {
        FrontendError::Input(format!(
            "sequence {} has no camera images (EuRoC mav0/cam0/data.csv or UZH-FPV images.txt with img/ and a camchain-imucam yaml){}",
            seq.name,
            if seq.frames.is_some() { "; --frontend tracks reads its features.txt" } else { "" }
        ))
    })?;
    let out = track_stream(images, &seq.imu, config)?;
    let report = FrontendReport::of_images(choice, &out, config);
    // The observations were lifted with cam0's model: it is the run's camera.
    seq.camera = Some(images.cam0.calibration.clone());
    seq.frames = Some(out.frames);
    Ok(report)
}

impl FrontendReport {
    /// The report of a stream tracked from images.
    pub fn of_images(choice: FrontendChoice, out: &FrontendOutput, config: &TrackerConfig) -> Self {
        let frames = out.frames.len();
        Self {
            input: "images",
            choice,
            frames,
            mean_features_per_frame: mean_features(&out.frames),
            tracker: Some(config.clone()),
            ms_per_frame: (frames > 0)
                .then(|| 1e3 * (out.timing.decode_s + out.timing.track_s) / frames as f64),
        }
    }
}

fn mean_features(frames: &[icd_data::CameraFrame]) -> f64 {
    if frames.is_empty() {
        return 0.0;
    }
    frames.iter().map(|f| f.features.len()).sum::<usize>() as f64 / frames.len() as f64
}
