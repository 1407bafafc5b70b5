//! The estimator section: running (or re-using) the estimator runs a report needs, the
//! settings they share, the table of runs and the table of camera blackouts.
//!
//! Runs go through [`crate::runs`]; must not evaluate the trajectories (the APE sections do).

use crate::error::Result;
use crate::inputs::RunInputs;
use crate::locate::summary_blackout;
use crate::report::sections::rel_to_out;
use crate::report::tables::{Column, Table};
use crate::report::writer::Report;
use crate::runs::{self, RunRecord, TableRuns};

/// Runs the estimator for the requested Table II / III runs (the report's own, then the
/// compared methods of [`crate::studies::methods`]) when [`RunInputs::estimator`] is
/// set; `None` otherwise.
pub fn run_estimator(inputs: &RunInputs, which: TableRuns) -> Result<Option<Vec<RunRecord>>> {
    let Some(settings) = &inputs.estimator else {
        return Ok(None);
    };
    let mut reqs = runs::requests(
        &inputs.sequences,
        &inputs.blackouts,
        which,
        &inputs.weights,
        settings.nn_factor,
    )?;
    // A method's baseline can be the report's own baseline run (the same file): run once.
    let dir = inputs.trajectories_dir();
    for r in crate::studies::methods::table_method_requests(inputs, &which.protocols())? {
        if !reqs
            .iter()
            .any(|q| q.trajectory_path(&dir) == r.trajectory_path(&dir))
        {
            reqs.push(r);
        }
    }
    runs::ensure_runs(&inputs.data, &inputs.trajectories_dir(), &reqs, settings).map(Some)
}

fn interval_text(iv: Option<(f64, f64)>) -> String {
    iv.map_or_else(|| "—".into(), |(a, b)| format!("{a}–{b}"))
}

/// A link to the trajectories when they are inside the report, else their path (a work
/// directory, not part of the report: a link from the report would not resolve).
fn trajectories_link(inputs: &RunInputs) -> String {
    let dir = inputs.trajectories_dir();
    if dir.starts_with(&inputs.out) {
        let rel = rel_to_out(inputs, &dir);
        format!("[`{rel}`]({rel})")
    } else {
        format!("`{}` (a work directory outside the report)", dir.display())
    }
}

