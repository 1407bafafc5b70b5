//! The training section: the training curves from the run's `metrics.csv`, read with
//! icd-train's reader (the format's owner), with the exported epoch from the export's
//! metadata.
//!
//! Must not train or read any other file of the run.

use crate::error::{ExpError, Result};
use crate::figures;
use crate::inputs::RunInputs;
use crate::report::writer::Report;

/// Training curves from the run's metrics CSV into `report`.
pub(crate) fn add_training_curves(report: &mut Report, inputs: &RunInputs) -> Result<()> {
    let p = inputs.metrics_path();
    if !p.is_file() {
        return Err(ExpError::missing(
            format!("training metrics {}", p.display()),
            "written by icd-train into the run directory (or pass --metrics FILE)",
        ));
    }
    let m = figures::TrainingMetrics::read_csv(&p)?;
    let name = "training_curves.png";
    let meta = crate::locate::export_metadata_json(&inputs.weights);
    let exported_epoch = meta.as_ref().and_then(|m| m["selected_epoch"].as_f64());
    let profile = meta
        .as_ref()
        .and_then(|m| m["profile"].as_str().map(str::to_string))
        .unwrap_or_else(|| "ICD-Net".into());
    let opts = figures::TrainingCurvesOptions {
        extra_phase_boundaries: Vec::new(),
        exported_epoch,
        simulated: report.is_simulated(),
    };
    figures::plot_training_curves(
        &report.figure_path(name),
        &format!("Training of the {profile} network: loss terms and learning rate"),
        &m,
        &opts,
    )?;
    report.add_figure(name, &format!("training curves from {}", p.display()))?;
    if !m.skipped_columns.is_empty() {
        report.text(&format!(
            "Columns of the metrics file not plotted as losses: {}.",
            m.skipped_columns.join(", ")
        ));
    }
    Ok(())
}
