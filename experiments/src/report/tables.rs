//! Tables: a small typed table model, the paper's Tables I–III and the uncertainty-quality
//! table built from our numbers with the paper's numbers beside them, and their rendering to
//! markdown (for the report), CSV (through a polars `DataFrame`, the tidy machine-readable
//! form) and JSON.
//!
//! Averages follow the paper: the "Average" row is the mean of the per-sequence rows, and the
//! average improvement is the mean of the per-sequence improvements (e.g. Table II's 43.83 % =
//! mean(65.5, 56.8, 9.2)); the improvement of the averaged APE is given in a note as well,
//! because the two differ.

use crate::error::{ExpError, Result};
use crate::evaluation::metrics::{self, PositionErrorSummary, UncertaintyQuality};
use crate::paper::{self, PaperApeRow, PaperTable1Row};
use icd_data::formats::write_atomic;
use polars::prelude::{Column as PlColumn, CsvWriter, DataFrame, SerWriter};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One column: `key` names it in CSV/JSON, `label` (with `unit`) in markdown. Numeric columns
/// carry the number of decimals shown in markdown (CSV and JSON keep full precision).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Column {
    pub key: String,
    pub label: String,
    pub unit: Option<String>,
    /// `None`: a text column.
    pub decimals: Option<usize>,
}

impl Column {
    pub fn text(key: &str, label: &str) -> Self {
        Column {
            key: key.into(),
            label: label.into(),
            unit: None,
            decimals: None,
        }
    }
    pub fn number(key: &str, label: &str, unit: &str, decimals: usize) -> Self {
        Column {
            key: key.into(),
            label: label.into(),
            unit: Some(unit.into()),
            decimals: Some(decimals),
        }
    }
    fn header(&self) -> String {
        match &self.unit {
            Some(u) if !u.is_empty() => format!("{} [{u}]", self.label),
            _ => self.label.clone(),
        }
    }
}

/// One cell. `Missing` renders as "—" in markdown and as an empty (null) CSV field.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Cell {
    Text(String),
    Value(f64),
    Missing,
}

impl From<&str> for Cell {
    fn from(s: &str) -> Self {
        Cell::Text(s.into())
    }
}
impl From<f64> for Cell {
    fn from(v: f64) -> Self {
        Cell::Value(v)
    }
}
impl From<Option<f64>> for Cell {
    fn from(v: Option<f64>) -> Self {
        v.map_or(Cell::Missing, Cell::Value)
    }
}

/// A table with a file-name stem (`name`), a caption and notes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Table {
    pub name: String,
    pub title: String,
    pub columns: Vec<Column>,
    pub rows: Vec<Vec<Cell>>,
    pub notes: Vec<String>,
}

/// Paths written by [`Table::write`].
#[derive(Debug, Clone, PartialEq)]
pub struct TableFiles {
    pub markdown: PathBuf,
    pub csv: PathBuf,
    pub json: PathBuf,
}

impl Table {
    pub fn new(name: &str, title: &str, columns: Vec<Column>) -> Self {
        Table {
            name: name.into(),
            title: title.into(),
            columns,
            rows: Vec::new(),
            notes: Vec::new(),
        }
    }

    fn err(&self, message: String) -> ExpError {
        ExpError::Table {
            name: self.name.clone(),
            message,
        }
    }

    /// Appends a row; its cells must match the columns in number and kind.
    pub fn push_row(&mut self, cells: Vec<Cell>) -> Result<()> {
        if cells.len() != self.columns.len() {
            return Err(self.err(format!(
                "row has {} cells, table has {} columns",
                cells.len(),
                self.columns.len()
            )));
        }
        for (c, cell) in self.columns.iter().zip(&cells) {
            let ok = match cell {
                Cell::Missing => true,
                Cell::Text(_) => c.decimals.is_none(),
                Cell::Value(v) => c.decimals.is_some() && v.is_finite(),
            };
            if !ok {
                return Err(self.err(format!("cell {cell:?} does not fit column {:?}", c.key)));
            }
        }
        self.rows.push(cells);
        Ok(())
    }

