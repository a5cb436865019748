//! `selectfusion generate`: render a synthetic sequence and write it as MCAP.

use super::args::{TopicArgs, create_parent_dir};
use super::progress::frames_bar;
use anyhow::{Context, Result};
use selectfusion::data::Sequence;
use selectfusion::data::mcap::write_sequence_mcap;
use selectfusion::data::synthetic::{SyntheticSpec, World};
use std::path::PathBuf;

/// Render a synthetic sequence (deterministic by seed) and write it as an MCAP file with
/// ROS 2 messages: camera (sensor_msgs/Image), depth, LIDAR (PointCloud2), IMU
/// (sensor_msgs/Imu), ground truth (geometry_msgs/PoseStamped), calibration.
#[derive(clap::Args)]
pub struct GenerateArgs {
    /// Which world: `driving` (KITTI-like town, 10 Hz) or `room` (7-Scenes-like, 30 Hz).
    #[arg(long, value_enum, default_value_t = World::Driving)]
    world: World,
    /// Seed of the world layout, route and sensor noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Number of camera frames.
    #[arg(long, default_value_t = 800)]
    frames: usize,
    /// Camera width in pixels (default: 416 driving, 320 room).
    #[arg(long)]
    width: Option<u32>,
    /// Camera height in pixels (default: 128 driving, 240 room).
    #[arg(long)]
    height: Option<u32>,
    /// Driving: follow a KITTI pose file (e.g. ../shared/data/kitti_poses/05.txt).
    #[arg(long)]
    trajectory: Option<PathBuf>,
    /// Room: which hand-held trajectory through the scene (0, 1, 2, ...).
    #[arg(long, default_value_t = 0)]
    take: u64,
    /// Driving: skip the LIDAR.
    #[arg(long)]
    no_lidar: bool,
    /// Output MCAP file.
    #[arg(long, default_value = "recordings/sequence.mcap")]
    out: PathBuf,
    #[command(flatten)]
    topics: TopicArgs,
}

impl GenerateArgs {
    /// Renders and writes the sequence.
    pub fn run(self) -> Result<()> {
        let Self {
            world,
            seed,
            frames,
            width,
            height,
            trajectory,
            take,
            no_lidar,
            out,
            topics,
        } = self;
        let mut spec = SyntheticSpec::new(world, seed, frames);
        spec.width = width.unwrap_or(spec.width);
        spec.height = height.unwrap_or(spec.height);
        spec.trajectory = trajectory;
        spec.take = take;
        spec.lidar = spec.lidar && !no_lidar;
        let start = std::time::Instant::now();
        let seq = spec.build().context("building the synthetic world")?;
        create_parent_dir(&out)?;
        let pb = frames_bar(seq.frame_count() as u64, "rendering");
        let stats =
            write_sequence_mcap(&seq, &out, &topics.topics(), |n| pb.set_position(n as u64))
                .with_context(|| format!("writing {}", out.display()))?;
        pb.finish_and_clear();
        println!(
            "wrote {}: {} frames, {} IMU samples, {} poses, {:.1} MB in {:.1} s ({})",
            out.display(),
            stats.frames,
            stats.imu,
            stats.poses,
            stats.bytes as f64 / 1e6,
            start.elapsed().as_secs_f64(),
            spec.to_spec_string()
        );
        Ok(())
    }
}
