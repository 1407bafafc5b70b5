//! Report writing: the report directory writer, what a report states about its inputs, the
//! table model and the paper's tables, the sections the subcommands assemble, and the
//! runtime measurements.
//!
//! * [`writer`]: report directory (README with provenance, tables, figure links).
//! * [`context`]: the dataset, the weights and the commands that regenerate a report.
//! * [`tables`]: table model, Tables I–III and the uncertainty table; markdown/CSV/JSON.
//! * [`sections`]: the sections of the table and figure reports (one file per section).
//! * [`quoted`]: the check that a hand-written text quotes the report's own tables.
//! * [`runtime`]: wall-clock and CPU time of the report's steps (Linux `/proc`).
//!
//! Sections compute nothing themselves: they call [`crate::evaluation`] and
//! [`crate::figures`] and put the results into a [`Report`].

pub mod context;
pub mod quoted;
pub mod runtime;
pub mod sections;
pub mod tables;
pub mod writer;

pub use writer::{Provenance, Report};
