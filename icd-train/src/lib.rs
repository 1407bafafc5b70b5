//! # icd-train — the paper's two-phase training
//!
//! Owns the training loop, schedules, checkpoints and weight export. Reads datasets through
//! `icd-data`, the network through `icd-model`; never depends on the estimator.
