//! The unbiased ICD-Net displacement factor: the network's measurement of `p(t_e) − p(t_e − T)`
//! (the 1-s window ending at time `t_e`) against what the window's states and the IMU predict.
//!
//! Owns the residual, its analytic Jacobians, its whitening and its robust loss. It must not
//! integrate the IMU (`window_preintegration` does), run the network or decide which
//! measurements enter (the estimator's `nn` module).
//!
//! Model. A VINS window holds keyframes at irregular times, so no state sits at `t_e − T`. The
//! factor is *anchored* at a window state `a` (the first one at or after `t_e − T`) and *ends*
//! at a window state `j` (the frame at `t_e`, or the next frame when MARGIN_SECOND_NEW dropped
//! the measurement's own frame). With `τ = t_a − (t_e − T)`, `δ = t_j − t_e`, `u_τ` the backward
//! term of the IMU over `[t_e − T, t_a]` at a's biases and `u_δ` that over `[t_e, t_j]` at j's
//! (`window_preintegration`'s derivation: `p_end − p_start = v_end·Δ + ½G·Δ² + R_end·u`),
//!
//! `d̂ = p(t_e) − p(t_e − T) = (p_j − p_a) + (v_a·τ + ½G·τ² + R_a·u_τ) − (v_j·δ + ½G·δ² + R_j·u_δ)`.
//!
//! Why anchored: only the τ seconds before the anchor (and the δ after the end) re-use IMU
//! samples that the window's IMU factors or its prior already hold; the rest of the second is
//! covered by the window's own states. The unanchored form (`a = j`, `τ = T`: `d̂ = v_j·T +
//! ½G·T² + R_j·u`) re-uses the whole second, so the network's information is counted against
//! IMU information the window already has: under-weighted in a blackout, and when vision pins
//! the positions its noise leaks into `v_j`, the tilt (a ½gT² lever) and `b_a`. It stays
//! available for comparison (`NnFactorConfig::anchored = false`). Why not a clone state at
//! `t_e − T` (the exact alternative, TLIO's): it would split an IMU factor per measurement and
//! add a state per measurement to a window of eleven; the anchor leaves the window's structure
//! as VINS has it and its residual overlap is at most one keyframe interval when the window is
//! full (≤ 2 s between keyframes at VINS's parallax threshold, usually 0.03–0.3 s).
//!
//! Two measurement frames through the same code ([`MeasurementFrame`]):
//! * `World`: the paper's. The network's displacement lives in the ground-truth world and is
//!   mapped by `R_W→SLAM` (Procrustes on ground-truth rotations, the runner):
//!   `r = Σ^-½·(d̂ − R_W→SLAM·d_NN)`.
//! * `Body`: the displacement in the body frame at `t_e`, `R(t_e)ᵀ·d̂` with
//!   `R(t_e)ᵀ = Γ·R_jᵀ`, `Γ = R(t_e)ᵀR_j` the rotation of the `[t_e, t_j]` IMU (identity when
//!   `δ = 0`): `r = Σ^-½·(Γ·R_jᵀ·d̂ − d_NN)`. No ground truth, no Procrustes.
//!
//! Covariance: `Σ = F·S·Σ_NN + R_a·Σ_τ·R_aᵀ + R_j·Σ_δ·R_jᵀ` (rotated by `R(t_e)ᵀ` in the body
//! frame), with `Σ_NN = diag(σ²)` of the network in its frame (`R_W→SLAM·diag(σ²)·R_W→SLAMᵀ` in
//! the SLAM world), `S` the variance scale, `F` the correlation inflation
//! (`NnFactorConfig::correlation_inflation`: overlapping windows carry correlated errors) and
//! `Σ_τ`, `Σ_δ` the IMU-noise covariances of `u_τ`, `u_δ` at the states the factor is built from.
//! The IMU terms can be left out ([`WindowImuCovariance::Omit`]) for comparison.
//!
//! Robust loss: Huber on the whitened residual's norm (`ρ(s) = s` for `s ≤ k²`, `2k√s − k²`
//! beyond; the solver's projection loss), through Ceres's `√ρ'` corrector: a network window
//! that is far off (a manoeuvre outside the training data) pulls with a bounded force instead of
//! its squared error. The threshold applies to the measurement against its own σ, so on the
//! inflated whitening it is `k/√F`.

