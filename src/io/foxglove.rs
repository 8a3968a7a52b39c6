//! Foxglove schemas: `foxglove.PointCloud` (protobuf and JSON) read and written,
//! `foxglove.SceneUpdate` for boxes and `foxglove.FrameTransform` for poses.
//! Messages are declared here with prost's derive; the descriptor sets MCAP
//! needs ship in `data_schema/foxglove/`.

use base64::Engine;

use super::packed::{Packed, PackedField};
use super::scalar::Scalar;
use super::wire::FramedMessage;
use crate::error::{Error, Result};
use crate::frame::{Box3, ClassTable};

/// Schema name of Foxglove point clouds.
pub const POINTCLOUD: &str = "foxglove.PointCloud";
/// Schema name of Foxglove scene updates.
pub const SCENE_UPDATE: &str = "foxglove.SceneUpdate";
/// Schema name of Foxglove transforms.
pub const FRAME_TRANSFORM: &str = "foxglove.FrameTransform";

/// FileDescriptorSet of `foxglove.PointCloud`.
pub const POINTCLOUD_DESCRIPTOR: &[u8] = include_bytes!("../../data_schema/foxglove/foxglove.PointCloud.bin");
/// FileDescriptorSet of `foxglove.SceneUpdate`.
pub const SCENE_UPDATE_DESCRIPTOR: &[u8] = include_bytes!("../../data_schema/foxglove/foxglove.SceneUpdate.bin");
/// FileDescriptorSet of `foxglove.FrameTransform`.
pub const FRAME_TRANSFORM_DESCRIPTOR: &[u8] = include_bytes!("../../data_schema/foxglove/foxglove.FrameTransform.bin");

/// `google.protobuf.Timestamp`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub struct Timestamp {
    /// Seconds since the epoch.
    #[prost(int64, tag = "1")]
    pub seconds: i64,
    /// Nanoseconds within the second.
    #[prost(int32, tag = "2")]
    pub nanos: i32,
}

impl Timestamp {
    /// From nanoseconds since the epoch.
    pub fn from_ns(ns: u64) -> Self {
        Self {
            seconds: (ns / 1_000_000_000) as i64,
            nanos: (ns % 1_000_000_000) as i32,
        }
    }
    /// To nanoseconds since the epoch.
    pub fn to_ns(self) -> u64 {
        (self.seconds.max(0) as u64) * 1_000_000_000 + self.nanos.max(0) as u64
    }
}

/// `google.protobuf.Duration`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub struct Duration {
    /// Seconds.
    #[prost(int64, tag = "1")]
    pub seconds: i64,
    /// Nanoseconds.
    #[prost(int32, tag = "2")]
    pub nanos: i32,
}

/// `foxglove.Vector3`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub struct Vector3 {
    /// x
    #[prost(double, tag = "1")]
    pub x: f64,
    /// y
    #[prost(double, tag = "2")]
    pub y: f64,
    /// z
    #[prost(double, tag = "3")]
    pub z: f64,
}

/// `foxglove.Quaternion`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub struct Quaternion {
    /// x
    #[prost(double, tag = "1")]
    pub x: f64,
    /// y
    #[prost(double, tag = "2")]
    pub y: f64,
    /// z
    #[prost(double, tag = "3")]
    pub z: f64,
    /// w
    #[prost(double, tag = "4")]
    pub w: f64,
}

/// `foxglove.Pose`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub struct Pose {
    /// Position.
    #[prost(message, optional, tag = "1")]
    pub position: Option<Vector3>,
    /// Orientation.
    #[prost(message, optional, tag = "2")]
    pub orientation: Option<Quaternion>,
}

/// `foxglove.PackedElementField`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct PackedElementField {
    /// Field name.
    #[prost(string, tag = "1")]
    pub name: String,
    /// Byte offset.
    #[prost(fixed32, tag = "2")]
    pub offset: u32,
    /// `NumericType` (UINT8 = 1, INT8 = 2, ... FLOAT64 = 8).
    #[prost(int32, tag = "3")]
    pub r#type: i32,
}

