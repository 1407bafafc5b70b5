//! # icd-model — the ICD-Net network (Burn)
//!
//! Owns the network definition and its `Config`, the loss terms of the paper and the inference
//! API that loads exported weights. It must not read datasets or run training loops.
//!
//! * [`model`]: [`IcdNetConfig`] and the [`IcdNet`] module (conv branches as one matmul, FC1 →
//!   LayerNorm → FC2, velocity and log-variance heads).
//! * [`loss`]: L1 displacement, velocity smoothness, Gaussian NLL, log-variance regularisation,
//!   the weighted total, and the [`LossReduction`] choice (means by default, see its docs).
//! * [`export`]: the on-disk format of trained weights (`model.bpk` + `metadata.json`).
//! * [`inference`]: [`IcdNetPredictor`], raw IMU windows in, displacement and variance out.
//! * [`fast`]: [`FastForward`], the batch-1 forward pass (host loops, FC1 as a packed AVX2/FMA
//!   product over two threads) the predictor uses for single windows (same function, tested
//!   against the module).
//! * [`backend`]: run-time choice among the compiled Burn CPU backends.

pub mod backend;
pub mod error;
pub mod export;
pub mod fast;
pub mod inference;
pub mod loss;
pub mod model;

pub use backend::BackendKind;
pub use error::{ModelError, Result};
pub use export::{ExportMetadata, Normalization};
pub use fast::FastForward;
pub use inference::{IcdNetPredictor, Prediction};
pub use loss::{LossReduction, LossTerms, LossWeights};
pub use model::{IMU_CHANNELS, IcdNet, IcdNetConfig, IcdNetOutput};
