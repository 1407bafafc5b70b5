//! Camera images of a sequence directory: which image lists and calibration files it has
//! ([`find_camera_files`]), and how they become a validated [`CameraImages`]
//! ([`find_camera_images`], and the sequence loader).
//!
//! | layout | image list(s) | images | calibration |
//! |---|---|---|---|
//! | EuRoC ASL | `[mav0/]cam0/data.csv`, `[mav0/]cam1/data.csv` (`#timestamp [ns],filename`) | `camN/data/<name>` | `camN/sensor.yaml` (+ `imu0/sensor.yaml` for the body → IMU step where present) |
//! | UZH-FPV | `images.txt` (Davis), or `left_images.txt` + `right_images.txt` (Snapdragon; left = cam0) | relative to the sequence directory (`img/image_0_0.png`) | one `camchain-imucam-*.yaml` in the sequence directory, else in its parent |
//!
//! Where the layout's calibration file is absent, cam0 falls back on `calibration.json`'s
//! camera. Kalibr stores no frame rate: each UZH-FPV stream's `rate_hz` is derived from its
//! timestamps ([`crate::formats::validate::nominal_rate_hz`], the mean of the frame intervals
//! within ±50 % of the median one). EuRoC's `rate_hz` is `sensor.yaml`'s (a timestamp rate more
//! than 10 % off it is reported).
//!
//! Validation when images are loaded (each error names the file and, where one is at fault,
//! the line): list lines well-formed with strictly increasing timestamps, every listed image
//! file exists (except a run of missing files at the list's end, which is dropped and
//! reported: a copy trimmed to fewer images than its list), and each stream's first image (its PNG header only) has the calibration's
//! resolution. Pixels are not decoded: the front-end reads frames on demand with
//! [`crate::image::read_png_gray`].
//!
//! An image list none of whose files exists is not an error: the simulator writes such an
//! `images.txt` (placeholder names; its frames are in `features.txt`), and a download without
//! its image folder still has IMU and ground truth. Such a sequence loads without images, as
//! does one with images but no calibration; both are reported as problems.

use crate::error::{DataError, Result};
use crate::formats::camera_yaml::{read_euroc_camera, read_kalibr_camchain};
use crate::formats::validate::nominal_rate_hz;
use crate::formats::{Problem, ProblemKind, StreamStats, euroc, uzh};
use crate::image::png_dimensions;
use crate::types::{CameraCalibration, CameraImages, DistortionModel, ImageEntry, ImageStream};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Format of an image list file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageListFormat {
    /// EuRoC `camN/data.csv`: `#timestamp [ns],filename`.
    EurocCsv,
    /// UZH-FPV `images.txt` / `left_images.txt` / `right_images.txt`: `# id timestamp image_name`.
    UzhTxt,
}

/// One camera's image list.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageListFile {
    pub list: PathBuf,
    pub format: ImageListFormat,
    /// The directory the listed names are relative to.
    pub image_dir: PathBuf,
}

/// Where a sequence's camera calibration is to be found.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraCalibrationFiles {
    /// EuRoC: each camera's `sensor.yaml` and the IMU's, where present.
    Euroc {
        cam0: Option<PathBuf>,
        cam1: Option<PathBuf>,
        imu: Option<PathBuf>,
    },
    /// UZH-FPV: the Kalibr chains found, from the first of (sequence directory, its parent)
    /// that has any: `camchain-imucam-*.yaml`, or else camera-only `camchain-*.yaml` (which
    /// fail to load with a message saying the imu-camera chain is needed). Loading needs
    /// exactly one.
    Kalibr { candidates: Vec<PathBuf> },
}

/// The camera files of a sequence directory.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFiles {
    pub cam0: ImageListFile,
    pub cam1: Option<ImageListFile>,
    pub calibration: CameraCalibrationFiles,
}

/// What loading found about one image stream, for reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageStreamReport {
    /// `cam0` or `cam1`.
    pub camera: String,
    pub list_file: PathBuf,
    pub calibration_file: PathBuf,
    /// Timing of the image timestamps.
    pub frames: StreamStats,
    pub width_px: u32,
    pub height_px: u32,
    /// The calibration's rate (EuRoC's `rate_hz`; for Kalibr, derived from the timestamps).
    pub rate_hz: f64,
    pub distortion_model: DistortionModel,
}

