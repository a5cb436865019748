//! Frame-pair windows in memory: model inputs per pair, relative-pose targets, and windows that
//! never cross a sequence boundary.

use super::{Result, TrainError};
use crate::data::{OpenOptions, PairingConfig, open_sequence};
use crate::degrade::{DegradeConfig, DegradedPairs};
use crate::model::input::{modality_input, task_target};
use crate::model::{Modality, ModelConfig, ModelInputs};
use candle_core::{Device, Tensor};

/// Samples of one split.
pub struct Dataset {
    /// Per-modality inputs `(N, ..)`, concatenation order of the config.
    pub inputs: Vec<(Modality, Tensor)>,
    /// Targets `(N, 6)` (odometry) or `(N, 7)` (relocalization).
    pub targets: Tensor,
    /// Start index of every window of `sequence_length` consecutive pairs.
    pub windows: Vec<usize>,
    /// The stream of every window: each sequence, and its backward copy, is a stream of its own.
    pub window_sequences: Vec<usize>,
    /// Pairs.
    pub len: usize,
    /// Modalities whose inputs were replaced by cached features, and where in the encoder.
    pub cached: Vec<(Modality, CacheStage)>,
}

/// Where in a frozen encoder its features were cached.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CacheStage {
    /// The encoder's output: the model skips the encoder.
    Output,
    /// The features before the encoder's projection ([`crate::model::SelectFusion::encode_trunk`]):
    /// the model applies only the (trained) projection.
    Trunk,
}

impl Dataset {
    /// The inputs and targets of windows `ids` (sequence-major, `B * T` rows).
    pub fn batch(&self, ids: &[usize], t: usize) -> Result<(ModelInputs, Tensor)> {
        let idx: Vec<u32> = ids
            .iter()
            .flat_map(|&w| (w..w + t).map(|i| i as u32))
            .collect();
        let idx = Tensor::from_vec(idx, ids.len() * t, self.targets.device())?;
        let mut inputs = ModelInputs::default();
        for (m, x) in &self.inputs {
            let v = x.index_select(&idx, 0)?;
            match self.cached.iter().find(|(k, _)| k == m) {
                Some((_, CacheStage::Output)) => inputs.cached.push((*m, v)),
                Some((_, CacheStage::Trunk)) => inputs.cached_trunk.push((*m, v)),
                None => inputs.set(*m, v),
            }
        }
        Ok((inputs, self.targets.index_select(&idx, 0)?))
    }

    /// Runs of `run` consecutive windows of one sequence (each window starting where the one
    /// before ends; needs windows every `t` pairs), the first `skip` windows of every sequence
    /// left out; a sequence's last windows that make no whole run are left out.
    pub fn window_runs(&self, run: usize, skip: usize) -> Vec<Vec<usize>> {
        let mut runs = Vec::new();
        let mut i = 0;
        while i < self.windows.len() {
            let si = self.window_sequences[i];
            let end = (i..self.windows.len())
                .find(|&k| self.window_sequences[k] != si)
                .unwrap_or(self.windows.len());
            let seq = &self.windows[(i + skip).min(end)..end];
            runs.extend(seq.chunks_exact(run.max(1)).map(|c| c.to_vec()));
            i = end;
        }
        runs
    }

    /// Replaces a modality's raw inputs by cached `(N, d)` features taken at `stage`.
    pub fn cache(&mut self, m: Modality, features: Tensor, stage: CacheStage) {
        for (k, x) in self.inputs.iter_mut() {
            if *k == m {
                *x = features.clone();
            }
        }
        self.cached.retain(|(k, _)| *k != m);
        self.cached.push((m, stage));
    }
}

