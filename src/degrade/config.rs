//! Degradation configuration: specs, presets, the CLI syntax and TOML/JSON files.

use super::{Degradation, DegradeError, PAPER_SEVERITY, SEVERITY_LEVELS};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// How severity varies over the frames where a degradation is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SeverityMode {
    /// The configured severity on every degraded frame.
    #[default]
    Static,
    /// Rises from 1 at the window start to the configured severity at its middle and falls
    /// back to 1 at its end (needs a frame window).
    Ramp,
    /// Uniform in 1..=severity, drawn per degraded frame.
    Random,
}

/// One degradation with its schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DegradationSpec {
    /// The type.
    pub kind: Degradation,
    /// Probability that a frame (or frame pair, for IMU types) is degraded, in [0, 1].
    pub probability: f64,
    /// Severity 1-5 (3 = the paper's setting).
    #[serde(default = "default_severity")]
    pub severity: u8,
    /// Only frames `first..=last` can be degraded.
    #[serde(default)]
    pub frames: Option<[usize; 2]>,
    /// Static or dynamic severity.
    #[serde(default)]
    pub severity_mode: SeverityMode,
}

fn default_severity() -> u8 {
    PAPER_SEVERITY
}

/// Motion blur model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum BlurModel {
    /// Blur along the image motion caused by the camera's ego-motion during the exposure
    /// (ground truth motion; depth from the frame, or a constant depth where there is none).
    #[default]
    EgoMotion,
    /// The authors' code: a box blur (15x15 at 512 px width) plus salt-and-pepper noise (0.004).
    Box,
}

/// Temporal misalignment model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum TemporalModel {
    /// A real time shift: the IMU window is resampled from shifted times.
    #[default]
    Shift,
    /// The authors' code: each IMU sample of the window zeroed with probability 0.5.
    ZeroSamples,
}

/// The whole degradation configuration (one per run; the panel edits it live).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DegradeConfig {
    /// Seed of every schedule and every random draw.
    #[serde(default)]
    pub seed: u64,
    /// Blur model.
    #[serde(default)]
    pub blur: BlurModel,
    /// Temporal misalignment model.
    #[serde(default)]
    pub temporal: TemporalModel,
    /// The degradations (at most one spec per type).
    #[serde(default, rename = "degradation")]
    pub specs: Vec<DegradationSpec>,
}

/// Named test sets: the paper's and one per type.
pub const PRESET_NAMES: [&str; 3] = ["clean", "vision", "all"];

/// A named degradation test set, at the paper's severity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub enum Preset {
    /// No degradation.
    Clean,
    /// Occlusion, blur and missing images at 10% each.
    Vision,
    /// The paper's seven types at 5% each.
    All,
    /// One type alone at 30% (the authors' per-type study).
    Single(Degradation),
}

/// Probability of each type in the `vision` preset.
const VISION_PROBABILITY: f64 = 0.1;
/// Probability of each type in the `all` preset.
const ALL_PROBABILITY: f64 = 0.05;
/// Probability of the type of a single-type preset.
const SINGLE_PROBABILITY: f64 = 0.3;

impl Preset {
    /// Name in the CLI, tables and files (`clean`, `vision`, `all`, or the type's name).
    pub fn name(self) -> &'static str {
        match self {
            Self::Clean => "clean",
            Self::Vision => "vision",
            Self::All => "all",
            Self::Single(kind) => kind.name(),
        }
    }

    /// Parses a preset name.
    pub fn from_name(name: &str) -> Result<Self, DegradeError> {
        match name {
            "clean" => Ok(Self::Clean),
            "vision" => Ok(Self::Vision),
            "all" => Ok(Self::All),
            other => Degradation::from_name(other)
                .map(Self::Single)
                .map_err(|_| DegradeError::UnknownPreset {
                    name: other.to_string(),
                    valid: format!(
                        "{}, or a degradation name: {}",
                        PRESET_NAMES.join(", "),
                        super::valid_names()
                    ),
                }),
        }
    }

    /// The degradation specs of this preset.
    pub fn specs(self) -> Vec<DegradationSpec> {
        let spec = |kind, probability| DegradationSpec {
            kind,
            probability,
            severity: PAPER_SEVERITY,
            frames: None,
            severity_mode: SeverityMode::Static,
        };
        match self {
            Self::Clean => Vec::new(),
            Self::Vision => [
                Degradation::Occlusion,
                Degradation::Blur,
                Degradation::MissingImage,
            ]
            .into_iter()
            .map(|k| spec(k, VISION_PROBABILITY))
            .collect(),
            Self::All => Degradation::PAPER
                .into_iter()
                .map(|k| spec(k, ALL_PROBABILITY))
                .collect(),
            Self::Single(kind) => vec![spec(kind, SINGLE_PROBABILITY)],
        }
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Preset {
    type Err = DegradeError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::from_name(s)
    }
}

impl From<Preset> for String {
    fn from(p: Preset) -> Self {
        p.name().to_string()
    }
}

