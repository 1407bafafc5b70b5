//! Errors of the data crate. Every error that comes from a file names the file, and where a
//! line is at fault, the 1-based line number, so a user can open the file at that line.
//!
//! The two command entry points add their own typed errors on top: [`crate::sim::cli::SynthCliError`]
//! (argument and `--config` problems, plus the context `synth into DIR`) and
//! [`crate::inspect::InspectError`]; both keep the [`DataError`] as their cause. `anyhow` is
//! used only in the binary, to print the cause chain.

use std::path::PathBuf;

/// Everything that can go wrong while reading, validating or writing data.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A line could not be parsed (wrong column count, not a number, not text).
    #[error("{path}:{line}: {message}")]
    Parse {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// The file parsed, but its content breaks an invariant (timestamps not increasing,
    /// quaternion not unit norm, …). `line` is the first offending line.
    #[error("{path}:{line}: {message}")]
    Invalid {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// A whole-file problem: empty file, header only, missing required file in a sequence
    /// directory, unknown layout.
    #[error("{path}: {message}")]
    Layout { path: PathBuf, message: String },
    /// A configuration (split file, simulator parameters, window settings) is inconsistent.
    #[error("configuration: {0}")]
    Config(String),
}

impl DataError {
    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DataError::Io {
            path: path.into(),
            source,
        }
    }
}

/// Result alias of this crate.
pub type Result<T, E = DataError> = std::result::Result<T, E>;
