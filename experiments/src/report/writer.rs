//! Report writer: a directory `reports/NAME/` with `README.md` (provenance, tables inline,
//! figure links), `provenance.json`, `tables/*.{md,csv,json}` and `figures/*.png`.
//!
//! The README is deterministic for the same inputs (no wall-clock time in it), so a re-run
//! that changes nothing produces the same bytes and a diff shows real changes. Pieces that
//! could not be produced because an upstream artefact is missing are listed in their own
//! section rather than silently left out. Every file is written atomically.

use crate::error::{ExpError, Result};
use crate::figures::is_nontrivial_png;
use crate::report::tables::{Table, TableFiles};
use icd_data::formats::write_atomic;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Where a report's numbers come from.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct Provenance {
    /// Crate name and version that wrote the report.
    pub tool: String,
    /// The command line that produced it.
    pub command: String,
    /// `git rev-parse HEAD` of the workspace, with "-dirty" when the work tree has changes.
    pub git_commit: Option<String>,
    pub data_dir: Option<PathBuf>,
    /// Whether the dataset was written by the simulator (`sim.json` present).
    pub data_simulated: Option<bool>,
    pub weights_dir: Option<PathBuf>,
    /// Further `(field, value)` pairs: APE settings, sequence list, versions of inputs.
    pub extra: Vec<(String, String)>,
}

impl Provenance {
    /// Tool name/version of this crate, the given command line and (best effort) the git commit
    /// of the current directory's repository.
    pub fn current(command: &str) -> Self {
        Provenance {
            tool: format!("{} {}", env!("CARGO_PKG_NAME"), env!("CARGO_PKG_VERSION")),
            command: command.into(),
            git_commit: git_commit(),
            ..Default::default()
        }
    }
}

fn git_commit() -> Option<String> {
    let run = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    let head = run(&["rev-parse", "HEAD"])?;
    let dirty =
        run(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
    Some(if dirty { format!("{head}-dirty") } else { head })
}

#[derive(Debug, Clone, PartialEq)]
enum Block {
    Heading(String),
    Text(String),
    Table { markdown: String, files: TableFiles },
    Figure { rel_path: PathBuf, caption: String },
}

/// A report being assembled; [`Report::write`] writes it.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    out_dir: PathBuf,
    title: String,
    provenance: Provenance,
    simulated: bool,
    /// Markdown shown right under the title (and the simulated-data banner), above the
    /// provenance table: e.g. the regeneration commands.
    preamble: Option<String>,
    blocks: Vec<Block>,
    missing: Vec<(String, String)>,
}

impl Report {
    /// A report in `out_dir` (created on write). `simulated` labels the whole report.
    pub fn new(out_dir: &Path, title: &str, provenance: Provenance, simulated: bool) -> Self {
        Report {
            out_dir: out_dir.into(),
            title: title.into(),
            provenance,
            simulated,
            preamble: None,
            blocks: Vec::new(),
            missing: Vec::new(),
        }
    }

    pub fn out_dir(&self) -> &Path {
        &self.out_dir
    }
    pub fn is_simulated(&self) -> bool {
        self.simulated
    }

    /// Sets the text shown above the provenance table (see [`Report::to_markdown`]).
    pub fn set_preamble(&mut self, text: &str) {
        self.preamble = Some(text.into());
    }

    /// Adds a `(field, value)` row to the provenance table.
    pub fn provenance_row(&mut self, field: &str, value: &str) {
        self.provenance.extra.push((field.into(), value.into()));
    }

    pub fn heading(&mut self, text: &str) {
        self.blocks.push(Block::Heading(text.into()));
    }
    pub fn text(&mut self, text: &str) {
        self.blocks.push(Block::Text(text.into()));
    }

    /// Writes the table's files into `tables/` now and embeds its markdown. A report on
    /// simulated data labels every table as simulated.
    pub fn add_table(&mut self, table: &Table) -> Result<TableFiles> {
        let mut t = table.clone();
        if self.simulated {
            t.mark_simulated();
        }
        let files = t.write(&self.out_dir.join("tables"))?;
        self.blocks.push(Block::Table {
            markdown: t.to_markdown(),
            files: files.clone(),
        });
        Ok(files)
    }

