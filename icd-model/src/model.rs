//! The ICD-Net network: [`IcdNetConfig`] (hyperparameters) and [`IcdNet`] (the Burn module).
//!
//! Architecture (paper §III-A "Network Structure"):
//!
//! ```text
//! x [B, 6, T]  (normalised; channels acc x,y,z then gyro x,y,z)
//!  ├─ Conv1D_f(acc)  kernel 2, stride 2, C=7 ─┐ LeakyReLU → dropout → flatten   (2·C·T/2 = C·T)
//!  ├─ Conv1D_ω(gyro) kernel 2, stride 2, C=7 ─┘
//!  └─ raw window, flattened                                                      (6·T)
//! concat [B, (C+6)·T] → FC1 → LayerNorm → LeakyReLU → FC2 → h   (FC1 stored as two row blocks)
//! h → velocity head → v [B, T/2, 3];  d = Σ_i v_i·Δt,  Δt = window_s / (T/2)      (paper eq. 6)
//! h → log-variance head → clamp([log σ²_min, log σ²_max]) → log σ² [B, 3]
//! ```
//!
//! The paper gives no hidden sizes, dropout rate or clamp range; the defaults below are the
//! sizes of the project's first measured model (FC1 = 256, FC2 = 128, dropout 0.1,
//! LeakyReLU slope 0.01: 3,555,649 parameters at T = 1000), so the speed figures compare.
//!
//! # The `body` formulation (this project's, not the paper's)
//!
//! [`Formulation::Body`] adds three input channels, the gravity direction in the body frame at
//! each sample (`x [B, 9, T]`, made by [`crate::body`]), and predicts the displacement in the
//! body frame at the window's end. Where the gravity channels enter is [`GravityInput`]: into
//! both conv branches (`[2, 12, C]` conv weight, each branch seeing its 3 channels and the 3
//! gravity channels), into FC1's raw rows (`[9·T, fc1]`), or both (the default,
//! 4,323,733 parameters at T = 1000). Everything else, heads and loss included, is the paper's;
//! the `paper` network is built, initialised and run exactly as before (same weights for the
//! same seed).
//!
//! # Why the convolutions are matrix products
//!
//! A kernel-2 / stride-2 convolution sees disjoint sample pairs, so it is exactly a reshape
//! `[B, 3, T] → [B, T/2, 3·2]` followed by a `[6, C]` matrix product (plus bias). Both branches
//! are done in one batched product with a weight of shape `[2, 6, C]` (branch, input·tap,
//! output). The result is the same function as two `Conv1d(3, C, 2, stride 2)` layers; only the
//! order in which the conv features are flattened into FC1 differs from PyTorch's
//! channel-major flatten (here step-major: `[branch, step, channel]`), which is a fixed
//! permutation of FC1's input rows and changes nothing the network can represent.
//!
//! # Determinism
//!
//! All weights are drawn on the host from a seeded ChaCha8 stream ([`IcdNetConfig::init`]) and
//! dropout masks come from a caller-owned ChaCha8 stream ([`IcdNet::forward_train`]). Burn's
//! backend RNG (a process-global generator on flex) is never used, so two trainings with the same
//! seed give bit-identical weights even when other code in the process draws random numbers.
//! Parameter ids are numbered in construction order ([`IcdNetConfig::init`]) instead of Burn's
//! random `ParamId::new()`: the ids are written into every weights file, so random ones made two
//! identical trainings' exported files differ in 104 header bytes.

use burn::module::{Param, ParamId};
use burn::nn::{LayerNorm, LayerNormConfig, Linear};
use burn::prelude::*;
use burn::tensor::activation::leaky_relu;
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{ModelError, Result};

/// Number of IMU channels: accelerometer x, y, z then gyroscope x, y, z.
pub const IMU_CHANNELS: usize = 6;

/// What the network is asked to predict, from what: the paper's world-frame displacement, or
/// the body-frame displacement with the gravity direction as input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Formulation {
    /// The paper's: the raw body-frame IMU window in (6 channels), the displacement in the
    /// world frame of the training data out. Exports written before the field existed are this.
    #[default]
    Paper,
    /// Body-frame IMU plus the gravity direction in the body frame at each sample in
    /// (9 channels, see [`crate::body`]), the displacement in the body frame at the window's
    /// end, `R_endᵀ(p_end − p_start)`, out; the velocity head predicts in that frame too.
    Body,
}

