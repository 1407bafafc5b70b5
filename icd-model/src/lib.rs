//! # icd-model — the ICD-Net network (Burn)
//!
//! Owns the network definition and its `Config`, the loss terms of the paper and the inference
//! API that loads exported weights. It must not read datasets or run training loops.
