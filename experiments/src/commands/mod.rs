//! The report subcommands: `table1`, `uncertainty`, `table2` / `table3` ([`single`]),
//! `figures` / `all` ([`full`]), `network` ([`network`]), `nn-correlation` ([`correlation`]:
//! the network's error correlation between overlapping validation windows) and `tracks`
//! ([`tracks`]: one frame with the front-end's tracks), `rendered` ([`rendered`]: the test
//! sequences rendered with motion blur, tracked from their images, the blur sweep) and
//! `faults` ([`faults`]: sensor faults injected into the test sequences).
//!
//! Each decides which sections its report has and in which order, and returns an
//! [`Outcome`]; the sections themselves are in [`crate::report::sections`]. Parsing the
//! command line is the binary's.

pub mod correlation;
pub mod faults;
pub mod full;
pub mod network;
pub mod rendered;
pub mod single;
pub mod tracks;

use std::path::PathBuf;

/// What a report subcommand produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub readme: PathBuf,
    /// Pieces that could not be produced (`(what, why)`); the command fails when non-empty.
    pub missing: Vec<(String, String)>,
}
