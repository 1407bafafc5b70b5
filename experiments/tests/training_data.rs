//! Weights that record their training data (content fingerprints in the export) are refused
//! on a dataset whose sequences differ, unless `--allow-other-data`; older exports are stated
//! as unchecked (`experiments::locate::check_training_data`).

use experiments::inputs::RunInputs;
use experiments::locate::check_training_data;
use std::path::Path;

fn write(p: &Path, text: &str) {
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, text).unwrap();
}

#[test]
fn other_training_data_is_refused_unless_allowed() {
    let dir = std::env::temp_dir().join(format!("exp-training-data-{}", std::process::id()));
    let (data, run) = (dir.join("data"), dir.join("run"));
    write(&data.join("indoor_forward_3/sim.json"), "{\"seed\": 1}");
    write(&data.join("indoor_forward_6/sim.json"), "{\"seed\": 1}");
    let trained = icd_data::fingerprint::fingerprints([
        ("indoor_forward_3", data.join("indoor_forward_3").as_path()),
        ("indoor_forward_6", data.join("indoor_forward_6").as_path()),
    ])
    .unwrap();
    let meta = serde_json::json!({ "profile": "body", "training_data": trained });
    write(&run.join("export/metadata.json"), &meta.to_string());
    let mut inputs = RunInputs::new(&data, &run, &dir.join("out"));

    // The same data: checked and stated.
    let ok = check_training_data(&run, &inputs).unwrap();
    assert!(ok.contains("match"), "{ok}");
    assert!(ok.contains("on the 2 evaluated sequence(s)"), "{ok}");

    // Other simulator settings for one sequence: refused, naming it and the way out.
    write(&data.join("indoor_forward_6/sim.json"), "{\"seed\": 2}");
    let e = check_training_data(&run, &inputs).unwrap_err().to_string();
    assert!(e.contains("trained on other data"), "{e}");
    assert!(
        e.contains("indoor_forward_6") && !e.contains("indoor_forward_3,"),
        "{e}"
    );
    assert!(e.contains("--allow-other-data"), "{e}");
    assert!(e.contains("metadata.json"), "{e}");

    // Allowed: evaluated, and the report says so.
    inputs.allow_other_data = true;
    let s = check_training_data(&run, &inputs).unwrap();
    assert!(
        s.contains("differ from") && s.contains("indoor_forward_6"),
        "{s}"
    );

    // An older export without the record: stated as not checked.
    write(
        &run.join("export/metadata.json"),
        "{\"profile\": \"paper\"}",
    );
    let s = check_training_data(&run, &inputs).unwrap();
    assert!(s.contains("not recorded"), "{s}");
    std::fs::remove_dir_all(&dir).unwrap();
}