use super::{FrameFactor, FrameSystem, Linearization};
use crate::geometry::{right_jacobian, skew};
use crate::measurement::{DisplacementMeasurement, MeasurementFrame};
use crate::preintegration::{O_BA, O_BG, O_P, O_R, O_V};
use crate::solver::huber;
use crate::state::{FRAME_DIM, FrameState};
use crate::window_preintegration::WindowPreintegration;
use nalgebra::{DMatrix, DVector, Matrix3, SMatrix, Vector3};

type Jacobian3x15 = SMatrix<f64, 3, FRAME_DIM>;

/// Time tolerance of the span checks \[s\] (the runner's interpolated frame-time samples).
const SPAN_TOLERANCE_S: f64 = 1e-6;

/// Whether the factor's covariance holds the IMU-noise terms `Σ_τ`, `Σ_δ` (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WindowImuCovariance {
    /// `Σ = F·S·Σ_NN + R_a·Σ_τ·R_aᵀ + R_j·Σ_δ·R_jᵀ`: the network's and the IMU segments' noise.
    Include,
    /// `Σ = F·S·Σ_NN`: the network's σ² alone, for comparison.
    Omit,
}

impl WindowImuCovariance {
    /// `Include` when `include` (the estimator's `NnFactorConfig::window_imu_covariance`).
    pub fn from_flag(include: bool) -> Self {
        if include { Self::Include } else { Self::Omit }
    }
}

/// How a measurement is weighted (module docs, "Covariance" and "Robust loss").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisplacementWeighting {
    /// `S`: multiplies the reported variance.
    pub variance_scale: f64,
    /// `F`: multiplies it again for the correlation of overlapping windows (1 = independent).
    pub correlation_inflation: f64,
    pub imu_covariance: WindowImuCovariance,
    /// Huber threshold on the norm of the residual whitened by the measurement's own
    /// covariance (before `F`); `None` = plain least squares.
    pub huber: Option<f64>,
}

impl DisplacementWeighting {
    /// `S`, `F` = 1, the IMU covariance included, no robust loss.
    pub fn plain(variance_scale: f64) -> Self {
        Self {
            variance_scale,
            correlation_inflation: 1.0,
            imu_covariance: WindowImuCovariance::Include,
            huber: None,
        }
    }
}

/// The window states a measurement is tied to and the IMU between them and its window's ends.
#[derive(Debug, Clone, Copy)]
pub struct DisplacementSpan<'a> {
    /// Slot `a`: the first window state at or after the window's start.
    pub anchor: usize,
    /// Slot `j` (`≥ anchor`): the measurement's frame, or the next one.
    pub end: usize,
    /// IMU over `[t_e − T, t_a]`; `None` when the anchor sits at the window's start (`τ = 0`).
    pub before: Option<&'a WindowPreintegration>,
    /// IMU over `[t_e, t_j]`; `None` when the factor ends at the measurement's frame (`δ = 0`).
    pub after: Option<&'a WindowPreintegration>,
}

impl DisplacementSpan<'_> {
    /// True when the span's IMU segments meet the measurement's window and the states' times.
    fn fits(&self, m: &DisplacementMeasurement, states: &[FrameState]) -> bool {
        let near = |a: f64, b: f64| (a - b).abs() <= SPAN_TOLERANCE_S;
        let (Some(xa), Some(xj)) = (states.get(self.anchor), states.get(self.end)) else {
            return false;
        };
        let start = m.t_end - m.window_s;
        let before_ok = match self.before {
            Some(w) => near(w.t_start, start) && near(w.t_end, xa.t),
            None => near(xa.t, start),
        };
        let after_ok = match self.after {
            Some(w) => near(w.t_start, m.t_end) && near(w.t_end, xj.t),
            None => near(xj.t, m.t_end),
        };
        self.anchor <= self.end && before_ok && after_ok
    }
}

/// `r = √ρ'·Σ^-½·(d̂(x_a, x_j) − d_meas)` (module docs).
#[derive(Debug, Clone)]
pub struct DisplacementFactor<'a> {
    pub span: DisplacementSpan<'a>,
    pub frame: MeasurementFrame,
    /// The measured displacement in the residual's frame: `R_W→SLAM·d_NN` (world) or `d_NN` (body).
    pub d_meas: Vector3<f64>,
    /// `L⁻¹` with `Σ = L·Lᵀ`.
    pub sqrt_info: Matrix3<f64>,
    /// Huber threshold on `‖Σ^-½·e‖` (the weighting's `k/√F`).
    pub huber: Option<f64>,
}

