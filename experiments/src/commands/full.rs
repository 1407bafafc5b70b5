//! `figures` and `all`: the full report. Runs the estimator where trajectories are missing,
//! the network on the test stretches, and writes every table and figure whose inputs exist,
//! with the report's data, weights, settings, runtimes and the regeneration commands; the
//! rest is listed in the report's "Not produced" section and in the returned [`Outcome`].
//!
//! [`full_report`] reads as the report's outline: one named step per part, in report order.
//! The steps only order and time the sections of [`crate::report::sections`] and the studies;
//! they compute nothing themselves.

use super::Outcome;
use crate::error::{ExpError, Result};
use crate::evaluation::network::VarianceViews;
use crate::evaluation::predictions::{Evaluated, evaluate_network};
use crate::inputs::{Protocol, RunInputs};
use crate::locate::require_weights;
use crate::report::context::{self, DatasetInfo, WeightsInfo};
use crate::report::runtime::{StepTimes, Stopwatch, cpus, load_average};
use crate::report::sections::ape::add_ape_section;
use crate::report::sections::estimator::{
    add_blackout_table, add_estimator_runs, add_imu_noise_table, run_estimator,
};
use crate::report::sections::findings::findings;
use crate::report::sections::network::{
    NetworkSet, add_position_figures, add_table1_section, add_uncertainty_section,
    network_bias_table,
};
use crate::report::sections::training::add_training_curves;
use crate::report::sections::{MissingParts, attempt, missing_or_err, report_for};
use crate::report::tables::{ApeComparisonRow, Column, Table};
use crate::report::writer::Report;
use crate::runs::{TableRuns, count_ran};
use crate::studies;

/// Which full report: `figures` (the figures only) or `all` (tables, figures and the studies).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FullReport {
    /// `experiments figures`.
    Figures,
    /// `experiments all`.
    All,
}

impl FullReport {
    fn with_tables(self) -> bool {
        self == FullReport::All
    }

    fn subcommand(self) -> &'static str {
        match self {
            FullReport::Figures => "figures",
            FullReport::All => "all",
        }
    }
}

/// What the report says about its inputs, kept for the preamble's regeneration commands.
struct InputsInfo {
    dataset: DatasetInfo,
    weights: WeightsInfo,
    body_weights: Option<WeightsInfo>,
    /// `--init-from-groundtruth` of the estimator runs; `None` without estimator runs.
    gt_init: Option<bool>,
}

/// `figures` or `all` (module doc).
pub fn full_report(inputs: &RunInputs, which: FullReport, command: &str) -> Result<Outcome> {
    let started = Stopwatch::start();
    let load_at_start = load_average();
    require_weights(&inputs.weights)?;
    let title = if which.with_tables() {
        "ICD-Net reproduction — tables and figures"
    } else {
        "ICD-Net reproduction — figures"
    };
    let mut report = report_for(inputs, title, command)?;
    let mut times = StepTimes::default();
    let info = add_inputs_sections(&mut report, inputs)?;
    add_estimator_step(&mut report, inputs, &mut times)?;
    let evals = network_step(inputs, &mut times)?;
    let body_evals = body_network_step(inputs, &mut times)?;
    let ape_rows = add_tables_and_figures(
        &mut report,
        inputs,
        which,
        (&evals, body_evals.as_deref()),
        &mut times,
    )?;
    add_findings_and_discussion(&mut report, inputs, &evals, &ape_rows)?;
    let total_s = started.wall_s();
    let total_cpu_s = started.cpu_s();
    add_runtimes(
        &mut report,
        inputs,
        &times,
        (total_s, total_cpu_s),
        load_at_start.as_deref(),
    )?;
    set_preamble(
        &mut report,
        inputs,
        which,
        command,
        &info,
        (total_s, total_cpu_s),
        load_at_start.as_deref(),
    );
    let readme = report.write()?;
    Ok(Outcome {
        readme,
        missing: report.missing().to_vec(),
    })
}

