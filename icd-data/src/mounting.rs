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

use crate::error::{DataError, Result};
use crate::so3::{self, skew};
use crate::types::{GRAVITY_M_S2, ImuSample, PoseSample, Sequence};
use nalgebra::{DMatrix, DVector, Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};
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

/// Gyro evidence of one ground-truth step.
struct GyroBlock {
    seq: usize,
    phi_gt: Vector3<f64>,
    phi_imu: Vector3<f64>,
    dt: f64,
}

/// IMU integrals of one ground-truth step `a`, with `ΔR(s) = R_imu(t_a)ᵀ R_imu(s)` from the gyro:
/// `u0 = Σ ΔR f dt`, `u1 = Σ (s − t_a) ΔR f dt`, `m0 = Σ ΔR dt`, `m1 = Σ (s − t_a) ΔR dt`.
#[derive(Clone)]
struct StepIntegrals {
    r_world_gt: Matrix3<f64>,
    u0: Vector3<f64>,
    u1: Vector3<f64>,
    m0: Matrix3<f64>,
    m1: Matrix3<f64>,
}

/// Accelerometer evidence of one second difference: `lhs = Σ_a R_a R (c0 u0 + c1 u1 − (c0 m0 + c1 m1) b_a)`.
struct AccelBlock {
    seq: usize,
    lhs: Vector3<f64>,
    /// (step index, c0, c1): on `[t_a, t_a+1]` the triangle weight is `c0 + c1 (s − t_a)`.
    terms: Vec<(usize, f64, f64)>,
}

/// [`so3::exp_rotation`] as a matrix (the Rodrigues form the estimate is defined with).
fn exp_so3(phi: &Vector3<f64>) -> Matrix3<f64> {
    *so3::exp_rotation(phi).matrix()
}

/// nalgebra's own logarithm (`acos` of the trace): the mounting estimate is defined with it;
/// [`so3::log`] agrees to round-off, not bit for bit.
fn log_so3(r: &Matrix3<f64>) -> Vector3<f64> {
    Rotation3::from_matrix_unchecked(*r).scaled_axis()
}

/// Zero-order-hold pieces of the IMU samples over `[a, b]` (IMU clock shifted by `offset_s`):
/// `(sample, piece start, piece end)`.
fn pieces(imu: &[ImuSample], period: f64, a: f64, b: f64, offset_s: f64) -> Vec<(usize, f64, f64)> {
    let t = |j: usize| imu[j].t_s + offset_s;
    // The last sample at or before `a` covers `a`.
    let first = imu
        .partition_point(|s| s.t_s + offset_s <= a)
        .saturating_sub(1);
    let mut out = Vec::new();
    for j in first..imu.len() {
        let s = t(j);
        if s >= b {
            break;
        }
        let e = if j + 1 < imu.len() {
            t(j + 1)
        } else {
            s + period
        };
        let (lo, hi) = (s.max(a), e.min(b));
        if hi > lo {
            out.push((j, lo, hi));
        }
    }
    out
}

/// The gyro's rotation over `[a, b]`, or `None` if the IMU does not cover it without a gap.
fn gyro_increment(
    imu: &[ImuSample],
    period: f64,
    a: f64,
    b: f64,
    offset_s: f64,
) -> Option<Matrix3<f64>> {
    let p = pieces(imu, period, a, b, offset_s);
    let covered: f64 = p.iter().map(|(_, lo, hi)| hi - lo).sum();
    let longest = p.iter().map(|(_, lo, hi)| hi - lo).fold(0.0, f64::max);
    if (covered - (b - a)).abs() > 1e-9 || longest > 2.5 * period {
        return None;
    }
    let mut r = Matrix3::<f64>::identity();
    for (j, lo, hi) in p {
        r *= exp_so3(&(imu[j].gyro_rad_s * (hi - lo)));
    }
    Some(r)
}

