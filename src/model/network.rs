//! The assembled network: encoders -> fusion -> temporal LSTM -> head, returning the pose and
//! the masks it applied.

use super::config::{HardInference, Modality, ModelConfig, ModelKind, Task};
use super::flownet::FlowNetEncoder;
use super::fusion::{FusionLayer, GumbelMode};
use super::heads::{AbsolutePoseHead, RelativePoseHead};
use super::imu_lstm::ImuEncoder;
use super::resnet::ResNetEncoder;
use super::temporal::{TemporalLstm, TemporalState};
use super::{ModelError, Result};
use candle_core::Tensor;
use candle_nn::VarBuilder;

/// Per-modality inputs, each batched over `N` samples (`N = B * T` for windows):
/// visual `(N, 6, H, W)`, inertial `(N, window, 6)`, lidar `(N, 2, H, W)`, rgb `(N, 3, H, W)`,
/// depth `(N, 1, H, W)`.
#[derive(Debug, Clone, Default)]
pub struct ModelInputs {
    /// Stacked image pair (later first).
    pub visual: Option<Tensor>,
    /// IMU window.
    pub inertial: Option<Tensor>,
    /// Stacked range-image pair (later first).
    pub lidar: Option<Tensor>,
    /// RGB image.
    pub rgb: Option<Tensor>,
    /// Depth image.
    pub depth: Option<Tensor>,
    /// Precomputed `(N, d_m)` features of modalities whose encoder is skipped.
    pub cached: Vec<(Modality, Tensor)>,
    /// Precomputed features before the encoder's projection ([`SelectFusion::encode_trunk`]):
    /// only the projection runs (frozen encoders with a trained projection).
    pub cached_trunk: Vec<(Modality, Tensor)>,
}

impl ModelInputs {
    /// Sets the raw input of a modality.
    pub fn set(&mut self, m: Modality, x: Tensor) {
        match m {
            Modality::Visual => self.visual = Some(x),
            Modality::Inertial => self.inertial = Some(x),
            Modality::Lidar => self.lidar = Some(x),
            Modality::Rgb => self.rgb = Some(x),
            Modality::Depth => self.depth = Some(x),
        }
    }

    /// The raw input of a modality.
    pub fn get(&self, m: Modality) -> Option<&Tensor> {
        match m {
            Modality::Visual => self.visual.as_ref(),
            Modality::Inertial => self.inertial.as_ref(),
            Modality::Lidar => self.lidar.as_ref(),
            Modality::Rgb => self.rgb.as_ref(),
            Modality::Depth => self.depth.as_ref(),
        }
    }
}

/// Where the temporal model's tensors sit (the authors' `rec_feat`).
pub const TEMPORAL_PREFIX: &str = "rec_feat";

/// Where the pose head's tensors sit (the authors' `pose_regressor`).
pub const POSE_HEAD_PREFIX: &str = "pose_regressor";

/// Randomness and mode of one forward pass.
pub struct ForwardContext<'a> {
    /// Training: dropout on, batch statistics, Gumbel sampling.
    pub train: bool,
    /// Gumbel-softmax temperature.
    pub temperature: f64,
    /// Seeded generator for dropout and Gumbel noise.
    pub rng: &'a mut rand_chacha::ChaCha8Rng,
}

/// The masks applied, split per modality.
#[derive(Debug, Clone)]
pub struct ModalityMasks {
    /// `(modality, (N, d_m) mask)` in concatenation order.
    pub per_modality: Vec<(Modality, Tensor)>,
    /// The whole `(N, n)` mask.
    pub full: Tensor,
}

impl ModalityMasks {
    /// Selection rate per sample and modality: fraction kept (hard) or mean weight (soft).
    pub fn selection_rates(&self) -> Result<Vec<Vec<f32>>> {
        let per: Vec<Vec<f32>> = self
            .per_modality
            .iter()
            .map(|(_, m)| {
                m.mean(1)?
                    .to_dtype(candle_core::DType::F32)?
                    .to_vec1::<f32>()
            })
            .collect::<candle_core::Result<_>>()?;
        let n = per.first().map(|v| v.len()).unwrap_or(0);
        Ok((0..n).map(|i| per.iter().map(|v| v[i]).collect()).collect())
    }
}