/// The provenance row of the estimator's initialization and the "Data" and "Weights"
/// sections (dataset, simulator parameters, weights, training config, `--train`).
fn add_inputs_sections(report: &mut Report, inputs: &RunInputs) -> Result<InputsInfo> {
    let ds = context::dataset_info(&inputs.data, &inputs.sequences, &inputs.out)?;
    let w = context::weights_info(&inputs.weights, &inputs.out)?;
    let body_w = match &inputs.studies.body_weights {
        Some(b) => Some(context::weights_info_into(
            b,
            &inputs.out,
            "inputs/body-weights",
        )?),
        None => None,
    };
    let gt_init = inputs.estimator.as_ref().map(|e| e.init_from_groundtruth);
    let mut data_checks = vec![crate::locate::check_training_data(&inputs.weights, inputs)?];
    // The same run as --weights and --body-weights is checked (and stated) once.
    if let Some(b) = inputs
        .studies
        .body_weights
        .as_ref()
        .filter(|b| **b != inputs.weights)
    {
        data_checks.push(crate::locate::check_training_data(b, inputs)?);
    }
    report.provenance_row(
        "estimator initialization",
        match gt_init {
            Some(true) => "from ground truth (`--init-from-groundtruth`)",
            Some(false) => "without ground truth (visual-inertial initialization)",
            None => "not run by this command (`--no-estimator`): see the trajectories' JSON",
        },
    );

    report.heading("Data");
    report.text(&ds.describe(&inputs.data));
    if let Some(t) = ds.parameter_table()? {
        report.add_table(&t)?;
    }
    report.heading("Weights");
    report.text(&w.describe(&inputs.weights));
    if let Some(cfg) = &w.config_toml {
        report.text(&format!(
            "<details><summary>Training config (<code>config.toml</code> of the run)</summary>\n\n```toml\n{}\n```\n\n</details>",
            cfg.trim_end()
        ));
    }
    if let (Some(b), Some(bw)) = (&inputs.studies.body_weights, &body_w) {
        report.text(&format!(
            "Body network of the ablation / sweep rows (`--body-weights`): {}",
            bw.describe(b)
        ));
    }
    report.text(&data_checks.join(" "));
    if let Some((secs, what)) = &inputs.training {
        report.text(&format!(
            "The weights were trained by this invocation (`--train`): {what}, {secs:.0} s wall clock (not counted in the runtime below)."
        ));
    }
    Ok(InputsInfo {
        dataset: ds,
        weights: w,
        body_weights: body_w,
        gt_init,
    })
}

/// "Estimator runs and camera blackouts": the runs of both tables (run or re-used), the
/// blackout table and the table of runs; a missing input is recorded, not fatal.
fn add_estimator_step(
    report: &mut Report,
    inputs: &RunInputs,
    times: &mut StepTimes,
) -> Result<()> {
    report.heading("Estimator runs and camera blackouts");
    let clock = Stopwatch::start();
    let records = missing_or_err(run_estimator(inputs, TableRuns::Both))?;
    let estimator_s = clock.wall_s();
    let estimator_cpu_s = clock.cpu_s();
    add_blackout_table(report, inputs)?;
    match &records {
        Ok(Some(r)) => {
            times.push(
                format!(
                    "estimator: {} runs ({} ran, {} reused), {} in parallel",
                    r.len(),
                    count_ran(r),
                    r.len() - count_ran(r),
                    inputs.estimator.as_ref().map_or(1, |e| e.threads)
                ),
                estimator_s,
                estimator_cpu_s,
            );
            add_estimator_runs(report, inputs, r)?;
            add_imu_noise_table(report, inputs)?;
        }
        Ok(None) => report.text(&format!(
            "The estimator was not run by this command (`--no-estimator`); trajectories read from `{}`.",
            inputs.trajectories_dir().display()
        )),
        Err((what, hint)) => {
            report.text(&format!("*Not produced* — missing {what}: {hint}."));
            report.add_missing("estimator runs", &format!("missing {what}: {hint}"));
        }
    }
    Ok(())
}

