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
    let (set, repairs) = load_with(&data, &repair, &split, &config).unwrap();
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
