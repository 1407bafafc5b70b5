//! The fault-injection study of `experiments faults`: each sensor fault of the study written
//! into copies of the test sequences at a stated time, the commands' answer (refused with
//! file:line, or run — repaired where a repair flag exists), and the estimator's APE, failures
//! and recovery for the baseline and the body network against the fault-free run.
//!
//! Faults are injected by editing the sequence's text files (the simulator's UZH-FPV layout)
//! at `FAULT_AT_FRACTION` of the sequence's IMU span, inside the network-active first two
//! thirds. Owns the injection and the study's table and figure; runs go through
//! [`crate::runs`]. Must not change the source dataset.

use super::{
    StudyRow, ablation_rows, avg, blackout_request, ensure, ground_truths, mean_ape, ratio,
    summary_facts,
};
use crate::error::{ExpError, Result};
use crate::figures::{self, LogLineSeries, LogLinesFigure};
use crate::inputs::{Protocol, RunInputs};
use crate::report::tables::{Cell, Column, Table};
use crate::report::writer::Report;
use crate::runs::Variant;
use std::path::Path;

/// Where in a sequence a fault starts: this fraction of its IMU span.
pub const FAULT_AT_FRACTION: f64 = 0.4;

/// One injected fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// No fault (the reference run).
    None,
    /// One gyroscope sample of 1e30 rad/s (a bit flip).
    GyroSpike,
    /// +500 rad/s on gyro x for 0.4 s.
    GyroBurst,
    /// 5 s of IMU samples missing.
    ImuGap,
    /// 2 s of camera frames missing.
    FramesDropped,
    /// Camera timestamps jump by +50 ms from the fault on.
    CameraClockJump,
    /// The accelerometer's z axis stuck at +16 g for 0.2 s.
    AccSaturated,
}

impl Fault {
    pub const ALL: [Fault; 7] = [
        Fault::None,
        Fault::GyroSpike,
        Fault::GyroBurst,
        Fault::ImuGap,
        Fault::FramesDropped,
        Fault::CameraClockJump,
        Fault::AccSaturated,
    ];

    pub fn tag(self) -> &'static str {
        match self {
            Fault::None => "none",
            Fault::GyroSpike => "gyro-spike",
            Fault::GyroBurst => "gyro-burst",
            Fault::ImuGap => "imu-gap-5s",
            Fault::FramesDropped => "frames-dropped-2s",
            Fault::CameraClockJump => "camera-clock-jump",
            Fault::AccSaturated => "acc-saturated",
        }
    }

    pub fn describe(self) -> &'static str {
        match self {
            Fault::None => "none (the fault-free run)",
            Fault::GyroSpike => "one gyro sample of 1e30 rad/s",
            Fault::GyroBurst => "+500 rad/s on gyro x for 0.4 s",
            Fault::ImuGap => "5 s of IMU samples missing",
            Fault::FramesDropped => "2 s of camera frames missing",
            Fault::CameraClockJump => "camera timestamps +50 ms from the fault on",
            Fault::AccSaturated => "accelerometer z stuck at +16 g for 0.2 s",
        }
    }

    /// The faults a reader refuses, and with the repair flag drops.
    pub fn needs_repair(self) -> bool {
        matches!(self, Fault::GyroSpike | Fault::GyroBurst)
    }
}

/// Rewrites the data lines of `path` (comment lines kept): `edit(fields)` returns the new
/// fields, or `None` to drop the line.
fn edit_lines(path: &Path, mut edit: impl FnMut(&mut Vec<String>) -> bool) -> Result<()> {
    let text = std::fs::read_to_string(path).map_err(|e| ExpError::io(path, e))?;
    let mut out = String::with_capacity(text.len());
    for line in text.lines() {
        if line.starts_with('#') || line.trim().is_empty() {
            out.push_str(line);
            out.push('\n');
            continue;
        }
        let mut f: Vec<String> = line.split_whitespace().map(str::to_string).collect();
        if edit(&mut f) {
            out.push_str(&f.join(" "));
            out.push('\n');
        }
    }
    icd_data::formats::write_atomic(path, out.as_bytes())?;
    Ok(())
}