/// The network's predictions on the test stretches (run or read), timed; a missing input is
/// kept to be reported by each section that needs them.
fn network_step(
    inputs: &RunInputs,
    times: &mut StepTimes,
) -> Result<std::result::Result<Vec<Evaluated>, MissingParts>> {
    let clock = Stopwatch::start();
    let evals = missing_or_err(evaluate_network(
        inputs,
        "Table I, Fig. 3, the uncertainty table and the calibration plot",
    ))?;
    times.push(
        "network inference on the test stretches (Table I, uncertainty)",
        clock.wall_s(),
        clock.cpu_s(),
    );
    Ok(evals)
}

/// The body network's predictions on the test stretches when `--body-weights` is given (its
/// Fig. 3 and calibration panels), timed; `None` without body weights.
fn body_network_step(inputs: &RunInputs, times: &mut StepTimes) -> Result<Option<Vec<Evaluated>>> {
    let Some(b) = &inputs.studies.body_weights else {
        return Ok(None);
    };
    let clock = Stopwatch::start();
    let evals = crate::evaluation::predictions::predict_and_evaluate(
        inputs,
        b,
        &inputs.out.join("predictions").join("body"),
        "the body network's Fig. 3 and calibration panels",
    )?;
    times.push(
        "body network inference on the test stretches (its Fig. 3, calibration)",
        clock.wall_s(),
        clock.cpu_s(),
    );
    Ok(Some(evals))
}

/// Tables I–III with Figs. 3–5, the uncertainty section, the studies (`all` only) and the
/// training curves; returns the APE rows of Tables II and III for the findings. The studies
/// get runtime rows of their own; the row of this step holds the rest, so the rows add up.
fn add_tables_and_figures(
    report: &mut Report,
    inputs: &RunInputs,
    which: FullReport,
    (evals, body_evals): (
        &std::result::Result<Vec<Evaluated>, MissingParts>,
        Option<&[Evaluated]>,
    ),
    times: &mut StepTimes,
) -> Result<[Option<Vec<ApeComparisonRow>>; 2]> {
    let tables = which.with_tables();
    let main_set = |e: &'_ [Evaluated]| -> (String, Option<VarianceViews>) {
        let set = NetworkSet::of(&inputs.weights, e);
        (set.name, set.views)
    };
    let body_weights = inputs.studies.body_weights.as_deref();
    let table1 = |r: &mut Report, e: &[Evaluated]| -> Result<()> {
        let (name, views) = main_set(e);
        add_table1_section(r, e, &name, views.as_ref())?;
        let mut sets = vec![NetworkSet::of(&inputs.weights, e)];
        if let (Some(b), Some(be)) = (body_weights, body_evals)
            && b != inputs.weights.as_path()
        {
            let set = NetworkSet::of(b, be);
            add_position_figures(r, be, &set.name, set.views.as_ref(), "_body")?;
            sets.push(set);
        }
        let simulated = r.is_simulated();
        r.add_table(&network_bias_table(&sets, simulated)?)?;
        Ok(())
    };
    let uncertainty = |r: &mut Report, e: &[Evaluated]| -> Result<()> {
        let mut sets = vec![NetworkSet::of(&inputs.weights, e)];
        if let (Some(b), Some(be)) = (body_weights, body_evals)
            && b != inputs.weights.as_path()
        {
            sets.push(NetworkSet::of(b, be));
        }
        add_uncertainty_section(r, &sets).map(|_| ())
    };
    let with_evals =
        |r: &mut Report, f: &dyn Fn(&mut Report, &[Evaluated]) -> Result<()>| match evals {
            Ok(e) => f(r, e),
            Err((what, hint)) => Err(ExpError::missing(what.clone(), hint.clone())),
        };
    let clock = Stopwatch::start();
    if tables {
        report.heading("Table I and Fig. 3 — network only");
        attempt(report, "Table I and Fig. 3", |r| with_evals(r, &table1))?;
    } else {
        report.heading("Fig. 3 — positions from the network with ±1σ");
        attempt(report, "Fig. 3 (x/y/z with ±1σ bands)", |r| {
            with_evals(r, &table1)
        })?;
    }
    let mut ape_rows: [Option<Vec<ApeComparisonRow>>; 2] = [None, None];
    for (k, protocol) in Protocol::BOTH.into_iter().enumerate() {
        let blackout = protocol.is_blackout();
        report.heading(if blackout {
            "Table III / Fig. 5 — camera blackout"
        } else {
            "Table II / Fig. 4 — estimator APE"
        });
        let what = match (blackout, tables) {
            (false, true) => "Table II and Fig. 4",
            (false, false) => "Fig. 4",
            (true, true) => "Table III and Fig. 5",
            (true, false) => "Fig. 5",
        };
        attempt(report, what, |r| {
            ape_rows[k] = Some(add_ape_section(r, inputs, protocol)?);
            Ok(())
        })?;
    }
    report.heading("Uncertainty quality");
    attempt(report, "uncertainty table and calibration plot", |r| {
        with_evals(r, &uncertainty)
    })?;
    let (studies_s, studies_cpu_s) = if tables {
        add_studies(report, inputs, times)?
    } else {
        (0.0, Some(0.0))
    };
    report.heading("Training");
    attempt(report, "training curves", |r| {
        add_training_curves(r, inputs)
    })?;
    times.push(
        "APE, tables and figures (Tables I–III, Figs. 3–5, uncertainty, training curves)",
        clock.wall_s() - studies_s,
        clock
            .cpu_s()
            .zip(studies_cpu_s)
            .map(|(all, studies)| all - studies),
    );
    Ok(ape_rows)
}

