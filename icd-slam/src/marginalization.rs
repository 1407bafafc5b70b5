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
//! Steps (numbered as in VINS `marginalization_factor.cpp`):
//! 1–2. Evaluate the factors; Huber terms use the Ceres corrector (here: `√ρ'` scaling).
//! 3. The linearisation point of the prior is the current estimate of the kept frames.
//! 4–5. `A = Σ JᵀJ`, `b = Σ Jᵀr` (the solver's accumulation).
//! 6. `A* = A_rr − A_rm·A_mm⁺·A_mr`, `b* = b_r − A_rm·A_mm⁺·b_m`, with `A_mm⁺` an eigenvalue
//!    pseudo-inverse (threshold 1e-8). Landmarks are eliminated first (scalar blocks, summed per
//!    frame pair). Only the kept coordinates whose row, column or right-hand side is non-zero
//!    are formed: the others (in the estimator the velocity and biases of every kept frame but
//!    the first, ~half of `A*`) are exactly zero in `A*` and `b*`.
//! 7. VINS: `A* = V·S·Vᵀ`, eigenvalues ≤ 1e-8 dropped, `J = S^½·Vᵀ`, `r0 = S^−½·Vᵀ·b*`. Here
//!    the same square root by pivoted Cholesky on those coordinates (`square_root_compressed`,
//!    deviation noted there). When no pivot is dropped there, `JᵀJ = A*` and `Jᵀr0 = b*`, and
//!    the prior keeps `A*`, `b*` as its normal equations instead of recomputing them from `J`.
//! 8. Nothing to marginalize → no prior (VINS marks it invalid).

use crate::SlamError;
use crate::factors::prior::MarginalizationPrior;
use crate::linalg::{eliminate_landmarks, pivoted_cholesky_lower, pseudo_inverse};
use crate::solver::{Problem, Variables, linearize};
use crate::state::FRAME_DIM;
use nalgebra::{DMatrix, DVector};

/// Eigenvalue threshold of the pseudo-inverse and of the prior's square root (VINS `eps`).
const EIG_EPS: f64 = 1e-8;

