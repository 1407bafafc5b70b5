//! `experiments network`: a network-only report of one or more trained ICD-Nets on the test
//! flights of a split file — real recordings included (`reports/real-imu`).
//!
//! * Test stretches come from the split (`--split FILE`, the one the networks were trained
//!   with; default: the paper split), one contiguous test range per sequence; the network runs
//!   on consecutive 1-s windows over it, as for Table I.
//! * Ground truth of another clock or frame: each run's `config.toml` records the alignment it
//!   was trained with (`windows.gt_alignment`, `icd-train --gt-alignment`); the ground truth is
//!   read at IMU time + the sequence's offset and its attitude turned into the IMU's
//!   (`R_world_imu = R_world_gt · R_gt_imu`), exactly as training cut its windows. The networks
//!   of one report must agree on it.
//! * Each network's figures are in its own frame (world for `paper`, body for `body`,
//!   [`crate::evaluation::network`]); Table I integrates both in the world frame. σ figures are given raw
//!   and with the validation-fitted scale the export records.

use crate::error::{ExpError, Result};
use crate::evaluation::metrics;
use crate::evaluation::network::{self, NetworkEvaluation};
use crate::locate::dataset_is_simulated;
use crate::report::sections::network::{
    SigmaViews, add_reliability_figures, plot_network_positions,
};
use crate::report::tables::{Cell, Column, Table};
use crate::report::writer::{Provenance, Report};
use icd_data::mounting::GroundTruthAlignment;
use icd_data::split::SplitSpec;
use icd_data::{PoseSample, Sequence};
use std::path::{Path, PathBuf};

/// Inputs of `experiments network`.
#[derive(Debug, Clone, PartialEq)]
pub struct NetworkReportInputs {
    pub data: PathBuf,
    /// The split whose test ranges are evaluated (`None` = the paper split).
    pub split: Option<PathBuf>,
    /// `(label, run directory)` per network, in report order.
    pub networks: Vec<(String, PathBuf)>,
    pub out: PathBuf,
    pub read: icd_data::dataset::ReadOptions,
    /// Hand-written markdown placed after the title (data sources, licences).
    pub notes: Option<PathBuf>,
}

/// How a run's windows were cut (its `config.toml` `[windows]`: validation hold-out,
/// ground-truth alignment), icd-data's defaults without a `config.toml`.
pub(crate) fn run_windows(run: &Path) -> Result<icd_data::windows::WindowConfig> {
    let p = run.join("config.toml");
    if !p.is_file() {
        return Ok(Default::default());
    }
    let cfg = icd_train::config::TrainConfig::from_toml_file(&p)
        .map_err(|e| ExpError::Input(format!("{}: {e}", p.display())))?;
    Ok(cfg.windows)
}

/// The alignment a run was trained with (its `config.toml`), `None` without one.
pub(crate) fn run_alignment(run: &Path) -> Result<Option<GroundTruthAlignment>> {
    Ok(run_windows(run)?.gt_alignment)
}

/// The ground truth on the IMU's clock and in the IMU's attitude.
pub(crate) fn aligned_groundtruth(
    seq: &Sequence,
    alignment: Option<&GroundTruthAlignment>,
) -> Result<Vec<PoseSample>> {
    let Some(a) = alignment else {
        return Ok(seq.groundtruth.clone());
    };
    let tau = a
        .offset_s(&seq.name)
        .map_err(|e| ExpError::Input(format!("ground-truth alignment: {e}")))?;
    let r = a.rotation();
    Ok(seq
        .groundtruth
        .iter()
        .map(|p| PoseSample {
            t_s: p.t_s - tau,
            position_m: p.position_m,
            orientation: p.orientation * r,
        })
        .collect())
}

/// The sequence with its ground truth aligned ([`aligned_groundtruth`]).
pub(crate) fn aligned_sequence(
    seq: &Sequence,
    alignment: Option<&GroundTruthAlignment>,
) -> Result<Sequence> {
    let mut aligned = seq.clone();
    aligned.groundtruth = aligned_groundtruth(seq, alignment)?;
    Ok(aligned)
}

