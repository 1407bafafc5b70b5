//! The constant rotation between an IMU and the body frame its ground truth describes.
//!
//! Most datasets give the pose of the IMU itself (UZH-FPV, EuRoC, the simulator): the rotation
//! is the identity. `ansfl-quadrotor`'s ground-truth attitude is the DJI airframe's (from its
//! compass heading, pitch and roll), its IMU an Xsens DOT whose mounting is not published. A
//! network that works in the IMU's body frame (the `body` formulation) needs the IMU's attitude
//! `R_world_imu = R_world_gt · R_gt_imu`; this module estimates the constant `R_gt_imu` from
//! the data, with two independent kinds of evidence:
//!
//! * **gyroscope**: over each ground-truth step `[t_k, t_k+1]` the ground truth's body-frame
//!   rotation increment `φ_gt = Log(R_kᵀ R_k+1)` equals `R_gt_imu · (φ_imu − b_g·Δt)`, where
//!   `φ_imu = Log(Π_j Exp(ω_j dt_j))` integrates the gyro (zero-order hold) and `b_g` is the
//!   gyro bias;
//! * **accelerometer**: the second difference of ground-truth positions over `L` is the
//!   triangle-weighted integral of the world acceleration (the Peano kernel of the second
//!   difference): `p(t) − 2p(t+L) + p(t+2L) = ∫ tri(s) a(s) ds`, `∫ tri = L²`, with
//!   `a = R_world_imu (f − b_a) + g`. Inside each ground-truth step, `R_world_imu(s)` is the
//!   ground truth at the step start carried to `s` by the gyro, so the 10-Hz attitude of a
//!   DJI log is never interpolated across the fast oscillations the IMU sees. This needs a
//!   horizontal acceleration as well as gravity to fix the rotation about the vertical.
//!
//! [`estimate_mounting`] fits the rotation (shared by all sequences) and a gyro and an
//! accelerometer bias per sequence by Gauss–Newton, three times: gyro residuals only,
//! accelerometer residuals only, and both (each kind weighted by the inverse square of its own
//! RMS after the separate fits). The gyro-only closed form (Wahba's problem by SVD) starts all
//! three. The angle between the gyro-only and accelerometer-only rotations is the honest
//! measure of how well the rotation is known. A scan of a constant IMU clock offset (gyro
//! residual against offset) shows whether the two streams are aligned in time; this module does
//! not apply an offset.
//!
//! It estimates, it does not change data: the result goes into
//! `WindowConfig::gt_imu_rotation_xyzw` (used by `icd-data windows`), chosen by the user.
//!
//! Files: this one holds the public types and [`estimate_mounting`]; `evidence` integrates the
//! IMU against the ground truth, `fit` holds the closed form and the Gauss–Newton fits, `clock`
//! the clock-offset scan, `cli` the `icd-data mounting` command.

use crate::error::{DataError, Result};
use crate::types::Sequence;
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// How a dataset's ground truth relates to its IMU, when it is not simply the IMU's own pose
/// on the IMU's clock: what `icd-data mounting --write FILE` writes and
/// `WindowConfig::gt_alignment` applies when cutting windows (TOML).
///
/// ```toml
/// rotation_gt_imu_xyzw = [-0.00198, 0.01253, 0.00849, 0.99988]
/// [imu_time_offset_s]
/// horizontal_path_1 = -0.689
/// ```
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundTruthAlignment {
    /// `R_gt_imu` as `[x, y, z, w]`: the IMU frame in the ground truth's body frame, so
    /// `R_world_imu = R_world_gt · R_gt_imu`. Absent = identity.
    #[serde(default)]
    pub rotation_gt_imu_xyzw: Option<[f64; 4]>,
    /// Per sequence: `τ` with IMU time + τ = ground-truth time \[s\]. When the table is not
    /// empty every sequence a window set uses must be in it (a forgotten one is an error, not a
    /// silent zero).
    #[serde(default)]
    pub imu_time_offset_s: BTreeMap<String, f64>,
}

