//! Errors of the model crate.

use std::path::PathBuf;

/// Everything that can go wrong building, loading or running ICD-Net.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("invalid ICD-Net configuration: {0}")]
    InvalidConfig(String),
    #[error("backend `{name}` is not available: {reason}")]
    Backend { name: String, reason: String },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: malformed export metadata: {message}", path.display())]
    Metadata { path: PathBuf, message: String },
    #[error("{}: cannot load weights: {message}", path.display())]
    Weights { path: PathBuf, message: String },
    /// `as_export` / `as_run` are the two metadata files that were looked for.
    #[error("no ICD-Net export in {}: expected {} (an export directory) or {} (a run directory)", dir.display(), as_export.display(), as_run.display())]
    NoExport {
        dir: PathBuf,
        as_export: PathBuf,
        as_run: PathBuf,
    },
    #[error("window {index}: expected {expected} values (channels × T = {samples}), got {got}")]
    WindowLength {
        index: usize,
        expected: usize,
        samples: usize,
        got: usize,
    },
    #[error("window {index}: non-finite IMU value at channel {channel}, sample {sample}")]
    NonFiniteInput {
        index: usize,
        channel: usize,
        sample: usize,
    },
    #[error(
        "this export is the `body` formulation: each window needs the orientation at its end (predict_body)"
    )]
    NeedsOrientation,
    #[error(
        "this export is the `paper` formulation: it takes IMU windows alone (predict), not orientations"
    )]
    NotBody,
    #[error("window {index}: orientation {q:?} is not a unit quaternion [x, y, z, w]")]
    BadOrientation { index: usize, q: [f64; 4] },
    #[error("reading tensor data back failed: {0}")]
    Readback(String),
}

pub type Result<T, E = ModelError> = std::result::Result<T, E>;
