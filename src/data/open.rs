//! Opening any supported sequence from a path or a synthetic spec, detecting the format.

use super::mcap::{McapSequence, McapTopics};
use super::synthetic::SyntheticSpec;
use super::{DataError, Result, Sequence};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Options for [`open_sequence`]: the same on every command that opens a sequence, in study
/// configs and in training recipes (`[data.open]`, `[data.open.topics]`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OpenOptions {
    /// MCAP topic names.
    pub topics: McapTopics,
    /// KITTI odometry ground-truth pose file (default `../../poses/XX.txt`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kitti_poses: Option<PathBuf>,
}

impl OpenOptions {
    /// Whether these are the defaults (recipes leave them out when written back).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// Opens `input`: a synthetic spec (`synthetic:driving?seed=3&frames=800`, see
/// [`SyntheticSpec`]), an `.mcap` file, or a folder in EuRoC, KITTI odometry, KITTI raw,
/// TUM RGB-D or 7-Scenes layout. A path may end in `?frames=A-B` for frames A to B only
/// (inclusive, re-indexed from 0; [`super::range::FrameRange`]).
pub fn open_sequence(input: &str, opts: &OpenOptions) -> Result<Box<dyn Sequence>> {
    if input.starts_with("synthetic:") {
        let spec = SyntheticSpec::parse(input)?;
        return Ok(Box::new(spec.build()?));
    }
    if let Some((path, range)) = super::range::split_frame_range(input)? {
        let whole = open_path(path, opts)?;
        return Ok(Box::new(super::range::FrameRange::new(
            whole, range.0, range.1, input,
        )?));
    }
    open_path(input, opts)
}

/// Opens a file or folder, detecting its format.
fn open_path(input: &str, opts: &OpenOptions) -> Result<Box<dyn Sequence>> {
    let path = Path::new(input);
    if !path.exists() {
        return Err(DataError::Missing {
            path: path.to_path_buf(),
            what: "the sequence (no such file or folder)".into(),
        });
    }
    if path.is_file() {
        if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
        {
            return Ok(Box::new(McapSequence::open(path, &opts.topics)?));
        }
        return Err(DataError::Format {
            input: input.into(),
            message: "a file must be an .mcap; other formats are folders".into(),
        });
    }
    if path.join("mav0").is_dir() || path.join("cam0/data.csv").is_file() {
        return Ok(Box::new(super::euroc::EurocSequence::open(path)?));
    }
    if path.join("times.txt").is_file() && path.join("calib.txt").is_file() {
        return Ok(Box::new(super::kitti::KittiOdometrySequence::open(
            path,
            opts.kitti_poses.as_deref(),
        )?));
    }
    if path.join("oxts").is_dir() && path.join("image_02").is_dir() {
        return Ok(Box::new(super::kitti_raw::KittiRawSequence::open(path)?));
    }
    if path.join("rgb.txt").is_file() {
        return Ok(Box::new(super::tum::TumSequence::open(path)?));
    }
    if super::seven_scenes::seven_scenes_color_suffix(path).is_some() {
        return Ok(Box::new(super::seven_scenes::SevenScenesSequence::open(
            path,
        )?));
    }
    Err(DataError::Format {
        input: input.into(),
        message: "not a recognised sequence: expected an .mcap file, a synthetic:... spec, or a \
                  folder in EuRoC (mav0/), KITTI odometry (times.txt + calib.txt), KITTI raw \
                  (oxts/ + image_02/), TUM RGB-D (rgb.txt) or 7-Scenes (frame-000000.color.png or .color.jpg) layout"
            .into(),
    })
}