impl GroundTruthAlignment {
    /// The rotation `R_gt_imu` (identity when absent).
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        match self.rotation_gt_imu_xyzw {
            Some([x, y, z, w]) => UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
            None => UnitQuaternion::identity(),
        }
    }

    /// The clock offset of `sequence`: its entry, 0 when the table is empty, an error when the
    /// table is not empty and has no entry for it.
    pub fn offset_s(&self, sequence: &str) -> Result<f64> {
        if self.imu_time_offset_s.is_empty() {
            return Ok(0.0);
        }
        self.imu_time_offset_s.get(sequence).copied().ok_or_else(|| {
            DataError::Config(format!(
                "the ground-truth alignment has IMU clock offsets but none for sequence {sequence}"
            ))
        })
    }

    /// Checks the values are usable (unit quaternion within 1e-4, as written with six
    /// decimals; finite offsets below 10 s).
    pub fn validate(&self) -> Result<()> {
        if let Some(q) = self.rotation_gt_imu_xyzw {
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            if !(n.is_finite() && (n - 1.0).abs() < 1e-4) {
                return Err(DataError::Config(format!(
                    "rotation_gt_imu_xyzw {q:?} is not a unit quaternion (norm {n})"
                )));
            }
        }
        for (name, t) in &self.imu_time_offset_s {
            if !(t.is_finite() && t.abs() < 10.0) {
                return Err(DataError::Config(format!(
                    "imu_time_offset_s.{name} = {t} must be finite and below 10 s"
                )));
            }
        }
        Ok(())
    }

    /// Reads and checks an alignment TOML file.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
        let a: GroundTruthAlignment = toml::from_str(&text).map_err(|e| {
            let line = e.span().map_or(1, |s| {
                text.as_bytes()[..s.start.min(text.len())]
                    .iter()
                    .filter(|&&b| b == b'\n')
                    .count()
                    + 1
            });
            DataError::Parse {
                path: path.to_path_buf(),
                line,
                message: e.message().to_string(),
            }
        })?;
        a.validate().map_err(|e| DataError::Layout {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Ok(a)
    }
}

/// Options of [`estimate_mounting`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MountingOptions {
    /// Baseline `L` of the position second differences \[s\]. Default 1.0: long enough that
    /// 1–2 cm RTK noise and DJI's 0.1-m height steps are small against `g·L²` = 9.81 m.
    pub baseline_s: f64,
    /// Largest clock offset scanned, each way \[s\]. Default 1.5.
    pub max_offset_s: f64,
    /// Step of the coarse offset scan \[s\]; refined ten times finer around its best. Default 0.01.
    pub offset_step_s: f64,
    /// Gauss–Newton iterations. Default 15 (converges in ~5 from the Wahba start).
    pub iterations: usize,
    /// Residual blocks whose norm exceeds this many RMS are dropped once, after a first fit
    /// (ground-truth glitches). Default 4.
    pub outlier_rms: f64,
    /// Fit the rotation with each sequence's IMU clock shifted by its own offset. Default true.
    pub apply_offsets: bool,
}

impl Default for MountingOptions {
    fn default() -> Self {
        MountingOptions {
            baseline_s: 1.0,
            max_offset_s: 1.5,
            offset_step_s: 0.01,
            iterations: 15,
            outlier_rms: 4.0,
            apply_offsets: true,
        }
    }
}

/// One fitted rotation and its residuals.
#[derive(Debug, Clone, Serialize)]
pub struct MountingFit {
    /// `R_gt_imu` as `[x, y, z, w]` (Hamilton): the IMU frame in the ground truth's body frame.
    pub rotation_xyzw: [f64; 4],
    /// Rotation angle of `R_gt_imu` \[deg\].
    pub angle_deg: f64,
    /// RMS of the gyro residual `‖φ_gt − R(φ_imu − b_g Δt)‖` per ground-truth step \[rad\].
    pub gyro_rms_rad: f64,
    /// RMS of the accelerometer residual per second-difference segment \[m\] (divide by
    /// `L²` for m/s²).
    pub accel_rms_m: f64,
    /// Residual blocks used (gyro steps, accelerometer segments).
    pub gyro_blocks: usize,
    pub accel_blocks: usize,
}