/// The estimator settings and the table of runs (status, frames, timing) into `report`.
pub(crate) fn add_estimator_runs(
    report: &mut Report,
    inputs: &RunInputs,
    records: &[RunRecord],
) -> Result<()> {
    let Some(settings) = &inputs.estimator else {
        return Ok(());
    };
    report.text(&format!(
        "icd-slam was run as a library (`icd_slam::runner::run_sequence`) by this command. Settings of every run: \
         **initialization {}; solver time cap lifted (`deterministic`: only VINS's 8-iteration cap ends an \
         optimisation, so the numbers do not depend on machine speed or load); ICD-Net factors at 10 Hz on 1-s \
         windows over the first {:.2} % of each sequence (the paper's test chunks), baseline after it, entering as \
         **{}**; camera \
         blackouts drop every feature of the frames in `[start, end)` seconds after the first IMU sample; IMU noise \
         {}; camera observations {}; {} runs in parallel. Trajectories and run summaries: {}.",
        if settings.init_from_groundtruth {
            "from ground truth** (`--init-from-groundtruth`: pose and velocity at the first frame from the ground truth, biases zero)"
        } else {
            "without ground truth** (the estimator's own visual-inertial initialization)"
        },
        100.0 * settings.nn_active_fraction,
        match settings.nn_factor {
            icd_slam::estimator::NnFactorKind::PaperVelocity =>
                "the paper's velocity and smoothness factors (`--nn-factor paper-velocity`)",
            icd_slam::estimator::NnFactorKind::Displacement =>
                "the unbiased displacement factor (`--nn-factor displacement`, icd-slam README; the paper's velocity factor is `--nn-factor paper-velocity`)",
        },
        {
            let source = match settings.imu_noise {
                icd_slam::runner::ImuNoiseChoice::SensorModel => "**the simulated sensor's own noise model** where the dataset has one (calibration.json `imu_sensor_model`, written by the simulator with its derivation; `--imu-noise sensor-model`), else the calibration's densities",
                icd_slam::runner::ImuNoiseChoice::Calibration => "**the calibration's (Kalibr) densities**, as VINS configs use them (`--imu-noise calibration`)",
            };
            if settings.imu_noise_scale == 1.0 {
                source.to_string()
            } else {
                format!(
                    "{source}, **× {}** (`--imu-noise-scale {}`)",
                    settings.imu_noise_scale, settings.imu_noise_scale
                )
            }
        },
        match settings.frontend {
            icd_slam::frontend::FrontendChoice::Auto =>
                "from each sequence's `features.txt` where it has one, else tracked from its camera images by icd-slam's VINS-style front-end (`--frontend auto`; each run's summary JSON says which under `frontend`)",
            icd_slam::frontend::FrontendChoice::Tracks =>
                "from each sequence's `features.txt` (`--frontend tracks`)",
            icd_slam::frontend::FrontendChoice::Images =>
                "**tracked from each sequence's camera images** by icd-slam's VINS-style front-end (`--frontend images`: CLAHE, Shi–Tomasi, pyramidal LK with the forward–backward check; a simulated sequence's images are rendered by `icd-data render`: a textured room, no blur, no noise)",
        },
        settings.threads,
        trajectories_link(inputs),
    ));
    let mut t = Table::new(
        "estimator_runs",
        "Estimator runs",
        vec![
            Column::text("sequence", "Sequence"),
            Column::text("mode", "Mode"),
            Column::text("blackout_s", "Blackout [s]"),
            Column::text("status", "Status"),
            Column::number("frames", "Frames", "", 0),
            Column::number("keyframes", "Keyframes", "", 0),
            Column::number("failures", "Failures", "", 0),
            Column::number("first_estimate_s", "First estimate after", "s", 2),
            Column::number("nn_measurements", "NN factors", "", 0),
            Column::number("median_step_ms", "Median step", "ms", 2),
            Column::number("imu_chi2_per_dof", "IMU χ²/dof", "", 2),
            Column::number("wall_s", "Wall", "s", 1),
            Column::number("realtime_factor", "× real time", "", 1),
        ],
    );
    let u = |v: Option<u64>| v.map(|x| x as f64);
    for r in records {
        t.push_row(vec![
            r.sequence.as_str().into(),
            r.mode.as_str().into(),
            interval_text(r.blackout_s).as_str().into(),
            r.status.as_str().into(),
            u(r.frames).into(),
            u(r.keyframes).into(),
            u(r.failures).into(),
            r.first_estimate_after_s.into(),
            u(r.nn_measurements).into(),
            r.optimize_ms_median.into(),
            r.imu_chi2_per_dof.into(),
            r.wall_s.into(),
            match (r.duration_s, r.wall_s) {
                (Some(d), Some(w)) if w > 0.0 => Some(d / w),
                _ => None,
            }
            .into(),
        ])?;
    }
    t.note("Status: ran = in this invocation; reused = same settings, produced by an earlier invocation (its wall time is from then); external = a file without recorded settings, used as given; failed = no trajectory (error below).");
    t.note("IMU χ²/dof = mean ‖Σ^-½·r‖²/15 of the IMU factors at the estimate they are marginalized with (icd-slam summary `imu_chi2_per_dof`): lowered by what the window fits, so below 1 even for a matching noise model; the noise model itself is checked at the true states in the IMU noise table.");
    t.note("Wall = the estimator's own wall time for the run (network inference included, sequence loading excluded); × real time = sequence time covered / wall time, with the runs sharing the machine's cores.");
    report.add_table(&t)?;
    for r in records.iter().filter(|r| r.error.is_some()) {
        report.text(&format!(
            "**{} {} (blackout {}) failed:** {}",
            r.sequence,
            r.mode,
            interval_text(r.blackout_s),
            r.error.as_deref().unwrap_or_default()
        ));
    }
    Ok(())
}