impl Formulation {
    pub fn name(self) -> &'static str {
        match self {
            Formulation::Paper => "paper",
            Formulation::Body => "body",
        }
    }

    /// Input channels of one window: 6 (acc, gyro) or 9 (acc, gyro, gravity direction).
    pub fn input_channels(self) -> usize {
        match self {
            Formulation::Paper => IMU_CHANNELS,
            Formulation::Body => IMU_CHANNELS + GRAVITY_CHANNELS,
        }
    }
}

/// How the three gravity-direction channels of the `body` formulation enter the network
/// (ignored by `paper`). Measured in the workspace README ("How gravity enters", one seed,
/// quick schedule, EuRoC MH_01 → V1_01): `conv_and_raw` (the default) had the lowest calibrated
/// validation NLL; its training step costs 1.16–1.57× `paper`'s in short loaded benchmarks
/// (BENCHMARKS.md), 1.10–1.22× over whole trainings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GravityInput {
    /// Into both convolution branches as three more input channels (each branch sees its own
    /// three channels and the gravity direction, kernel 2 / stride 2: `Conv1D(6 → C)`), so the
    /// first layer can form `f + g·ĝ`, the body-frame kinematic acceleration. FC1 keeps the
    /// paper's size (its inputs are the conv features and the 6-channel raw window).
    Conv,
    /// Appended to the raw window that FC1 sees (`9·T` instead of `6·T` rows of FC1); the
    /// convolutions stay the paper's.
    Raw,
    /// Both of the above (default).
    #[default]
    ConvAndRaw,
}

impl GravityInput {
    pub fn in_conv(self) -> bool {
        matches!(self, GravityInput::Conv | GravityInput::ConvAndRaw)
    }
    pub fn in_raw(self) -> bool {
        matches!(self, GravityInput::Raw | GravityInput::ConvAndRaw)
    }
}

/// Number of gravity-direction channels of the `body` formulation (x, y, z of a unit vector).
pub const GRAVITY_CHANNELS: usize = 3;

fn default_window_s() -> f64 {
    1.0
}
fn default_conv_channels() -> usize {
    7
}
fn default_fc1() -> usize {
    256
}
fn default_fc2() -> usize {
    128
}
fn default_dropout() -> f64 {
    0.1
}
fn default_leaky_slope() -> f64 {
    0.01
}
fn default_log_var_min() -> f64 {
    -12.0
}
fn default_log_var_max() -> f64 {
    6.0
}

/// Hyperparameters of ICD-Net. Saved in every run directory and export (metadata JSON), so the
/// exact network can be rebuilt for inference. Fields missing from a JSON file take their
/// defaults, so exports written before `formulation` existed load as the paper's network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IcdNetConfig {
    /// Samples per window `T` (IMU rate × window length; 1000 for UZH-FPV's 1 kHz Davis IMU).
    /// Must be even: the stride-2 convolutions and the velocity head work on `T/2` steps.
    pub samples: usize,
    /// Window length in seconds (1 s in the paper). Sets the integration step
    /// `Δt = window_s / (T/2)` of the velocity head (paper eq. 6: Δt = 0.002 s at T = 1000).
    #[serde(default = "default_window_s")]
    pub window_s: f64,
    /// Output channels of each convolution branch (paper: 7).
    #[serde(default = "default_conv_channels")]
    pub conv_channels: usize,
    /// Width of FC1 (not given in the paper; 256 as in the measured proof model).
    #[serde(default = "default_fc1")]
    pub fc1: usize,
    /// Width of FC2, i.e. of `h` (not given in the paper; 128 as in the proof model).
    #[serde(default = "default_fc2")]
    pub fc2: usize,
    /// Dropout probability after the convolutions (paper: "dropout", rate not given; 0.1).
    #[serde(default = "default_dropout")]
    pub dropout: f64,
    /// Negative slope of every LeakyReLU (PyTorch's default 0.01).
    #[serde(default = "default_leaky_slope")]
    pub leaky_slope: f64,
    /// Lower clamp of the log-variance head, `log σ²_min` [log m²]. Default −12 ⇒ σ ≥ 2.5 mm,
    /// below any error a 1-s IMU window can reach, so the clamp only guards `exp`/`1/σ²`
    /// against underflow and does not cap the network's confidence in practice.
    #[serde(default = "default_log_var_min")]
    pub log_var_min: f64,
    /// Upper clamp of the log-variance head, `log σ²_max` [log m²]. Default 6 ⇒ σ ≤ 20 m,
    /// far above the displacement of a 1-s drone window (racing drones reach ~20 m/s).
    #[serde(default = "default_log_var_max")]
    pub log_var_max: f64,
    /// `paper` (default) or `body` ([`Formulation`]).
    #[serde(default)]
    pub formulation: Formulation,
    /// Where the gravity channels of the `body` formulation enter ([`GravityInput`]; default
    /// `conv_and_raw`). Ignored by `paper`.
    #[serde(default)]
    pub gravity_input: GravityInput,
}

