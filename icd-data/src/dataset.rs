//! Loading sequence directories and datasets (a directory of sequence directories).
//!
//! This module owns the on-disk layout of a sequence and how it becomes a [`Sequence`]:
//!
//! | layout | IMU (required) | ground truth (required) |
//! |---|---|---|
//! | UZH-FPV | `imu.txt` | `groundtruth.txt` (v3, `id`-first or TUM, detected) |
//! | EuRoC ASL | `mav0/imu0/data.csv`, `imu0/data.csv` or a flat `imu0.csv` | `groundtruth.txt` (TUM), else `[mav0/]state_groundtruth_estimate0/data.csv` |
//!
//! Optional in either layout: `images.txt` + `features.txt` (camera frames with feature tracks,
//! as the simulator writes them), camera images with their calibration ([`cameras`]: EuRoC
//! `[mav0/]camN/data.csv` + `sensor.yaml`, UZH-FPV `images.txt` or `left_images.txt` /
//! `right_images.txt` + a Kalibr `camchain-imucam-*.yaml`; loaded as [`Sequence::images`],
//! beside `features.txt` too (a simulated sequence whose images `icd-data render` drew has
//! both, and the estimator's front-end choice decides which it uses); an image list whose
//! files are all absent, such as the simulator's placeholders, loads no images, which is
//! reported when no `features.txt` gives the frames instead), `calibration.json`
//! ([`SequenceCalibration`]) and `sim.json` (its presence marks the sequence simulated unless
//! its top-level `"simulated"` is `false`). The sequence name is the directory name, minus
//! the suffix of a UZH-FPV release archive (`indoor_forward_3_davis_with_gt` →
//! `indoor_forward_3`, see [`sequence_name`]).
//!
//! "Problems found" (gaps, repaired or skipped lines, images without features) do not stop
//! loading; they are returned by [`load_sequence_report`] / [`load_dataset_report`] as a
//! [`SequenceReport`] per sequence, which `inspect` prints.

use crate::error::{DataError, Result};
use crate::formats::uzh::read_images;
use crate::formats::{self, Loaded, Problem, ProblemKind, StreamStats};
use crate::types::{
    CameraCalibration, ImuNoiseDensities, ImuSample, ImuSensorNoise, Sequence, SequenceSource,
};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub mod cameras;

pub use cameras::{
    CameraCalibrationFiles, CameraFiles, ImageListFile, ImageListFormat, ImageStreamReport,
    find_camera_files, find_camera_images,
};

pub use crate::formats::uzh::read_groundtruth;
pub use crate::formats::{ReadArgs, ReadOptions};

/// The project's read-only real data (`shared/data`, beside the workspace checkout), if present.
/// `ICD_SHARED_DATA` overrides the location. Tests that need it skip with a message when absent.
pub fn shared_data_dir() -> Option<PathBuf> {
    let dir = match std::env::var_os("ICD_SHARED_DATA") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data")),
    };
    dir.is_dir().then_some(dir)
}

/// Contents of a sequence's `calibration.json`. Both parts are optional: a real EuRoC or
/// UZH-FPV directory usually has neither, the simulator writes both.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SequenceCalibration {
    #[serde(default)]
    pub camera: Option<CameraCalibration>,
    #[serde(default)]
    pub imu: Option<ImuNoiseDensities>,
    /// The simulator's own IMU noise model (simulated sequences only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub imu_sensor_model: Option<ImuSensorNoise>,
}

/// File name of the calibration inside a sequence directory.
pub const CALIBRATION_FILE: &str = "calibration.json";

/// Writes `calibration.json` (pretty JSON) atomically.
pub fn write_calibration(path: &Path, c: &SequenceCalibration) -> Result<()> {
    formats::write_json(path, c, "calibration")
}

/// Reads `calibration.json`; a malformed file names the line serde stopped at.
pub fn read_calibration(path: &Path) -> Result<SequenceCalibration> {
    formats::read_json(path, "not a valid calibration.json")
}

