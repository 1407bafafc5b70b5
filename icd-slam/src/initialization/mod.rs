//! Visual-inertial initialization without ground truth.
//!
//! Owns a closed-form linear initializer (Martinelli 2014; Kaiser, Martinelli, Fontana &
//! Scaramuzza, RA-L 2017) instead of VINS's SfM + `VisualIMUAlignment`
//! (`initial/initial_aligment.cpp`):
//! rotations between frames come from gyroscope preintegration, so with frame 0 as the origin
//! every frame position is linear in the unknown initial velocity `v₀` and gravity `g`:
//! `p_k = v₀·t_k + ½g·t_k² + S_k`, `S_k = Σ_{m<k} R_m·δp_m + (t_k − t_{m+1})·R_m·δv_m`. A
//! feature point `X_f` seen along the unit bearing `u_k = R_k·ric·b_k` from camera centre
//! `c_k = p_k + R_k·tic` gives `[u_k]×(X_f − c_k) = 0`, linear in `(X_f, v₀, g)`. Each `X_f` is
//! eliminated by its 3×3 Schur complement, the 6×6 system gives `(v₀, g)`, and `|g| = 9.81` is
//! enforced by four tangent-plane refinements as VINS's `RefineGravity`. The window is then
//! rotated so gravity is −z with zero yaw at frame 0 (VINS `g2R`).
//!
//! Why not VINS's method: it needs a 5-point solver, PnP and a full bundle adjustment before the
//! alignment; the closed form needs none of them, is metric directly (no scale unknown), and is
//! exact on noise-free data (tested). It fails cleanly (error, caller retries at the next frame)
//! on too little motion, too few tracked features, a gravity norm off by more than
//! `MAX_GRAVITY_NORM_ERROR` (0.5 m/s², VINS's value) or an uncertainty above the gates of
//! [`InitOptions`].
//!
//! Steps after the closed form (all measured on the default simulation, indoor_forward_3/6/9):
//! 1. Gyroscope bias: the closed form's residual is minimised over `bg` (Newton with a
//!    finite-difference Hessian; rotations and `S_k` use the preintegrations' first-order bias
//!    Jacobians), as Kaiser et al. 2017 §IV do. It replaces VINS `solveGyroscopeBias`, which
//!    needs the SfM rotations this method does not compute.
//! 2. Outliers: observations more than `outlier_angle_rad` off the solution's ray are dropped
//!    and bias and system are solved again.
//! 3. [`refine_bundle_adjustment`]: LM over the buffer with the window's IMU and projection
//!    factors, both biases free, gauge fixed by a prior on frame 0.
//!
//! Why the buffer is 2 s and why step 3 exists (measured, cause of the divergence of the
//! previous 1-s initializer): the closed form minimises the algebraic error `[u]×(X − c)`,
//! whose size grows with the distance `|X − c|`. With pixel noise its expected value is
//! `2σ²|X − c|²` larger, so the least-squares solution is pulled towards a shrunken geometry —
//! a collapse of the metric scale that the IMU opposes only through the part of `S_k` that is
//! not quadratic in time, which is small over 1 s. Bisection with the simulator's switches
//! (ideal IMU, ideal camera, then one camera error at a time): 0.5-px pixel noise alone, or
//! 1 % outliers alone, reproduce the 0.32-rad tilt / 7.5-m/s velocity error of the realistic
//! simulation; track loss, blur and track length alone leave it exact; every IMU error
//! together with a perfect camera still gives 0.33 rad. No convention mismatch between the
//! simulator and the estimator was involved (the ideal simulation goes through the same
//! files and code and is exact). Reweighting rows by `1/|X − c|` (IRLS, 1–6 passes) does not
//! help (it starts from the collapsed solution). With 0.5-px noise and a perfect IMU a
//! 1.5/2/3-s buffer gives tilt errors 0.021/0.034/0.008 rad. On the realistic simulation the
//! 2-s closed form still has 0.05–0.16 rad tilt and 0.8–1.3 m/s error (gyro bias, residual
//! scale bias); the bundle adjustment brings it to 0.02–0.05 rad and 0.1–0.36 m/s. The
//! closed form's own σ estimate (0.002–0.005 rad) is far below these errors (it sees variance,
//! not this bias), so the uncertainty gates are off by default.
//!
//! It must not touch the sliding window: it returns states the estimator is initialized with.

