//! `icd-data mounting`: its arguments, and loading the dataset, printing the estimate and
//! writing the alignment file.
//!
//! Argument handling and output only; the estimate is [`super::estimate_mounting`].

use super::{MountingOptions, estimate_mounting};
use crate::error::{DataError, Result};
use crate::types::Sequence;

/// Arguments of `icd-data mounting`.
#[derive(Debug, Clone, clap::Args)]
pub struct MountingArgs {
    /// Dataset directory (a sequence directory, or a directory of them).
    #[arg(long)]
    pub data: std::path::PathBuf,
    /// Only these sequences (comma-separated); default all.
    #[arg(long, value_delimiter = ',')]
    pub sequences: Vec<String>,
    /// Leave these sequences out (comma-separated).
    #[arg(long, value_delimiter = ',')]
    pub exclude: Vec<String>,
    /// Baseline of the position second differences \[s\].
    #[arg(long, default_value_t = 1.0)]
    pub baseline_s: f64,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Also write the joint rotation and the per-sequence clock offsets as a ground-truth
    /// alignment TOML file (for `icd-train --gt-alignment FILE`).
    #[arg(long)]
    pub write: Option<std::path::PathBuf>,
}

/// `icd-data mounting`: loads the dataset and prints the estimate.
pub fn run(args: MountingArgs) -> Result<()> {
    let ds = crate::dataset::load_dataset(&args.data)?;
    for n in args.sequences.iter().chain(&args.exclude) {
        if ds.get(n).is_none() {
            return Err(DataError::Config(format!(
                "sequence {n} is not in {} (it has: {})",
                args.data.display(),
                ds.names().join(", ")
            )));
        }
    }
    let seqs: Vec<&Sequence> = ds
        .sequences
        .iter()
        .filter(|s| args.sequences.is_empty() || args.sequences.contains(&s.name))
        .filter(|s| !args.exclude.contains(&s.name))
        .collect();
    let opts = MountingOptions {
        baseline_s: args.baseline_s,
        ..MountingOptions::default()
    };
    let report = estimate_mounting(&seqs, &opts)?;
    if let Some(path) = &args.write {
        let a = report.alignment();
        let mut text = format!(
            "# Ground-truth alignment of {} ({} sequences) estimated by `icd-data mounting`\n\
             # (gyro and accelerometer against the ground truth; icd-data/src/mounting.rs). Joint fit:\n\
             # {:.2}° from identity, gyro residual {:.4} rad per ground-truth step, gyro-only vs\n\
             # accelerometer-only {:.2}°.\n",
            args.data.display(),
            report.sequences.len(),
            report.joint.angle_deg,
            report.joint.gyro_rms_rad,
            report.gyro_vs_accel_deg
        );
        text.push_str(&toml::to_string(&a).expect("plain data serialises to TOML"));
        crate::formats::write_atomic(path, text.as_bytes())?;
        eprintln!("wrote {}", path.display());
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).expect("plain data serialises")
        );
    } else {
        print!("{}", report.text(opts.baseline_s));
    }
    Ok(())
}