/// Which reader a sequence's IMU file needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SequenceLayout {
    /// UZH-FPV `imu.txt` (seconds).
    Uzh,
    /// EuRoC ASL `data.csv` / `imu0.csv` (integer ns).
    Euroc,
}

/// The files found in one sequence directory.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceFiles {
    pub dir: PathBuf,
    pub layout: SequenceLayout,
    pub imu: PathBuf,
    pub groundtruth: PathBuf,
    pub images: Option<PathBuf>,
    pub features: Option<PathBuf>,
    pub calibration: Option<PathBuf>,
    pub sim_json: Option<PathBuf>,
    /// Camera image lists and where their calibration is ([`find_camera_files`]).
    pub camera: Option<CameraFiles>,
}

const UZH_IMU: &str = "imu.txt";
const EUROC_IMU: [&str; 3] = ["mav0/imu0/data.csv", "imu0/data.csv", "imu0.csv"];
const GROUNDTRUTH: [&str; 3] = [
    "groundtruth.txt",
    "mav0/state_groundtruth_estimate0/data.csv",
    "state_groundtruth_estimate0/data.csv",
];

fn existing(dir: &Path, rel: &str) -> Option<PathBuf> {
    let p = dir.join(rel);
    p.is_file().then_some(p)
}

/// Finds the files of a sequence directory. `Ok(None)` when the directory holds none of the
/// known IMU or ground-truth files (it is not a sequence); an error when it holds some but
/// not both required ones.
pub fn find_sequence_files(dir: &Path) -> Result<Option<SequenceFiles>> {
    let imu = existing(dir, UZH_IMU)
        .map(|p| (SequenceLayout::Uzh, p))
        .or_else(|| {
            EUROC_IMU
                .iter()
                .find_map(|r| existing(dir, r))
                .map(|p| (SequenceLayout::Euroc, p))
        });
    let gt = GROUNDTRUTH.iter().find_map(|r| existing(dir, r));
    let (layout, imu, groundtruth) = match (imu, gt) {
        (None, None) => return Ok(None),
        (Some((l, i)), Some(g)) => (l, i, g),
        (None, Some(g)) => {
            return Err(DataError::Layout {
                path: dir.to_path_buf(),
                message: format!(
                    "has ground truth ({}) but no IMU file (looked for {UZH_IMU}, {})",
                    g.display(),
                    EUROC_IMU.join(", ")
                ),
            });
        }
        (Some((_, i)), None) => {
            return Err(DataError::Layout {
                path: dir.to_path_buf(),
                message: format!(
                    "has an IMU file ({}) but no ground truth (looked for {})",
                    i.display(),
                    GROUNDTRUTH.join(", ")
                ),
            });
        }
    };
    Ok(Some(SequenceFiles {
        dir: dir.to_path_buf(),
        layout,
        imu,
        groundtruth,
        images: existing(dir, "images.txt"),
        features: existing(dir, "features.txt"),
        calibration: existing(dir, CALIBRATION_FILE),
        sim_json: existing(dir, "sim.json"),
        camera: find_camera_files(dir)?,
    }))
}

/// What loading one sequence found: timing of each stream and the problems (gaps, repairs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceReport {
    pub name: String,
    pub dir: PathBuf,
    pub layout: SequenceLayout,
    pub simulated: bool,
    pub imu: StreamStats,
    pub groundtruth: StreamStats,
    /// Camera frames (from `images.txt`), when frames were loaded.
    pub frames: Option<StreamStats>,
    /// Total feature observations over all frames.
    pub feature_observations: usize,
    /// The camera image streams loaded (cam0, then cam1), empty without images.
    #[serde(default)]
    pub camera_images: Vec<ImageStreamReport>,
    /// `Sequence::overlap_s` (IMU ∩ ground truth), `None` if they do not overlap.
    pub overlap_s: Option<(f64, f64)>,
    pub problems: Vec<Problem>,
}

/// Loads one sequence directory with strict options.
pub fn load_sequence(dir: &Path) -> Result<Sequence> {
    load_sequence_with(dir, &ReadOptions::default())
}

