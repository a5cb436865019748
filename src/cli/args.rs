//! Argument groups shared by several subcommands: how sequences are opened (MCAP topics, the
//! KITTI poses file; on every command that opens one), degradations (wherever a stream is
//! degraded); output-folder creation.

use anyhow::{Context, Result};
use selectfusion::data::mcap::McapTopics;
use selectfusion::data::{OpenOptions, Sequence, open_sequence};
use selectfusion::degrade::{BlurModel, DegradeConfig, Preset, TemporalModel};
use std::path::{Path, PathBuf};

/// MCAP topic names (defaults are what `generate` writes).
#[derive(clap::Args, Clone)]
pub struct TopicArgs {
    /// Camera topic (sensor_msgs/Image or CompressedImage).
    #[arg(long, default_value = "/camera/image_raw")]
    topic_image: String,
    /// Depth topic (sensor_msgs/Image, 32FC1 metres or 16UC1 millimetres).
    #[arg(long, default_value = "/camera/depth/image_raw")]
    topic_depth: String,
    /// LIDAR topic (sensor_msgs/PointCloud2).
    #[arg(long, default_value = "/lidar/points")]
    topic_lidar: String,
    /// IMU topic (sensor_msgs/Imu).
    #[arg(long, default_value = "/imu/data")]
    topic_imu: String,
    /// Ground-truth topic (geometry_msgs/PoseStamped, body pose in the world).
    #[arg(long, default_value = "/ground_truth/pose")]
    topic_pose: String,
}

impl TopicArgs {
    /// The topics as the MCAP reader and writer take them.
    pub fn topics(&self) -> McapTopics {
        let Self {
            topic_image,
            topic_depth,
            topic_lidar,
            topic_imu,
            topic_pose,
        } = self;
        McapTopics {
            image: topic_image.clone(),
            depth: topic_depth.clone(),
            lidar: topic_lidar.clone(),
            imu: topic_imu.clone(),
            pose: topic_pose.clone(),
            ..McapTopics::default()
        }
    }
}

/// How sequences are opened: the same options on every command that opens one.
#[derive(clap::Args, Clone)]
pub struct SequenceArgs {
    /// KITTI odometry: the ground-truth pose file (default ../../poses/XX.txt beside the
    /// sequence folder).
    #[arg(long)]
    kitti_poses: Option<PathBuf>,
    #[command(flatten)]
    topics: TopicArgs,
}

impl SequenceArgs {
    /// The options as [`open_sequence`] takes them.
    pub fn options(&self) -> OpenOptions {
        OpenOptions {
            topics: self.topics.topics(),
            kitti_poses: self.kitti_poses.clone(),
        }
    }
}

/// How a recording logs images.
#[derive(clap::Args, Clone)]
pub struct ImageArgs {
    /// JPEG quality (1-100) of recorded camera images.
    #[arg(long, default_value_t = selectfusion::record::images::DEFAULT_JPEG_QUALITY)]
    jpeg_quality: u8,
    /// Record camera images uncompressed instead of as JPEG (about 10x larger).
    #[arg(long, conflicts_with = "jpeg_quality")]
    raw_images: bool,
    /// Scale of recorded camera images (0.5: half width and height).
    #[arg(long, default_value_t = 1.0)]
    image_scale: f32,
    /// Record depth images too (16-bit millimetres), at this scale (default 0.5).
    #[arg(long, num_args = 0..=1, default_missing_value = "0.5")]
    record_depth: Option<f32>,
}

impl ImageArgs {
    /// The options as the recorder takes them (it checks their ranges).
    pub fn options(&self) -> selectfusion::record::ImageOptions {
        let Self {
            jpeg_quality,
            raw_images,
            image_scale,
            record_depth,
        } = self;
        selectfusion::record::ImageOptions {
            jpeg_quality: (!raw_images).then_some(*jpeg_quality),
            camera_scale: *image_scale,
            depth_scale: *record_depth,
        }
    }
}

/// Sensor degradations (the same flags wherever a stream is degraded).
#[derive(clap::Args, Clone)]
pub struct DegradeArgs {
    /// Degradations as `name=probability[:severity][@first-last]`, comma-separated, e.g.
    /// `occlusion=0.1,imu-noise=0.05:3,blur=1@100-200`. Severity 1-5, 3 = the paper's setting.
    /// Names: occlusion, blur, missing-image, imu-noise, imu-missing, spatial-misalignment,
    /// temporal-misalignment, image-noise, brightness, darkness, frozen-frame, frame-drop,
    /// imu-scale, imu-bias-drift, imu-bias, imu-saturation, imu-dropout, lidar-point-dropout,
    /// lidar-beam-dropout, lidar-noise, depth-holes, depth-noise.
    #[arg(long)]
    degrade: Option<String>,
    /// A named test set: `clean`, `vision` (occlusion, blur, missing images at 10%), `all`
    /// (the paper's seven at 5%), or a degradation name (that type alone at 30%).
    #[arg(long, conflicts_with = "degrade")]
    degrade_preset: Option<Preset>,
    /// A TOML or JSON degradation config file (seed, blur, temporal, [[degradation]] entries).
    #[arg(long, conflicts_with_all = ["degrade", "degrade_preset"])]
    degrade_file: Option<PathBuf>,
    /// Seed of the degradation schedules and draws (default 0; `run` uses its `--seed`).
    #[arg(long)]
    degrade_seed: Option<u64>,
    /// Motion blur model: ego-motion (from the camera's motion) or the authors' box blur.
    #[arg(long, value_enum)]
    blur_model: Option<BlurModel>,
    /// Temporal misalignment model: a real time shift, or the authors' per-sample zeroing.
    #[arg(long, value_enum)]
    temporal_model: Option<TemporalModel>,
}

impl DegradeArgs {
    /// The config, seeded by `--degrade-seed` or else by `default_seed` (a config file keeps
    /// its own seed).
    pub fn config_seeded(&self, default_seed: u64) -> Result<DegradeConfig> {
        let Self {
            degrade,
            degrade_preset,
            degrade_file,
            degrade_seed,
            blur_model,
            temporal_model,
        } = self;
        let seed = degrade_seed.unwrap_or(default_seed);
        let mut cfg = if let Some(path) = degrade_file {
            DegradeConfig::from_file(path)?
        } else if let Some(p) = degrade_preset {
            DegradeConfig::from_preset(*p, seed)
        } else if let Some(d) = degrade {
            DegradeConfig::parse_cli(d, seed)?
        } else {
            DegradeConfig::clean(seed)
        };
        if let Some(b) = blur_model {
            cfg.blur = *b;
        }
        if let Some(t) = temporal_model {
            cfg.temporal = *t;
        }
        Ok(cfg)
    }
}

/// Opens a sequence (path or synthetic spec), naming it in the error.
pub fn open(spec: &str, opts: &OpenOptions) -> Result<Box<dyn Sequence>> {
    open_sequence(spec, opts).with_context(|| format!("opening {spec}"))
}

/// Creates the folder `path` will be written into, if it names one.
pub fn create_parent_dir(path: &Path) -> Result<()> {
    match path.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(dir) => {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))
        }
        None => Ok(()),
    }
}