/// One step (or window) of output.
#[derive(Debug, Clone)]
pub struct StepOutput {
    /// `(B, 6)` relative `[t, r]` or `(B, 7)` absolute `[p, q]` per step (`(B, T, k)` for windows).
    pub pose: Tensor,
    /// Masks applied (fused models), `(N, ..)`.
    pub masks: Option<ModalityMasks>,
    /// The next recurrent state.
    pub state: TemporalState,
}

impl StepOutput {
    /// Outside training, outputs are cut from the autograd graph so nothing accumulates across
    /// steps.
    fn detached_unless(self, train: bool) -> Self {
        if train {
            return self;
        }
        Self {
            pose: self.pose.detach(),
            masks: self.masks.map(|m| ModalityMasks {
                per_modality: m
                    .per_modality
                    .into_iter()
                    .map(|(k, t)| (k, t.detach()))
                    .collect(),
                full: m.full.detach(),
            }),
            state: self.state.detach(),
        }
    }
}

#[derive(Debug, Clone)]
enum Head {
    Relative(RelativePoseHead),
    Absolute(AbsolutePoseHead),
}

enum Encoder {
    FlowNet(FlowNetEncoder),
    Imu(ImuEncoder),
    ResNet(ResNetEncoder),
}

/// A SelectFusion network (or a single-modality baseline with the same trunk).
pub struct SelectFusion {
    cfg: ModelConfig,
    encoders: Vec<(Modality, Encoder)>,
    fusion: FusionLayer,
    temporal: TemporalLstm,
    head: Head,
}

impl SelectFusion {
    /// Builds the network at `vb`. Prefixes follow the authors' modules: `flownet` +
    /// `fc_flownet` (visual), `lidar_flownet` + `fc_lidar_flownet`, `rec_imu`, `rgb_resnet`,
    /// `depth_resnet`, `soft_mask` / `hard_mask`, `rec_feat` (temporal), `pose_regressor`.
    pub fn new(cfg: &ModelConfig, vb: VarBuilder) -> Result<Self> {
        let mut encoders = Vec::new();
        for m in cfg.modalities() {
            let e = match m {
                Modality::Visual => Encoder::FlowNet(FlowNetEncoder::new(
                    &cfg.flownet,
                    vb.pp("flownet"),
                    vb.pp("fc_flownet"),
                )?),
                Modality::Lidar => Encoder::FlowNet(FlowNetEncoder::new(
                    &cfg.lidar_flownet,
                    vb.pp("lidar_flownet"),
                    vb.pp("fc_lidar_flownet"),
                )?),
                Modality::Inertial => Encoder::Imu(ImuEncoder::new(&cfg.imu, vb.pp("rec_imu"))?),
                Modality::Rgb => {
                    Encoder::ResNet(ResNetEncoder::new(&cfg.rgb_resnet, vb.pp("rgb_resnet"))?)
                }
                Modality::Depth => Encoder::ResNet(ResNetEncoder::new(
                    &cfg.depth_resnet,
                    vb.pp("depth_resnet"),
                )?),
            };
            encoders.push((m, e));
        }
        let fusion = match cfg.kind {
            ModelKind::Fused(f) => {
                FusionLayer::new(f, cfg.fused_dim(), cfg.hard_logits, vb.clone())?
            }
            ModelKind::Single(_) => FusionLayer::Direct,
        };
        let mut tcfg = cfg.temporal.clone();
        tcfg.input_dim = cfg.fused_dim();
        let temporal = TemporalLstm::new(&tcfg, vb.pp(TEMPORAL_PREFIX))?;
        let head = match cfg.task {
            Task::Reloc => Head::Absolute(AbsolutePoseHead::new(
                tcfg.hidden_dim,
                vb.pp(POSE_HEAD_PREFIX),
            )?),
            _ => Head::Relative(RelativePoseHead::new(
                tcfg.hidden_dim,
                vb.pp(POSE_HEAD_PREFIX),
            )?),
        };
        Ok(Self {
            cfg: cfg.clone(),
            encoders,
            fusion,
            temporal,
            head,
        })
    }