fn step_integrals(
    imu: &[ImuSample],
    period: f64,
    a: &PoseSample,
    b: &PoseSample,
) -> Option<StepIntegrals> {
    let p = pieces(imu, period, a.t_s, b.t_s, 0.0);
    let covered: f64 = p.iter().map(|(_, lo, hi)| hi - lo).sum();
    if (covered - (b.t_s - a.t_s)).abs() > 1e-9
        || p.iter().any(|(_, lo, hi)| hi - lo > 2.5 * period)
    {
        return None;
    }
    let mut r = Matrix3::<f64>::identity();
    let (mut u0, mut u1) = (Vector3::zeros(), Vector3::zeros());
    let (mut m0, mut m1) = (Matrix3::zeros(), Matrix3::zeros());
    for (j, lo, hi) in p {
        let s = &imu[j];
        let dt = hi - lo;
        // The piece's midpoint rotation and time stand for the piece (second-order accurate).
        let mid = r * exp_so3(&(s.gyro_rad_s * (0.5 * dt)));
        let tau = 0.5 * (lo + hi) - a.t_s;
        let rf = mid * s.acc_m_s2 * dt;
        u0 += rf;
        u1 += rf * tau;
        m0 += mid * dt;
        m1 += mid * (dt * tau);
        r *= exp_so3(&(s.gyro_rad_s * dt));
    }
    Some(StepIntegrals {
        r_world_gt: *a.orientation.to_rotation_matrix().matrix(),
        u0,
        u1,
        m0,
        m1,
    })
}

/// Median step of a sorted time series.
fn median_step(t: impl Iterator<Item = f64>) -> Option<f64> {
    let t: Vec<f64> = t.collect();
    let mut d: Vec<f64> = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0)
        .collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some(d[d.len() / 2])
}

struct Evidence {
    gyro: Vec<GyroBlock>,
    accel: Vec<AccelBlock>,
    steps: Vec<StepIntegrals>,
}

fn collect(seqs: &[&Sequence], opts: &MountingOptions) -> Result<Evidence> {
    let mut ev = Evidence {
        gyro: Vec::new(),
        accel: Vec::new(),
        steps: Vec::new(),
    };
    for (si, seq) in seqs.iter().enumerate() {
        let gt = &seq.groundtruth;
        let imu = &seq.imu;
        let (Some(gt_step), Some(imu_period)) = (
            median_step(gt.iter().map(|p| p.t_s)),
            median_step(imu.iter().map(|s| s.t_s)),
        ) else {
            return Err(DataError::Config(format!(
                "sequence {}: too few samples to estimate the IMU mounting",
                seq.name
            )));
        };
        let m = ((opts.baseline_s / gt_step).round() as usize).max(1);
        // Step integrals for every ground-truth step (None where the IMU has a gap).
        let mut local: Vec<Option<usize>> = Vec::with_capacity(gt.len());
        for k in 0..gt.len().saturating_sub(1) {
            let (a, b) = (&gt[k], &gt[k + 1]);
            let regular = (b.t_s - a.t_s) < 1.5 * gt_step;
            let st = regular
                .then(|| step_integrals(imu, imu_period, a, b))
                .flatten();
            match st {
                Some(st) => {
                    let phi_gt = log_so3(
                        &(a.orientation.to_rotation_matrix().matrix().transpose()
                            * b.orientation.to_rotation_matrix().matrix()),
                    );
                    let inc = gyro_increment(imu, imu_period, a.t_s, b.t_s, 0.0)
                        .expect("covered, as the step integrals were");
                    ev.gyro.push(GyroBlock {
                        seq: si,
                        phi_gt,
                        phi_imu: log_so3(&inc),
                        dt: b.t_s - a.t_s,
                    });
                    local.push(Some(ev.steps.len()));
                    ev.steps.push(st);
                }
                None => local.push(None),
            }
        }
        for k in 0..gt.len().saturating_sub(2 * m) {
            let (t0, t1, t2) = (gt[k].t_s, gt[k + m].t_s, gt[k + 2 * m].t_s);
            if (t2 - t0) > (2 * m) as f64 * gt_step * 1.25 {
                continue;
            }
            let mut terms = Vec::with_capacity(2 * m);
            let mut ok = true;
            for a in k..k + 2 * m {
                let Some(idx) = local[a] else {
                    ok = false;
                    break;
                };
                let ta = gt[a].t_s;
                // tri(s) = s − t0 before t1, t2 − s after.
                if a < k + m {
                    terms.push((idx, ta - t0, 1.0));
                } else {
                    terms.push((idx, t2 - ta, -1.0));
                }
            }
            if !ok {
                continue;
            }
            let d2 = gt[k].position_m - 2.0 * gt[k + m].position_m + gt[k + 2 * m].position_m;
            let tri_area = 0.5 * (t1 - t0).powi(2) + 0.5 * (t2 - t1).powi(2);
            let lhs = d2 + Vector3::new(0.0, 0.0, GRAVITY_M_S2 * tri_area);
            ev.accel.push(AccelBlock {
                seq: si,
                lhs,
                terms,
            });
        }
    }
    if ev.gyro.len() < 10 || ev.accel.is_empty() {
        return Err(DataError::Config(format!(
            "too little overlapping IMU and ground truth to estimate the mounting ({} gyro steps, {} accelerometer segments)",
            ev.gyro.len(),
            ev.accel.len()
        )));
    }
    Ok(ev)
}

