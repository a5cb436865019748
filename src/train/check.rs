//! `train --check`: before hours of training, open every sequence of a recipe, check that it
//! has what the model reads (sensors, ground truth, calibration, enough frames, one image size
//! and one IMU rate across the sequences), then build one batch and run one forward and backward
//! step on the first frames of the first training sequence.

use super::{Recipe, Result, TrainError};
use crate::data::{Sequence, open_sequence};
use crate::model::{Modality, ModelConfig, Task};
use std::sync::atomic::AtomicBool;

/// What `--check` found.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckReport {
    /// One line per sequence that opened: spec, frames, image size.
    pub sequences: Vec<String>,
    /// Each problem, naming the sequence (its spec or file) and what was expected.
    pub problems: Vec<String>,
    /// The training loss of the one step, when every sequence passed.
    pub step_loss: Option<f64>,
}

/// Checks `recipe` (see the module docs). Problems are collected, not returned as errors; an
/// `Err` is a failure of the check itself (the recipe's own options, the one step).
pub fn check(recipe: &Recipe) -> Result<CheckReport> {
    let cfg = ModelConfig::preset(recipe.preset, recipe.task, recipe.kind);
    let mut report = CheckReport {
        sequences: Vec::new(),
        problems: Vec::new(),
        step_loss: None,
    };
    for (what, path) in recipe
        .init_from
        .iter()
        .map(|p| ("init_from", p))
        .chain(recipe.init_also.iter().map(|p| ("init_also", p)))
        .chain(recipe.temporal_from.iter().map(|p| ("temporal_from", p)))
    {
        if !path.is_file() {
            report.problems.push(format!(
                "{what}: {}: no such file (train it first)",
                path.display()
            ));
        }
    }
    let mut sizes = Vec::new();
    for (role, specs) in [
        ("train", &recipe.data.train),
        ("validation", &recipe.data.validation),
    ] {
        if specs.is_empty() {
            report.problems.push(format!("data.{role}: no sequences"));
        }
        for spec in specs {
            match open_sequence(spec, &recipe.data.open) {
                Err(e) => report.problems.push(format!("data.{role}: {e}")),
                Ok(seq) => {
                    let problems = sequence_problems(seq.as_ref(), &cfg, recipe);
                    let size = first_image_size(seq.as_ref());
                    report.sequences.push(format!(
                        "{role} {spec}: {} frames{}",
                        seq.frame_count(),
                        size.map(|(w, h)| format!(", {w}x{h}")).unwrap_or_default()
                    ));
                    sizes.extend(size.map(|s| (spec.clone(), s)));
                    report.problems.extend(
                        problems
                            .into_iter()
                            .map(|p| format!("data.{role} {spec}: {p}")),
                    );
                }
            }
        }
    }
    if let Some((first_spec, first)) = sizes.first() {
        for (spec, size) in &sizes[1..] {
            if size != first {
                report.problems.push(format!(
                    "{spec}: images are {}x{}, those of {first_spec} {}x{} (one model reads one \
                     image size)",
                    size.0, size.1, first.0, first.1
                ));
            }
        }
    }
    if report.problems.is_empty() {
        report.step_loss = Some(one_step(recipe)?);
    }
    Ok(report)
}

/// The first frame's image size, if it has an image.
fn first_image_size(seq: &dyn Sequence) -> Option<(u32, u32)> {
    let frame = seq.frames().next()?.ok()?;
    frame.image.map(|i| (i.width, i.height))
}

