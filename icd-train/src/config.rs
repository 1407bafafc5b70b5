//! Training configuration (saved as `config.toml` in every run directory) and the profiles.
//!
//! Profiles:
//! * `paper` (default): the paper's recipe — 300 epochs, AdamW lr 0.002 / wd 0.01,
//!   ReduceLROnPlateau(0.5, patience 10), phase 1 = epochs 1–100 (α = 1, λ_smooth = 5e-5,
//!   β = 0, γ = 0), phase 2 = epochs 101–300 (β = 0.1, γ = 8); default network (FC 256/128).
//! * `quick`: the same schedule shape on a short run (30 epochs, phase 2 from epoch 11,
//!   patience 3) for demos.
//! * `smoke`: tiny (4 epochs, phase 2 from epoch 3, FC 32/16, at most 64 training windows), for
//!   tests and CI.
//! * `body` (this project's formulation): the paper's schedule and network with the `body`
//!   formulation (gravity direction in, displacement in the body frame at the window's end
//!   out), TLIO's augmentation ([`AugmentationConfig::tlio`]), the exported epoch chosen by the
//!   lowest calibrated validation NLL of the last phase ([`Selection`]) and the variance
//!   calibration applied at inference.
//! * `body-quick`: `body` on the `quick` schedule, for development.
//!
//! The batch size is not given in the paper; 64 (the size the speed figures are measured at).

use std::path::Path;

use icd_data::windows::WindowConfig;
use icd_model::{Formulation, GravityInput, IcdNetConfig, LossReduction, LossWeights};
use serde::{Deserialize, Serialize};

pub use crate::augment::AugmentationConfig;
use crate::error::{Result, TrainError};
use crate::plateau::PlateauConfig;

/// A named training profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Profile {
    Paper,
    Quick,
    Smoke,
    Body,
    BodyQuick,
}

impl Profile {
    pub fn name(self) -> &'static str {
        match self {
            Profile::Paper => "paper",
            Profile::Quick => "quick",
            Profile::Smoke => "smoke",
            Profile::Body => "body",
            Profile::BodyQuick => "body-quick",
        }
    }
}

/// How the exported epoch is chosen, always among the epochs of the last loss phase (the
/// validation loss changes meaning at a phase boundary).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// The lowest total validation loss (`paper`). In phase 2 that loss is dominated by
    /// γ·L_NLL, which grows as soon as σ shrinks below the validation error, so this picks an
    /// epoch right after the phase starts (measured: 101–104 of 300).
    #[default]
    TotalLoss,
    /// The lowest validation NLL after the per-axis variance calibration fitted on the same
    /// windows, `½ Σ_k [mean log σ²_k + log s_k + 1 + log 2π]`: invariant to a constant
    /// over- or under-confidence (which the calibration removes anyway), so it measures the
    /// displacement error and how well σ ranks the windows (`body`).
    CalibratedNll,
}

/// One phase of the loss schedule: the weights of eq. 7 from `first_epoch` (1-based) on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhaseConfig {
    pub first_epoch: usize,
    pub alpha: f64,
    pub lambda_smooth: f64,
    pub beta: f64,
    pub gamma: f64,
}

/// AdamW settings. Burn's defaults differ from PyTorch's (ε 1e-5, wd 1e-4), so all are explicit;
/// ε = 1e-8 is PyTorch's default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimizerConfig {
    pub lr: f64,
    pub weight_decay: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub epsilon: f64,
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        Self {
            lr: 0.002,
            weight_decay: 0.01,
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-8,
        }
    }
}

/// Network hyperparameters; `T` and the window length come from the data.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelHyper {
    pub conv_channels: usize,
    pub fc1: usize,
    pub fc2: usize,
    pub dropout: f64,
    pub leaky_slope: f64,
    pub log_var_min: f64,
    pub log_var_max: f64,
    /// `paper` (default) or `body`.
    pub formulation: Formulation,
    /// Where the `body` formulation's gravity channels enter (default `conv_and_raw`).
    pub gravity_input: GravityInput,
}

impl Default for ModelHyper {
    fn default() -> Self {
        let d = IcdNetConfig::new(1000);
        Self {
            conv_channels: d.conv_channels,
            fc1: d.fc1,
            fc2: d.fc2,
            dropout: d.dropout,
            leaky_slope: d.leaky_slope,
            log_var_min: d.log_var_min,
            log_var_max: d.log_var_max,
            formulation: d.formulation,
            gravity_input: d.gravity_input,
        }
    }
}

impl ModelHyper {
    /// The network config for windows of `samples` IMU samples spanning `window_s` seconds.
    pub fn network(&self, samples: usize, window_s: f64) -> IcdNetConfig {
        IcdNetConfig::new(samples)
            .with_window_s(window_s)
            .with_conv_channels(self.conv_channels)
            .with_fc1(self.fc1)
            .with_fc2(self.fc2)
            .with_dropout(self.dropout)
            .with_leaky_slope(self.leaky_slope)
            .with_log_var_min(self.log_var_min)
            .with_log_var_max(self.log_var_max)
            .with_formulation(self.formulation)
            .with_gravity_input(self.gravity_input)
    }
}