/// Wahba's problem: the rotation `R` minimising `Σ‖a_i − R b_i‖²`.
fn wahba(pairs: impl Iterator<Item = (Vector3<f64>, Vector3<f64>)>) -> Matrix3<f64> {
    let mut b = Matrix3::zeros();
    for (a, v) in pairs {
        b += a * v.transpose();
    }
    let svd = b.svd(true, true);
    let (u, vt) = (svd.u.expect("u"), svd.v_t.expect("v_t"));
    let d = (u * vt).determinant().signum();
    u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt
}

#[derive(Clone)]
struct State {
    r: Matrix3<f64>,
    bg: Vec<Vector3<f64>>,
    ba: Vec<Vector3<f64>>,
}

fn gyro_residual(b: &GyroBlock, s: &State) -> Vector3<f64> {
    b.phi_gt - s.r * (b.phi_imu - s.bg[b.seq] * b.dt)
}

fn accel_residual(b: &AccelBlock, steps: &[StepIntegrals], s: &State) -> Vector3<f64> {
    let mut pred = Vector3::zeros();
    for &(i, c0, c1) in &b.terms {
        let st = &steps[i];
        let v = st.u0 * c0 + st.u1 * c1 - (st.m0 * c0 + st.m1 * c1) * s.ba[b.seq];
        pred += st.r_world_gt * (s.r * v);
    }
    b.lhs - pred
}

fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// Which evidence a Gauss–Newton fit uses and how much: the only differences between the
/// gyro-only, accelerometer-only and joint fits.
#[derive(Clone, Copy)]
struct Weighting<'a> {
    /// Weight of the gyro blocks (0: gyro biases not estimated).
    gyro: f64,
    /// Weight of the accelerometer blocks (0: accelerometer biases not estimated).
    accel: f64,
    /// Gyro blocks used (inliers).
    keep_gyro: &'a [bool],
    /// Accelerometer blocks used (inliers).
    keep_accel: &'a [bool],
}

