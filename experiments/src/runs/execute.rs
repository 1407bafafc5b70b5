//! Running (or re-using) estimator runs: the settings record a run is re-used under, the
//! worker pool over the requests and one icd-slam run as a library call. The run's source
//! comes from icd-slam's `runner::ModeSource` and its files (TUM, `.json` summary with the
//! settings record, `.nn.tum` track) from `runner::write_run_outputs`, the writer icd-slam's
//! binary uses too.
//!
//! Must not decide which runs a report needs (that is the caller's, through
//! [`super::request`]) nor read any other artefact than the run files.

use super::request::{RunRequest, Variant};
use super::settings::EstimatorSettings;
use super::status::{RunRecord, RunStatus};
use crate::error::{ExpError, Result};
use icd_slam::estimator::{NnFactorConfig, NnFactorKind};
use icd_slam::measurement::OracleKind;
use icd_slam::runner::{
    self, Mode, ModeSource, NnTrackFile, OracleSpec, OutputError, OutputOptions, RunConfig,
    SourceSpec,
};
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// The settings recorded under `"experiments"` in a run's JSON; a run is re-used only when
/// they are equal.
fn settings_record(data: &Path, req: &RunRequest, s: &EstimatorSettings) -> serde_json::Value {
    let canonical = |p: &Path| {
        std::fs::canonicalize(p)
            .unwrap_or_else(|_| p.to_path_buf())
            .display()
            .to_string()
    };
    let mut v = serde_json::json!({
        "data": canonical(data),
        "sequence": req.sequence,
        "mode": req.mode,
        "blackout_s": req.blackout_s.map(|(a, b)| [a, b]),
        "init_from_groundtruth": s.init_from_groundtruth,
        "nn_active_fraction": (req.variant != Variant::Baseline).then_some(s.nn_active_fraction),
        "deterministic": true,
    });
    // Recorded only when not the default, so runs made before the option existed stay
    // re-usable.
    if s.imu_noise_scale != 1.0 {
        v["imu_noise_scale"] = serde_json::json!(s.imu_noise_scale);
    }
    // What the run's estimator is (its IMU noise source and, with a learned factor, the whole
    // factor configuration): a run made by another version of the factor is not re-used.
    let cfg = run_config(req, s);
    v["imu_noise"] = serde_json::json!(cfg.imu_noise);
    v["reinit_from"] = serde_json::json!(cfg.reinit_from);
    v["mass_rejection_span_s"] = serde_json::json!(cfg.estimator.mass_rejection_span_s);
    if let Some(nn) = cfg.estimator.nn {
        v["nn_factor_config"] = serde_json::json!(nn);
        v["nn_rate_hz"] = serde_json::json!(cfg.nn_rate_hz);
        v["world_alignment"] = serde_json::json!(cfg.world_alignment());
    }
    if s.frontend != icd_slam::frontend::FrontendChoice::Auto {
        v["frontend"] = serde_json::json!(s.frontend);
    }
    match &req.variant {
        Variant::Baseline => {}
        Variant::Network {
            weights,
            factor,
            variance,
            gate_chi2,
        } => {
            v["weights"] = serde_json::json!(canonical(weights));
            // The weights' content, not only their path: a retrained network in the same run
            // directory is not the one an existing trajectory was made with.
            v["weights_fnv1a64"] = serde_json::json!(weights_fingerprint(weights));
            v["nn_factor"] = serde_json::json!(factor);
            v["nn_variance"] = serde_json::json!(variance);
            v["nn_gate_chi2"] = serde_json::json!(gate_chi2);
        }
        Variant::Oracle {
            sigma_m,
            seed,
            frame,
        } => {
            v["oracle"] = serde_json::json!({
                "kind": "displacement",
                "frame": frame,
                "sigma_m": sigma_m,
                "seed": seed,
            });
            v["nn_factor"] = serde_json::json!(NnFactorKind::Displacement);
        }
    }
    v
}