    /// The config.
    pub fn config(&self) -> &ModelConfig {
        &self.cfg
    }

    /// The FlowNetS encoder of an image-pair modality (visual, LIDAR), when the model has it.
    pub fn flownet(&self, m: Modality) -> Option<&FlowNetEncoder> {
        self.encoders.iter().find_map(|(k, e)| match e {
            Encoder::FlowNet(f) if *k == m => Some(f),
            _ => None,
        })
    }

    /// The ResNet encoder of an RGB or depth modality, when the model has it.
    pub fn resnet(&self, m: Modality) -> Option<&super::resnet::ResNetEncoder> {
        self.encoders.iter().find_map(|(k, e)| match e {
            Encoder::ResNet(r) if *k == m => Some(r),
            _ => None,
        })
    }

    /// Zero recurrent state for a batch.
    pub fn zero_state(&self, batch: usize) -> Result<TemporalState> {
        Ok(self.temporal.zero_state(batch)?)
    }

    fn check(&self, m: Modality, x: &Tensor) -> Result<()> {
        let dims = x.dims();
        let (name, expected) = (m.name(), self.cfg.encoder(m).input_shape());
        if dims.len() != expected.len() + 1 || dims[1..] != expected[..] {
            let what = match m {
                Modality::Inertial => "(N, window, channels)",
                _ => "(N, channels, height, width)",
            };
            return Err(ModelError::Input {
                input: name,
                message: format!(
                    "shape {dims:?} does not match the model's {what} = (N, {expected:?}) of the {:?} preset",
                    self.cfg.preset
                ),
            });
        }
        Ok(())
    }

    /// Encodes one modality: `(N, ..) -> (N, d_m)`.
    pub fn encode_modality(
        &self,
        m: Modality,
        x: &Tensor,
        ctx: &mut ForwardContext,
    ) -> Result<Tensor> {
        let trunk = self.encode_trunk(m, x, ctx)?;
        self.project(m, &trunk)
    }

    fn encoder(&self, m: Modality) -> Result<&Encoder> {
        self.encoders
            .iter()
            .find(|(k, _)| *k == m)
            .map(|(_, e)| e)
            .ok_or(ModelError::Input {
                input: m.name(),
                message: format!("the {} model has no {} encoder", self.cfg.name(), m.name()),
            })
    }

    /// One modality's features before the encoder's projection (the flattened last
    /// convolution of FlowNetS, the pooled ResNet features; the IMU encoder has no projection
    /// and gives its output).
    pub fn encode_trunk(
        &self,
        m: Modality,
        x: &Tensor,
        ctx: &mut ForwardContext,
    ) -> Result<Tensor> {
        let enc = self.encoder(m)?;
        self.check(m, x)?;
        Ok(match enc {
            Encoder::FlowNet(e) => e.flat_features(x)?,
            Encoder::Imu(e) => e.forward(x, ctx.train.then_some(&mut *ctx.rng))?,
            Encoder::ResNet(e) => e.pooled_t(x, ctx.train)?,
        })
    }

    /// The encoder's projection of [`Self::encode_trunk`] features: `(N, ..) -> (N, d_m)`.
    pub fn project(&self, m: Modality, trunk: &Tensor) -> Result<Tensor> {
        Ok(match self.encoder(m)? {
            Encoder::FlowNet(e) => e.project(trunk)?,
            Encoder::Imu(_) => trunk.clone(),
            Encoder::ResNet(e) => e.project(trunk)?,
        })
    }

