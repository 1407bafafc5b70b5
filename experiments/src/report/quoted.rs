//! The check that a report's prose quotes its own tables: every decimal number typed into a
//! hand-written text (a report's discussion, the workspace README's results table) must be a
//! value of one of the report's CSV tables, as printed (rounded to the quoted decimals). A
//! number that comes from elsewhere (another dataset, a paper, a benchmark) is marked with a
//! following `†` and explained by the text; numbers in code spans and fenced blocks are
//! commands and paths, not results, and are skipped.
//!
//! Reads files only; must not change a report.

use crate::error::{ExpError, Result};
use std::path::{Path, PathBuf};

/// One decimal number of a text, with where it stands.
#[derive(Debug, Clone, PartialEq)]
pub struct QuotedNumber {
    /// 1-based line number.
    pub line: usize,
    /// As printed (`"0.169"`, `"−0.31"`).
    pub text: String,
    pub value: f64,
    /// Digits after the decimal point.
    pub decimals: usize,
}

/// A quoted number no table of the report holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Unsupported {
    pub file: PathBuf,
    pub number: QuotedNumber,
    /// The line it stands on, trimmed.
    pub context: String,
}

impl std::fmt::Display for Unsupported {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}:{}: {} is in no CSV table of the report (mark it † if it is not from them): {}",
            self.file.display(),
            self.number.line,
            self.number.text,
            self.context
        )
    }
}

/// The decimal numbers of markdown `text` outside code, except those marked `†`.
pub fn quoted_numbers(text: &str) -> Vec<QuotedNumber> {
    let mut out = Vec::new();
    let mut fenced = false;
    for (i, line) in text.lines().enumerate() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            continue;
        }
        let chars: Vec<char> = line.chars().collect();
        let mut in_code = false;
        let mut k = 0;
        while k < chars.len() {
            let c = chars[k];
            if c == '`' {
                in_code = !in_code;
                k += 1;
                continue;
            }
            let starts_number = c.is_ascii_digit()
                && !in_code
                && (k == 0
                    || !(chars[k - 1].is_alphanumeric()
                        || matches!(chars[k - 1], '.' | '_' | '-' | '/' | '#' | ':')));
            if !starts_number {
                k += 1;
                continue;
            }
            let start = k;
            while k < chars.len() && chars[k].is_ascii_digit() {
                k += 1;
            }
            let has_fraction =
                k + 1 < chars.len() && chars[k] == '.' && chars[k + 1].is_ascii_digit();
            if !has_fraction {
                continue;
            }
            k += 1;
            let frac_start = k;
            while k < chars.len() && chars[k].is_ascii_digit() {
                k += 1;
            }
            // Versions (0.22.1), dates and identifiers are not results.
            let follows = chars.get(k).copied();
            let then_digit = chars.get(k + 1).is_some_and(|d| d.is_ascii_digit());
            let identifier = match follows {
                Some('.') | Some('-') => then_digit,
                Some('_') => true,
                _ => false,
            };
            if identifier {
                continue;
            }
            // Marked `†` right after the number or after its unit ("0.0037 rad†", "0.4†°").
            let mut j = k + usize::from(chars.get(k) == Some(&' '));
            let unit_start = j;
            while j < chars.len()
                && j < unit_start + 4
                && (chars[j].is_alphabetic() || matches!(chars[j], '°' | '%'))
            {
                j += 1;
            }
            if chars.get(k) == Some(&'†') || (j > unit_start && chars.get(j) == Some(&'†')) {
                continue;
            }
            let negative = start > 0 && matches!(chars[start - 1], '−' | '-');
            let digits: String = chars[start..k].iter().collect();
            let Ok(v) = digits.parse::<f64>() else {
                continue;
            };
            out.push(QuotedNumber {
                line: i + 1,
                text: format!("{}{digits}", if negative { "−" } else { "" }),
                value: if negative { -v } else { v },
                decimals: k - frac_start,
            });
        }
    }
    out
}

/// Directories of a report that hold data, not tables: per-window predictions, trajectories,
/// copied inputs (thousands of numbers among which any quote would find a match).
const NOT_TABLES: [&str; 4] = ["predictions", "trajectories", "inputs", "figures"];