/// The ablation and the blackout-length sweep when asked for, each timed in a row of its
/// own; returns their summed wall and CPU time.
fn add_studies(
    report: &mut Report,
    inputs: &RunInputs,
    times: &mut StepTimes,
) -> Result<(f64, Option<f64>)> {
    let (mut studies_s, mut studies_cpu_s) = (0.0, Some(0.0));
    let mut study = |report: &mut Report,
                     heading: &str,
                     what: &str,
                     step: &str,
                     f: &dyn Fn(&mut Report) -> Result<()>|
     -> Result<()> {
        report.heading(heading);
        let clock = Stopwatch::start();
        attempt(report, what, f)?;
        let (wall, cpu) = (clock.wall_s(), clock.cpu_s());
        studies_s += wall;
        studies_cpu_s = studies_cpu_s.zip(cpu).map(|(a, b)| a + b);
        times.push(step, wall, cpu);
        Ok(())
    };
    if inputs.studies.ablation {
        study(
            report,
            "Ablation",
            "ablation table and figure",
            "ablation (--ablation): estimator runs, network, table, figure",
            &|r| studies::add_ablation(r, inputs, &inputs.studies),
        )?;
    }
    if inputs.studies.blackout_sweep {
        study(
            report,
            "Blackout-length sweep",
            "blackout-length sweep table and figure",
            "blackout sweep (--blackout-sweep): estimator runs, table, figure",
            &|r| studies::add_blackout_sweep(r, inputs, &inputs.studies),
        )?;
    }
    Ok((studies_s, studies_cpu_s))
}

/// "Agreement with the paper" (computed from the tables above) and the discussion
/// (`--notes FILE`).
fn add_findings_and_discussion(
    report: &mut Report,
    inputs: &RunInputs,
    evals: &std::result::Result<Vec<Evaluated>, MissingParts>,
    ape_rows: &[Option<Vec<ApeComparisonRow>>; 2],
) -> Result<()> {
    report.heading("Agreement with the paper (computed from the tables above)");
    let findings = findings(evals.as_ref().ok().map(|e| e.as_slice()), ape_rows);
    report.text(&if findings.is_empty() {
        "Nothing to compare: the tables were not produced.".to_string()
    } else {
        findings.join("\n")
    });
    report.heading("Discussion");
    match &inputs.notes {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| ExpError::io(p, e))?;
            report.text(text.trim_end());
        }
        None => {
            report.text("*No discussion supplied* (`--notes FILE` includes a hand-written one).")
        }
    }
    Ok(())
}