/// The contiguous test range of every sequence the split tests, in dataset order, on the IMU's
/// clock where the aligned ground truth exists (`SplitSpec::apply_aligned`, as icd-train cut
/// its test windows).
fn test_stretches(
    dataset: &icd_data::dataset::Dataset,
    split: &SplitSpec,
    alignment: Option<&GroundTruthAlignment>,
) -> Result<Vec<(String, (f64, f64))>> {
    let applied = split.apply_aligned(dataset, alignment)?;
    let mut out = Vec::new();
    for s in &applied.sequences {
        if let Some(stretch) = network::test_stretch_of(&s.name, &s.ranges)? {
            out.push((s.name.clone(), stretch));
        }
    }
    if out.is_empty() {
        return Err(ExpError::Input("the split has no test range".into()));
    }
    Ok(out)
}

/// One network's evaluations, per test sequence.
struct Evaluations {
    label: String,
    formulation: icd_model::Formulation,
    /// The scale the export records (applied or not) and the one its predictions carry.
    recorded_scale: [f64; 3],
    applied_scale: [f64; 3],
    per_sequence: Vec<(String, Vec<PoseSample>, NetworkEvaluation)>,
}

impl Evaluations {
    /// All windows pooled into one evaluation (errors, true displacements, log σ²).
    fn pooled(&self) -> NetworkEvaluation {
        crate::evaluation::predictions::pooled(&self.per_sequence)
    }

    /// Per-axis factor from the predictions' σ² to the raw / calibrated one.
    fn to_raw(&self) -> [f64; 3] {
        std::array::from_fn(|k| 1.0 / self.applied_scale[k])
    }
    fn to_calibrated(&self) -> [f64; 3] {
        std::array::from_fn(|k| self.recorded_scale[k] / self.applied_scale[k])
    }

    /// The raw and calibrated views of the predictions' variances.
    fn views(&self) -> network::VarianceViews {
        network::VarianceViews {
            to_raw: self.to_raw(),
            to_calibrated: self.to_calibrated(),
            applied: self.applied_scale.iter().any(|a| *a != 1.0),
        }
    }
}

/// `experiments network`: writes the report; returns its README path.
pub fn network_report(inputs: &NetworkReportInputs, command: &str) -> Result<PathBuf> {
    if inputs.networks.is_empty() {
        return Err(ExpError::Input("no network given (--weights)".into()));
    }
    // Taken before anything is written: the report's own predictions would make the tree look
    // modified.
    let prov = Provenance::current(command);
    let simulated = dataset_is_simulated(&inputs.data)?;
    let dataset = icd_data::dataset::load_dataset_with(&inputs.data, &inputs.read)?;
    for s in &dataset.sequences {
        for r in &s.source.repairs {
            eprintln!("repaired: {r}");
        }
        if let Some(w) = s.gap_warning() {
            eprintln!("{w}");
        }
    }
    let split = match &inputs.split {
        Some(p) => SplitSpec::from_toml_file(p)?,
        None => SplitSpec::paper(),
    };
    let alignment = common_alignment(inputs)?;
    let alignment = alignment.as_ref();
    let stretches = test_stretches(&dataset, &split, alignment)?;
    let evals = evaluate_networks(inputs, &dataset, &stretches, alignment)?;
    let mut report = Report::new(
        &inputs.out,
        "ICD-Net — network only on the test flights of a split",
        provenance(prov, inputs, simulated, alignment),
        simulated,
    );
    if let Some(n) = &inputs.notes {
        let text = std::fs::read_to_string(n).map_err(|e| ExpError::io(n, e))?;
        report.text(text.trim_end());
    }
    add_networks_section(&mut report, inputs, &evals, &stretches)?;
    report.heading("Table I — positions integrated from the network's displacements");
    report.add_table(&table1(&evals)?)?;
    report.heading("Window errors against predicting zero");
    report.add_table(&window_table(&evals)?)?;
    report.heading("Uncertainty quality");
    report.add_table(&uncertainty_table(&evals)?)?;
    add_calibration_figures(&mut report, &evals)?;
    report.heading("Positions from the network with ±1σ, per test flight");
    add_position_figures(&mut report, &evals, simulated)?;
    report.write()
}

