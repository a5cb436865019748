//! Panel settings: what the user chose (sequence, models, degradations, speed), persisted as
//! JSON between launches.

use super::AppError;
use crate::data::OpenOptions;
use crate::degrade::{Degradation, DegradationSpec, DegradeConfig, PAPER_SEVERITY, SeverityMode};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// One degradation's controls.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DegradationToggle {
    /// The type.
    pub kind: Degradation,
    /// On or off.
    pub enabled: bool,
    /// Per-pair probability.
    pub probability: f64,
    /// Severity 1-5.
    pub severity: u8,
}

/// Everything the panel remembers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PanelSettings {
    /// Sequence (path or synthetic spec).
    pub sequence: String,
    /// How the sequence is opened (MCAP topics, KITTI poses file).
    #[serde(skip_serializing_if = "OpenOptions::is_default")]
    pub open: OpenOptions,
    /// Models, run side by side.
    pub models: Vec<PathBuf>,
    /// Every degradation type with its controls.
    pub degradations: Vec<DegradationToggle>,
    /// Playback rate in frame pairs per second (0: as fast as the models run).
    pub speed_fps: f32,
    /// Seed of degradations and hard-mask noise.
    pub seed: u64,
    /// Where the models run.
    pub device: crate::device::DeviceSpec,
}

impl Default for PanelSettings {
    fn default() -> Self {
        Self {
            // The embedded default: the main job's held-out drive and models.
            sequence: crate::shipped::demo_sequence(crate::shipped::DEMO_FRAMES),
            open: OpenOptions::default(),
            models: crate::shipped::demo_models(),
            degradations: Degradation::ALL
                .iter()
                .map(|&kind| DegradationToggle {
                    kind,
                    enabled: false,
                    probability: 0.3,
                    severity: PAPER_SEVERITY,
                })
                .collect(),
            speed_fps: 10.0,
            seed: 0,
            device: crate::device::DeviceSpec::Cpu,
        }
    }
}

impl PanelSettings {
    /// The degradation config of the enabled toggles.
    pub fn degrade_config(&self) -> DegradeConfig {
        let mut cfg = DegradeConfig::clean(self.seed);
        cfg.specs = self
            .degradations
            .iter()
            .filter(|d| d.enabled && d.probability > 0.0)
            .map(|d| DegradationSpec {
                kind: d.kind,
                probability: d.probability.clamp(0.0, 1.0),
                severity: d.severity.clamp(1, 5),
                frames: None,
                severity_mode: SeverityMode::Static,
            })
            .collect();
        cfg
    }

    /// Where settings live: `$SELECTFUSION_PANEL_SETTINGS`, else
    /// `$XDG_CONFIG_HOME/selectfusion/panel.json`, else `~/.config/selectfusion/panel.json`.
    pub fn default_path() -> PathBuf {
        if let Some(p) = std::env::var_os("SELECTFUSION_PANEL_SETTINGS") {
            return p.into();
        }
        let base = std::env::var_os("XDG_CONFIG_HOME")
            .map(PathBuf::from)
            .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".config")))
            .unwrap_or_else(|| PathBuf::from("."));
        base.join("selectfusion").join("panel.json")
    }

    /// Loads settings; a missing file gives the defaults, an unreadable one an error naming
    /// the file and line.
    pub fn load(path: &Path) -> Result<Self, AppError> {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Self::default()),
            Err(source) => {
                return Err(AppError::ReadSettings {
                    path: path.to_path_buf(),
                    source,
                });
            }
        };
        let mut s: Self =
            serde_json::from_str(&text).map_err(|source| AppError::ParseSettings {
                path: path.to_path_buf(),
                source,
            })?;
        // Types added since the file was written get default controls.
        for kind in Degradation::ALL {
            if !s.degradations.iter().any(|d| d.kind == kind) {
                s.degradations.push(DegradationToggle {
                    kind,
                    enabled: false,
                    probability: 0.3,
                    severity: PAPER_SEVERITY,
                });
            }
        }
        Ok(s)
    }

    /// Saves (through a temporary file).
    pub fn save(&self, path: &Path) -> Result<(), AppError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| AppError::CreateDir {
                path: dir.to_path_buf(),
                source,
            })?;
        }
        // Settings are plain data: serialising them cannot fail.
        let text = serde_json::to_string_pretty(self).unwrap_or_default();
        crate::data::kitti::write_atomically(path, text.as_bytes()).map_err(AppError::SaveSettings)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_round_trip_and_build_the_degradation_config() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/panel.json");
        let mut s = PanelSettings::default();
        assert!(s.degrade_config().specs.is_empty());
        s.degradations[2].enabled = true;
        s.degradations[2].probability = 0.5;
        s.speed_fps = 3.0;
        s.save(&path).unwrap();
        let back = PanelSettings::load(&path).unwrap();
        assert_eq!(back, s);
        let cfg = back.degrade_config();
        assert_eq!(cfg.specs.len(), 1);
        assert_eq!(cfg.specs[0].kind, Degradation::MissingImage);
        assert_eq!(cfg.specs[0].probability, 0.5);
        std::fs::write(&path, "{\n  \"speed_fps\": \"fast\"\n}").unwrap();
        let e = PanelSettings::load(&path).unwrap_err().to_string();
        assert!(e.contains("panel.json: line 2"), "{e}");
        assert_eq!(
            PanelSettings::load(&dir.path().join("none.json")).unwrap(),
            PanelSettings::default()
        );
    }
}