    pub fn note(&mut self, note: impl Into<String>) {
        self.notes.push(note.into());
    }

    /// Labels the table as computed from simulated data (title and a note).
    pub fn mark_simulated(&mut self) {
        if !self.title.contains("SIMULATED") {
            self.title.push_str(" — SIMULATED DATA");
            self.notes.insert(
                0,
                "Computed from SIMULATED data (icd-data simulator), not from real recordings."
                    .into(),
            );
        }
    }

    /// GitHub-flavoured markdown: `### title`, the table (numbers right-aligned), notes.
    pub fn to_markdown(&self) -> String {
        let mut s = format!("### {}\n\n|", self.title);
        for c in &self.columns {
            let _ = write!(s, " {} |", c.header().replace('|', "\\|"));
        }
        s.push_str("\n|");
        for c in &self.columns {
            s.push_str(if c.decimals.is_some() {
                "---:|"
            } else {
                "---|"
            });
        }
        s.push('\n');
        for row in &self.rows {
            s.push('|');
            for (c, cell) in self.columns.iter().zip(row) {
                let text = match cell {
                    Cell::Text(t) => t.replace('|', "\\|"),
                    Cell::Value(v) => format!("{v:.*}", c.decimals.unwrap_or(3)),
                    Cell::Missing => "—".into(),
                };
                let _ = write!(s, " {text} |");
            }
            s.push('\n');
        }
        if !self.notes.is_empty() {
            s.push('\n');
            for n in &self.notes {
                let _ = writeln!(s, "- {n}");
            }
        }
        s
    }

    /// The table as a polars `DataFrame`: text columns as `String`, numeric columns as
    /// nullable `Float64`, named by the column keys.
    pub fn to_dataframe(&self) -> Result<DataFrame> {
        let mut cols = Vec::with_capacity(self.columns.len());
        for (j, c) in self.columns.iter().enumerate() {
            let col = if c.decimals.is_some() {
                let v: Vec<Option<f64>> = self
                    .rows
                    .iter()
                    .map(|r| match r[j] {
                        Cell::Value(x) => Some(x),
                        _ => None,
                    })
                    .collect();
                PlColumn::new(c.key.as_str().into(), v)
            } else {
                let v: Vec<Option<String>> = self
                    .rows
                    .iter()
                    .map(|r| match &r[j] {
                        Cell::Text(t) => Some(t.clone()),
                        _ => None,
                    })
                    .collect();
                PlColumn::new(c.key.as_str().into(), v)
            };
            cols.push(col);
        }
        DataFrame::new(self.rows.len(), cols).map_err(|e| self.err(e.to_string()))
    }

    /// CSV with a header of column keys, full-precision floats, empty fields for missing cells.
    pub fn to_csv(&self) -> Result<String> {
        let mut df = self.to_dataframe()?;
        let mut buf = Vec::new();
        CsvWriter::new(&mut buf)
            .include_header(true)
            .finish(&mut df)
            .map_err(|e| self.err(e.to_string()))?;
        String::from_utf8(buf).map_err(|e| self.err(e.to_string()))
    }

    /// JSON: `{name, title, columns, rows, notes}` with rows as arrays in column order.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }

    /// Writes `name.md`, `name.csv` and `name.json` into `dir`, each atomically.
    pub fn write(&self, dir: &Path) -> Result<TableFiles> {
        let files = TableFiles {
            markdown: dir.join(format!("{}.md", self.name)),
            csv: dir.join(format!("{}.csv", self.name)),
            json: dir.join(format!("{}.json", self.name)),
        };
        write_atomic(&files.markdown, self.to_markdown().as_bytes())?;
        write_atomic(&files.csv, self.to_csv()?.as_bytes())?;
        let json =
            serde_json::to_string_pretty(&self.to_json()).map_err(|e| self.err(e.to_string()))?;
        write_atomic(&files.json, (json + "\n").as_bytes())?;
        Ok(files)
    }
}

