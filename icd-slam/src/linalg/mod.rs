//! Dense linear algebra of the estimator: every Cholesky, SYRK and triangular-solve kernel, and
//! the landmark Schur block, in one place.
//!
//! Owns numerical kernels on matrices and blocks that the solver, the reduced camera system and
//! marginalization share: [`cholesky`] (blocked dense Cholesky and its solve), [`block`]
//! (fixed-size block Cholesky and triangular solves), [`syrk`] (lower-triangle symmetric
//! products), [`rank_revealing`] (eigen pseudo-inverse and pivoted Cholesky of PSD matrices)
//! and [`landmark_schur`] (the landmark column of the normal equations and its elimination).
//! It must not build normal equations, choose damping or trust regions, or know which factors
//! exist: it depends on nothing in the crate but the frame dimension of [`crate::state`], and
//! the solver, [`crate::reduced_system`] and [`crate::marginalization`] depend on it.
//!
//! Every kernel keeps the exact floating-point operations and their order of the code it was
//! taken from: the estimator's trajectories are reproducible to the last bit.

pub mod block;
pub mod cholesky;
pub mod landmark_schur;
pub mod rank_revealing;
pub mod syrk;

pub use cholesky::{cholesky_in_place, cholesky_solve_in_place};
pub use landmark_schur::{LandmarkBlock, LandmarkSchurTerm, eliminate_landmarks};
pub use rank_revealing::{pivoted_cholesky_lower, pseudo_inverse};
pub use syrk::syrk_lower_prefix;

/// Whether any entry is not `±0.0` (NaN counts as non-zero): an OR of the bit patterns without
/// the sign bit, branch-free so that it vectorises (a compare per entry does not).
#[inline]
pub fn any_nonzero(v: &[f64]) -> bool {
    v.iter().fold(0u64, |acc, x| acc | (x.to_bits() << 1)) != 0
}
