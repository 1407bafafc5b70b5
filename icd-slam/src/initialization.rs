//! Visual-inertial initialization without ground truth.
//!
//! Owns a closed-form linear initializer (Martinelli 2014; Kaiser, Martinelli, Fontana &
//! Scaramuzza, RA-L 2017) instead of VINS's SfM + `VisualIMUAlignment` (vio-digest §1.9):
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
//! exact on noise-free data (tested). The gyroscope bias is taken as zero here; the sliding
//! window estimates it from the first optimisation on (documented deviation from
//! `solveGyroscopeBias`). It fails cleanly (error, caller retries later) on too little motion,
//! too few tracked features or a gravity norm off by more than `MAX_GRAVITY_NORM_ERROR` (0.5 m/s², VINS's value).
//!
//! Known limitation (measured): on the realistic simulated indoor_forward_3 (turn-on gyro bias
//! σ 0.03 rad/s, accelerometer bias σ 0.2 m/s², vibration) the first accepted solution has a
//! 0.32-rad tilt and 7.6 m/s velocity error and the run diverges; a 0.15 m/s² gravity-norm gate
//! still accepts a 0.30-rad solution and breaks the noisy analytic test. The error is the same
//! (≈0.32 rad, ≈7.6 m/s, |g| ≈ 9.33) with the simulator's turn-on biases, outliers, vibration or
//! pixel noise switched off one at a time, and a 1e-5 conditioning gate does not reject it; the
//! `--ideal` simulation initializes exactly. So the cause is a systematic difference between the
//! ideal and realistic simulations not yet identified (candidates: IMU scale/misalignment,
//! quantisation, a camera–IMU time offset). Next: find it with the simulator's per-error
//! switches, then add a nonlinear refinement (bundle adjustment over the buffer with the
//! existing solver, biases free).
//!
//! It must not touch the sliding window: it returns states the estimator is initialized with.

use crate::factors::projection::Extrinsics;
use crate::geometry::{gravity_aligned_rotation, skew};
use crate::preintegration::Preintegration;
use crate::state::FrameState;
use crate::SlamError;
use icd_data::{CameraFrame, GRAVITY_M_S2};
use nalgebra::{Matrix3, Matrix6, SMatrix, UnitQuaternion, Vector3, Vector6};
use std::collections::HashMap;

/// Minimum frames in which a feature must be seen to enter the initializer.
const MIN_FEATURE_OBS: usize = 3;
/// Minimum number of such features.
const MIN_FEATURES: usize = 20;
/// Smallest accepted eigenvalue of the reduced (v₀, g) system relative to its largest: rejects
/// poorly excited windows (near-static starts), where tiny sensor errors move the solution far.
pub const MIN_RELATIVE_EIGENVALUE: f64 = 1e-9;
/// Largest accepted `| |g_linear| − 9.81 |` [m/s²].
pub const MAX_GRAVITY_NORM_ERROR: f64 = 0.5;

/// Result: one state per input frame (world z-up, yaw of frame 0 zero, frame 0 at the origin;
/// biases zero).
#[derive(Debug, Clone)]
pub struct InitResult {
    pub states: Vec<FrameState>,
    /// Gravity norm of the unconstrained linear solution [m/s²] (a quality indicator).
    pub linear_gravity_norm: f64,
    pub features_used: usize,
}

