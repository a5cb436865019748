//! The shipped models in `assets/models` and the held-out sequences they are tested on: the one
//! place the CLI (`demo`, `study`), the panel and the tests take them from.

use crate::model::Task;
use std::path::{Path, PathBuf};

/// Folder of the shipped models, relative to the project root.
pub const MODELS_DIR: &str = "assets/models";

/// The main job's held-out drive (town seed 101, never seen in training), `frames` long.
pub fn demo_sequence(frames: usize) -> String {
    format!("synthetic:driving?seed=101&frames={frames}&width=192&height=64&lidar=0")
}

/// Frames of the main job's drive.
pub const DEMO_FRAMES: usize = 800;

/// The main job's models, in table order: vision-only, then direct, soft and hard fusion.
pub const DEMO_MODELS: [&str; 4] = ["vio-vision", "vio-direct", "vio-soft", "vio-hard"];

/// The main job's degradation preset (the paper's seven types at 5%).
pub const DEMO_PRESET: crate::degrade::Preset = crate::degrade::Preset::All;

/// The file of the shipped model `name` (`vio-hard` -> `assets/models/vio-hard.safetensors`).
pub fn model_path(name: &str) -> PathBuf {
    Path::new(MODELS_DIR).join(format!("{name}.safetensors"))
}

/// The main job's model files.
pub fn demo_models() -> Vec<PathBuf> {
    DEMO_MODELS.iter().map(|m| model_path(m)).collect()
}

/// The kinds of a task's shipped models: single-modality baselines, then direct, soft, hard.
pub fn model_kinds(task: Task) -> [&'static str; 5] {
    match task {
        Task::Vio => ["vision", "imu", "direct", "soft", "hard"],
        Task::Lvo => ["vision", "lidar", "direct", "soft", "hard"],
        Task::Reloc => ["rgb", "depth", "direct", "soft", "hard"],
    }
}

/// The shipped model files of a task, in [`model_kinds`] order.
pub fn task_models(task: Task) -> Vec<PathBuf> {
    model_kinds(task)
        .iter()
        .map(|k| model_path(&format!("{}-{k}", task.name())))
        .collect()
}

/// Held-out test sequences of a task, `frames` long (never used in training or validation):
/// driving towns 101 and 102 (VIO without LIDAR), room 1 takes 100 and 101 (relocalization).
pub fn held_out_sequences(task: Task, frames: usize) -> Vec<String> {
    match task {
        Task::Vio => [101, 102]
            .map(|s| {
                format!("synthetic:driving?seed={s}&frames={frames}&width=192&height=64&lidar=0")
            })
            .to_vec(),
        Task::Lvo => [101, 102]
            .map(|s| format!("synthetic:driving?seed={s}&frames={frames}&width=192&height=64"))
            .to_vec(),
        Task::Reloc => [100, 101]
            .map(|t| format!("synthetic:room?seed=1&take={t}&frames={frames}&width=64&height=64"))
            .to_vec(),
    }
}

/// Every model file in [`MODELS_DIR`] (not the `.last.` checkpoints), sorted.
pub fn available_models() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(MODELS_DIR)
        .map(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.extension().is_some_and(|x| x == "safetensors")
                        && !p.to_string_lossy().contains(".last.")
                })
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn task_models_name_their_task_and_exist() {
        for task in [Task::Vio, Task::Lvo, Task::Reloc] {
            for p in task_models(task) {
                let name = p.file_name().unwrap().to_string_lossy().to_string();
                assert!(name.starts_with(task.name()), "{name}");
                assert!(p.exists(), "{} is not shipped", p.display());
            }
        }
        for p in demo_models() {
            assert!(p.exists(), "{}", p.display());
        }
    }
}
