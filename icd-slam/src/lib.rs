//! # icd-slam — sliding-window visual-inertial estimator with ICD-Net factors
//!
//! Owns IMU preintegration, factors, the sliding-window solver, marginalization,
//! initialization, the learned velocity factors and the runner. Reads data through `icd-data`
//! and the network through `icd-model`'s inference API; never reaches into training.