/// The ground-truth alignment of the report: the networks must have been trained with the
/// same one (their `config.toml`).
fn common_alignment(inputs: &NetworkReportInputs) -> Result<Option<GroundTruthAlignment>> {
    // One alignment for the report: the networks must have been trained on the same one.
    let alignments: Vec<Option<GroundTruthAlignment>> = inputs
        .networks
        .iter()
        .map(|(_, w)| run_alignment(w))
        .collect::<Result<_>>()?;
    if alignments.windows(2).any(|a| a[0] != a[1]) {
        return Err(ExpError::Input(
            "the networks were trained with different ground-truth alignments (config.toml windows.gt_alignment): evaluate them in separate reports".into(),
        ));
    }
    Ok(alignments.into_iter().next().flatten())
}

/// Runs every network on every test stretch (ground truth aligned), saving the predictions.
fn evaluate_networks(
    inputs: &NetworkReportInputs,
    dataset: &icd_data::dataset::Dataset,
    stretches: &[(String, (f64, f64))],
    alignment: Option<&GroundTruthAlignment>,
) -> Result<Vec<Evaluations>> {
    let mut evals = Vec::new();
    for (label, weights) in &inputs.networks {
        let predictor = icd_model::IcdNetPredictor::load(weights)
            .map_err(|e| ExpError::Input(format!("--weights {}: {e}", weights.display())))?;
        let mut per_sequence = Vec::new();
        for (name, stretch) in stretches {
            let seq = dataset
                .sequences
                .iter()
                .find(|s| &s.name == name)
                .expect("the split was applied to this dataset");
            let aligned = aligned_sequence(seq, alignment)?;
            let ev = network::predict_save_evaluate(
                &aligned,
                *stretch,
                &predictor,
                &inputs
                    .out
                    .join("predictions")
                    .join(label)
                    .join(format!("{name}.predictions.csv")),
                &format!("{label} on {name}"),
            )?;
            per_sequence.push((name.clone(), aligned.groundtruth, ev));
        }
        evals.push(Evaluations {
            label: label.clone(),
            formulation: predictor.formulation(),
            recorded_scale: predictor.metadata().recorded_variance_scale(),
            applied_scale: predictor.metadata().applied_variance_scale(),
            per_sequence,
        });
    }
    Ok(evals)
}

/// The report's provenance: data, split, networks and ground-truth alignment.
fn provenance(
    mut prov: Provenance,
    inputs: &NetworkReportInputs,
    simulated: bool,
    alignment: Option<&GroundTruthAlignment>,
) -> Provenance {
    prov.data_dir = Some(inputs.data.clone());
    prov.data_simulated = Some(simulated);
    prov.extra.push((
        "split".into(),
        inputs
            .split
            .as_ref()
            .map_or("the paper split".into(), |p| format!("`{}`", p.display())),
    ));
    prov.extra.push((
        "networks".into(),
        inputs
            .networks
            .iter()
            .map(|(l, w)| format!("{l} = `{}`", w.display()))
            .collect::<Vec<_>>()
            .join(", "),
    ));
    prov.extra.push((
        "ground-truth alignment".into(),
        match alignment {
            Some(a) => format!(
                "from the runs' config.toml: R_gt_imu {:?}, clock offsets for {} sequences",
                a.rotation_gt_imu_xyzw,
                a.imu_time_offset_s.len()
            ),
            None => "none (ground truth on the IMU's clock and frame)".into(),
        },
    ));
    prov
}