impl IcdNetConfig {
    /// The paper's network for windows of `samples` IMU samples, every other field at its
    /// documented default.
    pub fn new(samples: usize) -> Self {
        Self {
            samples,
            window_s: default_window_s(),
            conv_channels: default_conv_channels(),
            fc1: default_fc1(),
            fc2: default_fc2(),
            dropout: default_dropout(),
            leaky_slope: default_leaky_slope(),
            log_var_min: default_log_var_min(),
            log_var_max: default_log_var_max(),
            formulation: Formulation::Paper,
            gravity_input: GravityInput::ConvAndRaw,
        }
    }

    pub fn with_window_s(self, window_s: f64) -> Self {
        Self { window_s, ..self }
    }
    pub fn with_conv_channels(self, conv_channels: usize) -> Self {
        Self {
            conv_channels,
            ..self
        }
    }
    pub fn with_fc1(self, fc1: usize) -> Self {
        Self { fc1, ..self }
    }
    pub fn with_fc2(self, fc2: usize) -> Self {
        Self { fc2, ..self }
    }
    pub fn with_dropout(self, dropout: f64) -> Self {
        Self { dropout, ..self }
    }
    pub fn with_leaky_slope(self, leaky_slope: f64) -> Self {
        Self {
            leaky_slope,
            ..self
        }
    }
    pub fn with_log_var_min(self, log_var_min: f64) -> Self {
        Self {
            log_var_min,
            ..self
        }
    }
    pub fn with_log_var_max(self, log_var_max: f64) -> Self {
        Self {
            log_var_max,
            ..self
        }
    }
    pub fn with_formulation(self, formulation: Formulation) -> Self {
        Self {
            formulation,
            ..self
        }
    }
    pub fn with_gravity_input(self, gravity_input: GravityInput) -> Self {
        Self {
            gravity_input,
            ..self
        }
    }

    /// Input channels of one window (6 for `paper`, 9 for `body`).
    pub fn input_channels(&self) -> usize {
        self.formulation.input_channels()
    }

    /// Whether the gravity channels enter the convolutions (`body` with `conv`/`conv_and_raw`).
    pub fn gravity_in_conv(&self) -> bool {
        self.formulation == Formulation::Body && self.gravity_input.in_conv()
    }

    /// Whether the gravity channels enter FC1's raw-window rows (`body` with `raw`/`conv_and_raw`).
    pub fn gravity_in_raw(&self) -> bool {
        self.formulation == Formulation::Body && self.gravity_input.in_raw()
    }

    /// Inputs of one convolution output: 3 channels × 2 taps, plus the 3 gravity channels ×
    /// 2 taps when gravity enters the convolutions.
    pub fn conv_inputs(&self) -> usize {
        if self.gravity_in_conv() { 12 } else { 6 }
    }

    /// Channels of the raw window FC1 sees (6, or 9 with gravity in the raw rows).
    pub fn raw_channels(&self) -> usize {
        if self.gravity_in_raw() {
            IMU_CHANNELS + GRAVITY_CHANNELS
        } else {
            IMU_CHANNELS
        }
    }

    /// Steps of the velocity head, `T/2`.
    pub fn steps(&self) -> usize {
        self.samples / 2
    }

    /// Integration step of the velocity head, `Δt = window_s / (T/2)` seconds.
    pub fn dt(&self) -> f64 {
        self.window_s / self.steps() as f64
    }

