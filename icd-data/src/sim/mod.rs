//! The simulator: trajectories (built-in racing laps or splines fitted to real ground truth),
//! the IMU and camera sensor models, and `synth`, which writes UZH-FPV-layout directories.
//! Everything it writes is labelled simulated.

// `!(x > 0.0)` is deliberate throughout: it also rejects NaN, which `x <= 0.0` would let pass.
// Index loops mirror the formulas (basis index j of control i + j) and read better than zips.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

pub mod camera;
pub mod cli;
pub mod imu_model;
pub mod racing;
pub mod spline;
pub mod synth;
pub mod trajectory;
