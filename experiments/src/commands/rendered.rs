//! `experiments rendered`: the paper's claim in its own regime. The test sequences are rendered
//! (icd-data's renderer: the landmark map made visible, motion blur over the exposure, DAVIS346
//! pixel noise) at several exposure times, the front-end tracks the images, and the estimator
//! runs on those tracks: track statistics beside the emulated `features.txt`, the blur sweep
//! ([`crate::studies::blur`]), frames at low and high image speed with their tracks, and the
//! full Tables II/III report at the simulator's exposure (`OUT/tables-ii-iii/`).
//!
//! Each exposure is a dataset directory under `--work` holding the test sequences: their
//! small files copied (`images.txt`, `sim.json` and `calibration.json`, which rendering
//! rewrites or reads), the rest linked to the source dataset, and the rendered `img/`. A
//! dataset is rendered again only when its render settings change (`render-request.json`) or
//! with `--rerender`; its estimator runs are then removed, since they were made on other images.
//!
//! Must not train; the estimator runs go through [`crate::runs`].

use super::Outcome;
use super::full::{FullReport, full_report};
use super::tracks::{TracksRequest, draw_tracks};
use crate::error::{ExpError, Result};
use crate::evaluation::track_stats::{STARVED_FEATURES, TrackStats, track_stats};
use crate::inputs::RunInputs;
use crate::report::runtime::Stopwatch;
use crate::report::sections::report_for;
use crate::report::tables::{Cell, Column, Table};
use crate::studies::blur::{BlurDataset, add_blur_sweep};
use icd_data::sim::render::{
    RenderConfig, read_render_config, render_sequence_images, scene_for_sequence,
};
use icd_slam::frontend::{FrontendChoice, TrackerConfig, prepare_frames};
use std::path::{Path, PathBuf};

/// The blur sweep's exposure times \[ms\] (the issue's: none, 2, 5, 10, 20).
pub const DEFAULT_EXPOSURES_MS: [f64; 5] = [0.0, 2.0, 5.0, 10.0, 20.0];

/// The sub-directory of the Tables II/III report (beside the report's own `tables/`).
pub const TABLES_REPORT: &str = "tables-ii-iii";

/// The sequence whose frames are drawn at low and high image speed.
const FRAMES_SEQUENCE: &str = "indoor_forward_9";

/// What `experiments rendered` is asked for.
#[derive(Debug, Clone)]
pub struct RenderedRequest {
    /// `data` = the source (simulated) dataset, `out` = the report directory, `weights` = the
    /// ICD-Net of Tables II/III, `studies.body_weights` = the sweep's body network; estimator
    /// settings as given (the front-end is set to the images here).
    pub inputs: RunInputs,
    /// Where the rendered datasets go.
    pub work: PathBuf,
    pub exposures_ms: Vec<f64>,
    /// Rendering threads.
    pub jobs: usize,
    pub rerender: bool,
}

/// One rendered dataset and what rendering it cost.
#[derive(Debug, Clone)]
struct Rendered {
    label: String,
    exposure_ms: f64,
    dir: PathBuf,
    /// Wall seconds the render of these images took (recorded beside them; `None` for a
    /// render made before the time was recorded), whether it was re-used, and the sub-frame
    /// instants per frame.
    render_s: Option<f64>,
    reused: bool,
    frames: usize,
    subframes_mean: f64,
}

/// Copies or links the test sequences of `source` into `dir` (module docs).
fn stage_dataset(source: &Path, dir: &Path, sequences: &[String]) -> Result<()> {
    let io = |p: &Path, e: std::io::Error| ExpError::io(p, e);
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    // Dataset-level files (normalisation statistics, split files) are linked.
    for e in std::fs::read_dir(source).map_err(|e| io(source, e))? {
        let p = e.map_err(|e| io(source, e))?.path();
        if p.is_file() {
            link(&p, &dir.join(p.file_name().unwrap_or_default()))?;
        }
    }
    for seq in sequences {
        let (from, to) = (source.join(seq), dir.join(seq));
        if !from.is_dir() {
            return Err(ExpError::Missing {
                what: format!("sequence directory {}", from.display()),
                hint: "experiments rendered renders the test sequences of --data".into(),
            });
        }
        std::fs::create_dir_all(&to).map_err(|e| io(&to, e))?;
        for e in std::fs::read_dir(&from).map_err(|e| io(&from, e))? {
            let p = e.map_err(|e| io(&from, e))?.path();
            let name = p.file_name().unwrap_or_default().to_owned();
            let target = to.join(&name);
            match name.to_str().unwrap_or_default() {
                "img" | "render.json" => {}
                "images.txt" | "sim.json" | "calibration.json" => {
                    if !target.is_file() {
                        std::fs::copy(&p, &target).map_err(|e| io(&target, e))?;
                    }
                }
                _ => link(&p, &target)?,
            }
        }
    }
    Ok(())
}