use crate::SlamError;
use crate::factors::projection::Extrinsics;
use crate::geometry::{gravity_aligned_rotation, skew};
use crate::preintegration::Preintegration;
use crate::state::FrameState;
use icd_data::{CameraFrame, GRAVITY_M_S2};
use nalgebra::{Matrix3, Matrix6, SMatrix, UnitQuaternion, Vector3, Vector6};
use std::collections::HashMap;

mod refine;
pub use refine::{RefineOptions, Refined, refine_bundle_adjustment};

/// Minimum frames in which a feature must be seen to enter the initializer.
const MIN_FEATURE_OBS: usize = 3;
/// Minimum number of such features.
const MIN_FEATURES: usize = 20;
/// Smallest accepted eigenvalue of the reduced (v₀, g) system relative to its largest: rejects
/// poorly excited windows (near-static starts), where tiny sensor errors move the solution far.
pub const MIN_RELATIVE_EIGENVALUE: f64 = 1e-9;
/// Largest accepted `| |g_linear| − 9.81 |` \[m/s²\].
pub const MAX_GRAVITY_NORM_ERROR: f64 = 0.5;

/// Settings of the initializer beyond the closed form itself.
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct InitOptions {
    /// Estimate the gyroscope bias by minimising the closed form's residual over it
    /// (Kaiser et al. 2017, §IV; plays the role of VINS `solveGyroscopeBias`).
    pub estimate_gyro_bias: bool,
    /// Observations whose bearing deviates more than this from the solution's ray are
    /// dropped and the system is solved again [rad on the unit sphere, ≈ normalised plane].
    /// `None` keeps every observation.
    pub outlier_angle_rad: Option<f64>,
    /// Largest accepted 1σ tilt (gravity direction) uncertainty of the solution, from the
    /// reduced system scaled by the residual variance \[rad\].
    pub max_tilt_sigma_rad: f64,
    /// Largest accepted 1σ uncertainty of the initial velocity (norm over axes) \[m/s\].
    pub max_velocity_sigma_m_s: f64,
}

impl Default for InitOptions {
    fn default() -> Self {
        Self {
            estimate_gyro_bias: true,
            outlier_angle_rad: None,
            max_tilt_sigma_rad: f64::INFINITY,
            max_velocity_sigma_m_s: f64::INFINITY,
        }
    }
}

/// Result: one state per input frame (world z-up, yaw of frame 0 zero, frame 0 at the origin;
/// accelerometer bias zero, gyroscope bias the estimate).
#[derive(Debug, Clone)]
pub struct InitResult {
    pub states: Vec<FrameState>,
    /// Gravity norm of the unconstrained linear solution \[m/s²\] (a quality indicator).
    pub linear_gravity_norm: f64,
    pub features_used: usize,
    /// Observations used / dropped as outliers.
    pub observations_used: usize,
    pub observations_rejected: usize,
    /// Estimated gyroscope bias \[rad/s\] (zero when not estimated).
    pub gyro_bias: Vector3<f64>,
    /// 1σ tilt and initial-velocity uncertainty of the solution (see [`InitOptions`]).
    pub tilt_sigma_rad: f64,
    pub velocity_sigma_m_s: f64,
    /// The eliminated feature points at the final solution (world frame of `states`) with
    /// their inlier observations `(frame index, normalised [x, y, 1])`, oldest first: the
    /// starting point of [`refine_bundle_adjustment`].
    pub tracks: Vec<InitTrack>,
}

/// One feature of the initializer's solution.
#[derive(Debug, Clone)]
pub struct InitTrack {
    pub point_w: Vector3<f64>,
    pub obs: Vec<(usize, Vector3<f64>)>,
}

/// Rotations, times and the IMU-only parts `S_k`, `V_k` in frame-0 coordinates for a gyro
/// bias `bg` (first-order corrected preintegrations, accelerometer bias zero).
struct ImuChain {
    rot: Vec<UnitQuaternion<f64>>,
    t: Vec<f64>,
    s: Vec<Vector3<f64>>,
    vsum: Vec<Vector3<f64>>,
}

