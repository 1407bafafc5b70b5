//! A synthetic window shared by the solver's tests, the marginalization tests and the
//! benchmarks in `examples/` (simulated: closed-form motion, noise-free measurements).
//!
//! Test fixture, not estimator code: compiled for this crate's unit tests and, for examples and
//! integration tests, with the `test-support` cargo feature. It must not be used by the
//! estimator or the runner.

use super::schur::damping_diag;
use super::{NormalEquations, Problem, Step};
use crate::factors::FrameFactor;
use crate::factors::imu::ImuFactor;
use crate::factors::prior::MarginalizationPrior;
use crate::factors::projection::{Extrinsics, ProjectionFactor};
use crate::preintegration::{ImuNoise, Preintegration};
use crate::state::{FRAME_DIM, FrameState};
use crate::synthetic::{LandmarkScene, LissajousTrajectory};
use nalgebra::{DMatrix, DVector, Vector3};

/// True states at 10 Hz, preintegrations from noise-free 1 kHz IMU, exact projections of a
/// landmark shell (3–8 m) seen in at least 4 frames, inverse depths from the truth.
pub struct Window {
    pub truth: Vec<FrameState>,
    pub pre: Vec<Preintegration>,
    pub projections: Vec<ProjectionFactor>,
    pub true_inv_depths: Vec<f64>,
    pub extrinsics: Extrinsics,
}

/// `n_frames` frames from t = 1 s of the gentle Lissajous trajectory, `n_landmarks` points on
/// the shell drawn with `seed`; projection weight VINS's `460/1.5`.
pub fn synthetic_window(n_frames: usize, n_landmarks: usize, seed: u64) -> Window {
    let tr = LissajousTrajectory::gentle();
    let t0 = 1.0;
    let dt = 0.1;
    let times: Vec<f64> = (0..n_frames).map(|k| t0 + k as f64 * dt).collect();
    let truth: Vec<FrameState> = times
        .iter()
        .map(|&t| {
            let s = tr.state(t);
            s.frame_state(t)
        })
        .collect();
    let noise = ImuNoise {
        acc_n: 0.08,
        gyr_n: 0.004,
        acc_w: 0.02,
        gyr_w: 5e-4,
    };
    let pre = times
        .windows(2)
        .map(|w| {
            let s = tr.imu(w[0], w[1], 1000.0);
            Preintegration::over(&s, Vector3::zeros(), Vector3::zeros(), noise)
                .expect("finite simulated IMU")
        })
        .collect();
    let scene = LandmarkScene::random_shell(n_landmarks, truth[0].p, 3.0, 8.0, seed);
    let ext = Extrinsics::from_isometry(&scene.imu_from_cam);
    let obs: Vec<_> = truth
        .iter()
        .map(|s| scene.observe(s.t, &s.p, &s.q))
        .collect();
    let mut projections = Vec::new();
    let mut true_inv_depths = Vec::new();
    for (id, l) in scene.landmarks.iter().enumerate() {
        let seen: Vec<(usize, Vector3<f64>)> = obs
            .iter()
            .enumerate()
            .filter_map(|(k, f)| {
                f.features
                    .iter()
                    .find(|o| o.id == id as u64)
                    .map(|o| (k, Vector3::new(o.x, o.y, 1.0)))
            })
            .collect();
        if seen.len() < 4 {
            continue;
        }
        let (a, pts_a) = seen[0];
        let pc = (nalgebra::Isometry3::from_parts(truth[a].p.into(), truth[a].q)
            * scene.imu_from_cam)
            .inverse()
            * nalgebra::Point3::from(*l);
        let lm = true_inv_depths.len();
        true_inv_depths.push(1.0 / pc.z);
        for &(k, pts) in &seen[1..] {
            projections.push(ProjectionFactor {
                i: a,
                j: k,
                landmark: lm,
                pts_i: pts_a,
                pts_j: pts,
                sqrt_info: 460.0 / 1.5,
            });
        }
    }
    Window {
        truth,
        pre,
        projections,
        true_inv_depths,
        extrinsics: ext,
    }
}

/// How [`window_problem`] fixes the window's gauge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Gauge {
    /// A tight prior on frame 0's pose, velocity and gyro bias (the accelerometer bias is left
    /// free).
    AnchorFirstFrame,
    /// No prior: the gauge stays free.
    Free,
}

/// IMU factors between consecutive frames, the window's projections (Huber 1) and the prior
/// `gauge` says.
pub fn window_problem(w: &Window, gauge: Gauge) -> Problem<'_> {
    let mut frame_factors: Vec<Box<dyn FrameFactor + '_>> = Vec::new();
    for (k, p) in w.pre.iter().enumerate() {
        frame_factors.push(Box::new(
            ImuFactor::new(k, k + 1, p).expect("positive-definite IMU covariance"),
        ));
    }
    if gauge == Gauge::AnchorFirstFrame {
        // Gauge: the first frame's pose, plus the biases (unobservable in 1 s otherwise).
        let mut sig = [1e-3; 15];
        for s in sig.iter_mut().skip(6).take(3) {
            *s = f64::INFINITY;
        }
        frame_factors.push(Box::new(MarginalizationPrior::from_state_prior(
            0, w.truth[0], &sig,
        )));
    }
    Problem {
        frame_factors,
        projections: w.projections.clone(),
        extrinsics: w.extrinsics,
        huber: Some(1.0),
    }
}

/// Reference solve of the same damped system with every landmark as an explicit variable
/// (dense LU on the full matrix): what the tests check the Schur path against.
pub fn solve_dense(ne: &NormalEquations, lambda: f64) -> Option<Step> {
    let dim = ne.hxx.nrows();
    let nl = ne.landmarks.len();
    let mut h = DMatrix::zeros(dim + nl, dim + nl);
    let mut g = DVector::zeros(dim + nl);
    h.view_mut((0, 0), (dim, dim)).copy_from(&ne.hxx);
    g.rows_mut(0, dim).copy_from(&ne.gx);
    for (k, lm) in ne.landmarks.iter().enumerate() {
        // Landmarks without observations get a unit diagonal so the system stays regular.
        h[(dim + k, dim + k)] = if lm.hll > 0.0 { lm.hll } else { 1.0 };
        g[dim + k] = lm.gl;
        for (a, va) in &lm.hxl {
            for r in 0..6 {
                h[(a * FRAME_DIM + r, dim + k)] = va[r];
                h[(dim + k, a * FRAME_DIM + r)] = va[r];
            }
        }
    }
    let mut hd = h.clone();
    for k in 0..dim + nl {
        let base = if k < dim {
            ne.hxx[(k, k)]
        } else {
            ne.landmarks[k - dim].hll
        };
        if k >= dim && !(ne.landmarks[k - dim].hll > 0.0) {
            continue;
        }
        hd[(k, k)] += lambda * damping_diag(base);
    }
    let d = -hd.lu().solve(&g)?;
    let dx = d.rows(0, dim).into_owned();
    let dl = d.rows(dim, nl).into_owned();
    let model = -(g.dot(&d) + 0.5 * d.dot(&(&h * &d)));
    Some(Step {
        dx,
        dl,
        model_decrease: model,
    })
}