const EUROC_CAMERA_DIRS: [&str; 2] = ["mav0", "."];

fn file_in(dir: &Path, rel: &str) -> Option<PathBuf> {
    let p = dir.join(rel);
    p.is_file().then_some(p)
}

/// Finds the image lists of a sequence directory and where their calibration is. `Ok(None)`
/// without any image list; an error for contradictory layouts (EuRoC and UZH-FPV lists in one
/// directory, a `right_images.txt` without `left_images.txt`, cam1 without cam0).
pub fn find_camera_files(dir: &Path) -> Result<Option<CameraFiles>> {
    let euroc = EUROC_CAMERA_DIRS.iter().find_map(|base| {
        let base = if *base == "." {
            dir.to_path_buf()
        } else {
            dir.join(base)
        };
        let cam = |n: usize| {
            let cam_dir = base.join(format!("cam{n}"));
            file_in(&cam_dir, "data.csv").map(|list| ImageListFile {
                list,
                format: ImageListFormat::EurocCsv,
                image_dir: cam_dir.join("data"),
            })
        };
        match (cam(0), cam(1)) {
            (None, None) => None,
            found => Some((base, found)),
        }
    });
    let left = file_in(dir, "left_images.txt");
    let right = file_in(dir, "right_images.txt");
    let mono = file_in(dir, "images.txt");
    let uzh = match (left, right, mono) {
        (Some(l), r, _) => Some((l, r)),
        (None, Some(r), _) => {
            return Err(DataError::Layout {
                path: r,
                message: "right_images.txt without left_images.txt (the left camera is cam0)"
                    .into(),
            });
        }
        (None, None, Some(m)) => Some((m, None)),
        (None, None, None) => None,
    };
    let uzh_list = |list: PathBuf| ImageListFile {
        list,
        format: ImageListFormat::UzhTxt,
        image_dir: dir.to_path_buf(),
    };
    match (euroc, uzh) {
        (None, None) => Ok(None),
        (Some(_), Some((u, _))) => Err(DataError::Layout {
            path: dir.to_path_buf(),
            message: format!(
                "has both EuRoC camera lists (camN/data.csv) and a UZH-FPV image list ({}); keep one layout",
                u.display()
            ),
        }),
        (Some((base, (cam0, cam1))), None) => {
            let Some(cam0) = cam0 else {
                return Err(DataError::Layout {
                    path: base.join("cam1/data.csv"),
                    message: "a cam1 image list without cam0/data.csv".into(),
                });
            };
            Ok(Some(CameraFiles {
                cam0,
                cam1,
                calibration: CameraCalibrationFiles::Euroc {
                    cam0: file_in(&base, "cam0/sensor.yaml"),
                    cam1: file_in(&base, "cam1/sensor.yaml"),
                    imu: file_in(&base, "imu0/sensor.yaml"),
                },
            }))
        }
        (None, Some((cam0, cam1))) => Ok(Some(CameraFiles {
            cam0: uzh_list(cam0),
            cam1: cam1.map(uzh_list),
            calibration: CameraCalibrationFiles::Kalibr {
                candidates: kalibr_candidates(dir)?,
            },
        })),
    }
}

/// Kalibr chains of the first of `dir`, `dir/..` that has any (imu-camera chains preferred).
fn kalibr_candidates(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut dirs = vec![dir.to_path_buf()];
    if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
        dirs.push(parent.to_path_buf());
    }
    for d in dirs {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        let mut imucam = Vec::new();
        let mut cam_only = Vec::new();
        for e in entries.filter_map(|e| e.ok()) {
            let name = e.file_name().to_string_lossy().into_owned();
            if !name.ends_with(".yaml") || !e.path().is_file() {
                continue;
            }
            if name.starts_with("camchain-imucam-") {
                imucam.push(e.path());
            } else if name.starts_with("camchain-") {
                cam_only.push(e.path());
            }
        }
        imucam.sort();
        cam_only.sort();
        if !imucam.is_empty() {
            return Ok(imucam);
        }
        if !cam_only.is_empty() {
            return Ok(cam_only);
        }
    }
    Ok(Vec::new())
}