/// A pair's input played backwards (the later frame first): stacked frames swap their halves,
/// an IMU window runs in reverse with the angular rates negated (the specific force at each
/// instant is the same forwards and backwards).
pub fn reversed_input(m: Modality, x: &Tensor) -> Result<Tensor> {
    Ok(match m {
        Modality::Visual | Modality::Lidar => {
            let c = x.dim(1)? / 2;
            Tensor::cat(&[x.narrow(1, c, c)?, x.narrow(1, 0, c)?], 1)?
        }
        Modality::Inertial => {
            let n = x.dim(1)?;
            let idx: Vec<u32> = (0..n as u32).rev().collect();
            let x = x.index_select(&Tensor::new(idx.as_slice(), x.device())?, 1)?;
            let sign = Tensor::new(&[1f32, 1.0, 1.0, -1.0, -1.0, -1.0], x.device())?;
            x.broadcast_mul(&sign)?
        }
        Modality::Rgb | Modality::Depth => {
            return Err(TrainError::RecipeOption {
                option: "reverse_sequences".into(),
                message: format!(
                    "sequences played backwards are for odometry (image pairs, IMU), not single frames ({})",
                    m.name()
                ),
            });
        }
    })
}

/// The pairing a model trains on: every frame, IMU windows of the model's length.
pub(super) fn model_pairing(cfg: &ModelConfig) -> PairingConfig {
    PairingConfig {
        imu_window: crate::data::ImuWindowConfig {
            samples: cfg.imu.window,
            ..Default::default()
        },
        ..Default::default()
    }
}

/// Reads every pair of `sequences` (degraded with `augment`), in windows of `t` pairs starting
/// every `stride` pairs; with `reverse`, every sequence is also played backwards (the pairs in
/// reverse order, each from its later to its earlier frame, with the inverse motion as target).
#[allow(clippy::too_many_arguments)]
pub fn build_dataset(
    sequences: &[String],
    open: &OpenOptions,
    cfg: &ModelConfig,
    augment: &DegradeConfig,
    t: usize,
    stride: usize,
    reverse: bool,
    device: &Device,
    mut progress: impl FnMut(usize),
) -> Result<Dataset> {
    let mut per: Vec<Vec<Tensor>> = vec![Vec::new(); cfg.modalities().len()];
    let mut targets = Vec::new();
    let mut windows = Vec::new();
    let mut window_sequences = Vec::new();
    // Stream id of the next block of windows (a sequence, or its backward copy).
    let mut stream = 0usize;
    let pairing = model_pairing(cfg);
    let mut n = 0usize;
    for (si, spec) in sequences.iter().enumerate() {
        let seq = open_sequence(spec, open)?;
        check_lidar_layout(spec, seq.as_ref(), cfg)?;
        let mut aug = augment.clone();
        aug.seed = crate::rng::derive_seed(augment.seed, "augment", si as u64);
        let start = n;
        let mut reversed_targets = Vec::new();
        for pair in DegradedPairs::new(seq.as_ref(), aug, pairing) {
            let p = pair?.pair;
            let Some(target) = task_target(&p, cfg) else {
                continue;
            };
            for (k, m) in cfg.modalities().into_iter().enumerate() {
                per[k].push(modality_input(&p, cfg, m, device)?);
            }
            if reverse {
                let back = played_backwards(&p);
                reversed_targets.push(task_target(&back, cfg).unwrap_or_else(|| target.clone()));
            }
            targets.extend(target);
            n += 1;
            progress(n);
        }
        let mut blocks = vec![(start, n)];
        if reverse {
            append_reversed(cfg, &mut per, &mut targets, reversed_targets, start, n)?;
            blocks.push((n, n + (n - start)));
            n += n - start;
        }
        // Windows never cross from a sequence into its backward copy (or the next sequence).
        for (a, b) in blocks {
            windows.extend(window_starts(a, b, t, stride));
            window_sequences.resize(windows.len(), stream);
            stream += 1;
        }
    }
    if n == 0 {
        return Err(TrainError::NoData {
            sequences: sequences.join(","),
            message: "no frame pairs with ground truth".into(),
        });
    }
    let width = if cfg.task == crate::model::Task::Reloc {
        7
    } else {
        6
    };
    let inputs = cfg
        .modalities()
        .into_iter()
        .zip(per)
        .map(|(m, v)| Ok((m, Tensor::cat(&v, 0)?)))
        .collect::<Result<Vec<_>>>()?;
    Ok(Dataset {
        inputs,
        targets: Tensor::from_vec(targets, (n, width), device)?,
        windows,
        window_sequences,
        len: n,
        cached: Vec::new(),
    })
}