/// Gauss–Newton over `δ` (`R ← R Exp(δ)`), the gyro biases (if `weighting.gyro > 0`) and the
/// accelerometer biases (if `weighting.accel > 0`), on the blocks the weighting keeps.
fn gauss_newton(
    ev: &Evidence,
    nseq: usize,
    mut s: State,
    weighting: Weighting<'_>,
    iterations: usize,
) -> State {
    let Weighting {
        gyro: wg,
        accel: wa,
        keep_gyro: keep_g,
        keep_accel: keep_a,
    } = weighting;
    let n = 3 + 6 * nseq;
    for _ in 0..iterations {
        let mut h = DMatrix::<f64>::zeros(n, n);
        let mut g = DVector::<f64>::zeros(n);
        let mut add =
            |j_rot: Matrix3<f64>, j_b: Option<(usize, Matrix3<f64>)>, r: Vector3<f64>, w: f64| {
                // Columns: 0..3 rotation, then the bias block's 3 columns.
                let mut cols: Vec<(usize, Matrix3<f64>)> = vec![(0, j_rot)];
                if let Some(b) = j_b {
                    cols.push(b);
                }
                for &(ci, ref ji) in &cols {
                    let gi = ji.transpose() * r * w;
                    for a in 0..3 {
                        g[ci + a] += gi[a];
                    }
                    for &(cj, ref jj) in &cols {
                        let hij = ji.transpose() * jj * w;
                        for a in 0..3 {
                            for b in 0..3 {
                                h[(ci + a, cj + b)] += hij[(a, b)];
                            }
                        }
                    }
                }
            };
        if wg > 0.0 {
            for (b, _) in ev.gyro.iter().zip(keep_g).filter(|(_, k)| **k) {
                let v = b.phi_imu - s.bg[b.seq] * b.dt;
                let r = b.phi_gt - s.r * v;
                // r(δ) = φ_gt − R Exp(δ) v ≈ r + R [v]× δ;  ∂r/∂b_g = R Δt.
                add(s.r * skew(&v), Some((3 + 6 * b.seq, s.r * b.dt)), r, wg);
            }
        }
        if wa > 0.0 {
            for (b, _) in ev.accel.iter().zip(keep_a).filter(|(_, k)| **k) {
                let mut j_rot = Matrix3::zeros();
                let mut j_ba = Matrix3::zeros();
                for &(i, c0, c1) in &b.terms {
                    let st = &ev.steps[i];
                    let m = st.m0 * c0 + st.m1 * c1;
                    let v = st.u0 * c0 + st.u1 * c1 - m * s.ba[b.seq];
                    j_rot += st.r_world_gt * s.r * skew(&v);
                    j_ba += st.r_world_gt * s.r * m;
                }
                let r = accel_residual(b, &ev.steps, &s);
                add(j_rot, Some((3 + 6 * b.seq + 3, j_ba)), r, wa);
            }
        }
        // Parameters without evidence (biases of a disabled kind) stay put.
        for i in 0..n {
            if h[(i, i)] == 0.0 {
                h[(i, i)] = 1.0;
            }
        }
        // Solve H Δ = −∂(½ rᵀWr)/∂x = −Jᵀ W r … with r(x+Δ) ≈ r + JΔ: Δ = −(JᵀWJ)⁻¹ JᵀWr.
        let Some(delta) = h.cholesky().map(|c| c.solve(&g)) else {
            break;
        };
        let delta = -delta;
        s.r *= exp_so3(&Vector3::new(delta[0], delta[1], delta[2]));
        for k in 0..nseq {
            let o = 3 + 6 * k;
            s.bg[k] += Vector3::new(delta[o], delta[o + 1], delta[o + 2]);
            s.ba[k] += Vector3::new(delta[o + 3], delta[o + 4], delta[o + 5]);
        }
        if delta.norm() < 1e-12 {
            break;
        }
    }
    s
}

fn fit_of(ev: &Evidence, s: &State, keep_g: &[bool], keep_a: &[bool]) -> MountingFit {
    let g: Vec<f64> = ev
        .gyro
        .iter()
        .zip(keep_g)
        .filter(|(_, k)| **k)
        .map(|(b, _)| gyro_residual(b, s).norm())
        .collect();
    let a: Vec<f64> = ev
        .accel
        .iter()
        .zip(keep_a)
        .filter(|(_, k)| **k)
        .map(|(b, _)| accel_residual(b, &ev.steps, s).norm())
        .collect();
    let q = UnitQuaternion::from_matrix(&s.r);
    MountingFit {
        rotation_xyzw: [q.i, q.j, q.k, q.w],
        angle_deg: q.angle().to_degrees(),
        gyro_rms_rad: rms(&g),
        accel_rms_m: rms(&a),
        gyro_blocks: g.len(),
        accel_blocks: a.len(),
    }
}

