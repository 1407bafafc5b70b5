//! # icd-train — the paper's two-phase training
//!
//! Owns the training loop, schedules, checkpoints and weight export. Reads datasets through
//! `icd-data`, the network through `icd-model`; never depends on the estimator.
//!
//! * [`config`]: [`TrainConfig`](config::TrainConfig) (saved as `config.toml`) and the
//!   `paper` / `quick` / `smoke` / `body` / `body-quick` profiles.
//! * [`plateau`]: ReduceLROnPlateau with PyTorch semantics (Burn has none).
//! * [`data`]: normalised windows in memory; [`synthetic`]: analytic trajectories for tests.
//! * [`trainer`]: the loop (start / epoch / evaluation / export, one file each); [`checkpoint`]: resumable checkpoints;
//!   [`metrics`]: `metrics.csv`; [`progress`]: bars or plain lines.
//! * [`augment`]: per-window bias offsets, gravity tilt and noise for training batches;
//! * [`adamw`]: AdamW (PyTorch rule) fused into one host pass per parameter;
//! * [`request`]: [`TrainRequest`](request::TrainRequest), a training run as a typed library
//!   call (what the binary runs; experiments' `--train` calls it);
//! * [`bench`](mod@bench): the `bench` subcommand; [`cli`]: the command line.
//!
//! Run directory (default `runs/<profile>-seed<N>/`):
//!
//! ```text
//! config.toml                 the TrainConfig of the run
//! metrics.csv                 one row per epoch: lr, train/val loss per term, seconds
//! checkpoints/last/           model.bpk, optimizer.bin, state.json (resume point)
//! checkpoints/best/           model.bpk, state.json (best validation loss of the last phase)
//! export/                     model.bpk + metadata.json (what IcdNetPredictor::load reads)
//! summary.json                test/validation MAE, raw and calibrated coverage / mean d² / NLL
//! ```

pub mod adamw;
pub mod augment;
pub mod bench;
pub mod checkpoint;
pub mod cli;
pub mod config;
pub mod data;
pub mod dataset;
pub mod default_data;
pub mod error;
pub mod metrics;
pub mod plateau;
pub mod progress;
pub mod request;
pub mod synthetic;
pub mod trainer;

pub use error::{Result, TrainError};