/// Copies `src` (one sequence) into `dst` with `fault` at `FAULT_AT_FRACTION` of its IMU span;
/// returns the fault's time: after the first IMU sample, and on the log's clock \[s\].
pub fn inject(src: &Path, dst: &Path, fault: Fault) -> Result<(f64, f64)> {
    let io = |p: &Path, e: std::io::Error| ExpError::io(p, e);
    std::fs::create_dir_all(dst).map_err(|e| io(dst, e))?;
    for e in std::fs::read_dir(src).map_err(|e| io(src, e))? {
        let p = e.map_err(|e| io(src, e))?.path();
        if p.is_file() {
            let to = dst.join(p.file_name().unwrap_or_default());
            std::fs::copy(&p, &to).map_err(|e| io(&to, e))?;
        }
    }
    let imu = icd_data::formats::uzh::read_imu(&src.join("imu.txt"))?;
    let (t0, t1) = match (imu.first(), imu.last()) {
        (Some(a), Some(b)) => (a.t_s, b.t_s),
        _ => return Err(ExpError::Input(format!("{}: no IMU", src.display()))),
    };
    let tf = t0 + FAULT_AT_FRACTION * (t1 - t0);
    let time = |f: &[String], k: usize| f.get(k).and_then(|x| x.parse::<f64>().ok());
    let imu_txt = dst.join("imu.txt");
    // UZH-FPV imu.txt: id t wx wy wz ax ay az.
    let mut spiked = false;
    match fault {
        Fault::None => {}
        Fault::GyroSpike => edit_lines(&imu_txt, |f| {
            if !spiked && time(f, 1).is_some_and(|t| t >= tf) {
                f[2] = "1e30".into();
                spiked = true;
            }
            true
        })?,
        Fault::GyroBurst => edit_lines(&imu_txt, |f| {
            if time(f, 1).is_some_and(|t| t >= tf && t < tf + 0.4) {
                let w: f64 = f[2].parse().unwrap_or(0.0);
                f[2] = format!("{:.7}", w + 500.0);
            }
            true
        })?,
        Fault::ImuGap => edit_lines(&imu_txt, |f| {
            !time(f, 1).is_some_and(|t| t >= tf && t < tf + 5.0)
        })?,
        Fault::AccSaturated => edit_lines(&imu_txt, |f| {
            if time(f, 1).is_some_and(|t| t >= tf && t < tf + 0.2) {
                f[7] = format!("{:.7}", 16.0 * 9.80665);
            }
            true
        })?,
        Fault::FramesDropped | Fault::CameraClockJump => {
            let jump = fault == Fault::CameraClockJump;
            // images.txt: id t name; features.txt: t id x y u v vx vy.
            for (file, col) in [("images.txt", 1usize), ("features.txt", 0)] {
                edit_lines(&dst.join(file), |f| {
                    let Some(t) = time(f, col) else {
                        return true;
                    };
                    if jump {
                        if t >= tf {
                            f[col] = format!("{:.6}", t + 0.05);
                        }
                        true
                    } else {
                        !(t >= tf && t < tf + 2.0)
                    }
                })?;
            }
        }
    }
    Ok((tf - t0, tf))
}

/// Mean APE of the parts of `req`'s trajectory before `a` and after `b` (clock of the log),
/// each SE(3)-aligned on its own; `None` where a part is too short or missing.
fn stretch_apes(
    inputs: &RunInputs,
    gt: &[icd_data::PoseSample],
    req: &crate::runs::RunRequest,
    (a, b): (f64, f64),
) -> (Option<f64>, Option<f64>) {
    let p = req.trajectory_path(&inputs.trajectories_dir());
    let Ok(est) = crate::evaluation::tum::read_tum(&p) else {
        return (None, None);
    };
    let part = |keep: &dyn Fn(f64) -> bool| {
        let s: Vec<_> = est.iter().copied().filter(|x| keep(x.t_s)).collect();
        crate::evaluation::ape::ape(gt, &s, &inputs.ape)
            .ok()
            .map(|r| r.stats.mean)
    };
    (part(&|t| t < a), part(&|t| t > b))
}

