//! `mcap-sink`: labelled clouds and boxes written to MCAP, usually together
//! with every channel of the input log.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::Compression;
use prost::Message as _;

use super::mcap_out::{McapOut, Schema};
use super::packed::{encode_labelled, labelled_fields, LabelSource, LABELLED_POINT_STEP};
use super::wire::WireWriter;
use super::{foxglove, ros};
use crate::error::Result;
use crate::frame::{ClassTable, Ecosystem, Frame};
use crate::pipeline::{OpSpec, ParamKind, ParamSpec};
use crate::runtime::{NodeBody, Role, Sink};

pub(super) const SPEC: OpSpec = OpSpec {
    name: "mcap-sink",
    role: Role::Sink,
    summary: "Writes per-point labels (semantic u16, instance u32, cluster u32 beside the input's x, y, z, intensity) and boxes to MCAP, with the input log's channels copied through.",
    params: &[
        ParamSpec { name: "path", kind: ParamKind::Path, default: None, doc: "the output MCAP file (its folder is created)" },
        ParamSpec { name: "encoding", kind: ParamKind::Choice(&["auto", "foxglove", "ros2"]), default: Some("\"auto\""), doc: "auto = ROS 2 messages for ROS 2 input, Foxglove schemas otherwise" },
        ParamSpec { name: "labels_topic", kind: ParamKind::Str, default: Some("\"/lidarflow/labels\""), doc: "topic of the labelled clouds" },
        ParamSpec { name: "boxes_topic", kind: ParamKind::Str, default: Some("\"/lidarflow/boxes\""), doc: "topic of the boxes" },
        ParamSpec { name: "passthrough", kind: ParamKind::Bool, default: Some("true"), doc: "copy every channel of the input log" },
        ParamSpec { name: "compression", kind: ParamKind::Choice(&["zstd", "lz4", "none"]), default: Some("\"zstd\""), doc: "chunk compression" },
    ],
    replicable: false,
    build: |p, ctx| {
        let options = McapSinkOptions {
            encoding: match p.str("encoding") {
                "foxglove" => OutputEncoding::Foxglove,
                "ros2" => OutputEncoding::Ros2,
                _ => OutputEncoding::Auto,
            },
            labels_topic: p.str("labels_topic").into(),
            boxes_topic: p.str("boxes_topic").into(),
            passthrough: p.bool("passthrough"),
            compression: match p.str("compression") {
                "lz4" => Some(Compression::Lz4),
                "none" => None,
                _ => Some(Compression::Zstd),
            },
        };
        Ok(NodeBody::Sink(Box::new(McapSink::create(&p.path("path"), options, ctx.classes.clone())?)))
    },
};

/// Which message family the sink writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputEncoding {
    /// ROS 2 for ROS 2 input, Foxglove otherwise.
    Auto,
    /// `foxglove.PointCloud` + `foxglove.SceneUpdate` (protobuf).
    Foxglove,
    /// `sensor_msgs/msg/PointCloud2` + `vision_msgs/msg/Detection3DArray` (cdr).
    Ros2,
}

/// Options of [`McapSink`].
#[derive(Debug, Clone)]
pub struct McapSinkOptions {
    /// Message family.
    pub encoding: OutputEncoding,
    /// Topic of the labelled clouds.
    pub labels_topic: String,
    /// Topic of the boxes.
    pub boxes_topic: String,
    /// Copy the input log's channels.
    pub passthrough: bool,
    /// Chunk compression.
    pub compression: Option<Compression>,
}

impl Default for McapSinkOptions {
    fn default() -> Self {
        Self {
            encoding: OutputEncoding::Auto,
            labels_topic: "/lidarflow/labels".into(),
            boxes_topic: "/lidarflow/boxes".into(),
            passthrough: true,
            compression: Some(Compression::Zstd),
        }
    }
}

/// The schemas of the sink's outputs.
pub const LABELS_ROS2: Schema = Schema {
    name: ros::POINTCLOUD2_ROS2,
    encoding: "ros2msg",
    data: ros::POINTCLOUD2_MSG.as_bytes(),
    message_encoding: "cdr",
};
/// `foxglove.PointCloud` in protobuf.
pub const LABELS_FOXGLOVE: Schema = Schema {
    name: foxglove::POINTCLOUD,
    encoding: "protobuf",
    data: foxglove::POINTCLOUD_DESCRIPTOR,
    message_encoding: "protobuf",
};
/// `vision_msgs/msg/Detection3DArray` in CDR.
pub const BOXES_ROS2: Schema = Schema {
    name: ros::DETECTION3D_ARRAY,
    encoding: "ros2msg",
    data: ros::DETECTION3D_ARRAY_MSG.as_bytes(),
    message_encoding: "cdr",
};
/// `foxglove.SceneUpdate` in protobuf.
pub const BOXES_FOXGLOVE: Schema = Schema {
    name: foxglove::SCENE_UPDATE,
    encoding: "protobuf",
    data: foxglove::SCENE_UPDATE_DESCRIPTOR,
    message_encoding: "protobuf",
};