/// Per-sequence results of the joint fit.
#[derive(Debug, Clone, Serialize)]
pub struct SequenceMounting {
    pub name: String,
    /// Angle between this sequence's own joint fit and the pooled joint fit \[deg\].
    pub angle_to_pooled_deg: f64,
    /// This sequence's own joint fit.
    pub rotation_xyzw: [f64; 4],
    /// Biases of the pooled joint fit \[rad/s\], \[m/s²\] (IMU frame).
    pub gyro_bias_rad_s: [f64; 3],
    pub accel_bias_m_s2: [f64; 3],
    /// The clock offset `τ` minimising this sequence's gyro residual (IMU time + τ =
    /// ground-truth time) \[s\], and the gyro residual RMS there and at τ = 0 \[rad/step\].
    pub imu_time_offset_s: f64,
    pub gyro_rms_at_offset_rad: f64,
    pub gyro_rms_at_zero_offset_rad: f64,
}

/// What [`estimate_mounting`] found.
#[derive(Debug, Clone, Serialize)]
pub struct MountingReport {
    /// Whether the fits below used each sequence's IMU clock shifted by its offset.
    pub offsets_applied: bool,
    pub sequences: Vec<SequenceMounting>,
    /// Residuals with `R_gt_imu` = identity and zero biases (what using the ground truth's
    /// attitude as the IMU's would mean).
    pub identity: MountingFit,
    pub gyro_only: MountingFit,
    pub accel_only: MountingFit,
    /// The estimate to use: both kinds of residual.
    pub joint: MountingFit,
    /// Angle between the gyro-only and the accelerometer-only rotations \[deg\].
    pub gyro_vs_accel_deg: f64,
}

mod cli;
mod clock;
mod evidence;
mod fit;

use clock::offset_scan;
use evidence::collect;
use fit::{State, angle_between, fit_all, fit_of};

pub use cli::{MountingArgs, run};

/// Estimates `R_gt_imu` (see the module documentation) from `seqs`, pooled, and reports each
/// sequence's own estimate against the pooled one.
pub fn estimate_mounting(seqs: &[&Sequence], opts: &MountingOptions) -> Result<MountingReport> {
    if seqs.is_empty() {
        return Err(DataError::Config(
            "no sequences to estimate the mounting from".into(),
        ));
    }
    // 1. Each sequence's clock offset (the closed form is cheap, the rotation barely matters
    //    for it: it is refitted at every shift).
    let scans: Vec<(f64, f64, f64)> = seqs.iter().map(|s| offset_scan(&[*s], opts)).collect();
    // 2. The IMU clocks shifted onto the ground truth's, then the rotation and biases.
    let shifted: Vec<Sequence> = seqs
        .iter()
        .zip(&scans)
        .map(|(s, &(tau, _, _))| {
            let mut c = Sequence {
                name: s.name.clone(),
                imu: s.imu.clone(),
                groundtruth: s.groundtruth.clone(),
                ..Sequence::default()
            };
            if opts.apply_offsets {
                for m in &mut c.imu {
                    m.t_s += tau;
                }
            }
            c
        })
        .collect();
    let refs: Vec<&Sequence> = shifted.iter().collect();
    let ev = collect(&refs, opts)?;
    let nseq = refs.len();
    let (sg, sa, sj, keep_g, keep_a) = fit_all(&ev, nseq, opts);
    let identity = State {
        r: Matrix3::identity(),
        bg: vec![Vector3::zeros(); nseq],
        ba: vec![Vector3::zeros(); nseq],
    };
    let mut sequences = Vec::with_capacity(nseq);
    for (i, seq) in refs.iter().enumerate() {
        let own = if nseq == 1 {
            sj.r
        } else {
            let one = collect(&[*seq], opts)?;
            fit_all(&one, 1, opts).2.r
        };
        let q = UnitQuaternion::from_matrix(&own);
        let (tau, at_tau, at_zero) = scans[i];
        sequences.push(SequenceMounting {
            name: seq.name.clone(),
            angle_to_pooled_deg: angle_between(&own, &sj.r),
            rotation_xyzw: [q.i, q.j, q.k, q.w],
            gyro_bias_rad_s: sj.bg[i].into(),
            accel_bias_m_s2: sj.ba[i].into(),
            imu_time_offset_s: tau,
            gyro_rms_at_offset_rad: at_tau,
            gyro_rms_at_zero_offset_rad: at_zero,
        });
    }
    Ok(MountingReport {
        offsets_applied: opts.apply_offsets,
        sequences,
        identity: fit_of(&ev, &identity, &keep_g, &keep_a),
        gyro_only: fit_of(&ev, &sg, &keep_g, &keep_a),
        accel_only: fit_of(&ev, &sa, &keep_g, &keep_a),
        joint: fit_of(&ev, &sj, &keep_g, &keep_a),
        gyro_vs_accel_deg: angle_between(&sg.r, &sa.r),
    })
}