/// The study's modes: the baseline and the body network (calibrated σ).
fn fault_rows(inputs: &RunInputs) -> Vec<StudyRow> {
    ablation_rows(&inputs.weights, inputs.studies.body_weights.as_deref())
        .into_iter()
        .filter(|r| matches!(r.tag, "baseline" | "body-cal"))
        .collect()
}

/// Per sequence the APE before and after the gap: `[fault-free run, gap run]`.
type GapStretches = [Vec<(Option<f64>, Option<f64>)>; 2];

/// One fault's outcome per mode.
#[derive(Debug, Clone, Default)]
struct Outcome {
    /// What a strict load said (`None` = accepted).
    refused: Option<String>,
    /// Per mode: mean APE over the sequences, failures, the longest recovery from a reported
    /// fault \[s\].
    per_mode: Vec<(Option<f64>, u64, Option<f64>)>,
}

/// Injects every fault into `work`, runs the modes and adds the table and the figure.
pub fn add_fault_study(report: &mut Report, inputs: &RunInputs, work: &Path) -> Result<()> {
    let rows = fault_rows(inputs);
    let mut outcomes = Vec::new();
    let mut times = Vec::new();
    // Per mode, the mean over the sequences of the APE before and after the 5-s gap (each
    // stretch aligned alone), for the gap's run and for the fault-free run.
    let mut gap_stretches: Vec<GapStretches> = vec![Default::default(); rows.len()];
    let mut at_abs: Vec<f64> = Vec::new();
    for fault in Fault::ALL {
        let dir = work.join(fault.tag());
        let mut at = Vec::new();
        at_abs.clear();
        for seq in &inputs.sequences {
            let (rel, abs) = inject(&inputs.data.join(seq), &dir.join(seq), fault)?;
            at.push((seq.clone(), rel));
            at_abs.push(abs);
        }
        times = at;
        let refused = inputs.sequences.iter().find_map(|seq| {
            icd_data::dataset::load_sequence(&dir.join(seq))
                .err()
                .map(|e| e.to_string())
        });
        let mut fi = inputs.clone();
        fi.data = dir.clone();
        fi.trajectories = Some(dir.join("trajectories"));
        if let Some(e) = fi.estimator.as_mut() {
            e.read.drop_implausible_samples = fault.needs_repair();
        }
        let mut reqs = Vec::new();
        for row in &rows {
            for seq in &fi.sequences {
                reqs.push(blackout_request(&fi, row, seq, Protocol::NoBlackout)?);
            }
        }
        ensure(&fi, &reqs)?;
        let gt = ground_truths(&fi)?;
        let mut per_mode = Vec::new();
        for (r, row) in rows.iter().enumerate() {
            let mut apes = Vec::new();
            let (mut failures, mut recovery) = (0u64, None::<f64>);
            for (k, seq) in fi.sequences.iter().enumerate() {
                let req = blackout_request(&fi, row, seq, Protocol::NoBlackout)?;
                apes.push(mean_ape(&fi, &gt, &req)?);
                if let Some(facts) = summary_facts(&req, &fi.trajectories_dir())? {
                    failures += facts.failures;
                    recovery = match (recovery, facts.longest_recovery_s) {
                        (Some(a), Some(b)) => Some(a.max(b)),
                        (a, b) => a.or(b),
                    };
                }
                let gap = (at_abs[k], at_abs[k] + 5.0);
                match fault {
                    Fault::None => gap_stretches[r][0].push(stretch_apes(&fi, &gt[seq], &req, gap)),
                    Fault::ImuGap => {
                        gap_stretches[r][1].push(stretch_apes(&fi, &gt[seq], &req, gap))
                    }
                    _ => {}
                }
            }
            per_mode.push((avg(&apes), failures, recovery));
        }
        outcomes.push(Outcome { refused, per_mode });
    }
    report.text(&format!(
        "Each fault starts at {:.0} % of the sequence's IMU span ({}), inside the network-active first two thirds. The spike and the burst are refused by a strict load (the message is in the table); their runs read with `--drop-implausible-samples`. Every run reads the emulated feature tracks (features.txt).",
        100.0 * FAULT_AT_FRACTION,
        times
            .iter()
            .map(|(s, t)| format!("{s}: {t:.1} s"))
            .collect::<Vec<_>>()
            .join(", ")
    ));
    let t = fault_table(&rows, &outcomes, report.is_simulated())?;
    report.add_table(&t)?;
    plot_faults(report, &rows, &outcomes)?;
    report.text(&fault_findings(&rows, &outcomes));
    report.text(&gap_stretch_text(&rows, &gap_stretches));
    Ok(())
}

