//! The fits of the mounting: Wahba's closed form for the start, Gauss–Newton over the rotation
//! and the per-sequence biases on a chosen [`Weighting`] of the evidence, outlier rejection,
//! and the three fits (gyro-only, accelerometer-only, joint) of [`fit_all`].
//!
//! It fits given evidence; it must not read data or integrate the IMU (see `evidence`).

use super::evidence::{AccelBlock, Evidence, GyroBlock, StepIntegrals, exp_so3, log_so3};
use super::{MountingFit, MountingOptions};
use crate::so3::skew;
use nalgebra::{DMatrix, DVector, Matrix3, UnitQuaternion, Vector3};

/// Wahba's problem: the rotation `R` minimising `Σ‖a_i − R b_i‖²`.
pub(super) fn wahba(pairs: impl Iterator<Item = (Vector3<f64>, Vector3<f64>)>) -> Matrix3<f64> {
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
pub(super) struct State {
    pub(super) r: Matrix3<f64>,
    pub(super) bg: Vec<Vector3<f64>>,
    pub(super) ba: Vec<Vector3<f64>>,
}

pub(super) fn gyro_residual(b: &GyroBlock, s: &State) -> Vector3<f64> {
    b.phi_gt - s.r * (b.phi_imu - s.bg[b.seq] * b.dt)
}

pub(super) fn accel_residual(b: &AccelBlock, steps: &[StepIntegrals], s: &State) -> Vector3<f64> {
    let mut pred = Vector3::zeros();
    for &(i, c0, c1) in &b.terms {
        let st = &steps[i];
        let v = st.u0 * c0 + st.u1 * c1 - (st.m0 * c0 + st.m1 * c1) * s.ba[b.seq];
        pred += st.r_world_gt * (s.r * v);
    }
    b.lhs - pred
}

pub(super) fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// Which evidence a Gauss–Newton fit uses and how much: the only differences between the
/// gyro-only, accelerometer-only and joint fits.
#[derive(Clone, Copy)]
pub(super) struct Weighting<'a> {
    /// Weight of the gyro blocks (0: gyro biases not estimated).
    pub(super) gyro: f64,
    /// Weight of the accelerometer blocks (0: accelerometer biases not estimated).
    pub(super) accel: f64,
    /// Gyro blocks used (inliers).
    pub(super) keep_gyro: &'a [bool],
    /// Accelerometer blocks used (inliers).
    pub(super) keep_accel: &'a [bool],
}

/// Gauss–Newton over `δ` (`R ← R Exp(δ)`), the gyro biases (if `weighting.gyro > 0`) and the
/// accelerometer biases (if `weighting.accel > 0`), on the blocks the weighting keeps.
pub(super) fn gauss_newton(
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

pub(super) fn fit_of(ev: &Evidence, s: &State, keep_g: &[bool], keep_a: &[bool]) -> MountingFit {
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
pub(super) fn inliers(res: &[f64], k: f64) -> Vec<bool> {
    let r = rms(res);
    res.iter().map(|&x| x <= k * r).collect()
}

pub(super) fn angle_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    log_so3(&(a.transpose() * b)).norm().to_degrees()
}

/// The fits of one set of sequences (all pooled): gyro-only, accelerometer-only, joint.
pub(super) fn fit_all(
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
