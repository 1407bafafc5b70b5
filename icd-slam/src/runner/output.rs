//! The files of one run: the newest-frame trajectory (TUM, what `evo_ape tum` reads), the JSON
//! summary beside it and the paper's NN position track (`.nn.tum`).
//!
//! Owns the one writer of those files ([`write_run_outputs`], used by icd-slam's binary and by
//! `experiments`) and the summary JSON with the network block
//! ([`summary_json`]). Files are written atomically, the JSON first: a TUM file without its
//! JSON would be taken as an external trajectory. It must not run anything.

use super::RunOutput;
use super::config::{Mode, NnAnchoring};
use crate::measurement::network::NetworkVelocitySource;
use icd_data::Sequence;
use std::path::{Path, PathBuf};

/// When the NN position track is written beside the estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NnTrackFile {
    /// Whenever the run built one (icd / oracle mode with `NnAnchoring::Record`), even with no
    /// samples: icd-slam's binary.
    IfRecorded,
    /// Only when it has samples (the layout of `experiments`' trajectory directories).
    IfNonEmpty,
}

/// What distinguishes the writers of run files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OutputOptions {
    /// Appended to the TUM header line `# icd-slam <Mode> estimate of <sequence> (newest frame
    /// after each optimisation)`, e.g. who ran it and the blackout.
    pub header_suffix: String,
    pub nn_track: NnTrackFile,
}

impl Default for OutputOptions {
    /// icd-slam's binary: no suffix, the track whenever recorded.
    fn default() -> Self {
        Self {
            header_suffix: String::new(),
            nn_track: NnTrackFile::IfRecorded,
        }
    }
}

/// A run's files could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The file at `path`; the cause is the error's source.
    #[error("writing {}", path.display())]
    Write {
        path: PathBuf,
        source: icd_data::DataError,
    },
    /// The summary could not be serialised.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

/// The run summary as JSON; with the network (and the weights directory the user named), its
/// `network` block (`NetworkVelocitySource::summary_json`).
pub fn summary_json(
    run: &RunOutput,
    network: Option<(&NetworkVelocitySource<'_>, Option<&Path>)>,
) -> Result<serde_json::Value, OutputError> {
    let mut summary = serde_json::to_value(&run.summary)?;
    if let Some((n, weights)) = network {
        summary["network"] = n.summary_json(weights);
    }
    Ok(summary)
}

/// Writes the run's files: `summary` (from [`summary_json`], possibly extended by the caller)
/// to `out` with extension `.json`, the trajectory to `out` (TUM), and the NN position track
/// to `out` with extension `.nn.tum` as `opts.nn_track` says.
pub fn write_run_outputs(
    out: &Path,
    seq: &Sequence,
    run: &RunOutput,
    summary: &serde_json::Value,
    opts: &OutputOptions,
) -> Result<(), OutputError> {
    let write_err = |path: &Path| {
        let path = path.to_path_buf();
        move |source| OutputError::Write { path, source }
    };
    let label = if seq.source.simulated {
        "# SIMULATED data"
    } else {
        "# real data"
    };
    let header = format!(
        "# icd-slam {:?} estimate of {} (newest frame after each optimisation){}",
        run.summary.mode, seq.name, opts.header_suffix
    );
    let json_path = out.with_extension("json");
    let mut json = serde_json::to_string_pretty(summary)?;
    json.push('\n');
    icd_data::formats::write_atomic(&json_path, json.as_bytes()).map_err(write_err(&json_path))?;
    icd_data::formats::tum::write_tum(out, &run.trajectory, &[&header, label])
        .map_err(write_err(out))?;
    let cfg = &run.summary.config;
    let track = match opts.nn_track {
        NnTrackFile::IfRecorded => {
            cfg.mode != Mode::Baseline && cfg.nn_anchoring == NnAnchoring::Record
        }
        NnTrackFile::IfNonEmpty => !run.nn_trajectory.is_empty(),
    };
    if track {
        // The paper's NN position track (bootstrap anchoring); it does not enter the
        // optimisation.
        let nn_path = out.with_extension("nn.tum");
        let nn_header = format!(
            "# icd-slam NN position track of {} (paper's bootstrap anchoring; orientation = the estimate's)",
            seq.name
        );
        icd_data::formats::tum::write_tum(&nn_path, &run.nn_trajectory, &[&nn_header, label])
            .map_err(write_err(&nn_path))?;
    }
    Ok(())
}
