//! Step 3 of the initializer: bundle adjustment of the closed form's solution over the buffer
//! (LM with the window's IMU and projection factors, both biases free, gauge fixed by a prior
//! on frame 0). Why it exists is measured in the parent module's doc: the closed form's
//! algebraic error biases the metric scale under pixel noise.
//!
//! Owns the refinement's options and problem assembly. It must not touch the sliding window or
//! run the closed form.

use super::{InitResult, MIN_FEATURE_OBS, MIN_FEATURES};
use crate::SlamError;
use crate::factors::FrameFactor;
use crate::factors::imu::ImuFactor;
use crate::factors::prior::MarginalizationPrior;
use crate::factors::projection::{Extrinsics, ProjectionFactor};
use crate::preintegration::Preintegration;
use crate::solver::{Problem, SolveSummary, SolverOptions, Termination, Variables, solve};
use crate::state::FRAME_DIM;
use crate::state::FrameState;
use nalgebra::{Matrix3, Vector3};

/// Settings of [`refine_bundle_adjustment`].
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct RefineOptions {
    /// Projection σ on the normalised plane (the estimator's).
    pub projection_sigma: f64,
    /// Huber threshold on the whitened projection residual (the estimator's).
    pub huber: f64,
    /// LM iterations (each attempted step counts).
    pub max_iterations: usize,
    /// σ of the prior on frame 0 that fixes the gauge: position \[m\] and yaw \[rad\] tight, tilt,
    /// velocity and biases loose (they are what the refinement is for).
    pub gauge_sigma: f64,
    pub tilt_sigma_rad: f64,
    pub velocity_sigma_m_s: f64,
    pub accel_bias_sigma_m_s2: f64,
    pub gyro_bias_sigma_rad_s: f64,
}

impl Default for RefineOptions {
    fn default() -> Self {
        // Bias σ: 0.2 m/s² and 0.1 rad/s, about the MPU-6500-class turn-on tolerances (3σ 0.6
        // m/s², 0.09 rad/s), so the prior only regularises.
        Self {
            projection_sigma: 1.5 / 460.0,
            huber: 1.0,
            max_iterations: 30,
            gauge_sigma: 1e-3,
            tilt_sigma_rad: 1.0,
            velocity_sigma_m_s: 10.0,
            accel_bias_sigma_m_s2: 0.2,
            gyro_bias_sigma_rad_s: 0.1,
        }
    }
}

/// What the refinement returns.
#[derive(Debug, Clone)]
pub struct Refined {
    pub states: Vec<FrameState>,
    pub summary: SolveSummary,
    /// RMS reprojection error of the projections at the solution [normalised-plane units].
    pub reprojection_rms: f64,
    pub projections: usize,
}

/// Visual-inertial bundle adjustment over the initializer's buffer (the role of VINS's
/// `GlobalSFM` bundle adjustment + the first window optimisation): IMU factors between
/// consecutive frames (repropagated at the estimated gyroscope bias), inverse-depth
/// projections anchored at each track's first observation (Huber), a prior on frame 0 that
/// fixes position and yaw. The closed form minimises an algebraic error whose weight grows with
/// depth; this replaces it by the reprojection error, and frees both biases.
pub fn refine_bundle_adjustment(
    init: &InitResult,
    pre: &[Preintegration],
    ext: &Extrinsics,
    opts: &RefineOptions,
) -> Result<Refined, SlamError> {
    let n = init.states.len();
    if pre.len() + 1 != n {
        return Err(SlamError::Input(format!(
            "refinement needs n−1 = {} preintegrations, got {}",
            n - 1,
            pre.len()
        )));
    }
    let pre: Vec<Preintegration> = pre
        .iter()
        .map(|p| {
            let mut p = p.clone();
            p.repropagate(Vector3::zeros(), init.gyro_bias);
            p
        })
        .collect();
    let s0 = init.states[0];
    let mut sig = [0.0; FRAME_DIM];
    for (k, v) in sig.iter_mut().enumerate() {
        *v = [
            opts.gauge_sigma,
            opts.gauge_sigma,
            opts.velocity_sigma_m_s,
            opts.accel_bias_sigma_m_s2,
            opts.gyro_bias_sigma_rad_s,
        ][k / 3];
    }
    let prior = MarginalizationPrior::from_state_prior(0, s0, &sig);
    // Rotation block in world axes (as `Estimator::initialize`): tilt loose, yaw tight.
    let mut jac = prior.jacobian.clone();
    let w = Matrix3::from_diagonal(&Vector3::new(
        1.0 / opts.tilt_sigma_rad,
        1.0 / opts.tilt_sigma_rad,
        1.0 / opts.gauge_sigma,
    ));
    jac.view_mut((3, 3), (3, 3))
        .copy_from(&(w * s0.q.to_rotation_matrix().into_inner()));
    let prior =
        MarginalizationPrior::new(prior.slots, prior.linearization_point, jac, prior.residual);
    let mut frame_factors: Vec<Box<dyn FrameFactor + '_>> = vec![Box::new(prior)];
    for (k, p) in pre.iter().enumerate() {
        if let Some(f) = ImuFactor::new(k, k + 1, p) {
            frame_factors.push(Box::new(f));
        }
    }
    let sqrt_info = 1.0 / opts.projection_sigma;
    let mut projections = Vec::new();
    let mut inv_depths = Vec::new();
    for tr in &init.tracks {
        let Some(&(a, pts_a)) = tr.obs.first() else {
            continue;
        };
        if tr.obs.len() < MIN_FEATURE_OBS {
            continue;
        }
        let st = &init.states[a];
        let r_wc = st.q.to_rotation_matrix().into_inner() * ext.ric;
        let pc = r_wc.transpose() * (tr.point_w - (st.q * ext.tic + st.p));
        if !(pc.z > 0.1) {
            continue;
        }
        let lm = inv_depths.len();
        inv_depths.push(1.0 / pc.z);
        for &(j, pts_j) in &tr.obs[1..] {
            projections.push(ProjectionFactor {
                i: a,
                j,
                landmark: lm,
                pts_i: pts_a,
                pts_j,
                sqrt_info,
            });
        }
    }
    if inv_depths.len() < MIN_FEATURES {
        return Err(SlamError::Input(format!(
            "refinement: only {} features in front of the cameras",
            inv_depths.len()
        )));
    }
    let problem = Problem {
        frame_factors,
        projections,
        extrinsics: *ext,
        huber: Some(opts.huber),
    };
    let mut vars = Variables {
        frames: init.states.clone(),
        inv_depths,
    };
    let solver = SolverOptions {
        max_iterations: opts.max_iterations,
        max_time_s: f64::INFINITY,
        ..SolverOptions::default()
    };
    let summary = solve(&problem, &mut vars, &solver);
    if summary.termination == Termination::Failed || !vars.frames.iter().all(|f| f.is_finite()) {
        return Err(SlamError::Diverged(format!(
            "initial bundle adjustment: {:?}",
            summary.termination
        )));
    }
    let mut sq = 0.0;
    let mut cnt = 0usize;
    for p in &problem.projections {
        if let Some(r) = p.residual(
            &vars.frames[p.i],
            &vars.frames[p.j],
            vars.inv_depths[p.landmark],
            ext,
        ) {
            sq += (r / sqrt_info).norm_squared();
            cnt += 1;
        }
    }
    let reprojection_rms = (sq / cnt.max(1) as f64).sqrt();
    Ok(Refined {
        states: vars.frames,
        summary,
        reprojection_rms,
        projections: cnt,
    })
}