/// The APE before and after the 5-s gap, each stretch aligned alone, against the fault-free
/// run over the same stretches (the issue asks for both stretches).
fn gap_stretch_text(rows: &[StudyRow], s: &[GapStretches]) -> String {
    let side_mean = |v: &[(Option<f64>, Option<f64>)], after: bool| {
        let x: Vec<Option<f64>> = v.iter().map(|p| if after { p.1 } else { p.0 }).collect();
        avg(&x)
    };
    let f = |x: Option<f64>| x.map_or("—".to_string(), |v| format!("{v:.3} m"));
    let parts: Vec<String> = rows
        .iter()
        .zip(s)
        .map(|(row, [free, gap])| {
            format!(
                "{}: before the gap {} (fault-free {}), after it {} (fault-free {})",
                row.label,
                f(side_mean(gap, false)),
                f(side_mean(free, false)),
                f(side_mean(gap, true)),
                f(side_mean(free, true))
            )
        })
        .collect();
    format!(
        "The 5-s IMU gap, mean APE over the sequences of the stretch before the gap and of the one after it, each SE(3)-aligned on its own (the whole-run APE above also pays for the position the drone covered unseen by the IMU, which no estimator without it can know): {}.",
        parts.join("; ")
    )
}

fn fault_table(rows: &[StudyRow], outcomes: &[Outcome], simulated: bool) -> Result<Table> {
    let mut cols = vec![
        Column::text("fault", "Fault"),
        Column::text("strict_load", "Strict load"),
    ];
    for row in rows {
        cols.push(Column::number(
            &format!("{}_mean_ape_m", row.tag),
            &format!("{} mean APE", row.tag),
            "m",
            3,
        ));
        cols.push(Column::number(
            &format!("{}_ratio", row.tag),
            &format!("{} × fault-free", row.tag),
            "",
            2,
        ));
        cols.push(Column::number(
            &format!("{}_failures", row.tag),
            &format!("{} failures", row.tag),
            "",
            0,
        ));
        cols.push(Column::number(
            &format!("{}_recovery_s", row.tag),
            &format!("{} recovery", row.tag),
            "s",
            2,
        ));
    }
    let mut t = Table::new(
        "fault_study",
        "Sensor faults injected into the test sequences — APE, failures, recovery",
        cols,
    );
    for (fault, o) in Fault::ALL.iter().zip(outcomes) {
        let refused = match &o.refused {
            Some(e) => format!("refused: {}", e.lines().next().unwrap_or("")),
            None => "accepted".into(),
        };
        let mut cells: Vec<Cell> = vec![fault.describe().into(), refused.as_str().into()];
        for (r, (ape, failures, recovery)) in o.per_mode.iter().enumerate() {
            let base = outcomes[0].per_mode[r].0;
            cells.push((*ape).into());
            cells.push(ratio(*ape, base).into());
            cells.push((*failures as f64).into());
            cells.push((*recovery).into());
        }
        t.push_row(cells)?;
    }
    if simulated {
        t.mark_simulated();
    }
    t.note("Mean APE = mean over the three test sequences of each run's mean APE (SE(3)-aligned over the whole run); × fault-free = against the first row; failures = the estimator's failure detections over the three runs (after a 5-s IMU gap most of them are the broken window's, reset frame after frame until the re-initialization replaces it; nothing of it is written); recovery = the longest time from a fault the estimator reported (an IMU gap's end, a divergence) to the re-initialization that ended it, — when none was reported, ∞ when one was never recovered from.");
    Ok(t)
}