/// Every numeric cell of the report's CSV tables under `dir` (recursively, sub-reports
/// included, `NOT_TABLES` skipped).
pub fn table_values(dir: &Path) -> Result<Vec<f64>> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let entries = std::fs::read_dir(&d).map_err(|e| ExpError::io(&d, e))?;
        for e in entries {
            let p = e.map_err(|e| ExpError::io(&d, e))?.path();
            if p.is_dir() {
                if !p
                    .file_name()
                    .is_some_and(|n| NOT_TABLES.iter().any(|x| n == *x))
                {
                    stack.push(p);
                }
            } else if p.extension().is_some_and(|x| x == "csv") {
                let text = std::fs::read_to_string(&p).map_err(|e| ExpError::io(&p, e))?;
                for line in text.lines().skip(1) {
                    out.extend(csv_numbers(line));
                }
            }
        }
    }
    Ok(out)
}

/// The numeric fields of one CSV line (quoted text fields skipped).
fn csv_numbers(line: &str) -> Vec<f64> {
    let mut out = Vec::new();
    let mut field = String::new();
    let mut quoted = false;
    for c in line.chars().chain(std::iter::once(',')) {
        match c {
            '"' => quoted = !quoted,
            ',' if !quoted => {
                if let Ok(v) = field.trim().parse::<f64>() {
                    out.push(v);
                }
                field.clear();
            }
            _ => field.push(c),
        }
    }
    out
}

/// Whether `n` is one of `values` as printed: equal after rounding to its decimals (either
/// sign: a text says "a −0.31 m error" or "0.31 m too low").
pub fn is_supported(n: &QuotedNumber, values: &[f64]) -> bool {
    let half = 0.5 * 10f64.powi(-(n.decimals as i32)) + 1e-9;
    values
        .iter()
        .any(|v| (v - n.value).abs() <= half || (v.abs() - n.value.abs()).abs() <= half)
}

/// The numbers of `text_file` that no CSV under `report_dir` holds.
pub fn unsupported_numbers(text_file: &Path, report_dir: &Path) -> Result<Vec<Unsupported>> {
    let text = std::fs::read_to_string(text_file).map_err(|e| ExpError::io(text_file, e))?;
    let values = table_values(report_dir)?;
    let lines: Vec<&str> = text.lines().collect();
    Ok(quoted_numbers(&text)
        .into_iter()
        .filter(|n| !is_supported(n, &values))
        .map(|n| Unsupported {
            file: text_file.to_path_buf(),
            context: lines[n.line - 1].trim().chars().take(160).collect(),
            number: n,
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_outside_code_and_marks_are_found_with_their_decimals() {
        let text = "mean 0.169 m against 0.181 m (−0.31 m on y), ratio 0.93×\n\
                    `--stride-s 0.2` and 12.5† from elsewhere; burn 0.22.1, seed 4, 7.81.\n\
                    marked after the unit: 0.0037 rad† and 0.4†°\n\
                    ```\ncargo run -- 3.14\n```\nfile a_1.5 and 2026-12-24, t = 2.0 s";
        let n = quoted_numbers(text);
        let texts: Vec<&str> = n.iter().map(|q| q.text.as_str()).collect();
        assert_eq!(texts, ["0.169", "0.181", "−0.31", "0.93", "7.81", "2.0"]);
        assert_eq!(n[0].decimals, 3);
        assert_eq!(n[2].value, -0.31);
        assert_eq!(n[5].line, 7);
    }

    #[test]
    fn a_number_is_supported_only_by_a_table_value_that_prints_as_it() {
        let q = |text: &str| quoted_numbers(text).remove(0);
        let values = csv_numbers("\"a, b\",0.16914,-0.3102,abc,12");
        assert_eq!(values, [0.16914, -0.3102, 12.0]);
        assert!(is_supported(&q("0.169"), &values));
        assert!(is_supported(&q("0.17"), &values));
        assert!(!is_supported(&q("0.168"), &values));
        assert!(is_supported(&q("−0.31"), &values));
        assert!(is_supported(&q("0.31"), &values));
        assert!(is_supported(&q("12.0"), &values));
        assert!(!is_supported(&q("12.1"), &values));
    }
}
