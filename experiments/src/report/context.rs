//! What a report says about its inputs: the dataset (simulated or real, trajectory source,
//! seed, simulator parameters from each sequence's `sim.json`), the weights (run id, training
//! config, export metadata), and the commands that regenerate everything from a fresh clone.
//! Copies of those input descriptions are written into the report (`inputs/`), so the report
//! stays self-describing when the dataset and run directories are gone.

use crate::error::{ExpError, Result};
use crate::report::tables::{Column, Table};
use icd_data::formats::write_atomic;
use std::path::{Path, PathBuf};

/// The dataset as far as the report needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetInfo {
    pub simulated: bool,
    /// `"builtin_lap"` / `"ground_truth_spline"` from `sim.json` (`None` for real data).
    pub trajectory_kind: Option<String>,
    /// The ground-truth directory a spline dataset was fitted to (parent of the per-sequence
    /// files recorded in `sim.json`).
    pub trajectory_source: Option<PathBuf>,
    pub seed: Option<u64>,
    /// `config` object of the first evaluated sequence's `sim.json`.
    pub config: Option<serde_json::Value>,
    /// `parameter_sources` of the same file.
    pub sources: Option<serde_json::Value>,
    pub ideal: Option<bool>,
    pub degradation: Option<f64>,
}

fn read_json(p: &Path) -> Result<serde_json::Value> {
    let text = std::fs::read_to_string(p).map_err(|e| ExpError::io(p, e))?;
    serde_json::from_str(&text)
        .map_err(|e| ExpError::parse(p, e.line(), format!("not valid JSON: {e}")))
}

/// Reads `DATA/<seq>/sim.json` of the evaluated sequences and copies them to
/// `OUT/inputs/sim/<seq>.sim.json`. Sequences must agree on seed and trajectory kind.
pub fn dataset_info(data: &Path, sequences: &[String], out: &Path) -> Result<DatasetInfo> {
    let mut info = DatasetInfo {
        simulated: false,
        trajectory_kind: None,
        trajectory_source: None,
        seed: None,
        config: None,
        sources: None,
        ideal: None,
        degradation: None,
    };
    for seq in sequences {
        let p = data.join(seq).join("sim.json");
        if !p.is_file() {
            continue;
        }
        let v = read_json(&p)?;
        if v.get("simulated") == Some(&serde_json::Value::Bool(false)) {
            continue;
        }
        info.simulated = true;
        let kind = v["trajectory"]["kind"].as_str().map(str::to_string);
        let seed = v["seed"].as_u64();
        if info.config.is_some() && (kind != info.trajectory_kind || seed != info.seed) {
            return Err(ExpError::File {
                path: p,
                message: format!(
                    "trajectory kind {kind:?} / seed {seed:?} differ from the other sequences' {:?} / {:?}: one report needs one dataset",
                    info.trajectory_kind, info.seed
                ),
            });
        }
        if info.config.is_none() {
            info.trajectory_kind = kind;
            info.seed = seed;
            info.config = v.get("config").cloned();
            info.sources = v.get("parameter_sources").cloned();
            info.ideal = v["ideal"].as_bool();
            info.degradation = v["config"]["degradation_applied"].as_f64();
            info.trajectory_source = v["trajectory"]["file"]
                .as_str()
                .and_then(|f| Path::new(f).parent()?.parent().map(Path::to_path_buf));
        }
        let text = std::fs::read(&p).map_err(|e| ExpError::io(&p, e))?;
        write_atomic(
            &out.join("inputs/sim").join(format!("{seq}.sim.json")),
            &text,
        )?;
    }
    Ok(info)
}

