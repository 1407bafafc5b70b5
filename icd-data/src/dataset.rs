//! Loading sequence directories and datasets (a directory of sequence directories).

use std::path::PathBuf;

/// The project's read-only real data (`shared/data`, beside the workspace checkout), if present.
/// `ICD_SHARED_DATA` overrides the location. Tests that need it skip with a message when absent.
pub fn shared_data_dir() -> Option<PathBuf> {
    let dir = match std::env::var_os("ICD_SHARED_DATA") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data")),
    };
    dir.is_dir().then_some(dir)
}