/// The outcome of loading a sequence's camera files.
// One value per sequence load, matched and moved out at once: the size difference between
// the variants costs nothing, a Box would cost an allocation and an indirection to read.
#[allow(clippy::large_enum_variant)]
pub(crate) enum ImagesFound {
    Loaded {
        images: CameraImages,
        reports: Vec<ImageStreamReport>,
        problems: Vec<Problem>,
    },
    /// None of the listed image files exists (the simulator's placeholder names, or a
    /// download without its image folder).
    Absent { list: PathBuf, frames: usize },
    /// Images exist but no calibration was found for cam0.
    Uncalibrated {
        list: PathBuf,
        frames: usize,
        looked_for: String,
    },
}

/// One list read: entries with their lines, resolved paths and the timing.
struct ListRead {
    file: ImageListFile,
    entries: Vec<(ImageEntry, usize)>,
    stats: StreamStats,
    problems: Vec<Problem>,
}

impl ListRead {
    fn read(file: &ImageListFile) -> Result<ListRead> {
        let (entries, stats, problems): (Vec<(ImageEntry, usize)>, _, _) = match file.format {
            ImageListFormat::EurocCsv => {
                let l = euroc::read_camera_list(&file.list)?;
                let e = l
                    .data
                    .into_iter()
                    .map(|e| (entry(file, e.t_s, &e.file_name), e.line))
                    .collect();
                (e, l.stats, l.problems)
            }
            ImageListFormat::UzhTxt => {
                let l = uzh::read_images(&file.list)?;
                let e = l
                    .data
                    .into_iter()
                    .map(|e| (entry(file, e.t_s, &e.image_name), e.line))
                    .collect();
                (e, l.stats, l.problems)
            }
        };
        Ok(ListRead {
            file: file.clone(),
            entries,
            stats,
            problems,
        })
    }

    fn any_exists(&self) -> bool {
        self.entries.iter().any(|(e, _)| e.path.is_file())
    }

    /// Every listed image must exist, except a run of missing ones at the end of the list (a
    /// copy trimmed to fewer images than its list names, as Kimera-VIO's EuRoC excerpt), which
    /// is dropped and reported. A missing image before an existing one is an error naming the
    /// list's line and the missing file.
    fn check_exist(&mut self) -> Result<Option<Problem>> {
        let exists: Vec<bool> = self.entries.iter().map(|(e, _)| e.path.is_file()).collect();
        let kept = exists.iter().rposition(|&x| x).map_or(0, |i| i + 1);
        if let Some(i) = exists[..kept.max(1).min(exists.len())]
            .iter()
            .position(|&x| !x)
        {
            let (e, line) = &self.entries[i];
            return Err(DataError::Invalid {
                path: self.file.list.clone(),
                line: *line,
                message: format!("image file {} does not exist", e.path.display()),
            });
        }
        if kept == self.entries.len() {
            return Ok(None);
        }
        let (first_missing, line) = &self.entries[kept];
        let problem = Problem {
            file: self.file.list.clone(),
            line: Some(*line),
            kind: ProblemKind::ImagesMissingAtEnd,
            message: format!(
                "the last {} listed images do not exist (from {} on): the list was cut to the {kept} that do",
                self.entries.len() - kept,
                first_missing.path.display()
            ),
        };
        self.entries.truncate(kept);
        // The stream's timing describes the images that remain (the gap and rate problems of
        // the cut part were reported when the list was read).
        let lines: Vec<usize> = self.entries.iter().map(|(_, l)| *l).collect();
        self.stats =
            crate::formats::validate::stream_stats(&self.file.list, &self.times(), &lines).0;
        Ok(Some(problem))
    }

    fn times(&self) -> Vec<f64> {
        self.entries.iter().map(|(e, _)| e.t_s).collect()
    }

    /// The stream's rate from its timestamps (for Kalibr, which stores none).
    fn rate_from_times(&self) -> Result<f64> {
        nominal_rate_hz(&self.times()).ok_or_else(|| DataError::Layout {
            path: self.file.list.clone(),
            message: "fewer than two images: the frame rate (which the Kalibr calibration does not store) cannot be derived".into(),
        })
    }