/// Everything that defines a training run. Written to `config.toml` in the run directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub profile: Profile,
    pub seed: u64,
    pub epochs: usize,
    pub batch_size: usize,
    /// Loss phases, sorted by `first_epoch`; the first starts at epoch 1.
    pub phases: Vec<PhaseConfig>,
    /// λ_reg,k per axis (the paper gives none; 1).
    pub lambda_reg: [f64; 3],
    /// Loss reduction: `mean` (default) or the literal `sum` (see `icd_model::loss`).
    pub reduction: LossReduction,
    /// Reset the plateau scheduler's best value (not the learning rate) and the best-checkpoint
    /// tracker at each phase boundary, because the monitored loss changes definition there.
    pub reset_plateau_at_phase: bool,
    #[serde(default)]
    pub optimizer: OptimizerConfig,
    #[serde(default)]
    pub plateau: PlateauConfig,
    #[serde(default)]
    pub model: ModelHyper,
    /// How windows are cut (`icd_data::windows::WindowConfig`: window 1 s, stride 0.2 s, test
    /// stride 1 s, last 10 % of every training range held out for validation).
    #[serde(default)]
    pub windows: WindowConfig,
    /// Keep at most this many training windows (evenly spaced); `None` = all. For smoke runs.
    #[serde(default)]
    pub max_train_windows: Option<usize>,
    /// Training-batch augmentation (default off; `body`: TLIO's).
    #[serde(default)]
    pub augmentation: AugmentationConfig,
    /// How the exported epoch is chosen (default `total_loss`; `body`: `calibrated_nll`).
    #[serde(default)]
    pub selection: Selection,
    /// Whether the exported predictor applies the variance scale fitted on the validation
    /// windows (default false, the paper's raw σ; `body`: true). The scale is fitted, stored
    /// and reported either way.
    #[serde(default)]
    pub apply_variance_calibration: bool,
}

impl TrainConfig {
    pub fn profile(profile: Profile, seed: u64) -> Self {
        let phases = |p2: usize| {
            let p1 = LossWeights::paper_phase1();
            let p2w = LossWeights::paper_phase2();
            vec![
                PhaseConfig {
                    first_epoch: 1,
                    alpha: p1.alpha,
                    lambda_smooth: p1.lambda_smooth,
                    beta: p1.beta,
                    gamma: p1.gamma,
                },
                PhaseConfig {
                    first_epoch: p2,
                    alpha: p2w.alpha,
                    lambda_smooth: p2w.lambda_smooth,
                    beta: p2w.beta,
                    gamma: p2w.gamma,
                },
            ]
        };
        let base = TrainConfig {
            profile,
            seed,
            epochs: 300,
            batch_size: 64,
            phases: phases(101),
            lambda_reg: [1.0; 3],
            reduction: LossReduction::Mean,
            reset_plateau_at_phase: true,
            optimizer: OptimizerConfig::default(),
            plateau: PlateauConfig::default(),
            model: ModelHyper::default(),
            windows: WindowConfig::default(),
            max_train_windows: None,
            augmentation: AugmentationConfig::default(),
            selection: Selection::TotalLoss,
            apply_variance_calibration: false,
        };
        let quick = |base: TrainConfig| TrainConfig {
            epochs: 30,
            phases: phases(11),
            plateau: PlateauConfig {
                patience: 3,
                ..PlateauConfig::default()
            },
            ..base
        };
        let body = |base: TrainConfig| TrainConfig {
            model: ModelHyper {
                formulation: Formulation::Body,
                ..base.model
            },
            augmentation: AugmentationConfig::tlio(),
            selection: Selection::CalibratedNll,
            apply_variance_calibration: true,
            ..base
        };
        match profile {
            Profile::Paper => base,
            Profile::Quick => quick(base),
            Profile::Body => body(base),
            Profile::BodyQuick => body(quick(base)),
            Profile::Smoke => TrainConfig {
                epochs: 4,
                batch_size: 16,
                phases: phases(3),
                plateau: PlateauConfig {
                    patience: 1,
                    ..PlateauConfig::default()
                },
                model: ModelHyper {
                    fc1: 32,
                    fc2: 16,
                    ..ModelHyper::default()
                },
                windows: WindowConfig {
                    stride_s: 0.5,
                    ..WindowConfig::default()
                },
                max_train_windows: Some(64),
                ..base
            },
        }
    }

    /// The loss weights in force at `epoch` (1-based).
    pub fn phase_at(&self, epoch: usize) -> (usize, LossWeights) {
        let idx = self
            .phases
            .iter()
            .rposition(|p| p.first_epoch <= epoch)
            .unwrap_or(0);
        let p = self.phases[idx];
        (
            idx + 1,
            LossWeights {
                alpha: p.alpha,
                lambda_smooth: p.lambda_smooth,
                beta: p.beta,
                gamma: p.gamma,
                lambda_reg: self.lambda_reg,
                reduction: self.reduction,
            },
        )
    }