/// The unwhitened residual with its Jacobians w.r.t. the anchor's and the end's tangents.
struct Evaluation {
    e: Vector3<f64>,
    j_anchor: Jacobian3x15,
    j_end: Jacobian3x15,
}

impl<'a> DisplacementFactor<'a> {
    /// Builds the factor from its measurement and span; `states` are the window's (the IMU
    /// covariances are rotated with them). `None` for a non-positive or non-finite variance or
    /// weight, a non-finite displacement, or a span that does not meet the measurement's window.
    pub fn new(
        span: DisplacementSpan<'a>,
        m: &DisplacementMeasurement,
        r_slam_world: &Matrix3<f64>,
        states: &[FrameState],
        weighting: &DisplacementWeighting,
    ) -> Option<Self> {
        let positive = |x: f64| x > 0.0 && x.is_finite();
        let valid = m.displacement_m.iter().all(|x| x.is_finite())
            && m.variance_m2.iter().all(|x| positive(*x))
            && positive(weighting.variance_scale)
            && positive(weighting.correlation_inflation)
            && weighting.huber.is_none_or(positive)
            && span.fits(m, states);
        if !valid {
            return None;
        }
        let nn_scale = weighting.variance_scale * weighting.correlation_inflation;
        let nn = Matrix3::from_diagonal(&(m.variance_m2 * nn_scale));
        let (xa, xj) = (&states[span.anchor], &states[span.end]);
        let imu = match weighting.imu_covariance {
            WindowImuCovariance::Include => {
                let rotated = |w: Option<&WindowPreintegration>, x: &FrameState| {
                    w.map_or_else(Matrix3::zeros, |w| {
                        let r = x.q.to_rotation_matrix().into_inner();
                        r * w.backward_covariance() * r.transpose()
                    })
                };
                rotated(span.before, xa) + rotated(span.after, xj)
            }
            WindowImuCovariance::Omit => Matrix3::zeros(),
        };
        let (d_meas, cov) = match m.frame {
            MeasurementFrame::World => (
                r_slam_world * m.displacement_m,
                r_slam_world * nn * r_slam_world.transpose() + imu,
            ),
            MeasurementFrame::Body => {
                let r_e_t = end_attitude(&span, xj).r_e_t;
                (m.displacement_m, nn + r_e_t * imu * r_e_t.transpose())
            }
        };
        let cov = 0.5 * (cov + cov.transpose());
        let l = cov.cholesky()?.l();
        let sqrt_info = l.try_inverse()?;
        // The loss judges one measurement against its own σ: the correlation inflation only
        // says how much a set of them is worth, so the threshold on the inflated whitening
        // is k/√F.
        let huber = weighting
            .huber
            .map(|k| k / weighting.correlation_inflation.sqrt());
        sqrt_info.iter().all(|x| x.is_finite()).then_some(Self {
            span,
            frame: m.frame,
            d_meas,
            sqrt_info,
            huber,
        })
    }