fn imu_chain(pre: &[Preintegration], bg: &Vector3<f64>) -> ImuChain {
    let n = pre.len() + 1;
    let mut c = ImuChain {
        rot: vec![UnitQuaternion::identity(); n],
        t: vec![0.0; n],
        s: vec![Vector3::zeros(); n],
        vsum: vec![Vector3::zeros(); n],
    };
    for k in 1..n {
        let p = &pre[k - 1];
        let (dp, dq, dv) = p.corrected(&Vector3::zeros(), bg);
        c.t[k] = c.t[k - 1] + p.sum_dt;
        c.rot[k] = c.rot[k - 1] * dq;
        let rm = c.rot[k - 1];
        // S_k = S_{k−1} + V_{k−1}·Δt + R_{k−1}·δp (gravity and v₀ terms are separate unknowns).
        c.s[k] = c.s[k - 1] + c.vsum[k - 1] * p.sum_dt + rm * dp;
        c.vsum[k] = c.vsum[k - 1] + rm * dv;
    }
    c
}

/// Per feature of a [`System`]: `(A_ff⁻¹, A_fz, b_f)` for back-substitution.
type Elimination = (Matrix3<f64>, SMatrix<f64, 3, 6>, Vector3<f64>);

/// The reduced (v₀, g) normal equations with every feature point eliminated.
struct System {
    a_zz: Matrix6<f64>,
    b_z: Vector6<f64>,
    /// `Σ dᵀd − Σ b_fᵀ A_ff⁻¹ b_f`: the cost at the optimum is `cost0 − b_zᵀ A_zz⁻¹ b_z`.
    cost0: f64,
    /// Per feature: `(A_ff⁻¹, A_fz, b_f)` for back-substitution, `None` if skipped.
    elim: Vec<Option<Elimination>>,
    features: usize,
    observations: usize,
}

/// Builds the system over the observations `obs[f]` (frame index, normalised bearing) whose
/// mask entry is true.
fn build_system(
    obs: &[Vec<(usize, Vector3<f64>)>],
    mask: &[Vec<bool>],
    c: &ImuChain,
    ext: &Extrinsics,
) -> System {
    let mut sys = System {
        a_zz: Matrix6::zeros(),
        b_z: Vector6::zeros(),
        cost0: 0.0,
        elim: Vec::with_capacity(obs.len()),
        features: 0,
        observations: 0,
    };
    for (o, m) in obs.iter().zip(mask) {
        let mut a_ff = Matrix3::<f64>::zeros();
        let mut a_fz = SMatrix::<f64, 3, 6>::zeros();
        let mut b_f = Vector3::<f64>::zeros();
        let mut a_zz_f = Matrix6::<f64>::zeros();
        let mut b_z_f = Vector6::<f64>::zeros();
        let mut dd = 0.0;
        let mut n_obs = 0;
        for (&(k, b), _) in o.iter().zip(m).filter(|(_, keep)| **keep) {
            let u = (c.rot[k] * (ext.ric * b)).normalize();
            let cm = skew(&u);
            // Row block: C·X − t·C·v₀ − ½t²·C·g = C·(S_k + R_k·tic).
            let mut cz = SMatrix::<f64, 3, 6>::zeros();
            cz.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-cm * c.t[k]));
            cz.fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&(-cm * (0.5 * c.t[k] * c.t[k])));
            let d = cm * (c.s[k] + c.rot[k] * ext.tic);
            a_ff += cm.transpose() * cm;
            a_fz += cm.transpose() * cz;
            b_f += cm.transpose() * d;
            a_zz_f += cz.transpose() * cz;
            b_z_f += cz.transpose() * d;
            dd += d.norm_squared();
            n_obs += 1;
        }
        // A point seen along (nearly) parallel rays is unconstrained in depth: skip it.
        let eig = a_ff.symmetric_eigenvalues();
        let inv = if n_obs >= MIN_FEATURE_OBS && eig.min() > 1e-3 * eig.max() && eig.min() > 0.0 {
            a_ff.try_inverse()
        } else {
            None
        };
        let Some(a_ff_inv) = inv else {
            sys.elim.push(None);
            continue;
        };
        sys.a_zz += a_zz_f - a_fz.transpose() * a_ff_inv * a_fz;
        sys.b_z += b_z_f - a_fz.transpose() * a_ff_inv * b_f;
        sys.cost0 += dd - b_f.dot(&(a_ff_inv * b_f));
        sys.features += 1;
        sys.observations += n_obs;
        sys.elim.push(Some((a_ff_inv, a_fz, b_f)));
    }
    sys
}

