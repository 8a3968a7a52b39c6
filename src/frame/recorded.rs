//! Messages of the input carried to the sinks unchanged, in a type of our own:
//! the frame names no container format, so a source of any kind can fill it
//! and any sink can copy it (the MCAP source and sink convert).

use std::collections::BTreeMap;
use std::sync::Arc;

/// The schema of a recorded channel.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecordedSchema {
    /// Schema id in the input (MCAP: never 0 for a real schema).
    pub id: u16,
    /// Schema name (`sensor_msgs/msg/PointCloud2`, `foxglove.SceneUpdate`).
    pub name: String,
    /// Schema encoding (`ros2msg`, `protobuf`, `jsonschema`).
    pub encoding: String,
    /// Schema definition.
    pub data: Vec<u8>,
}

/// A channel of the input, shared by every message recorded on it.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecordedChannel {
    /// Channel id in the input.
    pub id: u16,
    /// Topic.
    pub topic: String,
    /// Message encoding (`cdr`, `protobuf`, `json`).
    pub message_encoding: String,
    /// Channel metadata as recorded.
    pub metadata: BTreeMap<String, String>,
    /// Its schema, when it has one.
    pub schema: Option<RecordedSchema>,
}

/// One recorded message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordedMessage {
    /// The channel it was recorded on.
    pub channel: Arc<RecordedChannel>,
    /// Sequence number as recorded.
    pub sequence: u32,
    /// Log time, ns.
    pub log_time: u64,
    /// Publish time, ns.
    pub publish_time: u64,
    /// The serialised message.
    pub data: Vec<u8>,
}
