//! The blackout-length sweep ([`super::SWEEP_LENGTHS_S`]): camera blackouts of 0–16 s
//! starting where Table III's start, for the baseline, the oracle, the paper and the body
//! network: where a learned factor starts to pay. One table, one figure and the body
//! network's goals, computed from the table's numbers.
//!
//! Runs go through [`crate::runs`]; must not choose the rows (the module's
//! [`super::sweep_rows`]).

use super::{
    SWEEP_LENGTHS_S, StudyOptions, StudyRow, avg, ensure, failed_runs_text, ground_truths,
    mean_ape, ratio, request, sweep_rows, sweep_tag,
};
use crate::error::Result;
use crate::figures::{self, LogLineSeries, LogLinesFigure};
use crate::inputs::RunInputs;
use crate::report::tables::{Cell, Column, Table};
use crate::report::writer::Report;
use crate::runs::{self, RunRequest, Variant, count_ran};

/// Mean APE per sweep row, blackout length and sequence: `grid[row][length][sequence]`.
type Grid = Vec<Vec<Vec<Option<f64>>>>;

/// The blackout-length sweep section: runs, table, figure and the body network's goals.
pub fn add_blackout_sweep(
    report: &mut Report,
    inputs: &RunInputs,
    opts: &StudyOptions,
) -> Result<()> {
    let rows = sweep_rows(&inputs.weights, opts.body_weights.as_deref());
    let mut reqs = Vec::new();
    for row in &rows {
        for seq in &inputs.sequences {
            for &l in &SWEEP_LENGTHS_S {
                reqs.push(sweep_request(inputs, row, seq, l)?);
            }
        }
    }
    let records = ensure(inputs, &reqs)?;
    if let Some(r) = &records {
        let ran = count_ran(r);
        report.text(&format!(
            "{} estimator runs ({ran} ran here, {} re-used). Each blackout starts where the sequence's Table III blackout starts and lasts 0 (none), {} s; a blackout may run past the network-active first two thirds of a sequence (indoor_forward_9: 19.2 s), after which no learned factor helps.{}",
            r.len(),
            r.len() - ran,
            SWEEP_LENGTHS_S[1..]
                .iter()
                .map(|l| l.to_string())
                .collect::<Vec<_>>()
                .join(", "),
            failed_runs_text(r)
        ));
    }
    let mut t = sweep_table_header(inputs);
    let grid = sweep_grid(inputs, &rows)?;
    fill_sweep_table(&mut t, &rows, &grid, report.is_simulated())?;
    report.add_table(&t)?;
    plot_sweep(report, &inputs.sequences, &rows, &grid)?;
    add_goals(report, inputs, &rows, &grid);
    Ok(())
}

/// A blackout of `length_s` from the start of the sequence's Table III blackout, tagged
/// `bo<length>s`; `None` for length 0.
fn sweep_blackout(
    inputs: &RunInputs,
    seq: &str,
    length_s: f64,
) -> Result<Option<(f64, f64, String)>> {
    if length_s == 0.0 {
        return Ok(None);
    }
    let (a, _) = runs::blackout_of(seq, &inputs.blackouts)?;
    Ok(Some((a, a + length_s, sweep_tag(length_s))))
}

/// The run of `row` on `seq` with a blackout of `length_s` (0 = none).
fn sweep_request(
    inputs: &RunInputs,
    row: &StudyRow,
    seq: &str,
    length_s: f64,
) -> Result<RunRequest> {
    let b = sweep_blackout(inputs, seq, length_s)?;
    Ok(request(
        row,
        seq,
        b.as_ref().map(|(a, e, t)| (*a, *e, t.as_str())),
    ))
}

/// The sweep table's columns: mode, blackout, one per sequence, mean, ratio to the baseline.
fn sweep_table_header(inputs: &RunInputs) -> Table {
    let mut cols = vec![
        Column::text("mode", "Mode"),
        Column::number("blackout_s", "Blackout", "s", 0),
    ];
    for seq in &inputs.sequences {
        cols.push(Column::number(
            &format!("{seq}_mean_ape_m"),
            &format!("{seq} mean APE"),
            "m",
            3,
        ));
    }
    cols.push(Column::number("mean_ape_m", "Mean", "m", 3));
    cols.push(Column::number("ratio_to_baseline", "× baseline", "", 2));
    for seq in &inputs.sequences {
        cols.push(Column::number(
            &format!("{seq}_ratio_to_baseline"),
            &format!("{seq} × baseline"),
            "",
            2,
        ));
    }
    Table::new(
        "blackout_sweep",
        "Blackout-length sweep — mean APE against blackout length",
        cols,
    )
    // [row][length] → per-sequence APE.
}