    /// Where a figure named `file_name` (e.g. `fig3_indoor_forward_6.png`) should be rendered.
    pub fn figure_path(&self, file_name: &str) -> PathBuf {
        self.out_dir.join("figures").join(file_name)
    }

    /// Links a figure rendered at [`Report::figure_path`]; refuses a missing or blank PNG so the
    /// README never links a broken image.
    pub fn add_figure(&mut self, file_name: &str, caption: &str) -> Result<()> {
        let path = self.figure_path(file_name);
        if !is_nontrivial_png(&path, 1_000) {
            return Err(ExpError::Figure {
                path,
                message: "not rendered (missing or not a PNG); render it before linking".into(),
            });
        }
        self.blocks.push(Block::Figure {
            rel_path: Path::new("figures").join(file_name),
            caption: caption.into(),
        });
        Ok(())
    }

    /// Records a piece that could not be produced and why (listed in its own section).
    pub fn add_missing(&mut self, what: &str, reason: &str) {
        self.missing.push((what.into(), reason.into()));
    }

    /// Pieces recorded with [`Report::add_missing`].
    pub fn missing(&self) -> &[(String, String)] {
        &self.missing
    }

    /// The README text.
    pub fn to_markdown(&self) -> String {
        let mut s = format!("# {}\n\n", self.title);
        if self.simulated {
            s.push_str(
                "> **SIMULATED DATA.** Every number and figure in this report was computed from data written by the \
                 `icd-data` simulator, not from real UZH-FPV recordings. Compare trends with the paper, not values.\n\n",
            );
        }
        if let Some(p) = &self.preamble {
            let _ = write!(s, "{}\n\n", p.trim_end());
        }
        s.push_str("## Provenance\n\n| field | value |\n|---|---|\n");
        let p = &self.provenance;
        let mut row = |k: &str, v: String| {
            let _ = writeln!(s, "| {k} | {} |", v.replace('|', "\\|"));
        };
        row("generated by", p.tool.clone());
        row("command", format!("`{}`", p.command));
        row(
            "git commit",
            p.git_commit
                .clone()
                .unwrap_or_else(|| "unknown (not run inside a git work tree)".into()),
        );
        if let Some(d) = &p.data_dir {
            let sim = match p.data_simulated {
                Some(true) => " (simulated)",
                Some(false) => " (real recordings)",
                None => "",
            };
            row("data", format!("`{}`{sim}", d.display()));
        }
        if let Some(w) = &p.weights_dir {
            row("weights (run dir)", format!("`{}`", w.display()));
        }
        for (k, v) in &p.extra {
            row(k, v.clone());
        }
        s.push('\n');
        for b in &self.blocks {
            match b {
                Block::Heading(h) => {
                    let _ = write!(s, "## {h}\n\n");
                }
                Block::Text(t) => {
                    let _ = write!(s, "{t}\n\n");
                }
                Block::Table { markdown, files } => {
                    let rel = |p: &Path| {
                        p.strip_prefix(&self.out_dir)
                            .unwrap_or(p)
                            .display()
                            .to_string()
                    };
                    let _ = write!(
                        s,
                        "{markdown}\nFiles: [CSV]({}), [JSON]({}).\n\n",
                        rel(&files.csv),
                        rel(&files.json)
                    );
                }
                Block::Figure { rel_path, caption } => {
                    let _ = write!(s, "![{caption}]({})\n\n*{caption}*\n\n", rel_path.display());
                }
            }
        }
        if !self.missing.is_empty() {
            s.push_str("## Not produced\n\n");
            for (what, why) in &self.missing {
                let _ = writeln!(s, "- **{what}**: {why}");
            }
            s.push('\n');
        }
        s
    }

