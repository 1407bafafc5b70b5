//! `experiments faults`: the fault-injection study ([`crate::studies::faults`]) as its own
//! report: each sensor fault written into copies of the test sequences under `--work`, the
//! strict load's answer, and the estimator's APE, failures and recovery for the baseline and
//! the body network.

use super::Outcome;
use crate::error::Result;
use crate::inputs::RunInputs;
use crate::report::runtime::Stopwatch;
use crate::report::sections::report_for;
use crate::studies::faults::add_fault_study;
use std::path::Path;

/// Writes the study's report into `inputs.out`; faulted copies go to `work`.
pub fn fault_report(inputs: &RunInputs, work: &Path, command: &str) -> Result<Outcome> {
    let started = Stopwatch::start();
    let mut report = report_for(
        inputs,
        "Sensor faults: what the commands refuse and what the estimator survives",
        command,
    )?;
    report.heading("Fault injection");
    add_fault_study(&mut report, inputs, work)?;
    report.heading("Runtime");
    report.text(&format!(
        "This invocation: {:.0} s wall (runs re-used when their settings are unchanged).",
        started.wall_s()
    ));
    let readme = report.write()?;
    Ok(Outcome {
        readme,
        missing: report.missing().to_vec(),
    })
}
