//! The catalogue of the 16 real UZH-FPV sequences with ground truth: name, exact duration,
//! environment, camera rig and the motion envelope (speed, acceleration, rate and extent
//! statistics of the real flight) that a built-in lap is fitted into.
//!
//! Pure data and name lookups; it must not generate, fit or sample laps.

use serde::{Deserialize, Serialize};

/// Where a sequence was flown: decides the scene (landmark map) and the exposure time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Environment {
    /// The UZH-FPV hangar: a closed room, landmarks on floor, walls and ceiling.
    Indoor,
    /// The outdoor field: ground plane, sparse structures and a distant tree line.
    Outdoor,
}

/// Camera mounting of the sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraRig {
    /// Optical axis along the body x axis (forward), image x to the right.
    Forward,
    /// Optical axis pitched 45° down from body x. Measured on the real data: the Davis frame's
    /// z axis expressed in the Snapdragon body frame is (0.713, −0.013, −0.701) on indoor_45_4
    /// and (0.993, −0.112, −0.019) on indoor_forward_3.
    Down45,
}

impl Environment {
    /// From a UZH-FPV sequence name (`indoor_…` / `outdoor_…`).
    pub fn from_name(name: &str) -> Self {
        if name.starts_with("outdoor") {
            Environment::Outdoor
        } else {
            Environment::Indoor
        }
    }
}

impl CameraRig {
    /// From a UZH-FPV sequence name (`…_45_…` / `…_forward_…`).
    pub fn from_name(name: &str) -> Self {
        if name.contains("_45") {
            CameraRig::Down45
        } else {
            CameraRig::Forward
        }
    }
}

/// Motion statistics of a real sequence (finite differences of the v3 ground truth at 500 Hz,
/// table in `../shared/data/README.md`): the envelope the built-in lap is fitted into.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MotionEnvelope {
    pub max_speed_m_s: f64,
    pub mean_speed_m_s: f64,
    pub p99_acc_m_s2: f64,
    pub p99_gyro_rad_s: f64,
    /// Bounding-box extent x × y × z \[m\].
    pub extent_m: [f64; 3],
}

/// One real sequence: name, exact ground-truth duration and motion statistics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SequenceSpec {
    pub name: &'static str,
    /// `t_last − t_first` of the real v3 ground truth \[s\].
    pub duration_s: f64,
    pub envelope: MotionEnvelope,
}

impl SequenceSpec {
    pub fn environment(&self) -> Environment {
        Environment::from_name(self.name)
    }
    pub fn rig(&self) -> CameraRig {
        CameraRig::from_name(self.name)
    }
}

const fn spec(
    name: &'static str,
    duration_s: f64,
    max_speed_m_s: f64,
    mean_speed_m_s: f64,
    p99_acc_m_s2: f64,
    p99_gyro_rad_s: f64,
    extent_m: [f64; 3],
) -> SequenceSpec {
    SequenceSpec {
        name,
        duration_s,
        envelope: MotionEnvelope {
            max_speed_m_s,
            mean_speed_m_s,
            p99_acc_m_s2,
            p99_gyro_rad_s,
            extent_m,
        },
    }
}

/// The 16 UZH-FPV sequences with ground truth (durations sum to 618.968 s).
#[rustfmt::skip]
pub const UZH_FPV_SEQUENCES: [SequenceSpec; 16] = [
    // name, duration [s], max speed [m/s], mean speed [m/s], p99 |a| [m/s²], p99 |ω| [rad/s],
    // extent x y z [m]
    spec("indoor_forward_3",   49.498,   9.3,  5.6,  13.1,  3.2, [19.0, 14.0, 2.6]),
    spec("indoor_forward_5",   19.298,   4.7,  2.8,   3.3,  1.2, [19.0, 14.0, 1.9]),
    spec("indoor_forward_6",   30.198,  11.8,  6.9,  20.7,  4.1, [19.0, 16.0, 2.9]),
    spec("indoor_forward_7",   66.698,  12.1,  4.7,  17.4,  5.8, [21.0, 12.0, 3.4]),
    spec("indoor_forward_9",   28.798,   7.9,  4.3,   8.1,  2.0, [20.0, 12.0, 2.2]),
    spec("indoor_forward_10",  29.898,   8.5,  4.4,  11.5,  2.0, [19.0, 13.0, 2.2]),
    spec("indoor_45_2",        49.398,   7.0,  4.2,   7.5,  2.0, [22.0, 9.0, 2.1]),
    spec("indoor_45_4",        43.198,   5.9,  3.8,   6.4,  1.5, [21.0, 10.0, 2.0]),
    spec("indoor_45_9",        21.398,  10.4,  6.0,  17.2,  2.7, [21.0, 9.0, 2.7]),
    spec("indoor_45_12",       40.298,   4.1,  2.7,   3.6,  1.1, [21.0, 9.0, 2.0]),
    spec("indoor_45_13",       37.398,   7.7,  4.3,   8.2,  1.8, [21.0, 9.0, 2.1]),
    spec("indoor_45_14",       36.998,  11.7,  5.8,  17.2,  3.0, [21.0, 11.0, 1.9]),
    spec("outdoor_forward_1",  42.598,   8.4,  5.4,   8.6,  1.5, [32.0, 38.0, 4.9]),
    spec("outdoor_forward_3",  85.698,  11.3,  7.9,  12.2,  1.9, [32.0, 43.0, 4.8]),
    spec("outdoor_forward_5",  17.598,  20.4,  8.0,  11.7,  1.9, [46.0, 65.0, 4.8]),
    spec("outdoor_45_1",       19.998,  11.9,  6.6,  11.9,  2.1, [26.0, 32.0, 3.2]),
];

/// Looks a sequence up by name.
pub fn sequence_spec(name: &str) -> Option<&'static SequenceSpec> {
    UZH_FPV_SEQUENCES.iter().find(|s| s.name == name)
}
