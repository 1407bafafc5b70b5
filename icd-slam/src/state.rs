//! The per-frame navigation state of the window and its retraction.
//!
//! Owns `FrameState = [p, q, v, ba, bg]` (VINS `para_Pose` + `para_SpeedBias` merged into one
//! 15-dim tangent block in `StateOrder`: `δp, δθ, δv, δba, δbg`). It must not know about
//! factors or the solver.

use crate::geometry::{exp_so3, log_so3};
use nalgebra::{SVector, UnitQuaternion, Vector3};

/// Tangent dimension of one frame.
pub const FRAME_DIM: usize = 15;
/// Tangent vector of one frame.
pub type FrameTangent = SVector<f64, FRAME_DIM>;

/// Position, orientation `R_world_body`, velocity (world) and biases (body) of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameState {
    pub t: f64,
    pub p: Vector3<f64>,
    pub q: UnitQuaternion<f64>,
    pub v: Vector3<f64>,
    pub ba: Vector3<f64>,
    pub bg: Vector3<f64>,
}

impl FrameState {
    /// A state at rest at the origin.
    pub fn identity(t: f64) -> Self {
        Self {
            t,
            p: Vector3::zeros(),
            q: UnitQuaternion::identity(),
            v: Vector3::zeros(),
            ba: Vector3::zeros(),
            bg: Vector3::zeros(),
        }
    }

    /// `x ⊞ δ`: additive on p, v, biases; `q ⊗ Exp(δθ)` on the rotation.
    pub fn retract(&self, d: &FrameTangent) -> Self {
        Self {
            t: self.t,
            p: self.p + d.fixed_rows::<3>(0),
            q: self.q * exp_so3(&d.fixed_rows::<3>(3).into_owned()),
            v: self.v + d.fixed_rows::<3>(6),
            ba: self.ba + d.fixed_rows::<3>(9),
            bg: self.bg + d.fixed_rows::<3>(12),
        }
    }

    /// `x ⊟ x0` with `x0 ⊞ (x ⊟ x0) = x`.
    pub fn local(&self, x0: &FrameState) -> FrameTangent {
        let mut d = FrameTangent::zeros();
        d.fixed_rows_mut::<3>(0).copy_from(&(self.p - x0.p));
        d.fixed_rows_mut::<3>(3)
            .copy_from(&log_so3(&(x0.q.inverse() * self.q)));
        d.fixed_rows_mut::<3>(6).copy_from(&(self.v - x0.v));
        d.fixed_rows_mut::<3>(9).copy_from(&(self.ba - x0.ba));
        d.fixed_rows_mut::<3>(12).copy_from(&(self.bg - x0.bg));
        d
    }

    /// All entries finite.
    pub fn is_finite(&self) -> bool {
        self.p
            .iter()
            .chain(self.q.coords.iter())
            .chain(self.v.iter())
            .chain(self.ba.iter())
            .chain(self.bg.iter())
            .all(|x| x.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_inverts_retract() {
        let x0 = FrameState {
            t: 0.0,
            p: Vector3::new(1.0, 2.0, 3.0),
            q: exp_so3(&Vector3::new(0.3, -0.4, 1.2)),
            v: Vector3::new(0.5, 0.0, -1.0),
            ba: Vector3::new(0.01, 0.02, 0.03),
            bg: Vector3::new(-0.001, 0.002, 0.0),
        };
        let d = FrameTangent::from_fn(|i, _| 0.1 * (i as f64 - 7.0));
        let x = x0.retract(&d);
        assert!((x.local(&x0) - d).norm() < 1e-12);
        assert!(x.is_finite());
    }
}