    /// Length of FC1's input: conv features `2·C·T/2` plus the raw window
    /// (`6·T`, or `9·T` with gravity in the raw rows).
    pub fn fc1_input(&self) -> usize {
        2 * self.conv_channels * self.steps() + self.raw_channels() * self.samples
    }

    /// Checks that the configuration describes a network that can be built.
    pub fn validate(&self) -> Result<()> {
        let bad = |msg: String| Err(ModelError::InvalidConfig(msg));
        if self.samples < 4 || !self.samples.is_multiple_of(2) {
            return bad(format!(
                "samples per window T = {} must be even and at least 4 (stride-2 convolutions and T/2 velocities)",
                self.samples
            ));
        }
        if !(self.window_s.is_finite() && self.window_s > 0.0) {
            return bad(format!(
                "window_s = {} must be a positive number of seconds",
                self.window_s
            ));
        }
        if self.conv_channels == 0 || self.fc1 == 0 || self.fc2 == 0 {
            return bad("conv_channels, fc1 and fc2 must be positive".into());
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad(format!("dropout = {} must be in [0, 1)", self.dropout));
        }
        if !(self.log_var_min.is_finite()
            && self.log_var_max.is_finite()
            && self.log_var_min < self.log_var_max)
        {
            return bad(format!(
                "log-variance clamp [{}, {}] must be finite with min < max",
                self.log_var_min, self.log_var_max
            ));
        }
        Ok(())
    }

    /// Builds the network on `device` with weights drawn from `seed`.
    ///
    /// Initialisation follows PyTorch's defaults for `Conv1d`/`Linear` (weights and biases
    /// uniform in `±1/√fan_in`), LayerNorm starts at γ = 1, β = 0.
    pub fn init(&self, device: &Device, seed: u64) -> Result<IcdNet> {
        self.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let c = self.conv_channels;
        // Conv weight [branch, in·tap, out]; fan_in = 3 channels × 2 taps (plus 3 gravity
        // channels × 2 taps in the body formulation's `conv` gravity input).
        let conv_in = self.conv_inputs();
        let conv_bound = 1.0 / (conv_in as f64).sqrt();
        let conv_weight = uniform_param(&mut rng, [2, conv_in, c], conv_bound, device);
        let conv_bias = uniform_param(&mut rng, [2, 1, c], conv_bound, device);
        // FC1 acts on [conv features; raw window] and is stored as its two blocks of rows (see
        // `IcdNet::fc1_conv`); both use the bound of the whole layer, fan_in = fc1_input().
        let fc1_bound = 1.0 / (self.fc1_input() as f64).sqrt();
        let conv_len = 2 * c * self.steps();
        let fc1_conv = Linear {
            weight: uniform_param(&mut rng, [conv_len, self.fc1], fc1_bound, device),
            bias: Some(uniform_param(&mut rng, [self.fc1], fc1_bound, device)),
        };
        let fc1_raw = Linear {
            weight: uniform_param(
                &mut rng,
                [self.raw_channels() * self.samples, self.fc1],
                fc1_bound,
                device,
            ),
            bias: None,
        };
        let norm = LayerNormConfig::new(self.fc1).init(device);
        let fc2 = linear(&mut rng, self.fc1, self.fc2, device);
        let velocity_head = linear(&mut rng, self.fc2, 3 * self.steps(), device);
        let log_var_head = linear(&mut rng, self.fc2, 3, device);
        Ok(IcdNet {
            conv_weight,
            conv_bias,
            fc1_conv,
            fc1_raw,
            norm,
            fc2,
            velocity_head,
            log_var_head,
            samples: self.samples,
            conv_channels: c,
            input_channels: self.input_channels(),
            gravity_in_conv: self.gravity_in_conv(),
            gravity_in_raw: self.gravity_in_raw(),
            dt: self.dt(),
            dropout: self.dropout,
            leaky_slope: self.leaky_slope,
            log_var_min: self.log_var_min,
            log_var_max: self.log_var_max,
        }
        .with_sequential_param_ids())
    }
}

fn uniform_values(rng: &mut ChaCha8Rng, n: usize, bound: f64) -> Vec<f32> {
    (0..n)
        .map(|_| ((rng.random::<f64>() * 2.0 - 1.0) * bound) as f32)
        .collect()
}

