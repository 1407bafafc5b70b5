//! # icd-model — the ICD-Net network (Burn)
//!
//! Owns the network definition and its `Config`, the loss terms of the paper and the inference
//! API that loads exported weights. It must not read datasets or run training loops.
//!
//! * [`model`]: [`IcdNetConfig`] (with the [`Formulation`], `paper` or `body`) and the [`IcdNet`]
//!   module (conv branches as one matmul, FC1 → LayerNorm → FC2, velocity and log-variance heads).
//! * [`loss`]: L1 displacement, velocity smoothness, Gaussian NLL, log-variance regularisation,
//!   the weighted total, and the [`LossReduction`] choice (means by default, see its docs).
//! * [`export`]: the on-disk format of trained weights (`model.bpk` + `metadata.json`, with the
//!   variance calibration).
//! * [`body`]: the `body` formulation's gravity-direction channels, from a window's gyro and
//!   the orientation at its end (shared by training and inference).
//! * [`inference`]: [`IcdNetPredictor`], raw IMU windows (and, for `body`, the orientation at
//!   the window's end) in, displacement and calibrated or raw variance out.
//! * [`fast`]: [`FastForward`], the batch-1 forward pass (host loops, FC1 as a packed AVX2/FMA
//!   product over two threads) the predictor uses for single windows (same function, tested
//!   against the module).
//! * [`backend`]: run-time choice among the compiled Burn CPU backends.

pub mod backend;
pub mod body;
pub mod error;
pub mod export;
pub mod fast;
pub mod inference;
pub mod loss;
pub mod model;

pub use backend::BackendKind;
pub use error::{ModelError, Result};
pub use export::{ExportMetadata, Normalization, VarianceCalibration};
pub use fast::FastForward;
pub use inference::{BodyWindow, IcdNetPredictor, OutputFrame, Prediction, Sigma};
pub use loss::{LossReduction, LossTerms, LossWeights};
pub use model::{
    Formulation, GRAVITY_CHANNELS, GravityInput, IMU_CHANNELS, IcdNet, IcdNetConfig, IcdNetOutput,
};