/// Marks blocks whose residual norm exceeds `k` × RMS as outliers.
fn inliers(res: &[f64], k: f64) -> Vec<bool> {
    let r = rms(res);
    res.iter().map(|&x| x <= k * r).collect()
}

fn angle_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    log_so3(&(a.transpose() * b)).norm().to_degrees()
}

/// The fits of one set of sequences (all pooled): gyro-only, accelerometer-only, joint.
fn fit_all(
    ev: &Evidence,
    nseq: usize,
    opts: &MountingOptions,
) -> (State, State, State, Vec<bool>, Vec<bool>) {
    let r0 = wahba(ev.gyro.iter().map(|b| (b.phi_gt, b.phi_imu)));
    let zero = State {
        r: r0,
        bg: vec![Vector3::zeros(); nseq],
        ba: vec![Vector3::zeros(); nseq],
    };
    let all_g = vec![true; ev.gyro.len()];
    let all_a = vec![true; ev.accel.len()];
    let none_a = vec![false; ev.accel.len()];
    let none_g = vec![false; ev.gyro.len()];
    // Gyro only, then once more without its outliers.
    let sg = gauss_newton(
        ev,
        nseq,
        zero.clone(),
        Weighting {
            gyro: 1.0,
            accel: 0.0,
            keep_gyro: &all_g,
            keep_accel: &none_a,
        },
        opts.iterations,
    );
    let keep_g = inliers(
        &ev.gyro
            .iter()
            .map(|b| gyro_residual(b, &sg).norm())
            .collect::<Vec<_>>(),
        opts.outlier_rms,
    );
    let sg = gauss_newton(
        ev,
        nseq,
        sg,
        Weighting {
            gyro: 1.0,
            accel: 0.0,
            keep_gyro: &keep_g,
            keep_accel: &none_a,
        },
        opts.iterations,
    );
    let sa = gauss_newton(
        ev,
        nseq,
        zero.clone(),
        Weighting {
            gyro: 0.0,
            accel: 1.0,
            keep_gyro: &none_g,
            keep_accel: &all_a,
        },
        opts.iterations,
    );
    let keep_a = inliers(
        &ev.accel
            .iter()
            .map(|b| accel_residual(b, &ev.steps, &sa).norm())
            .collect::<Vec<_>>(),
        opts.outlier_rms,
    );
    let sa = gauss_newton(
        ev,
        nseq,
        sa,
        Weighting {
            gyro: 0.0,
            accel: 1.0,
            keep_gyro: &none_g,
            keep_accel: &keep_a,
        },
        opts.iterations,
    );
    let fg = fit_of(ev, &sg, &keep_g, &keep_a);
    let fa = fit_of(ev, &sa, &keep_g, &keep_a);
    let wg = 1.0 / fg.gyro_rms_rad.max(1e-12).powi(2);
    let wa = 1.0 / fa.accel_rms_m.max(1e-12).powi(2);
    let start = State {
        r: sg.r,
        bg: sg.bg.clone(),
        ba: sa.ba.clone(),
    };
    let sj = gauss_newton(
        ev,
        nseq,
        start,
        Weighting {
            gyro: wg,
            accel: wa,
            keep_gyro: &keep_g,
            keep_accel: &keep_a,
        },
        opts.iterations,
    );
    (sg, sa, sj, keep_g, keep_a)
}

/// Gyro residual RMS of the gyro-only closed form with the IMU clock shifted by `tau`, pooled.
fn offset_residual(seqs: &[&Sequence], tau: f64) -> Option<f64> {
    let mut pairs = Vec::new();
    for seq in seqs {
        let gt = &seq.groundtruth;
        let Some(period) = median_step(seq.imu.iter().map(|s| s.t_s)) else {
            continue;
        };
        for w in gt.windows(2) {
            if let Some(inc) = gyro_increment(&seq.imu, period, w[0].t_s, w[1].t_s, tau) {
                let phi_gt = log_so3(
                    &(w[0].orientation.to_rotation_matrix().matrix().transpose()
                        * w[1].orientation.to_rotation_matrix().matrix()),
                );
                pairs.push((phi_gt, log_so3(&inc)));
            }
        }
    }
    if pairs.len() < 10 {
        return None;
    }
    let r = wahba(pairs.iter().copied());
    let res: Vec<f64> = pairs.iter().map(|(a, b)| (a - r * b).norm()).collect();
    Some(rms(&res))
}

