//! The run loop: source -> degrade -> models (lock-step, same degraded input) -> per-frame
//! results. Headless runs, evaluation and (later) the panel share it.

use crate::data::{DataError, FramePair, ImuWindowConfig, PairingConfig, Sequence};
use crate::degrade::{Applied, DegradeConfig, DegradedPairs};
use crate::geometry::{Pose, pose_from_translation_euler};
use crate::model::input::pair_inputs;
use crate::model::{ForwardContext, ModelConfig, SelectFusion, TemporalState};
use crate::rng::rng_for;
use crate::sensors::RangeProjection;
use candle_core::Device;
use std::path::Path;

/// A pipeline error.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// Reading the sequence failed.
    #[error(transparent)]
    Data(#[from] DataError),
    /// A model failed.
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
    /// A tensor operation failed.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// Models that cannot share one stream.
    #[error("{0}")]
    Incompatible(String),
}

/// One loaded model with its streaming state and integrated trajectory.
pub struct ModelRunner {
    /// Name (`vio-hard`).
    pub name: String,
    /// Content hash of the weights file.
    pub hash: String,
    /// The network.
    pub model: SelectFusion,
    state: TemporalState,
    rng: rand_chacha::ChaCha8Rng,
    world_from_body: Option<Pose>,
}

impl ModelRunner {
    /// Loads `path` (config JSON beside it); `seed` drives inference-time Gumbel noise.
    pub fn load(path: &Path, seed: u64) -> Result<Self, PipelineError> {
        let (model, _) = crate::model::load_model(path, &Device::Cpu)?;
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| model.config().name());
        Ok(Self {
            hash: crate::model::model_hash(path)?,
            state: model.zero_state(1)?,
            rng: rng_for(seed, &format!("inference/{name}"), 0),
            world_from_body: None,
            name,
            model,
        })
    }

    /// The config.
    pub fn config(&self) -> &ModelConfig {
        self.model.config()
    }
}

/// What one model did on one frame pair.
#[derive(Debug, Clone)]
pub struct ModelFrame {
    /// Predicted relative body motion.
    pub prev_from_curr: Pose,
    /// Integrated estimate at the later frame.
    pub world_from_body: Pose,
    /// Selection rate per modality (concatenation order), fused models only.
    pub selection_rates: Option<Vec<f32>>,
    /// The whole mask `[a1; a2]`, fused models only.
    pub mask: Option<Vec<f32>>,
}

/// One frame pair through every model.
#[derive(Debug, Clone)]
pub struct FrameResult {
    /// The (degraded) pair.
    pub pair: FramePair,
    /// Degradations applied.
    pub applied: Vec<Applied>,
    /// Per model, in the order given.
    pub models: Vec<ModelFrame>,
}

/// The pairing every model of the list agrees on (their IMU window length).
pub fn pairing_for(models: &[ModelRunner]) -> Result<PairingConfig, PipelineError> {
    let windows: Vec<usize> = models.iter().map(|m| m.config().imu.window).collect();
    if windows.windows(2).any(|w| w[0] != w[1]) {
        return Err(PipelineError::Incompatible(format!(
            "models expect different IMU window lengths: {windows:?}"
        )));
    }
    let samples = windows.first().copied().unwrap_or(11);
    Ok(PairingConfig {
        imu_window: ImuWindowConfig {
            samples,
            ..Default::default()
        },
        ..Default::default()
    })
}

/// Runs `models` over `seq` degraded by `degrade`, calling `on_frame` for each pair.
pub fn run(
    seq: &dyn Sequence,
    models: &mut [ModelRunner],
    degrade: DegradeConfig,
    mut on_frame: impl FnMut(&FrameResult),
) -> Result<Vec<FrameResult>, PipelineError> {
    let pairing = pairing_for(models)?;
    let proj = RangeProjection::HDL32;
    let device = Device::Cpu;
    let mut out = Vec::new();
    for dp in DegradedPairs::new(seq, degrade, pairing) {
        let dp = dp?;
        let mut frames = Vec::with_capacity(models.len());
        for m in models.iter_mut() {
            let inputs = pair_inputs(&dp.pair, m.model.config(), &proj, &device)?;
            let temperature = m.model.config().temperature;
            let mut ctx = ForwardContext {
                train: false,
                temperature,
                rng: &mut m.rng,
            };
            let step = m.model.step(&inputs, &m.state, &mut ctx)?;
            m.state = step.state;
            let v: Vec<f32> = step.pose.flatten_all()?.to_vec1()?;
            let rel = if v.len() >= 6 {
                pose_from_translation_euler(&[v[0], v[1], v[2], v[3], v[4], v[5]].map(|x| x as f64))
            } else {
                Pose::identity()
            };
            let start = m
                .world_from_body
                .or(dp.pair.world_from_prev)
                .unwrap_or_else(Pose::identity);
            let world_from_body = start * rel;
            m.world_from_body = Some(world_from_body);
            let (selection_rates, mask) = match &step.masks {
                Some(masks) => (
                    masks.selection_rates()?.into_iter().next(),
                    Some(masks.full.flatten_all()?.to_vec1()?),
                ),
                None => (None, None),
            };
            frames.push(ModelFrame {
                prev_from_curr: rel,
                world_from_body,
                selection_rates,
                mask,
            });
        }
        let r = FrameResult {
            pair: dp.pair,
            applied: dp.applied,
            models: frames,
        };
        on_frame(&r);
        out.push(r);
    }
    Ok(out)
}
