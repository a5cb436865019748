//! ROS 2 message types as serde structs for CDR, with their schema texts (`ros2msg` encoding,
//! dependencies appended after `===` separators as ROS 2 bag writers do).

use serde::{Deserialize, Serialize};

/// builtin_interfaces/Time.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// From integer nanoseconds (floor division, so negative times stay ordered).
    pub fn from_nanos(t_ns: i64) -> Self {
        Self {
            sec: t_ns.div_euclid(1_000_000_000) as i32,
            nanosec: t_ns.rem_euclid(1_000_000_000) as u32,
        }
    }

    /// To integer nanoseconds.
    pub fn nanos(&self) -> i64 {
        self.sec as i64 * 1_000_000_000 + self.nanosec as i64
    }
}

/// std_msgs/Header.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Capture time.
    pub stamp: Time,
    /// Coordinate frame.
    pub frame_id: String,
}

/// sensor_msgs/Image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RosImage {
    /// Header.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding (`mono8`, `rgb8`, `32FC1`, ...).
    pub encoding: String,
    /// Big-endian pixel data.
    pub is_bigendian: u8,
    /// Row length in bytes.
    pub step: u32,
    /// Pixel bytes.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// sensor_msgs/CompressedImage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RosCompressedImage {
    /// Header.
    pub header: Header,
    /// `jpeg` or `png` (possibly with a prefix such as `rgb8; jpeg compressed bgr8`).
    pub format: String,
    /// Compressed bytes.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// geometry_msgs/Vector3.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RosVector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// geometry_msgs/Quaternion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RosQuaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for RosQuaternion {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// sensor_msgs/Imu.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RosImu {
    /// Header.
    pub header: Header,
    /// Orientation estimate (unused: covariance[0] = -1 marks it absent).
    pub orientation: RosQuaternion,
    /// Orientation covariance.
    pub orientation_covariance: [f64; 9],
    /// Angular velocity, rad/s.
    pub angular_velocity: RosVector3,
    /// Angular velocity covariance.
    pub angular_velocity_covariance: [f64; 9],
    /// Linear acceleration, m/s^2.
    pub linear_acceleration: RosVector3,
    /// Linear acceleration covariance.
    pub linear_acceleration_covariance: [f64; 9],
}

/// sensor_msgs/PointField.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RosPointField {
    /// Field name (`x`, `y`, `z`, `intensity`).
    pub name: String,
    /// Byte offset in a point.
    pub offset: u32,
    /// Datatype code (7 = FLOAT32, 8 = FLOAT64).
    pub datatype: u8,
    /// Element count.
    pub count: u32,
}

/// PointField datatype FLOAT32.
pub const POINT_FIELD_FLOAT32: u8 = 7;
/// PointField datatype FLOAT64.
pub const POINT_FIELD_FLOAT64: u8 = 8;

/// sensor_msgs/PointCloud2.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RosPointCloud2 {
    /// Header.
    pub header: Header,
    /// Rows (1 for unorganised clouds).
    pub height: u32,
    /// Points per row.
    pub width: u32,
    /// Point layout.
    pub fields: Vec<RosPointField>,
    /// Big-endian data.
    pub is_bigendian: bool,
    /// Bytes per point.
    pub point_step: u32,
    /// Bytes per row.
    pub row_step: u32,
    /// Point bytes.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
    /// No invalid points.
    pub is_dense: bool,
}

/// geometry_msgs/Point.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RosPoint {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// geometry_msgs/Pose.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RosPose {
    /// Position.
    pub position: RosPoint,
    /// Orientation.
    pub orientation: RosQuaternion,
}

/// geometry_msgs/PoseStamped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RosPoseStamped {
    /// Header.
    pub header: Header,
    /// Pose of the body in `header.frame_id`.
    pub pose: RosPose,
}

