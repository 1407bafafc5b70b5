//! Analytic motion and landmark scenes: the independent truth for the estimator's tests and
//! benchmarks.
//!
//! Owns closed-form trajectories (position, orientation and their exact derivatives), noise-free
//! IMU sampling from them, random landmark maps and their exact projections into camera frames.
//! It must not use any estimator code (preintegration, factors, solver): it is what those are
//! checked against. The full simulator with realistic sensor errors lives in `icd-data::sim`.

use crate::geometry::{exp_so3, right_jacobian};
use crate::state::FrameState;
use icd_data::{
    CameraCalibration, CameraFrame, DistortionModel, FeatureObservation, GRAVITY_M_S2, ImuSample,
    PoseSample, Sequence, SequenceSource,
};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Exact kinematic state of the body at one instant.
#[derive(Debug, Clone, Copy)]
pub struct TruthState {
    pub p: Vector3<f64>,
    pub q: UnitQuaternion<f64>,
    pub v: Vector3<f64>,
    /// World acceleration (without gravity) \[m/s²\].
    pub a_world: Vector3<f64>,
    /// Body angular rate \[rad/s\].
    pub omega_body: Vector3<f64>,
}

impl TruthState {
    /// This truth as the window state at time `t`: its pose and velocity, zero biases (the
    /// simulated IMU has none).
    pub fn frame_state(&self, t: f64) -> FrameState {
        FrameState {
            t,
            p: self.p,
            q: self.q,
            v: self.v,
            ba: Vector3::zeros(),
            bg: Vector3::zeros(),
        }
    }

    /// Noise-free accelerometer reading (specific force, body frame): `Rᵀ(a + (0,0,g))`.
    pub fn specific_force(&self) -> Vector3<f64> {
        self.q.inverse() * (self.a_world + Vector3::new(0.0, 0.0, GRAVITY_M_S2))
    }
}

/// A smooth closed-form trajectory: sinusoidal position and orientation `R(t) = Exp(φ(t))` with
/// a sinusoidal rotation vector, whose body rate is exactly `ω = Jr(φ)·φ̇`.
#[derive(Debug, Clone)]
pub struct LissajousTrajectory {
    /// Position amplitudes \[m\], angular frequencies \[rad/s\] and phases, per axis.
    pub pos_amp: Vector3<f64>,
    pub pos_freq: Vector3<f64>,
    pub pos_phase: Vector3<f64>,
    /// Constant drift velocity \[m/s\] added to the position (keeps parallax non-degenerate).
    pub drift: Vector3<f64>,
    /// Rotation-vector amplitudes \[rad\], frequencies \[rad/s\], and a constant yaw rate \[rad/s\].
    pub rot_amp: Vector3<f64>,
    pub rot_freq: Vector3<f64>,
    pub yaw_rate: f64,
}

impl LissajousTrajectory {
    /// FPV-like aggressive motion: |ω| of a few rad/s, |a| of several m/s².
    pub fn aggressive() -> Self {
        Self {
            pos_amp: Vector3::new(3.0, 2.0, 0.6),
            pos_freq: Vector3::new(1.1, 1.7, 2.3),
            pos_phase: Vector3::new(0.0, 0.5, 1.0),
            drift: Vector3::new(0.5, 0.2, 0.0),
            rot_amp: Vector3::new(0.4, 0.35, 0.5),
            rot_freq: Vector3::new(2.0, 2.9, 1.3),
            yaw_rate: 0.6,
        }
    }

    /// Gentler motion for the estimator tests (a camera keeps seeing the landmark box).
    pub fn gentle() -> Self {
        Self {
            pos_amp: Vector3::new(1.5, 1.0, 0.3),
            pos_freq: Vector3::new(0.8, 1.1, 1.5),
            pos_phase: Vector3::new(0.0, 0.5, 1.0),
            drift: Vector3::new(0.3, 0.1, 0.0),
            rot_amp: Vector3::new(0.15, 0.12, 0.3),
            rot_freq: Vector3::new(1.2, 1.6, 0.9),
            yaw_rate: 0.0,
        }
    }

