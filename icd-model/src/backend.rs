//! Run-time choice among the Burn CPU backends compiled into this build.
//!
//! Cargo features decide what is compiled (`flex`, the default, and `ndarray`); [`BackendKind`]
//! picks one of those at run time (`--backend flex|ndarray`). `flex` is the default because it
//! benchmarks faster here (`icd-train bench` measures both; BENCHMARKS.md).

use std::fmt;
use std::str::FromStr;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::error::{ModelError, Result};

/// A Burn CPU backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BackendKind {
    /// burn-flex: pure-Rust CPU backend (gemm matmuls).
    Flex,
    /// burn-ndarray (deprecated upstream in Burn 0.22, kept because the project names it).
    Ndarray,
}

impl BackendKind {
    pub const ALL: [BackendKind; 2] = [BackendKind::Flex, BackendKind::Ndarray];

    /// Name used on command lines and in metadata.
    pub fn name(self) -> &'static str {
        match self {
            BackendKind::Flex => "flex",
            BackendKind::Ndarray => "ndarray",
        }
    }

    /// Whether this backend was compiled into the build (cargo feature of the same name).
    pub fn is_compiled(self) -> bool {
        match self {
            BackendKind::Flex => cfg!(feature = "flex"),
            BackendKind::Ndarray => cfg!(feature = "ndarray"),
        }
    }

    /// The backends compiled into this build, default first.
    pub fn compiled() -> Vec<BackendKind> {
        Self::ALL.into_iter().filter(|b| b.is_compiled()).collect()
    }

    /// The default backend: flex when compiled (faster, see module docs), else ndarray.
    pub fn default_compiled() -> Result<BackendKind> {
        Self::compiled()
            .first()
            .copied()
            .ok_or_else(|| ModelError::Backend {
                name: "any".into(),
                reason: "this build has no backend; enable the `flex` or `ndarray` cargo feature"
                    .into(),
            })
    }

    /// The plain (non-autodiff) device of this backend; call `.autodiff()` on it to train.
    pub fn device(self) -> Result<Device> {
        match self {
            #[cfg(feature = "flex")]
            BackendKind::Flex => Ok(Device::flex()),
            #[cfg(feature = "ndarray")]
            #[allow(deprecated)]
            // burn-ndarray is deprecated upstream; the project asks for it
            BackendKind::Ndarray => Ok(Device::ndarray()),
            #[allow(unreachable_patterns)]
            other => Err(ModelError::Backend {
                name: other.name().into(),
                reason: format!(
                    "not compiled into this build (rebuild with `--features {}`)",
                    other.name()
                ),
            }),
        }
    }
}

impl fmt::Display for BackendKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for BackendKind {
    type Err = ModelError;

    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "flex" => Ok(BackendKind::Flex),
            "ndarray" => Ok(BackendKind::Ndarray),
            _ => Err(ModelError::Backend {
                name: s.into(),
                reason: "unknown backend; choose `flex` or `ndarray`".into(),
            }),
        }
    }
}
