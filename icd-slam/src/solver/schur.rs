//! The damped Gauss–Newton step of the window with the inverse depths eliminated by the Schur
//! complement (Ceres `DENSE_SCHUR`, as VINS configures it in `Estimator::optimization`). The
//! dense reference solve with every landmark explicit, which the tests check this path against,
//! is the test fixture `testbed::solve_dense`.
//!
//! Owns Ceres's damping diagonal `D = clamp(diag H, 1e-6, 1e32)`, the reduced right-hand side,
//! the caching of the landmark term per linearisation (trial steps rescale it by `1/(1+λ)`),
//! the factorisation of the reduced system through [`crate::reduced_system`] and the landmark
//! back-substitution. It must not linearise or decide whether a step is accepted (that is the
//! trust-region loops' job).

use super::{NormalEquations, Step};
use crate::linalg::LandmarkSchurTerm;
use crate::reduced_system::{ReducedFactor, pose_index};
use crate::state::FRAME_DIM;
use nalgebra::{DMatrix, DVector};

/// Ceres's LM diagonal: `clamp(diag, 1e-6, 1e32)`.
pub(super) fn damping_diag(x: f64) -> f64 {
    x.clamp(1e-6, 1e32)
}

/// Buffers of [`solve_schur_with`], reused across the iterations of one solve, and the landmark
/// Schur term of the current linearisation (see [`solve_schur_cached`]).
#[derive(Debug, Clone, Default)]
pub struct SchurWorkspace {
    /// Linearisation whose landmark terms `u`, `up` and structure analysis are held here
    /// (`None`: nothing valid).
    key: Option<u64>,
    /// The undamped landmark Schur term `u`, `up` of linearisation `key` and the landmarks it
    /// cannot rescale.
    pub(super) term: LandmarkSchurTerm,
    /// `u/(1+λ)` plus the irregular landmarks' terms, when there are any.
    u_trial: DMatrix<f64>,
    damping: Vec<f64>,
    pub(super) factor: ReducedFactor,
}

/// Solves the damped system with the landmarks eliminated by the Schur complement.
pub fn solve_schur(ne: &NormalEquations, lambda: f64) -> Option<Step> {
    solve_schur_with(ne, lambda, &mut SchurWorkspace::default())
}

/// [`solve_schur`] with caller-owned buffers (nothing cached from an earlier call is used).
pub fn solve_schur_with(
    ne: &NormalEquations,
    lambda: f64,
    ws: &mut SchurWorkspace,
) -> Option<Step> {
    solve_schur_inner(ne, lambda, ws, None)
}

/// [`solve_schur_with`] for the trial steps of one linearisation (LM: a rejected step retries
/// the same normal equations with a larger `λ`; dogleg: a failed factorisation retries with a
/// larger `μ`), keyed on `ne`'s generation. The undamped landmark term `Σ h_xl·h_xlᵀ/h_ll`
/// and the block structure are computed once per linearisation and only rescaled by `1/(1+λ)`:
/// Ceres's damping of a landmark is `λ·h_ll` (unclamped for `h_ll ∈ [1e-6, 1e32]`), so
/// `h_xl·h_xlᵀ/(h_ll + λ·h_ll) = (h_xl·h_xlᵀ/h_ll)/(1+λ)` — the same step up to round-off.
pub fn solve_schur_cached(
    ne: &NormalEquations,
    lambda: f64,
    ws: &mut SchurWorkspace,
) -> Option<Step> {
    solve_schur_inner(ne, lambda, ws, Some(ne.generation))
}

/// Landmark Schur term of `ne` (undamped, pose rows, lower triangle) into `ws.term`, with the
/// landmarks whose damping diagonal is clamped (`h_ll ∉ [1e-6, 1e32]`, not a rescaling) listed
/// apart, and the structure analysis of the reduced system.
fn landmark_terms(ne: &NormalEquations, ws: &mut SchurWorkspace) {
    ws.term
        .compute(&ne.landmarks, ne.n_frames, |hll| damping_diag(hll) == hll);
    ws.factor.analyse(&ne.hxx);
}

fn solve_schur_inner(
    ne: &NormalEquations,
    lambda: f64,
    ws: &mut SchurWorkspace,
    key: Option<u64>,
) -> Option<Step> {
    let dim = ne.hxx.nrows();
    let np = 6 * ne.n_frames;
    if key.is_none() || ws.key != key {
        landmark_terms(ne, ws);
        ws.key = key;
    }
    let scale = 1.0 / (1.0 + lambda);
    ws.damping.clear();
    ws.damping
        .extend((0..dim).map(|k| lambda * damping_diag(ne.hxx[(k, k)])));
    // Right-hand side −(g_x − Σ_l h_xl·g_l/(h_ll + λD_l)) on the pose rows.
    let mut dx = -&ne.gx;
    for r in 0..np {
        dx[pose_index(r)] += scale * ws.term.up[r];
    }
    let ok = if ws.term.irregular.is_empty() {
        ws.factor.factor(&ne.hxx, &ws.damping, &ws.term.u, scale)
    } else {
        ws.u_trial.clone_from(&ws.term.u);
        ws.u_trial.scale_mut(scale);
        for &k in &ws.term.irregular {
            let lm = &ne.landmarks[k];
            let hd = lm.hll + lambda * damping_diag(lm.hll);
            for (a, va) in &lm.hxl {
                let mut gs = dx.fixed_rows_mut::<6>(a * FRAME_DIM);
                gs += va * (lm.gl / hd);
                for (b, vb) in &lm.hxl {
                    if b <= a {
                        let mut blk = ws.u_trial.fixed_view_mut::<6, 6>(a * 6, b * 6);
                        blk += va * (vb.transpose() / hd);
                    }
                }
            }
        }
        ws.factor.factor(&ne.hxx, &ws.damping, &ws.u_trial, 1.0)
    };
    if !ok {
        return None;
    }
    ws.factor.solve(&mut dx);
    if !dx.iter().all(|x| x.is_finite()) {
        return None;
    }
    let mut dl = DVector::zeros(ne.landmarks.len());
    let mut model = 0.0;
    for (k, lm) in ne.landmarks.iter().enumerate() {
        if !(lm.hll > 0.0) {
            continue;
        }
        let d = damping_diag(lm.hll);
        let hd = lm.hll + lambda * d;
        let coupling: f64 = lm
            .hxl
            .iter()
            .map(|(a, va)| va.dot(&dx.fixed_rows::<6>(a * FRAME_DIM)))
            .sum();
        dl[k] = -(lm.gl + coupling) / hd;
        model += lambda * d * dl[k] * dl[k] - lm.gl * dl[k];
    }
    for k in 0..dim {
        model += ws.damping[k] * dx[k] * dx[k] - ne.gx[k] * dx[k];
    }
    Some(Step {
        dx,
        dl,
        model_decrease: 0.5 * model,
    })
}