/// FNV-1a (64 bit, hex) of the exported weights file of `weights`, `None` without an export
/// (the run then fails on loading and is not re-used anyway).
fn weights_fingerprint(weights: &Path) -> Option<String> {
    let dir = icd_model::export::resolve_export_dir(weights).ok()?;
    let bytes = std::fs::read(dir.join(icd_model::export::WEIGHTS_FILE)).ok()?;
    Some(format!(
        "{:016x}",
        icd_data::fingerprint::fnv1a64(icd_data::fingerprint::FNV_OFFSET, &bytes)
    ))
}

fn json_u64(v: &serde_json::Value, k: &str) -> Option<u64> {
    v.get(k).and_then(|x| x.as_u64())
}
fn json_f64(v: &serde_json::Value, k: &str) -> Option<f64> {
    v.get(k).and_then(|x| x.as_f64())
}

/// A report row from a run summary (icd-slam's JSON layout).
fn record_from_summary(
    req: &RunRequest,
    path: &Path,
    status: RunStatus,
    summary: &serde_json::Value,
    imu_start_s: Option<f64>,
    first_estimate_s: Option<f64>,
) -> RunRecord {
    RunRecord {
        sequence: req.sequence.clone(),
        mode: req.mode.clone(),
        blackout_s: req.blackout_s,
        trajectory: path.to_path_buf(),
        status,
        error: None,
        frames: json_u64(summary, "frames"),
        keyframes: json_u64(summary, "keyframes"),
        failures: json_u64(summary, "failures"),
        wall_s: json_f64(summary, "wall_s"),
        duration_s: json_f64(summary, "duration_s"),
        optimize_ms_median: json_f64(summary, "optimize_ms_median"),
        nn_measurements: json_u64(summary, "nn_measurements"),
        first_estimate_after_s: match (imu_start_s, first_estimate_s) {
            (Some(a), Some(b)) => Some(b - a),
            _ => json_f64(summary, "first_estimate_after_s"),
        },
        imu_chi2_per_dof: json_f64(summary, "imu_chi2_per_dof"),
    }
}

/// An existing run that can be used instead of running again: `Some(Reused)` when its
/// recorded settings equal the requested ones, `Some(External)` when the JSON has no
/// recorded settings (made outside `experiments`; used as given), `None` to run.
fn reusable(
    req: &RunRequest,
    dir: &Path,
    want: &serde_json::Value,
) -> Result<Option<(RunStatus, serde_json::Value)>> {
    let tum = req.trajectory_path(dir);
    if !tum.is_file() {
        return Ok(None);
    }
    let json = tum.with_extension("json");
    if !json.is_file() {
        return Ok(Some((RunStatus::External, serde_json::Value::Null)));
    }
    let text = std::fs::read_to_string(&json).map_err(|e| ExpError::io(&json, e))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| ExpError::parse(&json, e.line(), format!("not valid JSON: {e}")))?;
    Ok(match v.get("experiments") {
        None => Some((RunStatus::External, v)),
        Some(rec) if rec == want => Some((RunStatus::Reused, v)),
        Some(_) => None,
    })
}