/// Writes labels and boxes per frame; the file is finished in [`Sink::finish`]
/// (the runtime calls it after errors and Ctrl-C too) or, failing that, on drop.
pub struct McapSink {
    out: McapOut,
    options: McapSinkOptions,
    classes: Arc<ClassTable>,
    passthrough_channels: HashMap<(u16, String), u16>,
    frames: u64,
    buffer: Vec<u8>,
}

impl McapSink {
    /// Create the output file (and its folder).
    pub fn create(path: &Path, options: McapSinkOptions, classes: Arc<ClassTable>) -> Result<Self> {
        let profile = if options.encoding == OutputEncoding::Ros2 {
            "ros2"
        } else {
            ""
        };
        let out = McapOut::create(path, options.compression, profile)?;
        Ok(Self {
            out,
            options,
            classes,
            passthrough_channels: HashMap::new(),
            frames: 0,
            buffer: Vec::new(),
        })
    }

    fn ros2(&self, frame: &Frame) -> bool {
        match self.options.encoding {
            OutputEncoding::Ros2 => true,
            OutputEncoding::Foxglove => false,
            OutputEncoding::Auto => frame.ecosystem == Ecosystem::Ros2,
        }
    }

    fn copy_passthrough(&mut self, frame: &Frame) -> Result<()> {
        for m in &frame.passthrough {
            let topic = &m.channel.topic;
            if *topic == self.options.labels_topic || *topic == self.options.boxes_topic {
                continue; // replaced by this run's output
            }
            let key = (m.channel.id, topic.clone());
            let id = match self.passthrough_channels.get(&key) {
                Some(id) => *id,
                None => {
                    let schema = m
                        .channel
                        .schema
                        .as_ref()
                        .map(|s| (s.name.as_str(), s.encoding.as_str(), &s.data[..]));
                    let id = self
                        .out
                        .add_channel(topic, schema, &m.channel.message_encoding, &m.channel.metadata)?;
                    self.passthrough_channels.insert(key, id);
                    id
                }
            };
            self.out.write(id, m.sequence, m.log_time, m.publish_time, &m.data)?;
        }
        Ok(())
    }
}

/// Encode a frame's labelled cloud in the sink's layout (ROS 2 CDR or Foxglove protobuf).
pub fn encode_labels(frame: &Frame, ros2: bool, out: &mut Vec<u8>) {
    let fields = labelled_fields();
    let n = frame.layout.input_points;
    let labels = LabelSource::predictions(frame);
    out.clear();
    if ros2 {
        let writer = WireWriter::cdr(ros::pointcloud2_capacity(fields.len(), LABELLED_POINT_STEP, n));
        *out = ros::write_pointcloud2(
            writer,
            frame.stamp_ns,
            &frame.frame_id,
            &fields,
            LABELLED_POINT_STEP,
            n,
            frame.layout.kept.is_none(),
            |data| encode_labelled(frame, labels, data),
        );
    } else {
        let cloud = foxglove::pointcloud(
            frame.stamp_ns,
            &frame.frame_id,
            &fields,
            LABELLED_POINT_STEP,
            n,
            |data| encode_labelled(frame, labels, data),
        );
        cloud.encode(out).expect("a Vec grows as needed");
    }
}

impl Sink for McapSink {
    fn write(&mut self, frame: &Frame) -> Result<()> {
        if self.options.passthrough {
            self.copy_passthrough(frame)?;
        }
        let ros2 = self.ros2(frame);
        let (seq, t) = (frame.seq as u32, frame.log_time_ns);
        encode_labels(frame, ros2, &mut self.buffer);
        let labels = self.out.channel(
            &self.options.labels_topic,
            if ros2 { LABELS_ROS2 } else { LABELS_FOXGLOVE },
            Some("labels"),
        )?;
        self.out.write(labels, seq, t, t, &self.buffer)?;
        let boxes = &frame.annotations.boxes;
        let encoded = if ros2 {
            ros::write_detection3d_array_cdr(frame.stamp_ns, &frame.frame_id, boxes, &self.classes)
        } else {
            foxglove::scene_update(frame.stamp_ns, &frame.frame_id, boxes, &self.classes).encode_to_vec()
        };
        let channel = self.out.channel(
            &self.options.boxes_topic,
            if ros2 { BOXES_ROS2 } else { BOXES_FOXGLOVE },
            Some("boxes"),
        )?;
        self.out.write(channel, seq, t, t, &encoded)?;
        self.frames += 1;
        Ok(())
    }

    fn finish(&mut self) -> Result<()> {
        self.out.finish()?;
        tracing::info!("{}: finished, {} frames", self.out.path().display(), self.frames);
        Ok(())
    }

    fn outputs(&self) -> Vec<PathBuf> {
        vec![self.out.path().to_path_buf()]
    }
}
