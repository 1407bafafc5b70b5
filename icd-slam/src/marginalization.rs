//! Marginalization: Schur complement of the factors that touch the leaving states onto the
//! states that remain, stored as a [`MarginalizationPrior`] (VINS
//! `factor/marginalization_factor.cpp::preMarginalize/marginalize`).
//!
//! Owns the linear algebra only: given the factors to marginalize (the caller picks them — VINS
//! MARGIN_OLD: old prior, IMU 0→1, projections of features anchored in frame 0, and here also
//! the NN velocity/smoothness factors on frame 0) it linearises them at the current estimate,
//! eliminates every landmark they contain and the given frames, and returns the prior on the
//! remaining frames that those factors touch. It must not choose factors or slide the window.
//!
//! Steps (VINS numbering, §1.8 of vio-digest):
//! 1–2. Evaluate the factors; Huber terms use the Ceres corrector (here: `√ρ'` scaling).
//! 3. The linearisation point of the prior is the current estimate of the kept frames.
//! 4–5. `A = Σ JᵀJ`, `b = Σ Jᵀr` (the solver's accumulation).
//! 6. `A* = A_rr − A_rm·A_mm⁺·A_mr`, `b* = b_r − A_rm·A_mm⁺·b_m`, with `A_mm⁺` an eigenvalue
//!    pseudo-inverse (threshold 1e-8). Landmarks are eliminated first (scalar blocks).
//! 7. VINS: `A* = V·S·Vᵀ`, eigenvalues ≤ 1e-8 dropped, `J = S^½·Vᵀ`, `r0 = S^−½·Vᵀ·b*`. Here
//!    the same square root by pivoted Cholesky (`square_root_information`, deviation noted there).
//! 8. Nothing to marginalize → no prior (VINS marks it invalid).

use crate::SlamError;
use crate::factors::prior::MarginalizationPrior;
use crate::solver::{Problem, Variables, linearize};
use crate::state::FRAME_DIM;
use nalgebra::{DMatrix, DVector};

/// Eigenvalue threshold of the pseudo-inverse and of the prior's square root (VINS `eps`).
const EIG_EPS: f64 = 1e-8;

/// Symmetric eigen pseudo-inverse (eigenvalues ≤ `EIG_EPS` treated as zero).
fn pseudo_inverse(a: &DMatrix<f64>) -> DMatrix<f64> {
    let sym = (a + a.transpose()) * 0.5;
    let eig = sym.symmetric_eigen();
    let inv = eig
        .eigenvalues
        .map(|l| if l > EIG_EPS { 1.0 / l } else { 0.0 });
    &eig.eigenvectors * DMatrix::from_diagonal(&inv) * eig.eigenvectors.transpose()
}

/// Square-root form `(J, r0)` with `JᵀJ = A*`, `Jᵀr0 = b*` (on the range of `A*`), by a
/// symmetrically pivoted Cholesky factorisation `Pᵀ·A*·P = L·Lᵀ` that stops at the first pivot
/// `≤ EIG_EPS`: `J = Lᵀ·Pᵀ` (rank × n), `r0 = L₁⁻¹·(Pᵀb*)₁` with `L₁` the leading triangle.
/// `None` when no pivot exceeds the threshold (no information left).
///
/// Deviation from VINS (step 7 of the module doc): VINS takes `J = S^½·Vᵀ` from an eigen
/// decomposition and drops eigenvalues `≤ 1e-8`. Both are square roots of the same information
/// (`JᵀJ` equal to round-off on the kept subspace) and `r0` gives the same `Jᵀr0`; the rank is
/// detected from the Cholesky pivots (conditional information, `≥` the smallest kept eigenvalue)
/// instead of the eigenvalues. The factorisation is ~n³/3 flops against the eigen solver's ~9n³
/// (measured on the estimator's 150×150 systems: see BENCHMARKS.md).
fn square_root_information(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
) -> Option<(DMatrix<f64>, DVector<f64>)> {
    let n = a.nrows();
    let mut s = (a + a.transpose()) * 0.5;
    let mut perm: Vec<usize> = (0..n).collect();
    let mut rank = 0;
    while rank < n {
        let k = rank;
        let (p, d) = (k..n)
            .map(|i| (i, s[(i, i)]))
            .fold(
                (k, f64::NEG_INFINITY),
                |best, c| if c.1 > best.1 { c } else { best },
            );
        if !(d > EIG_EPS) {
            break;
        }
        if p != k {
            s.swap_rows(k, p);
            s.swap_columns(k, p);
            perm.swap(k, p);
        }
        let lkk = d.sqrt();
        s[(k, k)] = lkk;
        for i in k + 1..n {
            s[(i, k)] /= lkk;
        }
        // Trailing update of the whole (symmetric) square, so later pivot swaps stay consistent.
        for j in k + 1..n {
            let f = s[(j, k)];
            if f != 0.0 {
                for i in k + 1..n {
                    let v = s[(i, k)];
                    s[(i, j)] -= v * f;
                }
            }
        }
        rank += 1;
    }
    if rank == 0 {
        return None;
    }
    let mut jac = DMatrix::zeros(rank, n);
    for c in 0..rank {
        for i in c..n {
            jac[(c, perm[i])] = s[(i, c)];
        }
    }
    // L₁·r0 = (Pᵀb*)₁ by forward substitution.
    let mut res = DVector::from_fn(rank, |i, _| b[perm[i]]);
    for i in 0..rank {
        let mut v = res[i];
        for c in 0..i {
            v -= s[(i, c)] * res[c];
        }
        res[i] = v / s[(i, i)];
    }
    Some((jac, res))
}