/// Runs (or re-uses) every request, `settings.threads` at a time, writing into `dir`.
/// A run that fails (e.g. an initialization that never succeeds) is recorded with its error
/// and leaves no trajectory behind (a stale file of other settings is removed), so the table
/// that needs it reports it as missing instead of using an old result.
pub fn ensure_runs(
    data: &Path,
    dir: &Path,
    reqs: &[RunRequest],
    settings: &EstimatorSettings,
) -> Result<Vec<RunRecord>> {
    let mut records: Vec<Option<RunRecord>> = vec![None; reqs.len()];
    let mut todo = Vec::new();
    for (k, req) in reqs.iter().enumerate() {
        let want = settings_record(data, req, settings);
        match (settings.rerun, reusable(req, dir, &want)?) {
            (false, Some((status, summary))) => {
                records[k] = Some(record_from_summary(
                    req,
                    &req.trajectory_path(dir),
                    status,
                    &summary,
                    None,
                    None,
                ));
            }
            _ => todo.push(k),
        }
    }
    if todo.is_empty() {
        return Ok(records.into_iter().flatten().collect());
    }
    // Every sequence needed is loaded once and shared by the worker threads.
    let mut names: Vec<&str> = todo.iter().map(|&k| reqs[k].sequence.as_str()).collect();
    names.sort_unstable();
    names.dedup();
    let mut sequences = Vec::new();
    for name in names {
        let sdir = data.join(name);
        if !sdir.is_dir() {
            return Err(ExpError::Missing {
                what: format!("sequence directory {}", sdir.display()),
                hint: format!("the estimator runs need sequence {name}"),
            });
        }
        let mut seq = icd_data::dataset::load_sequence_with(&sdir, &settings.read)?;
        for r in &seq.source.repairs {
            eprintln!("repaired: {r}");
        }
        if let Some(w) = seq.gap_warning() {
            eprintln!("{w}");
        }
        let frontend =
            icd_slam::frontend::prepare_frames(&mut seq, settings.frontend, &settings.tracker)
                .map_err(|e| ExpError::Input(format!("camera input of {name}: {e}")))?;
        if frontend.input == "images" {
            eprintln!(
                "{name}: tracked {} frames from images, {:.1} features per frame",
                frontend.frames, frontend.mean_features_per_frame
            );
        }
        sequences.push((seq, frontend));
    }
    // Longest runs first, so the last thread to finish is not left with a long one.
    let duration = |k: usize| {
        let s = sequences.iter().find(|(s, _)| s.name == reqs[k].sequence);
        s.and_then(|(s, _)| Some(s.imu.last()?.t_s - s.imu.first()?.t_s))
            .unwrap_or(0.0)
            + if reqs[k].variant != Variant::Baseline {
                1e3
            } else {
                0.0
            }
    };
    todo.sort_by(|&a, &b| duration(b).total_cmp(&duration(a)).then(a.cmp(&b)));
    let next = AtomicUsize::new(0);
    let done: Mutex<Vec<(usize, RunRecord)>> = Mutex::new(Vec::new());
    let threads = settings.threads.clamp(1, todo.len());
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(&k) = todo.get(i) else { break };
                    let req = &reqs[k];
                    let (seq, frontend) = sequences
                        .iter()
                        .find(|(s, _)| s.name == req.sequence)
                        .expect("loaded above");
                    let want = settings_record(data, req, settings);
                    let rec = run_one(seq, frontend, dir, req, settings, want);
                    done.lock().expect("no worker panics").push((k, rec));
                }
            });
        }
    });
    for (k, rec) in done.into_inner().expect("no worker panics") {
        records[k] = Some(rec);
    }
    Ok(records.into_iter().flatten().collect())
}

/// One run: never fails; a failure becomes the record's `error`.
fn run_one(
    seq: &icd_data::Sequence,
    frontend: &icd_slam::frontend::FrontendReport,
    dir: &Path,
    req: &RunRequest,
    settings: &EstimatorSettings,
    record: serde_json::Value,
) -> RunRecord {
    let path = req.trajectory_path(dir);
    match try_run(seq, frontend, &path, req, settings, record) {
        Ok(rec) => rec,
        Err(e) => {
            // No stale trajectory of other settings may stand in for the failed run.
            for ext in ["tum", "json", "nn.tum"] {
                let _ = std::fs::remove_file(path.with_extension(ext));
            }
            RunRecord {
                sequence: req.sequence.clone(),
                mode: req.mode.clone(),
                blackout_s: req.blackout_s,
                trajectory: path,
                status: RunStatus::Failed,
                error: Some(e.to_string()),
                frames: None,
                keyframes: None,
                failures: None,
                wall_s: None,
                duration_s: None,
                optimize_ms_median: None,
                nn_measurements: None,
                first_estimate_after_s: None,
                imu_chi2_per_dof: None,
            }
        }
    }
}