fn uniform_param<const D: usize>(
    rng: &mut ChaCha8Rng,
    shape: [usize; D],
    bound: f64,
    device: &Device,
) -> Param<Tensor<D>> {
    let n = shape.iter().product();
    let data = TensorData::new(uniform_values(rng, n, bound), shape);
    Param::from_tensor(Tensor::from_data(data, device))
}

/// A `Linear` in Burn's row layout (`weight [d_in, d_out]`), PyTorch-style initialisation.
fn linear(rng: &mut ChaCha8Rng, d_in: usize, d_out: usize, device: &Device) -> Linear {
    let bound = 1.0 / (d_in as f64).sqrt();
    Linear {
        weight: uniform_param(rng, [d_in, d_out], bound, device),
        bias: Some(uniform_param(rng, [d_out], bound, device)),
    }
}

/// What the network predicts for a batch of windows.
#[derive(Debug, Clone)]
pub struct IcdNetOutput {
    /// Per-step velocities `[B, T/2, 3]` \[m/s\] (the paper's `v_pred`).
    pub velocities: Tensor<3>,
    /// Window displacement `[B, 3]` \[m\], `Σ v_i·Δt` (paper eq. 6).
    pub displacement: Tensor<2>,
    /// Clamped log-variance of the displacement `[B, 3]` [log m²].
    pub log_var: Tensor<2>,
}

/// ICD-Net (see the module docs for the architecture).
#[derive(Module, Debug)]
pub struct IcdNet {
    /// Both convolution branches as one weight `[2 (acc, gyro), 6 (3 channels × 2 taps), C]`;
    /// `[2, 12, C]` when the body formulation's gravity enters the convolutions (rows 6..12:
    /// the 3 gravity channels × 2 taps, the same order as rows 0..6).
    pub conv_weight: Param<Tensor<3>>,
    /// Convolution biases `[2, 1, C]`.
    pub conv_bias: Param<Tensor<3>>,
    /// FC1 rows acting on the flattened conv features `[2·C·T/2, fc1]`, with FC1's bias.
    /// FC1 on the concatenation `[conv; raw]` is `conv·W_conv + raw·W_raw + b`; keeping the two
    /// blocks apart skips the concatenation and, in backward, the gradient with respect to the
    /// raw window (which needs none): about half of FC1's input-gradient product.
    pub fc1_conv: Linear,
    /// FC1 rows acting on the raw window `[6·T, fc1]` (no bias of its own); `[9·T, fc1]` when
    /// the body formulation's gravity enters the raw rows.
    pub fc1_raw: Linear,
    pub norm: LayerNorm,
    pub fc2: Linear,
    pub velocity_head: Linear,
    pub log_var_head: Linear,
    samples: usize,
    conv_channels: usize,
    input_channels: usize,
    gravity_in_conv: bool,
    gravity_in_raw: bool,
    dt: f64,
    dropout: f64,
    leaky_slope: f64,
    log_var_min: f64,
    log_var_max: f64,
}

impl IcdNet {
    /// Replaces every parameter's id by its position in declaration order (1, 2, …), so that the
    /// same configuration and seed give byte-identical weights files (see the module docs).
    fn with_sequential_param_ids(mut self) -> Self {
        let mut next = 0u64;
        let mut id = || {
            next += 1;
            ParamId::from(next)
        };
        self.conv_weight.id = id();
        self.conv_bias.id = id();
        for linear in [&mut self.fc1_conv, &mut self.fc1_raw] {
            linear.weight.id = id();
            if let Some(bias) = linear.bias.as_mut() {
                bias.id = id();
            }
        }
        self.norm.gamma.id = id();
        if let Some(beta) = self.norm.beta.as_mut() {
            beta.id = id();
        }
        for linear in [
            &mut self.fc2,
            &mut self.velocity_head,
            &mut self.log_var_head,
        ] {
            linear.weight.id = id();
            if let Some(bias) = linear.bias.as_mut() {
                bias.id = id();
            }
        }
        self
    }

    /// Samples per window `T` this network was built for.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Channels of one input window (6 paper, 9 body).
    pub fn input_channels(&self) -> usize {
        self.input_channels
    }

    /// Whether the gravity channels enter the convolutions / FC1's raw rows.
    pub fn gravity_in_conv(&self) -> bool {
        self.gravity_in_conv
    }
    pub fn gravity_in_raw(&self) -> bool {
        self.gravity_in_raw
    }