impl System {
    /// Unconstrained `(v₀, g)` and the cost at it (`None` if the system is singular).
    fn solve(&self) -> Option<(Vector6<f64>, f64)> {
        let z = self.a_zz.cholesky()?.solve(&self.b_z);
        Some((z, self.cost0 - self.b_z.dot(&z)))
    }
}

/// Minimises the closed form's residual over the gyroscope bias: Newton steps with a
/// finite-difference gradient and Hessian (3 unknowns, each evaluation is one linear solve),
/// a step accepted only if it lowers the cost.
fn estimate_gyro_bias(
    obs: &[Vec<(usize, Vector3<f64>)>],
    mask: &[Vec<bool>],
    pre: &[Preintegration],
    ext: &Extrinsics,
    bg0: Vector3<f64>,
) -> Vector3<f64> {
    let cost = |bg: &Vector3<f64>| {
        build_system(obs, mask, &imu_chain(pre, bg), ext)
            .solve()
            .map_or(f64::INFINITY, |(_, c)| c)
    };
    let h = 1e-3; // rad/s: well inside the first-order region of the bias correction.
    let mut bg = bg0;
    let mut f0 = cost(&bg);
    for _ in 0..6 {
        let e = |i: usize| Vector3::ith(i, h);
        let mut grad = Vector3::zeros();
        let mut hess = Matrix3::zeros();
        let fp: Vec<f64> = (0..3).map(|i| cost(&(bg + e(i)))).collect();
        let fm: Vec<f64> = (0..3).map(|i| cost(&(bg - e(i)))).collect();
        for i in 0..3 {
            grad[i] = (fp[i] - fm[i]) / (2.0 * h);
            hess[(i, i)] = (fp[i] - 2.0 * f0 + fm[i]) / (h * h);
            for j in 0..i {
                let fij = cost(&(bg + e(i) + e(j)));
                let v = (fij - fp[i] - fp[j] + f0) / (h * h);
                hess[(i, j)] = v;
                hess[(j, i)] = v;
            }
        }
        if !grad.iter().chain(hess.iter()).all(|x| x.is_finite()) {
            break;
        }
        let Some(step) = hess.cholesky().map(|c| -c.solve(&grad)) else {
            break;
        };
        // Largest step 0.1 rad/s (3× the turn-on bias σ of the MPU-6500 class).
        let step = if step.norm() > 0.1 {
            step * (0.1 / step.norm())
        } else {
            step
        };
        let f1 = cost(&(bg + step));
        if !(f1 < f0) {
            break;
        }
        bg += step;
        let done = f0 - f1 < 1e-9 * f0.abs();
        f0 = f1;
        if done || step.norm() < 1e-5 {
            break;
        }
    }
    bg
}

/// Initializes from frames `frames[0..n]` and the preintegrations `pre[k]` from frame k to
/// k + 1 (linearised at zero bias), with default [`InitOptions`].
pub fn closed_form_init(
    frames: &[CameraFrame],
    pre: &[Preintegration],
    ext: &Extrinsics,
) -> Result<InitResult, SlamError> {
    closed_form_init_with(frames, pre, ext, &InitOptions::default())
}