/// The "Runtimes" table: each step, the total and the training of `--train` (not in the
/// total), with the CPU count and load averages to judge them by.
fn add_runtimes(
    report: &mut Report,
    inputs: &RunInputs,
    times: &StepTimes,
    (total_s, total_cpu_s): (f64, Option<f64>),
    load_at_start: Option<&str>,
) -> Result<()> {
    report.heading("Runtimes");
    let mut rt = Table::new(
        "runtimes",
        "Runtimes of this report",
        vec![
            Column::text("step", "Step"),
            Column::number("wall_s", "Wall clock", "s", 1),
            Column::number("cpu_s", "CPU time", "s", 1),
        ],
    );
    for (step, secs, cpu) in &times.steps {
        rt.push_row(vec![step.as_str().into(), (*secs).into(), (*cpu).into()])?;
    }
    rt.push_row(vec![
        "total (training excluded)".into(),
        total_s.into(),
        total_cpu_s.into(),
    ])?;
    if let Some((n, secs)) = runs_cost_s(&inputs.trajectories_dir()) {
        rt.push_row(vec![
            format!("the {n} estimator runs of this report when they were made (sum of their summaries' wall_with_loading_s, one core each; not in the total)").as_str().into(),
            secs.into(),
            None.into(),
        ])?;
    }
    if let Some((secs, _)) = &inputs.training {
        rt.push_row(vec![
            "training (--train; not in the total)".into(),
            (*secs).into(),
            None.into(),
        ])?;
    }
    rt.note("CPU time = user + system time of this process over all its threads (Linux /proc/self/stat); on an idle machine with N cores the wall time is about CPU time / N for the parallel estimator runs.");
    rt.note(format!(
        "{} logical CPUs; load average (1/5/15 min) at start {}, at end {} — a load above the CPU count means other jobs shared the machine and the wall times are longer than on an idle one.",
        cpus(),
        load_at_start.unwrap_or("unknown"),
        load_average().as_deref().unwrap_or("unknown"),
    ));
    report.add_table(&rt).map(|_| ())
}

/// How many run summaries `dir` holds and the sum of their `wall_with_loading_s` [s]: what
/// the report's numbers cost when the runs were made (a report that re-uses every run takes
/// seconds itself). `None` without summaries.
fn runs_cost_s(dir: &std::path::Path) -> Option<(usize, f64)> {
    let mut n = 0;
    let mut total = 0.0;
    for e in std::fs::read_dir(dir).ok()?.flatten() {
        let p = e.path();
        if p.extension().is_none_or(|x| x != "json") {
            continue;
        }
        let Ok(text) = std::fs::read_to_string(&p) else {
            continue;
        };
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
            continue;
        };
        if let Some(w) = v["wall_with_loading_s"].as_f64() {
            n += 1;
            total += w;
        }
    }
    (n > 0).then_some((n, total))
}

/// The preamble: the commands that regenerate the report from a fresh clone, its runtime and
/// the estimator's initialization.
fn set_preamble(
    report: &mut Report,
    inputs: &RunInputs,
    which: FullReport,
    command: &str,
    info: &InputsInfo,
    (total_s, total_cpu_s): (f64, Option<f64>),
    load_at_start: Option<&str>,
) {
    let args = command.strip_prefix("experiments ").unwrap_or(command);
    report.set_preamble(&format!(
        "Regenerate from a fresh clone (simulate the dataset, train the weights, run every experiment):\n\n{}\n\n\
         `experiments {}` took **{:.0} s** wall clock and {} CPU time here (training excluded; {} logical CPUs, load average {} at the start){}; \
         details under [Runtimes](#runtimes). Estimator initialization: **{}**.",
        context::regeneration_commands(
            &inputs.data,
            &std::iter::once((inputs.weights.as_path(), &info.weights))
                .chain(
                    inputs
                        .studies
                        .body_weights
                        .as_deref()
                        .zip(info.body_weights.as_ref()),
                )
                .collect::<Vec<_>>(),
            &info.dataset,
            args
        ),
        which.subcommand(),
        total_s,
        total_cpu_s.map_or("unknown".into(), |c| format!("{c:.0} s")),
        cpus(),
        load_at_start.unwrap_or("unknown"),
        runs_cost_s(&inputs.trajectories_dir()).map_or(String::new(), |(n, secs)| format!(
            "; the {n} estimator runs whose trajectories it reads cost **{secs:.0} s** of one core when they were made (re-used runs are not run again)"
        )),
        match info.gt_init {
            Some(true) => "from ground truth",
            Some(false) => "without ground truth",
            None => "not run here",
        }
    ));
}