impl TryFrom<String> for Preset {
    type Error = DegradeError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        Self::from_name(&s)
    }
}

impl DegradeConfig {
    /// No degradation.
    pub fn clean(seed: u64) -> Self {
        Self {
            seed,
            ..Self::default()
        }
    }

    /// The config of a named preset: `clean`; `vision` (occlusion, blur, missing images at 10%
    /// each); `all` (the paper's seven at 5% each); or a type name for that type alone at 30%
    /// (the authors' per-type study), all at the paper's severity.
    pub fn preset(name: &str, seed: u64) -> Result<Self, DegradeError> {
        Ok(Self::from_preset(Preset::from_name(name)?, seed))
    }

    /// The config of a preset.
    pub fn from_preset(preset: Preset, seed: u64) -> Self {
        Self {
            seed,
            specs: preset.specs(),
            ..Self::default()
        }
    }

    /// Parses the CLI syntax `name=probability[:severity][@first-last]`, comma-separated, e.g.
    /// `occlusion=0.1,imu-noise=0.05:3,blur=1@100-200`.
    pub fn parse_cli(text: &str, seed: u64) -> Result<Self, DegradeError> {
        let mut cfg = Self::clean(seed);
        for item in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let bad = |m: &str| DegradeError::Syntax {
                item: item.to_string(),
                message: m.to_string(),
            };
            let (name, rest) = item
                .split_once('=')
                .ok_or_else(|| bad("expected name=probability[:severity][@first-last]"))?;
            let kind = Degradation::from_name(name.trim())?;
            let (rest, frames) = match rest.split_once('@') {
                Some((r, w)) => {
                    let (a, b) = w
                        .split_once('-')
                        .ok_or_else(|| bad("a frame window is @first-last"))?;
                    let a: usize = a
                        .trim()
                        .parse()
                        .map_err(|_| bad("window start is not a frame index"))?;
                    let b: usize = b
                        .trim()
                        .parse()
                        .map_err(|_| bad("window end is not a frame index"))?;
                    (r, Some([a, b]))
                }
                None => (rest, None),
            };
            let (p, sev) = match rest.split_once(':') {
                Some((p, s)) => (p, Some(s)),
                None => (rest, None),
            };
            let probability: f64 = p
                .trim()
                .parse()
                .map_err(|_| bad("probability is not a number"))?;
            let severity = match sev {
                Some(s) => s
                    .trim()
                    .parse::<u8>()
                    .map_err(|_| bad("severity is not an integer 1-5"))?,
                None => PAPER_SEVERITY,
            };
            cfg.upsert(DegradationSpec {
                kind,
                probability,
                severity,
                frames,
                severity_mode: SeverityMode::Static,
            });
        }
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads a TOML (`.toml`) or JSON (`.json`) file.
    pub fn from_file(path: &Path) -> Result<Self, DegradeError> {
        let text = std::fs::read_to_string(path).map_err(|e| DegradeError::File {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let cfg: Self = if path.extension().is_some_and(|e| e == "json") {
            serde_json::from_str(&text).map_err(|e| DegradeError::File {
                path: path.to_path_buf(),
                message: format!("line {}: {e}", e.line()),
            })?
        } else {
            toml::from_str(&text).map_err(|e| DegradeError::File {
                path: path.to_path_buf(),
                message: e.to_string(),
            })?
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Adds a spec or replaces the one of the same type.
    pub fn upsert(&mut self, spec: DegradationSpec) {
        match self.specs.iter_mut().find(|s| s.kind == spec.kind) {
            Some(s) => *s = spec,
            None => self.specs.push(spec),
        }
    }

    /// Removes a type.
    pub fn remove(&mut self, kind: Degradation) {
        self.specs.retain(|s| s.kind != kind);
    }

    /// The spec of a type, when configured.
    pub fn spec(&self, kind: Degradation) -> Option<&DegradationSpec> {
        self.specs.iter().find(|s| s.kind == kind)
    }

    /// Checks ranges: probability in [0, 1], severity 1-5, windows ordered, one spec per type.
    pub fn validate(&self) -> Result<(), DegradeError> {
        for (i, s) in self.specs.iter().enumerate() {
            let out = |m: String| DegradeError::OutOfRange {
                kind: s.kind.name(),
                message: m,
            };
            if !(0.0..=1.0).contains(&s.probability) || !s.probability.is_finite() {
                return Err(out(format!(
                    "probability {} is outside [0, 1]",
                    s.probability
                )));
            }
            if !SEVERITY_LEVELS.contains(&s.severity) {
                return Err(out(format!("severity {} is outside 1-5", s.severity)));
            }
            if let Some([a, b]) = s.frames
                && a > b
            {
                return Err(out(format!("frame window {a}-{b} ends before it starts")));
            }
            if s.severity_mode == SeverityMode::Ramp && s.frames.is_none() {
                return Err(out("a ramp severity needs a frame window".into()));
            }
            if self.specs[..i].iter().any(|o| o.kind == s.kind) {
                return Err(out("configured twice".into()));
            }
        }
        Ok(())
    }
}