fn plot_faults(report: &mut Report, rows: &[StudyRow], outcomes: &[Outcome]) -> Result<()> {
    let names: Vec<String> = Fault::ALL.iter().map(|f| f.tag().to_string()).collect();
    let series: Vec<LogLineSeries> = rows
        .iter()
        .enumerate()
        .map(|(r, row)| LogLineSeries {
            name: row.label.to_string(),
            points: outcomes
                .iter()
                .enumerate()
                .map(|(k, o)| (k as f64, o.per_mode[r].0.unwrap_or(f64::NAN)))
                .collect(),
            connect: false,
            dashed: row.variant == Variant::Baseline,
            members: Vec::new(),
            no_markers: false,
            color: None,
        })
        .collect();
    let name = "fault_study.png";
    figures::plot_log_lines(
        &report.figure_path(name),
        &LogLinesFigure {
            title: "Sensor faults against mean APE",
            subtitle: Some(
                "mean over the three test sequences; each fault at 40 % of the sequence; spike and burst read with --drop-implausible-samples",
            ),
            x_desc: "fault",
            y_desc: "mean APE [m] (log scale)",
            x_categories: Some(&names),
            series: &series,
            member_names: &[],
            value_labels: false,
            shade_x: None,
            mark_x: None,
            simulated: report.is_simulated(),
        },
    )?;
    report.add_figure(
        name,
        "mean APE over the test sequences for each injected fault, one marker per mode",
    )
}

