//! The files of `icd-slam frontend`: a sequence directory in the UZH-FPV layout whose camera
//! frames are the tracker's, so any run can be repeated from tracks and a person can read them.
//!
//! `images.txt` (frame times, the source image paths), `features.txt` (cam0's observations),
//! `features_cam1.txt` with stereo, `imu.txt` and `groundtruth.txt` (the sequence's own,
//! rewritten in the UZH-FPV form), `calibration.json` (cam0 and the IMU noise, when known) and
//! `frontend.json` (the tracker's settings, counts and cost). Every file is written atomically.

use super::{FrontendOutput, FrontendReport};
use icd_data::dataset::{SequenceCalibration, write_calibration};
use icd_data::formats::features::write_features;
use icd_data::formats::uzh::{write_groundtruth, write_images, write_imu};
use icd_data::formats::write_atomic;
use icd_data::{CameraCalibration, Sequence};
use std::path::Path;

/// Writes the front-end's sequence directory `dir` (created if missing).
pub fn write_frontend_outputs(
    dir: &Path,
    seq: &Sequence,
    camera: &CameraCalibration,
    output: &FrontendOutput,
    report: &FrontendReport,
) -> Result<(), icd_data::DataError> {
    std::fs::create_dir_all(dir).map_err(|e| icd_data::DataError::Io {
        path: dir.to_path_buf(),
        source: e,
    })?;
    let header_line = format!(
        "# camera frames tracked by icd-slam frontend from the images of {} ({} frames, {:.1} features per frame)",
        seq.source.dir.display(),
        report.frames,
        report.mean_features_per_frame
    );
    let header = [header_line.as_str()];
    let times: Vec<f64> = output.frames.iter().map(|f| f.t_s).collect();
    let names: Vec<String> = seq
        .images
        .as_ref()
        .map(|i| {
            i.cam0
                .frames
                .iter()
                .map(|e| e.path.display().to_string())
                .collect()
        })
        .unwrap_or_default();
    write_images(&dir.join("images.txt"), &times, &names, &header)?;
    write_features(&dir.join("features.txt"), &output.frames, &header)?;
    if let Some(right) = &output.right_frames {
        let note = "# cam1 (right) observations of the cam0 tracks: same ids, stereo KLT with the reverse check";
        write_features(
            &dir.join("features_cam1.txt"),
            right,
            &[header_line.as_str(), note],
        )?;
    }
    write_imu(&dir.join("imu.txt"), &seq.imu, &header)?;
    write_groundtruth(&dir.join("groundtruth.txt"), &seq.groundtruth, &header)?;
    let calibration = SequenceCalibration {
        camera: Some(camera.clone()),
        imu: seq.imu_noise,
        imu_sensor_model: seq.imu_sensor_noise.clone(),
    };
    write_calibration(&dir.join(icd_data::dataset::CALIBRATION_FILE), &calibration)?;
    let json = serde_json::to_string_pretty(report)
        .map_err(|e| icd_data::DataError::Config(format!("frontend.json: {e}")))?;
    write_atomic(&dir.join("frontend.json"), json.as_bytes())
}