    /// Whether `epoch` is the first epoch of a phase other than the first.
    pub fn is_phase_start(&self, epoch: usize) -> bool {
        epoch > 1 && self.phases.iter().any(|p| p.first_epoch == epoch)
    }

    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(TrainError::Config(m));
        if self.epochs == 0 || self.batch_size == 0 {
            return bad("epochs and batch_size must be positive".into());
        }
        if self.phases.is_empty() || self.phases[0].first_epoch != 1 {
            return bad("phases must start with one whose first_epoch is 1".into());
        }
        if self
            .phases
            .windows(2)
            .any(|w| w[0].first_epoch >= w[1].first_epoch)
        {
            return bad("phases must have strictly increasing first_epoch".into());
        }
        let o = &self.optimizer;
        if !(o.lr > 0.0
            && o.epsilon > 0.0
            && o.weight_decay >= 0.0
            && (0.0..1.0).contains(&o.beta1)
            && (0.0..1.0).contains(&o.beta2))
        {
            return bad(format!("optimizer settings out of range: {o:?}"));
        }
        let p = &self.plateau;
        if !(p.factor > 0.0 && p.factor < 1.0 && p.threshold >= 0.0 && p.min_lr >= 0.0) {
            return bad(format!("plateau settings out of range: {p:?}"));
        }
        self.windows
            .validate()
            .map_err(|e| TrainError::Config(format!("windows: {e}")))?;
        self.augmentation
            .validate()
            .map_err(|e| TrainError::Config(format!("augmentation: {e}")))?;
        Ok(())
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("config serialises to TOML (plain data)")
    }

    pub fn from_toml_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| TrainError::io(path, e))?;
        let cfg: TrainConfig = toml::from_str(&text)
            .map_err(|e| TrainError::Config(format!("{}: {e}", path.display())))?;
        cfg.validate()?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_profile_matches_the_paper() {
        let c = TrainConfig::profile(Profile::Paper, 0);
        assert_eq!(c.epochs, 300);
        assert_eq!(
            (
                c.optimizer.lr,
                c.optimizer.weight_decay,
                c.optimizer.epsilon
            ),
            (0.002, 0.01, 1e-8)
        );
        assert_eq!((c.plateau.factor, c.plateau.patience), (0.5, 10));
        let (p, w) = c.phase_at(100);
        assert_eq!(
            (p, w.alpha, w.lambda_smooth, w.beta, w.gamma),
            (1, 1.0, 5e-5, 0.0, 0.0)
        );
        let (p, w) = c.phase_at(101);
        assert_eq!(
            (p, w.alpha, w.lambda_smooth, w.beta, w.gamma),
            (2, 1.0, 5e-5, 0.1, 8.0)
        );
        assert_eq!(c.phase_at(300).0, 2);
        assert!(c.is_phase_start(101) && !c.is_phase_start(100) && !c.is_phase_start(1));
        // The paper profile keeps the paper's choices.
        assert_eq!(c.model.formulation, Formulation::Paper);
        assert!(c.augmentation.is_off() && !c.apply_variance_calibration);
        assert_eq!(c.selection, Selection::TotalLoss);
    }

    #[test]
    fn body_profile_is_the_paper_schedule_with_the_body_choices() {
        let p = TrainConfig::profile(Profile::Paper, 0);
        let b = TrainConfig::profile(Profile::Body, 0);
        assert_eq!(b.model.formulation, Formulation::Body);
        assert_eq!(b.augmentation, AugmentationConfig::tlio());
        assert_eq!(b.selection, Selection::CalibratedNll);
        assert!(b.apply_variance_calibration);
        let undo = TrainConfig {
            profile: Profile::Paper,
            model: p.model,
            augmentation: p.augmentation,
            selection: p.selection,
            apply_variance_calibration: false,
            ..b.clone()
        };
        assert_eq!(undo, p, "nothing else differs from the paper profile");
        // A config saved before these fields existed still loads (as the paper's choices).
        let old = p
            .to_toml()
            .replace("apply_variance_calibration = false\n", "");
        let old: String = old
            .lines()
            .filter(|l| {
                !l.starts_with("selection")
                    && !l.starts_with("formulation")
                    && !l.starts_with("gravity_input")
            })
            .collect::<Vec<_>>()
            .join("\n");
        let back: TrainConfig = toml::from_str(&old).unwrap();
        assert_eq!(back, p);
    }

    #[test]
    fn toml_round_trip_and_errors() {
        for p in [
            Profile::Paper,
            Profile::Quick,
            Profile::Smoke,
            Profile::Body,
            Profile::BodyQuick,
        ] {
            let c = TrainConfig::profile(p, 7);
            c.validate().unwrap();
            let back: TrainConfig = toml::from_str(&c.to_toml()).unwrap();
            assert_eq!(back, c);
        }
        let mut c = TrainConfig::profile(Profile::Paper, 0);
        c.phases[1].first_epoch = 1;
        assert!(c.validate().is_err());
        assert!(toml::from_str::<TrainConfig>("profile = \"paper\"\nbogus = 1").is_err());
    }
}
