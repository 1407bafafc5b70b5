//! The simulator: trajectories (built-in racing laps or splines fitted to real ground truth),
//! the IMU and camera sensor models, and `synth`, which writes UZH-FPV-layout directories.
//! Everything it writes is labelled simulated.

pub mod camera;
pub mod cli;
pub mod imu_model;
pub mod racing;
pub mod spline;
pub mod trajectory;
pub mod synth;
