//! `ReduceLROnPlateau` (Burn 0.22 has none), with PyTorch's semantics.
//!
//! Mode `min`, relative threshold (`threshold_mode='rel'`): a metric `m` improves on the best
//! `b` when `m < b·(1 − threshold)`. Each non-improving epoch increments a counter; when the
//! counter **exceeds** `patience` — i.e. on the `(patience + 1)`-th consecutive bad epoch, as in
//! `torch.optim.lr_scheduler.ReduceLROnPlateau` — the learning rate becomes
//! `max(lr·factor, min_lr)`, the counter resets and a cooldown of `cooldown` epochs starts, during
//! which bad epochs are not counted. A reduction smaller than `eps` (1e-8) is skipped, as PyTorch
//! does. A NaN metric counts as a bad epoch (every comparison with NaN is false).
//!
//! [`ReduceLrOnPlateau::reset_best`] forgets the best value and the counters but keeps the
//! learning rate. The trainer calls it when the loss weights change between phases (the
//! monitored validation loss gains the β·L_reg + γ·L_NLL terms at epoch 101, so phase-1 values
//! are not comparable with phase-2 values).

use serde::{Deserialize, Serialize};

/// Settings of the plateau scheduler (defaults: the paper's factor 0.5 and patience 10, and
/// PyTorch's threshold 1e-4, cooldown 0, min_lr 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlateauConfig {
    /// Multiplier applied to the learning rate on a plateau (paper: 0.5).
    pub factor: f64,
    /// Bad epochs tolerated before reducing (paper: 10).
    pub patience: usize,
    /// Relative improvement needed to count as better (PyTorch default 1e-4).
    pub threshold: f64,
    /// Epochs after a reduction during which bad epochs are not counted (PyTorch default 0).
    pub cooldown: usize,
    /// Lower bound of the learning rate (PyTorch default 0).
    pub min_lr: f64,
}

impl Default for PlateauConfig {
    fn default() -> Self {
        Self {
            factor: 0.5,
            patience: 10,
            threshold: 1e-4,
            cooldown: 0,
            min_lr: 0.0,
        }
    }
}

/// Smallest change of the learning rate that is applied (PyTorch's `eps`).
const LR_EPS: f64 = 1e-8;

/// The scheduler's state; serialisable so `--resume` continues exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReduceLrOnPlateau {
    pub config: PlateauConfig,
    /// Current learning rate.
    pub lr: f64,
    /// Best metric seen since the start or the last [`reset_best`](Self::reset_best)
    /// (`None` = nothing seen yet, PyTorch's `inf`).
    pub best: Option<f64>,
    pub num_bad_epochs: usize,
    pub cooldown_counter: usize,
    /// Number of reductions applied so far.
    pub reductions: usize,
}

impl ReduceLrOnPlateau {
    pub fn new(config: PlateauConfig, initial_lr: f64) -> Self {
        Self {
            config,
            lr: initial_lr,
            best: None,
            num_bad_epochs: 0,
            cooldown_counter: 0,
            reductions: 0,
        }
    }

    fn is_better(&self, metric: f64) -> bool {
        match self.best {
            None => !metric.is_nan(),
            Some(best) => metric < best * (1.0 - self.config.threshold),
        }
    }

    /// Feeds one epoch's validation metric; returns the learning rate for the next epoch.
    pub fn step(&mut self, metric: f64) -> f64 {
        if self.is_better(metric) {
            self.best = Some(metric);
            self.num_bad_epochs = 0;
        } else {
            self.num_bad_epochs += 1;
        }
        if self.cooldown_counter > 0 {
            self.cooldown_counter -= 1;
            self.num_bad_epochs = 0;
        }
        if self.num_bad_epochs > self.config.patience {
            let new_lr = (self.lr * self.config.factor).max(self.config.min_lr);
            if self.lr - new_lr > LR_EPS {
                self.lr = new_lr;
                self.reductions += 1;
            }
            self.cooldown_counter = self.config.cooldown;
            self.num_bad_epochs = 0;
        }
        self.lr
    }

