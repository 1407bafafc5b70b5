//! Measurement sources of the learned factors: what a displacement measurement is, the trait
//! through which the network and the oracle plug into the runner identically, and the frame
//! alignment their world-frame measurements need.
//!
//! Owns [`DisplacementMeasurement`], [`MeasurementFrame`], the [`VelocityMeasurementSource`]
//! trait, [`frame_times_imu`] (the times a source will be asked about) and the sources:
//! * [`oracle`] — ground truth plus Gaussian noise of a stated σ, and a table of measurements
//!   recorded in advance;
//! * [`network`] — ICD-Net (icd-model inference) over the IMU log;
//! * [`alignment`] — the Procrustes rotation `R_W→SLAM` from rotation pairs.
//!
//! It must not build factors or weight measurements (`factors` does), decide when a
//! measurement enters the window (the estimator does) or when a source is queried (the runner
//! does).
//!
//! Reading of the paper: `d` is the network's displacement over the **1-s window ending at
//! frame i** (`Δt = 1 s`), with a per-axis variance `σ²_d`; the paper's network outputs it in
//! the ground-truth (gravity-aligned) world of its training data.

pub mod alignment;
pub mod network;
pub mod oracle;

pub use alignment::{WorldAlignment, procrustes_rotation, yaw_procrustes_rotation};
pub use oracle::{MeasurementTable, OracleKind, OracleVelocitySource};

use icd_data::Sequence;
use nalgebra::{UnitQuaternion, Vector3};

/// The frame a displacement measurement is expressed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MeasurementFrame {
    /// The ground-truth (gravity-aligned) world of the IMU data: the paper's network output. The
    /// runner maps it into the SLAM world with the Procrustes `R_W→SLAM`, which needs
    /// ground-truth rotations at run time.
    World,
    /// The body frame at the window's end, `R_endᵀ(p_end − p_start)`: needs no ground truth.
    Body,
}

/// One displacement measurement: over `[t_end − window_s, t_end]`, in `frame`, with per-axis
/// variance (in the same frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisplacementMeasurement {
    pub t_end: f64,
    pub window_s: f64,
    pub displacement_m: Vector3<f64>,
    pub variance_m2: Vector3<f64>,
    pub frame: MeasurementFrame,
}

/// Anything that yields displacement measurements for windows ending at a time: the network
/// (icd-model inference over the IMU log) or the oracle.
pub trait VelocityMeasurementSource {
    /// The measurement for the window ending at `t_end`, or `None` when unavailable (outside
    /// the data, or outside the interval where the network factors are active).
    fn measurement(&mut self, t_end: f64) -> Option<DisplacementMeasurement>;

    /// The measurement for the window ending at `t_end`, given the estimator's attitude of the
    /// body at `t_end` (`q_slam_body`: body → SLAM world, gravity-aligned like VINS's world,
    /// from the IMU propagation of the newest frame). A body-frame network needs it for its
    /// gravity input (icd-model's `predict_body_one`); sources that do not use it keep the
    /// default, [`measurement`](Self::measurement). The runner always calls this one.
    fn measurement_at_attitude(
        &mut self,
        t_end: f64,
        _q_slam_body: &UnitQuaternion<f64>,
    ) -> Option<DisplacementMeasurement> {
        self.measurement(t_end)
    }

    /// Told once by the runner, before the first query, which `t_end` interval it will query
    /// (`RunConfig::nn_active_fraction` of the IMU span). The runner gates its queries itself;
    /// a source may use this to bound precomputation. Default: ignored.
    fn set_active_interval(&mut self, _active: (f64, f64)) {}

    /// The frame of this source's measurements (decides whether the runner needs the
    /// ground-truth Procrustes alignment). Default: the paper's world frame.
    fn frame(&self) -> MeasurementFrame {
        MeasurementFrame::World
    }

    /// How this source uses ground truth while the estimator runs, for the run summary
    /// (`None`: it does not, e.g. the network).
    fn groundtruth_use(&self) -> Option<String> {
        None
    }
}

/// Frame times on the IMU clock (`t_imu = t_cam + timeshift_cam_imu`), computed exactly as the
/// runner computes them, so a source can precompute measurements for the times it will be
/// asked about (bitwise-equal keys). Empty without frames.
pub fn frame_times_imu(seq: &Sequence) -> Vec<f64> {
    let shift = seq.camera.as_ref().map_or(0.0, |c| c.timeshift_cam_imu_s);
    seq.frames
        .as_ref()
        .map_or_else(Vec::new, |f| f.iter().map(|f| f.t_s + shift).collect())
}