/// Loads one sequence directory with the given reader options.
pub fn load_sequence_with(dir: &Path, opts: &ReadOptions) -> Result<Sequence> {
    Ok(load_sequence_report(dir, opts)?.0)
}

/// Loads one sequence directory and reports what was found.
pub fn load_sequence_report(dir: &Path, opts: &ReadOptions) -> Result<(Sequence, SequenceReport)> {
    let files = find_sequence_files(dir)?.ok_or_else(|| DataError::Layout {
        path: dir.to_path_buf(),
        message: format!(
            "not a sequence directory: no IMU ({UZH_IMU}, {}) and no ground truth ({})",
            EUROC_IMU.join(", "),
            GROUNDTRUTH.join(", ")
        ),
    })?;
    load_files(&files, opts)
}

fn load_files(files: &SequenceFiles, opts: &ReadOptions) -> Result<(Sequence, SequenceReport)> {
    let dir = &files.dir;
    let dir_name = directory_name(dir).ok_or_else(|| DataError::Layout {
        path: dir.clone(),
        message: "a sequence directory needs a name".into(),
    })?;
    let name = sequence_name(&dir_name);
    let imu: Loaded<Vec<ImuSample>> = match files.layout {
        SequenceLayout::Uzh => formats::uzh::read_imu_with(&files.imu, opts)?,
        SequenceLayout::Euroc => formats::euroc::read_imu_with(&files.imu, opts)?,
    };
    let gt = formats::uzh::read_groundtruth_with(&files.groundtruth, opts)?;
    let mut problems = imu.problems;
    problems.extend(gt.problems);

    let (frames, frame_stats) = match (&files.images, &files.features) {
        (Some(images), Some(features)) => {
            let img = read_images(images)?;
            let times: Vec<f64> = img.data.iter().map(|e| e.t_s).collect();
            let frames = formats::features::read_features(features, &times)?;
            problems.extend(img.problems);
            (Some(frames), Some(img.stats))
        }
        // Without features.txt an images.txt is an image list (below, with the other layouts').
        (Some(_), None) => (None, None),
        (None, Some(features)) => {
            return Err(DataError::Layout {
                path: features.clone(),
                message: "features.txt needs images.txt (the frame times) beside it".into(),
            });
        }
        (None, None) => (None, None),
    };
    let calibration = match &files.calibration {
        Some(p) => read_calibration(p)?,
        None => SequenceCalibration::default(),
    };
    let LoadedImages {
        images,
        reports: camera_images,
        camera,
    } = load_images(files, &calibration, &mut problems)?;
    let simulated = match &files.sim_json {
        Some(p) => read_simulated_flag(p)?,
        None => false,
    };
    let feature_observations = frames
        .as_ref()
        .map_or(0, |f: &Vec<_>| f.iter().map(|f| f.features.len()).sum());
    let imu_gaps = crate::types::find_imu_gaps(&imu.data, imu.stats.median_period_s);
    let sequence = Sequence {
        name: name.clone(),
        imu: imu.data,
        groundtruth: gt.data,
        frames,
        camera,
        images,
        imu_noise: calibration.imu,
        imu_sensor_noise: calibration.imu_sensor_model,
        source: SequenceSource {
            dir: dir.clone(),
            simulated,
            repairs: problems
                .iter()
                .filter(|p| p.kind.is_repair())
                .cloned()
                .collect(),
            imu_gaps,
        },
    };
    if name != dir_name {
        problems.push(Problem {
            file: dir.clone(),
            line: None,
            kind: ProblemKind::Note,
            message: format!(
                "sequence named {name} after its UZH-FPV release directory {dir_name}"
            ),
        });
    }
    let overlap_s = sequence.overlap_s();
    if overlap_s.is_none() {
        problems.push(Problem {
            file: dir.clone(),
            line: None,
            kind: ProblemKind::Note,
            message: "IMU and ground truth do not overlap in time: no windows or split possible"
                .into(),
        });
    }
    let report = SequenceReport {
        name,
        dir: dir.clone(),
        layout: files.layout,
        simulated,
        imu: imu.stats,
        groundtruth: gt.stats,
        frames: frame_stats,
        feature_observations,
        camera_images,
        overlap_s,
        problems,
    };
    Ok((sequence, report))
}

