//! Chunk splits: the paper's three-chunk protocol, test sequences by name, TOML split files.
//!
//! A split assigns time ranges of each sequence to a [`Role`] (train / validation / test).
//! Times are cut over a sequence's *span*, the time covered by both IMU and ground truth
//! ([`Sequence::overlap_s`](crate::types::Sequence::overlap_s)), so every range can produce windows.
//! Ground truth on another clock ([`SplitSpec::apply_aligned`]) moves the span to the IMU times
//! whose shifted ground truth exists.
//!
//! * [`SplitSpec::paper`]: each sequence is cut into three equal chunks by time; test = chunks
//!   1–2 of `indoor_forward_3`, `indoor_forward_6`, `indoor_forward_9`; train = every other
//!   chunk. On the 16 UZH-FPV ground-truth spans this is 618.97 s in all, 546.64 s train and
//!   72.33 s test, the paper's figures.
//! * [`SplitSpec::with_test_sequences`]: the same rule with other test sequences (any dataset).
//! * [`SplitSpec::from_toml_file`]: a split file. Example (every key optional):
//!
//! ```toml
//! chunks = 3            # equal chunks per sequence (default 3)
//! default = "train"     # role of every chunk / time not listed:
//!                       # "train" (default), "validation", "test" or "exclude"
//!
//! [sequences.indoor_forward_3]
//! test = [1, 2]         # 1-based chunk numbers; also `train`, `validation`, `exclude`
//!
//! [sequences.MH_01_easy]
//! # seconds from the start of the sequence's span; uncovered time takes `default`
//! ranges = [
//!   { start_s = 0.0,  end_s = 60.0, role = "test" },
//!   { start_s = 60.0, end_s = 75.0, role = "validation" },
//! ]
//! ```
//!
//! A file is checked when read (unknown keys, chunk numbers outside `1..=chunks`, a chunk given
//! two roles, chunk lists mixed with ranges, empty or overlapping ranges) and when applied
//! (sequences not in the dataset, ranges beyond the sequence's span). Adjacent ranges with the
//! same role are merged, so a window may run across the boundary of two test chunks but never
//! across a change of role.

use crate::dataset::Dataset;
use crate::error::{DataError, Result};
use crate::mounting::GroundTruthAlignment;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// The paper's test sequences (first two chunks of each are test).
pub const PAPER_TEST_SEQUENCES: [&str; 3] =
    ["indoor_forward_3", "indoor_forward_6", "indoor_forward_9"];

/// Ranges may exceed a span by this much (rounding of times written with 6 decimals).
const SPAN_TOLERANCE_S: f64 = 1e-6;

/// What a time range is used for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    Train,
    Validation,
    Test,
}

/// A time range of a sequence, in the sequence's own clock \[s\] (absolute, like its samples).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimeRange {
    pub start_s: f64,
    pub end_s: f64,
    pub role: Role,
}

impl TimeRange {
    pub fn duration_s(&self) -> f64 {
        self.end_s - self.start_s
    }
}

/// The ranges of one sequence, sorted by time and not overlapping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceSplit {
    pub name: String,
    /// The span that was cut `(start, end)` \[s\].
    pub span_s: (f64, f64),
    pub ranges: Vec<TimeRange>,
}

/// Time per role \[s\]. `total_s` = train + validation + test (excluded time is not counted;
/// it is `excluded_s`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SplitDurations {
    pub total_s: f64,
    pub train_s: f64,
    pub validation_s: f64,
    pub test_s: f64,
    pub excluded_s: f64,
}

/// A split applied to a dataset: per sequence, its role ranges (sequences in dataset order).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct DatasetSplit {
    pub sequences: Vec<SequenceSplit>,
}

impl DatasetSplit {
    pub fn durations(&self) -> SplitDurations {
        let mut d = SplitDurations::default();
        for s in &self.sequences {
            let mut assigned = 0.0;
            for r in &s.ranges {
                let len = r.duration_s();
                assigned += len;
                match r.role {
                    Role::Train => d.train_s += len,
                    Role::Validation => d.validation_s += len,
                    Role::Test => d.test_s += len,
                }
            }
            d.excluded_s += ((s.span_s.1 - s.span_s.0) - assigned).max(0.0);
        }
        d.total_s = d.train_s + d.validation_s + d.test_s;
        d
    }

