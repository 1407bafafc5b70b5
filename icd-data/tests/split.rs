//! Split rules on bare spans: chunk arithmetic, the test-sequence rule, TOML split files and
//! their errors.

use icd_data::DataError;
use icd_data::split::{Role, SequenceSpan, SplitSpec};
use std::path::{Path, PathBuf};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn spans() -> Vec<SequenceSpan> {
    vec![
        SequenceSpan {
            name: "a".into(),
            start_s: 100.0,
            end_s: 112.0,
        },
        SequenceSpan {
            name: "b".into(),
            start_s: 0.0,
            end_s: 10.0,
        },
        SequenceSpan {
            name: "c".into(),
            start_s: 50.0,
            end_s: 53.0,
        },
    ]
}

fn ranges(split: &icd_data::split::DatasetSplit, name: &str) -> Vec<(f64, f64, Role)> {
    split
        .get(name)
        .unwrap()
        .ranges
        .iter()
        .map(|r| (r.start_s, r.end_s, r.role))
        .collect()
}

#[test]
fn test_sequences_get_their_first_two_thirds() {
    let split = SplitSpec::with_test_sequences(["a"])
        .apply_spans(&spans())
        .unwrap();
    assert_eq!(
        ranges(&split, "a"),
        [(100.0, 108.0, Role::Test), (108.0, 112.0, Role::Train)]
    );
    assert_eq!(ranges(&split, "b"), [(0.0, 10.0, Role::Train)]);
    let d = split.durations();
    assert_eq!(
        (d.total_s, d.train_s, d.test_s, d.validation_s),
        (25.0, 17.0, 8.0, 0.0)
    );

    let e = SplitSpec::with_test_sequences(["zz"])
        .apply_spans(&spans())
        .unwrap_err()
        .to_string();
    assert!(e.contains("zz") && e.contains("not in the dataset"), "{e}");
    let e = SplitSpec::default_for(&["a", "b"]).unwrap_err().to_string();
    assert!(
        e.contains("--test-sequences") && e.contains("--split"),
        "{e}"
    );
    assert_eq!(
        SplitSpec::default_for(&[
            "indoor_forward_3",
            "x",
            "indoor_forward_6",
            "indoor_forward_9"
        ])
        .unwrap(),
        SplitSpec::paper()
    );
}

#[test]
fn resolve_picks_file_then_test_sequences_then_paper() {
    let names = [
        "indoor_forward_3",
        "indoor_forward_6",
        "indoor_forward_9",
        "x",
    ];
    let (spec, rule) = SplitSpec::resolve(None, &[], &names).unwrap();
    assert_eq!((spec, rule.as_str()), (SplitSpec::paper(), "paper"));
    let (spec, rule) = SplitSpec::resolve(None, &["x".to_string()], &names).unwrap();
    assert_eq!(spec, SplitSpec::with_test_sequences(["x"]));
    assert_eq!(rule, "test-sequences: x");
    let f = fixture("split_valid.toml");
    let (spec, _) = SplitSpec::resolve(Some(&f), &[], &names).unwrap();
    assert_eq!(spec.chunks, 4);
    assert!(SplitSpec::resolve(Some(&f), &["x".to_string()], &names).is_err());
    assert!(SplitSpec::resolve(None, &[], &["x"]).is_err());
}

#[test]
fn split_file_with_chunks_and_ranges() {
    let spec = SplitSpec::from_toml_file(&fixture("split_valid.toml")).unwrap();
    let split = spec.apply_spans(&spans()).unwrap();
    // a: 4 chunks of 3 s: 1 test, 2–3 train (merged), 4 validation.
    assert_eq!(
        ranges(&split, "a"),
        [
            (100.0, 103.0, Role::Test),
            (103.0, 109.0, Role::Train),
            (109.0, 112.0, Role::Validation)
        ]
    );
    // b: ranges relative to the span start; uncovered time takes the default (train).
    assert_eq!(
        ranges(&split, "b"),
        [
            (0.0, 2.0, Role::Train),
            (2.0, 5.0, Role::Test),
            (5.0, 6.0, Role::Validation),
            (6.0, 10.0, Role::Train)
        ]
    );
    assert_eq!(ranges(&split, "c"), [(50.0, 53.0, Role::Train)]);
    let d = split.durations();
    assert_eq!(
        (d.train_s, d.validation_s, d.test_s, d.total_s),
        (15.0, 4.0, 6.0, 25.0)
    );
}