    /// Forgets the best metric and the bad-epoch/cooldown counters; keeps the learning rate.
    pub fn reset_best(&mut self) {
        self.best = None;
        self.num_bad_epochs = 0;
        self.cooldown_counter = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sched(patience: usize) -> ReduceLrOnPlateau {
        ReduceLrOnPlateau::new(
            PlateauConfig {
                patience,
                ..Default::default()
            },
            0.002,
        )
    }

    #[test]
    fn reduces_on_the_patience_plus_one_th_bad_epoch() {
        let mut s = sched(10);
        assert_eq!(s.step(1.0), 0.002); // first value is the best
        for bad in 1..=10 {
            assert_eq!(s.step(1.0), 0.002, "bad epoch {bad} of 10 must not reduce");
        }
        assert_eq!(
            s.step(1.0),
            0.001,
            "the 11th bad epoch reduces (PyTorch: num_bad > patience)"
        );
        assert_eq!(s.num_bad_epochs, 0);
        // Counter restarts: another 10 bad epochs keep 0.001, the 11th halves again.
        for _ in 0..10 {
            assert_eq!(s.step(1.0), 0.001);
        }
        assert_eq!(s.step(1.0), 0.0005);
        assert_eq!(s.reductions, 2);
    }

    #[test]
    fn an_improvement_resets_the_counter() {
        let mut s = sched(2);
        s.step(1.0);
        s.step(1.0);
        s.step(1.0); // 2 bad
        s.step(0.5); // improvement
        s.step(0.5);
        s.step(0.5); // 2 bad again: no reduction yet
        assert_eq!(s.lr, 0.002);
        assert_eq!(s.step(0.5), 0.001);
    }

    #[test]
    fn relative_threshold_semantics() {
        // best 1.0, threshold 1e-4: 0.99995 is not better (needs < 0.9999), 0.99989 is.
        let mut s = sched(0);
        s.step(1.0);
        assert_eq!(
            s.step(0.99995),
            0.001,
            "patience 0: a non-improving epoch reduces at once"
        );
        assert_eq!(s.best, Some(1.0));
        let mut s = sched(0);
        s.step(1.0);
        assert_eq!(s.step(0.99989), 0.002);
        assert_eq!(s.best, Some(0.99989));
        // Negative losses (the NLL can be negative): PyTorch compares with best·(1 − thr), which
        // for best = −1 is −0.9999, so even a slightly *worse* −0.99995 counts as better and
        // −0.9998 does not. Kept as PyTorch has it.
        let mut s = sched(0);
        s.step(-1.0);
        assert_eq!(s.step(-0.99995), 0.002);
        assert_eq!(s.best, Some(-0.99995));
        assert_eq!(s.step(-0.9998), 0.001);
    }

    #[test]
    fn min_lr_bounds_the_reduction_and_tiny_steps_are_skipped() {
        let mut s = ReduceLrOnPlateau::new(
            PlateauConfig {
                patience: 0,
                min_lr: 0.0015,
                ..Default::default()
            },
            0.002,
        );
        s.step(1.0);
        assert_eq!(s.step(2.0), 0.0015);
        assert_eq!(s.step(2.0), 0.0015);
        assert_eq!(
            s.reductions, 1,
            "a reduction that cannot go below min_lr is not counted"
        );
    }

    #[test]
    fn cooldown_ignores_bad_epochs() {
        let mut s = ReduceLrOnPlateau::new(
            PlateauConfig {
                patience: 1,
                cooldown: 2,
                ..Default::default()
            },
            1.0,
        );
        s.step(1.0);
        s.step(1.0);
        assert_eq!(s.step(1.0), 0.5); // 2nd bad epoch > patience 1
        assert_eq!(s.step(1.0), 0.5); // cooldown 2 → 1
        assert_eq!(s.step(1.0), 0.5); // cooldown 1 → 0
        assert_eq!(s.step(1.0), 0.5); // bad 1
        assert_eq!(s.step(1.0), 0.25); // bad 2 > 1
    }

    #[test]
    fn nan_counts_as_bad_and_reset_keeps_lr() {
        let mut s = sched(0);
        s.step(1.0);
        assert_eq!(s.step(f64::NAN), 0.001);
        s.reset_best();
        assert_eq!(s.best, None);
        assert_eq!(s.lr, 0.001);
        assert_eq!(
            s.step(5.0),
            0.001,
            "after a reset any value is the new best"
        );
        assert_eq!(s.best, Some(5.0));
    }
}