impl DatasetInfo {
    /// One paragraph: what is real and what is simulated.
    pub fn describe(&self, data: &Path) -> String {
        if !self.simulated {
            return format!("Real recordings from `{}` (no `sim.json`).", data.display());
        }
        let what = match self.trajectory_kind.as_deref() {
            Some("builtin_lap") => "**Simulated sensor data on simulated trajectories**: the trajectories are the \
                simulator's built-in racing laps (differential flatness; the 16 UZH-FPV sequence names and durations, \
                speed/acceleration envelope of the real indoor flights), and IMU and camera feature tracks are simulated \
                along them. Nothing in this report comes from a real recording."
                .to_string(),
            Some("ground_truth_spline") => format!(
                "**Real trajectories, simulated sensors**: the trajectories are the real UZH-FPV ground truth{}, fitted \
                 with C² position and SO(3) cumulative B-splines; the IMU samples and camera feature tracks are \
                 simulated along them. Motion is real, every sensor reading is simulated.",
                self.trajectory_source
                    .as_ref()
                    .map(|p| format!(" (`{}`)", shorten_shared(p).display()))
                    .unwrap_or_default()
            ),
            other => format!("Simulated data (trajectory kind {other:?})."),
        };
        format!(
            "{what} Dataset `{}`, simulator seed {}{}{}; the simulator parameters of the evaluated sequences are \
             copied to [`inputs/sim/`](inputs/sim/) and summarised below.",
            data.display(),
            self.seed.map_or("unknown".into(), |s| s.to_string()),
            if self.ideal == Some(true) {
                ", ideal (noise-free) sensors"
            } else {
                ""
            },
            match self.degradation {
                Some(d) if d != 1.0 => format!(", sensor degradation scaled by {d}"),
                _ => String::new(),
            }
        )
    }

    /// The main simulator parameters with their documented sources (`sim.json`
    /// `parameter_sources`), as a table.
    pub fn parameter_table(&self) -> Result<Option<Table>> {
        let Some(c) = &self.config else {
            return Ok(None);
        };
        let mut t = Table::new(
            "simulator",
            "Simulator parameters (from sim.json)",
            vec![
                Column::text("parameter", "Parameter"),
                Column::text("value", "Value"),
                Column::text("source", "Source"),
            ],
        );
        let rows: [(&str, &str, &str); 17] = [
            ("IMU rate [Hz]", "/imu/rate_hz", "imu.rate_hz"),
            (
                "accel. noise density [m/s²/√Hz]",
                "/imu/accel_noise_density_m_s2_sqrt_hz",
                "imu.accel_noise_density_m_s2_sqrt_hz",
            ),
            (
                "accel. random walk [m/s³/√Hz]",
                "/imu/accel_random_walk_m_s3_sqrt_hz",
                "imu.accel_random_walk_m_s3_sqrt_hz",
            ),
            (
                "gyro noise density [rad/s/√Hz]",
                "/imu/gyro_noise_density_rad_s_sqrt_hz",
                "imu.gyro_noise_density_rad_s_sqrt_hz",
            ),
            (
                "gyro random walk [rad/s²/√Hz]",
                "/imu/gyro_random_walk_rad_s2_sqrt_hz",
                "imu.gyro_random_walk_rad_s2_sqrt_hz",
            ),
            (
                "accel. turn-on bias σ [m/s²]",
                "/imu/accel_turn_on_bias_sigma_m_s2",
                "imu.accel_turn_on_bias_sigma_m_s2",
            ),
            (
                "gyro turn-on bias σ [rad/s]",
                "/imu/gyro_turn_on_bias_sigma_rad_s",
                "imu.gyro_turn_on_bias_sigma_rad_s",
            ),
            (
                "scale-factor σ (accel.)",
                "/imu/accel_scale_sigma",
                "imu.accel_scale_sigma / gyro_scale_sigma",
            ),
            (
                "misalignment σ (accel.) [rad]",
                "/imu/accel_misalignment_sigma",
                "imu.accel_misalignment_sigma / gyro_misalignment_sigma",
            ),
            (
                "rotor vibration at hover, accel. [m/s²]",
                "/imu/vibration/accel_amplitude_hover_m_s2",
                "imu.vibration.accel_amplitude_hover_m_s2",
            ),
            ("camera rate [Hz]", "/camera/rate_hz", "camera.rate_hz"),
            (
                "pixel noise [px]",
                "/camera/pixel_noise_px",
                "camera.pixel_noise_px",
            ),
            (
                "max. features per frame",
                "/camera/max_features",
                "camera.max_features",
            ),
            (
                "track loss per frame",
                "/camera/track_loss_per_frame",
                "camera.track_loss_per_frame",
            ),
            (
                "outlier rate",
                "/camera/outlier_rate",
                "camera.outlier_rate",
            ),
            (
                "camera–IMU time offset [s]",
                "/camera/time_offset_s",
                "camera.time_offset_s",
            ),
            (
                "ground-truth rate [Hz]",
                "/groundtruth/rate_hz",
                "groundtruth.rate_hz",
            ),
        ];
        for (label, pointer, source_key) in rows {
            let Some(v) = c.pointer(pointer) else {
                continue;
            };
            let source = self
                .sources
                .as_ref()
                .and_then(|s| s.get(source_key))
                .map(|s| match s.as_str() {
                    Some(text) => text.to_string(),
                    None => s.to_string(),
                })
                .unwrap_or_default();
            t.push_row(vec![
                label.into(),
                v.to_string().as_str().into(),
                source.replace('\n', " ").as_str().into(),
            ])?;
        }
        t.note("The full parameter set, with every source, is in each sequence's sim.json (copied to inputs/sim/).");
        Ok(Some(t))
    }
}