/// The icd-slam settings of `req` under `settings`: the variant's factor preset (the oracle's
/// with a correlation inflation of 1, its noise being independent per measurement), then the
/// request's overrides; deterministic (no solver time cap).
pub fn run_config(req: &RunRequest, settings: &EstimatorSettings) -> RunConfig {
    let mode = req.variant.mode();
    let o = &req.overrides;
    let mut cfg = RunConfig::new(mode);
    cfg.init_from_groundtruth = settings.init_from_groundtruth;
    cfg.configure_for(settings.nn_factor);
    cfg.imu_noise_scale = settings.imu_noise_scale;
    cfg.imu_noise = o.imu_noise.unwrap_or(settings.imu_noise);
    cfg.blackout = req.blackout_s;
    if mode != Mode::Baseline {
        cfg.nn_active_fraction = settings.nn_active_fraction;
    }
    let mut nn = match &req.variant {
        Variant::Baseline => None,
        Variant::Network {
            factor, gate_chi2, ..
        } => {
            let mut nn = match factor {
                NnFactorKind::PaperVelocity => NnFactorConfig::paper(),
                NnFactorKind::Displacement => NnFactorConfig::displacement(),
            };
            nn.gate_chi2 = *gate_chi2;
            Some(nn)
        }
        Variant::Oracle { .. } => Some(NnFactorConfig {
            correlation_inflation: 1.0,
            ..NnFactorConfig::displacement()
        }),
    };
    if let Some(nn) = nn.as_mut()
        && nn.factor == NnFactorKind::Displacement
    {
        nn.anchored = o.anchored.unwrap_or(nn.anchored);
        nn.reattach_dropped = o.reattach.unwrap_or(nn.reattach_dropped);
        nn.huber = o.huber.unwrap_or(nn.huber);
        nn.correlation_inflation = o.correlation_inflation.unwrap_or(nn.correlation_inflation);
    }
    cfg.estimator.nn = nn;
    if let Some(r) = o.nn_rate_hz {
        cfg.nn_rate_hz = r;
    }
    cfg.world_alignment_override = o.world_alignment;
    runner::deterministic(cfg)
}

