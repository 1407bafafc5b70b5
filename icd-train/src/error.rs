//! Errors of the training library.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("invalid training configuration: {0}")]
    Config(String),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Model(#[from] icd_model::ModelError),
    #[error(transparent)]
    Data(#[from] icd_data::DataError),
    #[error("dataset problem: {0}")]
    Dataset(String),
    #[error(
        "non-finite {what} at epoch {epoch}{}: {detail}; training stopped. The last good checkpoint (end of epoch {last_good_epoch}) is kept in {}",
        batch.map(|b| format!(", batch {b}")).unwrap_or_default(),
        checkpoint.display()
    )]
    NonFinite {
        what: &'static str,
        epoch: usize,
        batch: Option<usize>,
        detail: String,
        last_good_epoch: usize,
        checkpoint: PathBuf,
    },
    #[error("cannot resume from {}: {message}", dir.display())]
    Resume { dir: PathBuf, message: String },
    #[error("{}: checkpoint error: {message}", path.display())]
    Checkpoint { path: PathBuf, message: String },
}

impl TrainError {
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        TrainError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

pub type Result<T, E = TrainError> = std::result::Result<T, E>;