/// As [`closed_form_init`] with explicit options.
///
/// Steps: the observations per feature (`observations_by_feature`); gyroscope bias and
/// outlier rounds (`bias_and_inliers`); the linear `(v₀, g)` with its gates
/// (`linear_solution`); VINS `RefineGravity` (`refine_gravity`); the gravity-aligned states
/// and tracks (`aligned_states`, `aligned_tracks`).
pub fn closed_form_init_with(
    frames: &[CameraFrame],
    pre: &[Preintegration],
    ext: &Extrinsics,
    opts: &InitOptions,
) -> Result<InitResult, SlamError> {
    let n = frames.len();
    if n < 4 || pre.len() != n - 1 {
        return Err(SlamError::Input(format!(
            "initialization needs ≥ 4 frames and n−1 preintegrations, got {n}, {}",
            pre.len()
        )));
    }
    let obs = observations_by_feature(frames);
    let mut mask: Vec<Vec<bool>> = obs.iter().map(|o| vec![true; o.len()]).collect();
    let (bg, rejected) = bias_and_inliers(&obs, &mut mask, pre, ext, opts);
    let chain = imu_chain(pre, &bg);
    let sys = build_system(&obs, &mask, &chain, ext);
    let lin = linear_solution(&sys, opts)?;
    let (v0, g) = refine_gravity(&sys.a_zz, &sys.b_z, lin.g)?;
    // Rotate so that gravity is −z (up = −g) with zero yaw at frame 0 (VINS `g2R`).
    let r_align =
        gravity_aligned_rotation(&(-g)).ok_or_else(|| SlamError::Input("zero gravity".into()))?;
    Ok(InitResult {
        states: aligned_states(frames, &chain, &v0, &g, &bg, &r_align),
        linear_gravity_norm: lin.linear_gravity_norm,
        features_used: sys.features,
        observations_used: sys.observations,
        observations_rejected: rejected,
        gyro_bias: bg,
        tilt_sigma_rad: lin.tilt_sigma_rad,
        velocity_sigma_m_s: lin.velocity_sigma_m_s,
        tracks: aligned_tracks(&obs, &mask, &sys, &v0, &g, &r_align),
    })
}

/// Observations per feature seen in at least `MIN_FEATURE_OBS` frames: `(frame index,
/// normalised [x, y, 1])`, frames in order, features by ascending id (deterministic order).
fn observations_by_feature(frames: &[CameraFrame]) -> Vec<Vec<(usize, Vector3<f64>)>> {
    // Observations per feature id (sorted ids: deterministic order).
    let mut by_id: HashMap<u64, Vec<(usize, Vector3<f64>)>> = HashMap::new();
    for (k, f) in frames.iter().enumerate() {
        for o in &f.features {
            if o.x.is_finite() && o.y.is_finite() {
                by_id
                    .entry(o.id)
                    .or_default()
                    .push((k, Vector3::new(o.x, o.y, 1.0)));
            }
        }
    }
    let mut ids: Vec<_> = by_id
        .keys()
        .copied()
        .filter(|id| by_id[id].len() >= MIN_FEATURE_OBS)
        .collect();
    ids.sort_unstable();
    ids.iter()
        .map(|id| by_id.remove(id).expect("key listed"))
        .collect()
}

/// Gyroscope bias and inlier mask: the bias estimate ([`estimate_gyro_bias`], if enabled),
/// then with an outlier threshold one round of [`reject_outliers`] and the bias again. Returns
/// the bias and the number of observations dropped.
fn bias_and_inliers(
    obs: &[Vec<(usize, Vector3<f64>)>],
    mask: &mut [Vec<bool>],
    pre: &[Preintegration],
    ext: &Extrinsics,
    opts: &InitOptions,
) -> (Vector3<f64>, usize) {
    let mut bg = Vector3::zeros();
    let mut rejected = 0usize;
    // Two rounds: bias, then outliers against the biased-corrected solution, then bias again.
    let rounds = if opts.outlier_angle_rad.is_some() {
        2
    } else {
        1
    };
    for round in 0..rounds {
        if opts.estimate_gyro_bias {
            bg = estimate_gyro_bias(obs, mask, pre, ext, bg);
        }
        if round + 1 == rounds {
            break;
        }
        let Some(thr) = opts.outlier_angle_rad else {
            break;
        };
        let Some(dropped) = reject_outliers(obs, mask, pre, &bg, ext, thr) else {
            break;
        };
        rejected += dropped;
    }
    (bg, rejected)
}

