//! The messages of `lidarflow.EdgeFrame` (`data_schema/lidarflow/edge_frame.proto`)
//! as prost structs: field numbers and types only, no conversion.

use std::collections::BTreeMap;

/// One frame crossing a process edge, with its place in the edge's stream.
#[derive(Clone, PartialEq, prost::Message)]
pub struct EdgeFrame {
    /// Position in the dispatcher's stream, from 0, without gaps (the collector's order).
    #[prost(uint64, tag = "1")]
    pub ticket: u64,
    /// The frame's own sequence number.
    #[prost(uint64, tag = "2")]
    pub seq: u64,
    /// Sensor stamp, ns.
    #[prost(uint64, tag = "3")]
    pub stamp_ns: u64,
    /// Log time, ns.
    #[prost(uint64, tag = "4")]
    pub log_time_ns: u64,
    /// Coordinate frame of the points.
    #[prost(string, tag = "5")]
    pub frame_id: String,
    /// Topic or key of the input.
    #[prost(string, tag = "6")]
    pub topic: String,
    /// 0 Foxglove, 1 ROS 2, 2 ROS 1.
    #[prost(uint32, tag = "7")]
    pub ecosystem: u32,
    /// The working cloud.
    #[prost(message, optional, tag = "8")]
    pub points: Option<Points>,
    /// Map back to the input message's points.
    #[prost(message, optional, tag = "9")]
    pub layout: Option<Layout>,
    /// The weak labels.
    #[prost(message, repeated, tag = "10")]
    pub weak_labels: Vec<Label>,
    /// Ground truth, when known.
    #[prost(message, optional, tag = "11")]
    pub truth: Option<Truth>,
    /// Ego pose, when known.
    #[prost(message, optional, tag = "12")]
    pub ego_pose: Option<PoseMsg>,
    /// What the stages computed.
    #[prost(message, optional, tag = "13")]
    pub annotations: Option<AnnotationsMsg>,
    /// Recorded messages carried to the sinks.
    #[prost(message, repeated, tag = "14")]
    pub passthrough: Vec<Recorded>,
    /// The sensor's position in the points' frame (x, y, z); empty = the origin.
    #[prost(float, repeated, tag = "15")]
    pub sensor_origin: Vec<f32>,
}

/// Point columns (f32 LE, ring u16 LE, rgba u32 LE).
#[derive(Clone, PartialEq, prost::Message)]
pub struct Points {
    /// X, f32 LE.
    #[prost(bytes = "vec", tag = "1")]
    pub x: Vec<u8>,
    /// Y, f32 LE.
    #[prost(bytes = "vec", tag = "2")]
    pub y: Vec<u8>,
    /// Z, f32 LE.
    #[prost(bytes = "vec", tag = "3")]
    pub z: Vec<u8>,
    /// Intensity, f32 LE.
    #[prost(bytes = "vec", tag = "4")]
    pub intensity: Vec<u8>,
    /// Ring, u16 LE.
    #[prost(bytes = "vec", optional, tag = "5")]
    pub ring: Option<Vec<u8>>,
    /// Time offset, f32 LE.
    #[prost(bytes = "vec", optional, tag = "6")]
    pub time: Option<Vec<u8>>,
    /// Colour 0xRRGGBBAA, u32 LE.
    #[prost(bytes = "vec", optional, tag = "7")]
    pub rgba: Option<Vec<u8>>,
    /// Pulse elongation, f32 LE.
    #[prost(bytes = "vec", optional, tag = "8")]
    pub elongation: Option<Vec<u8>>,
}