/// A sequence's camera images and the camera it ends with (`calibration.json`'s, else cam0's).
struct LoadedImages {
    images: Option<crate::CameraImages>,
    reports: Vec<cameras::ImageStreamReport>,
    camera: Option<crate::CameraCalibration>,
}

/// Camera images, validated as strictly beside features.txt as without it: a simulated
/// sequence with rendered images has both. The simulator's placeholder images.txt (no listed
/// file exists) is only a problem when no features.txt gives the frames.
fn load_images(
    files: &SequenceFiles,
    calibration: &SequenceCalibration,
    problems: &mut Vec<Problem>,
) -> Result<LoadedImages> {
    let mut images = None;
    let mut camera_images = Vec::new();
    let mut camera = calibration.camera.clone();
    if let Some(camera_files) = &files.camera {
        let fallback = match (&calibration.camera, &files.calibration) {
            (Some(c), Some(p)) => Some((c, p.as_path())),
            _ => None,
        };
        match cameras::load_camera_images(camera_files, fallback)? {
            cameras::ImagesFound::Loaded {
                images: found,
                reports,
                problems: found_problems,
            } => {
                problems.extend(found_problems);
                camera_images = reports;
                camera = camera.or_else(|| Some(found.cam0.calibration.clone()));
                images = Some(found);
            }
            cameras::ImagesFound::Absent { .. } if files.features.is_some() => {}
            cameras::ImagesFound::Absent { list, frames } => problems.push(Problem {
                file: list,
                line: None,
                kind: ProblemKind::ImagesWithoutFeatures,
                message: format!(
                    "{frames} image frames but no features.txt, and none of the listed image files exists: no camera frames or images loaded"
                ),
            }),
            cameras::ImagesFound::Uncalibrated {
                list,
                frames,
                looked_for,
            } => problems.push(Problem {
                file: list,
                line: None,
                kind: ProblemKind::ImagesWithoutCalibration,
                message: format!(
                    "{frames} images but no camera calibration (looked for {looked_for}): images not loaded"
                ),
            }),
        }
    }
    Ok(LoadedImages {
        images,
        reports: camera_images,
        camera,
    })
}

/// A directory's own name (not a symlink target's); `.` or `..` need the real path. `None` for
/// a root or a path that cannot be resolved.
pub(crate) fn directory_name(dir: &Path) -> Option<String> {
    dir.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .or_else(|| {
            dir.canonicalize()
                .ok()?
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
        })
}

/// The sequence name of a directory: its name, with the suffix of a UZH-FPV release archive
/// removed (`indoor_forward_3_davis_with_gt` → `indoor_forward_3`), so an unpacked real
/// download gets the names the paper split uses.
pub fn sequence_name(dir_name: &str) -> String {
    const SUFFIXES: [&str; 4] = [
        "_davis_with_gt",
        "_snapdragon_with_gt",
        "_davis",
        "_snapdragon",
    ];
    let is_uzh = |base: &str| {
        let parts: Vec<&str> = base.split('_').collect();
        matches!(parts.as_slice(), [env, rig, n]
            if (*env == "indoor" || *env == "outdoor")
                && (*rig == "forward" || *rig == "45")
                && !n.is_empty()
                && n.bytes().all(|b| b.is_ascii_digit()))
    };
    for s in SUFFIXES {
        if let Some(base) = dir_name.strip_suffix(s)
            && is_uzh(base)
        {
            return base.to_string();
        }
    }
    dir_name.to_string()
}

