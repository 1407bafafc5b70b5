//! Built-in drone-racing laps: the embedded default trajectories (no external files).
//!
//! Each of the 16 UZH-FPV sequences with ground truth gets a lap curve with the real
//! sequence's name and exact duration, flown repeatedly as on a race track. The lap is a
//! trigonometric series in a lap phase θ(t) (per axis): a closed base lap of harmonics 1–3,
//! whose shape is drawn from a per-sequence seed, plus the lap-to-lap variation measured on the
//! real lap flights ([`LapVariationConfig`]): deformation terms at k + μ cycles per lap
//! (k = 0…3, μ ∈ \[0.3, 0.7\]), which shift by 2πμ from one lap to the next, so no two laps are
//! the same, and a pace θ̇ = Ω(1 + Σ ε sin(ν t + φ)) with rates at k + μ cycles per lap
//! (k = 0…2). Everything is C^∞ with exact derivatives of every order (no joins between
//! laps), which the IMU needs: the accelerometer is a second and the gyroscope a third
//! derivative of position. The extent is fitted to the real sequence's over the flown
//! trajectory, Ω to its mean speed, and among a few candidate shapes the one whose max speed,
//! p99 ‖a‖ and p99 ‖ω‖ are closest to the real motion statistics (`../shared/data/README.md`)
//! is kept, so each simulated flight stays within the real sequence's envelope.
//!
//! Attitude follows quadrotor differential flatness with linear rotor drag (Faessler,
//! Franchi, Scaramuzza, RA-L 2018, arXiv 1712.02402, §IV; [`flat_attitude`]):
//! `a = −g e_z + c R e_z − R D Rᵀ v`, with D identified from the real ground truth
//! ([`RotorDragConfig`]), and the heading (body x) follows the horizontal velocity (an FPV
//! pilot flies where the camera looks). The accelerometer of such a lap reads
//! `c e_z − D v_body`: its horizontal axes carry the velocity, as a real quadrotor's do. The
//! body rate is computed analytically from the jerk and the acceleration.
//!
//! Files, one concern each: `catalogue` (the real sequences and their envelopes), `config`
//! (generator settings with their measured defaults), `lap` (the lap curve, its derivatives
//! and statistics), `flatness` (attitude, rate and thrust from the flat outputs), `flyable`
//! (certified laps, the [`Trajectory`](super::trajectory::Trajectory) of a lap) and `fitting`
//! (drawing a lap and fitting it to the envelope, [`build_lap`]). Every public item is
//! re-exported here, so `sim::racing::X` is the path to use.

mod catalogue;
mod config;
mod fitting;
mod flatness;
mod flyable;
mod lap;

pub use catalogue::{
    CameraRig, Environment, MotionEnvelope, SequenceSpec, UZH_FPV_SEQUENCES, sequence_spec,
};
pub use config::{LapVariationConfig, RacingConfig, RotorDragConfig};
pub use fitting::build_lap;
pub use flatness::{
    AttitudeAndRate, FlatOutputs, collective_thrust, flat_attitude, flat_attitude_with_heading,
};
pub use flyable::{FlyableLap, certify_attitude};
pub use lap::{LapStats, LapTrajectory, PaceTerm, ShapeTerm};

#[cfg(test)]
mod tests;