    pub fn get(&self, name: &str) -> Option<&SequenceSplit> {
        self.sequences.iter().find(|s| s.name == name)
    }

    /// True when any range is explicitly for validation.
    pub fn has_validation(&self) -> bool {
        self.sequences
            .iter()
            .flat_map(|s| &s.ranges)
            .any(|r| r.role == Role::Validation)
    }
}

/// The time span of a sequence, for splitting without loading IMU data.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceSpan {
    pub name: String,
    pub start_s: f64,
    pub end_s: f64,
}

/// A range relative to the start of a sequence's span \[s\].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RelativeRange {
    pub start_s: f64,
    pub end_s: f64,
    pub role: Role,
}

/// How one named sequence is split.
#[derive(Debug, Clone, PartialEq)]
pub enum SequenceRule {
    /// Roles of 1-based chunks; chunks not listed take the default role (`None` = exclude).
    Chunks(BTreeMap<usize, Option<Role>>),
    /// Explicit ranges relative to the span start; uncovered time takes the default role.
    Ranges(Vec<RelativeRange>),
}

/// A split rule for any dataset. See the module documentation.
#[derive(Debug, Clone, PartialEq)]
pub struct SplitSpec {
    /// Number of equal chunks each sequence is cut into.
    pub chunks: usize,
    /// Role of every chunk or time not named by a rule; `None` excludes it.
    pub default_role: Option<Role>,
    /// Rules per sequence name. Every name must exist in the dataset the spec is applied to.
    pub sequences: BTreeMap<String, SequenceRule>,
}

impl SplitSpec {
    /// The paper's protocol (see the module documentation).
    pub fn paper() -> SplitSpec {
        Self::with_test_sequences(PAPER_TEST_SEQUENCES)
    }

    /// Three chunks per sequence; chunks 1–2 of the named sequences are test, all else train.
    pub fn with_test_sequences<I, S>(names: I) -> SplitSpec
    where
        I: IntoIterator<Item = S>,
        S: Into<String>,
    {
        let rule = SequenceRule::Chunks(BTreeMap::from([
            (1, Some(Role::Test)),
            (2, Some(Role::Test)),
        ]));
        SplitSpec {
            chunks: 3,
            default_role: Some(Role::Train),
            sequences: names
                .into_iter()
                .map(|n| (n.into(), rule.clone()))
                .collect(),
        }
    }

    /// The split to use when the user named none: the paper's when its three test sequences
    /// are in the dataset, else an error asking for test sequences or a split file.
    pub fn default_for(names: &[&str]) -> Result<SplitSpec> {
        if PAPER_TEST_SEQUENCES.iter().all(|t| names.contains(t)) {
            Ok(Self::paper())
        } else {
            Err(DataError::Config(format!(
                "the paper split needs sequences {}, but the dataset has {}; name the test sequences (--test-sequences a,b) or give a split file (--split FILE.toml)",
                PAPER_TEST_SEQUENCES.join(", "),
                names.join(", ")
            )))
        }
    }

    /// The split a command line asks for, with a one-line description of the rule: the split
    /// file if given, else the named test sequences, else [`Self::default_for`] (the paper's,
    /// or an error asking for one of the options). `inspect` and training use this, so both
    /// pick the same split from the same options.
    pub fn resolve(
        split_file: Option<&Path>,
        test_sequences: &[String],
        dataset_names: &[&str],
    ) -> Result<(SplitSpec, String)> {
        if let Some(path) = split_file {
            if !test_sequences.is_empty() {
                return Err(DataError::Config(
                    "give either a split file or test sequences, not both".into(),
                ));
            }
            Ok((
                Self::from_toml_file(path)?,
                format!("file: {}", path.display()),
            ))
        } else if !test_sequences.is_empty() {
            Ok((
                Self::with_test_sequences(test_sequences.iter().cloned()),
                format!("test-sequences: {}", test_sequences.join(",")),
            ))
        } else {
            Ok((Self::default_for(dataset_names)?, "paper".to_string()))
        }
    }