/// "Networks": each network's formulation and weights, and the test stretches.
fn add_networks_section(
    report: &mut Report,
    inputs: &NetworkReportInputs,
    evals: &[Evaluations],
    stretches: &[(String, (f64, f64))],
) -> Result<()> {
    report.heading("Networks");
    for ((label, w), e) in inputs.networks.iter().zip(evals) {
        let info = crate::report::context::weights_info_into(
            w,
            &inputs.out,
            &format!("inputs/weights-{label}"),
        )?;
        report.text(&format!(
            "**{label}** ({} formulation): {}",
            e.formulation.name(),
            info.describe(w)
        ));
    }
    report.text(&format!(
        "Test stretches: {}.",
        stretches
            .iter()
            .map(|(s, (a, b))| format!("{s} {:.1} s", b - a))
            .collect::<Vec<_>>()
            .join(", ")
    ));
    Ok(())
}

/// The reliability figures of the full report (`calibration.png`, `error_vs_sigma.png`), each
/// network with its raw and its calibrated σ.
fn add_calibration_figures(report: &mut Report, evals: &[Evaluations]) -> Result<()> {
    let views = evals
        .iter()
        .map(|e| {
            let all = e.pooled();
            Ok(SigmaViews {
                name: e.label.clone(),
                raw: all.with_variance_scale(e.to_raw())?,
                calibrated: all.with_variance_scale(e.to_calibrated())?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    add_reliability_figures(report, &views)
}

/// One Fig. 3 per network and test flight.
fn add_position_figures(report: &mut Report, evals: &[Evaluations], simulated: bool) -> Result<()> {
    for e in evals {
        for (seq, gt, ev) in &e.per_sequence {
            let name = format!("fig3_xyz_{seq}_{}.png", e.label);
            let title = format!(
                "{seq} — {} network, positions from IMU only (1 Hz, ±1σ)",
                e.label
            );
            // Time from the start of the test stretch.
            plot_network_positions(
                &report.figure_path(&name),
                &title,
                gt,
                ev,
                ev.t_s[0],
                Some(&e.views()),
                simulated,
            )?;
            report.add_figure(
                &name,
                &format!(
                    "{seq}, {} network: ground truth vs integrated network positions with ±1σ, calibrated (shaded) and raw (lines); time after the start of the test stretch",
                    e.label
                ),
            )?;
        }
    }
    Ok(())
}

fn table1(evals: &[Evaluations]) -> Result<Table> {
    let mut t = Table::new(
        "table1",
        "Table I — network-only position errors (integrated from the true start, 1 Hz)",
        vec![
            Column::text("sequence", "Sequence"),
            Column::text("network", "Network"),
            Column::number("mae_x_m", "MAE x", "m", 2),
            Column::number("mae_y_m", "MAE y", "m", 2),
            Column::number("mae_z_m", "MAE z", "m", 2),
            Column::number("mae_3d_m", "Overall MAE", "m", 2),
            Column::number("medae_3d_m", "Overall MedAE", "m", 2),
        ],
    );
    for e in evals {
        for (seq, _, ev) in &e.per_sequence {
            let p = &ev.position_errors;
            t.push_row(vec![
                seq.as_str().into(),
                e.label.as_str().into(),
                p.mae[0].into(),
                p.mae[1].into(),
                p.mae[2].into(),
                p.mae_3d.into(),
                p.medae_3d.into(),
            ])?;
        }
        let n = e.per_sequence.len() as f64;
        let avg = |f: &dyn Fn(&metrics::PositionErrorSummary) -> f64| {
            e.per_sequence
                .iter()
                .map(|(_, _, ev)| f(&ev.position_errors))
                .sum::<f64>()
                / n
        };
        t.push_row(vec![
            "Average".into(),
            e.label.as_str().into(),
            avg(&|p| p.mae[0]).into(),
            avg(&|p| p.mae[1]).into(),
            avg(&|p| p.mae[2]).into(),
            avg(&|p| p.mae_3d).into(),
            avg(&|p| p.medae_3d).into(),
        ])?;
    }
    t.note("World frame for both formulations: a body network's displacements are rotated by the ground-truth attitude at each window's end before integration. Average = mean of the per-flight rows.");
    Ok(t)
}

fn window_table(evals: &[Evaluations]) -> Result<Table> {
    let mut t = Table::new(
        "window_errors",
        "Per-window displacement MAE against predicting zero (each axis in the network's own frame)",
        vec![
            Column::text("sequence", "Sequence"),
            Column::text("network", "Network"),
            Column::text("frame", "Frame"),
            Column::number("windows", "Windows", "", 0),
            Column::number("mae_x_m", "MAE x", "m", 3),
            Column::number("mae_y_m", "MAE y", "m", 3),
            Column::number("mae_z_m", "MAE z", "m", 3),
            Column::number("zero_x_m", "zero x", "m", 3),
            Column::number("zero_y_m", "zero y", "m", 3),
            Column::number("zero_z_m", "zero z", "m", 3),
            Column::number("mae_3d_m", "3-D MAE", "m", 3),
            Column::number("zero_3d_m", "zero 3-D", "m", 3),
        ],
    );
    let row = |t: &mut Table, name: &str, e: &Evaluations, ev: &NetworkEvaluation| {
        let (m, z) = (ev.window_mae(), ev.zero_window_mae());
        t.push_row(vec![
            name.into(),
            e.label.as_str().into(),
            ev.frame.name().into(),
            (ev.displacement_errors.len() as f64).into(),
            m.x.into(),
            m.y.into(),
            m.z.into(),
            z.x.into(),
            z.y.into(),
            z.z.into(),
            ev.window_mae_3d().into(),
            ev.zero_window_mae_3d().into(),
        ])
    };
    for e in evals {
        for (seq, _, ev) in &e.per_sequence {
            row(&mut t, seq, e, ev)?;
        }
        row(&mut t, "all test windows", e, &e.pooled())?;
    }
    t.note("zero = the error of predicting no motion, |d_GT| per axis, in the same frame; 3-D = mean ‖d − d_GT‖, frame-independent, so the two formulations compare on it. 'all test windows' pools every window (as icd-train's summary.json).");
    Ok(t)
}

fn uncertainty_table(evals: &[Evaluations]) -> Result<Table> {
    let mut cols = vec![
        Column::text("network", "Network"),
        Column::text("sigma", "σ"),
        Column::text("scale", "Scale s x/y/z"),
        Column::number("nll", "NLL", "nats", 3),
    ];
    for (key, label) in [("within_1sigma", "±1σ"), ("within_2sigma", "±2σ")] {
        for ax in ["x", "y", "z"] {
            cols.push(Column::number(
                &format!("{key}_{ax}_pct"),
                &format!("{ax} {label}"),
                "%",
                0,
            ));
        }
    }
    cols.push(Column::number("mean_d2", "mean d²", "", 2));
    let mut t = Table::new(
        "uncertainty",
        "Uncertainty quality over all test windows (raw σ and validation-calibrated σ)",
        cols,
    );
    for e in evals {
        let pooled = e.pooled();
        for (which, scale, s) in [
            ("raw", e.to_raw(), [1.0; 3]),
            ("calibrated", e.to_calibrated(), e.recorded_scale),
        ] {
            let q = pooled.uncertainty_scaled(scale)?;
            let mut c: Vec<Cell> = vec![
                e.label.as_str().into(),
                which.into(),
                format!("{:.2} / {:.2} / {:.2}", s[0], s[1], s[2])
                    .as_str()
                    .into(),
                q.nll.into(),
            ];
            c.extend(
                q.within_1sigma
                    .iter()
                    .chain(&q.within_2sigma)
                    .map(|v| Cell::Value(100.0 * v)),
            );
            c.push(q.mean_mahalanobis_sq.into());
            t.push_row(c)?;
        }
    }
    t.note(format!(
        "Calibrated = σ² × the per-axis scale s_k = mean(e_k²/σ_k²) fitted on the validation windows at training (recorded in the export's metadata.json; applied by the `body` profile, only recorded by `paper`). Ideal: ±1σ {:.0} %, ±2σ {:.0} %, mean d² 3.",
        100.0 * metrics::ideal_within_1sigma(),
        100.0 * metrics::ideal_within_2sigma()
    ));
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};
    use std::collections::BTreeMap;

    #[test]
    fn alignment_shifts_the_clock_and_turns_the_attitude_into_the_imus() {
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3);
        let r = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.1);
        let mut seq = icd_slam::synthetic::analytic_sequence(
            1.0,
            icd_slam::synthetic::SimulatedImu::NoiseFree,
            0.0,
            1,
        );
        seq.name = "s".into();
        seq.groundtruth = vec![PoseSample {
            t_s: 10.0,
            position_m: Vector3::new(1.0, 2.0, 3.0),
            orientation: q,
        }];
        let c = r.into_inner();
        let a = GroundTruthAlignment {
            rotation_gt_imu_xyzw: Some([c.i, c.j, c.k, c.w]),
            imu_time_offset_s: BTreeMap::from([("s".to_string(), 0.25)]),
        };
        let g = aligned_groundtruth(&seq, Some(&a)).unwrap();
        // IMU time + τ = ground-truth time: the sample at GT 10 s is IMU time 9.75 s.
        assert_eq!(g[0].t_s, 9.75);
        assert!(g[0].orientation.angle_to(&(q * r)) < 1e-12);
        assert_eq!(g[0].position_m, Vector3::new(1.0, 2.0, 3.0));
        // A sequence missing from a non-empty offset table is an error, not a silent zero.
        seq.name = "other".into();
        assert!(aligned_groundtruth(&seq, Some(&a)).is_err());
        assert_eq!(aligned_groundtruth(&seq, None).unwrap(), seq.groundtruth);
    }

    /// The report's test windows are the ones icd-train scores: with a clock offset, the
    /// stretch starts where the shifted ground truth begins on the IMU clock and the report's
    /// 1-s grid over it is `build_windows`' test set, window for window.
    #[test]
    fn test_windows_are_icd_trains_under_a_clock_offset() {
        let tau = -0.689;
        let mut seq = icd_slam::synthetic::analytic_sequence(
            12.0,
            icd_slam::synthetic::SimulatedImu::NoiseFree,
            0.0,
            1,
        );
        seq.name = "s".into();
        // Ground truth stamped IMU time + τ, and only from IMU time 1.3 s on.
        seq.groundtruth.retain(|p| p.t_s >= 1.3);
        for p in &mut seq.groundtruth {
            p.t_s += tau;
        }
        let dataset = icd_data::dataset::Dataset {
            root: PathBuf::from("test"),
            sequences: vec![seq],
        };
        let a = GroundTruthAlignment {
            rotation_gt_imu_xyzw: None,
            imu_time_offset_s: BTreeMap::from([("s".to_string(), tau)]),
        };
        let split = SplitSpec::from_toml("chunks = 1\n[sequences.s]\ntest = [1]\n").unwrap();
        let stretches = test_stretches(&dataset, &split, Some(&a)).unwrap();
        let (_, stretch) = stretches[0];
        assert!((stretch.0 - 1.3).abs() < 1e-9, "{stretch:?}");
        let report: Vec<f64> =
            icd_data::windows::grid_inputs(&dataset.sequences[0], stretch, 1.0, 1.0, 1000)
                .into_iter()
                .map_while(|w| w.map(|w| w.t_start_s))
                .collect();
        let cfg = icd_data::windows::WindowConfig {
            gt_alignment: Some(a.clone()),
            ..Default::default()
        };
        let trained = icd_data::windows::build_windows(
            &dataset,
            &split.apply_aligned(&dataset, Some(&a)).unwrap(),
            &cfg,
        )
        .unwrap();
        let train_starts: Vec<f64> = trained.test.iter().map(|w| w.t_start_s).collect();
        assert_eq!(report, train_starts);
        assert_eq!(report.len(), 10, "{report:?}"); // 1.3, 2.3, …, 10.3 s; 11.3 + 1 > 12
    }
}