/// The clock offset minimising [`offset_residual`]: a scan at `offset_step_s` over
/// `±max_offset_s`, refined ten times finer around the best. Returns (τ, RMS at τ, RMS at 0).
fn offset_scan(seqs: &[&Sequence], opts: &MountingOptions) -> (f64, f64, f64) {
    let mut best = (0.0, f64::INFINITY);
    let steps = (opts.max_offset_s / opts.offset_step_s).round() as i64;
    for i in -steps..=steps {
        let tau = i as f64 * opts.offset_step_s;
        if let Some(e) = offset_residual(seqs, tau)
            && e < best.1
        {
            best = (tau, e);
        }
    }
    let centre = best.0;
    for i in -10..=10 {
        let tau = centre + i as f64 * opts.offset_step_s / 10.0;
        if let Some(e) = offset_residual(seqs, tau)
            && e < best.1
        {
            best = (tau, e);
        }
    }
    (
        best.0,
        best.1,
        offset_residual(seqs, 0.0).unwrap_or(f64::NAN),
    )
}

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

/// Arguments of `icd-data mounting`.
#[derive(Debug, Clone, clap::Args)]
pub struct MountingArgs {
    /// Dataset directory (a sequence directory, or a directory of them).
    #[arg(long)]
    pub data: std::path::PathBuf,
    /// Only these sequences (comma-separated); default all.
    #[arg(long, value_delimiter = ',')]
    pub sequences: Vec<String>,
    /// Leave these sequences out (comma-separated).
    #[arg(long, value_delimiter = ',')]
    pub exclude: Vec<String>,
    /// Baseline of the position second differences [s].
    #[arg(long, default_value_t = 1.0)]
    pub baseline_s: f64,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Also write the joint rotation and the per-sequence clock offsets as a ground-truth
    /// alignment TOML file (for `icd-train --gt-alignment FILE`).
    #[arg(long)]
    pub write: Option<std::path::PathBuf>,
}

/// `icd-data mounting`: loads the dataset and prints the estimate.
pub fn run(args: MountingArgs) -> Result<()> {
    let ds = crate::dataset::load_dataset(&args.data)?;
    for n in args.sequences.iter().chain(&args.exclude) {
        if ds.get(n).is_none() {
            return Err(DataError::Config(format!(
                "sequence {n} is not in {} (it has: {})",
                args.data.display(),
                ds.names().join(", ")
            )));
        }
    }
    let seqs: Vec<&Sequence> = ds
        .sequences
        .iter()
        .filter(|s| args.sequences.is_empty() || args.sequences.contains(&s.name))
        .filter(|s| !args.exclude.contains(&s.name))
        .collect();
    let opts = MountingOptions {
        baseline_s: args.baseline_s,
        ..MountingOptions::default()
    };
    let report = estimate_mounting(&seqs, &opts)?;
    if let Some(path) = &args.write {
        let a = report.alignment();
        let mut text = format!(
            "# Ground-truth alignment of {} ({} sequences) estimated by `icd-data mounting`\n\
             # (gyro and accelerometer against the ground truth; icd-data/src/mounting.rs). Joint fit:\n\
             # {:.2}° from identity, gyro residual {:.4} rad per ground-truth step, gyro-only vs\n\
             # accelerometer-only {:.2}°.\n",
            args.data.display(),
            report.sequences.len(),
            report.joint.angle_deg,
            report.joint.gyro_rms_rad,
            report.gyro_vs_accel_deg
        );
        text.push_str(&toml::to_string(&a).expect("plain data serialises to TOML"));
        crate::formats::write_atomic(path, text.as_bytes())?;
        eprintln!("wrote {}", path.display());
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).expect("plain data serialises")
        );
    } else {
        print!("{}", report.text(opts.baseline_s));
    }
    Ok(())
}
