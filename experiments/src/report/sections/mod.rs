//! The sections of the table and figure reports, one file per section: each adds its
//! headings' content (tables, figures, text) to a [`Report`].
//!
//! * [`ape`]: Table II or III and the trajectory figures (Figs. 4 and 5).
//! * [`network`]: Table I with Fig. 3, the uncertainty table with the calibration plot.
//! * [`estimator`]: the estimator runs of a report, their settings and the blackout table.
//! * [`training`]: the training curves.
//! * [`findings`]: the one-line comparisons with the paper.
//!
//! Also the shared frame: the report header of the subcommands and the rule that a missing
//! upstream input is recorded in the report instead of aborting it. Must not decide which
//! sections a report has (the subcommands in [`crate::commands`] do).

pub mod ape;
pub mod estimator;
pub mod findings;
pub mod network;
pub mod training;

use crate::error::{ExpError, Result};
use crate::evaluation::estimates::describe_ape;
use crate::inputs::RunInputs;
use crate::locate::dataset_is_simulated;
use crate::report::writer::{Provenance, Report};
use std::path::Path;

pub(crate) fn report_for(inputs: &RunInputs, title: &str, command: &str) -> Result<Report> {
    let simulated = dataset_is_simulated(&inputs.data)?;
    let mut prov = Provenance::current(command);
    prov.data_dir = Some(inputs.data.clone());
    prov.data_simulated = Some(simulated);
    prov.weights_dir = Some(inputs.weights.clone());
    prov.extra
        .push(("sequences".into(), inputs.sequences.join(", ")));
    prov.extra.push(("APE".into(), describe_ape(&inputs.ape)));
    prov.extra.push((
        "trajectories".into(),
        format!("`{}`", inputs.trajectories_dir().display()),
    ));
    Ok(Report::new(&inputs.out, title, prov, simulated))
}

/// Runs `f`; an [`ExpError::Missing`] is recorded in the report instead of aborting.
pub(crate) fn attempt(
    report: &mut Report,
    what: &str,
    f: impl FnOnce(&mut Report) -> Result<()>,
) -> Result<()> {
    match f(report) {
        Ok(()) => Ok(()),
        Err(ExpError::Missing { what: w, hint }) => {
            // Said where the piece would have been, and again in the "Not produced" list.
            report.text(&format!("*Not produced* — missing {w}: {hint}."));
            report.add_missing(what, &format!("missing {w}: {hint}"));
            Ok(())
        }
        Err(e) => Err(e),
    }
}

/// Missing-input error parts, kept to be reported in more than one place.
pub(crate) type MissingParts = (String, String);

pub(crate) fn missing_or_err<T>(r: Result<T>) -> Result<std::result::Result<T, MissingParts>> {
    match r {
        Ok(v) => Ok(Ok(v)),
        Err(ExpError::Missing { what, hint }) => Ok(Err((what, hint))),
        Err(e) => Err(e),
    }
}

pub(crate) fn rel_to_out(inputs: &RunInputs, p: &Path) -> String {
    p.strip_prefix(&inputs.out)
        .unwrap_or(p)
        .display()
        .to_string()
}
