//! Drive logs: a LiDAR cloud per frame with its ground truth, weak labels and
//! ego pose, as the simulator and the KITTI converter write them and
//! [`McapReader`](super::mcap_reader::McapReader) reads them back.
//!
//! Topics under a prefix (`/sim`, `/kitti`): `{prefix}/velo/pointcloud`
//! (PointCloud2, cdr), `{prefix}/truth/labels` (the MCAP sink's labelled layout
//! with semantic and instance), `{prefix}/truth/boxes` and
//! `{prefix}/truth/ignore` (foxglove.SceneUpdate), `{prefix}/weak_labels`
//! (`lidarflow.WeakLabels`, json) and `/tf` (foxglove.FrameTransform).

use std::path::Path;
use std::sync::Arc;

use prost::Message as _;

use super::foxglove::{self, FrameTransform, Quaternion, Timestamp, Vector3};
use super::labelled::{encode_boxes, LabelledMessage, BOXES_FOXGLOVE, LABELS_ROS2};
use super::mcap_out::{McapOut, Schema};
use super::packed::{LabelSource, PackedField};
use super::ros;
use super::scalar::Scalar;
use super::wire::WireWriter;
use crate::error::Result;
use crate::frame::{ClassTable, Frame};

/// Schema name of weak-label messages.
pub const WEAK_LABELS: &str = "lidarflow.WeakLabels";
const WEAK_LABELS_SCHEMA: Schema = Schema {
    name: WEAK_LABELS,
    encoding: "jsonschema",
    data: include_bytes!("../../data_schema/lidarflow/WeakLabels.schema.json"),
    message_encoding: "json",
};
const TRANSFORM: Schema = Schema {
    name: foxglove::FRAME_TRANSFORM,
    encoding: "protobuf",
    data: foxglove::FRAME_TRANSFORM_DESCRIPTOR,
    message_encoding: "protobuf",
};

/// Writes drive logs; see the module docs.
pub struct DriveLogWriter {
    out: McapOut,
    prefix: String,
    /// The cloud's topic under the prefix.
    cloud_topic: String,
    classes: Arc<ClassTable>,
    frames: u64,
}

/// Where the optional columns sit in a drive log's point record.
#[derive(Default)]
struct OptionalOffsets {
    ring: Option<usize>,
    time: Option<usize>,
    elongation: Option<usize>,
}

/// The cloud's fields: x, y, z, intensity, then the optional columns the
/// frame has, each on a 4-byte boundary; the record's step; the optional offsets.
fn cloud_fields(frame: &Frame) -> (Vec<PackedField>, usize, OptionalOffsets) {
    let f = |name: &str, offset: usize, scalar: Scalar| PackedField {
        name: name.into(),
        offset,
        scalar,
        count: 1,
    };
    let mut fields = vec![
        f("x", 0, Scalar::F32),
        f("y", 4, Scalar::F32),
        f("z", 8, Scalar::F32),
        f("intensity", 12, Scalar::F32),
    ];
    let p = &frame.points;
    let mut step = 16;
    let mut offsets = OptionalOffsets::default();
    let mut add = |present: bool, name: &str, scalar: Scalar| {
        present.then(|| {
            fields.push(f(name, step, scalar));
            step += 4;
            step - 4
        })
    };
    offsets.ring = add(p.ring.is_some(), "ring", Scalar::U16);
    offsets.time = add(p.time.is_some(), "time", Scalar::F32);
    offsets.elongation = add(p.elongation.is_some(), "elongation", Scalar::F32);
    (fields, step, offsets)
}

impl DriveLogWriter {
    /// Create the log at `path` with topics under `prefix`.
    pub fn create(path: &Path, prefix: &str, classes: Arc<ClassTable>) -> Result<Self> {
        let out = McapOut::create(path, Some(mcap::Compression::Zstd), "ros2")?;
        Ok(Self {
            out,
            prefix: prefix.trim_end_matches('/').to_string(),
            cloud_topic: "velo/pointcloud".into(),
            classes,
            frames: 0,
        })
    }

    /// Write the cloud on `{prefix}/{topic}` instead of `{prefix}/velo/pointcloud`.
    pub fn with_cloud_topic(mut self, topic: &str) -> Self {
        self.cloud_topic = topic.trim_matches('/').to_string();
        self
    }

