//! Benchmark of the simulator's stages on the built-in default dataset (single thread, so the
//! figures add up): trajectory + IMU, camera tracks, writing. Run with
//! `cargo run --release -p icd-data --example bench_synth [OUT_DIR]`.

use icd_data::sim::racing::UZH_FPV_SEQUENCES;
use icd_data::sim::synth::{
    DEFAULT_SEED, Sensors, SimConfig, SimRun, simulate_builtin, write_sequence,
};
use std::time::Instant;

fn main() -> anyhow::Result<()> {
    let out = std::env::args()
        .nth(1)
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join("icd-bench-synth"));
    let cfg = SimConfig::default();
    let (mut t_sim, mut t_write) = (0.0, 0.0);
    let (mut imu, mut obs) = (0usize, 0usize);
    for spec in &UZH_FPV_SEQUENCES {
        let t = Instant::now();
        let seq = simulate_builtin(
            spec,
            &SimRun {
                seed: DEFAULT_SEED,
                config: &cfg,
                sensors: Sensors::Modelled,
            },
        )?;
        t_sim += t.elapsed().as_secs_f64();
        let t = Instant::now();
        write_sequence(&out.join(spec.name), &seq)?;
        t_write += t.elapsed().as_secs_f64();
        imu += seq.imu.len();
        obs += seq.meta.camera_stats.observations;
    }
    println!(
        "bench_synth (1 thread): {} sequences, {imu} IMU samples, {obs} feature observations",
        UZH_FPV_SEQUENCES.len()
    );
    println!("  simulate (trajectory, IMU, camera): {t_sim:.2} s");
    println!("  write (7 files per sequence):       {t_write:.2} s");
    std::fs::remove_dir_all(&out).ok();
    Ok(())
}
