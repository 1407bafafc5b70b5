//! Training data in memory: normalised IMU windows with their ground-truth displacement, split
//! into train / validation / test, and the normalisation that travels with the weights.
//!
//! [`TrainingData::from_raw`] takes raw windows (channel-major `6 × T`, acc then gyro), computes
//! per-channel mean/std on the **training** windows only and normalises every split with them.
//! Windows from a dataset directory come from `icd-data` (see [`crate::dataset`]).
//!
//! The `body` formulation ([`TrainingData::from_raw_formulation`]) keeps the same normalised
//! `6 × T` IMU per example plus the gravity direction in the body frame at the window's end;
//! [`input_batch`] builds its `9 × T` inputs per batch (un-normalising the window, augmenting
//! it, carrying the gravity direction back with its gyro through
//! `icd_model::body::gravity_channels`, normalising all nine channels). The gravity channels'
//! normalisation is computed on the un-augmented training windows. The round trip through the
//! normalisation changes the raw values by ~1 f32 ulp, far below sensor resolution.

use burn::prelude::*;
use icd_model::body::gravity_channels;
use icd_model::{Formulation, GRAVITY_CHANNELS, IMU_CHANNELS, Normalization};
use rand_chacha::ChaCha8Rng;

use crate::augment::{AugmentationConfig, perturb_raw, tilt};
use crate::error::{Result, TrainError};

/// One raw window: `6 × T` IMU values (channel-major) and the displacement over it \[m\], in the
/// world frame (`paper`) or the body frame at the window's end (`body`, which also needs the
/// gravity direction there).
#[derive(Debug, Clone, PartialEq)]
pub struct RawWindow {
    pub imu: Vec<f32>,
    pub displacement_m: [f32; 3],
    /// `body`: the unit gravity direction in the body frame at the window's end,
    /// `R_endᵀ (0, 0, −1)`; `None` for `paper`.
    pub gravity_end: Option<[f32; 3]>,
}

/// One normalised training example.
#[derive(Debug, Clone, PartialEq)]
pub struct Example {
    /// Normalised IMU, `6 × T` channel-major.
    pub imu: Vec<f32>,
    pub displacement_m: [f32; 3],
    /// `body` only (see [`RawWindow::gravity_end`]).
    pub gravity_end: Option<[f32; 3]>,
}

/// The three splits of normalised windows plus what the export needs to know about them.
#[derive(Debug, Clone)]
pub struct TrainingData {
    pub samples: usize,
    pub rate_hz: f64,
    pub window_s: f64,
    /// `paper` or `body`.
    pub formulation: Formulation,
    /// 6 channels (`paper`) or 9 (`body`: then the gravity direction's three).
    pub normalization: Normalization,
    pub train: Vec<Example>,
    pub validation: Vec<Example>,
    pub test: Vec<Example>,
    /// Human-readable description of where the windows came from (goes into the metadata).
    pub description: String,
    /// Content fingerprint of every sequence of the dataset, by name (goes into the metadata:
    /// `icd_data::fingerprint`); empty for windows not loaded from a dataset directory.
    pub fingerprints: std::collections::BTreeMap<String, String>,
}

/// Per-channel mean and (population) standard deviation over all samples of `windows`.
pub fn compute_normalization(windows: &[RawWindow], samples: usize) -> Result<Normalization> {
    if windows.is_empty() {
        return Err(TrainError::Dataset(
            "no training windows to compute the input normalisation from".into(),
        ));
    }
    let mut mean = [0.0f64; 6];
    let mut std = [0.0f64; 6];
    let n = (windows.len() * samples) as f64;
    for c in 0..IMU_CHANNELS {
        let sum: f64 = windows
            .iter()
            .flat_map(|w| &w.imu[c * samples..(c + 1) * samples])
            .map(|&v| v as f64)
            .sum();
        mean[c] = sum / n;
        let ss: f64 = windows
            .iter()
            .flat_map(|w| &w.imu[c * samples..(c + 1) * samples])
            .map(|&v| (v as f64 - mean[c]).powi(2))
            .sum();
        // A constant channel (e.g. a simulated gyro at rest) would divide by zero; std 1 then
        // leaves it merely centred.
        let s = (ss / n).sqrt();
        std[c] = if s > 1e-9 { s } else { 1.0 };
    }
    Ok(Normalization {
        mean: mean.to_vec(),
        std: std.to_vec(),
    })
}