    /// Writes `README.md` and `provenance.json` into the output directory; returns the README path.
    pub fn write(&self) -> Result<PathBuf> {
        let readme = self.out_dir.join("README.md");
        write_atomic(&readme, self.to_markdown().as_bytes())?;
        #[derive(Serialize)]
        struct Json<'a> {
            title: &'a str,
            simulated: bool,
            provenance: &'a Provenance,
            missing: &'a [(String, String)],
        }
        let json = serde_json::to_string_pretty(&Json {
            title: &self.title,
            simulated: self.simulated,
            provenance: &self.provenance,
            missing: &self.missing,
        })
        .map_err(|e| ExpError::Input(e.to_string()))?;
        write_atomic(
            &self.out_dir.join("provenance.json"),
            (json + "\n").as_bytes(),
        )?;
        Ok(readme)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::tables::{Column, Table};

    #[test]
    fn writes_readme_with_provenance_tables_figures_and_missing() {
        let dir = std::env::temp_dir().join(format!("exp-report-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let prov = Provenance {
            tool: "experiments 0.1.0".into(),
            command: "experiments all --data d --weights w --out r".into(),
            git_commit: Some("abc123".into()),
            data_dir: Some("d".into()),
            data_simulated: Some(true),
            weights_dir: Some("w".into()),
            extra: vec![("APE".into(), "SE(3) Umeyama, t_max_diff 0.01 s".into())],
        };
        let mut r = Report::new(&dir, "ICD-Net reproduction", prov, true);
        r.heading("Tables");
        let mut t = Table::new(
            "t1",
            "A table",
            vec![Column::text("a", "A"), Column::number("b", "B", "m", 2)],
        );
        t.push_row(vec!["x".into(), 1.5.into()]).unwrap();
        let files = r.add_table(&t).unwrap();
        assert!(files.csv.exists() && files.json.exists() && files.markdown.exists());
        // A figure that was not rendered cannot be linked.
        assert!(r.add_figure("nope.png", "missing").is_err());
        let point = crate::evaluation::metrics::CalibrationPoint {
            expected: 0.5,
            observed: [0.4, 0.5, 0.6],
        };
        crate::figures::plot_calibration_panels(
            &r.figure_path("cal.png"),
            "cal",
            &[crate::figures::CalibrationPanel {
                name: "n".into(),
                raw: vec![point],
                calibrated: vec![point],
            }],
            true,
        )
        .unwrap();
        r.add_figure("cal.png", "Calibration").unwrap();
        r.add_missing(
            "Table I",
            "missing ICD-Net inference: no usable trained export in w",
        );
        r.set_preamble("Regenerate: `experiments all`.");
        r.provenance_row("estimator initialization", "from ground truth");
        let readme = r.write().unwrap();
        let md = std::fs::read_to_string(&readme).unwrap();
        assert!(md.starts_with("# ICD-Net reproduction\n\n> **SIMULATED DATA.**"));
        // The preamble sits between the banner and the provenance table.
        let pre = md
            .find("Regenerate: `experiments all`.\n\n## Provenance")
            .unwrap();
        assert!(pre > md.find("SIMULATED DATA").unwrap());
        assert!(md.contains("| estimator initialization | from ground truth |"));
        assert!(md.contains("| git commit | abc123 |"));
        assert!(md.contains("| data | `d` (simulated) |"));
        assert!(md.contains("| APE | SE(3) Umeyama, t_max_diff 0.01 s |"));
        assert!(md.contains("### A table — SIMULATED DATA"));
        assert!(md.contains("Files: [CSV](tables/t1.csv), [JSON](tables/t1.json)."));
        assert!(md.contains("![Calibration](figures/cal.png)"));
        assert!(md.contains(
            "## Not produced\n\n- **Table I**: missing ICD-Net inference: no usable trained export in w"
        ));
        let j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("provenance.json")).unwrap())
                .unwrap();
        assert_eq!(j["provenance"]["git_commit"], "abc123");
        // Same inputs, same bytes.
        r.write().unwrap();
        assert_eq!(std::fs::read_to_string(&readme).unwrap(), md);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