/// Initializes from frames `frames[0..n]` and the preintegrations `pre[k]` from frame k to
/// k + 1 (linearised at zero bias).
pub fn closed_form_init(frames: &[CameraFrame], pre: &[Preintegration], ext: &Extrinsics) -> Result<InitResult, SlamError> {
    let n = frames.len();
    if n < 4 || pre.len() != n - 1 {
        return Err(SlamError::Input(format!("initialization needs ≥ 4 frames and n−1 preintegrations, got {n}, {}", pre.len())));
    }
    // Rotations, times and the IMU-only parts S_k, V_k in frame-0 coordinates.
    let mut rot = vec![UnitQuaternion::identity(); n];
    let mut t = vec![0.0; n];
    let mut s = vec![Vector3::zeros(); n];
    let mut vsum = vec![Vector3::zeros(); n];
    for k in 1..n {
        let p = &pre[k - 1];
        t[k] = t[k - 1] + p.sum_dt;
        rot[k] = rot[k - 1] * p.delta_q;
        let rm = rot[k - 1];
        // S_k = S_{k−1} + V_{k−1}·Δt + R_{k−1}·δp (gravity and v₀ terms are separate unknowns).
        s[k] = s[k - 1] + vsum[k - 1] * p.sum_dt + rm * p.delta_p;
        vsum[k] = vsum[k - 1] + rm * p.delta_v;
    }
    // Observations per feature id.
    let mut obs: HashMap<u64, Vec<(usize, Vector3<f64>)>> = HashMap::new();
    for (k, f) in frames.iter().enumerate() {
        for o in &f.features {
            if o.x.is_finite() && o.y.is_finite() {
                obs.entry(o.id).or_default().push((k, Vector3::new(o.x, o.y, 1.0)));
            }
        }
    }
    let mut a_zz = Matrix6::<f64>::zeros();
    let mut b_z = Vector6::<f64>::zeros();
    let mut used = 0;
    let mut ids: Vec<_> = obs.keys().copied().collect();
    ids.sort_unstable();
    for id in ids {
        let o = &obs[&id];
        if o.len() < MIN_FEATURE_OBS {
            continue;
        }
        let mut a_ff = Matrix3::<f64>::zeros();
        let mut a_fz = SMatrix::<f64, 3, 6>::zeros();
        let mut b_f = Vector3::<f64>::zeros();
        let mut a_zz_f = Matrix6::<f64>::zeros();
        let mut b_z_f = Vector6::<f64>::zeros();
        for &(k, b) in o {
            let u = (rot[k] * (ext.ric * b)).normalize();
            let c = skew(&u);
            // Row block: C·X − t·C·v₀ − ½t²·C·g = C·(S_k + R_k·tic).
            let mut cz = SMatrix::<f64, 3, 6>::zeros();
            cz.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-c * t[k]));
            cz.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-c * (0.5 * t[k] * t[k])));
            let d = c * (s[k] + rot[k] * ext.tic);
            a_ff += c.transpose() * c;
            a_fz += c.transpose() * cz;
            b_f += c.transpose() * d;
            a_zz_f += cz.transpose() * cz;
            b_z_f += cz.transpose() * d;
        }
        // A point seen along (nearly) parallel rays is unconstrained in depth: skip it.
        let eig = a_ff.symmetric_eigenvalues();
        if eig.min() < 1e-3 * eig.max() || eig.min() <= 0.0 {
            continue;
        }
        let Some(a_ff_inv) = a_ff.try_inverse() else { continue };
        a_zz += a_zz_f - a_fz.transpose() * a_ff_inv * a_fz;
        b_z += b_z_f - a_fz.transpose() * a_ff_inv * b_f;
        used += 1;
    }
    if used < MIN_FEATURES {
        return Err(SlamError::Input(format!("initialization: only {used} features seen in ≥ {MIN_FEATURE_OBS} frames with parallax")));
    }
    let eig = a_zz.symmetric_eigenvalues();
    if !(eig.min() > MIN_RELATIVE_EIGENVALUE * eig.max()) {
        return Err(SlamError::Input("initialization: velocity/gravity not observable (too little motion)".into()));
    }
    let z = a_zz.cholesky().ok_or_else(|| SlamError::LinearSolve("initialization system".into()))?.solve(&b_z);
    let mut v0: Vector3<f64> = z.fixed_rows::<3>(0).into_owned();
    let mut g: Vector3<f64> = z.fixed_rows::<3>(3).into_owned();
    let linear_gravity_norm = g.norm();
    if (linear_gravity_norm - GRAVITY_M_S2).abs() > MAX_GRAVITY_NORM_ERROR || !linear_gravity_norm.is_finite() {
        return Err(SlamError::Input(format!("initialization: gravity norm {linear_gravity_norm:.3} m/s² is not {GRAVITY_M_S2}")));
    }
    // RefineGravity: g = G·normalize(g₀ + B·w), four times.
    for _ in 0..4 {
        let g0 = g.normalize() * GRAVITY_M_S2;
        let tmp = if g0.normalize().x.abs() < 0.9 { Vector3::x() } else { Vector3::z() };
        let b1 = (tmp - g0.normalize() * g0.normalize().dot(&tmp)).normalize();
        let b2 = g0.normalize().cross(&b1);
        // z = M·y + c, y = [v₀, w].
        let mut m = SMatrix::<f64, 6, 5>::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&Matrix3::identity());
        m.fixed_view_mut::<3, 1>(3, 3).copy_from(&b1);
        m.fixed_view_mut::<3, 1>(3, 4).copy_from(&b2);
        let mut c = Vector6::zeros();
        c.fixed_rows_mut::<3>(3).copy_from(&g0);
        let lhs = m.transpose() * a_zz * m;
        let rhs = m.transpose() * (b_z - a_zz * c);
        let y = lhs.cholesky().ok_or_else(|| SlamError::LinearSolve("gravity refinement".into()))?.solve(&rhs);
        v0 = y.fixed_rows::<3>(0).into_owned();
        g = (g0 + b1 * y[3] + b2 * y[4]).normalize() * GRAVITY_M_S2;
    }
    // Rotate so that gravity is −z (up = −g) with zero yaw at frame 0.
    let r_align = gravity_aligned_rotation(&(-g)).ok_or_else(|| SlamError::Input("zero gravity".into()))?;
    let states = (0..n)
        .map(|k| {
            let p = v0 * t[k] + 0.5 * g * t[k] * t[k] + s[k];
            let v = v0 + g * t[k] + vsum[k];
            FrameState { t: frames[k].t_s, p: r_align * p, q: r_align * rot[k], v: r_align * v, ..FrameState::identity(frames[k].t_s) }
        })
        .collect();
    Ok(InitResult { states, linear_gravity_norm, features_used: used })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preintegration::ImuNoise;
    use crate::synthetic::analytic_sequence;

    /// Noise-free analytic sequence: the closed form recovers gravity direction (roll, pitch)
    /// and the body-frame velocity exactly (up to the integration error).
    #[test]
    fn recovers_gravity_and_velocity_on_noise_free_data() {
        let seq = analytic_sequence(3.0, false, 0.0, 5);
        let frames: Vec<CameraFrame> = seq.frames.as_ref().unwrap()[10..30].to_vec();
        let noise = ImuNoise { acc_n: 0.1, gyr_n: 0.01, acc_w: 0.001, gyr_w: 1e-4 };
        let pre: Vec<Preintegration> = frames
            .windows(2)
            .map(|w| {
                let s: Vec<_> = seq.imu.iter().filter(|s| s.t_s >= w[0].t_s - 1e-9 && s.t_s <= w[1].t_s + 1e-9).collect();
                let mut p = Preintegration::new(s[0].acc_m_s2, s[0].gyro_rad_s, Vector3::zeros(), Vector3::zeros(), noise);
                for k in s.windows(2) {
                    p.push(k[1].t_s - k[0].t_s, k[1].acc_m_s2, k[1].gyro_rad_s).unwrap();
                }
                p
            })
            .collect();
        let ext = Extrinsics::from_isometry(&seq.camera.as_ref().unwrap().imu_from_cam());
        let res = closed_form_init(&frames, &pre, &ext).unwrap();
        assert!((res.linear_gravity_norm - GRAVITY_M_S2).abs() < 1e-3, "{}", res.linear_gravity_norm);
        for (st, f) in res.states.iter().zip(&frames) {
            let truth = icd_data::interpolate_pose(&seq.groundtruth, f.t_s).unwrap();
            // Up direction in the body frame, and velocity in the body frame, are yaw-free.
            let up_est = st.q.inverse() * Vector3::z();
            let up_true = truth.orientation.inverse() * Vector3::z();
            assert!(up_est.angle(&up_true) < 1e-4, "tilt error {}", up_est.angle(&up_true));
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
        let noise = ImuNoise { acc_n: 0.1, gyr_n: 0.01, acc_w: 0.001, gyr_w: 1e-4 };
        let mut p = Preintegration::new(Vector3::new(0.0, 0.0, 9.81), Vector3::zeros(), Vector3::zeros(), Vector3::zeros(), noise);
        p.push(0.05, Vector3::new(0.0, 0.0, 9.81), Vector3::zeros()).unwrap();
        assert!(closed_form_init(&frames, &vec![p.clone(); 4], &ext).is_err());
        assert!(closed_form_init(&frames[..2], &[p], &ext).is_err());
    }
}