/// Mean and population std of the three gravity channels of `windows` (raw, with their
/// `gravity_end`), floored like [`compute_normalization`]: a dataset flown level everywhere has
/// a nearly constant gravity direction.
pub fn compute_gravity_normalization(
    windows: &[RawWindow],
    samples: usize,
    window_s: f64,
) -> Result<([f64; 3], [f64; 3])> {
    let dt = window_s / samples as f64;
    let mut sum = [0.0f64; 3];
    let mut sq = [0.0f64; 3];
    let mut n = 0usize;
    for w in windows {
        let g = w.gravity_end.ok_or_else(|| {
            TrainError::Dataset("a body-formulation window has no gravity direction".into())
        })?;
        let ch = gravity_channels(&w.imu[3 * samples..], g.map(|v| v as f64), dt);
        for c in 0..3 {
            for &v in &ch[c * samples..(c + 1) * samples] {
                sum[c] += v as f64;
                sq[c] += (v as f64) * (v as f64);
            }
        }
        n += samples;
    }
    if n == 0 {
        return Err(TrainError::Dataset(
            "no training windows to compute the gravity normalisation from".into(),
        ));
    }
    let mean = sum.map(|s| s / n as f64);
    let std = std::array::from_fn(|c| {
        let s = (sq[c] / n as f64 - mean[c] * mean[c]).max(0.0).sqrt();
        if s > 1e-6 { s } else { 1.0 }
    });
    Ok((mean, std))
}

/// The geometry every window of a data set shares.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowShape {
    /// IMU samples per window (`T`).
    pub samples: usize,
    /// IMU rate \[Hz\].
    pub rate_hz: f64,
    /// Window length \[s\].
    pub window_s: f64,
}

/// Raw windows of the three splits.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RawSplits {
    pub train: Vec<RawWindow>,
    pub validation: Vec<RawWindow>,
    pub test: Vec<RawWindow>,
}

impl TrainingData {
    /// Normalises raw `paper` windows with statistics of `train`.
    pub fn from_raw(
        samples: usize,
        rate_hz: f64,
        window_s: f64,
        train: Vec<RawWindow>,
        validation: Vec<RawWindow>,
        test: Vec<RawWindow>,
        description: String,
    ) -> Result<Self> {
        Self::from_raw_formulation(
            Formulation::Paper,
            WindowShape {
                samples,
                rate_hz,
                window_s,
            },
            RawSplits {
                train,
                validation,
                test,
            },
            description,
        )
    }

    /// As [`from_raw`](Self::from_raw) for either formulation (`body` windows must carry
    /// `gravity_end`).
    pub fn from_raw_formulation(
        formulation: Formulation,
        shape: WindowShape,
        splits: RawSplits,
        description: String,
    ) -> Result<Self> {
        let WindowShape {
            samples, window_s, ..
        } = shape;
        let RawSplits {
            train,
            validation,
            test,
        } = splits;
        let n = IMU_CHANNELS * samples;
        for (split, ws) in [
            ("train", &train),
            ("validation", &validation),
            ("test", &test),
        ] {
            if let Some((i, w)) = ws.iter().enumerate().find(|(_, w)| w.imu.len() != n) {
                return Err(TrainError::Dataset(format!(
                    "{split} window {i} has {} IMU values, expected 6 × T = {n}",
                    w.imu.len()
                )));
            }
            if let Some(i) = ws.iter().position(|w| {
                w.imu.iter().any(|v| !v.is_finite())
                    || w.displacement_m.iter().any(|v| !v.is_finite())
                    || w.gravity_end
                        .is_some_and(|g| g.iter().any(|v| !v.is_finite()))
            }) {
                return Err(TrainError::Dataset(format!(
                    "{split} window {i} contains a non-finite value"
                )));
            }
            if formulation == Formulation::Body
                && let Some(i) = ws.iter().position(|w| w.gravity_end.is_none())
            {
                return Err(TrainError::Dataset(format!(
                    "{split} window {i} has no gravity direction (the body formulation needs one)"
                )));
            }
        }
        if validation.is_empty() {
            return Err(TrainError::Dataset(
                "no validation windows (the plateau scheduler needs them)".into(),
            ));
        }
        let mut normalization = compute_normalization(&train, samples)?;
        if formulation == Formulation::Body {
            let (m, sd) = compute_gravity_normalization(&train, samples, window_s)?;
            normalization.mean.extend(m);
            normalization.std.extend(sd);
        }
        Ok(Self::with_normalization(
            formulation,
            shape,
            normalization,
            RawSplits {
                train,
                validation,
                test,
            },
            description,
        ))
    }

