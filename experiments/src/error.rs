//! Errors of the experiments crate. Every error that comes from a file names the file and, where
//! a line is at fault, its 1-based line number; a missing upstream piece names what is missing
//! and what produces it.

use std::path::PathBuf;

/// Everything that can go wrong while evaluating, tabulating, plotting or writing reports.
#[derive(Debug, thiserror::Error)]
pub enum ExpError {
    /// An error from the data crate (its readers and atomic writers name file and line).
    #[error(transparent)]
    Data(#[from] icd_data::DataError),
    /// A file could not be opened or read.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A line of a text file is malformed.
    #[error("{path}:{line}: {message}")]
    Parse {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// A whole-file problem (empty, no data rows, missing column).
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
    /// APE cannot be computed (no associated poses, degenerate alignment, ...).
    #[error("APE: {0}")]
    Ape(String),
    /// Inputs of a metric or table are inconsistent (length mismatch, empty, non-finite, ...).
    #[error("{0}")]
    Input(String),
    /// An upstream artefact or capability needed by a subcommand does not exist yet.
    #[error("missing {what}: {hint}")]
    Missing { what: String, hint: String },
    /// A figure could not be drawn or written.
    #[error("figure {path}: {message}")]
    Figure { path: PathBuf, message: String },
    /// Building or serialising a table failed.
    #[error("table {name}: {message}")]
    Table { name: String, message: String },
}

impl ExpError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        ExpError::Io {
            path: path.into(),
            source,
        }
    }
    /// An upstream artefact `what` is missing; `hint` says what produces it.
    pub(crate) fn missing(what: impl Into<String>, hint: impl Into<String>) -> Self {
        ExpError::Missing {
            what: what.into(),
            hint: hint.into(),
        }
    }
    pub(crate) fn parse(path: impl Into<PathBuf>, line: usize, message: impl Into<String>) -> Self {
        ExpError::Parse {
            path: path.into(),
            line,
            message: message.into(),
        }
    }
}

/// Result alias of this crate.
pub type Result<T, E = ExpError> = std::result::Result<T, E>;