    /// The first image's PNG header must give the calibration's resolution.
    fn check_size(&self, calibration: &CameraCalibration, calibration_file: &Path) -> Result<()> {
        let Some((first, line)) = self.entries.first() else {
            return Err(DataError::Layout {
                path: self.file.list.clone(),
                message: "lists no images".into(),
            });
        };
        let (w, h) = png_dimensions(&first.path)?;
        if (w, h)
            != (
                calibration.width_px as usize,
                calibration.height_px as usize,
            )
        {
            return Err(DataError::Invalid {
                path: self.file.list.clone(),
                line: *line,
                message: format!(
                    "image {} is {w}x{h} pixels but the calibration {} says {}x{}",
                    first.path.display(),
                    calibration_file.display(),
                    calibration.width_px,
                    calibration.height_px
                ),
            });
        }
        Ok(())
    }

    fn stream(self, calibration: CameraCalibration, calibration_file: PathBuf) -> ImageStream {
        ImageStream {
            calibration,
            frames: self.entries.into_iter().map(|(e, _)| e).collect(),
            list_file: self.file.list,
            calibration_file,
        }
    }
}

fn entry(file: &ImageListFile, t_s: f64, name: &str) -> ImageEntry {
    ImageEntry {
        t_s,
        path: file.image_dir.join(name),
    }
}

