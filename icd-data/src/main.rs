//! `icd-data` command line: `synth` writes a simulated dataset, `render` draws camera images
//! for its frames, `inspect` reports on one,
//! `mounting` estimates an IMU's rotation in its ground truth's body frame.
//! `identify-drag` / `identify-laps` measure simulator parameters on real ground truth.
//! The work lives in the library; this file only parses arguments and maps errors to exit codes.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "icd-data",
    version,
    about = "ICD-Net datasets: simulate, inspect, split"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate a dataset in the UZH-FPV layout (labelled simulated).
    Synth(icd_data::sim::cli::SynthArgs),
    /// Load a dataset, validate it and report sequences, rates, gaps, problems and repairs, and
    /// the split where one applies.
    Inspect(icd_data::inspect::InspectArgs),
    /// Render camera images (SIMULATED, idealised: a textured room, no blur or noise) for the
    /// frames of simulated sequences, and point their images.txt at them.
    Render(icd_data::sim::cli::RenderArgs),
    /// Estimate the constant rotation of the IMU in the ground truth's body frame (gyro and
    /// accelerometer against the ground truth), for ground truth of another frame.
    Mounting(icd_data::mounting::MountingArgs),
    /// Fit linear rotor drag (body specific force on body velocity) to real ground truth.
    IdentifyDrag(icd_data::sim::cli::IdentifyDragArgs),
    /// Measure how successive laps of real flights differ at matched phase.
    IdentifyLaps(icd_data::sim::cli::IdentifyLapsArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // The library errors are typed (thiserror); `anyhow` here prints each with its cause chain
    // (`{:#}`: "context: cause: cause…"), which is where file, line and problem are.
    let result: anyhow::Result<()> = match cli.command {
        Command::Synth(args) => icd_data::sim::cli::run(args).map_err(Into::into),
        Command::Render(args) => icd_data::sim::cli::run_render(args).map_err(Into::into),
        Command::Inspect(args) => icd_data::inspect::run(args).map_err(Into::into),
        Command::Mounting(args) => icd_data::mounting::run(args).map_err(Into::into),
        Command::IdentifyDrag(args) => {
            icd_data::sim::cli::run_identify_drag(args).map_err(Into::into)
        }
        Command::IdentifyLaps(args) => {
            icd_data::sim::cli::run_identify_laps(args).map_err(Into::into)
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
