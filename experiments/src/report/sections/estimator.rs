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

/// Runs the estimator for the requested Table II / III runs when [`RunInputs::estimator`] is
/// set; `None` otherwise.
pub fn run_estimator(inputs: &RunInputs, which: TableRuns) -> Result<Option<Vec<RunRecord>>> {
    let Some(settings) = &inputs.estimator else {
        return Ok(None);
    };
    let reqs = runs::requests(
        &inputs.sequences,
        &inputs.blackouts,
        which,
        &inputs.weights,
        settings.nn_factor,
    )?;
    runs::ensure_runs(&inputs.data, &inputs.trajectories_dir(), &reqs, settings).map(Some)
}

fn interval_text(iv: Option<(f64, f64)>) -> String {
    iv.map_or_else(|| "—".into(), |(a, b)| format!("{a}–{b}"))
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
         {}; camera observations {}; {} runs in parallel. Trajectories and run summaries: [`{}`]({}).",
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
        if settings.imu_noise_scale == 1.0 {
            "the calibration's (Kalibr) densities, as VINS configs use them".to_string()
        } else {
            format!(
                "**{} × the calibration's densities** (`--imu-noise-scale {}`)",
                settings.imu_noise_scale, settings.imu_noise_scale
            )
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
        rel_to_out(inputs, &inputs.trajectories_dir()),
        rel_to_out(inputs, &inputs.trajectories_dir()),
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
            r.wall_s.into(),
            match (r.duration_s, r.wall_s) {
                (Some(d), Some(w)) if w > 0.0 => Some(d / w),
                _ => None,
            }
            .into(),
        ])?;
    }
    t.note("Status: ran = in this invocation; reused = same settings, produced by an earlier invocation (its wall time is from then); external = a file without recorded settings, used as given; failed = no trajectory (error below).");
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
