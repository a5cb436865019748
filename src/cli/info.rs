//! `selectfusion info`: summarise a sequence in any supported format.

use super::args::{SequenceArgs, open};
use super::progress::frames_bar;
use anyhow::Result;
use selectfusion::data::{Sequence, SequenceSummary};

/// Summarise a sequence in any supported format by reading all of it: frames, rates,
/// duration, path length, sensors, calibration. PATH is an .mcap file, a folder (EuRoC,
/// KITTI odometry, KITTI raw, TUM RGB-D, 7-Scenes) or a spec like `synthetic:driving?seed=1`.
#[derive(clap::Args)]
pub struct InfoArgs {
    /// The sequence.
    path: String,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    open: SequenceArgs,
}

impl InfoArgs {
    /// Reads the sequence and prints its summary.
    pub fn run(self) -> Result<()> {
        let Self {
            path,
            json,
            open: open_args,
        } = self;
        let seq = open(&path, &open_args.options())?;
        let pb = frames_bar(seq.frame_count() as u64, "reading");
        let summary = SequenceSummary::compute(seq.as_ref(), |n| pb.set_position(n as u64))?;
        pb.finish_and_clear();
        if json {
            println!("{}", serde_json::to_string_pretty(&summary)?);
        } else {
            print_summary(&summary, seq.as_ref());
        }
        Ok(())
    }
}

fn print_summary(s: &SequenceSummary, seq: &dyn Sequence) {
    let info = seq.info();
    let opt = |v: Option<f64>, unit: &str| {
        v.map(|v| format!("{v:.2} {unit}"))
            .unwrap_or_else(|| "-".into())
    };
    println!("sequence        {} ({:?})", s.name, s.format);
    println!("source          {}", info.source.display());
    println!(
        "frames          {} ({} images, {} depth, {} LIDAR)",
        s.frames, s.images, s.depth_images, s.lidar_scans
    );
    if let Some([w, h]) = s.image_size {
        println!("image size      {w} x {h} ({:?})", info.sensors.camera);
    }
    println!("camera rate     {}", opt(s.camera_rate_hz, "Hz"));
    println!("duration        {:.2} s", s.duration_secs);
    println!(
        "IMU             {} samples, {} ({:?})",
        s.imu_samples,
        opt(s.imu_rate_hz, "Hz"),
        s.imu
    );
    if let Some(p) = s.mean_lidar_points {
        println!("LIDAR           {p:.0} points per scan");
    }
    println!(
        "ground truth    {} poses, {} of {} frames covered, path {:.1} m",
        s.ground_truth_poses, s.frames_with_ground_truth, s.frames, s.path_length_m
    );
    let cal = &info.calibration;
    if let Some(c) = &cal.camera {
        println!(
            "intrinsics      fx {:.3} fy {:.3} cx {:.3} cy {:.3} ({}x{})",
            c.fx, c.fy, c.cx, c.cy, c.width, c.height
        );
    }
    let t = cal.body_from_camera.translation.vector;
    println!(
        "body_from_camera t = [{:.4}, {:.4}, {:.4}] m",
        t.x, t.y, t.z
    );
    if let Some(l) = &cal.body_from_lidar {
        let t = l.translation.vector;
        println!(
            "body_from_lidar  t = [{:.4}, {:.4}, {:.4}] m",
            t.x, t.y, t.z
        );
    }
}
