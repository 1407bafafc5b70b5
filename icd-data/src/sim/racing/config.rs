//! Settings of the built-in lap generator ([`RacingConfig`]): flyability limits, the rotor drag
//! identified from the real ground truth ([`RotorDragConfig`]), the lap-to-lap variation
//! measured on the real lap flights ([`LapVariationConfig`]) and the heading lead. Each default
//! states where its value was measured.
//!
//! Serializable settings only (read from `sim.toml`, written to `sim.json`); it must not
//! compute anything beyond picking a value per environment.

use super::catalogue::Environment;
use serde::{Deserialize, Serialize};

/// Settings of the built-in generator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RacingConfig {
    /// Candidate lap shapes drawn per sequence; the one closest to the real envelope is kept.
    /// 64: enough for a close fit and for a flyable lap on slow sequences, cheap (each
    /// candidate is scored at 25 Hz over the sequence).
    pub candidate_shapes: usize,
    /// Height of the lowest point of the lap above the floor / ground \[m\]. Racing gates put
    /// the lowest passes ~0.5 m above the floor.
    pub min_height_m: f64,
    /// Smallest allowed horizontal speed \[m/s\]: the heading follows the horizontal velocity,
    /// which is undefined at hover; a racing lap never stops (slow turns keep the yaw rate
    /// bounded, and the envelope score rejects laps whose yaw rate spikes).
    pub min_horizontal_speed_m_s: f64,
    /// Smallest allowed mass-normalised collective thrust \[g\]: a quadrotor cannot pull down,
    /// and the thrust axis is undefined in free fall.
    pub min_thrust_g: f64,
    /// Largest allowed mass-normalised collective thrust \[g\]: racing quadrotors have a
    /// thrust-to-weight ratio of ~4–8; 5 g keeps every lap flyable.
    pub max_thrust_g: f64,
    /// Linear rotor drag identified from the real ground truth.
    pub rotor_drag: RotorDragConfig,
    /// Lap-to-lap variation measured on the real lap flights.
    pub lap_variation: LapVariationConfig,
    /// How far the heading leads the course \[s\]: body x points along the horizontal chord to
    /// the position `2 · heading_lead_s` later, which on a turn of course rate χ̇ leads the
    /// velocity direction by `heading_lead_s · χ̇` (the chord of an arc points along the tangent
    /// at its middle). Measured (`icd-data identify-laps`, lap flights indoor_forward_3, 6, 9, 10
    /// pooled): the real sideslip ψ − χ follows the course rate with a slope of 0.38 s
    /// (correlation 0.81; sideslip std 27°): FPV pilots turn the camera into a turn before the
    /// velocity follows. 0 makes body x follow the horizontal velocity.
    pub heading_lead_s: f64,
}

/// Linear rotor drag `D = diag(d_x, d_y, d_z)` \[1/s\] in the body frame (Faessler et al. RA-L
/// 2018): `a = −g e_z + c R e_z − R D Rᵀ v`. Values from `icd-data identify-drag --trajectories
/// ../shared/data/uzh-fpv-gt` (the least-squares line of body specific force on body
/// velocity, [`crate::sim::identify`]), pooled over the real sequences of each environment: the
/// pool of all 16 sequences (d_x 0.301, d_y 0.346) mixes indoor flights with faster outdoor
/// ones whose linear slope along x is larger (the slope grows with speed), and would put
/// indoor_forward_9's x slope 28 % off. `d_z = 0`: not identifiable (unknown thrust) and
/// without effect on the simulated IMU.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RotorDragConfig {
    /// Indoor sequences (12 real flights pooled, 453 s): R² 0.77 (x), 0.78 (y).
    pub indoor_1_s: [f64; 3],
    /// Outdoor sequences (4 real flights pooled, 166 s): R² 0.86 (x), 0.95 (y).
    pub outdoor_1_s: [f64; 3],
}