    /// Reads and checks a TOML split file (schema in the module documentation).
    pub fn from_toml_file(path: &Path) -> Result<SplitSpec> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
        Self::from_toml_str(&text).map_err(|e| match e {
            TomlError::Syntax { line, message } => DataError::Parse {
                path: path.to_path_buf(),
                line,
                message,
            },
            TomlError::Content(m) => DataError::Layout {
                path: path.to_path_buf(),
                message: m,
            },
        })
    }

    /// [`Self::from_toml_file`] on a string; errors are `DataError::Config`.
    pub fn from_toml(text: &str) -> Result<SplitSpec> {
        Self::from_toml_str(text).map_err(|e| match e {
            TomlError::Syntax { line, message } => {
                DataError::Config(format!("split file line {line}: {message}"))
            }
            TomlError::Content(m) => DataError::Config(format!("split file: {m}")),
        })
    }

    fn from_toml_str(text: &str) -> std::result::Result<SplitSpec, TomlError> {
        let file: SplitFile = toml::from_str(text).map_err(|e| {
            let line = e.span().map_or(1, |s| {
                // Count bytes, not chars: a byte offset cannot split a character this way.
                let head = &text.as_bytes()[..s.start.min(text.len())];
                head.iter().filter(|&&b| b == b'\n').count() + 1
            });
            TomlError::Syntax {
                line,
                message: e.message().to_string(),
            }
        })?;
        let content = TomlError::Content;
        if file.chunks == 0 {
            return Err(content("`chunks` must be at least 1".into()));
        }
        let mut sequences = BTreeMap::new();
        for (name, entry) in file.sequences {
            let lists = [
                ("train", Some(Role::Train), &entry.train),
                ("validation", Some(Role::Validation), &entry.validation),
                ("test", Some(Role::Test), &entry.test),
                ("exclude", None, &entry.exclude),
            ];
            let any_chunks = lists.iter().any(|(_, _, l)| !l.is_empty());
            if any_chunks && !entry.ranges.is_empty() {
                return Err(content(format!(
                    "sequence {name}: use either chunk lists (train/validation/test/exclude) or `ranges`, not both"
                )));
            }
            if !entry.ranges.is_empty() {
                let mut ranges = entry.ranges.clone();
                for r in &ranges {
                    if !(r.start_s.is_finite()
                        && r.end_s.is_finite()
                        && r.start_s >= 0.0
                        && r.end_s > r.start_s)
                    {
                        return Err(content(format!(
                            "sequence {name}: range {}..{} s is empty, negative or not finite",
                            r.start_s, r.end_s
                        )));
                    }
                }
                ranges.sort_by(|a, b| a.start_s.total_cmp(&b.start_s));
                for w in ranges.windows(2) {
                    if w[1].start_s < w[0].end_s {
                        return Err(content(format!(
                            "sequence {name}: ranges {}..{} s and {}..{} s overlap",
                            w[0].start_s, w[0].end_s, w[1].start_s, w[1].end_s
                        )));
                    }
                }
                sequences.insert(name, SequenceRule::Ranges(ranges));
                continue;
            }
            let mut chunks: BTreeMap<usize, (&str, Option<Role>)> = BTreeMap::new();
            for (key, role, list) in lists {
                for &c in list {
                    if c == 0 || c > file.chunks {
                        return Err(content(format!(
                            "sequence {name}: chunk {c} in `{key}` is outside 1..={}",
                            file.chunks
                        )));
                    }
                    if let Some((other, _)) = chunks.insert(c, (key, role)) {
                        let msg = if other == key {
                            format!("sequence {name}: chunk {c} is listed twice in `{key}`")
                        } else {
                            format!(
                                "sequence {name}: chunk {c} is listed in both `{other}` and `{key}` (overlapping ranges)"
                            )
                        };
                        return Err(content(msg));
                    }
                }
            }
            sequences.insert(
                name,
                SequenceRule::Chunks(chunks.into_iter().map(|(c, (_, r))| (c, r)).collect()),
            );
        }
        Ok(SplitSpec {
            chunks: file.chunks,
            default_role: file.default.role(),
            sequences,
        })
    }

    /// Checks a spec built in code the way a split file is checked when read: at least one
    /// chunk, chunk numbers in `1..=chunks`, ranges non-empty, finite, sorted and disjoint.
    pub fn validate(&self) -> Result<()> {
        if self.chunks == 0 {
            return Err(DataError::Config(
                "a split needs at least 1 chunk per sequence".into(),
            ));
        }
        for (name, rule) in &self.sequences {
            match rule {
                SequenceRule::Chunks(roles) => {
                    if let Some(c) = roles.keys().find(|&&c| c == 0 || c > self.chunks) {
                        return Err(DataError::Config(format!(
                            "sequence {name}: chunk {c} is outside 1..={}",
                            self.chunks
                        )));
                    }
                }
                SequenceRule::Ranges(ranges) => {
                    for r in ranges {
                        if !(r.start_s.is_finite() && r.end_s.is_finite())
                            || r.start_s < 0.0
                            || r.end_s <= r.start_s
                        {
                            return Err(DataError::Config(format!(
                                "sequence {name}: range {}..{} s is empty, negative or not finite",
                                r.start_s, r.end_s
                            )));
                        }
                    }
                    for w in ranges.windows(2) {
                        if w[1].start_s < w[0].end_s {
                            return Err(DataError::Config(format!(
                                "sequence {name}: ranges {}..{} s and {}..{} s overlap or are not in time order",
                                w[0].start_s, w[0].end_s, w[1].start_s, w[1].end_s
                            )));
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// Applies the split to a dataset over each sequence's IMU ∩ ground-truth span.
    pub fn apply(&self, dataset: &Dataset) -> Result<DatasetSplit> {
        self.apply_aligned(dataset, None)
    }

    /// [`SplitSpec::apply`] with the ground truth read through `alignment` (its clock offset
    /// per sequence): spans are the IMU times whose ground truth exists, on the IMU's clock
    /// ([`Sequence::overlap_with_offset_s`](crate::types::Sequence::overlap_with_offset_s)),
    /// so a range's first window starts where the shifted ground truth begins — the same grid
    /// for training windows (icd-train) and for every evaluation of them (experiments). A
    /// sequence without an offset keeps its unshifted span; cutting windows from it is an error
    /// ([`crate::windows::build_windows`]).
    pub fn apply_aligned(
        &self,
        dataset: &Dataset,
        alignment: Option<&GroundTruthAlignment>,
    ) -> Result<DatasetSplit> {
        let spans = dataset
            .sequences
            .iter()
            .map(|s| {
                let offset = alignment.map_or(0.0, |a| a.offset_s(&s.name).unwrap_or(0.0));
                let (a, b) = s.overlap_with_offset_s(offset).ok_or_else(|| {
                    DataError::Config(format!(
                        "sequence {}: IMU and ground truth do not overlap in time",
                        s.name
                    ))
                })?;
                Ok(SequenceSpan {
                    name: s.name.clone(),
                    start_s: a,
                    end_s: b,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        self.apply_spans(&spans)
    }

    /// Applies the split to bare spans (for planning and tests without IMU data).
    pub fn apply_spans(&self, spans: &[SequenceSpan]) -> Result<DatasetSplit> {
        self.validate()?;
        for name in self.sequences.keys() {
            if !spans.iter().any(|s| &s.name == name) {
                let known: Vec<&str> = spans.iter().map(|s| s.name.as_str()).collect();
                return Err(DataError::Config(format!(
                    "split names sequence {name}, which is not in the dataset (sequences: {})",
                    known.join(", ")
                )));
            }
        }
        let mut out = Vec::with_capacity(spans.len());
        for span in spans {
            let (a, b) = (span.start_s, span.end_s);
            if b.partial_cmp(&a) != Some(std::cmp::Ordering::Greater) {
                return Err(DataError::Config(format!(
                    "sequence {}: empty span {a}..{b} s",
                    span.name
                )));
            }
            // Pieces (start, end, role) covering the span, before merging.
            let pieces: Vec<(f64, f64, Option<Role>)> = match self.sequences.get(&span.name) {
                None => vec![(a, b, self.default_role)],
                Some(SequenceRule::Chunks(roles)) => (1..=self.chunks)
                    .map(|k| {
                        let n = self.chunks as f64;
                        // Chunk edges from the span ends (not by accumulation), so the last
                        // chunk ends exactly at `b`.
                        let s = a + (b - a) * (k - 1) as f64 / n;
                        let e = if k == self.chunks {
                            b
                        } else {
                            a + (b - a) * k as f64 / n
                        };
                        (s, e, roles.get(&k).copied().unwrap_or(self.default_role))
                    })
                    .collect(),
                Some(SequenceRule::Ranges(ranges)) => {
                    let len = b - a;
                    let mut v = Vec::new();
                    let mut cursor = 0.0;
                    for r in ranges {
                        if r.end_s > len + SPAN_TOLERANCE_S {
                            return Err(DataError::Config(format!(
                                "sequence {}: range {}..{} s is outside its span of {len:.6} s",
                                span.name, r.start_s, r.end_s
                            )));
                        }
                        if r.start_s > cursor {
                            v.push((a + cursor, a + r.start_s, self.default_role));
                        }
                        v.push((a + r.start_s, (a + r.end_s).min(b), Some(r.role)));
                        cursor = r.end_s;
                    }
                    if cursor < len {
                        v.push((a + cursor, b, self.default_role));
                    }
                    v
                }
            };
            let mut ranges: Vec<TimeRange> = Vec::new();
            for (s, e, role) in pieces {
                let Some(role) = role else { continue };
                if e <= s {
                    continue;
                }
                match ranges.last_mut() {
                    Some(last) if last.role == role && (last.end_s - s).abs() < 1e-12 => {
                        last.end_s = e
                    }
                    _ => ranges.push(TimeRange {
                        start_s: s,
                        end_s: e,
                        role,
                    }),
                }
            }
            out.push(SequenceSplit {
                name: span.name.clone(),
                span_s: (a, b),
                ranges,
            });
        }
        Ok(DatasetSplit { sequences: out })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The example in the module documentation must stay a valid split file.
    #[test]
    fn the_documented_example_parses() {
        let src = include_str!("split.rs");
        let start = src.find("//! ```toml\n").expect("doc example") + "//! ```toml\n".len();
        let end = start + src[start..].find("//! ```\n").expect("end of example");
        let toml: String = src[start..end]
            .lines()
            .map(|l| {
                l.strip_prefix("//!")
                    .unwrap_or(l)
                    .strip_prefix(' ')
                    .unwrap_or("")
            })
            .collect::<Vec<_>>()
            .join("\n");
        let spec = SplitSpec::from_toml(&toml).unwrap();
        assert_eq!(spec.chunks, 3);
        assert_eq!(spec.default_role, Some(Role::Train));
        let spans = [
            SequenceSpan {
                name: "indoor_forward_3".into(),
                start_s: 0.0,
                end_s: 30.0,
            },
            SequenceSpan {
                name: "MH_01_easy".into(),
                start_s: 100.0,
                end_s: 280.0,
            },
        ];
        let d = spec.apply_spans(&spans).unwrap().durations();
        // 20 s test of indoor_forward_3 + 60 s of MH_01_easy; 15 s validation.
        assert_eq!((d.test_s, d.validation_s, d.train_s), (80.0, 15.0, 115.0));
    }
}

enum TomlError {
    Syntax { line: usize, message: String },
    Content(String),
}

/// `default` of a split file: a role or `exclude`.
#[derive(Debug, Clone, Copy, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
enum DefaultRole {
    #[default]
    Train,
    Validation,
    Test,
    Exclude,
}

impl DefaultRole {
    fn role(self) -> Option<Role> {
        match self {
            DefaultRole::Train => Some(Role::Train),
            DefaultRole::Validation => Some(Role::Validation),
            DefaultRole::Test => Some(Role::Test),
            DefaultRole::Exclude => None,
        }
    }
}

fn three() -> usize {
    3
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SplitFile {
    #[serde(default = "three")]
    chunks: usize,
    #[serde(default)]
    default: DefaultRole,
    #[serde(default)]
    sequences: BTreeMap<String, SequenceEntry>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
struct SequenceEntry {
    train: Vec<usize>,
    validation: Vec<usize>,
    test: Vec<usize>,
    exclude: Vec<usize>,
    ranges: Vec<RelativeRange>,
}