/// sensor_msgs/RegionOfInterest.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RosRegionOfInterest {
    /// x offset.
    pub x_offset: u32,
    /// y offset.
    pub y_offset: u32,
    /// Height.
    pub height: u32,
    /// Width.
    pub width: u32,
    /// Rectify.
    pub do_rectify: bool,
}

/// sensor_msgs/CameraInfo.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RosCameraInfo {
    /// Header.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// `plumb_bob` or empty.
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Intrinsic matrix, row-major.
    pub k: [f64; 9],
    /// Rectification rotation.
    pub r: [f64; 9],
    /// Projection matrix.
    pub p: [f64; 12],
    /// Binning x.
    pub binning_x: u32,
    /// Binning y.
    pub binning_y: u32,
    /// Region of interest.
    pub roi: RosRegionOfInterest,
}

/// geometry_msgs/Transform.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RosTransform {
    /// Translation.
    pub translation: RosVector3,
    /// Rotation.
    pub rotation: RosQuaternion,
}

/// geometry_msgs/TransformStamped: `header.frame_id` from `child_frame_id`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RosTransformStamped {
    /// Header (parent frame).
    pub header: Header,
    /// Child frame.
    pub child_frame_id: String,
    /// `parent_from_child`.
    pub transform: RosTransform,
}

/// tf2_msgs/TFMessage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RosTfMessage {
    /// Transforms.
    pub transforms: Vec<RosTransformStamped>,
}

const SEP: &str =
    "================================================================================\n";

const TIME_MSG: &str = "int32 sec\nuint32 nanosec\n";
const HEADER_MSG: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";

fn with_deps(main: &str, deps: &[(&str, &str)]) -> String {
    let mut s = main.to_string();
    for (name, text) in deps {
        s.push_str(SEP);
        s.push_str(&format!("MSG: {name}\n"));
        s.push_str(text);
    }
    s
}

fn header_deps() -> Vec<(&'static str, &'static str)> {
    vec![
        ("std_msgs/Header", HEADER_MSG),
        ("builtin_interfaces/Time", TIME_MSG),
    ]
}

/// ROS 2 message types this crate reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RosType {
    /// sensor_msgs/msg/Image
    Image,
    /// sensor_msgs/msg/CompressedImage
    CompressedImage,
    /// sensor_msgs/msg/Imu
    Imu,
    /// sensor_msgs/msg/PointCloud2
    PointCloud2,
    /// geometry_msgs/msg/PoseStamped
    PoseStamped,
    /// sensor_msgs/msg/CameraInfo
    CameraInfo,
    /// tf2_msgs/msg/TFMessage
    TfMessage,
}

