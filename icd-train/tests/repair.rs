//! Damaged real logs: a repeated IMU timestamp stops `icd-train` (file and line named, the
//! opt-in repair suggested) unless `--drop-nonincreasing-samples` is given, and then the run's
//! `data_source.json` lists the repair with its line.

mod common;

use common::{smoke_command, two_sequence_dataset};
use icd_data::dataset::ReadOptions;
use icd_train::config::{Profile, TrainConfig};
use icd_train::dataset::{SplitChoice, load_with};

fn tmp(name: &str) -> std::path::PathBuf {
    common::tmp("repair", name)
}

/// Writes line `n` (1-based) of `path` twice, as `horizontal_path_13/imu.txt` of
/// ansfl-quadrotor has it.
fn repeat_line(path: &std::path::Path, n: usize) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines.insert(n, lines[n - 1]);
    std::fs::write(path, lines.join("\n") + "\n").unwrap();
}

#[test]
fn a_repeated_imu_sample_is_an_error_or_a_listed_repair() {
    let data = tmp("data");
    two_sequence_dataset(&data);
    let imu = data.join("indoor_forward_10/imu.txt");
    repeat_line(&imu, 500);
    let split = SplitChoice::TestSequences(vec!["indoor_forward_9".into()]);
    let config = TrainConfig::profile(Profile::Smoke, 0);

    let Err(err) = load_with(&data, &ReadOptions::default(), &split, &config) else {
        panic!("strict load must fail");
    };
    let shown = err.to_string();
    assert!(
        shown.contains("indoor_forward_10/imu.txt:501")
            && shown.contains("drop-nonincreasing-samples"),
        "{shown}"
    );
    let repair = ReadOptions {
        drop_nonincreasing_samples: true,
        ..ReadOptions::default()
    };
    let (set, findings) = load_with(&data, &repair, &split, &config).unwrap();
    let repairs = findings.repairs;
    assert!(!set.train.is_empty());
    assert_eq!(repairs.len(), 1, "{repairs:?}");
    assert!(repairs[0].file.ends_with("indoor_forward_10/imu.txt") && repairs[0].line == Some(501));

    // The binary: strict fails before training with the same message, no run directory.
    let run = tmp("run");
    let out = smoke_command(&data, &run).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("imu.txt:501"),
        "{stderr}"
    );
    assert!(!run.exists());

    // With the repair: data_source.json (written once the data has loaded, before training)
    // records the option and the repair. The training itself is not this test's business, so
    // the child is stopped as soon as the file is there.
    let mut child = smoke_command(&data, &run)
        .arg("--drop-nonincreasing-samples")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let source = run.join("data_source.json");
    let t0 = std::time::Instant::now();
    while !source.is_file() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("icd-train exited ({status}) without writing data_source.json");
        }
        assert!(
            t0.elapsed().as_secs() < 300,
            "no data_source.json after 300 s"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let _ = child.kill();
    let _ = child.wait();
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&source).unwrap()).unwrap();
    assert_eq!(v["read_options"]["drop_nonincreasing_samples"], true, "{v}");
    let listed = v["repairs"].as_array().unwrap();
    assert_eq!(listed.len(), 1, "{v}");
    assert_eq!(listed[0]["line"], 501);
    assert_eq!(listed[0]["kind"], "dropped_sample");
    assert!(
        listed[0]["file"]
            .as_str()
            .unwrap()
            .ends_with("indoor_forward_10/imu.txt")
    );
    let _ = std::fs::remove_dir_all(&data);
    let _ = std::fs::remove_dir_all(&run);
}

/// Replaces the gyroscope x of line `n` (1-based) of a UZH-FPV `imu.txt` with `value`.
fn corrupt_gyro(path: &std::path::Path, n: usize, value: &str) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let mut f: Vec<String> = lines[n - 1]
        .split_whitespace()
        .map(str::to_string)
        .collect();
    f[2] = value.to_string();
    lines[n - 1] = f.join(" ");
    std::fs::write(path, lines.join("\n") + "\n").unwrap();
}

/// One gyroscope sample of 1e30 rad/s (a bit flip) in a training sequence: the strict load
/// refuses it with file:line and the repair flag; with `--drop-implausible-samples` it is
/// dropped, listed, and no channel's normalisation statistics move by more than 0.1 % of that
/// channel's standard deviation from the clean data's (one of ~20 000 samples replaced by its
/// neighbours' interpolation). A gap in the IMU log is a warning, not an error.
#[test]
fn a_corrupted_sample_is_refused_or_dropped_and_leaves_the_statistics_alone() {
    let data = tmp("bitflip");
    two_sequence_dataset(&data);
    let split = SplitChoice::TestSequences(vec!["indoor_forward_9".into()]);
    let config = TrainConfig::profile(Profile::Smoke, 0);
    let (clean, found) = load_with(&data, &ReadOptions::default(), &split, &config).unwrap();
    assert!(found.gap_warnings.is_empty(), "{:?}", found.gap_warnings);

    let imu = data.join("indoor_forward_10/imu.txt");
    corrupt_gyro(&imu, 1200, "1e30");
    let Err(err) = load_with(&data, &ReadOptions::default(), &split, &config) else {
        panic!("strict load must refuse the corrupted sample");
    };
    let shown = err.to_string();
    assert!(
        shown.contains("indoor_forward_10/imu.txt:1200")
            && shown.contains("--drop-implausible-samples"),
        "{shown}"
    );
    let repair = ReadOptions {
        drop_implausible_samples: true,
        ..ReadOptions::default()
    };
    let (repaired, found) = load_with(&data, &repair, &split, &config).unwrap();
    assert_eq!(found.repairs.len(), 1, "{:?}", found.repairs);
    assert_eq!(found.repairs[0].line, Some(1200));
    let (a, b) = (&clean.normalization, &repaired.normalization);
    for c in 0..a.mean.len() {
        let moved = (a.mean[c] - b.mean[c])
            .abs()
            .max((a.std[c] - b.std[c]).abs());
        assert!(
            moved <= 1e-3 * a.std[c],
            "channel {c}: mean {} → {}, std {} → {}",
            a.mean[c],
            b.mean[c],
            a.std[c],
            b.std[c]
        );
    }

    // Windows built around the reader (a corrupted value straight into the statistics) are
    // refused by the statistics themselves, naming the channel.
    let mut w = icd_data::windows::ImuWindow {
        sequence: "synthetic".into(),
        t_start_s: 0.0,
        t_end_s: 1.0,
        samples: 4,
        imu: vec![0.1; 6 * 4],
        displacement_m: [0.0; 3],
        velocities_m_s: vec![0.0; 6],
        start_orientation: [0.0, 0.0, 0.0, 1.0],
        end_orientation: [0.0, 0.0, 0.0, 1.0],
        displacement_body_m: [0.0; 3],
    };
    w.imu[3 * 4] = 1e30;
    let e = icd_data::windows::NormalizationStats::compute(&[w])
        .unwrap_err()
        .to_string();
    assert!(e.contains("gyro_x") && e.contains("full scale"), "{e}");
    let _ = std::fs::remove_dir_all(&data);
}
