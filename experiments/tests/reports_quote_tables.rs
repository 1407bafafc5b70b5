//! Every committed report's hand-written text quotes its own tables: each decimal number of
//! a `discussion.md` or a hand-written index README (no `provenance.json` beside it) is a value of one of the report's CSVs, and each number of a row of the
//! workspace README's "Current results" table is one of the linked report's
//! (`experiments::report::quoted`). A text that disagrees with its CSVs fails here.

use experiments::report::quoted::{
    Unsupported, is_supported, quoted_numbers, table_values, unsupported_numbers,
};
use std::path::{Path, PathBuf};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `(discussion, report dir)` of every committed report with a hand-written discussion.
fn discussions() -> Vec<(PathBuf, PathBuf)> {
    let mut out = Vec::new();
    let mut stack = vec![workspace().join("reports")];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().is_some_and(|n| n == "discussion.md")
                || (p.file_name().is_some_and(|n| n == "README.md")
                    && !p.with_file_name("provenance.json").is_file())
            {
                // A discussion, or a hand-written index README (a generated report has
                // provenance.json beside its README; its text is computed from its tables).
                out.push((p.clone(), p.parent().unwrap().to_path_buf()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn every_discussion_quotes_its_reports_tables() {
    let found = discussions();
    assert!(
        found.len() >= 3,
        "the committed reports have discussions: {found:?}"
    );
    let mut bad: Vec<Unsupported> = Vec::new();
    for (text, dir) in &found {
        bad.extend(unsupported_numbers(text, dir).unwrap());
    }
    let lines: Vec<String> = bad.iter().map(|u| u.to_string()).collect();
    assert!(
        lines.is_empty(),
        "{} numbers not in the tables:\n{}",
        lines.len(),
        lines.join("\n")
    );
}

/// The `git_commit` of `dir/provenance.json`, or of its sub-reports' when it has none.
fn provenance_commits(dir: &Path) -> Vec<String> {
    let read = |p: PathBuf| -> Option<String> {
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()?;
        v["provenance"]["git_commit"].as_str().map(str::to_string)
    };
    if let Some(c) = read(dir.join("provenance.json")) {
        return vec![c];
    }
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| read(e.unwrap().path().join("provenance.json")))
        .collect()
}

#[test]
fn the_readme_results_table_quotes_the_linked_reports() {
    let root = workspace();
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let section = readme
        .split("## Current results")
        .nth(1)
        .expect("README has a \"## Current results\" section");
    let section = section.split("\n## ").next().unwrap();
    let rows: Vec<&str> = section
        .lines()
        .filter(|l| l.starts_with('|') && l.contains("](reports/"))
        .collect();
    assert!(rows.len() >= 5, "one row per committed report: {rows:?}");
    let mut bad = Vec::new();
    for row in rows {
        let link = row.split("](reports/").nth(1).unwrap();
        let dir: String = link
            .chars()
            .take_while(|c| *c != ')' && *c != '#')
            .collect();
        let dir = root
            .join("reports")
            .join(dir.trim_end_matches("/README.md"));
        let values = table_values(&dir).unwrap();
        // The commit cell: a prefix of the commit the report (or one of its sub-reports) was
        // generated at.
        let commit = row.trim_end_matches('|').rsplit('|').next().unwrap().trim();
        let commits = provenance_commits(&dir);
        assert!(
            commit.len() >= 7 && commits.iter().any(|c| c.starts_with(commit)),
            "{}: commit {commit:?} is not the report's ({commits:?})",
            dir.display()
        );
        for n in quoted_numbers(row) {
            if !is_supported(&n, &values) {
                bad.push(format!(
                    "{}: {} not in {}",
                    row.chars().take(60).collect::<String>(),
                    n.text,
                    dir.display()
                ));
            }
        }
    }
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}