impl RosType {
    /// The schema name as ROS 2 bags store it.
    pub fn schema_name(self) -> &'static str {
        match self {
            Self::Image => "sensor_msgs/msg/Image",
            Self::CompressedImage => "sensor_msgs/msg/CompressedImage",
            Self::Imu => "sensor_msgs/msg/Imu",
            Self::PointCloud2 => "sensor_msgs/msg/PointCloud2",
            Self::PoseStamped => "geometry_msgs/msg/PoseStamped",
            Self::CameraInfo => "sensor_msgs/msg/CameraInfo",
            Self::TfMessage => "tf2_msgs/msg/TFMessage",
        }
    }

    /// Parses a schema name (with or without the `/msg/` part).
    pub fn from_schema_name(name: &str) -> Option<Self> {
        let norm = name.replace("/msg/", "/");
        [
            Self::Image,
            Self::CompressedImage,
            Self::Imu,
            Self::PointCloud2,
            Self::PoseStamped,
            Self::CameraInfo,
            Self::TfMessage,
        ]
        .into_iter()
        .find(|t| t.schema_name().replace("/msg/", "/") == norm)
    }

    /// The `.msg` definition with its dependencies.
    pub fn schema_text(self) -> String {
        let vec3 = "float64 x\nfloat64 y\nfloat64 z\n";
        let quat = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";
        match self {
            Self::Image => with_deps(
                "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
                &header_deps(),
            ),
            Self::CompressedImage => with_deps(
                "std_msgs/Header header\nstring format\nuint8[] data\n",
                &header_deps(),
            ),
            Self::Imu => {
                let mut deps = header_deps();
                deps.push(("geometry_msgs/Quaternion", quat));
                deps.push(("geometry_msgs/Vector3", vec3));
                with_deps(
                    "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
                    &deps,
                )
            }
            Self::PointCloud2 => {
                let mut deps = header_deps();
                deps.push((
                    "sensor_msgs/PointField",
                    "uint8 INT8=1\nuint8 UINT8=2\nuint8 INT16=3\nuint8 UINT16=4\nuint8 INT32=5\nuint8 UINT32=6\nuint8 FLOAT32=7\nuint8 FLOAT64=8\nstring name\nuint32 offset\nuint8 datatype\nuint32 count\n",
                ));
                with_deps(
                    "std_msgs/Header header\nuint32 height\nuint32 width\nsensor_msgs/PointField[] fields\nbool is_bigendian\nuint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n",
                    &deps,
                )
            }
            Self::PoseStamped => {
                let mut deps = header_deps();
                deps.push((
                    "geometry_msgs/Pose",
                    "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
                ));
                deps.push(("geometry_msgs/Point", vec3));
                deps.push(("geometry_msgs/Quaternion", quat));
                with_deps("std_msgs/Header header\ngeometry_msgs/Pose pose\n", &deps)
            }
            Self::CameraInfo => {
                let mut deps = header_deps();
                deps.push((
                    "sensor_msgs/RegionOfInterest",
                    "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
                ));
                with_deps(
                    "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
                    &deps,
                )
            }
            Self::TfMessage => {
                let mut deps = vec![(
                    "geometry_msgs/TransformStamped",
                    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
                )];
                deps.extend(header_deps());
                deps.push((
                    "geometry_msgs/Transform",
                    "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
                ));
                deps.push(("geometry_msgs/Vector3", vec3));
                deps.push(("geometry_msgs/Quaternion", quat));
                with_deps("geometry_msgs/TransformStamped[] transforms\n", &deps)
            }
        }
    }
}

/// Serialises a message as little-endian CDR with its 4-byte encapsulation header.
pub fn to_cdr<T: Serialize>(msg: &T) -> Result<Vec<u8>, String> {
    cdr::serialize::<_, _, cdr::CdrLe>(msg, cdr::Infinite).map_err(|e| e.to_string())
}

/// Deserialises a CDR message (either endianness, from the encapsulation header).
pub fn from_cdr<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T, String> {
    cdr::deserialize::<T>(bytes).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdr_round_trip_and_string_layout() {
        let msg = RosPoseStamped {
            header: Header {
                stamp: Time::from_nanos(1_500_000_001),
                frame_id: "world".into(),
            },
            pose: RosPose {
                position: RosPoint {
                    x: 1.0,
                    y: 2.0,
                    z: 3.0,
                },
                orientation: RosQuaternion::default(),
            },
        };
        let bytes = to_cdr(&msg).unwrap();
        // Encapsulation header CDR_LE, then sec, nanosec, string length 6 ("world\0").
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        assert_eq!(u32::from_le_bytes(bytes[12..16].try_into().unwrap()), 6);
        let back: RosPoseStamped = from_cdr(&bytes).unwrap();
        assert_eq!(back, msg);
        assert_eq!(back.header.stamp.nanos(), 1_500_000_001);
    }

    #[test]
    fn schema_names_parse_both_spellings() {
        assert_eq!(
            RosType::from_schema_name("sensor_msgs/msg/Imu"),
            Some(RosType::Imu)
        );
        assert_eq!(
            RosType::from_schema_name("sensor_msgs/Imu"),
            Some(RosType::Imu)
        );
        assert_eq!(RosType::from_schema_name("std_msgs/String"), None);
    }
}