/// Loads and validates the camera images of `files`. `fallback` is `calibration.json`'s camera
/// (and that file), used for cam0 when the layout's own calibration file is absent.
pub(crate) fn load_camera_images(
    files: &CameraFiles,
    fallback: Option<(&CameraCalibration, &Path)>,
) -> Result<ImagesFound> {
    let mut cam0 = ListRead::read(&files.cam0)?;
    let mut cam1 = files.cam1.as_ref().map(ListRead::read).transpose()?;
    if !cam0.any_exists() && !cam1.as_ref().is_some_and(ListRead::any_exists) {
        return Ok(ImagesFound::Absent {
            list: cam0.file.list.clone(),
            frames: cam0.entries.len(),
        });
    }
    let mut problems = cam0.problems.clone();
    problems.extend(cam0.check_exist()?);
    if let Some(c) = &mut cam1 {
        problems.extend(c.check_exist()?);
    }
    // (calibration, its file) for cam0; cam1's and the extrinsic when stereo is calibrated.
    type Calibrated = (CameraCalibration, PathBuf);
    let (c0, c1, extrinsic): (
        Option<Calibrated>,
        Option<Calibrated>,
        Option<Isometry3<f64>>,
    ) = match &files.calibration {
        CameraCalibrationFiles::Euroc {
            cam0: y0,
            cam1: y1,
            imu,
        } => {
            let read = |p: &PathBuf| -> Result<Calibrated> {
                Ok((read_euroc_camera(p, imu.as_deref())?, p.clone()))
            };
            let c0 = y0.as_ref().map(read).transpose()?;
            let c1 = match &cam1 {
                Some(_) => y1.as_ref().map(read).transpose()?,
                None => None,
            };
            let extrinsic = match (&c0, &c1) {
                (Some(a), Some(b)) => Some(b.0.imu_from_cam().inverse() * a.0.imu_from_cam()),
                _ => None,
            };
            (c0, c1, extrinsic)
        }
        CameraCalibrationFiles::Kalibr { candidates } => match candidates.as_slice() {
            [] => (None, None, None),
            [chain] => {
                let k = read_kalibr_camchain(chain, cam0.rate_from_times()?)?;
                let c1 = match (&cam1, k.cam1) {
                    (Some(list), Some(mut c)) => {
                        c.rate_hz = list.rate_from_times()?;
                        Some((c, chain.clone()))
                    }
                    _ => None,
                };
                let extrinsic = c1.as_ref().and(k.t_cam1_cam0);
                (Some((k.cam0, chain.clone())), c1, extrinsic)
            }
            many => {
                return Err(DataError::Layout {
                    path: files.cam0.image_dir.clone(),
                    message: format!(
                        "{} Kalibr camera chains found ({}); keep one beside the sequence",
                        many.len(),
                        many.iter()
                            .map(|p| p.display().to_string())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                });
            }
        },
    };
    let c0 = c0.or_else(|| fallback.map(|(c, p)| (c.clone(), p.to_path_buf())));
    let Some((cal0, cal0_file)) = c0 else {
        let looked_for = match &files.calibration {
            CameraCalibrationFiles::Euroc { .. } => {
                "cam0/sensor.yaml beside cam0/data.csv, or a camera in calibration.json"
            }
            CameraCalibrationFiles::Kalibr { .. } => {
                "a camchain-imucam-*.yaml in the sequence directory or its parent, or a camera in calibration.json"
            }
        };
        return Ok(ImagesFound::Uncalibrated {
            list: cam0.file.list.clone(),
            frames: cam0.entries.len(),
            looked_for: looked_for.into(),
        });
    };
    cam0.check_size(&cal0, &cal0_file)?;
    if matches!(files.calibration, CameraCalibrationFiles::Euroc { .. }) {
        problems.extend(rate_note(&cam0, &cal0));
    }
    let mut reports = vec![report("cam0", &cam0, &cal0, &cal0_file)];
    let mut stream1 = None;
    match (cam1, c1) {
        (Some(list), Some((cal1, cal1_file))) => {
            list.check_size(&cal1, &cal1_file)?;
            if matches!(files.calibration, CameraCalibrationFiles::Euroc { .. }) {
                problems.extend(rate_note(&list, &cal1));
            }
            problems.extend(list.problems.iter().cloned());
            reports.push(report("cam1", &list, &cal1, &cal1_file));
            stream1 = Some(list.stream(cal1, cal1_file));
        }
        (Some(list), None) => problems.push(Problem {
            file: list.file.list.clone(),
            line: None,
            kind: ProblemKind::ImagesWithoutCalibration,
            message: format!(
                "{} cam1 images but no cam1 calibration: loaded as a single camera (cam0)",
                list.entries.len()
            ),
        }),
        (None, _) => {}
    }
    let t_cam1_cam0 = stream1.as_ref().and(extrinsic);
    // Both are set together or not at all (see `CameraImages::t_cam1_cam0`).
    let stream1 = stream1.filter(|_| t_cam1_cam0.is_some());
    Ok(ImagesFound::Loaded {
        images: CameraImages {
            cam0: cam0.stream(cal0, cal0_file),
            cam1: stream1,
            t_cam1_cam0,
        },
        reports,
        problems,
    })
}

fn report(
    camera: &str,
    list: &ListRead,
    c: &CameraCalibration,
    calibration_file: &Path,
) -> ImageStreamReport {
    ImageStreamReport {
        camera: camera.into(),
        list_file: list.file.list.clone(),
        calibration_file: calibration_file.to_path_buf(),
        frames: list.stats,
        width_px: c.width_px,
        height_px: c.height_px,
        rate_hz: c.rate_hz,
        distortion_model: c.distortion_model,
    }
}

/// A note when the timestamps' rate is more than 10 % off the calibration's `rate_hz`.
fn rate_note(list: &ListRead, c: &CameraCalibration) -> Option<Problem> {
    let measured = nominal_rate_hz(&list.times())?;
    ((measured - c.rate_hz).abs() > 0.1 * c.rate_hz).then(|| Problem {
        file: list.file.list.clone(),
        line: None,
        kind: ProblemKind::Note,
        message: format!(
            "image timestamps give {measured:.2} Hz, the calibration says rate_hz {}",
            c.rate_hz
        ),
    })
}

/// The camera images of a directory on its own (no IMU or ground truth needed): its image
/// lists, validated, with their calibration. `Ok(None)` when the directory has no image list,
/// or one whose image files are all absent (the simulator's placeholder `images.txt`). An
/// error when images exist but no calibration does (cam0 falls back on `calibration.json`'s
/// camera where there is one), or when any check fails (see the module documentation). Images
/// missing at the end of a list are dropped as when loading a sequence, where
/// [`super::load_sequence_report`] reports it.
pub fn find_camera_images(dir: &Path) -> Result<Option<CameraImages>> {
    let Some(files) = find_camera_files(dir)? else {
        return Ok(None);
    };
    let json = dir.join(super::CALIBRATION_FILE);
    let calibration = if json.is_file() {
        super::read_calibration(&json)?.camera
    } else {
        None
    };
    match load_camera_images(&files, calibration.as_ref().map(|c| (c, json.as_path())))? {
        ImagesFound::Loaded { images, .. } => Ok(Some(images)),
        ImagesFound::Absent { .. } => Ok(None),
        ImagesFound::Uncalibrated {
            list,
            frames,
            looked_for,
        } => Err(DataError::Layout {
            path: list,
            message: format!("{frames} images but no camera calibration: looked for {looked_for}"),
        }),
    }
}