/// What a sequence lacks for the model: sensors, ground truth, calibration, frames.
fn sequence_problems(seq: &dyn Sequence, cfg: &ModelConfig, recipe: &Recipe) -> Vec<String> {
    let info = seq.info();
    let s = &info.sensors;
    let mut out = Vec::new();
    for m in cfg.modalities() {
        let (has, what) = match m {
            Modality::Visual | Modality::Rgb => (s.camera.is_some(), "a camera"),
            Modality::Depth => (s.depth, "depth images"),
            Modality::Lidar => (s.lidar, "a LIDAR"),
            Modality::Inertial => (s.imu != crate::data::ImuKind::None, "an IMU"),
        };
        if !has {
            out.push(format!(
                "the {} encoder needs {what}; the sequence has none",
                m.name()
            ));
        }
    }
    if !s.ground_truth {
        out.push("no ground truth: training needs poses".into());
    }
    if cfg
        .modalities()
        .iter()
        .any(|m| matches!(m, Modality::Visual))
        && info.calibration.camera.is_none()
    {
        out.push("no camera intrinsics".into());
    }
    let needed = recipe.sequence_length + 1;
    if seq.frame_count() < needed {
        out.push(format!(
            "{} frames; a window of {} pairs needs {needed}",
            seq.frame_count(),
            recipe.sequence_length
        ));
    }
    if cfg.task != Task::Reloc
        && cfg.modalities().contains(&Modality::Inertial)
        && let Some(p) = imu_coverage_problem(seq)
    {
        out.push(p);
    }
    out
}

/// IMU samples must cover the frames (each pair's window is resampled from them).
fn imu_coverage_problem(seq: &dyn Sequence) -> Option<String> {
    let frames = seq.frame_times_ns();
    let (first, last) = seq.imu_span_ns()?;
    let count = seq.imu_count();
    let (f0, f1) = (*frames.first()?, *frames.last()?);
    let span_s = (last - first) as f64 * 1e-9;
    let rate = (count > 1 && span_s > 0.0).then(|| (count - 1) as f64 / span_s);
    (first > f0 || last < f1).then(|| {
        format!(
            "IMU covers {:.3}-{:.3} s, frames {:.3}-{:.3} s (every pair needs IMU between its \
             frames; IMU rate {})",
            first as f64 * 1e-9,
            last as f64 * 1e-9,
            f0 as f64 * 1e-9,
            f1 as f64 * 1e-9,
            rate.map_or("-".into(), |r| format!("{r:.1} Hz"))
        )
    })
}

/// The recipe cut to one batch of one window on the first frames of its first training
/// sequence (validated on the same), no pre-training, one epoch, into a temporary folder.
fn one_step(recipe: &Recipe) -> Result<f64> {
    static CHECKS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "selectfusion-check-{}-{}-{}",
        recipe.name,
        std::process::id(),
        CHECKS.fetch_add(1, std::sync::atomic::Ordering::SeqCst)
    ));
    let first = recipe.data.train[0].clone();
    let short = first_frames(&first, recipe.sequence_length + 1)?;
    let mut r = recipe.clone();
    r.name = format!("{}-check", recipe.name);
    r.out_dir = dir.clone();
    r.epochs = 1;
    r.batch = 1;
    r.window_stride = r.sequence_length;
    r.carry_state = None;
    r.reverse_sequences = false;
    r.flow_pretrain = None;
    r.scene_coord_pretrain = None;
    r.data.train = vec![short.clone()];
    r.data.validation = vec![short];
    let outcome = super::train(&r, false, &AtomicBool::new(false));
    let _ = std::fs::remove_dir_all(&dir);
    outcome?
        .log
        .epochs
        .first()
        .map(|e| e.train_loss)
        .ok_or_else(|| TrainError::NoData {
            sequences: first,
            message: "the one-step check ran no step".into(),
        })
}

/// `spec` limited to its first `n` frames: a synthetic spec with `frames=n`, a path with
/// `?frames=A-(A+n-1)`.
pub fn first_frames(spec: &str, n: usize) -> Result<String> {
    if spec.starts_with("synthetic:") {
        let mut s = crate::data::synthetic::SyntheticSpec::parse(spec)?;
        s.frames = s.frames.min(n);
        return Ok(s.to_spec_string());
    }
    let (path, start) = match crate::data::range::split_frame_range(spec)? {
        Some((path, (a, _))) => (path, a),
        None => (spec, 0),
    };
    Ok(format!("{path}?frames={start}-{}", start + n.max(1) - 1))
}