fn try_run(
    seq: &icd_data::Sequence,
    frontend: &icd_slam::frontend::FrontendReport,
    path: &Path,
    req: &RunRequest,
    settings: &EstimatorSettings,
    record: serde_json::Value,
) -> Result<RunRecord> {
    let slam = |e: icd_slam::SlamError| ExpError::Input(format!("icd-slam on {}: {e}", seq.name));
    let mode = req.variant.mode();
    let cfg = run_config(req, settings);
    let started = Instant::now();
    let spec = match &req.variant {
        Variant::Network {
            weights, variance, ..
        } => SourceSpec {
            weights: Some(weights.as_path()),
            variance: *variance,
            ..SourceSpec::default()
        },
        Variant::Oracle {
            sigma_m,
            seed,
            frame,
        } => SourceSpec {
            oracle: OracleSpec {
                sigma_m: *sigma_m,
                seed: *seed,
                kind: OracleKind::Displacement,
                frame: *frame,
            },
            ..SourceSpec::default()
        },
        Variant::Baseline => SourceSpec::default(),
    };
    let mut source = ModeSource::new(mode, seq, cfg.nn_rate_hz, &spec).map_err(slam)?;
    let out = runner::run_sequence(seq, &cfg, source.as_source()).map_err(slam)?;
    let wall_with_loading_s = started.elapsed().as_secs_f64();
    let output = |e: OutputError| match e {
        OutputError::Write { source, .. } => ExpError::Data(source),
        OutputError::Json(e) => ExpError::Input(format!("run summary of {}: {e}", seq.name)),
    };
    let mut summary =
        runner::summary_json(&out, source.network().map(|n| (n, spec.weights))).map_err(output)?;
    let imu_start = seq.imu.first().map(|s| s.t_s);
    let first = out.trajectory.first().map(|p| p.t_s);
    if let (Some(a), Some(b)) = (imu_start, first) {
        summary["first_estimate_after_s"] = serde_json::json!(b - a);
    }
    summary["wall_with_loading_s"] = serde_json::json!(wall_with_loading_s);
    summary["experiments"] = record;
    summary["frontend"] = serde_json::to_value(frontend)
        .map_err(|e| ExpError::Input(format!("front-end report of {}: {e}", seq.name)))?;
    let opts = OutputOptions {
        header_suffix: format!(
            ", run by experiments{}",
            req.blackout_s
                .map(|(a, b)| format!(", camera blackout {a}–{b} s after the first IMU sample"))
                .unwrap_or_default()
        ),
        // The paper's NN position track only where the run has one (icd-slam's binary writes
        // it whenever recorded).
        nn_track: NnTrackFile::IfNonEmpty,
    };
    runner::write_run_outputs(path, seq, &out, &summary, &opts).map_err(output)?;
    Ok(record_from_summary(
        req,
        path,
        RunStatus::Ran,
        &summary,
        imu_start,
        first,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runs::{NN_ACTIVE_FRACTION, TableRuns, paper_blackout, requests};
    use icd_slam::measurement::MeasurementFrame;
    use icd_slam::network::NnVariance;

    /// A trajectory made with one NN factor is never re-used for the other: the factor is part
    /// of the recorded settings of icd runs (and absent from baseline runs, which it does not
    /// affect).
    #[test]
    fn retrained_weights_in_the_same_directory_are_not_reused() {
        let dir = std::env::temp_dir().join(format!("exp-weights-fp-{}", std::process::id()));
        let export = dir.join("export");
        std::fs::create_dir_all(&export).unwrap();
        std::fs::write(export.join(icd_model::export::METADATA_FILE), "{}").unwrap();
        std::fs::write(export.join(icd_model::export::WEIGHTS_FILE), [1u8, 2, 3]).unwrap();
        let req = RunRequest::table(
            "indoor_forward_3",
            Variant::table_icd(&dir, NnFactorKind::Displacement),
            None,
        );
        let s = EstimatorSettings::default();
        let before = settings_record(Path::new("data"), &req, &s);
        assert_eq!(
            before["weights_fnv1a64"],
            format!(
                "{:016x}",
                icd_data::fingerprint::fnv1a64(icd_data::fingerprint::FNV_OFFSET, &[1, 2, 3])
            )
        );
        std::fs::write(export.join(icd_model::export::WEIGHTS_FILE), [1u8, 2, 4]).unwrap();
        assert_ne!(before, settings_record(Path::new("data"), &req, &s));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_nn_factor_is_part_of_the_reuse_settings() {
        let w = Path::new("weights");
        let req = |variant| RunRequest::table("indoor_forward_3", variant, None);
        let paper = EstimatorSettings {
            nn_factor: NnFactorKind::PaperVelocity,
            ..Default::default()
        };
        let new = EstimatorSettings::default();
        assert_eq!(new.nn_factor, NnFactorKind::Displacement);
        let d = Path::new("data");
        let icd = |f| req(Variant::table_icd(w, f));
        let icd_paper = settings_record(d, &icd(NnFactorKind::PaperVelocity), &paper);
        let icd_new = settings_record(d, &icd(NnFactorKind::Displacement), &new);
        assert_ne!(icd_paper, icd_new);
        assert_eq!(icd_paper["nn_factor"], "paper-velocity");
        assert_eq!(icd_new["nn_factor"], "displacement");
        assert_eq!(icd_new["mode"], "icd");
        // The baseline has no factor, but takes the recovery of the report's factor
        // (`RunConfig::configure_for`): VINS's with the paper's, the span check and the
        // re-initialization from recent frames with the displacement factor.
        let (base_paper, base_new) = (
            settings_record(d, &req(Variant::Baseline), &paper),
            settings_record(d, &req(Variant::Baseline), &new),
        );
        assert!(base_paper.get("nn_factor").is_none() && base_new.get("nn_factor").is_none());
        assert_eq!(base_paper["reinit_from"], "new-frames");
        assert_eq!(base_new["reinit_from"], "recent-frames");
        assert_eq!(base_paper["mass_rejection_span_s"], 0.0);
        // Variance choice, gate and oracle σ are part of the settings too.
        let with = |variance, gate_chi2| {
            req(Variant::Network {
                weights: w.into(),
                factor: NnFactorKind::Displacement,
                variance,
                gate_chi2,
            })
        };
        let base = settings_record(d, &with(NnVariance::Calibrated, None), &new);
        assert_eq!(base, icd_new);
        assert_ne!(base, settings_record(d, &with(NnVariance::Raw, None), &new));
        assert_ne!(
            base,
            settings_record(d, &with(NnVariance::Calibrated, Some(7.81)), &new)
        );
        let oracle = |sigma_m| {
            let v = Variant::Oracle {
                sigma_m,
                seed: 0,
                frame: MeasurementFrame::World,
            };
            settings_record(d, &req(v), &new)
        };
        assert_ne!(oracle(0.3), oracle(0.1));
        let quiet = EstimatorSettings {
            imu_noise_scale: 0.1,
            ..Default::default()
        };
        let b = req(Variant::Baseline);
        assert_ne!(settings_record(d, &b, &quiet), settings_record(d, &b, &new));
        assert!(
            settings_record(d, &b, &new)
                .get("imu_noise_scale")
                .is_none()
        );
        assert_eq!(oracle(0.3)["oracle"]["sigma_m"], 0.3);
    }

    #[test]
    fn blackouts_are_four_to_seven_seconds_inside_the_network_active_part() {
        // Durations of the three test sequences (UZH-FPV, same in both simulated datasets).
        for (seq, dur) in [
            ("indoor_forward_3", 49.498),
            ("indoor_forward_6", 30.198),
            ("indoor_forward_9", 28.798),
        ] {
            let (a, b) = paper_blackout(seq).unwrap();
            assert!((4.0..=7.0).contains(&(b - a)), "{seq}");
            assert!(a >= 8.0, "{seq}");
            assert!(b <= NN_ACTIVE_FRACTION * dur - 6.0, "{seq}");
        }
        assert_eq!(paper_blackout("indoor_45_2"), None);
    }

    #[test]
    fn requests_cover_modes_and_blackouts_with_overrides() {
        let seqs = vec!["indoor_forward_9".to_string(), "x".to_string()];
        let over = vec![("x".to_string(), (1.0, 2.0))];
        let w = Path::new("w");
        let f = NnFactorKind::Displacement;
        let r = requests(&seqs, &over, TableRuns::Both, w, f).unwrap();
        assert_eq!(r.len(), 8);
        assert_eq!(r[1].blackout_s, Some((9.0, 13.0)));
        assert_eq!(r[3].mode, "icd");
        assert_eq!(r[3].variant, Variant::table_icd(w, f));
        assert_eq!(r[7].blackout_s, Some((1.0, 2.0)));
        assert_eq!(
            r[7].trajectory_path(Path::new("d")),
            Path::new("d/x.icd.blackout.tum")
        );
        // A sweep request names its blackout in the file.
        let mut sweep = r[7].clone();
        sweep.blackout_tag = Some("bo4s".into());
        assert_eq!(
            sweep.trajectory_path(Path::new("d")),
            Path::new("d/x.icd.bo4s.tum")
        );
        // No interval known for a non-paper sequence: a clear error naming the option.
        let e = requests(&seqs, &[], TableRuns::TableIII, w, f).unwrap_err();
        assert!(e.to_string().contains("--blackout x=START:END"), "{e}");
        assert_eq!(
            requests(&seqs, &[], TableRuns::TableII, w, f)
                .unwrap()
                .len(),
            4
        );
    }
}