fn display_name(sequence: &str) -> String {
    paper::short_name(sequence).map_or_else(|| sequence.to_string(), str::to_string)
}

/// Order: the paper's test sequences first (paper order), then the others in input order.
fn paper_order<T>(
    rows: &[T],
    name: impl Fn(&T) -> &str,
) -> (Vec<(&'static str, Option<&T>)>, Vec<&T>) {
    let known = paper::TEST_SEQUENCES
        .iter()
        .map(|(full, _)| {
            (
                *full,
                rows.iter()
                    .find(|r| paper::short_name(name(r)) == paper::short_name(full)),
            )
        })
        .collect();
    let others = rows
        .iter()
        .filter(|r| paper::short_name(name(r)).is_none())
        .collect();
    (known, others)
}

/// Our Table I result for one sequence.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Table1Row {
    pub sequence: String,
    pub summary: PositionErrorSummary,
}

fn table1_cells(
    seq: &str,
    source: &str,
    mae: [f64; 3],
    medae: [f64; 3],
    mae_3d: f64,
    medae_3d: f64,
) -> Vec<Cell> {
    let mut c: Vec<Cell> = vec![seq.into(), source.into()];
    c.extend(mae.iter().chain(&medae).map(|&v| Cell::Value(v)));
    c.push(mae_3d.into());
    c.push(medae_3d.into());
    c
}

fn paper_t1_cells(p: &PaperTable1Row, seq: &str) -> Vec<Cell> {
    table1_cells(seq, "paper", p.mae, p.medae, p.mae_3d, p.medae_3d)
}

/// Table I (network only): per-sequence MAE/MedAE per axis and 3-D, ours beside the paper's.
pub fn table1(ours: &[Table1Row]) -> Result<Table> {
    let mut cols = vec![
        Column::text("sequence", "Sequence"),
        Column::text("source", "Source"),
    ];
    for (key, label) in [("mae", "MAE"), ("medae", "MedAE")] {
        for ax in ["x", "y", "z"] {
            cols.push(Column::number(
                &format!("{key}_{ax}_m"),
                &format!("{label} {ax}"),
                "m",
                2,
            ));
        }
    }
    cols.push(Column::number("mae_3d_m", "Overall MAE", "m", 2));
    cols.push(Column::number("medae_3d_m", "Overall MedAE", "m", 2));
    let mut t = Table::new(
        "table1",
        "Table I — ICD-Net displacement prediction errors (network only, 1 Hz, integrated from the true start pose)",
        cols,
    );
    let (known, others) = paper_order(ours, |r| r.sequence.as_str());
    for (full, row) in known {
        let seq = display_name(full);
        if let Some(r) = row {
            let s = &r.summary;
            t.push_row(table1_cells(
                &seq, "ours", s.mae, s.medae, s.mae_3d, s.medae_3d,
            ))?;
        }
        let p = paper::TABLE1
            .iter()
            .find(|p| p.sequence == full)
            .expect("paper rows cover the test sequences");
        t.push_row(paper_t1_cells(p, &seq))?;
    }
    for r in others {
        let s = &r.summary;
        t.push_row(table1_cells(
            &r.sequence,
            "ours",
            s.mae,
            s.medae,
            s.mae_3d,
            s.medae_3d,
        ))?;
    }
    if !ours.is_empty() {
        let avg = |f: &dyn Fn(&PositionErrorSummary) -> f64| {
            metrics::mean(&ours.iter().map(|r| f(&r.summary)).collect::<Vec<_>>())
        };
        let mae = [
            avg(&|s| s.mae[0])?,
            avg(&|s| s.mae[1])?,
            avg(&|s| s.mae[2])?,
        ];
        let medae = [
            avg(&|s| s.medae[0])?,
            avg(&|s| s.medae[1])?,
            avg(&|s| s.medae[2])?,
        ];
        t.push_row(table1_cells(
            "Average",
            "ours",
            mae,
            medae,
            avg(&|s| s.mae_3d)?,
            avg(&|s| s.medae_3d)?,
        ))?;
    }
    t.push_row(paper_t1_cells(&paper::TABLE1_AVERAGE, "Average"))?;
    t.note("Average = mean of the per-sequence rows (the paper's convention).");
    Ok(t)
}