impl Default for RotorDragConfig {
    fn default() -> Self {
        RotorDragConfig {
            indoor_1_s: [0.252, 0.383, 0.0],
            outdoor_1_s: [0.372, 0.315, 0.0],
        }
    }
}

impl RotorDragConfig {
    /// The coefficients of an environment.
    pub fn for_environment(&self, env: Environment) -> [f64; 3] {
        match env {
            Environment::Indoor => self.indoor_1_s,
            Environment::Outdoor => self.outdoor_1_s,
        }
    }
}

/// How much successive laps differ, as measured by `icd-data identify-laps --trajectories
/// ../shared/data/uzh-fpv-gt --sequences indoor_forward_3,5,6,7,9,10` ([`crate::sim::identify`]):
/// the real lap flights among them (indoor_forward_3, 6, 9, 10; 5 has no repeated lap and 7
/// is free flight, 39 % of it matched) pooled, take-off lap excluded. The generator sizes its
/// lap deformation so that `realization_margin` × these are the expected RMS differences
/// between successive laps at matched phase, and its pace terms to the lap-time spread.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LapVariationConfig {
    /// RMS horizontal distance between a point of a lap and the closest point of the next lap
    /// \[m\] (real: 0.625; per flight 0.50–1.09).
    pub horizontal_m: f64,
    /// RMS vertical distance between them \[m\] (real: 0.408; per flight 0.36–0.49).
    pub vertical_m: f64,
    /// Relative standard deviation of the time from a point of a lap to the matched point of
    /// the next (real: 0.032), the pilot's lap-to-lap pace. The pace terms are sized to it
    /// alone; the relative speed difference at matched phase (real RMS 0.174) needs no term of
    /// its own: the deformation moves the matched point along a lap whose speed changes with
    /// curvature, which gives the built-in laps more than that already (measured 0.19–0.22
    /// with the pace terms off).
    pub lap_time_rel_std: f64,
    /// Range of the fractional cycles per lap of each deformation and pace term: a term at
    /// `k + μ` cycles per lap shifts by the phase 2πμ from one lap to the next, so it changes
    /// every lap (μ ∉ {0, 1}) without repeating within a few laps. \[0.3, 0.7\] keeps
    /// |sin πμ| ≥ 0.81: every term contributes to the lap-to-lap difference.
    pub detune_range: [f64; 2],
    /// Deformation terms per axis, at k + μ cycles per lap for k = 0 … n − 1. Four, like the
    /// base lap's harmonics 1–3 plus a slow drift of the whole lap (k = 0).
    pub deformation_terms: usize,
    /// Factor on `horizontal_m` and `vertical_m` for the expected deformation: the spread a
    /// sequence actually shows (2–6 laps of four quasi-periodic terms, measured by the same
    /// closest-point matching) scatters by about ±10 % around its expected value, and the
    /// built-in laps must vary at least as much as the real ones. 1.15: the pooled spread of
    /// the 16 built-in sequences comes out 12 % above the real one.
    pub realization_margin: f64,
    /// Pace terms, at k + μ cycles per lap for k = 0 … n − 1.
    pub pace_terms: usize,
}

impl Default for LapVariationConfig {
    fn default() -> Self {
        LapVariationConfig {
            horizontal_m: 0.625,
            vertical_m: 0.408,
            lap_time_rel_std: 0.032,
            detune_range: [0.3, 0.7],
            deformation_terms: 4,
            realization_margin: 1.15,
            pace_terms: 3,
        }
    }
}

impl Default for RacingConfig {
    fn default() -> Self {
        RacingConfig {
            candidate_shapes: 64,
            min_height_m: 0.5,
            min_horizontal_speed_m_s: 0.5,
            min_thrust_g: 0.3,
            max_thrust_g: 5.0,
            rotor_drag: RotorDragConfig::default(),
            lap_variation: LapVariationConfig::default(),
            heading_lead_s: 0.38,
        }
    }
}