/// A symbolic link `to` → `from` (absolute), unless one exists.
fn link(from: &Path, to: &Path) -> Result<()> {
    if to.symlink_metadata().is_ok() {
        return Ok(());
    }
    let abs = std::fs::canonicalize(from).map_err(|e| ExpError::io(from, e))?;
    std::os::unix::fs::symlink(&abs, to).map_err(|e| ExpError::io(to, e))
}

/// Stages and (when needed) renders one exposure's dataset; `None` = the simulator's exposure.
/// `ideal`: no pixel noise either (exposure 0).
fn render_dataset(
    req: &RenderedRequest,
    exposure_ms: Option<f64>,
    ideal: bool,
) -> Result<Rendered> {
    let label = match (exposure_ms, ideal) {
        (_, true) => "ideal".to_string(),
        (Some(e), false) => format!("exposure-{e}ms"),
        (None, false) => "exposure-sim".to_string(),
    };
    let dir = req.work.join(&label);
    let seqs = &req.inputs.sequences;
    stage_dataset(&req.inputs.data, &dir, seqs)?;
    let mut config = RenderConfig::default();
    config.exposure.exposure_s = exposure_ms.map(|e| e * 1e-3);
    if ideal {
        config.exposure.exposure_s = Some(0.0);
        config.exposure.noise = None;
    }
    let request = serde_json::json!({ "source": std::fs::canonicalize(&req.inputs.data)
        .map_err(|e| ExpError::io(&req.inputs.data, e))?, "config": config });
    let marker = dir.join("render-request.json");
    let current = std::fs::read_to_string(&marker)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .unwrap_or_default();
    let same = current.get("source") == request.get("source")
        && current.get("config") == request.get("config");
    // The wall time of the render that made the images (recorded with them).
    let mut render_s = current.get("render_s").and_then(|x| x.as_f64());
    let mut reused = true;
    if req.rerender || !same {
        reused = false;
        let _ = std::fs::remove_dir_all(dir.join("trajectories"));
        let t = Stopwatch::start();
        for seq in seqs {
            let s = render_sequence_images(&dir.join(seq), &config, req.jobs, &|_, _| {})?;
            eprintln!(
                "rendered {label} {seq}: {} frames, {:.1} ms per frame on one core",
                s.frames, s.render_ms_per_frame
            );
        }
        render_s = Some(t.wall_s());
        let mut request = request.clone();
        request["render_s"] = serde_json::json!(render_s);
        request["jobs"] = serde_json::json!(req.jobs);
        let text = serde_json::to_string_pretty(&request)
            .map_err(|e| ExpError::Input(format!("render-request.json: {e}")))?;
        icd_data::formats::write_atomic(&marker, format!("{text}\n").as_bytes())?;
    }
    // Frames and sub-frame instants over the sequences, and the exposure the first one's
    // render resolved (the simulator's, when none was asked for).
    let (mut frames, mut subframes, mut resolved_ms) = (0usize, 0.0, None);
    for seq in seqs {
        let p = dir.join(seq).join("render.json");
        let v: serde_json::Value = std::fs::read_to_string(&p)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .ok_or_else(|| ExpError::Input(format!("{}: unreadable", p.display())))?;
        let n = v["frames"].as_u64().unwrap_or(0) as usize;
        frames += n;
        subframes += v["subframes_mean"].as_f64().unwrap_or(0.0) * n as f64;
        resolved_ms.get_or_insert(v["exposure_s"].as_f64().unwrap_or(0.0) * 1e3);
    }
    let exposure_ms = exposure_ms.or(resolved_ms).unwrap_or(0.0);
    Ok(Rendered {
        label,
        exposure_ms,
        dir,
        render_s,
        reused,
        frames,
        subframes_mean: subframes / frames.max(1) as f64,
    })
}

