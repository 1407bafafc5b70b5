//! The embedded default dataset: made in-process by `icd-data`'s simulator when absent
//! (`icd_data::sim::synth::synthesize` with `SynthOptions::default()`: built-in racing laps,
//! 16 sequences with the real UZH-FPV names and durations, 1 kHz IMU; all labelled simulated).

use std::path::Path;

use anyhow::Context;
use icd_data::sim::synth::{SynthOptions, synthesize as synth};

/// Writes the built-in simulated dataset (UZH-FPV layout) to `dir`.
pub fn synthesize(dir: &Path) -> anyhow::Result<()> {
    // Simulate into a temporary sibling and rename, so an interrupted run never leaves a
    // half-written default dataset that the next run would take as complete.
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "dataset".into());
    let tmp = dir.with_file_name(format!(".{name}.partial"));
    let _ = std::fs::remove_dir_all(&tmp);
    let summary = synth(&tmp, &SynthOptions::default())
        .with_context(|| format!("simulating into {}", tmp.display()))?;
    std::fs::rename(&tmp, dir)
        .with_context(|| format!("moving {} to {}", tmp.display(), dir.display()))?;
    eprintln!(
        "simulated {} sequences ({:.1} s) into {} (SIMULATED data)",
        summary.sequences.len(),
        summary.total_duration_s,
        dir.display()
    );
    Ok(())
}