/// Every run's mean APE, `[row][length][sequence]`.
fn sweep_grid(inputs: &RunInputs, rows: &[StudyRow]) -> Result<Grid> {
    let gt = ground_truths(inputs)?;
    let mut grid: Vec<Vec<Vec<Option<f64>>>> = Vec::new();
    for row in rows {
        let mut per_len = Vec::new();
        for &l in &SWEEP_LENGTHS_S {
            let mut v = Vec::new();
            for seq in &inputs.sequences {
                v.push(mean_ape(inputs, &gt, &sweep_request(inputs, row, seq, l)?)?);
            }
            per_len.push(v);
        }
        grid.push(per_len);
    }
    Ok(grid)
}

/// One table row per sweep row and length.
fn fill_sweep_table(t: &mut Table, rows: &[StudyRow], grid: &Grid, simulated: bool) -> Result<()> {
    for (r, row) in rows.iter().enumerate() {
        for (k, &l) in SWEEP_LENGTHS_S.iter().enumerate() {
            let mut cells: Vec<Cell> = vec![row.label.into(), l.into()];
            cells.extend(grid[r][k].iter().map(|v| Cell::from(*v)));
            let m = avg(&grid[r][k]);
            cells.push(m.into());
            cells.push(ratio(m, avg(&grid[0][k])).into());
            for (v, b) in grid[r][k].iter().zip(&grid[0][k]) {
                cells.push(ratio(*v, *b).into());
            }
            t.push_row(cells)?;
        }
    }
    if simulated {
        t.mark_simulated();
    }
    t.note("Mean APE of each run (SE(3)-aligned); Mean = over the sequences; × baseline = Mean / the baseline's Mean at the same length; SEQ × baseline = the sequence's APE / the baseline's on it.");
    Ok(())
}

/// The sweep figure: mean APE against blackout length, one line per mode.
fn plot_sweep(
    report: &mut Report,
    inputs_sequences: &[String],
    rows: &[StudyRow],
    grid: &Grid,
) -> Result<()> {
    let series: Vec<LogLineSeries> = rows
        .iter()
        .enumerate()
        .map(|(r, row)| LogLineSeries {
            name: row.label.to_string(),
            points: SWEEP_LENGTHS_S
                .iter()
                .enumerate()
                .map(|(k, &l)| (l, avg(&grid[r][k]).unwrap_or(f64::NAN)))
                .collect(),
            connect: true,
            dashed: row.variant == Variant::Baseline,
            no_markers: false,
            color: None,
            members: (0..inputs_sequences.len())
                .map(|j| {
                    SWEEP_LENGTHS_S
                        .iter()
                        .enumerate()
                        .filter_map(|(k, &l)| grid[r][k][j].map(|v| (l, v)))
                        .collect()
                })
                .collect(),
        })
        .collect();
    let name = "blackout_sweep.png";
    figures::plot_log_lines(
        &report.figure_path(name),
        &LogLinesFigure {
            title: "Camera blackout length against mean APE",
            subtitle: Some(
                "filled = mean over the test sequences (value beside it), hollow = one sequence; blackouts start where Table III's do",
            ),
            x_desc: "blackout length [s]",
            y_desc: "mean APE [m] (log scale)",
            x_categories: None,
            series: &series,
            member_names: inputs_sequences,
            value_labels: true,
            shade_x: None,
            mark_x: None,
            simulated: report.is_simulated(),
        },
    )?;
    report.add_figure(
        name,
        "mean APE over the test sequences against the camera-blackout length, one line per mode (baseline dashed), each sequence's value as a hollow marker of the mode's colour (one shape per sequence)",
    )?;
    Ok(())
}

/// The body network's goals, computed, not tuned for: no worse than 1.05 × the baseline
/// without blackout on each sequence, and below the baseline on average from 4-s blackouts.
fn add_goals(report: &mut Report, inputs: &RunInputs, rows: &[StudyRow], grid: &Grid) {
    if let Some(b) = rows.iter().position(|r| r.tag == "body-cal") {
        let mut lines = Vec::new();
        let per_seq: Vec<String> = inputs
            .sequences
            .iter()
            .enumerate()
            .map(|(s, seq)| match (grid[b][0][s], grid[0][0][s]) {
                (Some(x), Some(y)) => format!(
                    "{seq} ×{:.2} ({})",
                    x / y,
                    if x <= 1.05 * y { "met" } else { "missed" }
                ),
                _ => format!("{seq} missing"),
            })
            .collect();
        lines.push(format!(
            "- Goal: body calibrated ≤ 1.05 × baseline mean APE on each sequence without blackout — {}.",
            per_seq.join(", ")
        ));
        for (k, &l) in SWEEP_LENGTHS_S
            .iter()
            .enumerate()
            .filter(|(_, l)| **l >= 4.0)
        {
            if let (Some(x), Some(y)) = (avg(&grid[b][k]), avg(&grid[0][k])) {
                lines.push(format!(
                    "- Goal: body calibrated below the baseline on average with a {l} s blackout — {x:.3} m vs {y:.3} m (×{:.2}): {}.",
                    x / y,
                    if x < y { "met" } else { "missed" }
                ));
            }
        }
        report.text(&lines.join("\n"));
    }
}