/// `sim.json` marks a simulated sequence; its top-level `"simulated"` may say `false`.
fn read_simulated_flag(path: &Path) -> Result<bool> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| DataError::Parse {
        path: path.to_path_buf(),
        line: e.line(),
        message: format!("not valid JSON: {e}"),
    })?;
    match v.get("simulated") {
        None => Ok(true),
        Some(serde_json::Value::Bool(b)) => Ok(*b),
        Some(other) => Err(DataError::Layout {
            path: path.to_path_buf(),
            message: format!("top-level \"simulated\" must be true or false, found {other}"),
        }),
    }
}

/// A set of sequences, sorted by name.
#[derive(Debug, Clone, Default)]
pub struct Dataset {
    pub root: PathBuf,
    pub sequences: Vec<Sequence>,
}

impl Dataset {
    /// The sequence called `name`.
    pub fn get(&self, name: &str) -> Option<&Sequence> {
        self.sequences.iter().find(|s| s.name == name)
    }

    /// Sequence names, in order.
    pub fn names(&self) -> Vec<&str> {
        self.sequences.iter().map(|s| s.name.as_str()).collect()
    }

    /// True when any sequence was written by the simulator.
    pub fn any_simulated(&self) -> bool {
        self.sequences.iter().any(|s| s.source.simulated)
    }

    /// The repairs the reader options made, over all sequences (file and line each); empty
    /// after a strict load.
    pub fn repairs(&self) -> impl Iterator<Item = &Problem> {
        self.sequences.iter().flat_map(|s| s.source.repairs.iter())
    }
}

/// Per-sequence reports of a dataset load, in the dataset's order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetReport {
    pub root: PathBuf,
    pub sequences: Vec<SequenceReport>,
}

impl DatasetReport {
    /// All problems of all sequences.
    pub fn problems(&self) -> impl Iterator<Item = &Problem> {
        self.sequences.iter().flat_map(|s| s.problems.iter())
    }
}

/// Loads a dataset with strict options: `root` is a sequence directory itself, or a directory
/// whose sub-directories are sequences (sub-directories holding none of the known files are
/// ignored; one holding only some of the required files is an error).
pub fn load_dataset(root: &Path) -> Result<Dataset> {
    load_dataset_with(root, &ReadOptions::default())
}

/// [`load_dataset`] with reader options.
pub fn load_dataset_with(root: &Path, opts: &ReadOptions) -> Result<Dataset> {
    Ok(load_dataset_report(root, opts)?.0)
}

/// Loads a dataset and reports, per sequence, the stream timings and problems found.
pub fn load_dataset_report(root: &Path, opts: &ReadOptions) -> Result<(Dataset, DatasetReport)> {
    if !root.is_dir() {
        return Err(DataError::Layout {
            path: root.to_path_buf(),
            message: "dataset directory does not exist".into(),
        });
    }
    let mut loaded = Vec::new();
    if let Some(files) = find_sequence_files(root)? {
        loaded.push(load_files(&files, opts)?);
    } else {
        let mut dirs: Vec<PathBuf> = std::fs::read_dir(root)
            .map_err(|e| DataError::io(root, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_dir())
            .collect();
        dirs.sort();
        for d in dirs {
            if let Some(files) = find_sequence_files(&d)? {
                loaded.push(load_files(&files, opts)?);
            }
        }
    }
    if loaded.is_empty() {
        return Err(DataError::Layout {
            path: root.to_path_buf(),
            message: format!(
                "no sequences found: a sequence directory holds {UZH_IMU} + groundtruth.txt (UZH-FPV) or {} + ground truth (EuRoC), either in this directory or in its sub-directories",
                EUROC_IMU.join(" / ")
            ),
        });
    }
    loaded.sort_by(|a, b| a.0.name.cmp(&b.0.name));
    // Two directories can give one name (a Davis and a Snapdragon release of one flight).
    for w in loaded.windows(2) {
        if w[0].0.name == w[1].0.name {
            return Err(DataError::Layout {
                path: root.to_path_buf(),
                message: format!(
                    "two sequence directories are both named {}: {} and {}; keep one per dataset",
                    w[0].0.name,
                    w[0].1.dir.display(),
                    w[1].1.dir.display()
                ),
            });
        }
    }
    let (sequences, reports): (Vec<_>, Vec<_>) = loaded.into_iter().unzip();
    Ok((
        Dataset {
            root: root.to_path_buf(),
            sequences,
        },
        DatasetReport {
            root: root.to_path_buf(),
            sequences: reports,
        },
    ))
}

/// What a dataset directory holds, as far as `inspect` is concerned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DatasetContent {
    /// Sequences with IMU and ground truth: loadable by [`load_dataset`], trainable.
    ImuAndGroundTruth,
    /// Ground-truth trajectories without any IMU file (e.g. `../shared/data/uzh-fpv-gt`): a
    /// trajectory source for `synth --trajectories`, not a training set.
    GroundTruthOnly,
}

