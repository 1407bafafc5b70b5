//! A synthetic window shared by the solver's tests, the marginalization tests and the
//! benchmarks in `examples/` (simulated: closed-form motion, noise-free measurements).
//!
//! Test fixture, not estimator code: compiled for this crate's unit tests and, for examples and
//! integration tests, with the `test-support` cargo feature. It must not be used by the
//! estimator or the runner.

use super::Problem;
use crate::factors::FrameFactor;
use crate::factors::imu::ImuFactor;
use crate::factors::prior::MarginalizationPrior;
use crate::factors::projection::{Extrinsics, ProjectionFactor};
use crate::preintegration::{ImuNoise, Preintegration};
use crate::state::FrameState;
use crate::synthetic::{LandmarkScene, LissajousTrajectory};
use nalgebra::Vector3;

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
            FrameState {
                t,
                p: s.p,
                q: s.q,
                v: s.v,
                ba: Vector3::zeros(),
                bg: Vector3::zeros(),
            }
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
            let mut p = Preintegration::new(
                s[0].acc_m_s2,
                s[0].gyro_rad_s,
                Vector3::zeros(),
                Vector3::zeros(),
                noise,
            );
            for k in s.windows(2) {
                p.push(k[1].t_s - k[0].t_s, k[1].acc_m_s2, k[1].gyro_rad_s)
                    .expect("finite simulated IMU");
            }
            p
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

/// IMU factors between consecutive frames, the window's projections (Huber 1), and with
/// `anchor` a tight prior on frame 0's pose, velocity and gyro bias (the gauge; the
/// accelerometer bias is left free).
pub fn window_problem(w: &Window, anchor: bool) -> Problem<'_> {
    let mut frame_factors: Vec<Box<dyn FrameFactor + '_>> = Vec::new();
    for (k, p) in w.pre.iter().enumerate() {
        frame_factors.push(Box::new(
            ImuFactor::new(k, k + 1, p).expect("positive-definite IMU covariance"),
        ));
    }
    if anchor {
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