    /// The residual and Jacobians before whitening (module docs' `d̂`; Jacobians w.r.t. the
    /// right tangents, checked by central differences in the tests).
    fn evaluate(&self, states: &[FrameState]) -> Evaluation {
        let (xa, xj) = (&states[self.span.anchor], &states[self.span.end]);
        let g = Vector3::new(0.0, 0.0, icd_data::GRAVITY_M_S2);
        let (r_a, r_j) = (
            xa.q.to_rotation_matrix().into_inner(),
            xj.q.to_rotation_matrix().into_inner(),
        );
        let mut j_anchor = Jacobian3x15::zeros();
        let mut j_end = Jacobian3x15::zeros();
        // p_j − p_a.
        let mut d = xj.p - xa.p;
        j_anchor
            .fixed_view_mut::<3, 3>(0, O_P)
            .copy_from(&(-Matrix3::identity()));
        j_end
            .fixed_view_mut::<3, 3>(0, O_P)
            .copy_from(&Matrix3::identity());
        // + v_a·τ + ½G·τ² + R_a·u_τ: the stretch before the anchor.
        if let Some(w) = self.span.before {
            let (tau, bt) = (w.sum_dt, w.backward_term(&xa.ba, &xa.bg));
            d += xa.v * tau + 0.5 * g * tau * tau + r_a * bt.u;
            // R_a·Exp(δθ)·u ≈ R_a·u − R_a·[u]×·δθ.
            j_anchor
                .fixed_view_mut::<3, 3>(0, O_R)
                .copy_from(&(-r_a * skew(&bt.u)));
            j_anchor
                .fixed_view_mut::<3, 3>(0, O_V)
                .copy_from(&(Matrix3::identity() * tau));
            j_anchor
                .fixed_view_mut::<3, 3>(0, O_BA)
                .copy_from(&(r_a * bt.du_dba));
            j_anchor
                .fixed_view_mut::<3, 3>(0, O_BG)
                .copy_from(&(r_a * bt.du_dbg));
        }
        // − (v_j·δ + ½G·δ² + R_j·u_δ): the stretch after the measurement's end.
        if let Some(w) = self.span.after {
            let (dl, bt) = (w.sum_dt, w.backward_term(&xj.ba, &xj.bg));
            d -= xj.v * dl + 0.5 * g * dl * dl + r_j * bt.u;
            j_end
                .fixed_view_mut::<3, 3>(0, O_R)
                .copy_from(&(r_j * skew(&bt.u)));
            j_end
                .fixed_view_mut::<3, 3>(0, O_V)
                .copy_from(&(-Matrix3::identity() * dl));
            j_end
                .fixed_view_mut::<3, 3>(0, O_BA)
                .copy_from(&(-r_j * bt.du_dba));
            j_end
                .fixed_view_mut::<3, 3>(0, O_BG)
                .copy_from(&(-r_j * bt.du_dbg));
        }
        match self.frame {
            MeasurementFrame::World => Evaluation {
                e: d - self.d_meas,
                j_anchor,
                j_end,
            },
            MeasurementFrame::Body => {
                let EndAttitude {
                    r_e_t,
                    gamma,
                    gamma_bg,
                } = end_attitude(&self.span, xj);
                let y = r_j.transpose() * d;
                let mut j_end_b = r_e_t * j_end;
                // Exp(−δθ)·R_jᵀ·d ≈ R_jᵀd + [R_jᵀd]×·δθ, then Γ.
                let gy = gamma * skew(&y);
                let mut jr = j_end_b.fixed_view_mut::<3, 3>(0, O_R);
                jr += gy;
                if let Some(jg) = gamma_bg {
                    // Γ·Exp(ε)·y ≈ Γy − Γ[y]×ε with ε = Jr(φ)·J_θ,bg·δb_g.
                    let mut jb = j_end_b.fixed_view_mut::<3, 3>(0, O_BG);
                    jb -= gy * jg;
                }
                Evaluation {
                    e: r_e_t * d - self.d_meas,
                    j_anchor: r_e_t * j_anchor,
                    j_end: j_end_b,
                }
            }
        }
    }

    /// The whitened, robustified residual and Jacobians, and the cost `½ρ(‖Σ^-½e‖²)`.
    fn whitened(
        &self,
        states: &[FrameState],
    ) -> Option<(Vector3<f64>, Jacobian3x15, Jacobian3x15, f64)> {
        let ev = self.evaluate(states);
        let r = self.sqrt_info * ev.e;
        let (rho, rho1) = huber(r.norm_squared(), self.huber);
        let w = rho1.sqrt();
        let (r, ja, jj) = (
            r * w,
            self.sqrt_info * ev.j_anchor * w,
            self.sqrt_info * ev.j_end * w,
        );
        let finite = r
            .iter()
            .chain(ja.iter())
            .chain(jj.iter())
            .all(|x| x.is_finite());
        (finite && rho.is_finite()).then_some((r, ja, jj, 0.5 * rho))
    }

    /// The unwhitened residual and its Jacobians (anchor, end) w.r.t. the slots' tangents.
    pub fn evaluate_raw(
        &self,
        states: &[FrameState],
    ) -> (Vector3<f64>, Jacobian3x15, Jacobian3x15) {
        let ev = self.evaluate(states);
        (ev.e, ev.j_anchor, ev.j_end)
    }

    /// Squared Mahalanobis distance of the residual (no robust loss): the innovation gate.
    pub fn mahalanobis2(&self, states: &[FrameState]) -> f64 {
        (self.sqrt_info * self.evaluate(states).e).norm_squared()
    }

    fn single_slot(&self) -> bool {
        self.span.anchor == self.span.end
    }
}

