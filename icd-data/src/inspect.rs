//! `icd-data inspect`: load a dataset, validate it, report sequences, rates, gaps and the split.

/// Arguments of `icd-data inspect`.
#[derive(Debug, Clone, clap::Args)]
pub struct InspectArgs {
    /// Dataset directory.
    #[arg(long)]
    pub data: std::path::PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Runs `icd-data inspect`.
pub fn run(_args: InspectArgs) -> anyhow::Result<()> {
    anyhow::bail!("inspect is being implemented")
}