    /// Normalises raw windows with given statistics (6 channels for `paper`, 9 for `body`;
    /// the windows' six IMU channels use the first six).
    pub fn with_normalization(
        formulation: Formulation,
        shape: WindowShape,
        normalization: Normalization,
        splits: RawSplits,
        description: String,
    ) -> Self {
        let imu_norm = Normalization {
            mean: normalization.mean[..IMU_CHANNELS].to_vec(),
            std: normalization.std[..IMU_CHANNELS].to_vec(),
        };
        let norm = |ws: Vec<RawWindow>| {
            ws.into_iter()
                .map(|mut w| {
                    imu_norm.apply_in_place(&mut w.imu);
                    Example {
                        imu: w.imu,
                        displacement_m: w.displacement_m,
                        gravity_end: w.gravity_end,
                    }
                })
                .collect()
        };
        Self {
            samples: shape.samples,
            rate_hz: shape.rate_hz,
            window_s: shape.window_s,
            formulation,
            normalization,
            train: norm(splits.train),
            validation: norm(splits.validation),
            test: norm(splits.test),
            description,
            fingerprints: Default::default(),
        }
    }

    /// Keeps at most `max` training windows, evenly spaced (deterministic).
    pub fn limit_train(&mut self, max: usize) {
        if max == 0 || self.train.len() <= max {
            return;
        }
        let n = self.train.len();
        let kept: Vec<Example> = (0..max).map(|i| self.train[i * n / max].clone()).collect();
        self.train = kept;
    }
}

/// The network inputs of the examples at `indices` (`x [B, C, T]`, `d [B, 3]`), for either
/// formulation. `aug` perturbs them (training batches only). With `paper` and no augmentation
/// this is exactly [`batch`].
pub fn input_batch(
    data: &TrainingData,
    examples: &[Example],
    indices: &[usize],
    aug: Option<(&AugmentationConfig, &mut ChaCha8Rng)>,
    device: &Device,
) -> (Tensor<3>, Tensor<2>) {
    let aug = aug.filter(|(cfg, _)| !cfg.is_off());
    if data.formulation == Formulation::Paper && aug.is_none() {
        return batch(examples, indices, data.samples, device);
    }
    let t = data.samples;
    let channels = data.formulation.input_channels();
    let norm = &data.normalization;
    let b = indices.len();
    let mut x = Vec::with_capacity(b * channels * t);
    let mut d = Vec::with_capacity(b * 3);
    let mut aug = aug;
    let mut raw = vec![0.0f32; IMU_CHANNELS * t];
    for &i in indices {
        let ex = &examples[i];
        // Back to raw units, perturbed there (the inference order, see `augment`).
        for c in 0..IMU_CHANNELS {
            let (m, s) = (norm.mean[c], norm.std[c]);
            for (r, &v) in raw[c * t..(c + 1) * t]
                .iter_mut()
                .zip(&ex.imu[c * t..(c + 1) * t])
            {
                *r = (v as f64 * s + m) as f32;
            }
        }
        let perturbation = aug
            .as_mut()
            .map(|(cfg, rng)| perturb_raw(cfg, &mut raw, rng));
        let start = x.len();
        x.extend_from_slice(&raw);
        if data.formulation == Formulation::Body {
            let g = ex
                .gravity_end
                .expect("body examples carry gravity_end (checked when built)")
                .map(|v| v as f64);
            let g = match perturbation {
                Some(p) if p.tilt_rad > 0.0 => tilt(g, p.tilt_rad, p.tilt_axis_rad),
                _ => g,
            };
            x.extend(gravity_channels(&raw[3 * t..], g, data.window_s / t as f64));
        }
        debug_assert_eq!(x.len() - start, channels * t);
        norm.apply_in_place(&mut x[start..]);
        d.extend_from_slice(&ex.displacement_m);
    }
    debug_assert!(channels == IMU_CHANNELS || channels == IMU_CHANNELS + GRAVITY_CHANNELS);
    (
        Tensor::from_data(TensorData::new(x, [b, channels, t]), device),
        Tensor::from_data(TensorData::new(d, [b, 3]), device),
    )
}

