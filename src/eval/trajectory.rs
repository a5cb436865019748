//! Trajectories in TUM, KITTI and EuRoC formats.

use super::Result;
use crate::data::text::RepeatedStamps;
use crate::data::{euroc, kitti, tum};
use crate::geometry::{Pose, quaternion_xyzw};
use crate::sensors::PoseStamped;
use std::path::Path;

/// A trajectory file format.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum TrajectoryFormat {
    /// 12 values per line (row-major 3x4), no timestamps: poses pair by index.
    Kitti,
    /// `t tx ty tz qx qy qz qw` (seconds).
    Tum,
    /// `t_ns, px, py, pz, qw, qx, qy, qz, ...` (EuRoC ground-truth csv).
    Euroc,
}

/// Timed (or, for KITTI, indexed) poses `world_from_body`.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Timestamps in nanoseconds (`None` for KITTI files without a times file).
    pub times_ns: Option<Vec<i64>>,
    /// Poses.
    pub poses: Vec<Pose>,
}

impl Trajectory {
    /// From stamped poses.
    pub fn from_stamped(v: &[PoseStamped]) -> Self {
        Self {
            times_ns: Some(v.iter().map(|p| p.t_ns).collect()),
            poses: v.iter().map(|p| p.world_from_body).collect(),
        }
    }

    /// Number of poses.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// No poses.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Path length along the positions, metres.
    pub fn path_length_m(&self) -> f64 {
        self.poses
            .windows(2)
            .map(|w| (w[1].translation.vector - w[0].translation.vector).norm())
            .sum()
    }
}

/// A trajectory as read from its file, with what the file repeats.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryFile {
    /// The poses.
    pub trajectory: Trajectory,
    /// Rows that repeat the previous row's timestamp (TUM and EuRoC files), kept as evo keeps
    /// them.
    pub repeated_stamps: Option<RepeatedStamps>,
}

/// Reads a trajectory as evo 1.38 reads it. `times` (KITTI only) is a file of one timestamp in
/// seconds per line. Rows may repeat the previous row's timestamp: they are kept (and counted
/// in [`TrajectoryFile::repeated_stamps`]), and association treats them as evo does.
pub fn read_trajectory_file(
    path: &Path,
    format: TrajectoryFormat,
    times: Option<&Path>,
) -> Result<TrajectoryFile> {
    let (stamped, repeated_stamps) = match format {
        TrajectoryFormat::Kitti => {
            return Ok(TrajectoryFile {
                trajectory: read_kitti_trajectory(path, times)?,
                repeated_stamps: None,
            });
        }
        TrajectoryFormat::Tum => tum::read_tum_trajectory_keeping_repeats(path)?,
        TrajectoryFormat::Euroc => euroc::read_euroc_pose_csv_keeping_repeats(path)?,
    };
    Ok(TrajectoryFile {
        trajectory: Trajectory::from_stamped(&stamped),
        repeated_stamps,
    })
}

/// Reads a trajectory ([`read_trajectory_file`] without the note on repeated timestamps).
pub fn read_trajectory(
    path: &Path,
    format: TrajectoryFormat,
    times: Option<&Path>,
) -> Result<Trajectory> {
    Ok(read_trajectory_file(path, format, times)?.trajectory)
}

fn read_kitti_trajectory(path: &Path, times: Option<&Path>) -> Result<Trajectory> {
    let poses = kitti::read_kitti_poses(path)?;
    let Some(t) = times else {
        return Ok(Trajectory {
            times_ns: None,
            poses,
        });
    };
    let text = crate::data::text::read_text(t)?;
    let mut v = Vec::new();
    for row in crate::data::text::rows(&text) {
        v.push(row.seconds_as_nanos(t, 0)?);
    }
    if v.len() != poses.len() {
        return Err(crate::data::DataError::Parse {
            path: t.to_path_buf(),
            line: v.len(),
            message: format!(
                "{} timestamps for {} poses in {}",
                v.len(),
                poses.len(),
                path.display()
            ),
        }
        .into());
    }
    Ok(Trajectory {
        times_ns: Some(v),
        poses,
    })
}

/// Writes a trajectory (via a temporary file). TUM and EuRoC need timestamps; KITTI ignores them.
pub fn write_trajectory(path: &Path, traj: &Trajectory, format: TrajectoryFormat) -> Result<()> {
    if format == TrajectoryFormat::Kitti {
        return Ok(kitti::write_kitti_poses(path, &traj.poses)?);
    }
    let times = traj
        .times_ns
        .as_ref()
        .ok_or_else(|| super::EvalError::Empty {
            message: format!("{}: the {format:?} format needs timestamps", path.display()),
        })?;
    let mut text = String::new();
    if format == TrajectoryFormat::Euroc {
        text.push_str("#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []\n");
    } else {
        text.push_str("# timestamp tx ty tz qx qy qz qw\n");
    }
    for (t, p) in times.iter().zip(&traj.poses) {
        let v = p.translation.vector;
        let q = quaternion_xyzw(&p.rotation);
        match format {
            TrajectoryFormat::Euroc => text.push_str(&format!(
                "{t},{},{},{},{},{},{},{}\n",
                v.x, v.y, v.z, q[3], q[0], q[1], q[2]
            )),
            _ => text.push_str(&format!(
                "{}.{:09} {} {} {} {} {} {} {}\n",
                t.div_euclid(1_000_000_000),
                t.rem_euclid(1_000_000_000),
                v.x,
                v.y,
                v.z,
                q[0],
                q[1],
                q[2],
                q[3]
            )),
        }
    }
    Ok(kitti::write_atomically(path, text.as_bytes())?)
}