/// APE max and mean of one trajectory \[m\].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MaxMean {
    pub max: f64,
    pub mean: f64,
}

impl From<&crate::evaluation::ape::ApeStats> for MaxMean {
    fn from(s: &crate::evaluation::ape::ApeStats) -> Self {
        MaxMean {
            max: s.max,
            mean: s.mean,
        }
    }
}

/// Our Table II/III result for one sequence and one method.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ApeComparisonRow {
    pub sequence: String,
    /// What the row's estimate used, named by factor, network and σ (and the IMU noise when
    /// it is not the report's), e.g. `"working version: displacement factor + body network,
    /// calibrated σ"`; its baseline is the run without network under the same IMU noise.
    pub method: String,
    pub baseline: MaxMean,
    pub icd: MaxMean,
}

/// Which APE table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ApeTableKind {
    /// Table II: full test sequences.
    Normal,
    /// Table III: with a camera blackout.
    Blackout,
}

fn ape_cells(seq: &str, source: &str, b: MaxMean, i: MaxMean, imp: [f64; 2]) -> Vec<Cell> {
    vec![
        seq.into(),
        source.into(),
        b.max.into(),
        b.mean.into(),
        i.max.into(),
        i.mean.into(),
        imp[0].into(),
        imp[1].into(),
    ]
}

fn paper_ape_cells(p: &PaperApeRow, seq: &str) -> Vec<Cell> {
    ape_cells(
        seq,
        PAPER_PUBLISHED,
        MaxMean {
            max: p.baseline_max,
            mean: p.baseline_mean,
        },
        MaxMean {
            max: p.icd_max,
            mean: p.icd_mean,
        },
        [p.improvement_max_pct, p.improvement_mean_pct],
    )
}

/// The method cell of the paper's own rows.
pub const PAPER_PUBLISHED: &str = "the paper (published figures)";

/// Per-sequence improvements `[max, mean]` in percent.
pub fn improvements(row: &ApeComparisonRow) -> Result<[f64; 2]> {
    Ok([
        metrics::improvement_pct(row.baseline.max, row.icd.max)?,
        metrics::improvement_pct(row.baseline.mean, row.icd.mean)?,
    ])
}

/// The "Average" row: column means, and the mean of the per-sequence improvements.
pub fn ape_average(rows: &[ApeComparisonRow]) -> Result<(MaxMean, MaxMean, [f64; 2])> {
    let col = |f: &dyn Fn(&ApeComparisonRow) -> f64| {
        metrics::mean(&rows.iter().map(f).collect::<Vec<_>>())
    };
    let imps = rows.iter().map(improvements).collect::<Result<Vec<_>>>()?;
    Ok((
        MaxMean {
            max: col(&|r| r.baseline.max)?,
            mean: col(&|r| r.baseline.mean)?,
        },
        MaxMean {
            max: col(&|r| r.icd.max)?,
            mean: col(&|r| r.icd.mean)?,
        },
        [
            metrics::mean(&imps.iter().map(|i| i[0]).collect::<Vec<_>>())?,
            metrics::mean(&imps.iter().map(|i| i[1]).collect::<Vec<_>>())?,
        ],
    ))
}

/// The methods of `rows` in order of first appearance.
pub fn ape_methods(rows: &[ApeComparisonRow]) -> Vec<&str> {
    let mut out: Vec<&str> = Vec::new();
    for r in rows {
        if !out.contains(&r.method.as_str()) {
            out.push(&r.method);
        }
    }
    out
}