    /// The exact state at time `t`.
    pub fn state(&self, t: f64) -> TruthState {
        let mut p = self.drift * t;
        let mut v = self.drift;
        let mut a = Vector3::zeros();
        for k in 0..3 {
            let (am, w, ph) = (self.pos_amp[k], self.pos_freq[k], self.pos_phase[k]);
            p[k] += am * (w * t + ph).sin();
            v[k] += am * w * (w * t + ph).cos();
            a[k] -= am * w * w * (w * t + ph).sin();
        }
        let mut phi = Vector3::zeros();
        let mut phi_dot = Vector3::zeros();
        for k in 0..3 {
            phi[k] = self.rot_amp[k] * (self.rot_freq[k] * t).sin();
            phi_dot[k] = self.rot_amp[k] * self.rot_freq[k] * (self.rot_freq[k] * t).cos();
        }
        // Yaw spin on top: R = Rz(ψ t)·Exp(φ) → ω_body = Exp(φ)ᵀ·(0,0,ψ) + Jr(φ)·φ̇.
        let r_phi = exp_so3(&phi);
        let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw_rate * t);
        let omega_body = r_phi.inverse() * Vector3::new(0.0, 0.0, self.yaw_rate)
            + right_jacobian(&phi) * phi_dot;
        TruthState {
            p,
            q: rz * r_phi,
            v,
            a_world: a,
            omega_body,
        }
    }

    /// Noise-free IMU samples on `[t0, t1]` at `rate_hz` (instantaneous, as OpenVINS samples).
    pub fn imu(&self, t0: f64, t1: f64, rate_hz: f64) -> Vec<ImuSample> {
        let n = ((t1 - t0) * rate_hz).round() as usize;
        (0..=n)
            .map(|k| {
                let t = t0 + k as f64 / rate_hz;
                let s = self.state(t);
                ImuSample {
                    t_s: t,
                    gyro_rad_s: s.omega_body,
                    acc_m_s2: s.specific_force(),
                }
            })
            .collect()
    }
}

/// A landmark map and a pinhole camera rigidly mounted on the body.
#[derive(Debug, Clone)]
pub struct LandmarkScene {
    pub landmarks: Vec<Vector3<f64>>,
    /// `T_imu_cam`.
    pub imu_from_cam: Isometry3<f64>,
    /// Half field of view on the normalised plane (|x|, |y| ≤ this).
    pub half_fov_normalized: f64,
    /// Maximum features reported per frame.
    pub max_features: usize,
}

impl LandmarkScene {
    /// Landmarks uniformly in a shell around the trajectory region, a forward-looking camera
    /// (camera z along body x, as the UZH-FPV forward rig).
    pub fn random_shell(n: usize, center: Vector3<f64>, r_min: f64, r_max: f64, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let landmarks = (0..n)
            .map(|_| {
                // Uniform direction and radius in [r_min, r_max].
                let d = loop {
                    let d: Vector3<f64> = Vector3::new(
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                    );
                    let n2 = d.norm_squared();
                    if n2 > 1e-3 && n2 <= 1.0 {
                        break d / n2.sqrt();
                    }
                };
                center + d * rng.random_range(r_min..r_max)
            })
            .collect();
        Self {
            landmarks,
            imu_from_cam: forward_camera(),
            half_fov_normalized: 1.0,
            max_features: 150,
        }
    }

    /// Exact projections of every visible landmark at body pose `(p, q)`; ids are landmark
    /// indices. `vx, vy` are left zero (the estimator does not estimate the time offset).
    pub fn observe(&self, t: f64, p: &Vector3<f64>, q: &UnitQuaternion<f64>) -> CameraFrame {
        let world_from_cam = Isometry3::from_parts((*p).into(), *q) * self.imu_from_cam;
        let cam_from_world = world_from_cam.inverse();
        let mut features = Vec::new();
        for (id, l) in self.landmarks.iter().enumerate() {
            let pc = cam_from_world * nalgebra::Point3::from(*l);
            if pc.z < 0.3 {
                continue;
            }
            let (x, y) = (pc.x / pc.z, pc.y / pc.z);
            if x.abs() > self.half_fov_normalized || y.abs() > self.half_fov_normalized {
                continue;
            }
            features.push(FeatureObservation {
                id: id as u64,
                x,
                y,
                u_px: 300.0 * x + 320.0,
                v_px: 300.0 * y + 240.0,
                vx_per_s: 0.0,
                vy_per_s: 0.0,
            });
            if features.len() >= self.max_features {
                break;
            }
        }
        CameraFrame { t_s: t, features }
    }
}