/// `R(t_e)ᵀ = Γ·R_jᵀ`, `Γ` and `∂Γ`'s right tangent w.r.t. `b_g` (`Jr(φ)·J_θ,bg`), at `x_j`.
struct EndAttitude {
    r_e_t: Matrix3<f64>,
    gamma: Matrix3<f64>,
    gamma_bg: Option<Matrix3<f64>>,
}

fn end_attitude(span: &DisplacementSpan, xj: &FrameState) -> EndAttitude {
    let r_j_t = xj.q.to_rotation_matrix().into_inner().transpose();
    match span.after {
        None => EndAttitude {
            r_e_t: r_j_t,
            gamma: Matrix3::identity(),
            gamma_bg: None,
        },
        Some(w) => {
            // γ of [t_e, t_j] is R(t_e)ᵀ·R_j.
            let gamma = w
                .corrected(&xj.ba, &xj.bg)
                .1
                .to_rotation_matrix()
                .into_inner();
            let j_q_bg = w.jacobian.fixed_view::<3, 3>(3, 3).into_owned();
            let phi = j_q_bg * (xj.bg - w.lin_bg);
            EndAttitude {
                r_e_t: gamma * r_j_t,
                gamma,
                gamma_bg: Some(right_jacobian(&phi) * j_q_bg),
            }
        }
    }
}

