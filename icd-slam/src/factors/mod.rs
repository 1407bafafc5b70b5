//! Residuals of the sliding window with analytic Jacobians.
//!
//! Owns the residual functions and their whitening; every Jacobian is with respect to the
//! 15-dim right tangent of each frame it touches (`state::FrameState::retract`) and is checked by
//! central differences in its tests. Factors must not modify states or decide which factors
//! exist (that is the estimator) and must not solve anything (that is the solver).
//!
//! * [`imu::ImuFactor`] — 15-dim preintegration residual (`factor/imu_factor.h`).
//! * [`projection::ProjectionFactor`] — inverse-depth reprojection
//!   (`factor/projectionTwoFrameOneCamFactor.cpp`), robustified with Huber by the solver.
//! * [`prior::MarginalizationPrior`] — linear prior left by marginalization
//!   (`factor/marginalization_factor.cpp`).
//! * [`displacement::DisplacementFactor`] — the unbiased ICD-Net displacement residual (default).
//! * [`nn_velocity::VelocityFactor`] and [`smoothness::SmoothnessFactor`] — the paper's ICD-Net
//!   terms.
//!
//! The measurements these factors read come from [`crate::measurement`] (the source trait, the
//! oracle, the network, the frame alignment); `nn_velocity` re-exports them under their former
//! paths.

pub mod displacement;
pub mod imu;
pub mod nn_velocity;
pub mod prior;
pub mod projection;
pub mod smoothness;

use crate::state::FrameState;
use nalgebra::{DMatrix, DVector};

/// A whitened residual and its Jacobians, one `dim × 15` block per touched frame, in the order
/// of [`FrameFactor::frames`].
#[derive(Debug, Clone)]
pub struct Linearization {
    pub residual: DVector<f64>,
    pub jacobians: Vec<DMatrix<f64>>,
}

/// A factor on one or more whole frames (no landmarks). Residuals are already whitened
/// (multiplied by the square-root information) and enter the cost as `½‖r‖²`.
pub trait FrameFactor {
    /// Window slots this factor touches.
    fn frames(&self) -> Vec<usize>;
    /// Residual and Jacobians at `states[frames()[k]]`; `None` when the factor cannot be
    /// evaluated (degenerate input); the solver then leaves it out.
    fn linearize(&self, states: &[FrameState]) -> Option<Linearization>;
    /// Short name for summaries.
    fn name(&self) -> &'static str;
    /// `½‖r‖²` without Jacobians (the solver's cost of a trial step); `None` as for `linearize`.
    fn cost(&self, states: &[FrameState]) -> Option<f64> {
        self.linearize(states)
            .map(|l| 0.5 * l.residual.norm_squared())
    }
    /// Optional shortcut: the factor's own `(JᵀJ, Jᵀr, ½‖r‖²)` over its frames, for factors
    /// whose residual dimension is large but whose normal equations are cheap (the prior).
    fn normal_equations(&self, _states: &[FrameState]) -> Option<DenseNormal> {
        None
    }
    /// Adds the factor's `JᵀJ` and `Jᵀr` into the window's system ([`FrameSystem`]: 15 rows
    /// and columns per slot) and returns its cost `½‖r‖²`; `None` (nothing added) when the factor
    /// cannot be evaluated. The default goes through [`Self::normal_equations`] or
    /// [`Self::linearize`]; the IMU, prior, NN velocity and smoothness factors write their blocks
    /// directly, without the intermediate dynamic matrices (the solver calls this every iteration).
    fn accumulate(&self, states: &[FrameState], sys: FrameSystem<'_>) -> Option<f64> {
        accumulate_dense(self, states, sys.hxx, sys.gx)
    }
}

/// The frame block of the window's normal equations that [`FrameFactor::accumulate`] adds
/// into: `hxx = Σ JᵀJ` and `gx = Σ Jᵀr` over the factors, 15 rows (and columns) per slot.
#[derive(Debug)]
pub struct FrameSystem<'a> {
    pub hxx: &'a mut DMatrix<f64>,
    pub gx: &'a mut DVector<f64>,
}

/// The default [`FrameFactor::accumulate`]: through [`FrameFactor::normal_equations`] if the
/// factor has it, else through [`FrameFactor::linearize`]'s dynamic matrices. Factors with their
/// own `accumulate` are tested against it.
pub(crate) fn accumulate_dense<F: FrameFactor + ?Sized>(
    f: &F,
    states: &[FrameState],
    hxx: &mut DMatrix<f64>,
    gx: &mut DVector<f64>,
) -> Option<f64> {
    use crate::state::FRAME_DIM;
    let frames = f.frames();
    if let Some(dn) = f.normal_equations(states) {
        for (ka, a) in frames.iter().enumerate() {
            let mut gseg = gx.fixed_rows_mut::<FRAME_DIM>(a * FRAME_DIM);
            gseg += dn.g.fixed_rows::<FRAME_DIM>(ka * FRAME_DIM);
            for (kb, b) in frames.iter().enumerate() {
                let mut blk =
                    hxx.fixed_view_mut::<FRAME_DIM, FRAME_DIM>(a * FRAME_DIM, b * FRAME_DIM);
                blk +=
                    dn.h.fixed_view::<FRAME_DIM, FRAME_DIM>(ka * FRAME_DIM, kb * FRAME_DIM);
            }
        }
        return Some(dn.cost);
    }
    let lin = f.linearize(states)?;
    for (a, ja) in frames.iter().zip(&lin.jacobians) {
        let ga = ja.tr_mul(&lin.residual);
        let mut gseg = gx.rows_mut(a * FRAME_DIM, FRAME_DIM);
        gseg += ga;
        for (b, jb) in frames.iter().zip(&lin.jacobians) {
            let hab = ja.tr_mul(jb);
            let mut blk = hxx.view_mut((a * FRAME_DIM, b * FRAME_DIM), (FRAME_DIM, FRAME_DIM));
            blk += hab;
        }
    }
    Some(0.5 * lin.residual.norm_squared())
}

