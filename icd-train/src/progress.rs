//! Progress reporting: indicatif bars on a terminal, plain lines otherwise.
//!
//! On a terminal there is one bar over epochs (with the last losses and the learning rate) and
//! one per epoch over batches. indicatif hides its bars when stderr is not a terminal (CI logs,
//! pipes), so then one plain line per epoch is printed to stderr instead.

use std::io::IsTerminal;

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

/// How to report progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProgressMode {
    /// Bars when stderr is a terminal, else plain lines.
    Auto,
    /// Plain lines on stderr.
    Lines,
    /// Nothing (tests).
    Silent,
}

/// One line of per-epoch progress.
#[derive(Debug, Clone)]
pub struct EpochLine {
    pub epoch: usize,
    pub epochs: usize,
    pub phase: usize,
    pub train_loss: f64,
    pub val_loss: f64,
    pub val_l1: f64,
    pub lr: f64,
    pub seconds: f64,
    pub note: String,
}

impl EpochLine {
    fn text(&self) -> String {
        format!(
            "epoch {}/{} phase {} train {:.5} val {:.5} (val L1 {:.4} m) lr {:.2e} {:.1}s{}",
            self.epoch,
            self.epochs,
            self.phase,
            self.train_loss,
            self.val_loss,
            self.val_l1,
            self.lr,
            self.seconds,
            self.note
        )
    }
}

pub struct Progress {
    mode: ProgressMode,
    multi: Option<MultiProgress>,
    epochs_bar: Option<ProgressBar>,
    batch_bar: Option<ProgressBar>,
}

impl Progress {
    pub fn new(mode: ProgressMode, first_epoch: usize, epochs: usize) -> Self {
        let bars = mode == ProgressMode::Auto && std::io::stderr().is_terminal();
        let mode = if mode == ProgressMode::Auto && !bars {
            ProgressMode::Lines
        } else {
            mode
        };
        if !bars {
            return Self {
                mode,
                multi: None,
                epochs_bar: None,
                batch_bar: None,
            };
        }
        let multi = MultiProgress::new();
        let bar = multi.add(ProgressBar::new(epochs as u64));
        if let Ok(style) = ProgressStyle::with_template(
            "{prefix:>7} [{elapsed_precise}] {bar:30.cyan/blue} {pos}/{len} epochs {msg} (eta {eta})",
        ) {
            bar.set_style(style.progress_chars("=>-"));
        }
        bar.set_prefix("train");
        bar.set_position(first_epoch.saturating_sub(1) as u64);
        Self {
            mode,
            multi: Some(multi),
            epochs_bar: Some(bar),
            batch_bar: None,
        }
    }

    pub fn start_epoch(&mut self, epoch: usize, batches: usize) {
        if let Some(multi) = &self.multi {
            let bar = multi.add(ProgressBar::new(batches as u64));
            if let Ok(style) = ProgressStyle::with_template(
                "{prefix:>7} {bar:30.green/white} {pos}/{len} batches {msg}",
            ) {
                bar.set_style(style.progress_chars("=>-"));
            }
            bar.set_prefix(format!("ep {epoch}"));
            self.batch_bar = Some(bar);
        }
    }

    pub fn batch_done(&self, loss: f64) {
        if let Some(bar) = &self.batch_bar {
            bar.set_message(format!("loss {loss:.5}"));
            bar.inc(1);
        }
    }

    pub fn end_epoch(&mut self, line: &EpochLine) {
        if let Some(bar) = self.batch_bar.take() {
            bar.finish_and_clear();
        }
        match self.mode {
            ProgressMode::Silent => {}
            ProgressMode::Lines => eprintln!("{}", line.text()),
            ProgressMode::Auto => {
                if let Some(bar) = &self.epochs_bar {
                    bar.set_message(format!(
                        "train {:.4} val {:.4} lr {:.1e}",
                        line.train_loss, line.val_loss, line.lr
                    ));
                    bar.inc(1);
                    if !line.note.is_empty() {
                        bar.println(line.text());
                    }
                }
            }
        }
    }

    /// A message that must be seen (not hidden by a bar).
    pub fn message(&self, text: &str) {
        match (&self.mode, &self.epochs_bar) {
            (ProgressMode::Silent, _) => {}
            (_, Some(bar)) => bar.println(text),
            _ => eprintln!("{text}"),
        }
    }

    pub fn finish(&mut self) {
        if let Some(bar) = self.batch_bar.take() {
            bar.finish_and_clear();
        }
        if let Some(bar) = self.epochs_bar.take() {
            bar.finish();
        }
    }
}