/// Square root of a compressed system: `s` (`m × m`, symmetric, lower triangle read) and `b` over
/// the coordinates `cols` of an `n`-dim space; every other coordinate has exactly zero rows,
/// columns and right-hand side. Returns `(J, r0, L-factor rank == m)` with `J` rank × n.
///
/// Deviation from VINS (step 7 of the module doc): VINS takes `J = S^½·Vᵀ` from an eigen
/// decomposition and drops eigenvalues `≤ 1e-8`. Both are square roots of the same information
/// (`JᵀJ` equal to round-off on the kept subspace) and `r0` gives the same `Jᵀr0`; the rank is
/// detected from the Cholesky pivots (conditional information, `≥` the smallest kept eigenvalue)
/// instead of the eigenvalues. The factorisation is ~n³/3 flops against the eigen solver's ~9n³
/// (measured on the estimator's 150×150 systems: see BENCHMARKS.md).
fn square_root_compressed(
    mut s: DMatrix<f64>,
    b: &[f64],
    cols: &[usize],
    n: usize,
) -> Option<(DMatrix<f64>, DVector<f64>, bool)> {
    let m = s.nrows();
    let (perm, rank) = pivoted_cholesky_lower(&mut s, EIG_EPS);
    if rank == 0 {
        return None;
    }
    let l = s.as_slice();
    let mut jac = DMatrix::zeros(rank, n);
    for c in 0..rank {
        for i in c..m {
            jac[(c, cols[perm[i]])] = l[c * m + i];
        }
    }
    // L₁·r0 = (Pᵀb)₁ by forward substitution.
    let mut res = DVector::from_fn(rank, |i, _| b[perm[i]]);
    for i in 0..rank {
        let mut v = res[i];
        for c in 0..i {
            v -= l[c * m + i] * res[c];
        }
        res[i] = v / l[i * m + i];
    }
    Some((jac, res, rank == m))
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
    let (mut h, mut b) = (ne.hxx, ne.gx);
    let n_frames = ne.n_frames;
    eliminate_landmarks(&mut h, &mut b, &ne.landmarks, n_frames, EIG_EPS);
    let dim = h.nrows();
    // Which rows and columns of h hold anything (NaN counts as something): OR of the magnitude
    // bits, which is zero exactly for ±0 (integer ops, so the scan vectorises).
    const MAGNITUDE: u64 = !(1 << 63);
    let mut row_bits = vec![0u64; dim];
    let mut col_nz = vec![false; dim];
    for (j, col) in h.as_slice().chunks_exact(dim.max(1)).enumerate() {
        let mut c = 0u64;
        for (r, x) in row_bits.iter_mut().zip(col) {
            let v = x.to_bits() & MAGNITUDE;
            *r |= v;
            c |= v;
        }
        col_nz[j] = c != 0;
    }
    let row_nz: Vec<bool> = row_bits.iter().map(|r| *r != 0).collect();
    let touched = |f: usize| {
        row_nz[f * FRAME_DIM..(f + 1) * FRAME_DIM]
            .iter()
            .any(|x| *x)
    };
    let marg: Vec<usize> = marg_frames
        .iter()
        .copied()
        .filter(|&f| f < n_frames)
        .collect();
    if marg.is_empty() {
        return Ok(None);
    }
    let kept: Vec<usize> = (0..n_frames)
        .filter(|f| !marg.contains(f) && touched(*f))
        .collect();
    if kept.is_empty() {
        return Ok(None);
    }
    let n = kept.len() * FRAME_DIM;
    // Kept coordinates with anything in their row, column or right-hand side (`pos`: index in
    // the prior's n-dim space, `ri`: index in h). The others have exactly zero rows, columns
    // and right-hand side in A*, b* (their A_rm row is zero, so the Schur term adds 0 to them).
    let (mut pos, mut ri) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for (k, &f) in kept.iter().enumerate() {
        for d in 0..FRAME_DIM {
            let i = f * FRAME_DIM + d;
            if row_nz[i] || col_nz[i] || b[i] != 0.0 {
                pos.push(k * FRAME_DIM + d);
                ri.push(i);
            }
        }
    }
    let mi: Vec<usize> = marg
        .iter()
        .flat_map(|f| (f * FRAME_DIM)..(f + 1) * FRAME_DIM)
        .collect();
    let hs = h.as_slice();
    let gather = |rows: &[usize], cols: &[usize]| {
        let mut out = DMatrix::zeros(rows.len(), cols.len());
        for (dst, &c) in out
            .as_mut_slice()
            .chunks_exact_mut(rows.len().max(1))
            .zip(cols)
        {
            let src = &hs[c * dim..(c + 1) * dim];
            for (x, &r) in dst.iter_mut().zip(rows) {
                *x = src[r];
            }
        }
        out
    };
    // Step 6: A* = A_rr − A_rm·A_mm⁺·A_mr, b* = b_r − A_rm·A_mm⁺·b_m on the active coordinates.
    let amm = gather(&mi, &mi);
    let arm = gather(&ri, &mi);
    let mut a_star = gather(&ri, &ri);
    let bm = DVector::from_iterator(mi.len(), mi.iter().map(|&i| b[i]));
    let mut b_star = DVector::from_iterator(ri.len(), ri.iter().map(|&i| b[i]));
    let w = &arm * pseudo_inverse(&amm, EIG_EPS);
    a_star.gemm(-1.0, &w, &arm.transpose(), 1.0);
    b_star.gemv(-1.0, &w, &bm, 1.0);
    if !a_star
        .as_slice()
        .iter()
        .chain(b_star.as_slice())
        .all(|x| x.is_finite())
    {
        return Err(SlamError::Diverged(
            "non-finite marginalization system".into(),
        ));
    }
    // Symmetrise (round-off of the Schur product) before the factorisation.
    let m = ri.len();
    {
        let d = a_star.as_mut_slice();
        for j in 0..m {
            for i in j + 1..m {
                let v = (d[j * m + i] + d[i * m + j]) * 0.5;
                d[j * m + i] = v;
                d[i * m + j] = v;
            }
        }
    }
    let Some((jac, res, full_rank)) =
        square_root_compressed(a_star.clone(), b_star.as_slice(), &pos, n)
    else {
        return Ok(None);
    };
    let lin = kept.iter().map(|&f| vars.frames[f]).collect();
    if !full_rank {
        // Some active direction fell below the threshold: the prior's information is the
        // truncated JᵀJ, not A*.
        return Ok(Some(MarginalizationPrior::new(kept, lin, jac, res)));
    }
    // Full rank on the active coordinates: JᵀJ = A* and Jᵀr0 = b* (to round-off), so the prior's
    // normal equations are A*, b* themselves instead of a rank × n × n product.
    Ok(Some(MarginalizationPrior::with_normal_equations(
        kept, lin, jac, res, &pos, a_star, b_star,
    )))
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

    /// Square-root form `(J, r0)` with `JᵀJ = A*`, `Jᵀr0 = b*` (on the range of `A*`), by a
    /// symmetrically pivoted Cholesky factorisation `Pᵀ·A*·P = L·Lᵀ` that stops at the first pivot
    /// `≤ EIG_EPS`: `J = Lᵀ·Pᵀ` (rank × n), `r0 = L₁⁻¹·(Pᵀb*)₁` with `L₁` the leading triangle.
    /// `None` when no pivot exceeds the threshold (no information left).
    ///
    /// Coordinates whose row, column and right-hand side are exactly zero (in the estimator: the
    /// velocity and biases of every kept frame but the first, ~half of `A*`) are dropped before the
    /// factorisation: their diagonal 0 never becomes a pivot and they never enter another entry's
    /// update, so the factor is the same as on the full matrix, for ~1/10 of the flops.
    ///
    /// The square root of the full system `a`, `b` through [`square_root_compressed`] (the
    /// marginalization entry point without the caller's compression).
    fn square_root_information(
        a: &DMatrix<f64>,
        b: &DVector<f64>,
    ) -> Option<(DMatrix<f64>, DVector<f64>)> {
        let n = a.nrows();
        let sym = (a + a.transpose()) * 0.5;
        let cols: Vec<usize> = (0..n)
            .filter(|&i| b[i] != 0.0 || sym.column(i).iter().any(|x| *x != 0.0))
            .collect();
        let s = DMatrix::from_fn(cols.len(), cols.len(), |r, c| sym[(cols[r], cols[c])]);
        let bc: Vec<f64> = cols.iter().map(|&i| b[i]).collect();
        square_root_compressed(s, &bc, &cols, n).map(|(j, r, _)| (j, r))
    }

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
        let full = crate::solver::testbed::window_problem(
            &w,
            crate::solver::testbed::Gauge::AnchorFirstFrame,
        );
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

    /// Exactly-zero coordinates (the estimator's untouched velocity and bias blocks) are
    /// dropped before the factorisation: the square root equals the eigen one on the full
    /// matrix and has zero columns there.
    #[test]
    fn square_root_with_zero_coordinates_matches_the_eigen_square_root() {
        let mut g = rng(43);
        let (n, k) = (60usize, 80usize);
        let zero: Vec<usize> = (0..n).filter(|i| i % 15 >= 6 && *i >= 15).collect();
        let mut bm = DMatrix::from_fn(n, k, |_, _| g.random_range(-1.0..1.0));
        for &i in &zero {
            bm.row_mut(i).fill(0.0);
        }
        let a = &bm * bm.transpose();
        let b = &bm * DVector::from_fn(k, |_, _| g.random_range(-1.0..1.0));
        let (j, r0) = square_root_information(&a, &b).unwrap();
        assert_eq!(j.nrows(), n - zero.len());
        for &i in &zero {
            assert!(j.column(i).iter().all(|x| *x == 0.0));
        }
        let eig = a.clone().symmetric_eigen();
        let keep: Vec<usize> = (0..n).filter(|&i| eig.eigenvalues[i] > EIG_EPS).collect();
        assert_eq!(keep.len(), j.nrows());
        let je = DMatrix::from_fn(keep.len(), n, |r, c| {
            eig.eigenvalues[keep[r]].sqrt() * eig.eigenvectors[(c, keep[r])]
        });
        let re = DVector::from_fn(keep.len(), |r, _| {
            eig.eigenvectors.column(keep[r]).dot(&b) / eig.eigenvalues[keep[r]].sqrt()
        });
        let eh = (j.transpose() * &j - je.transpose() * &je).norm() / a.norm();
        let eb = (j.transpose() * &r0 - je.transpose() * &re).norm() / b.norm();
        assert!(eh < 1e-10 && eb < 1e-8, "{eh} {eb}");
        assert!((r0.norm_squared() - re.norm_squared()).abs() < 1e-8 * re.norm_squared());
    }

    /// The prior's normal equations (`A*`, `b*` at its linearisation point) against a dense
    /// reference: the full frame + landmark system of the marginalized factors, with frame 0 and
    /// all landmarks eliminated at once by an eigen pseudo-inverse of their joint block; and its
    /// square root reproduces them (`JᵀJ`, `Jᵀr0`).
    #[test]
    fn prior_equals_the_dense_schur_complement() {
        let w = crate::solver::testbed::synthetic_window(11, 400, 8);
        let full = crate::solver::testbed::window_problem(
            &w,
            crate::solver::testbed::Gauge::AnchorFirstFrame,
        );
        let mut g = rng(5);
        // Off the optimum, so that b* is not ~0.
        let vars = Variables {
            frames: w
                .truth
                .iter()
                .map(|x| {
                    x.retract(&FrameTangent::from_fn(|_, _| {
                        0.01 * g.random_range(-1.0..1.0)
                    }))
                })
                .collect(),
            inv_depths: w
                .true_inv_depths
                .iter()
                .map(|r| r * (1.0 + 0.05 * g.random_range(-1.0..1.0)))
                .collect(),
        };
        let anchored: Vec<_> = full
            .projections
            .iter()
            .filter(|p| p.i == 0)
            .copied()
            .collect();
        let mp = Problem {
            frame_factors: vec![
                Box::new(crate::factors::imu::ImuFactor::new(0, 1, &w.pre[0]).unwrap()),
                Box::new(MarginalizationPrior::from_state_prior(
                    0,
                    vars.frames[0],
                    &[1e-2; FRAME_DIM],
                )),
            ],
            projections: anchored,
            extrinsics: w.extrinsics,
            huber: Some(1.0),
        };
        let prior = marginalize(&mp, &vars, &[0]).unwrap().unwrap();

        // Dense reference system: frames (15 each) then landmarks (1 each).
        let ne = linearize(&mp, &vars);
        let nx = ne.n_frames * FRAME_DIM;
        let lms: Vec<usize> = (0..ne.landmarks.len())
            .filter(|&l| ne.landmarks[l].hll > EIG_EPS)
            .collect();
        let dim = nx + lms.len();
        let mut h = DMatrix::zeros(dim, dim);
        let mut b = DVector::zeros(dim);
        h.view_mut((0, 0), (nx, nx)).copy_from(&ne.hxx);
        b.rows_mut(0, nx).copy_from(&ne.gx);
        for (c, &l) in lms.iter().enumerate() {
            let lm = &ne.landmarks[l];
            h[(nx + c, nx + c)] = lm.hll;
            b[nx + c] = lm.gl;
            for (f, v) in &lm.hxl {
                h.view_mut((f * FRAME_DIM, nx + c), (6, 1)).copy_from(v);
                h.view_mut((nx + c, f * FRAME_DIM), (1, 6))
                    .copy_from(&v.transpose());
            }
        }
        let m_idx: Vec<usize> = (0..FRAME_DIM).chain(nx..dim).collect();
        let r_idx: Vec<usize> = prior
            .slots
            .iter()
            .flat_map(|&f| f * FRAME_DIM..(f + 1) * FRAME_DIM)
            .collect();
        let sub =
            |r: &[usize], c: &[usize]| DMatrix::from_fn(r.len(), c.len(), |i, j| h[(r[i], c[j])]);
        let hmm_pinv = pseudo_inverse(&sub(&m_idx, &m_idx), EIG_EPS);
        let hrm = sub(&r_idx, &m_idx);
        let a_ref = sub(&r_idx, &r_idx) - &hrm * &hmm_pinv * hrm.transpose();
        let bm = DVector::from_fn(m_idx.len(), |i, _| b[m_idx[i]]);
        let br = DVector::from_fn(r_idx.len(), |i, _| b[r_idx[i]]);
        let b_ref = br - &hrm * &hmm_pinv * bm;

        let at_lin = prior
            .normal_equations(&prior_states(&prior, &vars))
            .unwrap();
        let eh = (&at_lin.h - &a_ref).norm() / a_ref.norm();
        let eb = (&at_lin.g - &b_ref).norm() / b_ref.norm();
        assert!(eh < 1e-8 && eb < 1e-8, "A* {eh}, b* {eb}");
        let j = &prior.jacobian;
        let ej = (j.transpose() * j - &at_lin.h).norm() / a_ref.norm();
        let er = (j.transpose() * &prior.residual - &at_lin.g).norm() / b_ref.norm();
        assert!(ej < 1e-10 && er < 1e-8, "JᵀJ {ej}, Jᵀr0 {er}");
        // Rank: the 6-dim poses of the observing frames plus the whole of frame 1 (IMU).
        assert!(
            j.nrows() < r_idx.len(),
            "rank {} of {}",
            j.nrows(),
            r_idx.len()
        );
    }

    /// States with each prior slot at its linearisation point.
    fn prior_states(prior: &MarginalizationPrior, vars: &Variables) -> Vec<FrameState> {
        let mut s = vars.frames.clone();
        for (&k, x) in prior.slots.iter().zip(&prior.linearization_point) {
            s[k] = *x;
        }
        s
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