/// Table II (kind `Normal`) or III (`Blackout`): APE max/mean of each method against its
/// baseline and the improvement, per sequence our methods then the paper's published row,
/// and one average row per method. `alignment` describes how APE was computed.
pub fn ape_table(kind: ApeTableKind, ours: &[ApeComparisonRow], alignment: &str) -> Result<Table> {
    let cols = vec![
        Column::text("sequence", "Sequence"),
        Column::text("method", "Method"),
        Column::number("baseline_max_m", "Baseline max", "m", 2),
        Column::number("baseline_mean_m", "Baseline mean", "m", 2),
        Column::number("icd_max_m", "Method max", "m", 2),
        Column::number("icd_mean_m", "Method mean", "m", 2),
        Column::number("improvement_max_pct", "Improvement max", "%", 1),
        Column::number("improvement_mean_pct", "Improvement mean", "%", 1),
    ];
    let (name, title, paper_rows, paper_avg) = match kind {
        ApeTableKind::Normal => (
            "table2",
            "Table II — VINS-Fusion-style estimator APE, baseline vs the network's factors",
            &paper::TABLE2,
            &paper::TABLE2_AVERAGE,
        ),
        ApeTableKind::Blackout => (
            "table3",
            "Table III — APE with a camera blackout (black frames), baseline vs the network's factors",
            &paper::TABLE3,
            &paper::TABLE3_AVERAGE,
        ),
    };
    let mut t = Table::new(name, title, cols);
    let methods = ape_methods(ours);
    let mut sequences: Vec<&str> = Vec::new();
    for r in ours {
        if !sequences.contains(&r.sequence.as_str()) {
            sequences.push(&r.sequence);
        }
    }
    let push_ours = |t: &mut Table, seq: &str, shown: &str| -> Result<()> {
        for r in ours.iter().filter(|r| r.sequence == seq) {
            t.push_row(ape_cells(
                shown,
                &r.method,
                r.baseline,
                r.icd,
                improvements(r)?,
            ))?;
        }
        Ok(())
    };
    let (known, others) = paper_order(&sequences, |s| s);
    for (full, seq) in known {
        let shown = display_name(full);
        if let Some(seq) = seq {
            push_ours(&mut t, seq, &shown)?;
        }
        let p = paper_rows
            .iter()
            .find(|p| p.sequence == full)
            .expect("paper rows cover the test sequences");
        t.push_row(paper_ape_cells(p, &shown))?;
    }
    for seq in others {
        push_ours(&mut t, seq, seq)?;
    }
    for method in &methods {
        let rows: Vec<ApeComparisonRow> = ours
            .iter()
            .filter(|r| r.method == *method)
            .cloned()
            .collect();
        let (b, i, imp) = ape_average(&rows)?;
        t.push_row(ape_cells("Average", method, b, i, imp))?;
        t.note(format!(
            "{method}: improvement of the averaged APE (rather than the average of the improvements): max {:.1} %, mean {:.1} %.",
            metrics::improvement_pct(b.max, i.max)?,
            metrics::improvement_pct(b.mean, i.mean)?
        ));
    }
    t.push_row(paper_ape_cells(paper_avg, "Average"))?;
    t.note("Improvement = (baseline − method) / baseline × 100, against the baseline of the method's own IMU noise; Average improvement = mean of the per-sequence improvements (the paper's convention).");
    t.note(format!(
        "APE: translation part, evo-compatible ({alignment})."
    ));
    Ok(t)
}

