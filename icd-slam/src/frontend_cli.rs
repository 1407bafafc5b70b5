//! The binary's front-end arguments and the `icd-slam frontend` command (images → tracks files).
//! Parsing and file plumbing only; the tracking is `icd_slam::frontend`.

use anyhow::{Context, Result};
use clap::{Args, Parser};
use icd_slam::frontend::output::write_frontend_outputs;
use icd_slam::frontend::{FrontendChoice, FrontendReport, TrackerConfig, track_stream};
use std::path::PathBuf;

/// The tracker's settings on the command line (defaults: VINS-Fusion's, with `equalize`).
#[derive(Debug, Clone, Args)]
pub struct TrackerArgs {
    /// Features kept per frame (VINS `max_cnt`).
    #[arg(long, default_value_t = 150)]
    pub max_features: usize,
    /// Skip the CLAHE equalisation (VINS `equalize: 0`).
    #[arg(long)]
    pub no_equalize: bool,
    /// Track without the gyroscope's rotation-aided prediction.
    #[arg(long)]
    pub no_rotation_prediction: bool,
    /// Reject outliers with RANSAC on the fundamental matrix (VINS `rejectWithF`, 1 px at a
    /// 460-px virtual focal length).
    #[arg(long)]
    pub reject_with_f: bool,
}

impl TrackerArgs {
    pub fn config(&self, stereo: bool) -> Result<TrackerConfig> {
        anyhow::ensure!(self.max_features > 0, "--max-features must be positive");
        Ok(TrackerConfig {
            max_features: self.max_features,
            equalize: !self.no_equalize,
            rotation_prediction: !self.no_rotation_prediction,
            reject_with_f: self.reject_with_f,
            stereo,
            ..TrackerConfig::default()
        })
    }
}

/// `icd-slam frontend`: tracks a sequence's camera images and writes a sequence directory with
/// `images.txt`, `features.txt` (and `features_cam1.txt` with --stereo), the IMU, ground
/// truth, `calibration.json` and `frontend.json`. Repeat a run from these tracks with
/// `icd-slam --data <parent of OUT> --sequence <name of OUT> --frontend tracks`.
#[derive(Debug, Parser)]
#[command(name = "icd-slam frontend", bin_name = "icd-slam frontend")]
pub struct FrontendCommand {
    /// Dataset directory (one sub-directory per sequence).
    #[arg(long)]
    data: PathBuf,
    /// Sequence name (sub-directory of --data).
    #[arg(long)]
    sequence: String,
    /// Output sequence directory.
    #[arg(long)]
    out: PathBuf,
    /// Also track cam0's points into cam1 (left → right KLT with the reverse check).
    #[arg(long)]
    stereo: bool,
    #[command(flatten)]
    tracker: TrackerArgs,
    #[command(flatten)]
    read: icd_data::dataset::ReadArgs,
}

impl FrontendCommand {
    pub fn run(&self) -> Result<()> {
        let dir = self.data.join(&self.sequence);
        let seq = icd_data::dataset::load_sequence_with(&dir, &self.read.options())
            .with_context(|| format!("loading {}", dir.display()))?;
        let images = seq.images.as_ref().with_context(|| {
            format!(
                "{}: no camera images (EuRoC mav0/cam0/data.csv, or UZH-FPV images.txt with img/ and a camchain-imucam yaml)",
                dir.display()
            )
        })?;
        let config = self.tracker.config(self.stereo)?;
        anyhow::ensure!(
            !self.stereo || images.cam1.is_some(),
            "{}: --stereo needs a second camera (mav0/cam1, or right_images.txt)",
            dir.display()
        );
        let output = track_stream(images, &seq.imu, &config)
            .with_context(|| format!("tracking the images of {}", dir.display()))?;
        let report = FrontendReport::of_images(FrontendChoice::Images, &output, &config);
        write_frontend_outputs(&self.out, &seq, &images.cam0.calibration, &output, &report)
            .with_context(|| format!("writing {}", self.out.display()))?;
        eprintln!(
            "{}: {} frames, {:.1} features per frame, {:.2} ms per frame (decode + track)",
            self.sequence,
            report.frames,
            report.mean_features_per_frame,
            report.ms_per_frame.unwrap_or(f64::NAN)
        );
        println!("{}", self.out.display());
        Ok(())
    }
}