    /// Integration step `Δt` of the velocity head \[s\].
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Negative slope of the LeakyReLUs.
    pub fn leaky_slope(&self) -> f64 {
        self.leaky_slope
    }

    /// Clamp range `[log σ²_min, log σ²_max]` of the log-variance head [log m²].
    pub fn log_var_range(&self) -> (f64, f64) {
        (self.log_var_min, self.log_var_max)
    }

    /// Forward pass without dropout (evaluation and inference).
    ///
    /// # Shapes
    /// - `x`: `[B, 6, T]`, normalised IMU window (acc xyz, gyro xyz); `[B, 9, T]` for the body
    ///   formulation (then gravity direction xyz, see [`crate::body`])
    /// - output: see [`IcdNetOutput`]
    pub fn forward(&self, x: Tensor<3>) -> IcdNetOutput {
        self.forward_inner(x, None)
    }

    /// Forward pass with dropout on the convolution features, the mask drawn from `rng`
    /// (inverted dropout: kept features are scaled by `1/(1−p)`, as `torch.nn.Dropout`).
    pub fn forward_train(&self, x: Tensor<3>, rng: &mut ChaCha8Rng) -> IcdNetOutput {
        if self.dropout <= 0.0 {
            return self.forward_inner(x, None);
        }
        let [b, _, t] = x.dims();
        let shape = [b, 2, t / 2, self.conv_channels];
        let mask = dropout_mask(rng, shape.iter().product(), self.dropout);
        let mask = Tensor::<4>::from_data(TensorData::new(mask, shape), &x.device());
        self.forward_inner(x, Some(mask))
    }

    /// The training forward written as the plain composition of Burn ops (per-window batched
    /// conv product, broadcast bias add, `leaky_relu`, dropout multiply), the mask drawn from
    /// `rng` exactly as [`forward_train`](Self::forward_train) draws it. Same function and same
    /// gradients as `forward_train` up to f32 rounding; kept as the reference that the fused
    /// version is tested (`tests/model.rs`) and benchmarked (`icd-train bench`) against.
    pub fn forward_train_unfused(&self, x: Tensor<3>, rng: &mut ChaCha8Rng) -> IcdNetOutput {
        let [b, _, t] = x.dims();
        let (steps, c) = (t / 2, self.conv_channels);
        let pairs = self.conv_pairs(&x);
        let conv = pairs.matmul(self.conv_weight.val().unsqueeze_dim::<4>(0))
            + self.conv_bias.val().unsqueeze_dim::<4>(0);
        let mut conv = leaky_relu(conv, self.leaky_slope);
        if self.dropout > 0.0 {
            let shape = [b, 2, steps, c];
            let mask = dropout_mask(rng, shape.iter().product(), self.dropout);
            conv = conv * Tensor::<4>::from_data(TensorData::new(mask, shape), &x.device());
        }
        let z = self.fc1_conv.forward(conv.reshape([b, 2 * steps * c]))
            + self.fc1_raw.forward(self.raw_rows(x));
        self.heads(z, b, steps)
    }

    /// The convolutions' inputs: `[B, 2, T/2, 6]` pairs `x[b, 3·br + i, 2·s + k] →
    /// pairs[b, br, s, 2·i + k]`; with gravity in the convolutions, both branches get the
    /// gravity pairs appended (`[B, 2, T/2, 12]`).
    fn conv_pairs(&self, x: &Tensor<3>) -> Tensor<4> {
        let [b, _, t] = x.dims();
        let steps = t / 2;
        let imu = if self.input_channels == IMU_CHANNELS {
            x.clone()
        } else {
            x.clone().narrow(1, 0, IMU_CHANNELS)
        };
        let pairs = imu
            .reshape([b, 2, 3, steps, 2])
            .permute([0, 1, 3, 2, 4])
            .reshape([b, 2, steps, 6]); // [B, 2, T/2, 6]
        if !self.gravity_in_conv {
            return pairs;
        }
        let g = x
            .clone()
            .narrow(1, IMU_CHANNELS, GRAVITY_CHANNELS)
            .reshape([b, 1, 3, steps, 2])
            .permute([0, 1, 3, 2, 4])
            .reshape([b, 1, steps, 6])
            .repeat_dim(1, 2); // [B, 2, T/2, 6]
        Tensor::cat(vec![pairs, g], 3) // [B, 2, T/2, 12]
    }

