//! The IMU noise model against the truth on simulated sequences (`runner::imu_consistency_at_truth`):
//! mean χ² per degree of freedom of the IMU factors between camera frames at the true states,
//! for the sensor model and for the calibration's (Kalibr) figures.
//!
//! `cargo run --release -p icd-slam --example imu_check -- DATA_DIR SEQUENCE...`

use anyhow::{Context, Result};
use icd_slam::runner::{ImuNoiseChoice, Mode, RunConfig, imu_consistency_at_truth};
use std::path::PathBuf;

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let data = PathBuf::from(
        args.next()
            .context("usage: imu_check DATA_DIR SEQUENCE...")?,
    );
    println!("sequence | noise | factors | χ²/dof p θ v b_a b_g | motion");
    for name in args {
        let dir = data.join(&name);
        let seq = icd_data::dataset::load_sequence(&dir)
            .with_context(|| format!("loading {}", dir.display()))?;
        let states = icd_data::sim::synth::read_state(&dir.join("groundtruth_state.txt"))?;
        for choice in [ImuNoiseChoice::SensorModel, ImuNoiseChoice::Calibration] {
            for stride in [1, 30] {
                let mut cfg = RunConfig::new(Mode::Baseline);
                cfg.imu_noise = choice;
                let c = imu_consistency_at_truth(&seq, &states, &cfg, stride)?;
                let b = c.per_dof_blocks;
                println!(
                    "{name} | {choice:?} every {stride} frames | {} | {:.3} {:.3} {:.3} {:.3} {:.3} | {:.3}",
                    c.factors, b[0], b[1], b[2], b[3], b[4], c.per_dof_motion
                );
            }
        }
    }
    Ok(())
}