/// Drops the observations more than `thr` off the ray to their point in the linear solution at
/// gyroscope bias `bg` (a point behind the camera is an outlier). Returns how many were dropped,
/// `None` if the system is singular.
fn reject_outliers(
    obs: &[Vec<(usize, Vector3<f64>)>],
    mask: &mut [Vec<bool>],
    pre: &[Preintegration],
    bg: &Vector3<f64>,
    ext: &Extrinsics,
    thr: f64,
) -> Option<usize> {
    let mut rejected = 0usize;
    let chain = imu_chain(pre, bg);
    let sys = build_system(obs, mask, &chain, ext);
    let (z, _) = sys.solve()?;
    let v0: Vector3<f64> = z.fixed_rows::<3>(0).into_owned();
    let g: Vector3<f64> = z.fixed_rows::<3>(3).into_owned();
    for ((o, m), e) in obs.iter().zip(mask.iter_mut()).zip(&sys.elim) {
        let Some((a_ff_inv, a_fz, b_f)) = e else {
            continue;
        };
        let x = a_ff_inv * (b_f - a_fz * z);
        for (&(k, b), keep) in o.iter().zip(m.iter_mut()) {
            let tk = chain.t[k];
            let centre = chain.s[k] + chain.rot[k] * ext.tic + v0 * tk + 0.5 * g * tk * tk;
            let u = (chain.rot[k] * (ext.ric * b)).normalize();
            let ray = x - centre;
            // Angle between the observed bearing and the ray to the point (behind = outlier).
            let ang = if ray.dot(&u) > 0.0 {
                u.cross(&ray).norm().atan2(u.dot(&ray))
            } else {
                std::f64::consts::PI
            };
            if *keep && ang > thr {
                *keep = false;
                rejected += 1;
            }
        }
    }
    Some(rejected)
}

/// The unconstrained linear solution's gravity with its quality numbers.
struct LinearSolution {
    g: Vector3<f64>,
    linear_gravity_norm: f64,
    tilt_sigma_rad: f64,
    velocity_sigma_m_s: f64,
}

/// Solves the reduced system for `(v₀, g)` and applies the gates, in this order: enough
/// features, an observable system (`MIN_RELATIVE_EIGENVALUE`), the gravity norm
/// (`MAX_GRAVITY_NORM_ERROR`) and the uncertainty limits of `opts`.
fn linear_solution(sys: &System, opts: &InitOptions) -> Result<LinearSolution, SlamError> {
    let used = sys.features;
    if used < MIN_FEATURES {
        return Err(SlamError::Input(format!(
            "initialization: only {used} features seen in ≥ {MIN_FEATURE_OBS} frames with parallax"
        )));
    }
    let a_zz = sys.a_zz;
    let eig = a_zz.symmetric_eigenvalues();
    if !(eig.min() > MIN_RELATIVE_EIGENVALUE * eig.max()) {
        return Err(SlamError::Input(
            "initialization: velocity/gravity not observable (too little motion)".into(),
        ));
    }
    let (z, cost) = sys
        .solve()
        .ok_or_else(|| SlamError::LinearSolve("initialization system".into()))?;
    let g: Vector3<f64> = z.fixed_rows::<3>(3).into_owned();
    let linear_gravity_norm = g.norm();
    // Uncertainty: residual variance per scalar row (a cross product has rank 2) times A⁻¹.
    let dof = (2 * sys.observations).saturating_sub(3 * used + 6).max(1) as f64;
    let cov = a_zz
        .try_inverse()
        .unwrap_or_else(|| Matrix6::identity() * f64::INFINITY)
        * (cost.max(0.0) / dof);
    let g_dir = g.normalize();
    let cov_g = cov.fixed_view::<3, 3>(3, 3).into_owned();
    // Tilt σ: gravity uncertainty across its direction, over |g|.
    let proj = Matrix3::identity() - g_dir * g_dir.transpose();
    let tilt_sigma_rad = (proj * cov_g * proj).trace().max(0.0).sqrt() / GRAVITY_M_S2;
    let velocity_sigma_m_s = cov.fixed_view::<3, 3>(0, 0).trace().max(0.0).sqrt();
    if (linear_gravity_norm - GRAVITY_M_S2).abs() > MAX_GRAVITY_NORM_ERROR
        || !linear_gravity_norm.is_finite()
    {
        return Err(SlamError::Input(format!(
            "initialization: gravity norm {linear_gravity_norm:.3} m/s² is not {GRAVITY_M_S2}"
        )));
    }
    if !(tilt_sigma_rad <= opts.max_tilt_sigma_rad
        && velocity_sigma_m_s <= opts.max_velocity_sigma_m_s)
    {
        return Err(SlamError::Input(format!(
            "initialization: solution too uncertain (tilt σ {tilt_sigma_rad:.4} rad, velocity σ {velocity_sigma_m_s:.3} m/s)"
        )));
    }
    Ok(LinearSolution {
        g,
        linear_gravity_norm,
        tilt_sigma_rad,
        velocity_sigma_m_s,
    })
}