/// [`InputLayout`] on the wire.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Layout {
    /// Points of the input message.
    #[prost(uint32, tag = "1")]
    pub input_points: u32,
    /// Input index of each working point, u32 LE; absent = identity.
    #[prost(bytes = "vec", optional, tag = "2")]
    pub kept: Option<Vec<u8>>,
    /// Dropped points' x, y, z, intensity, f32 LE.
    #[prost(bytes = "vec", tag = "3")]
    pub dropped: Vec<u8>,
    /// After voxel downsampling: the working point standing for each point
    /// before it, u32 LE ([`crate::frame::VoxelMap::stands_for`]).
    #[prost(bytes = "vec", optional, tag = "4")]
    pub voxel_stands_for: Option<Vec<u8>>,
    /// The cloud before voxel downsampling: its x, then y, z and intensity
    /// columns, f32 LE.
    #[prost(bytes = "vec", tag = "5")]
    pub voxel_before: Vec<u8>,
}

/// A weak label.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Label {
    /// Working point index.
    #[prost(uint32, tag = "1")]
    pub point: u32,
    /// Class id.
    #[prost(uint32, tag = "2")]
    pub class: u32,
}

/// An oriented box.
#[derive(Clone, PartialEq, prost::Message)]
pub struct BoxMsg {
    /// Centre x, y, z.
    #[prost(float, repeated, tag = "1")]
    pub center: Vec<f32>,
    /// Full extents.
    #[prost(float, repeated, tag = "2")]
    pub size: Vec<f32>,
    /// Yaw about +z.
    #[prost(float, tag = "3")]
    pub yaw: f32,
    /// Class id.
    #[prost(uint32, tag = "4")]
    pub class: u32,
    /// Confidence.
    #[prost(float, tag = "5")]
    pub score: f32,
    /// Instance id.
    #[prost(uint32, tag = "6")]
    pub instance: u32,
}

/// [`GroundTruth`] on the wire.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Truth {
    /// Semantic class per point, u16 LE.
    #[prost(bytes = "vec", optional, tag = "1")]
    pub semantic: Option<Vec<u8>>,
    /// Instance per point, u32 LE.
    #[prost(bytes = "vec", optional, tag = "2")]
    pub instance: Option<Vec<u8>>,
    /// Object boxes.
    #[prost(message, repeated, tag = "3")]
    pub boxes: Vec<BoxMsg>,
    /// Ignore regions.
    #[prost(message, repeated, tag = "4")]
    pub ignore: Vec<BoxMsg>,
}

/// [`Pose`] on the wire.
#[derive(Clone, PartialEq, prost::Message)]
pub struct PoseMsg {
    /// Translation.
    #[prost(double, repeated, tag = "1")]
    pub translation: Vec<f64>,
    /// Rotation quaternion x, y, z, w.
    #[prost(double, repeated, tag = "2")]
    pub rotation: Vec<f64>,
}

/// [`KnnGraph`] on the wire.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Knn {
    /// Neighbours per point.
    #[prost(uint32, tag = "1")]
    pub k: u32,
    /// Indices, u32 LE.
    #[prost(bytes = "vec", tag = "2")]
    pub indices: Vec<u8>,
    /// Squared distances, f32 LE.
    #[prost(bytes = "vec", tag = "3")]
    pub sq_dists: Vec<u8>,
}

/// Every cluster's [`ClusterStats`] as columns (LE), one entry per cluster:
/// a frame holds tens of thousands of clusters, too many for a message each.
#[derive(Clone, PartialEq, prost::Message)]
pub struct ClusterColumns {
    /// Points, u32.
    #[prost(bytes = "vec", tag = "1")]
    pub size: Vec<u8>,
    /// Mean position, 3 × f32.
    #[prost(bytes = "vec", tag = "2")]
    pub centroid: Vec<u8>,
    /// AABB minimum, 3 × f32.
    #[prost(bytes = "vec", tag = "3")]
    pub min: Vec<u8>,
    /// AABB maximum, 3 × f32.
    #[prost(bytes = "vec", tag = "4")]
    pub max: Vec<u8>,
    /// PCA standard deviations, 3 × f32.
    #[prost(bytes = "vec", tag = "5")]
    pub principal_sd: Vec<u8>,
    /// Mean intensity, f32.
    #[prost(bytes = "vec", tag = "6")]
    pub mean_intensity: Vec<u8>,
    /// Mean normal, 3 × f32.
    #[prost(bytes = "vec", tag = "7")]
    pub mean_normal: Vec<u8>,
    /// Weak-label class, u16.
    #[prost(bytes = "vec", tag = "8")]
    pub label: Vec<u8>,
}