/// The forward rig: camera z = body x, camera x = −body y, camera y = −body z, a few cm offset.
pub fn forward_camera() -> Isometry3<f64> {
    let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0,
    ));
    Isometry3::from_parts(
        Vector3::new(0.02, 0.01, -0.005).into(),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// The IMU readings of [`analytic_sequence`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimulatedImu {
    /// The closed-form trajectory's exact readings.
    NoiseFree,
    /// Kalibr-like white noise at 1 kHz (from the sequence's seed) and a constant bias.
    Noisy,
}

/// A sequence from the closed-form trajectory: 1 kHz IMU (`imu`), 500 Hz ground truth, 20 Hz
/// feature frames (pixel noise σ `pixel_sigma`, none at 0).
pub fn analytic_sequence(
    duration: f64,
    imu: SimulatedImu,
    pixel_sigma: f64,
    seed: u64,
) -> Sequence {
    let imu_noise = imu == SimulatedImu::Noisy;
    let tr = LissajousTrajectory::gentle();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut imu = tr.imu(0.0, duration, 1000.0);
    if imu_noise {
        // Kalibr-like densities at 1 kHz: σ = density·√rate.
        let na = Normal::new(0.0, 2e-3 * 1000f64.sqrt()).unwrap();
        let ng = Normal::new(0.0, 1.7e-4 * 1000f64.sqrt()).unwrap();
        let (ba, bg) = (
            nalgebra::Vector3::new(0.05, -0.03, 0.04),
            nalgebra::Vector3::new(0.002, -0.001, 0.0015),
        );
        for s in &mut imu {
            s.acc_m_s2 += ba + nalgebra::Vector3::from_fn(|_, _| na.sample(&mut rng));
            s.gyro_rad_s += bg + nalgebra::Vector3::from_fn(|_, _| ng.sample(&mut rng));
        }
    }
    let groundtruth = (0..=(duration * 500.0) as usize)
        .map(|k| {
            let t = k as f64 / 500.0;
            let s = tr.state(t);
            PoseSample {
                t_s: t,
                position_m: s.p,
                orientation: s.q,
            }
        })
        .collect();
    let scene = LandmarkScene::random_shell(2000, tr.state(0.0).p, 4.0, 12.0, seed);
    let px = Normal::new(0.0, pixel_sigma.max(1e-12)).unwrap();
    let frames = (1..(duration * 20.0) as usize)
        .map(|k| {
            let t = k as f64 / 20.0;
            let s = tr.state(t);
            let mut f = scene.observe(t, &s.p, &s.q);
            if pixel_sigma > 0.0 {
                for o in &mut f.features {
                    o.x += px.sample(&mut rng);
                    o.y += px.sample(&mut rng);
                }
            }
            f
        })
        .collect();
    let iso = scene.imu_from_cam;
    let q = iso.rotation;
    let camera = CameraCalibration {
        width_px: 640,
        height_px: 480,
        fx: 300.0,
        fy: 300.0,
        cx: 320.0,
        cy: 240.0,
        distortion_model: DistortionModel::None,
        distortion: [0.0; 4],
        t_imu_cam_translation_m: iso.translation.vector.into(),
        t_imu_cam_quaternion_xyzw: [q.i, q.j, q.k, q.w],
        timeshift_cam_imu_s: 0.0,
        rate_hz: 20.0,
    };
    let imu_noise = imu_noise.then_some(icd_data::ImuNoiseDensities {
        accelerometer_noise_density: 2e-3,
        accelerometer_random_walk: 3e-3,
        gyroscope_noise_density: 1.7e-4,
        gyroscope_random_walk: 2e-5,
        rate_hz: 1000.0,
    });
    Sequence {
        name: "analytic".into(),
        imu,
        groundtruth,
        frames: Some(frames),
        camera: Some(camera),
        images: None,
        imu_noise,
        imu_sensor_noise: None,
        source: SequenceSource::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed-form derivatives agree with central differences of the closed-form pose.
    #[test]
    fn derivatives_match_finite_differences() {
        let tr = LissajousTrajectory::aggressive();
        let h = 1e-5;
        for &t in &[0.0, 0.7, 3.3] {
            let (s, sp, sm) = (tr.state(t), tr.state(t + h), tr.state(t - h));
            assert!(((sp.p - sm.p) / (2.0 * h) - s.v).norm() < 1e-8);
            assert!(((sp.v - sm.v) / (2.0 * h) - s.a_world).norm() < 1e-7);
            let w = crate::geometry::log_so3(&(sm.q.inverse() * sp.q)) / (2.0 * h);
            assert!((w - s.omega_body).norm() < 1e-7, "{w} vs {}", s.omega_body);
        }
    }
}