/// A path under a `shared/` directory shown as `../shared/...`, the location of the shared
/// data beside a checkout (icd-data's convention), so the commands work from a fresh clone.
pub fn shorten_shared(p: &Path) -> PathBuf {
    let comps: Vec<_> = p.components().collect();
    match comps.iter().rposition(|c| c.as_os_str() == "shared") {
        Some(i) if p.is_absolute() => {
            let mut out = PathBuf::from("..");
            for c in &comps[i..] {
                out.push(c);
            }
            out
        }
        _ => p.to_path_buf(),
    }
}

/// The training run as far as the report needs it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WeightsInfo {
    /// Directory name of the run (its id).
    pub run_id: String,
    pub profile: Option<String>,
    pub seed: Option<u64>,
    pub epochs_trained: Option<u64>,
    pub selected_epoch: Option<u64>,
    pub git_revision: Option<String>,
    pub num_params: Option<u64>,
    pub dataset: Option<String>,
    /// `config.toml` of the run.
    pub config_toml: Option<String>,
    /// Test-window MAE per axis printed by icd-train (`summary.json`).
    pub test_mae_m: Option<[f64; 3]>,
    pub test_zero_mae_m: Option<[f64; 3]>,
    /// The split file the run was trained with (`data_source.json`), if not the paper's.
    pub split: Option<String>,
    /// Where its files were copied, relative to the report (`inputs/weights`).
    pub copied_to: String,
}

/// The export's formulation (`paper` when absent: older exports), from
/// `RUN/export/metadata.json`; `None` when unreadable.
pub fn export_formulation(weights: &Path) -> Option<String> {
    let m = crate::locate::export_metadata_json(weights)?;
    Some(
        m["model"]["formulation"]
            .as_str()
            .unwrap_or("paper")
            .to_string(),
    )
}

/// The export's profile and whether it applies its variance calibration (the σ the
/// estimator gets by default), from `RUN/export/metadata.json`; `(None, false)` when unreadable.
pub fn export_profile(weights: &Path) -> (Option<String>, bool) {
    let Some(m) = crate::locate::export_metadata_json(weights) else {
        return (None, false);
    };
    (
        m["profile"].as_str().map(str::to_string),
        m["variance_calibration"]["applied"]
            .as_bool()
            .unwrap_or(false),
    )
}

