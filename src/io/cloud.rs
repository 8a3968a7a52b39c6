//! Which decoder a recorded point cloud needs, chosen by schema name and
//! message encoding, and the decoding itself.

use super::packed::{DecodeOptions, DecodedCloud, PackedField};
use super::{foxglove, ros};
use crate::error::{Error, Result};
use crate::frame::Ecosystem;

/// The point-cloud formats lidarflow reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CloudFormat {
    /// `sensor_msgs/msg/PointCloud2`, `cdr`.
    Ros2,
    /// `sensor_msgs/PointCloud2`, `ros1`.
    Ros1,
    /// `foxglove.PointCloud`, `protobuf`.
    FoxgloveProtobuf,
    /// `foxglove.PointCloud`, `json`.
    FoxgloveJson,
}

/// What `lidarflow` reads, for error messages.
pub const SUPPORTED: &str =
    "sensor_msgs/msg/PointCloud2 (cdr), sensor_msgs/PointCloud2 (ros1), foxglove.PointCloud (protobuf or json)";

/// A decoded cloud message.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CloudMessage {
    /// Header stamp, nanoseconds.
    pub stamp_ns: u64,
    /// Coordinate frame.
    pub frame_id: String,
    /// The message's fields, as declared.
    pub fields: Vec<PackedField>,
    /// The points and label columns.
    pub cloud: DecodedCloud,
}

impl CloudFormat {
    /// The format of a channel, from its schema name and message encoding.
    pub fn detect(schema_name: &str, message_encoding: &str) -> Option<Self> {
        match (schema_name, message_encoding) {
            (ros::POINTCLOUD2_ROS2, "cdr") => Some(Self::Ros2),
            (ros::POINTCLOUD2_ROS1, "ros1") => Some(Self::Ros1),
            (foxglove::POINTCLOUD, "protobuf") => Some(Self::FoxgloveProtobuf),
            (foxglove::POINTCLOUD, "json") => Some(Self::FoxgloveJson),
            _ => None,
        }
    }

    /// Whether a schema name is a point cloud at all (whatever the encoding).
    pub fn is_cloud_schema(schema_name: &str) -> bool {
        matches!(
            schema_name,
            ros::POINTCLOUD2_ROS2 | ros::POINTCLOUD2_ROS1 | foxglove::POINTCLOUD
        )
    }

    /// The ecosystem of the format.
    pub fn ecosystem(self) -> Ecosystem {
        match self {
            Self::Ros2 => Ecosystem::Ros2,
            Self::Ros1 => Ecosystem::Ros1,
            Self::FoxgloveProtobuf | Self::FoxgloveJson => Ecosystem::Foxglove,
        }
    }

    /// Decode one message with the default [`DecodeOptions`]; `label_fields`
    /// are integer columns to read as well.
    pub fn decode(self, data: &[u8], label_fields: &[&str]) -> Result<CloudMessage> {
        self.decode_with(data, label_fields, DecodeOptions::default())
    }

    /// Decode one message; `label_fields` are integer columns to read as well.
    pub fn decode_with(self, data: &[u8], label_fields: &[&str], options: DecodeOptions) -> Result<CloudMessage> {
        match self {
            Self::Ros2 | Self::Ros1 => {
                let msg = if self == Self::Ros2 {
                    ros::parse_pointcloud2_cdr(data)?
                } else {
                    ros::parse_pointcloud2_ros1(data)?
                };
                Ok(CloudMessage {
                    stamp_ns: msg.stamp_ns,
                    frame_id: msg.frame_id.to_string(),
                    cloud: msg.packed.decode_with(label_fields, options)?,
                    fields: msg.packed.fields,
                })
            }
            Self::FoxgloveProtobuf | Self::FoxgloveJson => {
                let msg = if self == Self::FoxgloveProtobuf {
                    foxglove::decode_pointcloud_protobuf(data)?
                } else {
                    foxglove::decode_pointcloud_json(data)?
                };
                let packed = foxglove::packed_view(&msg)?;
                let cloud = packed.decode_with(label_fields, options)?;
                let fields = packed.fields;
                Ok(CloudMessage {
                    stamp_ns: msg.timestamp.map_or(0, |t| t.to_ns()),
                    frame_id: msg.frame_id,
                    cloud,
                    fields,
                })
            }
        }
    }
}

/// Error for a channel whose schema lidarflow does not read.
pub fn unsupported(topic: &str, schema_name: &str, encoding: &str) -> Error {
    Error::Decode(format!(
        "topic '{topic}' has schema '{schema_name}' with encoding '{encoding}'; lidarflow reads {SUPPORTED}"
    ))
}