    /// Encodes and concatenates: `(N, n)` features `[a1; a2]`. A modality with precomputed
    /// features in `inputs.cached` skips its encoder (frozen, cached encoders in training).
    pub fn encode(&self, inputs: &ModelInputs, ctx: &mut ForwardContext) -> Result<Tensor> {
        let mut feats = Vec::with_capacity(2);
        for (m, _) in &self.encoders {
            if let Some((_, f)) = inputs.cached.iter().find(|(k, _)| k == m) {
                feats.push(f.clone());
                continue;
            }
            if let Some((_, f)) = inputs.cached_trunk.iter().find(|(k, _)| k == m) {
                feats.push(self.project(*m, f)?);
                continue;
            }
            let x = inputs.get(*m).ok_or(ModelError::Input {
                input: m.name(),
                message: format!("the {} model needs this input", self.cfg.name()),
            })?;
            feats.push(self.encode_modality(*m, x, ctx)?);
        }
        let n = feats[0].dim(0)?;
        if feats.iter().any(|f| f.dim(0).ok() != Some(n)) {
            return Err(ModelError::Input {
                input: "batch",
                message: "modalities have different batch sizes".into(),
            });
        }
        Ok(Tensor::cat(&feats, 1)?)
    }

    /// Fuses `(N, n)` features; returns the fused features and the masks.
    pub fn fuse(
        &self,
        concat: &Tensor,
        ctx: &mut ForwardContext,
    ) -> Result<(Tensor, Option<ModalityMasks>)> {
        let mode = match (ctx.train, self.cfg.hard_inference) {
            (true, _) => GumbelMode::Sample(ctx.rng),
            (false, HardInference::Sample) => GumbelMode::SampleHard(ctx.rng),
            (false, HardInference::Argmax) => GumbelMode::Argmax,
        };
        let out = self.fusion.forward(concat, ctx.temperature, mode)?;
        let masks = match out.mask {
            Some(full) => {
                let mut per_modality = Vec::new();
                for (m, cols) in self.cfg.feature_ranges() {
                    per_modality.push((m, full.narrow(1, cols.start, cols.len())?));
                }
                Some(ModalityMasks { per_modality, full })
            }
            None => None,
        };
        Ok((out.fused, masks))
    }

    fn head(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        match &self.head {
            Head::Relative(h) => h.forward(x),
            Head::Absolute(h) => h.forward(x),
        }
    }

    /// One streaming step for a batch of `B` (usually 1): pose `(B, k)`, masks `(B, ..)`.
    pub fn step(
        &self,
        inputs: &ModelInputs,
        state: &TemporalState,
        ctx: &mut ForwardContext,
    ) -> Result<StepOutput> {
        let concat = self.encode(inputs, ctx)?;
        let (fused, masks) = self.fuse(&concat, ctx)?;
        let (h, state) = self.temporal.step(&fused, state)?;
        Ok(StepOutput {
            pose: self.head(&h)?,
            masks,
            state,
        }
        .detached_unless(ctx.train))
    }

    /// A window of `t` steps for `b` sequences, inputs batched as `N = b * t` (sequence-major):
    /// pose `(b, t, k)`, masks `(N, ..)`.
    pub fn forward_window(
        &self,
        inputs: &ModelInputs,
        b: usize,
        t: usize,
        state: &TemporalState,
        ctx: &mut ForwardContext,
    ) -> Result<StepOutput> {
        let concat = self.encode(inputs, ctx)?;
        if concat.dim(0)? != b * t {
            return Err(ModelError::Input {
                input: "batch",
                message: format!("{} samples for {b} sequences of {t} steps", concat.dim(0)?),
            });
        }
        let (fused, masks) = self.fuse(&concat, ctx)?;
        let fused = fused.reshape((b, t, fused.dim(1)?))?;
        let (h, state) =
            self.temporal
                .sequence(&fused, state, ctx.train.then_some(&mut *ctx.rng))?;
        Ok(StepOutput {
            pose: self.head(&h)?,
            masks,
            state,
        }
        .detached_unless(ctx.train))
    }
}