/// `foxglove.PointCloud`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct PointCloud {
    /// Stamp.
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    /// Coordinate frame.
    #[prost(string, tag = "2")]
    pub frame_id: String,
    /// Origin of the cloud in its frame.
    #[prost(message, optional, tag = "3")]
    pub pose: Option<Pose>,
    /// Bytes per point.
    #[prost(fixed32, tag = "4")]
    pub point_stride: u32,
    /// Fields.
    #[prost(message, repeated, tag = "5")]
    pub fields: Vec<PackedElementField>,
    /// Packed points.
    #[prost(bytes = "vec", tag = "6")]
    pub data: Vec<u8>,
}

/// `foxglove.Color`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub struct Color {
    /// Red 0..1.
    #[prost(double, tag = "1")]
    pub r: f64,
    /// Green 0..1.
    #[prost(double, tag = "2")]
    pub g: f64,
    /// Blue 0..1.
    #[prost(double, tag = "3")]
    pub b: f64,
    /// Alpha 0..1.
    #[prost(double, tag = "4")]
    pub a: f64,
}

/// `foxglove.CubePrimitive`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub struct CubePrimitive {
    /// Centre pose.
    #[prost(message, optional, tag = "1")]
    pub pose: Option<Pose>,
    /// Full extents.
    #[prost(message, optional, tag = "2")]
    pub size: Option<Vector3>,
    /// Colour.
    #[prost(message, optional, tag = "3")]
    pub color: Option<Color>,
}

/// `foxglove.KeyValuePair`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct KeyValuePair {
    /// Key.
    #[prost(string, tag = "1")]
    pub key: String,
    /// Value.
    #[prost(string, tag = "2")]
    pub value: String,
}

/// `foxglove.SceneEntity` (the primitives lidarflow uses; others are skipped when read).
#[derive(Clone, PartialEq, prost::Message)]
pub struct SceneEntity {
    /// Stamp.
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    /// Coordinate frame.
    #[prost(string, tag = "2")]
    pub frame_id: String,
    /// Entity id.
    #[prost(string, tag = "3")]
    pub id: String,
    /// Lifetime (zero: until replaced or deleted).
    #[prost(message, optional, tag = "4")]
    pub lifetime: Option<Duration>,
    /// Whether the entity moves with its frame.
    #[prost(bool, tag = "5")]
    pub frame_locked: bool,
    /// Metadata.
    #[prost(message, repeated, tag = "6")]
    pub metadata: Vec<KeyValuePair>,
    /// Cubes.
    #[prost(message, repeated, tag = "8")]
    pub cubes: Vec<CubePrimitive>,
}

/// `foxglove.SceneEntityDeletion`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct SceneEntityDeletion {
    /// Stamp.
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    /// MATCHING_ID = 0, ALL = 1.
    #[prost(int32, tag = "2")]
    pub r#type: i32,
    /// Entity id for MATCHING_ID.
    #[prost(string, tag = "3")]
    pub id: String,
}

/// `foxglove.SceneUpdate`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct SceneUpdate {
    /// Deletions, applied first.
    #[prost(message, repeated, tag = "1")]
    pub deletions: Vec<SceneEntityDeletion>,
    /// Entities.
    #[prost(message, repeated, tag = "2")]
    pub entities: Vec<SceneEntity>,
}

/// `foxglove.FrameTransform`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct FrameTransform {
    /// Stamp.
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    /// Parent frame.
    #[prost(string, tag = "2")]
    pub parent_frame_id: String,
    /// Child frame.
    #[prost(string, tag = "3")]
    pub child_frame_id: String,
    /// Translation of the child in the parent.
    #[prost(message, optional, tag = "4")]
    pub translation: Option<Vector3>,
    /// Rotation of the child in the parent.
    #[prost(message, optional, tag = "5")]
    pub rotation: Option<Quaternion>,
}