/// A borrowed factor is a factor: the estimator hands the solver its marginalization prior by
/// reference instead of copying its matrices into every problem.
impl<T: FrameFactor + ?Sized> FrameFactor for &T {
    fn frames(&self) -> Vec<usize> {
        (**self).frames()
    }
    fn linearize(&self, states: &[FrameState]) -> Option<Linearization> {
        (**self).linearize(states)
    }
    fn name(&self) -> &'static str {
        (**self).name()
    }
    fn cost(&self, states: &[FrameState]) -> Option<f64> {
        (**self).cost(states)
    }
    fn normal_equations(&self, states: &[FrameState]) -> Option<DenseNormal> {
        (**self).normal_equations(states)
    }
    fn accumulate(&self, states: &[FrameState], sys: FrameSystem<'_>) -> Option<f64> {
        (**self).accumulate(states, sys)
    }
}

/// `H = JᵀJ`, `g = Jᵀr` and the cost `½‖r‖²` of one factor, blocks in `frames()` order.
#[derive(Debug, Clone)]
pub struct DenseNormal {
    pub h: DMatrix<f64>,
    pub g: DVector<f64>,
    pub cost: f64,
}

#[cfg(test)]
pub(crate) mod test_support {
    use crate::geometry::exp_so3;
    use crate::state::{FRAME_DIM, FrameState, FrameTangent};
    use nalgebra::{DVector, UnitQuaternion, Vector3};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    pub fn random_state(rng: &mut ChaCha8Rng, t: f64) -> FrameState {
        let mut v = || {
            Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
        };
        FrameState {
            t,
            p: v() * 2.0,
            q: exp_so3(&(v() * 1.5)),
            v: v(),
            ba: v() * 0.1,
            bg: v() * 0.02,
        }
    }

    pub fn rng(seed: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(seed)
    }

    /// Perturbs frames `slots` of `states` by consecutive 15-blocks of `d`.
    pub fn perturbed(states: &[FrameState], slots: &[usize], d: &DVector<f64>) -> Vec<FrameState> {
        let mut out = states.to_vec();
        for (k, &s) in slots.iter().enumerate() {
            let dk = FrameTangent::from_iterator(d.rows(k * FRAME_DIM, FRAME_DIM).iter().cloned());
            out[s] = states[s].retract(&dk);
        }
        out
    }

    pub fn _unused(_: UnitQuaternion<f64>) {}

    /// Stacks a linearization's per-frame Jacobians side by side.
    pub fn stacked(lin: &super::Linearization) -> nalgebra::DMatrix<f64> {
        let rows = lin.residual.len();
        let mut j = nalgebra::DMatrix::zeros(rows, FRAME_DIM * lin.jacobians.len());
        for (k, b) in lin.jacobians.iter().enumerate() {
            j.view_mut((0, k * FRAME_DIM), (rows, FRAME_DIM))
                .copy_from(b);
        }
        j
    }

    /// Checks a factor's own `accumulate` and `cost` against the generic path through
    /// `linearize` ([`super::accumulate_dense`], `½‖r‖²`): the same numbers bit for bit (the
    /// direct forms sum the same non-zero products in the same order).
    pub fn check_direct_accumulate(f: &dyn super::FrameFactor, states: &[FrameState]) {
        let dim = FRAME_DIM * states.len();
        // A non-zero starting system, as in the solver (other factors already added).
        let h0 = nalgebra::DMatrix::from_fn(dim, dim, |r, c| ((r * 7 + c * 3) % 11) as f64 - 5.0);
        let g0 = DVector::from_fn(dim, |r, _| (r % 5) as f64 - 2.0);
        let (mut h_direct, mut g_direct) = (h0.clone(), g0.clone());
        let (mut h_dense, mut g_dense) = (h0, g0);
        let c_direct = f.accumulate(
            states,
            super::FrameSystem {
                hxx: &mut h_direct,
                gx: &mut g_direct,
            },
        );
        let c_dense = super::accumulate_dense(f, states, &mut h_dense, &mut g_dense);
        assert_eq!(c_direct, c_dense, "{} cost", f.name());
        assert_eq!(h_direct, h_dense, "{} H", f.name());
        assert_eq!(g_direct, g_dense, "{} g", f.name());
        let lin = f.linearize(states).expect("factor evaluates");
        assert_eq!(f.cost(states), Some(0.5 * lin.residual.norm_squared()));
    }

    /// Checks any FrameFactor's Jacobians by finite differences.
    pub fn check_frame_factor(f: &dyn super::FrameFactor, states: &[FrameState]) {
        let slots = f.frames();
        let lin = f.linearize(states).expect("factor evaluates");
        let j = stacked(&lin);
        let fun = |d: &DVector<f64>| f.linearize(&perturbed(states, &slots, d)).unwrap().residual;
        crate::assert_jacobian!(f.name(), fun, j);
    }
}
