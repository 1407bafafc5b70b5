//! The network's predictions of a report's sequences: read from `--predictions DIR`, or run
//! with the trained network of `--weights` on the paper split's test stretch (and saved for
//! re-use), then scored against the ground truth ([`super::network`]).
//!
//! Must not tabulate or plot (the report sections do).

use crate::error::{ExpError, Result};
use crate::evaluation::network::{self, NetworkEvaluation};
use crate::inputs::RunInputs;
use crate::locate::{dataset_is_simulated, load_ground_truth, require_weights};
use icd_data::PoseSample;
use std::path::Path;

/// Network predictions of every sequence evaluated against its ground truth: read from
/// `--predictions DIR` when given, else computed by running the trained network of
/// `--weights` on the paper split's test stretch (then saved to `OUT/predictions/` for re-use).
pub fn evaluate_network(inputs: &RunInputs, product: &str) -> Result<Vec<Evaluated>> {
    dataset_is_simulated(&inputs.data)?;
    require_weights(&inputs.weights)?;
    if let Some(dir) = &inputs.predictions {
        return inputs
            .sequences
            .iter()
            .map(|seq| {
                let p = dir.join(format!("{seq}.predictions.csv"));
                if !p.is_file() {
                    return Err(ExpError::missing(
                        format!("network predictions {}", p.display()),
                        format!("{product} needs the predictions of sequence {seq}"),
                    ));
                }
                let gt = load_ground_truth(&inputs.data, seq)?;
                let ev = network::evaluate(&gt, &network::read_predictions_csv(&p)?)
                    .map_err(|e| ExpError::Input(format!("{}: {e}", p.display())))?;
                Ok((seq.clone(), gt, ev))
            })
            .collect();
    }
    predict_and_evaluate(
        inputs,
        &inputs.weights,
        &inputs.out.join("predictions"),
        product,
    )
}

/// Runs the network of `weights` on the paper split's test stretch of every sequence (a
/// `body` network with the ground-truth attitude as its gravity input, [`network`]), saves
/// the predictions to `pred_dir/<seq>.predictions.csv` and evaluates them.
pub fn predict_and_evaluate(
    inputs: &RunInputs,
    weights: &Path,
    pred_dir: &Path,
    product: &str,
) -> Result<Vec<Evaluated>> {
    let predictor = icd_model::IcdNetPredictor::load(weights).map_err(|e| {
        ExpError::missing(
            format!("ICD-Net inference: no usable trained export in {}", weights.display()),
            format!(
                "{product} runs the trained network: {e}. Train with `cargo run --release -p icd-train -- --out RUN_DIR`, \
                 or pass --predictions DIR with <sequence>.predictions.csv"
            ),
        )
    })?;
    inputs
        .sequences
        .iter()
        .map(|seq| {
            let dir = inputs.data.join(seq);
            if !dir.is_dir() {
                return Err(ExpError::missing(
                    format!("sequence directory {}", dir.display()),
                    format!("{product} needs sequence {seq}"),
                ));
            }
            let sequence = icd_data::dataset::load_sequence_with(&dir, &inputs.read)?;
            for r in &sequence.source.repairs {
                eprintln!("repaired: {r}");
            }
            if let Some(w) = sequence.gap_warning() {
                eprintln!("{w}");
            }
            let stretch = network::paper_test_stretch(&sequence)?;
            let ev = network::predict_save_evaluate(
                &sequence,
                stretch,
                &predictor,
                &pred_dir.join(format!("{seq}.predictions.csv")),
                seq,
            )?;
            Ok((seq.clone(), sequence.groundtruth, ev))
        })
        .collect()
}

/// A sequence's network evaluation: name, ground truth, evaluation.
pub type Evaluated = (String, Vec<PoseSample>, NetworkEvaluation);

/// Every window of `evals` in one evaluation (errors, true displacements, log σ²; the rest
/// is the first sequence's). `evals` must not be empty.
pub fn pooled(evals: &[Evaluated]) -> NetworkEvaluation {
    let all = |f: fn(&NetworkEvaluation) -> &Vec<nalgebra::Vector3<f64>>| {
        evals
            .iter()
            .flat_map(|(_, _, e)| f(e).iter().copied())
            .collect()
    };
    NetworkEvaluation {
        displacement_errors: all(|e| &e.displacement_errors),
        groundtruth_displacements: all(|e| &e.groundtruth_displacements),
        log_var: all(|e| &e.log_var),
        ..evals[0].2.clone()
    }
}