/// Marginalizes `marg_frames` and every landmark of `problem` (all its projections must belong
/// to landmarks being marginalized). Returns `Ok(None)` when the factors leave no information
/// on any kept frame.
pub fn marginalize(
    problem: &Problem,
    vars: &Variables,
    marg_frames: &[usize],
) -> Result<Option<MarginalizationPrior>, SlamError> {
    let ne = linearize(problem, vars);
    let mut h = ne.hxx;
    let mut b = ne.gx;
    // Landmarks: scalar Schur complement each (pseudo-inverse: skip ~zero information).
    for lm in &ne.landmarks {
        if lm.hll <= EIG_EPS {
            continue;
        }
        // Fixed-size 6×6 blocks (dynamic views per block cost more than the outer product).
        let inv = 1.0 / lm.hll;
        for (a, va) in &lm.hxl {
            let mut bs = b.fixed_rows_mut::<6>(a * FRAME_DIM);
            bs -= va * (lm.gl * inv);
            let wa = va * inv;
            for (c, vc) in &lm.hxl {
                let mut blk = h.fixed_view_mut::<6, 6>(a * FRAME_DIM, c * FRAME_DIM);
                blk -= wa * vc.transpose();
            }
        }
    }
    let touched = |f: usize| h.rows(f * FRAME_DIM, FRAME_DIM).iter().any(|x| *x != 0.0);
    let marg: Vec<usize> = marg_frames
        .iter()
        .copied()
        .filter(|&f| f < ne.n_frames)
        .collect();
    if marg.is_empty() {
        return Ok(None);
    }
    let kept: Vec<usize> = (0..ne.n_frames)
        .filter(|f| !marg.contains(f) && touched(*f))
        .collect();
    if kept.is_empty() {
        return Ok(None);
    }
    let idx = |frames: &[usize]| -> Vec<usize> {
        frames
            .iter()
            .flat_map(|f| (f * FRAME_DIM)..(f + 1) * FRAME_DIM)
            .collect()
    };
    let (mi, ri) = (idx(&marg), idx(&kept));
    let sub = |rows: &[usize], cols: &[usize]| {
        DMatrix::from_fn(rows.len(), cols.len(), |r, c| h[(rows[r], cols[c])])
    };
    let amm = sub(&mi, &mi);
    let arm = sub(&ri, &mi);
    let arr = sub(&ri, &ri);
    let bm = DVector::from_fn(mi.len(), |r, _| b[mi[r]]);
    let br = DVector::from_fn(ri.len(), |r, _| b[ri[r]]);
    let amm_inv = pseudo_inverse(&amm);
    let a_star = &arr - &arm * &amm_inv * arm.transpose();
    let b_star = &br - &arm * &amm_inv * &bm;
    if !a_star.iter().chain(b_star.iter()).all(|x| x.is_finite()) {
        return Err(SlamError::Diverged(
            "non-finite marginalization system".into(),
        ));
    }
    let Some((jac, res)) = square_root_information(&a_star, &b_star) else {
        return Ok(None);
    };
    let lin = kept.iter().map(|&f| vars.frames[f]).collect();
    Ok(Some(MarginalizationPrior::new(kept, lin, jac, res)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factors::FrameFactor;
    use crate::factors::projection::Extrinsics;
    use crate::factors::test_support::{random_state, rng};
    use crate::solver::{SolverOptions, solve, solve_schur};
    use crate::state::{FrameState, FrameTangent};
    use rand::RngExt;

    /// A linear Gaussian factor on the non-rotation coordinates of some frames.
    fn linear_factor(
        slots: &[usize],
        x0: &[FrameState],
        rows: usize,
        g: &mut rand_chacha::ChaCha8Rng,
    ) -> MarginalizationPrior {
        let mut j = DMatrix::from_fn(rows, FRAME_DIM * slots.len(), |_, _| {
            g.random_range(-1.0..1.0)
        });
        for k in 0..slots.len() {
            j.columns_mut(k * FRAME_DIM + 3, 3).fill(0.0);
        }
        let r = DVector::from_fn(rows, |_, _| g.random_range(-1.0..1.0));
        MarginalizationPrior::new(slots.to_vec(), slots.iter().map(|&s| x0[s]).collect(), j, r)
    }

    fn rotation_prior(slot: usize, x: FrameState) -> MarginalizationPrior {
        let mut sig = [f64::INFINITY; FRAME_DIM];
        sig[3..6].fill(0.1);
        MarginalizationPrior::from_state_prior(slot, x, &sig)
    }

    fn ext() -> Extrinsics {
        Extrinsics::from_isometry(&crate::synthetic::forward_camera())
    }

    fn problem<'a>(fs: Vec<Box<dyn FrameFactor + 'a>>) -> Problem<'a> {
        Problem {
            frame_factors: fs,
            projections: vec![],
            extrinsics: ext(),
            huber: None,
        }
    }

    /// One Gauss–Newton step solves a linear problem exactly.
    fn gn(p: &Problem, vars: &mut Variables) {
        let ne = linearize(p, vars);
        let step = solve_schur(&ne, 0.0).unwrap();
        *vars = crate::solver::apply_step(vars, &step);
    }

    /// Linear-Gaussian chain: marginalizing frame 0 and then solving equals solving the full
    /// problem, and the reduced information equals the inverse of the marginal covariance of
    /// the full problem (block of `H⁻¹`, an independent computation).
    #[test]
    fn marginalize_then_solve_equals_full_solve() {
        let mut g = rng(21);
        let x0: Vec<FrameState> = (0..4).map(|k| random_state(&mut g, k as f64)).collect();
        let f01 = linear_factor(&[0, 1], &x0, 20, &mut g);
        let f02 = linear_factor(&[0, 2], &x0, 18, &mut g);
        let f0 = linear_factor(&[0], &x0, 16, &mut g);
        let f12 = linear_factor(&[1, 2], &x0, 20, &mut g);
        let f23 = linear_factor(&[2, 3], &x0, 20, &mut g);
        let f3 = linear_factor(&[3], &x0, 14, &mut g);
        let rot: Vec<_> = (0..4).map(|k| rotation_prior(k, x0[k])).collect();

        let mut full_factors: Vec<Box<dyn FrameFactor>> = vec![
            Box::new(f01.clone()),
            Box::new(f02.clone()),
            Box::new(f0.clone()),
            Box::new(f12.clone()),
            Box::new(f23.clone()),
            Box::new(f3.clone()),
        ];
        full_factors.extend(
            rot.iter()
                .cloned()
                .map(|r| Box::new(r) as Box<dyn FrameFactor>),
        );
        let full = problem(full_factors);
        let mut vars_full = Variables {
            frames: x0.clone(),
            inv_depths: vec![],
        };
        gn(&full, &mut vars_full);

        // Marginalize frame 0 with the factors that touch it.
        let marg_problem = problem(vec![
            Box::new(f01),
            Box::new(f02),
            Box::new(f0),
            Box::new(rot[0].clone()),
        ]);
        let vars0 = Variables {
            frames: x0.clone(),
            inv_depths: vec![],
        };
        let mut prior = marginalize(&marg_problem, &vars0, &[0]).unwrap().unwrap();
        assert_eq!(prior.slots, vec![1, 2]);
        // Slide: old slot k becomes k − 1.
        prior.remap_slots(|s| s - 1);
        let shift = |mut f: MarginalizationPrior| {
            f.remap_slots(|s| s - 1);
            Box::new(f) as Box<dyn FrameFactor>
        };
        let reduced = problem(vec![
            Box::new(prior),
            shift(f12),
            shift(f23),
            shift(f3),
            shift(rot[1].clone()),
            shift(rot[2].clone()),
            shift(rot[3].clone()),
        ]);
        let mut vars_red = Variables {
            frames: x0[1..].to_vec(),
            inv_depths: vec![],
        };
        gn(&reduced, &mut vars_red);
        for k in 0..3 {
            let d = vars_red.frames[k].local(&vars_full.frames[k + 1]);
            assert!(d.norm() < 1e-9, "frame {k}: {}", d.norm());
        }
        // Information: inverse of the marginal covariance of frames 1..3 in the full problem.
        let h_full = linearize(&full, &vars_full).hxx;
        let cov_full = h_full.try_inverse().unwrap();
        let marg_cov = cov_full
            .view((FRAME_DIM, FRAME_DIM), (3 * FRAME_DIM, 3 * FRAME_DIM))
            .into_owned();
        let h_red = linearize(&reduced, &vars_red).hxx;
        let err = (h_red.try_inverse().unwrap() - &marg_cov).norm() / marg_cov.norm();
        assert!(err < 1e-8, "marginal covariance mismatch {err}");
    }

    /// Visual-inertial window at the noise-free optimum: the prior from marginalizing frame 0
    /// and its landmarks keeps the truth the optimum of the reduced window.
    #[test]
    fn prior_at_the_optimum_keeps_the_truth() {
        let w = crate::solver::testbed::synthetic_window(11, 400, 8);
        let full = crate::solver::testbed::window_problem(&w, true);
        let vars = Variables {
            frames: w.truth.clone(),
            inv_depths: w.true_inv_depths.clone(),
        };
        // Factors of frame 0: anchor prior, IMU 0→1, projections anchored at 0.
        let anchored: Vec<_> = full
            .projections
            .iter()
            .filter(|p| p.i == 0)
            .copied()
            .collect();
        let anchor_ids: std::collections::HashSet<usize> =
            anchored.iter().map(|p| p.landmark).collect();
        let marg_factors: Vec<Box<dyn FrameFactor>> = vec![
            Box::new(crate::factors::imu::ImuFactor::new(0, 1, &w.pre[0]).unwrap()),
            Box::new(MarginalizationPrior::from_state_prior(
                0,
                w.truth[0],
                &[1e-3; FRAME_DIM],
            )),
        ];
        let mp = Problem {
            frame_factors: marg_factors,
            projections: anchored,
            extrinsics: w.extrinsics,
            huber: Some(1.0),
        };
        let mut prior = marginalize(&mp, &vars, &[0]).unwrap().unwrap();
        assert!(
            prior.slots.contains(&1) && prior.slots.len() > 2,
            "{:?}",
            prior.slots
        );
        // The truth is the optimum up to the ~1e-6 m midpoint integration error, which the tight
        // IMU information whitens to O(1e-2).
        assert!(
            prior.residual.norm() < 0.1,
            "prior residual at the optimum {}",
            prior.residual.norm()
        );
        prior.remap_slots(|s| s - 1);
        // Reduced window: frames 1..10, landmarks not anchored at 0.
        let mut ff: Vec<Box<dyn FrameFactor>> = vec![Box::new(prior)];
        for k in 1..w.pre.len() {
            ff.push(Box::new(
                crate::factors::imu::ImuFactor::new(k - 1, k, &w.pre[k]).unwrap(),
            ));
        }
        let projections: Vec<_> = w
            .projections
            .iter()
            .filter(|p| !anchor_ids.contains(&p.landmark))
            .map(|p| crate::factors::projection::ProjectionFactor {
                i: p.i - 1,
                j: p.j - 1,
                ..*p
            })
            .collect();
        let reduced = Problem {
            frame_factors: ff,
            projections,
            extrinsics: w.extrinsics,
            huber: Some(1.0),
        };
        let mut g = rng(4);
        let mut start = Variables {
            frames: w.truth[1..].to_vec(),
            inv_depths: w.true_inv_depths.clone(),
        };
        for f in &mut start.frames {
            *f = f.retract(&FrameTangent::from_fn(|i, _| {
                if i < 9 {
                    0.02 * g.random_range(-1.0..1.0)
                } else {
                    0.0
                }
            }));
        }
        let opts = SolverOptions {
            max_iterations: 30,
            max_time_s: 10.0,
            function_tolerance: 1e-14,
            ..Default::default()
        };
        solve(&reduced, &mut start, &opts);
        for (e, t) in start.frames.iter().zip(&w.truth[1..]) {
            assert!(
                (e.p - t.p).norm() < 1e-5 && e.q.angle_to(&t.q) < 1e-6,
                "{}",
                (e.p - t.p).norm()
            );
        }
    }

    /// The pivoted-Cholesky square root against the eigen one VINS uses: same `JᵀJ` and `Jᵀr0`
    /// on a full-rank and on a rank-deficient system (where both drop the null space).
    #[test]
    fn square_root_matches_the_eigen_square_root() {
        let mut g = rng(31);
        for &(n, k) in &[(30usize, 40usize), (45, 20)] {
            let bm = DMatrix::from_fn(n, k, |_, _| g.random_range(-1.0..1.0));
            let a = &bm * bm.transpose();
            // b in the range of A (as b* is: both come from the same stacked Jacobian).
            let b = &bm * DVector::from_fn(k, |_, _| g.random_range(-1.0..1.0));
            let (j, r0) = square_root_information(&a, &b).unwrap();
            assert_eq!(j.nrows(), n.min(k), "rank");
            let eig = a.clone().symmetric_eigen();
            let keep: Vec<usize> = (0..n).filter(|&i| eig.eigenvalues[i] > EIG_EPS).collect();
            let je = DMatrix::from_fn(keep.len(), n, |r, c| {
                eig.eigenvalues[keep[r]].sqrt() * eig.eigenvectors[(c, keep[r])]
            });
            let re = DVector::from_fn(keep.len(), |r, _| {
                eig.eigenvectors.column(keep[r]).dot(&b) / eig.eigenvalues[keep[r]].sqrt()
            });
            assert_eq!(j.nrows(), keep.len());
            let eh = (j.transpose() * &j - je.transpose() * &je).norm() / a.norm();
            let eb = (j.transpose() * &r0 - je.transpose() * &re).norm() / b.norm();
            assert!(eh < 1e-10 && eb < 1e-8, "n={n} k={k}: {eh} {eb}");
            // Same prior cost at the linearisation point (‖r0‖² = b*ᵀ·A*⁺·b*).
            assert!((r0.norm_squared() - re.norm_squared()).abs() < 1e-8 * re.norm_squared());
        }
        assert!(square_root_information(&DMatrix::zeros(5, 5), &DVector::zeros(5)).is_none());
    }

    #[test]
    fn nothing_to_marginalize_gives_no_prior() {
        let x = vec![FrameState::identity(0.0); 2];
        let p = problem(vec![Box::new(rotation_prior(1, x[1]))]);
        let vars = Variables {
            frames: x,
            inv_depths: vec![],
        };
        assert!(marginalize(&p, &vars, &[]).unwrap().is_none());
        // Frame 0 untouched: the factors' information passes through unchanged.
        let prior = marginalize(&p, &vars, &[0]).unwrap().unwrap();
        assert_eq!(prior.slots, vec![1]);
        let jtj = prior.jacobian.transpose() * &prior.jacobian;
        assert!((jtj[(3, 3)] - 100.0).abs() < 1e-9 && jtj[(0, 0)].abs() < 1e-12);
    }
}
