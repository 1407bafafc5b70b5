//! # experiments — the paper's tables and figures
//!
//! Owns APE (evo-compatible), table arithmetic, figures and report generation. It sits at the
//! end of the data flow and only consumes the other crates.