fn packed_fields(fields: &[PackedElementField]) -> Result<Vec<PackedField>> {
    fields
        .iter()
        .map(|f| {
            let scalar = Scalar::from_foxglove(f.r#type)
                .ok_or_else(|| Error::Decode(format!("field '{}' has unknown NumericType {}", f.name, f.r#type)))?;
            Ok(PackedField {
                name: f.name.clone(),
                offset: f.offset as usize,
                scalar,
                count: 1,
            })
        })
        .collect()
}

/// The packed view of a decoded foxglove.PointCloud (one row).
pub fn packed_view(cloud: &PointCloud) -> Result<Packed<'_>> {
    let stride = cloud.point_stride as usize;
    if stride == 0 && !cloud.data.is_empty() {
        return Err(Error::Decode("point_stride is 0".into()));
    }
    if stride > 0 && !cloud.data.len().is_multiple_of(stride) {
        return Err(Error::Decode(format!(
            "data is {} bytes, not a multiple of point_stride {stride}",
            cloud.data.len()
        )));
    }
    let width = cloud.data.len().checked_div(stride).unwrap_or(0);
    Ok(Packed {
        fields: packed_fields(&cloud.fields)?,
        point_step: stride,
        row_step: width * stride,
        width,
        height: 1,
        big_endian: false,
        data: &cloud.data,
    })
}

/// Decode a protobuf foxglove.PointCloud.
pub fn decode_pointcloud_protobuf(data: &[u8]) -> Result<PointCloud> {
    <PointCloud as prost::Message>::decode(data)
        .map_err(|e| Error::Decode(format!("invalid foxglove.PointCloud protobuf: {e}")))
}

/// Decode a JSON foxglove.PointCloud (`data` base64, `type` as number or name).
pub fn decode_pointcloud_json(data: &[u8]) -> Result<PointCloud> {
    let bad = |what: &str| Error::Decode(format!("invalid foxglove.PointCloud JSON: {what}"));
    let v: serde_json::Value = serde_json::from_slice(data).map_err(|e| bad(&e.to_string()))?;
    let ts = &v["timestamp"];
    let timestamp = Timestamp {
        seconds: ts["sec"].as_i64().or_else(|| ts["seconds"].as_i64()).unwrap_or(0),
        nanos: ts["nsec"].as_i64().or_else(|| ts["nanos"].as_i64()).unwrap_or(0) as i32,
    };
    let names = [
        "UNKNOWN", "UINT8", "INT8", "UINT16", "INT16", "UINT32", "INT32", "FLOAT32", "FLOAT64",
    ];
    let mut fields = Vec::new();
    for f in v["fields"].as_array().ok_or_else(|| bad("no 'fields' array"))? {
        let r#type = match &f["type"] {
            serde_json::Value::Number(n) => n.as_i64().unwrap_or(0) as i32,
            serde_json::Value::String(s) => names.iter().position(|n| n == s).unwrap_or(0) as i32,
            _ => 0,
        };
        fields.push(PackedElementField {
            name: f["name"].as_str().ok_or_else(|| bad("field without a name"))?.into(),
            offset: f["offset"].as_u64().ok_or_else(|| bad("field without an offset"))? as u32,
            r#type,
        });
    }
    let data = base64::engine::general_purpose::STANDARD
        .decode(v["data"].as_str().ok_or_else(|| bad("no base64 'data'"))?)
        .map_err(|e| bad(&format!("data is not base64: {e}")))?;
    Ok(PointCloud {
        timestamp: Some(timestamp),
        frame_id: v["frame_id"].as_str().unwrap_or_default().into(),
        pose: None,
        point_stride: v["point_stride"].as_u64().ok_or_else(|| bad("no point_stride"))? as u32,
        fields,
        data,
    })
}

/// A foxglove.PointCloud of the given fields; `fill` writes the data.
pub fn pointcloud(
    stamp_ns: u64,
    frame_id: &str,
    fields: &[PackedField],
    stride: usize,
    count: usize,
    fill: impl FnOnce(&mut [u8]),
) -> PointCloud {
    let mut data = vec![0u8; stride * count];
    fill(&mut data);
    PointCloud {
        data,
        ..pointcloud_without_data(stamp_ns, frame_id, fields, stride)
    }
}

/// The encoded foxglove.PointCloud of [`pointcloud`] laid out around its
/// `stride × count` data bytes, to be written in place by
/// [`FramedMessage::write`]. `data` is the message's last field (tag 6), so
/// the head is every other field, then the data's key and length.
pub fn pointcloud_framed(
    stamp_ns: u64,
    frame_id: &str,
    fields: &[PackedField],
    stride: usize,
    count: usize,
) -> FramedMessage {
    use prost::Message as _;
    let body = stride * count;
    let header = pointcloud_without_data(stamp_ns, frame_id, fields, stride);
    let mut head = Vec::with_capacity(header.encoded_len() + 16);
    header.encode(&mut head).expect("a Vec grows as needed");
    // prost leaves an empty bytes field out; so do we, to give the same bytes.
    if body > 0 {
        prost::encoding::encode_key(6, prost::encoding::WireType::LengthDelimited, &mut head);
        prost::encoding::encode_varint(body as u64, &mut head);
    }
    FramedMessage {
        head,
        body,
        tail: Vec::new(),
    }
}

/// Every field of a foxglove.PointCloud but its data.
fn pointcloud_without_data(stamp_ns: u64, frame_id: &str, fields: &[PackedField], stride: usize) -> PointCloud {
    PointCloud {
        timestamp: Some(Timestamp::from_ns(stamp_ns)),
        frame_id: frame_id.into(),
        pose: Some(Pose {
            position: Some(Vector3::default()),
            orientation: Some(Quaternion {
                w: 1.0,
                ..Default::default()
            }),
        }),
        point_stride: stride as u32,
        fields: fields
            .iter()
            .map(|f| PackedElementField {
                name: f.name.clone(),
                offset: f.offset as u32,
                r#type: f.scalar.to_foxglove(),
            })
            .collect(),
        data: Vec::new(),
    }
}

/// Boxes as a scene update: delete everything shown before, then one cube
/// entity per box with class, score and instance in its metadata.
pub fn scene_update(stamp_ns: u64, frame_id: &str, boxes: &[Box3], classes: &ClassTable) -> SceneUpdate {
    let timestamp = Some(Timestamp::from_ns(stamp_ns));
    let entities = boxes
        .iter()
        .enumerate()
        .map(|(i, b)| {
            let class = classes.get(b.class);
            let [r, g, bl] = class.map_or([255, 255, 255], |c| c.color).map(|c| c as f64 / 255.0);
            let q = super::ros::yaw_quaternion(b.yaw);
            let kv = |k: &str, v: String| KeyValuePair {
                key: k.into(),
                value: v,
            };
            SceneEntity {
                timestamp,
                frame_id: frame_id.into(),
                id: format!("box-{i}"),
                lifetime: None,
                frame_locked: false,
                metadata: vec![
                    kv("class", class.map_or("unlabelled".into(), |c| c.name.clone())),
                    kv("class_id", b.class.to_string()),
                    kv("score", format!("{}", b.score)),
                    kv("instance", b.instance.to_string()),
                    kv("yaw", format!("{}", b.yaw)),
                ],
                cubes: vec![CubePrimitive {
                    pose: Some(Pose {
                        position: Some(Vector3 {
                            x: b.center[0] as f64,
                            y: b.center[1] as f64,
                            z: b.center[2] as f64,
                        }),
                        orientation: Some(Quaternion {
                            x: q[0],
                            y: q[1],
                            z: q[2],
                            w: q[3],
                        }),
                    }),
                    size: Some(Vector3 {
                        x: b.size[0] as f64,
                        y: b.size[1] as f64,
                        z: b.size[2] as f64,
                    }),
                    color: Some(Color { r, g, b: bl, a: 0.4 }),
                }],
            }
        })
        .collect();
    SceneUpdate {
        deletions: vec![SceneEntityDeletion {
            timestamp,
            r#type: 1,
            id: String::new(),
        }],
        entities,
    }
}

/// Boxes back from a scene update written by lidarflow (or any cube entities).
pub fn boxes_from_scene_update(update: &SceneUpdate) -> Vec<Box3> {
    let mut out = Vec::new();
    for e in &update.entities {
        let meta = |k: &str| e.metadata.iter().find(|m| m.key == k).map(|m| m.value.as_str());
        for c in &e.cubes {
            let pose = c.pose.unwrap_or_default();
            let p = pose.position.unwrap_or_default();
            let q = pose.orientation.unwrap_or(Quaternion {
                w: 1.0,
                ..Default::default()
            });
            let s = c.size.unwrap_or_default();
            let yaw = meta("yaw")
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z)) as f32);
            out.push(Box3 {
                center: [p.x as f32, p.y as f32, p.z as f32],
                size: [s.x as f32, s.y as f32, s.z as f32],
                yaw,
                class: meta("class_id").and_then(|v| v.parse().ok()).unwrap_or(0),
                score: meta("score").and_then(|v| v.parse().ok()).unwrap_or(1.0),
                instance: meta("instance").and_then(|v| v.parse().ok()).unwrap_or(0),
            });
        }
    }
    out
}