/// VINS `RefineGravity` (`initial_aligment.cpp`): `g = G·normalize(g₀ + B·w)` on the tangent
/// plane of the current direction, four times, re-solving `v₀` with it. Returns `(v₀, g)`.
fn refine_gravity(
    a_zz: &Matrix6<f64>,
    b_z: &Vector6<f64>,
    g_linear: Vector3<f64>,
) -> Result<(Vector3<f64>, Vector3<f64>), SlamError> {
    let mut v0 = Vector3::zeros();
    let mut g = g_linear;
    for _ in 0..4 {
        let g0 = g.normalize() * GRAVITY_M_S2;
        let tmp = if g0.normalize().x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::z()
        };
        let b1 = (tmp - g0.normalize() * g0.normalize().dot(&tmp)).normalize();
        let b2 = g0.normalize().cross(&b1);
        // z = M·y + c, y = [v₀, w].
        let mut m = SMatrix::<f64, 6, 5>::zeros();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&Matrix3::identity());
        m.fixed_view_mut::<3, 1>(3, 3).copy_from(&b1);
        m.fixed_view_mut::<3, 1>(3, 4).copy_from(&b2);
        let mut c = Vector6::zeros();
        c.fixed_rows_mut::<3>(3).copy_from(&g0);
        let lhs = m.transpose() * a_zz * m;
        let rhs = m.transpose() * (b_z - a_zz * c);
        let y = lhs
            .cholesky()
            .ok_or_else(|| SlamError::LinearSolve("gravity refinement".into()))?
            .solve(&rhs);
        v0 = y.fixed_rows::<3>(0).into_owned();
        g = (g0 + b1 * y[3] + b2 * y[4]).normalize() * GRAVITY_M_S2;
    }
    Ok((v0, g))
}

/// The eliminated feature points at the solution `(v₀, g)`, rotated by `r_align`, with their
/// inlier observations (back-substitution `X_f = A_ff⁻¹·(b_f − A_fz·z)`).
fn aligned_tracks(
    obs: &[Vec<(usize, Vector3<f64>)>],
    mask: &[Vec<bool>],
    sys: &System,
    v0: &Vector3<f64>,
    g: &Vector3<f64>,
    r_align: &UnitQuaternion<f64>,
) -> Vec<InitTrack> {
    let mut z_final = Vector6::zeros();
    z_final.fixed_rows_mut::<3>(0).copy_from(v0);
    z_final.fixed_rows_mut::<3>(3).copy_from(g);
    obs.iter()
        .zip(mask)
        .zip(&sys.elim)
        .filter_map(|((o, m), e)| {
            let (a_ff_inv, a_fz, b_f) = e.as_ref()?;
            let x = a_ff_inv * (b_f - a_fz * z_final);
            Some(InitTrack {
                point_w: r_align * x,
                obs: o
                    .iter()
                    .zip(m)
                    .filter(|(_, keep)| **keep)
                    .map(|(ob, _)| *ob)
                    .collect(),
            })
        })
        .collect()
}