/// Track statistics of one sequence of a rendered dataset, from its images or its
/// `features.txt`.
fn sequence_stats(
    dir: &Path,
    seq: &str,
    choice: FrontendChoice,
    inputs: &RunInputs,
) -> Result<TrackStats> {
    let sdir = dir.join(seq);
    let mut s = icd_data::dataset::load_sequence_with(&sdir, &inputs.read)?;
    prepare_frames(&mut s, choice, &TrackerConfig::default())
        .map_err(|e| ExpError::Input(format!("{seq}: {e}")))?;
    let config = read_render_config(&sdir)?.ok_or_else(|| ExpError::Missing {
        what: format!("{}/render.json", sdir.display()),
        hint: "the sequence must be rendered first".into(),
    })?;
    let scene = scene_for_sequence(&sdir, &config)?.scene;
    let camera = s
        .camera
        .clone()
        .ok_or_else(|| ExpError::Input(format!("{seq}: no camera calibration")))?;
    track_stats(
        s.frames.as_deref().unwrap_or_default(),
        &camera,
        &s.groundtruth,
        &scene,
    )
}

/// The track-statistics table: the emulated tracks, then the images at each exposure.
/// Per exposure, the mean over the sequences of: median residual \[px\], median track length
/// \[frames\], features per frame, starved fraction.
type TrackTrend = Vec<(f64, [f64; 4])>;

fn tracks_table(
    req: &RenderedRequest,
    sim: &Rendered,
    ideal: &Rendered,
    sweep: &[Rendered],
) -> Result<(Table, TrackTrend)> {
    let mut t = Table::new(
        "track_statistics",
        "Feature tracks: emulated (features.txt) against the front-end on the rendered images",
        vec![
            Column::text("input", "Input"),
            Column::text("sequence", "Sequence"),
            Column::number("features_per_frame", "Features / frame", "", 1),
            Column::number("starved_frames_pct", "Frames < 20 features", "%", 1),
            Column::number("track_length_median", "Track length, median", "frames", 0),
            Column::number("track_length_p90", "Track length, p90", "frames", 0),
            Column::number(
                "residual_median_px",
                "Residual vs true landmark, median",
                "px",
                2,
            ),
            Column::number("residual_p90_px", "Residual, p90", "px", 2),
            Column::number(
                "residual_age1_median_px",
                "Residual 1 frame after detection, median",
                "px",
                2,
            ),
            Column::number(
                "residual_age10_median_px",
                "Residual ≥ 10 frames after, median",
                "px",
                2,
            ),
        ],
    );
    let mut medians = Vec::new();
    let push = |t: &mut Table, input: &str, seq: &str, s: &TrackStats| {
        t.push_row(vec![
            input.into(),
            seq.into(),
            s.mean_features_per_frame.into(),
            (100.0 * s.starved_fraction).into(),
            s.track_length_median.into(),
            s.track_length_p90.into(),
            s.residual_median_px.into(),
            s.residual_p90_px.into(),
            s.residual_age1_median_px.into(),
            s.residual_age10_median_px.into(),
        ])
    };
    for seq in &req.inputs.sequences {
        let s = sequence_stats(&sim.dir, seq, FrontendChoice::Tracks, &req.inputs)?;
        push(&mut t, "emulated tracks (features.txt)", seq, &s)?;
    }
    for seq in &req.inputs.sequences {
        let s = sequence_stats(&ideal.dir, seq, FrontendChoice::Images, &req.inputs)?;
        push(&mut t, "images, idealised (0 ms, no noise)", seq, &s)?;
    }
    for r in sweep {
        let mut m = [0.0; 4];
        let n = req.inputs.sequences.len() as f64;
        for seq in &req.inputs.sequences {
            let s = sequence_stats(&r.dir, seq, FrontendChoice::Images, &req.inputs)?;
            push(&mut t, &format!("images, {} ms", r.exposure_ms), seq, &s)?;
            let v = [
                s.residual_median_px,
                s.track_length_median,
                s.mean_features_per_frame,
                s.starved_fraction,
            ];
            m.iter_mut().zip(v).for_each(|(a, x)| *a += x / n);
        }
        medians.push((r.exposure_ms, m));
    }
    t.mark_simulated();
    t.note(format!("Residual = distance between a later observation of a track and the projection, at the frame's true pose, of the scene point its first observation's pixel sees (first observations left out); frames < {STARVED_FEATURES} features count as starved. The emulated tracks' landmarks lie on the same room faces as the rendered scene (the gates occlude a few)."));
    Ok((t, medians))
}

