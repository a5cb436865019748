//! Model configuration (serde) and the `paper` / `compact` presets.

use super::flownet::FlowNetConfig;
use super::fusion::Fusion;
use super::imu_lstm::ImuEncoderConfig;
use super::resnet::ResNetConfig;
use super::temporal::TemporalConfig;
use serde::{Deserialize, Serialize};

/// The estimation task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Task {
    /// Visual-inertial odometry: image pair + IMU window -> relative pose.
    Vio,
    /// LIDAR-visual odometry: image pair + range-image pair -> relative pose.
    Lvo,
    /// RGB-depth relocalization: RGB + depth -> absolute pose.
    Reloc,
}

/// A sensor modality.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Modality {
    /// Stacked image pair (FlowNetS).
    Visual,
    /// IMU window (BiLSTM).
    Inertial,
    /// Stacked range-image pair (FlowNetS).
    Lidar,
    /// RGB image (ResNet18).
    Rgb,
    /// Depth image (ResNet18, 1 channel).
    Depth,
}

impl Modality {
    /// Name in metrics and recordings.
    pub fn name(self) -> &'static str {
        match self {
            Self::Visual => "visual",
            Self::Inertial => "inertial",
            Self::Lidar => "lidar",
            Self::Rgb => "rgb",
            Self::Depth => "depth",
        }
    }

    /// Tensor-name prefixes of this modality's encoder (the authors' module names).
    pub fn encoder_prefixes(self) -> &'static [&'static str] {
        match self {
            Self::Visual => &["flownet.", "fc_flownet."],
            Self::Lidar => &["lidar_flownet.", "fc_lidar_flownet."],
            Self::Inertial => &["rec_imu."],
            Self::Rgb => &["rgb_resnet."],
            Self::Depth => &["depth_resnet."],
        }
    }

    /// Tensor-name prefix of the encoder's last linear layer (the projection to the feature
    /// dimension), where it has one.
    pub fn projection_prefix(self) -> Option<&'static str> {
        match self {
            Self::Visual => Some("fc_flownet."),
            Self::Lidar => Some("fc_lidar_flownet."),
            Self::Inertial => None,
            Self::Rgb => Some("rgb_resnet.fc."),
            Self::Depth => Some("depth_resnet.fc."),
        }
    }
}

impl Task {
    /// The two modalities, in the order their features are concatenated (`[a1; a2]`).
    pub fn modalities(self) -> [Modality; 2] {
        match self {
            Self::Vio => [Modality::Visual, Modality::Inertial],
            Self::Lvo => [Modality::Visual, Modality::Lidar],
            Self::Reloc => [Modality::Rgb, Modality::Depth],
        }
    }

    /// Name used in model file names.
    pub fn name(self) -> &'static str {
        match self {
            Self::Vio => "vio",
            Self::Lvo => "lvo",
            Self::Reloc => "reloc",
        }
    }
}

/// What the network fuses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "type", content = "value")]
pub enum ModelKind {
    /// Both modalities through a fusion function.
    Fused(Fusion),
    /// One modality alone with the same trunk (the paper's single-modality baselines).
    Single(Modality),
}

impl ModelKind {
    /// `direct`, `soft`, `hard`, or the modality name (metrics' `fusion` field).
    pub fn name(self) -> &'static str {
        match self {
            Self::Fused(f) => f.name(),
            Self::Single(Modality::Visual) => "vision",
            Self::Single(Modality::Inertial) => "imu",
            Self::Single(m) => m.name(),
        }
    }

    /// Whether the model applies masks (soft and hard fusion), i.e. has selection rates.
    pub fn has_mask(self) -> bool {
        matches!(self, Self::Fused(Fusion::Soft | Fusion::Hard))
    }
}

/// Hard-mask behaviour at inference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HardInference {
    /// Gumbel noise is sampled at inference too, with the final temperature (authors' code).
    #[default]
    Sample,
    /// Deterministic: keep where the keep logit wins, no noise.
    Argmax,
}

