//! The single-product subcommands: `table1` (Table I and Fig. 3), `uncertainty` (the
//! uncertainty table and calibration plot) and `table2` / `table3` (one APE table with its
//! trajectory figures, running the estimator first where trajectories are missing).

use super::Outcome;
use crate::error::Result;
use crate::evaluation::predictions::evaluate_network;
use crate::inputs::{Protocol, RunInputs};
use crate::locate::require_weights;
use crate::report::runtime::cpus;
use crate::report::sections::ape::add_ape_section;
use crate::report::sections::estimator::{add_estimator_runs, run_estimator};
use crate::report::sections::network::{NetworkSet, add_table1_section, add_uncertainty_section};
use crate::report::sections::report_for;
use crate::runs::TableRuns;
use std::time::Instant;

/// `table1`: Table I and Fig. 3 (needs network predictions).
pub fn table1_report(inputs: &RunInputs, command: &str) -> Result<Outcome> {
    let mut report = report_for(
        inputs,
        "ICD-Net reproduction — Table I (network only)",
        command,
    )?;
    let evals = evaluate_network(inputs, "Table I (network-only position errors)")?;
    let set = NetworkSet::of(&inputs.weights, &evals);
    add_table1_section(&mut report, &evals, &set.name, set.views.as_ref())?;
    Ok(Outcome {
        readme: report.write()?,
        missing: Vec::new(),
    })
}

/// `uncertainty`: uncertainty table and calibration plot (needs network predictions).
pub fn uncertainty_report(inputs: &RunInputs, command: &str) -> Result<Outcome> {
    let mut report = report_for(
        inputs,
        "ICD-Net reproduction — uncertainty quality",
        command,
    )?;
    let evals = evaluate_network(inputs, "the uncertainty-quality table and calibration plot")?;
    add_uncertainty_section(&mut report, &[NetworkSet::of(&inputs.weights, &evals)])?;
    Ok(Outcome {
        readme: report.write()?,
        missing: Vec::new(),
    })
}

/// `table2` / `table3`: writes the report with the APE table and trajectory figures, running
/// the estimator first for missing trajectories when [`RunInputs::estimator`] is set.
pub fn ape_report(inputs: &RunInputs, protocol: Protocol, command: &str) -> Result<Outcome> {
    require_weights(&inputs.weights)?;
    let title = if protocol.is_blackout() {
        "ICD-Net reproduction — Table III (camera blackout)"
    } else {
        "ICD-Net reproduction — Table II (APE)"
    };
    let mut report = report_for(inputs, title, command)?;
    let started = Instant::now();
    if let Some(records) = run_estimator(inputs, TableRuns::of(protocol))? {
        add_estimator_runs(&mut report, inputs, &records)?;
    }
    add_ape_section(&mut report, inputs, protocol)?;
    report.heading("Runtime");
    report.text(&format!(
        "This command took {:.1} s (wall clock) on {} logical CPUs.",
        started.elapsed().as_secs_f64(),
        cpus()
    ));
    let readme = report.write()?;
    Ok(Outcome {
        readme,
        missing: Vec::new(),
    })
}