/// One state per frame from the solution `(v₀, g)`: `p_k = v₀·t_k + ½g·t_k² + S_k`,
/// `v_k = v₀ + g·t_k + V_k`, rotated by `r_align`; gyroscope bias `bg`, accelerometer bias zero.
fn aligned_states(
    frames: &[CameraFrame],
    chain: &ImuChain,
    v0: &Vector3<f64>,
    g: &Vector3<f64>,
    bg: &Vector3<f64>,
    r_align: &UnitQuaternion<f64>,
) -> Vec<FrameState> {
    let (v0, g, bg) = (*v0, *g, *bg);
    let (rot, t, s, vsum) = (&chain.rot, &chain.t, &chain.s, &chain.vsum);
    (0..frames.len())
        .map(|k| {
            let p = v0 * t[k] + 0.5 * g * t[k] * t[k] + s[k];
            let v = v0 + g * t[k] + vsum[k];
            FrameState {
                t: frames[k].t_s,
                p: r_align * p,
                q: r_align * rot[k],
                v: r_align * v,
                bg,
                ..FrameState::identity(frames[k].t_s)
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preintegration::ImuNoise;
    use crate::synthetic::{SimulatedImu, analytic_sequence};

    /// Noise-free analytic sequence: the closed form recovers gravity direction (roll, pitch)
    /// and the body-frame velocity exactly (up to the integration error).
    #[test]
    fn recovers_gravity_and_velocity_on_noise_free_data() {
        let seq = analytic_sequence(3.0, SimulatedImu::NoiseFree, 0.0, 5);
        let frames: Vec<CameraFrame> = seq.frames.as_ref().unwrap()[10..30].to_vec();
        let noise = ImuNoise {
            acc_n: 0.1,
            gyr_n: 0.01,
            acc_w: 0.001,
            gyr_w: 1e-4,
        };
        let pre: Vec<Preintegration> = frames
            .windows(2)
            .map(|w| {
                let s: Vec<_> = seq
                    .imu
                    .iter()
                    .filter(|s| s.t_s >= w[0].t_s - 1e-9 && s.t_s <= w[1].t_s + 1e-9)
                    .collect();
                Preintegration::over(s, Vector3::zeros(), Vector3::zeros(), noise).unwrap()
            })
            .collect();
        let ext = Extrinsics::from_isometry(&seq.camera.as_ref().unwrap().imu_from_cam());
        let res = closed_form_init(&frames, &pre, &ext).unwrap();
        assert!(
            (res.linear_gravity_norm - GRAVITY_M_S2).abs() < 1e-3,
            "{}",
            res.linear_gravity_norm
        );
        for (st, f) in res.states.iter().zip(&frames) {
            let truth = icd_data::interpolate_pose(&seq.groundtruth, f.t_s).unwrap();
            // Up direction in the body frame, and velocity in the body frame, are yaw-free.
            let up_est = st.q.inverse() * Vector3::z();
            let up_true = truth.orientation.inverse() * Vector3::z();
            assert!(
                up_est.angle(&up_true) < 1e-4,
                "tilt error {}",
                up_est.angle(&up_true)
            );
            let tr = crate::synthetic::LissajousTrajectory::gentle().state(f.t_s);
            let v_err = (st.q.inverse() * st.v - tr.q.inverse() * tr.v).norm();
            assert!(v_err < 1e-3, "velocity error {v_err}");
        }
        assert!(res.states[0].p.norm() < 1e-12);
    }

    #[test]
    fn too_little_input_is_an_error() {
        let ext = Extrinsics::from_isometry(&crate::synthetic::forward_camera());
        let frames = vec![CameraFrame::default(); 5];
        let noise = ImuNoise {
            acc_n: 0.1,
            gyr_n: 0.01,
            acc_w: 0.001,
            gyr_w: 1e-4,
        };
        let mut p = Preintegration::new(
            Vector3::new(0.0, 0.0, 9.81),
            Vector3::zeros(),
            Vector3::zeros(),
            Vector3::zeros(),
            noise,
        );
        p.push(0.05, Vector3::new(0.0, 0.0, 9.81), Vector3::zeros())
            .unwrap();
        assert!(closed_form_init(&frames, &vec![p.clone(); 4], &ext).is_err());
        assert!(closed_form_init(&frames[..2], &[p], &ext).is_err());
    }
}