impl MountingReport {
    /// The joint rotation and, if they were applied, the per-sequence clock offsets (rounded
    /// to 0.1 ms, a hundredth of the 8-ms period of a 120-Hz IMU).
    pub fn alignment(&self) -> GroundTruthAlignment {
        let q = self.joint.rotation_xyzw;
        let round = |v: f64, d: f64| (v * d).round() / d;
        GroundTruthAlignment {
            // Six decimals (1e-6 rad); `rotation()` renormalises.
            rotation_gt_imu_xyzw: Some(q.map(|v| round(v, 1e6))),
            imu_time_offset_s: if self.offsets_applied {
                self.sequences
                    .iter()
                    .map(|s| (s.name.clone(), round(s.imu_time_offset_s, 1e4)))
                    .collect()
            } else {
                BTreeMap::new()
            },
        }
    }

    /// A text summary for the command line.
    pub fn text(&self, baseline_s: f64) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let l2 = baseline_s * baseline_s;
        let _ = writeln!(
            s,
            "fit          R_gt_imu [x y z w]                        angle   gyro RMS [rad/step]  accel RMS [m/s²]"
        );
        for (name, f) in [
            ("identity", &self.identity),
            ("gyro only", &self.gyro_only),
            ("accel only", &self.accel_only),
            ("joint", &self.joint),
        ] {
            let q = f.rotation_xyzw;
            let _ = writeln!(
                s,
                "{name:<12} [{:+.5} {:+.5} {:+.5} {:+.5}]  {:6.2}°  {:.5}              {:.4}",
                q[0],
                q[1],
                q[2],
                q[3],
                f.angle_deg,
                f.gyro_rms_rad,
                f.accel_rms_m / l2
            );
        }
        let _ = writeln!(
            s,
            "gyro-only vs accel-only rotation: {:.2}°; blocks: {} gyro steps, {} accelerometer segments ({baseline_s} s baseline); IMU clocks shifted by their offsets: {}",
            self.gyro_vs_accel_deg,
            self.joint.gyro_blocks,
            self.joint.accel_blocks,
            self.offsets_applied
        );
        let _ = writeln!(
            s,
            "sequence                 own fit vs pooled   gyro bias [rad/s]            accel bias [m/s²]      clock offset τ  gyro RMS at τ (at 0)"
        );
        for q in &self.sequences {
            let (g, a) = (q.gyro_bias_rad_s, q.accel_bias_m_s2);
            let _ = writeln!(
                s,
                "{:<24} {:6.2}°            [{:+.4} {:+.4} {:+.4}]   [{:+.3} {:+.3} {:+.3}]   {:+.3} s        {:.4} ({:.4})",
                q.name,
                q.angle_to_pooled_deg,
                g[0],
                g[1],
                g[2],
                a[0],
                a[1],
                a[2],
                q.imu_time_offset_s,
                q.gyro_rms_at_offset_rad,
                q.gyro_rms_at_zero_offset_rad
            );
        }
        s
    }
}