    /// The raw window FC1's raw rows see: `[B, 6·T]`, or `[B, 9·T]` with gravity in the raw
    /// rows (channel-major, as the input).
    fn raw_rows(&self, x: Tensor<3>) -> Tensor<2> {
        let [b, _, t] = x.dims();
        if self.input_channels == IMU_CHANNELS || self.gravity_in_raw {
            x.reshape([b, self.input_channels * t])
        } else {
            x.narrow(1, 0, IMU_CHANNELS).reshape([b, IMU_CHANNELS * t])
        }
    }

    fn forward_inner(&self, x: Tensor<3>, mask: Option<Tensor<4>>) -> IcdNetOutput {
        let [b, channels, t] = x.dims();
        debug_assert_eq!(channels, self.input_channels);
        debug_assert_eq!(t, self.samples);
        let steps = t / 2;
        let c = self.conv_channels;

        // Stride-2 kernel-2 conv as a matmul over the sample pairs (`conv_pairs`).
        // (One [B·T/2, 7] × [7, C] product per branch with the bias as a 7th input measured no
        // faster here, `icd-train bench`, so the per-window form stays.)
        let pairs = self.conv_pairs(&x);
        let conv = pairs.matmul(self.conv_weight.val().unsqueeze_dim::<4>(0)) // [B, 2, T/2, C]
            + self.conv_bias.val().unsqueeze_dim::<4>(0);
        let conv = conv.reshape([b, 2 * steps * c]); // FC1's [branch, step, channel] order
        let conv = match mask {
            None => leaky_relu(conv, self.leaky_slope),
            // Training: LeakyReLU and dropout are both a per-element factor (1 or slope, times
            // 0 or 1/(1−p)) that is constant almost everywhere, so `conv · factor` with the
            // factor computed off the graph has exactly their value and their gradient, in one
            // tracked product instead of four ops (scale, select, select-backward, mask).
            Some(mask) => {
                let values = conv.clone().inner();
                let ones = values.ones_like();
                let slope = ones.mask_fill(values.lower_elem(0.0), self.leaky_slope);
                let factor = slope * mask.inner().reshape([b, 2 * steps * c]);
                conv * Tensor::from_inner(factor)
            }
        };
        // FC1([conv; raw]) as two products (see `fc1_conv`).
        let z = self.fc1_conv.forward(conv) + self.fc1_raw.forward(self.raw_rows(x)); // [B, fc1]
        self.heads(z, b, steps)
    }

    /// LayerNorm → LeakyReLU → FC2 → velocity and log-variance heads, from FC1's output `z`.
    fn heads(&self, z: Tensor<2>, b: usize, steps: usize) -> IcdNetOutput {
        let z = leaky_relu(self.norm.forward(z), self.leaky_slope);
        let h = self.fc2.forward(z); // [B, fc2]

        let velocities = self.velocity_head.forward(h.clone()).reshape([b, steps, 3]); // [B, T/2, 3]
        let displacement = velocities
            .clone()
            .sum_dim(1)
            .reshape([b, 3])
            .mul_scalar(self.dt); // [B, 3]
        let log_var = self
            .log_var_head
            .forward(h)
            .clamp(self.log_var_min, self.log_var_max); // [B, 3]
        IcdNetOutput {
            velocities,
            displacement,
            log_var,
        }
    }
}

/// Inverted-dropout mask: each entry is 0 with probability `p`, else `1/(1−p)`.
///
/// Sixteen random bits per entry (four entries per `u64` draw) keep mask generation cheap
/// (≈ 450 k entries per batch of 64 at T = 1000); `p` is resolved to 1/65536.
pub fn dropout_mask(rng: &mut ChaCha8Rng, n: usize, p: f64) -> Vec<f32> {
    let threshold = (p * 65536.0).round() as u32; // drop when the 16-bit draw < threshold
    let keep = (1.0 / (1.0 - p)) as f32;
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let mut bits = rng.next_u64();
        for _ in 0..4 {
            if out.len() == n {
                break;
            }
            let draw = (bits & 0xFFFF) as u32;
            bits >>= 16;
            out.push(if draw < threshold { 0.0 } else { keep });
        }
    }
    out
}