    fn cloud_message(frame: &Frame) -> Vec<u8> {
        let p = &frame.points;
        let (fields, step, at) = cloud_fields(frame);
        let n = p.len();
        let w = WireWriter::cdr(ros::pointcloud2_capacity(fields.len(), step, n));
        ros::write_pointcloud2(w, frame.stamp_ns, &frame.frame_id, &fields, step, n, true, |data| {
            for (i, d) in data.chunks_exact_mut(step).enumerate() {
                d[0..4].copy_from_slice(&p.x[i].to_le_bytes());
                d[4..8].copy_from_slice(&p.y[i].to_le_bytes());
                d[8..12].copy_from_slice(&p.z[i].to_le_bytes());
                d[12..16].copy_from_slice(&p.intensity[i].to_le_bytes());
                if let (Some(ring), Some(o)) = (&p.ring, at.ring) {
                    d[o..o + 2].copy_from_slice(&ring[i].to_le_bytes());
                }
                if let (Some(time), Some(o)) = (&p.time, at.time) {
                    d[o..o + 4].copy_from_slice(&time[i].to_le_bytes());
                }
                if let (Some(elongation), Some(o)) = (&p.elongation, at.elongation) {
                    d[o..o + 4].copy_from_slice(&elongation[i].to_le_bytes());
                }
            }
        })
    }
}

impl DriveLogWriter {
    /// Record one frame: the cloud, its truth, weak labels and ego pose.
    pub fn write(&mut self, frame: &Frame) -> Result<()> {
        let (seq, t) = (frame.seq as u32, frame.log_time_ns);
        let prefix = self.prefix.clone();
        let cloud = Self::cloud_message(frame);
        let id = self
            .out
            .channel(&format!("{prefix}/{}", self.cloud_topic), LABELS_ROS2, None)?;
        self.out.write(id, seq, t, t, &cloud)?;
        if let Some(truth) = &frame.truth {
            // Boxes alone (a Waymo frame without segmentation labels): no labelled cloud of zeros.
            if truth.semantic.is_some() || truth.instance.is_some() {
                let labels = LabelSource {
                    semantic: truth.semantic.as_deref(),
                    instance: truth.instance.as_deref(),
                    cluster: None,
                    segment: None,
                    semantic_score: None,
                };
                let data = LabelledMessage::with_labels(frame, labels, true, true).to_vec();
                let id = self
                    .out
                    .channel(&format!("{prefix}/truth/labels"), LABELS_ROS2, Some("truth-labels"))?;
                self.out.write(id, seq, t, t, &data)?;
            }
            let boxes = encode_boxes(frame, &truth.boxes, &self.classes, false);
            let id = self
                .out
                .channel(&format!("{prefix}/truth/boxes"), BOXES_FOXGLOVE, Some("truth-boxes"))?;
            self.out.write(id, seq, t, t, &boxes)?;
            if !truth.ignore.is_empty() {
                let ignore = encode_boxes(frame, &truth.ignore, &self.classes, false);
                let id = self
                    .out
                    .channel(&format!("{prefix}/truth/ignore"), BOXES_FOXGLOVE, Some("truth-ignore"))?;
                self.out.write(id, seq, t, t, &ignore)?;
            }
        }
        if !frame.weak_labels.is_empty() {
            let json = serde_json::json!({
                "stamp_ns": frame.stamp_ns,
                "frame_id": frame.frame_id,
                "points": frame.weak_labels.iter().map(|w| frame.layout.input_index(w.point)).collect::<Vec<_>>(),
                "classes": frame.weak_labels.iter().map(|w| w.class).collect::<Vec<_>>(),
            });
            let id = self.out.channel(
                &format!("{prefix}/weak_labels"),
                WEAK_LABELS_SCHEMA,
                Some("weak-labels"),
            )?;
            self.out.write(id, seq, t, t, json.to_string().as_bytes())?;
        }
        if let Some(pose) = frame.ego_pose {
            let [x, y, z] = pose.translation;
            let [qx, qy, qz, qw] = pose.rotation;
            let tf = FrameTransform {
                timestamp: Some(Timestamp::from_ns(frame.stamp_ns)),
                parent_frame_id: "world".into(),
                child_frame_id: frame.frame_id.clone(),
                translation: Some(Vector3 { x, y, z }),
                rotation: Some(Quaternion {
                    x: qx,
                    y: qy,
                    z: qz,
                    w: qw,
                }),
            };
            let id = self.out.channel("/tf", TRANSFORM, Some("ego-pose"))?;
            self.out.write(id, seq, t, t, &tf.encode_to_vec())?;
        }
        self.frames += 1;
        Ok(())
    }

    /// Write the summary and close the file; later calls do nothing.
    pub fn finish(&mut self) -> Result<()> {
        self.out.finish()?;
        tracing::info!("{}: finished, {} frames", self.out.path().display(), self.frames);
        Ok(())
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        self.out.path()
    }
}