/// Uncertainty quality per sequence with the ideal values of calibrated Gaussians. The paper
/// reports no such table, so there is no paper column.
pub fn uncertainty_table(rows: &[(String, UncertaintyQuality)]) -> Result<Table> {
    let mut cols = vec![
        Column::text("sequence", "Sequence"),
        Column::number("n", "Windows", "", 0),
        Column::number("nll", "NLL", "nats", 3),
    ];
    for (key, label) in [
        ("within_1sigma", "within ±1σ"),
        ("within_2sigma", "within ±2σ"),
    ] {
        for ax in ["x", "y", "z"] {
            cols.push(Column::number(
                &format!("{key}_{ax}_pct"),
                &format!("{ax} {label}"),
                "%",
                1,
            ));
        }
    }
    cols.push(Column::number("mean_mahalanobis_sq", "mean d²", "", 2));
    let mut t = Table::new(
        "uncertainty",
        "Uncertainty quality of the predicted displacement variances",
        cols,
    );
    let cells =
        |name: &str, n: Option<f64>, nll: Option<f64>, w1: [f64; 3], w2: [f64; 3], d2: f64| {
            let mut c: Vec<Cell> = vec![name.into(), n.into(), nll.into()];
            c.extend(w1.iter().chain(&w2).map(|v| Cell::Value(100.0 * v)));
            c.push(d2.into());
            c
        };
    for (name, q) in rows {
        t.push_row(cells(
            &display_name(name),
            Some(q.n as f64),
            Some(q.nll),
            q.within_1sigma,
            q.within_2sigma,
            q.mean_mahalanobis_sq,
        ))?;
    }
    let total: usize = rows.iter().map(|(_, q)| q.n).sum();
    if rows.len() > 1 && total > 0 {
        // Every window once: the test-window definition of icd-train and the ablation.
        let share = |q: &UncertaintyQuality| q.n as f64 / total as f64;
        let pool = |f: &dyn Fn(&UncertaintyQuality) -> f64| {
            rows.iter().map(|(_, q)| f(q) * share(q)).sum::<f64>()
        };
        t.push_row(cells(
            "all test windows (pooled)",
            Some(total as f64),
            Some(pool(&|q| q.nll)),
            std::array::from_fn(|k| pool(&|q| q.within_1sigma[k])),
            std::array::from_fn(|k| pool(&|q| q.within_2sigma[k])),
            pool(&|q| q.mean_mahalanobis_sq),
        ))?;
    }
    let (i1, i2) = (
        metrics::ideal_within_1sigma(),
        metrics::ideal_within_2sigma(),
    );
    t.push_row(cells(
        "ideal (calibrated Gaussian)",
        None,
        None,
        [i1; 3],
        [i2; 3],
        metrics::IDEAL_MEAN_MAHALANOBIS_SQ,
    ))?;
    t.note("NLL = mean over windows of ½ Σ_k [log σ²_k + e²_k/σ²_k + log 2π] (the loss' NLL term); e = predicted − true displacement.");
    t.note("d² = Σ_k e²_k/σ²_k (squared Mahalanobis distance with a diagonal covariance); its mean is 3 when the variances are calibrated.");
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(mae: [f64; 3], medae: [f64; 3], m3: f64, md3: f64) -> PositionErrorSummary {
        PositionErrorSummary {
            mae,
            medae,
            mae_3d: m3,
            medae_3d: md3,
            n: 10,
        }
    }

    #[test]
    fn paper_averages_are_means_of_paper_rows() {
        // Feeding the paper's per-sequence rows through our averaging reproduces its Average rows
        // (to the printed rounding), which pins down the averaging convention.
        let rows: Vec<Table1Row> = paper::TABLE1
            .iter()
            .map(|p| Table1Row {
                sequence: p.sequence.into(),
                summary: summary(p.mae, p.medae, p.mae_3d, p.medae_3d),
            })
            .collect();
        let t = table1(&rows).unwrap();
        let avg = t
            .rows
            .iter()
            .find(|r| r[0] == Cell::Text("Average".into()) && r[1] == Cell::Text("ours".into()))
            .unwrap();
        let want = paper::TABLE1_AVERAGE;
        let want: Vec<f64> = want
            .mae
            .iter()
            .chain(&want.medae)
            .copied()
            .chain([want.mae_3d, want.medae_3d])
            .collect();
        for (cell, w) in avg[2..].iter().zip(want) {
            let Cell::Value(v) = cell else {
                panic!("not a number")
            };
            assert!((v - w).abs() <= 0.005 + 1e-12, "{v} vs {w}");
        }
        for (rows, avg) in [
            (&paper::TABLE2, &paper::TABLE2_AVERAGE),
            (&paper::TABLE3, &paper::TABLE3_AVERAGE),
        ] {
            let ours: Vec<ApeComparisonRow> = rows
                .iter()
                .map(|p| ApeComparisonRow {
                    sequence: p.sequence.into(),
                    method: "m".into(),
                    baseline: MaxMean {
                        max: p.baseline_max,
                        mean: p.baseline_mean,
                    },
                    icd: MaxMean {
                        max: p.icd_max,
                        mean: p.icd_mean,
                    },
                })
                .collect();
            for (o, p) in ours.iter().zip(rows.iter()) {
                let imp = improvements(o).unwrap();
                assert!(
                    (imp[0] - p.improvement_max_pct).abs() < 0.1,
                    "{} {imp:?}",
                    p.sequence
                );
                assert!(
                    (imp[1] - p.improvement_mean_pct).abs() < 0.1,
                    "{} {imp:?}",
                    p.sequence
                );
            }
            let (b, i, imp) = ape_average(&ours).unwrap();
            assert!((b.max - avg.baseline_max).abs() < 0.006, "{b:?}");
            assert!((b.mean - avg.baseline_mean).abs() < 0.006);
            assert!((i.max - avg.icd_max).abs() < 0.006);
            assert!((i.mean - avg.icd_mean).abs() < 0.006);
            // Computed from the rounded table entries the mean improvement differs from the
            // printed one (computed from unrounded values) by < 0.1 percentage points.
            assert!((imp[0] - avg.improvement_max_pct).abs() < 0.1, "{imp:?}");
            assert!((imp[1] - avg.improvement_mean_pct).abs() < 0.1, "{imp:?}");
        }
    }

    #[test]
    fn table2_layout_markdown_and_csv() {
        let ours = vec![
            ApeComparisonRow {
                sequence: "indoor_forward_3".into(),
                method: "ours".into(),
                baseline: MaxMean {
                    max: 4.0,
                    mean: 2.0,
                },
                icd: MaxMean {
                    max: 3.0,
                    mean: 1.0,
                },
            },
            ApeComparisonRow {
                sequence: "my_flight".into(),
                method: "ours".into(),
                baseline: MaxMean {
                    max: 2.0,
                    mean: 1.0,
                },
                icd: MaxMean {
                    max: 2.0,
                    mean: 1.5,
                },
            },
        ];
        let mut t = ape_table(ApeTableKind::Normal, &ours, "SE(3) Umeyama").unwrap();
        t.mark_simulated();
        // paper frw_6, ours frw_3, paper frw_3, paper frw_9, ours my_flight, ours avg, paper avg
        let labels: Vec<String> = t
            .rows
            .iter()
            .map(|r| match (&r[0], &r[1]) {
                (Cell::Text(a), Cell::Text(b)) => format!("{a}/{b}"),
                _ => panic!(),
            })
            .collect();
        assert_eq!(
            labels,
            [
                "ind_frw_6/the paper (published figures)",
                "ind_frw_3/ours",
                "ind_frw_3/the paper (published figures)",
                "ind_frw_9/the paper (published figures)",
                "my_flight/ours",
                "Average/ours",
                "Average/the paper (published figures)"
            ]
        );
        // ours frw_3: improvements 25 %, 50 %; my_flight: 0 %, −50 %; average 12.5 %, 0 %.
        assert_eq!(t.rows[1][6..], [Cell::Value(25.0), Cell::Value(50.0)]);
        assert_eq!(t.rows[5][6..], [Cell::Value(12.5), Cell::Value(0.0)]);
        let md = t.to_markdown();
        assert!(md.starts_with(
            "### Table II — VINS-Fusion-style estimator APE, baseline vs the network's factors — SIMULATED DATA\n"
        ));
        assert!(md.contains("| Sequence | Method | Baseline max [m] |"));
        assert!(
            md.contains("| ind_frw_3 | ours | 4.00 | 2.00 | 3.00 | 1.00 | 25.0 | 50.0 |"),
            "{md}"
        );
        assert!(
            md.contains("| Average | the paper (published figures) | 9.60 | 4.59 | 5.35 | 2.79 | 43.8 | 38.8 |"),
            "{md}"
        );
        let csv = t.to_csv().unwrap();
        let mut lines = csv.lines();
        assert_eq!(
            lines.next().unwrap(),
            "sequence,method,baseline_max_m,baseline_mean_m,icd_max_m,icd_mean_m,improvement_max_pct,improvement_mean_pct"
        );
        assert_eq!(
            lines.next().unwrap(),
            "ind_frw_6,the paper (published figures),10.73,5.3,3.7,1.7,65.5,67.9"
        );
        assert_eq!(lines.count(), 6);
    }

    #[test]
    fn missing_cells_and_type_checks() {
        let mut t = Table::new(
            "t",
            "T",
            vec![Column::text("a", "A"), Column::number("b", "B", "m", 1)],
        );
        t.push_row(vec!["x".into(), Cell::Missing]).unwrap();
        t.push_row(vec!["y".into(), 1.25.into()]).unwrap();
        assert!(t.push_row(vec![1.0.into(), 1.0.into()]).is_err());
        assert!(t.push_row(vec!["z".into()]).is_err());
        assert!(t.push_row(vec!["z".into(), f64::NAN.into()]).is_err());
        assert_eq!(t.to_csv().unwrap(), "a,b\nx,\ny,1.25\n");
        assert!(
            t.to_markdown().contains("| x | — |\n| y | 1.2 |")
                || t.to_markdown().contains("| x | — |\n| y | 1.3 |")
        );
        let j = t.to_json();
        assert_eq!(j["rows"][0][1], serde_json::Value::Null);
        assert_eq!(j["rows"][1][1], 1.25);
    }

    #[test]
    fn uncertainty_table_has_ideal_row() {
        let q = UncertaintyQuality {
            n: 4,
            nll: 1.5,
            within_1sigma: [0.5, 0.75, 1.0],
            within_2sigma: [1.0; 3],
            mean_mahalanobis_sq: 2.5,
        };
        let t = uncertainty_table(&[("indoor_forward_9".into(), q)]).unwrap();
        assert_eq!(t.rows.len(), 2);
        assert_eq!(t.rows[0][0], Cell::Text("ind_frw_9".into()));
        assert_eq!(t.rows[0][4], Cell::Value(75.0));
        let Cell::Value(ideal1) = t.rows[1][3] else {
            panic!()
        };
        assert!((ideal1 - 68.27).abs() < 0.01);
        assert_eq!(t.rows[1][9], Cell::Value(3.0));
        // Two sequences: a pooled row counts every window once (1 + 3 windows).
        let q1 = UncertaintyQuality {
            n: 1,
            nll: 0.0,
            within_1sigma: [0.0; 3],
            within_2sigma: [0.0; 3],
            mean_mahalanobis_sq: 10.0,
        };
        let q3 = UncertaintyQuality {
            n: 3,
            nll: 4.0,
            within_1sigma: [1.0; 3],
            within_2sigma: [1.0; 3],
            mean_mahalanobis_sq: 2.0,
        };
        let t = uncertainty_table(&[("a".into(), q1), ("b".into(), q3)]).unwrap();
        assert_eq!(t.rows.len(), 4);
        assert_eq!(t.rows[2][0], Cell::Text("all test windows (pooled)".into()));
        assert_eq!(t.rows[2][1], Cell::Value(4.0));
        assert_eq!(t.rows[2][2], Cell::Value(3.0));
        assert_eq!(t.rows[2][3], Cell::Value(75.0));
        assert_eq!(t.rows[2][9], Cell::Value(4.0));
    }
}
