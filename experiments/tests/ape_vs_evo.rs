//! Agreement with the real `evo_ape` (evo 1.38.1): every run recorded in
//! `tests/fixtures/ape/expected.json` (made by `make_expected.py`, see the README there) is
//! recomputed from the committed TUM files and compared: the association (which estimate
//! stamps were kept, in order), every per-pose error, every statistic and the Umeyama
//! similarity, all to 1e-9. No Python at test time.

use experiments::ape::{Alignment, ApeOptions, ape};
use experiments::tum::read_tum;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ape")
}

fn options_from_args(args: &[Value]) -> ApeOptions {
    let mut o = ApeOptions::default();
    let (mut align, mut scale) = (false, false);
    let mut it = args.iter().map(|a| a.as_str().unwrap());
    while let Some(a) = it.next() {
        match a {
            "-a" => align = true,
            "-s" => scale = true,
            "--t_offset" => o.offset_s = it.next().unwrap().parse().unwrap(),
            "--t_max_diff" => o.max_diff_s = it.next().unwrap().parse().unwrap(),
            "--n_to_align" => o.n_to_align = Some(it.next().unwrap().parse().unwrap()),
            other => panic!("fixture uses an option this test does not map: {other}"),
        }
    }
    o.alignment = Alignment::from_flags(align, scale);
    o
}

fn close(a: f64, b: f64, what: &str) {
    // 1e-9 absolute for metre-sized values, relative for the larger sse.
    assert!(
        (a - b).abs() <= 1e-9 * b.abs().max(1.0),
        "{what}: ours {a:.17e} vs evo {b:.17e} (diff {:.3e})",
        a - b
    );
}

#[test]
fn ape_agrees_with_evo_on_every_fixture_run() {
    let dir = fixtures();
    let expected: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("expected.json")).unwrap()).unwrap();
    assert_eq!(expected["evo_version"], "1.38.1");
    let runs = expected["runs"].as_array().unwrap();
    assert!(runs.len() >= 19);
    let mut worst: f64 = 0.0;
    for run in runs {
        let id = run["id"].as_str().unwrap();
        let reference = read_tum(&dir.join(run["ref"].as_str().unwrap())).unwrap();
        let estimate = read_tum(&dir.join(run["est"].as_str().unwrap())).unwrap();
        let opts = options_from_args(run["args"].as_array().unwrap());
        let res = ape(&reference, &estimate, &opts).unwrap_or_else(|e| panic!("{id}: {e}"));

        assert_eq!(res.title(), run["title"].as_str().unwrap(), "{id}: title");
        // evo logs its warnings into the same stream; ours go to `warnings` (stderr in the CLI).
        let printed = run["printed"].as_str().unwrap();
        let evo_warned = printed.lines().any(|l| l.starts_with("[WARNING]"));
        let printed: String = printed
            .lines()
            .filter(|l| !l.starts_with("[WARNING]"))
            .map(|l| format!("{l}\n"))
            .collect();
        assert_eq!(res.evo_text() + "\n", printed, "{id}: printed text");
        assert_eq!(evo_warned, !res.warnings.is_empty(), "{id}: warnings");
        let stamps: Vec<f64> = run["est_timestamps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(
            res.est_timestamps, stamps,
            "{id}: associated estimate stamps"
        );
        let errors: Vec<f64> = run["errors"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(
            res.errors.len(),
            errors.len(),
            "{id}: number of associated poses"
        );
        for (k, (a, b)) in res.errors.iter().zip(&errors).enumerate() {
            close(*a, *b, &format!("{id}: error[{k}]"));
            worst = worst.max((a - b).abs());
        }
        let s = &run["stats"];
        for (name, v) in res.stats.named() {
            let want = s[name].as_f64().unwrap();
            close(v, want, &format!("{id}: {name}"));
            worst = worst.max((v - want).abs() / want.abs().max(1.0));
        }
        match (&res.alignment, run["alignment_sim3"].as_array()) {
            (None, None) => {}
            (Some(sim), Some(m)) => {
                let ours = sim.matrix();
                for (i, row) in m.iter().enumerate() {
                    for (j, v) in row.as_array().unwrap().iter().enumerate() {
                        close(
                            ours[(i, j)],
                            v.as_f64().unwrap(),
                            &format!("{id}: sim3[{i}][{j}]"),
                        );
                    }
                }
            }
            (a, b) => panic!("{id}: alignment presence differs: ours {a:?}, evo {b:?}"),
        }
    }
    eprintln!("largest deviation from evo over all runs: {worst:.3e}");
}

#[test]
fn fixtures_exercise_the_association_rules() {
    // Guards against fixtures silently losing the cases they were made for.
    let dir = fixtures();
    let r = |n: &str| read_tum(&dir.join(n)).unwrap();
    let opts = ApeOptions::default();
    let rates = ape(&r("rates_ref.tum"), &r("rates_est.tum"), &opts).unwrap();
    assert!(
        rates.association.est_is_short && rates.association.len() < rates.n_est,
        "some poses must not associate"
    );
    let ties = ape(&r("ties_ref.tum"), &r("ties_est.tum"), &opts).unwrap();
    let idx = &ties.association.ref_indices;
    assert!(
        idx.windows(2).any(|w| w[0] == w[1]),
        "a reference pose must be used twice"
    );
    let estlong = ape(&r("estlong_ref.tum"), &r("estlong_est.tum"), &opts).unwrap();
    assert!(!estlong.association.est_is_short);
    let unsorted = ape(&r("unsorted_ref.tum"), &r("unsorted_est.tum"), &opts).unwrap();
    assert!(unsorted.association.linear_search && !unsorted.warnings.is_empty());
}