/// Decides [`DatasetContent`]: ground truth only when neither `root` nor any of its
/// sub-directories holds an IMU file but at least one holds ground truth. Anything else
/// (including a mix) is [`DatasetContent::ImuAndGroundTruth`], for [`load_dataset`] to accept
/// or reject with its own error.
pub fn dataset_content(root: &Path) -> Result<DatasetContent> {
    let mut dirs = vec![root.to_path_buf()];
    if root.is_dir() {
        dirs.extend(
            std::fs::read_dir(root)
                .map_err(|e| DataError::io(root, e))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_dir()),
        );
    }
    let has = |d: &Path, rels: &[&str]| rels.iter().any(|r| d.join(r).is_file());
    let mut imu_rels = vec![UZH_IMU];
    imu_rels.extend(EUROC_IMU);
    let any_imu = dirs.iter().any(|d| has(d, &imu_rels));
    let any_gt = dirs.iter().any(|d| has(d, &GROUNDTRUTH));
    Ok(if !any_imu && any_gt {
        DatasetContent::GroundTruthOnly
    } else {
        DatasetContent::ImuAndGroundTruth
    })
}

/// One ground-truth trajectory of a [`DatasetContent::GroundTruthOnly`] directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryReport {
    pub name: String,
    pub dir: PathBuf,
    pub file: PathBuf,
    pub groundtruth: StreamStats,
    pub problems: Vec<Problem>,
}

/// Reads every ground-truth file of a ground-truth-only directory (`root` itself, or its
/// sub-directories, sorted by name) with `opts`, validating each line as [`load_dataset`]
/// would.
pub fn load_trajectories_report(root: &Path, opts: &ReadOptions) -> Result<Vec<TrajectoryReport>> {
    let one = |dir: &Path| -> Result<Option<TrajectoryReport>> {
        let Some(file) = GROUNDTRUTH.iter().find_map(|r| existing(dir, r)) else {
            return Ok(None);
        };
        let gt = formats::uzh::read_groundtruth_with(&file, opts)?;
        let dir_name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| dir.display().to_string());
        Ok(Some(TrajectoryReport {
            name: sequence_name(&dir_name),
            dir: dir.to_path_buf(),
            file,
            groundtruth: gt.stats,
            problems: gt.problems,
        }))
    };
    if let Some(r) = one(root)? {
        return Ok(vec![r]);
    }
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(root)
        .map_err(|e| DataError::io(root, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    let mut out = Vec::new();
    for d in dirs {
        out.extend(one(&d)?);
    }
    if out.is_empty() {
        return Err(DataError::Layout {
            path: root.to_path_buf(),
            message: format!(
                "no ground truth found (looked for {})",
                GROUNDTRUTH.join(", ")
            ),
        });
    }
    Ok(out)
}

/// Nominal IMU rate of a sequence \[Hz\] ([`formats::validate::nominal_rate_hz`]: the mean of
/// the steps within ±50 % of the median step). `None` with fewer than two samples.
pub fn nominal_imu_rate_hz(seq: &Sequence) -> Option<f64> {
    let t: Vec<f64> = seq.imu.iter().map(|s| s.t_s).collect();
    formats::validate::nominal_rate_hz(&t)
}
