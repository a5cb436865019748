//! Frame-pair windows in memory: model inputs per pair, relative-pose targets, and windows that
//! never cross a sequence boundary.

use super::{Result, TrainError};
use crate::data::{OpenOptions, PairingConfig, open_sequence};
use crate::degrade::{DegradeConfig, DegradedPairs};
use crate::model::input::{modality_input, task_target};
use crate::model::{Modality, ModelConfig, ModelInputs};
use crate::sensors::RangeProjection;
use candle_core::{Device, Tensor};

/// Samples of one split.
pub struct Dataset {
    /// Per-modality inputs `(N, ..)`, concatenation order of the config.
    pub inputs: Vec<(Modality, Tensor)>,
    /// Targets `(N, 6)` (odometry) or `(N, 7)` (relocalization).
    pub targets: Tensor,
    /// Start index of every window of `sequence_length` consecutive pairs.
    pub windows: Vec<usize>,
    /// The sequence (index into the split's list) of every window.
    pub window_sequences: Vec<usize>,
    /// Pairs.
    pub len: usize,
    /// Modalities whose inputs were replaced by cached features.
    pub cached: Vec<Modality>,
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
            if self.cached.contains(m) {
                inputs.cached.push((*m, v));
                continue;
            }
            inputs.set(*m, v);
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

    /// Replaces a modality's raw inputs by cached `(N, d)` features.
    pub fn cache(&mut self, m: Modality, features: Tensor) {
        for (k, x) in self.inputs.iter_mut() {
            if *k == m {
                *x = features.clone();
            }
        }
        if !self.cached.contains(&m) {
            self.cached.push(m);
        }
    }
}

/// Reads every pair of `sequences` (degraded with `augment`), in windows of `t` pairs starting
/// every `stride` pairs.
pub fn build_dataset(
    sequences: &[String],
    cfg: &ModelConfig,
    augment: &DegradeConfig,
    t: usize,
    stride: usize,
    device: &Device,
    mut progress: impl FnMut(usize),
) -> Result<Dataset> {
    let mut per: Vec<Vec<Tensor>> = vec![Vec::new(); cfg.modalities().len()];
    let mut targets = Vec::new();
    let mut windows = Vec::new();
    let mut window_sequences = Vec::new();
    let pairing = PairingConfig {
        imu_window: crate::data::ImuWindowConfig {
            samples: cfg.imu.window,
            ..Default::default()
        },
        ..Default::default()
    };
    let proj = RangeProjection::HDL32;
    let mut n = 0usize;
    for (si, spec) in sequences.iter().enumerate() {
        let seq = open_sequence(spec, &OpenOptions::default())?;
        let mut aug = augment.clone();
        aug.seed = crate::rng::derive_seed(augment.seed, "augment", si as u64);
        let start = n;
        for pair in DegradedPairs::new(seq.as_ref(), aug, pairing) {
            let p = pair?.pair;
            let Some(target) = task_target(&p, cfg) else {
                continue;
            };
            for (k, m) in cfg.modalities().into_iter().enumerate() {
                per[k].push(modality_input(&p, cfg, m, &proj, device)?);
            }
            targets.extend(target);
            n += 1;
            progress(n);
        }
        let before = windows.len();
        windows.extend(
            (start..(n + 1).saturating_sub(t))
                .step_by(stride.max(1))
                .filter(|w| w + t <= n),
        );
        window_sequences.resize(windows.len().max(before), si);
    }
    if n == 0 {
        return Err(TrainError::File {
            path: sequences.join(",").into(),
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