/// Reads the run's `config.toml`, `export/metadata.json`, `summary.json` and
/// `data_source.json` (whichever exist) and copies them to `OUT/inputs/weights/`.
pub fn weights_info(weights: &Path, out: &Path) -> Result<WeightsInfo> {
    weights_info_into(weights, out, "inputs/weights")
}

/// [`weights_info`], copying into `OUT/<subdir>/` (a second network: `inputs/body-weights`).
pub fn weights_info_into(weights: &Path, out: &Path, subdir: &str) -> Result<WeightsInfo> {
    let mut info = WeightsInfo {
        run_id: weights
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| weights.display().to_string()),
        copied_to: subdir.to_string(),
        ..Default::default()
    };
    let copy = |from: &Path, name: &str| -> Result<Option<Vec<u8>>> {
        if !from.is_file() {
            return Ok(None);
        }
        let bytes = std::fs::read(from).map_err(|e| ExpError::io(from, e))?;
        write_atomic(&out.join(subdir).join(name), &bytes)?;
        Ok(Some(bytes))
    };
    if let Some(b) = copy(&weights.join("config.toml"), "config.toml")? {
        info.config_toml = Some(String::from_utf8_lossy(&b).into_owned());
    }
    let source = weights.join("data_source.json");
    if copy(&source, "data_source.json")?.is_some() {
        info.split = read_json(&source)?["split"]
            .as_str()
            .map(|p| shorten_shared(Path::new(p)).display().to_string());
    }
    let meta = weights.join("export/metadata.json");
    if copy(&meta, "metadata.json")?.is_some() {
        let m = read_json(&meta)?;
        info.profile = m["profile"].as_str().map(str::to_string);
        info.seed = m["seed"].as_u64();
        info.epochs_trained = m["epochs_trained"].as_u64();
        info.selected_epoch = m["selected_epoch"].as_u64();
        info.git_revision = m["git_revision"].as_str().map(str::to_string);
        info.num_params = m["num_params"].as_u64();
        info.dataset = m["dataset"].as_str().map(str::to_string);
    }
    let summary = weights.join("summary.json");
    if copy(&summary, "summary.json")?.is_some() {
        let s = read_json(&summary)?;
        let arr = |v: &serde_json::Value| -> Option<[f64; 3]> {
            Some([
                v.get(0)?.as_f64()?,
                v.get(1)?.as_f64()?,
                v.get(2)?.as_f64()?,
            ])
        };
        info.test_mae_m = arr(&s["test"]["mae_m"]);
        info.test_zero_mae_m = arr(&s["test"]["zero_mae_m"]);
    }
    Ok(info)
}

impl WeightsInfo {
    /// A markdown paragraph.
    pub fn describe(&self, weights: &Path) -> String {
        let mut s = format!(
            "Run `{}` (`{}`): profile `{}`, seed {}, {} epochs trained, weights of epoch {} exported (lowest validation loss), {} parameters, trained at git revision {}.",
            self.run_id,
            weights.display(),
            self.profile.as_deref().unwrap_or("unknown"),
            self.seed.map_or("unknown".into(), |v| v.to_string()),
            self.epochs_trained
                .map_or("unknown".into(), |v| v.to_string()),
            self.selected_epoch
                .map_or("unknown".into(), |v| v.to_string()),
            self.num_params.map_or("unknown".into(), |v| v.to_string()),
            self.git_revision
                .as_deref()
                .map_or("unknown (not recorded)".into(), |g| format!("`{g}`")),
        );
        if let Some(d) = &self.dataset {
            s.push_str(&format!(" Training data: {d}."));
        }
        if let (Some(m), Some(z)) = (self.test_mae_m, self.test_zero_mae_m) {
            s.push_str(&format!(
                " icd-train's own test-window check: per-window displacement MAE x/y/z {:.2} / {:.2} / {:.2} m against {:.2} / {:.2} / {:.2} m for predicting zero.",
                m[0], m[1], m[2], z[0], z[1], z[2]
            ));
        }
        if let Some(sp) = &self.split {
            s.push_str(&format!(" Split file: `{sp}`."));
        }
        s.push_str(&format!(
            " Training config, export metadata and training summary are copied to [`{0}/`]({0}/).",
            self.copied_to
        ));
        s
    }
}

