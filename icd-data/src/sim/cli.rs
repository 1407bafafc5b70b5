//! `icd-data synth` arguments and entry point.

/// Arguments of `icd-data synth`.
#[derive(Debug, Clone, clap::Args)]
pub struct SynthArgs {
    /// Output directory (one sub-directory per sequence).
    #[arg(long)]
    pub out: std::path::PathBuf,
}

/// Runs `icd-data synth`.
pub fn run(_args: SynthArgs) -> anyhow::Result<()> {
    anyhow::bail!("synth is being implemented")
}
