//! MCAP files with ROS 2 CDR messages: reading any such bag into a [`Sequence`](super::Sequence)
//! and writing any sequence as one. One ROS message type per struct in `messages`.

pub mod messages;
mod reader;
mod writer;

pub use reader::McapSequence;
pub use writer::{McapWriteStats, write_sequence_mcap};

use serde::{Deserialize, Serialize};

/// Topic names of the sensor streams. Defaults are what `selectfusion generate` writes; when a
/// configured topic is absent, the reader falls back to the only topic of the right type.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct McapTopics {
    /// sensor_msgs/Image or CompressedImage: the camera.
    pub image: String,
    /// sensor_msgs/Image (`32FC1` metres or `16UC1` millimetres): depth.
    pub depth: String,
    /// sensor_msgs/PointCloud2: LIDAR.
    pub lidar: String,
    /// sensor_msgs/Imu.
    pub imu: String,
    /// geometry_msgs/PoseStamped: ground-truth body pose in the world.
    pub pose: String,
    /// sensor_msgs/CameraInfo: intrinsics.
    pub camera_info: String,
    /// tf2_msgs/TFMessage: `body -> camera` and `body -> lidar` extrinsics.
    pub tf_static: String,
}

impl Default for McapTopics {
    fn default() -> Self {
        Self {
            image: "/camera/image_raw".into(),
            depth: "/camera/depth/image_raw".into(),
            lidar: "/lidar/points".into(),
            imu: "/imu/data".into(),
            pose: "/ground_truth/pose".into(),
            camera_info: "/camera/camera_info".into(),
            tf_static: "/tf_static".into(),
        }
    }
}

/// Frame ids used in written headers and transforms.
pub mod frame_ids {
    /// The world frame of ground-truth poses.
    pub const WORLD: &str = "world";
    /// The body (IMU) frame.
    pub const BODY: &str = "body";
    /// The camera optical frame.
    pub const CAMERA: &str = "camera";
    /// The LIDAR frame.
    pub const LIDAR: &str = "lidar";
}