/// The hard mask's class scores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HardLogits {
    /// `ReLU(FC(ReLU(FC(x))))`, used directly as logits (the paper and the authors' code). A
    /// feature whose two scores are both clipped to 0 is a fair coin: sampled, it is noise;
    /// its gradient is zero, so it stays that way.
    #[default]
    Relu,
    /// The same without the last ReLU: scores are never clipped (an option of ours).
    Linear,
}

/// How the relocalization loss compares quaternions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum QuaternionLoss {
    /// `L1(q_gt - q / |q|)` with the target on the `qw >= 0` hemisphere (the paper). A heading
    /// that crosses the hemisphere's edge (`qw = 0`, half a turn from the world's x axis for a
    /// level camera) flips the target's sign, a jump the network cannot regress.
    #[default]
    Paper,
    /// `min(L1(q_gt - q / |q|), L1(q_gt + q / |q|))` per pose: q and -q are the same rotation,
    /// so the loss has no edge (an option of ours).
    SignInvariant,
}

/// A named size preset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// The paper's sizes: 256x512 input, FlowNetS widths, 512-dimensional fused features.
    Paper,
    /// Narrow encoders at 64x192 (odometry) / 64x64 (relocalization), trainable on 2 cores.
    Compact,
}

/// One modality's encoder configuration (see [`ModelConfig::encoder`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EncoderConfig<'a> {
    /// FlowNetS over a stacked image or range-image pair.
    FlowNet(&'a FlowNetConfig),
    /// BiLSTM over an IMU window.
    Imu(&'a ImuEncoderConfig),
    /// ResNet18 over one RGB or depth image.
    ResNet(&'a ResNetConfig),
}

impl EncoderConfig<'_> {
    /// Dimension of the features it outputs.
    pub fn feature_dim(self) -> usize {
        match self {
            Self::FlowNet(c) => c.feature_dim,
            Self::Imu(c) => c.output_dim(),
            Self::ResNet(c) => c.feature_dim,
        }
    }

    /// Shape of one input, without the batch: `[channels, height, width]` for images,
    /// `[samples, values per sample]` for IMU windows.
    pub fn input_shape(self) -> Vec<usize> {
        match self {
            Self::FlowNet(c) => vec![c.in_channels, c.height, c.width],
            Self::Imu(c) => vec![c.window, c.input_dim],
            Self::ResNet(c) => vec![c.in_channels, c.height, c.width],
        }
    }
}

/// The whole network configuration, stored beside the weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Task.
    pub task: Task,
    /// Fusion function or single modality.
    pub kind: ModelKind,
    /// Preset it was built from.
    pub preset: Preset,
    /// Image (and range-image) encoder for odometry tasks.
    pub flownet: FlowNetConfig,
    /// LIDAR encoder (LVO): a FlowNetS over stacked range images.
    pub lidar_flownet: FlowNetConfig,
    /// IMU encoder (VIO).
    pub imu: ImuEncoderConfig,
    /// RGB encoder (relocalization).
    pub rgb_resnet: ResNetConfig,
    /// Depth encoder (relocalization).
    pub depth_resnet: ResNetConfig,
    /// Temporal model.
    pub temporal: TemporalConfig,
    /// Gumbel-softmax temperature used at inference (training anneals 1.0 -> this).
    pub temperature: f64,
    /// Hard-mask inference mode.
    pub hard_inference: HardInference,
    /// Hard-mask class scores (configs written before this option read as `relu`).
    #[serde(default)]
    pub hard_logits: HardLogits,
    /// Rotation loss weight for odometry (`MSE(t) + w * MSE(r)`; paper 100).
    pub rotation_loss_weight: f64,
    /// Quaternion loss weight for relocalization (`L1(p) + w * L1(q)`; paper 10).
    pub quaternion_loss_weight: f64,
    /// How the relocalization loss compares quaternions (configs written before this option
    /// read as the paper's).
    #[serde(default)]
    pub quaternion_loss: QuaternionLoss,
    /// Seed of inference-time Gumbel noise.
    pub seed: u64,
    /// The LIDAR layout (beams, vertical field of view, columns) range images are projected
    /// with: the training data's. Configs written before this field read as the 32-beam layout
    /// of the synthetic driving world they were trained on.
    #[serde(default = "hdl32")]
    pub lidar_layout: crate::sensors::RangeProjection,
}