/// Stacks the (paper) examples at `indices` into `x [B, 6, T]` and `d [B, 3]` on `device`.
pub fn batch(
    examples: &[Example],
    indices: &[usize],
    samples: usize,
    device: &Device,
) -> (Tensor<3>, Tensor<2>) {
    let b = indices.len();
    let mut x = Vec::with_capacity(b * IMU_CHANNELS * samples);
    let mut d = Vec::with_capacity(b * 3);
    for &i in indices {
        x.extend_from_slice(&examples[i].imu);
        d.extend_from_slice(&examples[i].displacement_m);
    }
    (
        Tensor::from_data(TensorData::new(x, [b, IMU_CHANNELS, samples]), device),
        Tensor::from_data(TensorData::new(d, [b, 3]), device),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalization_uses_train_statistics() {
        // T = 2; channel c of window 0 is (c, c+2), of window 1 (c+4, c+6): mean c+3, std √5.
        let w = |off: f32| RawWindow {
            imu: (0..6)
                .flat_map(|c| [c as f32 + off, c as f32 + off + 2.0])
                .collect(),
            displacement_m: [0.0; 3],
            gravity_end: None,
        };
        let n = compute_normalization(&[w(0.0), w(4.0)], 2).unwrap();
        for c in 0..6 {
            assert!((n.mean[c] - (c as f64 + 3.0)).abs() < 1e-12);
            assert!((n.std[c] - 5f64.sqrt()).abs() < 1e-12);
        }
        let data = TrainingData::from_raw(
            2,
            2.0,
            1.0,
            vec![w(0.0), w(4.0)],
            vec![w(4.0)],
            vec![],
            "t".into(),
        )
        .unwrap();
        let v = &data.validation[0].imu;
        assert!((v[0] - (1.0 / 5f32.sqrt())).abs() < 1e-6, "(4 − 3)/√5");
    }

    #[test]
    fn bad_windows_are_rejected() {
        let good = RawWindow {
            imu: vec![0.0; 12],
            displacement_m: [0.0; 3],
            gravity_end: None,
        };
        let short = RawWindow {
            imu: vec![0.0; 11],
            displacement_m: [0.0; 3],
            gravity_end: None,
        };
        let nan = RawWindow {
            imu: vec![f32::NAN; 12],
            displacement_m: [0.0; 3],
            gravity_end: None,
        };
        assert!(
            TrainingData::from_raw(
                2,
                2.0,
                1.0,
                vec![short],
                vec![good.clone()],
                vec![],
                String::new()
            )
            .is_err()
        );
        assert!(
            TrainingData::from_raw(
                2,
                2.0,
                1.0,
                vec![good.clone()],
                vec![nan],
                vec![],
                String::new()
            )
            .is_err()
        );
        assert!(
            TrainingData::from_raw(2, 2.0, 1.0, vec![good], vec![], vec![], String::new()).is_err()
        );
    }
}
