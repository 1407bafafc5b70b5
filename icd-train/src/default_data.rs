//! The embedded default dataset: made in-process by `icd-data`'s simulator when absent.

use std::path::Path;

/// Writes the built-in simulated dataset (16 sequences, UZH-FPV layout) to `dir`.
pub fn synthesize(dir: &Path) -> anyhow::Result<()> {
    anyhow::bail!(
        "the simulator library entry point has not landed in icd-data yet; make the dataset with `cargo run --release -p icd-data -- synth --out {}` or pass --data DIR",
        dir.display()
    )
}