/// The goal (each short fault within 1.5 × the fault-free APE; the 5-s gap reported and
/// recovered within 3 s), from the table's numbers.
fn fault_findings(rows: &[StudyRow], outcomes: &[Outcome]) -> String {
    let mut out = Vec::new();
    for (r, row) in rows.iter().enumerate() {
        let base = outcomes[0].per_mode[r].0;
        let over: Vec<String> = Fault::ALL
            .iter()
            .zip(outcomes)
            .skip(1)
            .filter(|(f, _)| **f != Fault::ImuGap)
            .filter_map(|(f, o)| match (o.per_mode[r].0, base) {
                (Some(a), Some(b)) if a > 1.5 * b => Some(format!("{} (× {:.2})", f.tag(), a / b)),
                (None, _) => Some(format!("{} (a run failed)", f.tag())),
                _ => None,
            })
            .collect();
        let gap = outcomes
            .iter()
            .zip(Fault::ALL)
            .find(|(_, f)| *f == Fault::ImuGap)
            .map(|(o, _)| o.per_mode[r].2);
        out.push(format!(
            "{}: short faults within 1.5 × the fault-free APE: {}; the 5-s IMU gap {}.",
            row.label,
            if over.is_empty() {
                "all (goal met)".to_string()
            } else {
                format!("not {} (goal missed)", over.join(", "))
            },
            match gap {
                Some(Some(s)) if s <= 3.0 =>
                    format!("reported and recovered from in {s:.2} s (goal met)"),
                Some(Some(s)) if s.is_finite() =>
                    format!("reported, recovered from in {s:.2} s (goal of 3 s missed)"),
                _ => "not recovered from in every run (goal missed)".to_string(),
            }
        ));
    }
    format!("Computed from the table: {}", out.join(" "))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each fault edits exactly what it says, at 40 % of the IMU span (10 s of 100-Hz IMU and
    /// 10-Hz frames: the fault at t = 4 s).
    #[test]
    fn each_fault_edits_what_it_says_and_nothing_else() {
        let root = std::env::temp_dir().join(format!("exp-faults-{}", std::process::id()));
        let src = root.join("src");
        std::fs::create_dir_all(&src).unwrap();
        let mut imu = String::from(
            "# id timestamp ang_vel_x ang_vel_y ang_vel_z lin_acc_x lin_acc_y lin_acc_z\n",
        );
        for k in 0..=1000 {
            imu.push_str(&format!(
                "{k} {:.6} 0.1 0.2 0.3 0.5 0.6 9.8\n",
                k as f64 * 0.01
            ));
        }
        std::fs::write(src.join("imu.txt"), imu).unwrap();
        let (mut images, mut features) = (
            String::from("# id timestamp image_name\n"),
            String::from("# timestamp feature_id x y u v vx vy\n"),
        );
        for k in 0..100 {
            let t = k as f64 * 0.1;
            images.push_str(&format!("{k} {t:.6} sim/frame_{k}\n"));
            features.push_str(&format!("{t:.6} 7 0.1 0.2 10.0 20.0 0.0 0.0\n"));
        }
        std::fs::write(src.join("images.txt"), &images).unwrap();
        std::fs::write(src.join("features.txt"), &features).unwrap();
        let rows = |dir: &Path, file: &str| -> Vec<Vec<f64>> {
            std::fs::read_to_string(dir.join(file))
                .unwrap()
                .lines()
                .filter(|l| !l.starts_with('#'))
                .map(|l| {
                    l.split_whitespace()
                        .map(|x| x.parse().unwrap_or(f64::NAN))
                        .collect()
                })
                .collect()
        };
        let base = rows(&src, "imu.txt");
        for fault in Fault::ALL {
            let dst = root.join(fault.tag());
            let (rel, abs) = inject(&src, &dst, fault).unwrap();
            assert!((rel - 4.0).abs() < 1e-9 && (abs - 4.0).abs() < 1e-9);
            let imu = rows(&dst, "imu.txt");
            let in_span = |t: f64, len: f64| t >= 4.0 - 1e-9 && t < 4.0 + len - 1e-9;
            match fault {
                Fault::None => assert_eq!(imu, base),
                Fault::GyroSpike => {
                    let hit: Vec<_> = imu.iter().filter(|r| r[2] == 1e30).collect();
                    assert_eq!(hit.len(), 1);
                    assert!((hit[0][1] - 4.0).abs() < 1e-9);
                }
                Fault::GyroBurst => {
                    for (a, b) in imu.iter().zip(&base) {
                        let want = if in_span(b[1], 0.4) {
                            b[2] + 500.0
                        } else {
                            b[2]
                        };
                        assert!((a[2] - want).abs() < 1e-6, "{a:?}");
                    }
                }
                Fault::ImuGap => {
                    assert_eq!(imu.len(), base.len() - 500);
                    assert!(imu.iter().all(|r| !in_span(r[1], 5.0)));
                }
                Fault::AccSaturated => {
                    let stuck = imu
                        .iter()
                        .filter(|r| (r[7] - 156.90640).abs() < 1e-4)
                        .count();
                    assert_eq!(stuck, 20);
                }
                Fault::FramesDropped => {
                    let img = rows(&dst, "images.txt");
                    let feat = rows(&dst, "features.txt");
                    assert_eq!((img.len(), feat.len()), (80, 80));
                    assert!(img.iter().all(|r| !in_span(r[1], 2.0)));
                    assert!(feat.iter().all(|r| !in_span(r[0], 2.0)));
                }
                Fault::CameraClockJump => {
                    let img = rows(&dst, "images.txt");
                    let feat = rows(&dst, "features.txt");
                    for (k, (i, f)) in img.iter().zip(&feat).enumerate() {
                        let t = k as f64 * 0.1;
                        let want = if t >= 4.0 - 1e-9 { t + 0.05 } else { t };
                        assert!((i[1] - want).abs() < 1e-6 && (f[0] - want).abs() < 1e-6);
                    }
                }
            }
            if fault != Fault::FramesDropped && fault != Fault::CameraClockJump {
                let text = |d: &Path| std::fs::read_to_string(d.join("images.txt")).unwrap();
                assert_eq!(text(&dst), text(&src));
            }
        }
        let _ = std::fs::remove_dir_all(&root);
    }
}