/// The shell commands that regenerate the report from a fresh clone: simulate the dataset,
/// train the weights, run `experiments all` (the command line that made this report, with
/// `cargo run`).
pub fn regeneration_commands(
    data: &Path,
    trainings: &[(&Path, &WeightsInfo)],
    ds: &DatasetInfo,
    experiments_args: &str,
) -> String {
    let mut cmds = Vec::new();
    if ds.simulated {
        let mut c = format!(
            "cargo run --release -p icd-data -- synth --out {}",
            data.display()
        );
        if ds.trajectory_kind.as_deref() == Some("ground_truth_spline")
            && let Some(src) = &ds.trajectory_source
        {
            c.push_str(&format!(
                " --trajectories {}",
                shorten_shared(src).display()
            ));
        }
        if let Some(seed) = ds.seed {
            c.push_str(&format!(" --seed {seed}"));
        }
        if ds.ideal == Some(true) {
            c.push_str(" --ideal");
        }
        if let Some(d) = ds.degradation.filter(|d| *d != 1.0) {
            c.push_str(&format!(" --degradation {d}"));
        }
        cmds.push(c);
    }
    for (weights, w) in trainings {
        cmds.push(format!(
            "cargo run --release -p icd-train -- --data {} --out {} --profile {} --seed {}{}",
            data.display(),
            weights.display(),
            w.profile.as_deref().unwrap_or("paper"),
            w.seed.unwrap_or(0),
            w.split
                .as_ref()
                .map(|s| format!(" --split {s}"))
                .unwrap_or_default()
        ));
    }
    cmds.push(format!(
        "cargo run --release -p experiments -- {experiments_args}"
    ));
    format!("```sh\n{}\n```", cmds.join("\n"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shared_paths_are_shown_beside_the_checkout() {
        assert_eq!(
            shorten_shared(Path::new("/work/shared/data/uzh-fpv-gt")),
            Path::new("../shared/data/uzh-fpv-gt")
        );
        assert_eq!(shorten_shared(Path::new("gt/dir")), Path::new("gt/dir"));
    }

    #[test]
    fn commands_follow_the_dataset_kind() {
        let ds = DatasetInfo {
            simulated: true,
            trajectory_kind: Some("ground_truth_spline".into()),
            trajectory_source: Some("/x/shared/data/uzh-fpv-gt".into()),
            seed: Some(1),
            config: None,
            sources: None,
            ideal: Some(false),
            degradation: Some(1.0),
        };
        let w = WeightsInfo {
            profile: Some("paper".into()),
            seed: Some(0),
            ..Default::default()
        };
        let body = WeightsInfo {
            profile: Some("body".into()),
            seed: Some(0),
            split: Some("icd-data/splits/uzh-fpv-leakage-free.toml".into()),
            ..Default::default()
        };
        let c = regeneration_commands(
            Path::new("datasets/u"),
            &[(Path::new("runs/r"), &w), (Path::new("runs/b"), &body)],
            &ds,
            "all --data datasets/u --weights runs/r --out reports/u",
        );
        assert_eq!(
            c,
            "```sh\ncargo run --release -p icd-data -- synth --out datasets/u --trajectories ../shared/data/uzh-fpv-gt --seed 1\n\
             cargo run --release -p icd-train -- --data datasets/u --out runs/r --profile paper --seed 0\n\
             cargo run --release -p icd-train -- --data datasets/u --out runs/b --profile body --seed 0 --split icd-data/splits/uzh-fpv-leakage-free.toml\n\
             cargo run --release -p experiments -- all --data datasets/u --weights runs/r --out reports/u\n```"
        );
    }
}