/// What the track table says as blur grows, and the no-blur residual goal, from its numbers.
fn track_trend_text(trend: &TrackTrend) -> String {
    let (Some((e0, a)), Some((e1, b))) = (trend.first(), trend.last()) else {
        return String::new();
    };
    let goal = if a[0] <= 0.5 { "met" } else { "missed" };
    let rising = trend.windows(2).all(|w| w[1].1[0] >= w[0].1[0]);
    let shrinking = trend.windows(2).all(|w| w[1].1[1] <= w[0].1[1]);
    format!(
        "Computed from the table (means over the three sequences): from {e0} ms to {e1} ms of exposure the median residual against the true landmark goes from {:.2} px to {:.2} px ({}), the median track length from {:.0} to {:.0} frames ({}), features per frame from {:.1} to {:.1}, frames below 20 features from {:.1} % to {:.1} %. Goal \"no blur: median residual ≤ 0.5 px\": {goal} ({:.2} px).",
        a[0],
        b[0],
        if rising {
            "rising at every step"
        } else {
            "not monotonic"
        },
        a[1],
        b[1],
        if shrinking {
            "shrinking at every step"
        } else {
            "not monotonic"
        },
        a[2],
        b[2],
        100.0 * a[3],
        100.0 * b[3],
        a[0]
    )
}

/// Frames of [`FRAMES_SEQUENCE`] at the lowest and highest angular speed of the camera (after
/// the first 2 s), from the ground truth.
fn slow_and_fast_frames(dir: &Path, inputs: &RunInputs) -> Result<(usize, usize)> {
    let s = icd_data::dataset::load_sequence_with(&dir.join(FRAMES_SEQUENCE), &inputs.read)?;
    let frames = s.frames.as_deref().unwrap_or_default();
    let t0 = s.groundtruth.first().map_or(0.0, |p| p.t_s);
    let speed = |t: f64| {
        let a = icd_data::interpolate_pose(&s.groundtruth, t - 0.005)?;
        let b = icd_data::interpolate_pose(&s.groundtruth, t + 0.005)?;
        Some(a.orientation.angle_to(&b.orientation) / 0.01)
    };
    let speeds: Vec<(usize, f64)> = frames
        .iter()
        .enumerate()
        .filter(|(_, f)| f.t_s > t0 + 2.0)
        .filter_map(|(k, f)| speed(f.t_s).map(|w| (k, w)))
        .collect();
    let by = |better: fn(f64, f64) -> bool| {
        speeds
            .iter()
            .copied()
            .reduce(|a, b| if better(b.1, a.1) { b } else { a })
            .map(|(k, _)| k)
    };
    match (by(|a, b| a < b), by(|a, b| a > b)) {
        (Some(slow), Some(fast)) => Ok((slow, fast)),
        _ => Err(ExpError::Input(format!(
            "{FRAMES_SEQUENCE}: no frames after its first 2 s"
        ))),
    }
}