/// The pair played backwards: frames and poses swapped (its IMU window is reversed with the
/// inputs, see [`reversed_input`]).
fn played_backwards(p: &crate::data::FramePair) -> crate::data::FramePair {
    crate::data::FramePair {
        index: p.index,
        prev: p.curr.clone(),
        curr: p.prev.clone(),
        imu_window: Vec::new(),
        world_from_prev: p.world_from_curr,
        world_from_curr: p.world_from_prev,
    }
}

/// Appends the backward copy of the pairs `start..n` of one sequence: each modality's inputs
/// reversed in time (last pair first) and the targets of the reversed pairs.
fn append_reversed(
    cfg: &ModelConfig,
    per: &mut [Vec<Tensor>],
    targets: &mut Vec<f32>,
    reversed_targets: Vec<Vec<f32>>,
    start: usize,
    n: usize,
) -> Result<()> {
    for (k, m) in cfg.modalities().into_iter().enumerate() {
        for i in (start..n).rev() {
            let x = reversed_input(m, &per[k][i])?;
            per[k].push(x);
        }
    }
    for target in reversed_targets.into_iter().rev() {
        targets.extend(target);
    }
    Ok(())
}

/// The first pair of every window of `t` pairs, one every `stride`, inside the block `a..b`.
fn window_starts(a: usize, b: usize, t: usize, stride: usize) -> impl Iterator<Item = usize> {
    (a..(b + 1).saturating_sub(t))
        .step_by(stride.max(1))
        .filter(move |w| w + t <= b)
}

/// The LIDAR layout a model trained on `sequences` reads: the first one's (the synthetic 32-beam
/// layout where it does not say). Models without LIDAR keep `current`.
pub fn training_lidar_layout(
    sequences: &[String],
    open: &OpenOptions,
    cfg: &ModelConfig,
) -> Result<crate::sensors::RangeProjection> {
    if !cfg.modalities().contains(&crate::model::Modality::Lidar) {
        return Ok(cfg.lidar_layout);
    }
    let Some(first) = sequences.first() else {
        return Ok(cfg.lidar_layout);
    };
    let seq = open_sequence(first, open)?;
    Ok(seq.info().calibration.lidar_layout_or_default())
}

/// Fails when a LIDAR model is fed a sequence whose (known) layout is not the model's.
pub(super) fn check_lidar_layout(
    spec: &str,
    seq: &dyn crate::data::Sequence,
    cfg: &ModelConfig,
) -> Result<()> {
    if !cfg.modalities().contains(&crate::model::Modality::Lidar) {
        return Ok(());
    }
    match seq.info().calibration.lidar_layout {
        Some(layout) if layout != cfg.lidar_layout => Err(super::TrainError::LidarLayout {
            sequence: spec.to_string(),
            layout,
            expected: cfg.lidar_layout,
        }),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_runs_stay_inside_one_sequence() {
        let data = Dataset {
            inputs: Vec::new(),
            targets: Tensor::zeros((35, 6), candle_core::DType::F32, &Device::Cpu).unwrap(),
            // Sequence 0: pairs 0..20, sequence 1: pairs 20..35, windows of 5 pairs.
            windows: vec![0, 5, 10, 15, 20, 25, 30],
            window_sequences: vec![0, 0, 0, 0, 1, 1, 1],
            len: 35,
            cached: Vec::new(),
        };
        assert_eq!(
            data.window_runs(2, 0),
            vec![vec![0, 5], vec![10, 15], vec![20, 25]]
        );
        assert_eq!(data.window_runs(2, 1), vec![vec![5, 10], vec![25, 30]]);
        assert_eq!(data.window_runs(1, 0).concat(), data.windows);
        assert!(data.window_runs(5, 0).is_empty());
    }
}