/// The IMU noise model checked at the true states of a simulation
/// (`icd_slam::runner::imu_consistency_at_truth`): per test sequence, the sensor model and the
/// calibration's figures, over the window's frame intervals and over 1-s integrals. Nothing
/// for real data (no true velocity and biases).
pub(crate) fn add_imu_noise_table(report: &mut Report, inputs: &RunInputs) -> Result<()> {
    use icd_slam::runner::{ImuNoiseChoice, Mode, RunConfig, imu_consistency_at_truth};
    let mut t = Table::new(
        "imu_noise",
        "IMU noise model against the truth (χ² per degree of freedom of the IMU factors at the true states)",
        vec![
            Column::text("sequence", "Sequence"),
            Column::text("noise", "IMU noise"),
            Column::text("span", "Interval"),
            Column::number("factors", "Factors", "", 0),
            Column::number("chi2_p", "χ²/dof p", "", 2),
            Column::number("chi2_theta", "χ²/dof θ", "", 2),
            Column::number("chi2_v", "χ²/dof v", "", 2),
            Column::number("chi2_ba", "χ²/dof b_a", "", 2),
            Column::number("chi2_bg", "χ²/dof b_g", "", 2),
            Column::number("chi2_motion", "χ²/dof p, θ, v", "", 2),
        ],
    );
    for name in &inputs.sequences {
        let dir = inputs.data.join(name);
        let state_file = dir.join("groundtruth_state.txt");
        if !state_file.is_file() {
            return Ok(());
        }
        let seq = icd_data::dataset::load_sequence_with(&dir, &inputs.read)?;
        let states = icd_data::sim::synth::read_state(&state_file)?;
        for (choice, label) in [
            (ImuNoiseChoice::SensorModel, "sensor model"),
            (ImuNoiseChoice::Calibration, "calibration (Kalibr)"),
        ] {
            for (stride, span) in [(1, "frame interval"), (30, "1 s (30 frames)")] {
                let mut cfg = RunConfig::new(Mode::Baseline);
                cfg.imu_noise = choice;
                let c = imu_consistency_at_truth(&seq, &states, &cfg, stride).map_err(|e| {
                    crate::error::ExpError::Input(format!("IMU noise check of {name}: {e}"))
                })?;
                let b = c.per_dof_blocks;
                t.push_row(vec![
                    name.as_str().into(),
                    label.into(),
                    span.into(),
                    (c.factors as f64).into(),
                    b[0].into(),
                    b[1].into(),
                    b[2].into(),
                    b[3].into(),
                    b[4].into(),
                    c.per_dof_motion.into(),
                ])?;
            }
        }
    }
    if report.is_simulated() {
        t.mark_simulated();
    }
    t.note("The IMU factor between camera frames (or between every 30th frame: 1-s integrals, the span the sensor model's densities are matched over) evaluated at the simulator's true pose, velocity and biases (groundtruth_state.txt), each 3-block under its own marginal covariance: 1 = the noise model matches the sensor, below 1 = the model overstates the noise, above = understates it.");
    t.note("Reference (icd-slam's test on white noise of known density): 1 at frame intervals; over 1-s integrals VINS's discrete covariance itself gives 0.71 (p) and 0.57 (v), θ 1.0. Kalibr's accelerometer random walk (0.002) is below the simulated 0.003: its b_a block reads (0.003/0.002)² ≈ 2.25.");
    report.add_table(&t)?;
    Ok(())
}

/// The blackout interval of each sequence: what the estimator ran with (or will use).
pub(crate) fn add_blackout_table(report: &mut Report, inputs: &RunInputs) -> Result<()> {
    let mut t = Table::new(
        "blackouts",
        "Camera blackouts (Table III)",
        vec![
            Column::text("sequence", "Sequence"),
            Column::number("start_s", "Start", "s", 1),
            Column::number("end_s", "End", "s", 1),
            Column::number("duration_s", "Duration", "s", 1),
            Column::text("origin", "Chosen by"),
        ],
    );
    for seq in &inputs.sequences {
        let given = inputs
            .blackouts
            .iter()
            .find(|(s, _)| s == seq)
            .map(|(_, iv)| *iv);
        let (iv, origin) = match (
            given,
            summary_blackout(inputs, seq)?,
            runs::paper_blackout(seq),
        ) {
            (Some(iv), _, _) => (Some(iv), "--blackout option"),
            (None, Some(iv), _) => (Some(iv), "run summary"),
            (None, None, Some(iv)) => (
                Some(iv),
                "fixed (experiments::slam_runs::PAPER_BLACKOUTS_S)",
            ),
            (None, None, None) => (None, "none"),
        };
        t.push_row(vec![
            seq.as_str().into(),
            iv.map(|v| v.0).into(),
            iv.map(|v| v.1).into(),
            iv.map(|v| v.1 - v.0).into(),
            origin.into(),
        ])?;
    }
    t.note("Seconds after the first IMU sample; every feature of the frames in [start, end) is dropped (the frames still arrive, as the paper's black frames).");
    t.note("Fixed intervals: chosen once from the ground truth, not from estimator results — each starts >= 8 s in (initialization and R_W→SLAM alignment done), ends >= 6 s before the end of the network-active first two thirds, and covers > 90° of heading change; 4–7 s long as in the paper.");
    report.add_table(&t).map(|_| ())
}