fn hdl32() -> crate::sensors::RangeProjection {
    crate::sensors::RangeProjection::HDL32
}

impl ModelConfig {
    /// A preset configuration.
    pub fn preset(preset: Preset, task: Task, kind: ModelKind) -> Self {
        let (flownet, lidar_flownet, imu, rgb, depth, temporal) = match preset {
            Preset::Paper => (
                FlowNetConfig::paper(6, 256, 512, 256),
                FlowNetConfig::paper(2, 64, 1024, 256),
                ImuEncoderConfig {
                    input_dim: 6,
                    hidden_dim: 128,
                    layers: 2,
                    window: 11,
                    dropout: 0.2,
                    input_scale: [1.0, 1.0],
                },
                ResNetConfig::resnet18(3, 224, 224, 256),
                ResNetConfig::resnet18(1, 224, 224, 256),
                TemporalConfig {
                    input_dim: 512,
                    hidden_dim: 512,
                    layers: 2,
                    dropout: 0.2,
                    input_dropout: 0.0,
                },
            ),
            Preset::Compact => (
                FlowNetConfig::compact(6, 64, 192, 64),
                FlowNetConfig::compact(2, 32, 512, 64),
                ImuEncoderConfig {
                    input_dim: 6,
                    hidden_dim: 32,
                    layers: 2,
                    window: 11,
                    dropout: 0.2,
                    input_scale: [1.0 / 9.81, 3.0],
                },
                ResNetConfig::compact(3, 64, 64, 64),
                ResNetConfig::compact(1, 64, 64, 64),
                TemporalConfig {
                    input_dim: 128,
                    hidden_dim: 128,
                    layers: 2,
                    dropout: 0.2,
                    input_dropout: 0.0,
                },
            ),
        };
        let mut cfg = Self {
            task,
            kind,
            preset,
            flownet,
            lidar_flownet,
            imu,
            rgb_resnet: rgb,
            depth_resnet: depth,
            temporal,
            temperature: 0.5,
            hard_inference: HardInference::Sample,
            hard_logits: HardLogits::Relu,
            rotation_loss_weight: 100.0,
            quaternion_loss_weight: 10.0,
            quaternion_loss: QuaternionLoss::Paper,
            seed: 0,
            lidar_layout: crate::sensors::RangeProjection::HDL32,
        };
        cfg.temporal.input_dim = cfg.fused_dim();
        cfg
    }

    /// The config of a modality's encoder: the one place that maps modalities to encoders.
    pub fn encoder(&self, m: Modality) -> EncoderConfig<'_> {
        match m {
            Modality::Visual => EncoderConfig::FlowNet(&self.flownet),
            Modality::Lidar => EncoderConfig::FlowNet(&self.lidar_flownet),
            Modality::Inertial => EncoderConfig::Imu(&self.imu),
            Modality::Rgb => EncoderConfig::ResNet(&self.rgb_resnet),
            Modality::Depth => EncoderConfig::ResNet(&self.depth_resnet),
        }
    }

    /// Feature dimension of a modality's encoder.
    pub fn feature_dim(&self, m: Modality) -> usize {
        self.encoder(m).feature_dim()
    }

    /// Modalities the network reads, in concatenation order.
    pub fn modalities(&self) -> Vec<Modality> {
        match self.kind {
            ModelKind::Fused(_) => self.task.modalities().to_vec(),
            ModelKind::Single(m) => vec![m],
        }
    }

    /// Each modality's columns in the concatenated features, in concatenation order.
    pub fn feature_ranges(&self) -> Vec<(Modality, std::ops::Range<usize>)> {
        let mut offset = 0;
        self.modalities()
            .into_iter()
            .map(|m| {
                let d = self.feature_dim(m);
                offset += d;
                (m, offset - d..offset)
            })
            .collect()
    }

    /// Width of the (fused) feature fed to the temporal model.
    pub fn fused_dim(&self) -> usize {
        self.modalities().iter().map(|m| self.feature_dim(*m)).sum()
    }

    /// The shipped-model name `<task>-<kind>` (e.g. `vio-hard`).
    pub fn name(&self) -> String {
        format!("{}-{}", self.task.name(), self.kind.name())
    }
}