/// `experiments rendered` (module docs).
pub fn rendered_report(req: &RenderedRequest, command: &str) -> Result<Outcome> {
    let started = Stopwatch::start();
    let sim = render_dataset(req, None, false)?;
    let ideal = render_dataset(req, Some(0.0), true)?;
    let mut sweep = Vec::new();
    for &e in &req.exposures_ms {
        sweep.push(render_dataset(req, Some(e), false)?);
    }
    // Rendering done by this invocation.
    let render_s: f64 = [&sim, &ideal]
        .into_iter()
        .chain(&sweep)
        .filter(|r| !r.reused)
        .filter_map(|r| r.render_s)
        // From +0 (an empty `sum` of f64 is −0, printed "-0 s").
        .fold(0.0, |a, b| a + b);

    // Tables II / III (the full report) at the simulator's exposure. The report's own
    // provenance is taken first: the sub-report's files would make the tree look modified.
    let mut inputs = req.inputs.clone();
    if let Some(e) = inputs.estimator.as_mut() {
        e.frontend = FrontendChoice::Images;
    }
    let mut main = inputs.clone();
    main.data = sim.dir.clone();
    main.trajectories = Some(sim.dir.join("trajectories"));
    let mut report = report_for(
        &main,
        "ICD-Net on rendered images: motion blur and the front-end",
        command,
    )?;
    let mut tables = main.clone();
    tables.out = req.inputs.out.join(TABLES_REPORT);
    let tables_started = Stopwatch::start();
    let tables_outcome = full_report(&tables, FullReport::All, command)?;
    let tables_s = tables_started.wall_s();

    report.heading("What was rendered");
    let mut rt = Table::new(
        "renders",
        "Rendered datasets (SIMULATED): the three test sequences at each exposure",
        vec![
            Column::text("dataset", "Dataset"),
            Column::number("exposure_ms", "Exposure", "ms", 0),
            Column::number("frames", "Frames", "", 0),
            Column::number("subframes_mean", "Sub-frame instants / frame", "", 1),
            Column::number("render_s", "Render wall time", "s", 1),
            Column::text("made", "Made"),
        ],
    );
    for r in [&sim, &ideal].into_iter().chain(&sweep) {
        rt.push_row(vec![
            Cell::from(format!("`{}`", r.dir.display()).as_str()),
            r.exposure_ms.into(),
            (r.frames as f64).into(),
            r.subframes_mean.into(),
            r.render_s.into(),
            if r.reused { "re-used" } else { "now" }.into(),
        ])?;
    }
    rt.mark_simulated();
    rt.note("Render wall time: of the render that made the images (recorded in the dataset's render-request.json; re-used when the settings are unchanged), 3 sequences, all cores of the machine. Every frame: the landmark map's hangar with racing gates, 1/f textures, the DAVIS346 346×260 equidistant camera at 30 Hz, 2×2 rays per pixel, the DAVIS346's shot and read noise; sub-frame instants ≤ 0.5 px of image motion apart, one sub-pixel ray each (icd-data/src/sim/render/).");
    report.add_table(&rt)?;

    report.heading("Feature tracks");
    let stats_started = Stopwatch::start();
    let (tt, trend) = tracks_table(req, &sim, &ideal, &sweep)?;
    report.add_table(&tt)?;
    report.text(&track_trend_text(&trend));
    report.text("How to read the residuals: one frame after detection they measure the renderer's geometry, the lens model and the tracker's sub-pixel accuracy together; ten and more frames after it they add the drift of frame-to-frame KLT (VINS-Fusion tracks each point from the previous frame, not from where it was detected), which is what lifts the median over all observations. The emulated tracks' residual is their configured 0.5-px Gaussian noise on both observations compared.");
    let stats_s = stats_started.wall_s();

    report.heading("Frames at low and high image speed");
    if let (Some(first), Some(last)) = (sweep.first(), sweep.last()) {
        let (slow, fast) = slow_and_fast_frames(&first.dir, &main)?;
        for (r, which) in [(first, "sharpest"), (last, "most blurred")] {
            for (k, speed) in [(slow, "slow"), (fast, "fast")] {
                let name = format!("frame_{speed}_{}ms.png", r.exposure_ms);
                draw_tracks(&TracksRequest {
                    data: &r.dir,
                    sequence: FRAMES_SEQUENCE,
                    frame: Some(k),
                    frontend: FrontendChoice::Images,
                    tracker: TrackerConfig::default(),
                    read: main.read,
                    out: &report.figure_path(&name),
                })?;
                report.add_figure(
                    &name,
                    &format!(
                        "{FRAMES_SEQUENCE} frame {k} ({speed}est camera rotation after the first 2 s), exposure {} ms ({which}), with the front-end's tracks",
                        r.exposure_ms
                    ),
                )?;
            }
        }
    }

    report.heading("Blur sweep");
    let sweep_started = Stopwatch::start();
    let datasets: Vec<BlurDataset> = sweep
        .iter()
        .map(|r| BlurDataset {
            exposure_ms: r.exposure_ms,
            dir: r.dir.clone(),
        })
        .collect();
    add_blur_sweep(&mut report, &main, &datasets)?;
    report.text("What the sweep can and cannot say: the renderer holds the well fill fixed at every exposure (as if the light scaled with the exposure), so the sweep isolates motion blur; a real camera in a given light trades blur against noise (a shorter exposure collects fewer electrons, and auto-gain amplifies the read noise). The blur of a frame is the image motion over its exposure, and both frames of a KLT pair are blurred alike along similar motion, which the 21 × 21 window over the image pyramid tolerates. Regimes this sweep does not reach: exposures beyond the frame interval (33 ms at 30 Hz), rolling shutter, dim scenes, texture-poor walls at close range.");
    let sweep_s = sweep_started.wall_s();

    report.heading("Tables II and III on the rendered images");
    report.text(&format!(
        "The full report at the simulator's exposure ({} ms, `{}`), every estimator run tracking the images, its ICD-Net column the network of `--weights`: [{TABLES_REPORT}/README.md]({TABLES_REPORT}/README.md).",
        sim.exposure_ms, sim.label
    ));
    report.heading("Runtime");
    report.text(&format!(
        "This invocation: {:.0} s wall ({render_s:.0} s rendering, {tables_s:.0} s the Tables II/III report, {stats_s:.0} s track statistics, {sweep_s:.0} s the blur sweep's runs and figures). Rendering and runs are re-used when their settings are unchanged; with everything made afresh on the 2-core machine it is the sum of the render times in the first table plus the runs.",
        started.wall_s()
    ));
    let readme = report.write()?;
    let mut missing = tables_outcome.missing;
    missing.extend(report.missing().iter().cloned());
    Ok(Outcome { readme, missing })
}
