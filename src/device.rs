//! Where tensors live: `--device cpu|cuda[:N]|metal[:N]` (and `device = "..."` in recipes).
//! GPU backends are cargo features (`cuda`, `cudnn`, `metal`), off by default; asking for a
//! device the build lacks is an error naming the feature and the build command. Seeded noise
//! and degradations are drawn on the CPU whatever the device, so they are the same everywhere.

use candle_core::Device;
use serde::{Deserialize, Serialize};

/// A compute device as the command line and recipes name it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum DeviceSpec {
    /// The CPU (default).
    #[default]
    Cpu,
    /// CUDA GPU number N.
    Cuda(usize),
    /// Metal GPU number N.
    Metal(usize),
}

/// A device that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// Not one of `cpu`, `cuda[:N]`, `metal[:N]`.
    #[error("device '{0}': expected cpu, cuda, cuda:N, metal or metal:N")]
    Parse(String),
    /// The build has no backend for it.
    #[error(
        "device {device}: this build has no {feature} support; build with \
         `cargo build --release --features {feature}`{hint}"
    )]
    NotBuilt {
        /// The device asked for.
        device: DeviceSpec,
        /// The cargo feature that adds it.
        feature: &'static str,
        /// Where the toolkit comes from.
        hint: &'static str,
    },
    /// The backend is built in but the device does not open (no such GPU, no driver).
    #[error("device {device}: {source}")]
    Unavailable {
        /// The device asked for.
        device: DeviceSpec,
        /// What the backend said.
        #[source]
        source: candle_core::Error,
    },
}

impl std::str::FromStr for DeviceSpec {
    type Err = DeviceError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim().to_ascii_lowercase();
        let (kind, index) = match t.split_once(':') {
            Some((k, i)) => (
                k.to_string(),
                i.parse::<usize>()
                    .map_err(|_| DeviceError::Parse(s.to_string()))?,
            ),
            None => (t.clone(), 0),
        };
        match (kind.as_str(), t.contains(':')) {
            ("cpu", false) => Ok(Self::Cpu),
            ("cuda", _) => Ok(Self::Cuda(index)),
            ("metal", _) => Ok(Self::Metal(index)),
            _ => Err(DeviceError::Parse(s.to_string())),
        }
    }
}

impl std::fmt::Display for DeviceSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Cpu => write!(f, "cpu"),
            Self::Cuda(i) => write!(f, "cuda:{i}"),
            Self::Metal(i) => write!(f, "metal:{i}"),
        }
    }
}

impl TryFrom<String> for DeviceSpec {
    type Error = DeviceError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<DeviceSpec> for String {
    fn from(d: DeviceSpec) -> Self {
        d.to_string()
    }
}

impl DeviceSpec {
    /// Opens the device.
    pub fn open(self) -> Result<Device, DeviceError> {
        match self {
            Self::Cpu => Ok(Device::Cpu),
            Self::Cuda(i) => open_cuda(self, i),
            Self::Metal(i) => open_metal(self, i),
        }
    }
}

#[cfg(feature = "cuda")]
fn open_cuda(device: DeviceSpec, i: usize) -> Result<Device, DeviceError> {
    Device::new_cuda(i).map_err(|source| DeviceError::Unavailable { device, source })
}

#[cfg(not(feature = "cuda"))]
fn open_cuda(device: DeviceSpec, _: usize) -> Result<Device, DeviceError> {
    Err(DeviceError::NotBuilt {
        device,
        feature: "cuda",
        hint: " (scripts/build_cuda.sh installs the CUDA compiler from PyPI and does it)",
    })
}

#[cfg(feature = "metal")]
fn open_metal(device: DeviceSpec, i: usize) -> Result<Device, DeviceError> {
    Device::new_metal(i).map_err(|source| DeviceError::Unavailable { device, source })
}

#[cfg(not(feature = "metal"))]
fn open_metal(device: DeviceSpec, _: usize) -> Result<Device, DeviceError> {
    Err(DeviceError::NotBuilt {
        device,
        feature: "metal",
        hint: " (on macOS)",
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_print_back() {
        for (text, spec) in [
            ("cpu", DeviceSpec::Cpu),
            ("cuda", DeviceSpec::Cuda(0)),
            ("CUDA:1", DeviceSpec::Cuda(1)),
            ("metal:0", DeviceSpec::Metal(0)),
        ] {
            assert_eq!(text.parse::<DeviceSpec>().unwrap(), spec);
        }
        assert_eq!(DeviceSpec::Cuda(2).to_string(), "cuda:2");
        for bad in ["gpu", "cuda:x", "cpu:1", ""] {
            assert!(bad.parse::<DeviceSpec>().is_err(), "{bad}");
        }
    }

    #[cfg(not(feature = "cuda"))]
    #[test]
    fn cuda_without_the_feature_names_the_feature_and_the_build() {
        let e = DeviceSpec::Cuda(0).open().unwrap_err().to_string();
        assert!(e.contains("--features cuda") && e.contains("cuda:0"), "{e}");
    }
}
