//! Training data in memory: normalised IMU windows with their ground-truth displacement, split
//! into train / validation / test, and the normalisation that travels with the weights.
//!
//! [`TrainingData::from_raw`] takes raw windows (channel-major `6 × T`, acc then gyro), computes
//! per-channel mean/std on the **training** windows only and normalises every split with them.
//! Windows from a dataset directory come from `icd-data` (see [`crate::dataset`]).

use burn::prelude::*;
use icd_model::{IMU_CHANNELS, Normalization};

use crate::error::{Result, TrainError};

/// One raw window: `6 × T` IMU values (channel-major) and the displacement over it [m].
#[derive(Debug, Clone, PartialEq)]
pub struct RawWindow {
    pub imu: Vec<f32>,
    pub displacement_m: [f32; 3],
}

/// One normalised training example.
#[derive(Debug, Clone, PartialEq)]
pub struct Example {
    /// Normalised IMU, `6 × T` channel-major.
    pub imu: Vec<f32>,
    pub displacement_m: [f32; 3],
}

/// The three splits of normalised windows plus what the export needs to know about them.
#[derive(Debug, Clone)]
pub struct TrainingData {
    pub samples: usize,
    pub rate_hz: f64,
    pub window_s: f64,
    pub normalization: Normalization,
    pub train: Vec<Example>,
    pub validation: Vec<Example>,
    pub test: Vec<Example>,
    /// Human-readable description of where the windows came from (goes into the metadata).
    pub description: String,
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
    Ok(Normalization { mean, std })
}

impl TrainingData {
    /// Normalises raw windows with statistics of `train`.
    pub fn from_raw(
        samples: usize,
        rate_hz: f64,
        window_s: f64,
        train: Vec<RawWindow>,
        validation: Vec<RawWindow>,
        test: Vec<RawWindow>,
        description: String,
    ) -> Result<Self> {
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
            }) {
                return Err(TrainError::Dataset(format!(
                    "{split} window {i} contains a non-finite value"
                )));
            }
        }
        if validation.is_empty() {
            return Err(TrainError::Dataset(
                "no validation windows (the plateau scheduler needs them)".into(),
            ));
        }
        let normalization = compute_normalization(&train, samples)?;
        Ok(Self::with_normalization(
            samples,
            rate_hz,
            window_s,
            normalization,
            train,
            validation,
            test,
            description,
        ))
    }

    /// Normalises raw windows with given statistics.
    #[allow(clippy::too_many_arguments)]
    pub fn with_normalization(
        samples: usize,
        rate_hz: f64,
        window_s: f64,
        normalization: Normalization,
        train: Vec<RawWindow>,
        validation: Vec<RawWindow>,
        test: Vec<RawWindow>,
        description: String,
    ) -> Self {
        let norm = |ws: Vec<RawWindow>| {
            ws.into_iter()
                .map(|mut w| {
                    normalization.apply_in_place(&mut w.imu);
                    Example {
                        imu: w.imu,
                        displacement_m: w.displacement_m,
                    }
                })
                .collect()
        };
        Self {
            samples,
            rate_hz,
            window_s,
            normalization,
            train: norm(train),
            validation: norm(validation),
            test: norm(test),
            description,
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

/// Stacks the examples at `indices` into `x [B, 6, T]` and `d [B, 3]` on `device`.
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
        };
        let short = RawWindow {
            imu: vec![0.0; 11],
            displacement_m: [0.0; 3],
        };
        let nan = RawWindow {
            imu: vec![f32::NAN; 12],
            displacement_m: [0.0; 3],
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