/// [`Annotations`] on the wire; per-point columns as LE bytes.
#[derive(Clone, PartialEq, prost::Message)]
pub struct AnnotationsMsg {
    /// Neighbour graph (only when the edge carries it).
    #[prost(message, optional, tag = "1")]
    pub knn: Option<Knn>,
    /// Normals, 3 × f32 LE per point.
    #[prost(bytes = "vec", optional, tag = "2")]
    pub normals: Option<Vec<u8>>,
    /// Curvature, f32 LE.
    #[prost(bytes = "vec", optional, tag = "3")]
    pub curvature: Option<Vec<u8>>,
    /// Surface flags, u8.
    #[prost(bytes = "vec", optional, tag = "4")]
    pub surface_flags: Option<Vec<u8>>,
    /// Cluster id, u32 LE.
    #[prost(bytes = "vec", optional, tag = "5")]
    pub cluster: Option<Vec<u8>>,
    /// Cluster statistics.
    #[prost(message, optional, tag = "6")]
    pub clusters: Option<ClusterColumns>,
    /// Pseudo labels, u16 LE.
    #[prost(bytes = "vec", optional, tag = "7")]
    pub pseudo_labels: Option<Vec<u8>>,
    /// Segment id, u32 LE.
    #[prost(bytes = "vec", optional, tag = "8")]
    pub segment: Option<Vec<u8>>,
    /// Semantic class, u16 LE.
    #[prost(bytes = "vec", optional, tag = "9")]
    pub semantic: Option<Vec<u8>>,
    /// Semantic score, f32 LE.
    #[prost(bytes = "vec", optional, tag = "10")]
    pub semantic_score: Option<Vec<u8>>,
    /// Instance id, u32 LE.
    #[prost(bytes = "vec", optional, tag = "11")]
    pub instance: Option<Vec<u8>>,
    /// Predicted boxes.
    #[prost(message, repeated, tag = "12")]
    pub boxes: Vec<BoxMsg>,
    /// Statistics of the merged segments.
    #[prost(message, optional, tag = "13")]
    pub segments: Option<ClusterColumns>,
}

/// A recorded MCAP message with its channel and schema.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Recorded {
    /// Channel id in the input log.
    #[prost(uint32, tag = "1")]
    pub channel_id: u32,
    /// Channel topic.
    #[prost(string, tag = "2")]
    pub topic: String,
    /// Channel message encoding.
    #[prost(string, tag = "3")]
    pub message_encoding: String,
    /// Channel metadata.
    #[prost(btree_map = "string, string", tag = "4")]
    pub metadata: BTreeMap<String, String>,
    /// Schema id (0 = no schema).
    #[prost(uint32, tag = "5")]
    pub schema_id: u32,
    /// Schema name.
    #[prost(string, tag = "6")]
    pub schema_name: String,
    /// Schema encoding.
    #[prost(string, tag = "7")]
    pub schema_encoding: String,
    /// Schema data.
    #[prost(bytes = "vec", tag = "8")]
    pub schema_data: Vec<u8>,
    /// Message sequence.
    #[prost(uint32, tag = "9")]
    pub sequence: u32,
    /// Log time, ns.
    #[prost(uint64, tag = "10")]
    pub log_time: u64,
    /// Publish time, ns.
    #[prost(uint64, tag = "11")]
    pub publish_time: u64,
    /// Message data.
    #[prost(bytes = "vec", tag = "12")]
    pub data: Vec<u8>,
}