#[test]
fn exclude_default_leaves_time_out() {
    let spec = SplitSpec::from_toml("default = \"exclude\"\n[sequences.b]\ntest = [3]\n").unwrap();
    let split = spec.apply_spans(&spans()).unwrap();
    let r = ranges(&split, "b");
    assert_eq!(r.len(), 1);
    assert_eq!(r[0].2, Role::Test);
    assert!((r[0].0 - 20.0 / 3.0).abs() < 1e-12 && r[0].1 == 10.0);
    assert!(ranges(&split, "a").is_empty());
    let d = split.durations();
    assert!(
        (d.test_s - 10.0 / 3.0).abs() < 1e-12 && (d.excluded_s - (25.0 - 10.0 / 3.0)).abs() < 1e-9
    );
}

#[test]
fn bad_split_files_say_what_is_wrong() {
    let content = |name: &str| match SplitSpec::from_toml_file(&fixture(name)) {
        Err(DataError::Layout { path, message }) => {
            assert!(path.ends_with(name));
            message
        }
        other => panic!("{name}: expected a layout error, got {other:?}"),
    };
    let m = content("split_overlap.toml");
    assert!(m.contains("sequence b") && m.contains("overlap"), "{m}");
    let m = content("split_chunk_twice.toml");
    assert!(
        m.contains("chunk 2") && m.contains("`test`") && m.contains("`train`"),
        "{m}"
    );

    match SplitSpec::from_toml_file(&fixture("split_unknown_key.toml")) {
        Err(DataError::Parse { line, message, .. }) => {
            assert_eq!(line, 3);
            assert!(message.contains("tset"), "{message}");
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
    // Valid files that do not fit the dataset.
    let e = SplitSpec::from_toml_file(&fixture("split_unknown_sequence.toml"))
        .unwrap()
        .apply_spans(&spans());
    let e = e.unwrap_err().to_string();
    assert!(
        e.contains("nope") && e.contains("not in the dataset"),
        "{e}"
    );
    let e = SplitSpec::from_toml_file(&fixture("split_out_of_span.toml"))
        .unwrap()
        .apply_spans(&spans());
    let e = e.unwrap_err().to_string();
    assert!(e.contains("outside its span of 10.000000 s"), "{e}");

    // A spec built in code is checked like a file.
    let mut spec = SplitSpec::paper();
    spec.sequences.insert(
        "b".into(),
        icd_data::split::SequenceRule::Ranges(vec![
            icd_data::split::RelativeRange {
                start_s: 3.0,
                end_s: 4.0,
                role: Role::Test,
            },
            icd_data::split::RelativeRange {
                start_s: 1.0,
                end_s: 2.0,
                role: Role::Test,
            },
        ]),
    );
    let e = spec.validate().unwrap_err().to_string();
    assert!(e.contains("not in time order"), "{e}");

    for (text, needle) in [
        ("chunks = 0", "at least 1"),
        (
            "[sequences.a]\ntest = [4]",
            "chunk 4 in `test` is outside 1..=3",
        ),
        (
            "[sequences.a]\ntest = [1]\nranges = [{start_s = 0.0, end_s = 1.0, role = \"train\"}]",
            "not both",
        ),
        (
            "[sequences.a]\nranges = [{start_s = 2.0, end_s = 1.0, role = \"train\"}]",
            "empty",
        ),
        ("default = \"later\"", "later"),
    ] {
        let e = SplitSpec::from_toml(text).unwrap_err().to_string();
        assert!(e.contains(needle), "{text}: {e}");
    }
}