impl FrameFactor for DisplacementFactor<'_> {
    fn frames(&self) -> Vec<usize> {
        if self.single_slot() {
            vec![self.span.end]
        } else {
            vec![self.span.anchor, self.span.end]
        }
    }

    fn linearize(&self, states: &[FrameState]) -> Option<Linearization> {
        let (r, ja, jj, _) = self.whitened(states)?;
        let dense = |j: &Jacobian3x15| DMatrix::from_column_slice(3, FRAME_DIM, j.as_slice());
        let jacobians = if self.single_slot() {
            vec![dense(&(ja + jj))]
        } else {
            vec![dense(&ja), dense(&jj)]
        };
        Some(Linearization {
            residual: DVector::from_column_slice(r.as_slice()),
            jacobians,
        })
    }

    fn name(&self) -> &'static str {
        "nn_displacement"
    }

    fn cost(&self, states: &[FrameState]) -> Option<f64> {
        self.whitened(states).map(|w| w.3)
    }

    /// `JᵀJ` and `Jᵀr` of the one or two slots from fixed-size matrices.
    fn accumulate(&self, states: &[FrameState], sys: FrameSystem<'_>) -> Option<f64> {
        let FrameSystem { hxx, gx } = sys;
        let (r, ja, jj, cost) = self.whitened(states)?;
        let blocks: Vec<(usize, Jacobian3x15)> = if self.single_slot() {
            vec![(self.span.end, ja + jj)]
        } else {
            vec![(self.span.anchor, ja), (self.span.end, jj)]
        };
        for (sa, ja) in &blocks {
            let oa = sa * FRAME_DIM;
            let mut g = gx.fixed_rows_mut::<FRAME_DIM>(oa);
            g += ja.tr_mul(&r);
            for (sb, jb) in &blocks {
                let ob = sb * FRAME_DIM;
                let mut h = hxx.fixed_view_mut::<FRAME_DIM, FRAME_DIM>(oa, ob);
                h += ja.tr_mul(jb);
            }
        }
        Some(cost)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factors::test_support::{
        check_direct_accumulate, check_frame_factor, random_state, rng,
    };
    use crate::geometry::exp_so3;
    use crate::preintegration::ImuNoise;
    use crate::synthetic::LissajousTrajectory;
    use crate::window_preintegration::DEFAULT_COV_STEP_S;

    fn noise() -> ImuNoise {
        ImuNoise {
            acc_n: 4.0,
            gyr_n: 1.5,
            acc_w: 0.06,
            gyr_w: 1e-3,
        }
    }

    /// The exact IMU of the analytic trajectory over `[t0, t1]` at zero biases.
    fn segment(traj: &LissajousTrajectory, t0: f64, t1: f64) -> WindowPreintegration {
        let z = Vector3::zeros();
        WindowPreintegration::new(traj.imu(t0, t1, 1000.0), z, z, noise(), DEFAULT_COV_STEP_S)
            .unwrap()
    }

    fn measurement(
        t_end: f64,
        d: Vector3<f64>,
        frame: MeasurementFrame,
    ) -> DisplacementMeasurement {
        DisplacementMeasurement {
            t_end,
            window_s: 1.0,
            displacement_m: d,
            variance_m2: Vector3::new(0.04, 0.09, 0.01),
            frame,
        }
    }

    fn yaw(angle: f64) -> Matrix3<f64> {
        exp_so3(&Vector3::new(0.0, 0.0, angle))
            .to_rotation_matrix()
            .into_inner()
    }

    /// The three spans the estimator builds, for a measurement ending at `t_e`: unanchored
    /// (one slot at `t_e`, the whole second before it), anchored (a slot 0.6 s into the window)
    /// and re-attached (anchored, ending at a frame 0.05 s after `t_e`).
    struct Spans {
        traj: LissajousTrajectory,
        t_e: f64,
        whole: WindowPreintegration,
        before: WindowPreintegration,
        after: WindowPreintegration,
        /// States at `t_e − 0.6`, `t_e`, `t_e + 0.05`.
        times: [f64; 3],
    }

    fn spans(t_e: f64) -> Spans {
        let traj = LissajousTrajectory::aggressive();
        let times = [t_e - 0.6, t_e, t_e + 0.05];
        Spans {
            whole: segment(&traj, t_e - 1.0, t_e),
            before: segment(&traj, t_e - 1.0, times[0]),
            after: segment(&traj, t_e, times[2]),
            traj,
            t_e,
            times,
        }
    }

    impl Spans {
        fn unanchored(&self) -> DisplacementSpan<'_> {
            DisplacementSpan {
                anchor: 1,
                end: 1,
                before: Some(&self.whole),
                after: None,
            }
        }
        fn anchored(&self) -> DisplacementSpan<'_> {
            DisplacementSpan {
                anchor: 0,
                end: 1,
                before: Some(&self.before),
                after: None,
            }
        }
        fn reattached(&self) -> DisplacementSpan<'_> {
            DisplacementSpan {
                anchor: 0,
                end: 2,
                before: Some(&self.before),
                after: Some(&self.after),
            }
        }
        fn all(&self) -> [DisplacementSpan<'_>; 3] {
            [self.unanchored(), self.anchored(), self.reattached()]
        }
    }

    /// Exact measurements of analytic motion give a zero residual at the true states, for each
    /// span and both frames (the world frame through a non-trivial R_W→SLAM), and the paper's
    /// reading of the same displacement as a velocity does not.
    #[test]
    fn true_states_explain_the_true_displacement() {
        let s = spans(2.6);
        let (s0, s1) = (s.traj.state(s.t_e - 1.0), s.traj.state(s.t_e));
        let d_world = s1.p - s0.p;
        // Both worlds are gravity-aligned, so they differ by a yaw; the states live in the
        // SLAM world, the measurement in the ground-truth world.
        let r_sw = yaw(0.9);
        let q_sw = nalgebra::UnitQuaternion::from_matrix(&r_sw);
        let states: Vec<FrameState> = s
            .times
            .iter()
            .map(|&t| {
                let x = s.traj.state(t).frame_state(t);
                FrameState {
                    p: r_sw * x.p,
                    q: q_sw * x.q,
                    v: r_sw * x.v,
                    ..x
                }
            })
            .collect();
        let w = DisplacementWeighting::plain(1.0);
        for span in s.all() {
            let mw = measurement(s.t_e, d_world, MeasurementFrame::World);
            let fw = DisplacementFactor::new(span, &mw, &r_sw, &states, &w).unwrap();
            let ew = fw.evaluate_raw(&states).0;
            assert!(ew.norm() < 3e-5, "world residual {ew} ({span:?})");
            let mb = measurement(s.t_e, s1.q.inverse() * d_world, MeasurementFrame::Body);
            let fb = DisplacementFactor::new(span, &mb, &r_sw, &states, &w).unwrap();
            let eb = fb.evaluate_raw(&states).0;
            assert!(eb.norm() < 3e-5, "body residual {eb} ({span:?})");
        }
        // The paper's factor reads d/Δt as v(t_e): metres per second off here.
        assert!((d_world - s1.v).norm() > 0.3);
    }

    /// Jacobians against central differences w.r.t. every block of both slots, away from the
    /// bias linearisation points, for each span and both frames; the single-slot form has no
    /// position block, the anchored ones ±I.
    #[test]
    fn jacobians_match_finite_differences() {
        let s = spans(3.1);
        let mut g = rng(21);
        let r_sw = yaw(-1.2);
        for frame in [MeasurementFrame::World, MeasurementFrame::Body] {
            let states: Vec<FrameState> =
                s.times.iter().map(|&t| random_state(&mut g, t)).collect();
            let m = measurement(s.t_e, Vector3::new(4.0, -2.0, 0.5), frame);
            for span in s.all() {
                let f = DisplacementFactor::new(
                    span,
                    &m,
                    &r_sw,
                    &states,
                    &DisplacementWeighting::plain(1.0),
                )
                .unwrap();
                check_frame_factor(&f, &states);
                check_direct_accumulate(&f, &states);
                let (_, ja, jj) = f.evaluate_raw(&states);
                let p_block = (ja + jj).fixed_view::<3, 3>(0, O_P).norm();
                if span.anchor == span.end {
                    assert!(p_block == 0.0, "single-slot position block");
                } else {
                    assert!(ja.fixed_view::<3, 3>(0, O_P).norm() > 1.0);
                }
                assert!(ja.fixed_view::<3, 3>(0, O_BG).norm() > 0.0);
            }
        }
    }

    fn cov_of(f: &DisplacementFactor) -> Matrix3<f64> {
        (f.sqrt_info.transpose() * f.sqrt_info)
            .try_inverse()
            .unwrap()
    }

    /// Whitening: with the IMU covariance off, `Σ = F·S·diag(σ²)` (body) and its rotation by
    /// R_W→SLAM (world); with it on, Σ grows by exactly the segments' rotated covariances.
    #[test]
    fn whitening_combines_network_and_imu_covariance() {
        let s = spans(2.0);
        let mut g = rng(4);
        let states: Vec<FrameState> = s.times.iter().map(|&t| random_state(&mut g, t)).collect();
        let r_sw = yaw(0.5);
        let omit = DisplacementWeighting {
            variance_scale: 4.0,
            correlation_inflation: 2.5,
            imu_covariance: WindowImuCovariance::Omit,
            huber: None,
        };
        let mb = measurement(s.t_e, Vector3::zeros(), MeasurementFrame::Body);
        let fb = DisplacementFactor::new(s.reattached(), &mb, &r_sw, &states, &omit).unwrap();
        let expect = Matrix3::from_diagonal(&(mb.variance_m2 * 10.0));
        assert!((cov_of(&fb) - expect).norm() < 1e-12);
        let mw = measurement(s.t_e, Vector3::zeros(), MeasurementFrame::World);
        let fw = DisplacementFactor::new(s.anchored(), &mw, &r_sw, &states, &omit).unwrap();
        let expect_w = r_sw * expect * r_sw.transpose();
        assert!((cov_of(&fw) - expect_w).norm() < 1e-12);
        let include = DisplacementWeighting {
            imu_covariance: WindowImuCovariance::Include,
            ..omit
        };
        let rot = |k: usize| states[k].q.to_rotation_matrix().into_inner();
        let fw_imu =
            DisplacementFactor::new(s.reattached(), &mw, &r_sw, &states, &include).unwrap();
        let extra = cov_of(&fw_imu) - expect_w;
        let want = rot(0) * s.before.backward_covariance() * rot(0).transpose()
            + rot(2) * s.after.backward_covariance() * rot(2).transpose();
        assert!((extra - want).norm() < 1e-9 * (1.0 + want.norm()));
        // Body frame: the same IMU part seen from the attitude at t_e (Γ·R_jᵀ).
        let fb_imu =
            DisplacementFactor::new(s.reattached(), &mb, &r_sw, &states, &include).unwrap();
        let r_e_t = end_attitude(&s.reattached(), &states[2]).r_e_t;
        let extra_b = cov_of(&fb_imu) - expect;
        let want_b = r_e_t * want * r_e_t.transpose();
        assert!((extra_b - want_b).norm() < 1e-9 * (1.0 + want_b.norm()));
        assert!(s.before.backward_covariance().trace() > 0.0);
    }

    /// Bad inputs give no factor: a zero variance, a zero inflation, a span whose segments do
    /// not meet the measurement's window or the states' times.
    #[test]
    fn invalid_inputs_give_no_factor() {
        let s = spans(2.0);
        let states: Vec<FrameState> = s.times.iter().map(|&t| FrameState::identity(t)).collect();
        let r = Matrix3::identity();
        let w = DisplacementWeighting::plain(1.0);
        let m = measurement(s.t_e, Vector3::zeros(), MeasurementFrame::Body);
        assert!(DisplacementFactor::new(s.anchored(), &m, &r, &states, &w).is_some());
        let bad = DisplacementMeasurement {
            variance_m2: Vector3::new(0.0, 1.0, 1.0),
            ..m
        };
        assert!(DisplacementFactor::new(s.anchored(), &bad, &r, &states, &w).is_none());
        let no_f = DisplacementWeighting {
            correlation_inflation: 0.0,
            ..w
        };
        assert!(DisplacementFactor::new(s.anchored(), &m, &r, &states, &no_f).is_none());
        let late = DisplacementMeasurement { t_end: 2.1, ..m };
        for span in s.all() {
            assert!(DisplacementFactor::new(span, &late, &r, &states, &w).is_none());
        }
        // The re-attached span needs its `after` segment to end at the end slot's time.
        let wrong_end = DisplacementSpan {
            end: 1,
            ..s.reattached()
        };
        assert!(DisplacementFactor::new(wrong_end, &m, &r, &states, &w).is_none());
    }

    /// Huber: inside the threshold the factor is plain least squares; beyond it the cost is
    /// `½(2k‖r‖ − k²)` and residual and Jacobians are scaled by `√(k/‖r‖)` (hand-computed).
    #[test]
    fn huber_bounds_the_pull_of_a_far_measurement() {
        let s = spans(2.0);
        let mut g = rng(9);
        let states: Vec<FrameState> = s.times.iter().map(|&t| random_state(&mut g, t)).collect();
        let r = Matrix3::identity();
        let m = measurement(
            s.t_e,
            Vector3::new(30.0, -20.0, 5.0),
            MeasurementFrame::World,
        );
        let plain = DisplacementFactor::new(
            s.anchored(),
            &m,
            &r,
            &states,
            &DisplacementWeighting::plain(1.0),
        )
        .unwrap();
        let k = 2.0;
        let robust_w = DisplacementWeighting {
            huber: Some(k),
            ..DisplacementWeighting::plain(1.0)
        };
        let robust = DisplacementFactor::new(s.anchored(), &m, &r, &states, &robust_w).unwrap();
        // With F = 4 the measurement's own σ is half the whitening's: the threshold halves.
        let inflated = DisplacementWeighting {
            correlation_inflation: 4.0,
            ..robust_w
        };
        let fi = DisplacementFactor::new(s.anchored(), &m, &r, &states, &inflated).unwrap();
        assert_eq!(fi.huber, Some(k / 2.0));
        let lp = plain.linearize(&states).unwrap();
        let lr = robust.linearize(&states).unwrap();
        let n = lp.residual.norm();
        assert!(n > 10.0 * k, "the test needs a far residual, got {n}");
        let want_cost = 0.5 * (2.0 * k * n - k * k);
        assert!((robust.cost(&states).unwrap() - want_cost).abs() < 1e-9 * want_cost);
        let w = (k / n).sqrt();
        assert!((lr.residual.clone() - lp.residual.clone() * w).norm() < 1e-9 * n);
        for (a, b) in lr.jacobians.iter().zip(&lp.jacobians) {
            assert!((a - b * w).norm() < 1e-9 * (1.0 + b.norm()));
        }
        // A near measurement is untouched.
        let near = measurement(
            s.t_e,
            plain.evaluate_raw(&states).0 + m.displacement_m,
            MeasurementFrame::World,
        );
        let fr = DisplacementFactor::new(s.anchored(), &near, &r, &states, &robust_w).unwrap();
        assert!(fr.cost(&states).unwrap() < 1e-12);
        // The system's cost is the robust one, the trial-step cost's (not ½‖√ρ'·r‖²).
        let n_dim = states.len() * FRAME_DIM;
        let (mut h, mut g) = (DMatrix::zeros(n_dim, n_dim), DVector::zeros(n_dim));
        let c = robust
            .accumulate(
                &states,
                FrameSystem {
                    hxx: &mut h,
                    gx: &mut g,
                },
            )
            .unwrap();
        assert!((c - want_cost).abs() < 1e-9 * want_cost);
        let j1 = &lr.jacobians[1];
        let h11 = h.view((FRAME_DIM, FRAME_DIM), (FRAME_DIM, FRAME_DIM));
        assert!((h11 - j1.transpose() * j1).norm() < 1e-9 * (1.0 + h11.norm()));
    }
}
