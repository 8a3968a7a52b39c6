//! `mcap-sink`: labelled clouds and boxes written to MCAP, usually together
//! with every channel of the input log.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions, Writer};
use prost::Message as _;

use super::mcap_source::ROLE_KEY;
use super::packed::{encode_labelled, labelled_fields, LabelSource, LABELLED_POINT_STEP};
use super::wire::WireWriter;
use super::{foxglove, ros};
use crate::error::{Error, Result};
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

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Output {
    Labels(bool),
    Boxes(bool),
}

/// Writes labels and boxes per frame; the file is finished in [`Sink::finish`]
/// (the runtime calls it after errors and Ctrl-C too) or, failing that, on drop.
pub struct McapSink {
    path: PathBuf,
    writer: Option<Writer<BufWriter<File>>>,
    options: McapSinkOptions,
    classes: Arc<ClassTable>,
    passthrough_channels: HashMap<(u16, String), u16>,
    output_channels: HashMap<Output, u16>,
    frames: u64,
    buffer: Vec<u8>,
}

impl McapSink {
    /// Create the output file (and its folder).
    pub fn create(path: &Path, options: McapSinkOptions, classes: Arc<ClassTable>) -> Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::file(dir, e))?;
        }
        let file = File::create(path).map_err(|e| Error::file(path, e))?;
        let profile = if options.encoding == OutputEncoding::Ros2 {
            "ros2"
        } else {
            ""
        };
        let writer = WriteOptions::new()
            .compression(options.compression)
            .profile(profile)
            .library(concat!("lidarflow ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| Error::msg(format!("{}: cannot start the MCAP file: {e}", path.display())))?;
        Ok(Self {
            path: path.to_path_buf(),
            writer: Some(writer),
            options,
            classes,
            passthrough_channels: HashMap::new(),
            output_channels: HashMap::new(),
            frames: 0,
            buffer: Vec::new(),
        })
    }

    fn io(&self, e: mcap::McapError) -> Error {
        Error::msg(format!("{}: {e}", self.path.display()))
    }

    fn ros2(&self, frame: &Frame) -> bool {
        match self.options.encoding {
            OutputEncoding::Ros2 => true,
            OutputEncoding::Foxglove => false,
            OutputEncoding::Auto => frame.ecosystem == Ecosystem::Ros2,
        }
    }

    fn output_channel(&mut self, output: Output) -> Result<u16> {
        if let Some(id) = self.output_channels.get(&output) {
            return Ok(*id);
        }
        let (topic, role, schema, schema_encoding, schema_data, message_encoding) = match output {
            Output::Labels(true) => (
                &self.options.labels_topic,
                "labels",
                ros::POINTCLOUD2_ROS2,
                "ros2msg",
                ros::POINTCLOUD2_MSG.as_bytes(),
                "cdr",
            ),
            Output::Labels(false) => (
                &self.options.labels_topic,
                "labels",
                foxglove::POINTCLOUD,
                "protobuf",
                foxglove::POINTCLOUD_DESCRIPTOR,
                "protobuf",
            ),
            Output::Boxes(true) => (
                &self.options.boxes_topic,
                "boxes",
                ros::DETECTION3D_ARRAY,
                "ros2msg",
                ros::DETECTION3D_ARRAY_MSG.as_bytes(),
                "cdr",
            ),
            Output::Boxes(false) => (
                &self.options.boxes_topic,
                "boxes",
                foxglove::SCENE_UPDATE,
                "protobuf",
                foxglove::SCENE_UPDATE_DESCRIPTOR,
                "protobuf",
            ),
        };
        let topic = topic.clone();
        let writer = self.writer.as_mut().expect("writer is open until finish");
        let metadata = BTreeMap::from([(ROLE_KEY.to_string(), role.to_string())]);
        let id = writer
            .add_schema(schema, schema_encoding, schema_data)
            .and_then(|s| writer.add_channel(s, &topic, message_encoding, &metadata))
            .map_err(|e| Error::msg(format!("{}: {e}", self.path.display())))?;
        self.output_channels.insert(output, id);
        Ok(id)
    }

    fn write_message(&mut self, channel_id: u16, frame: &Frame, data: &[u8]) -> Result<()> {
        let header = MessageHeader {
            channel_id,
            sequence: frame.seq as u32,
            log_time: frame.log_time_ns,
            publish_time: frame.log_time_ns,
        };
        let result = self
            .writer
            .as_mut()
            .expect("writer is open until finish")
            .write_to_known_channel(&header, data);
        result.map_err(|e| self.io(e))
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
                    let writer = self.writer.as_mut().expect("writer is open until finish");
                    let schema_id = match &m.channel.schema {
                        Some(s) => writer.add_schema(&s.name, &s.encoding, &s.data),
                        None => Ok(0),
                    };
                    let id = schema_id
                        .and_then(|s| writer.add_channel(s, topic, &m.channel.message_encoding, &m.channel.metadata))
                        .map_err(|e| Error::msg(format!("{}: {e}", self.path.display())))?;
                    self.passthrough_channels.insert(key, id);
                    id
                }
            };
            let header = MessageHeader {
                channel_id: id,
                sequence: m.sequence,
                log_time: m.log_time,
                publish_time: m.publish_time,
            };
            let result = self
                .writer
                .as_mut()
                .expect("writer is open until finish")
                .write_to_known_channel(&header, &m.data);
            result.map_err(|e| self.io(e))?;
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
        let mut buffer = std::mem::take(&mut self.buffer);
        encode_labels(frame, ros2, &mut buffer);
        let labels = self.output_channel(Output::Labels(ros2))?;
        self.write_message(labels, frame, &buffer)?;
        let boxes = &frame.annotations.boxes;
        let encoded = if ros2 {
            ros::write_detection3d_array_cdr(frame.stamp_ns, &frame.frame_id, boxes, &self.classes)
        } else {
            foxglove::scene_update(frame.stamp_ns, &frame.frame_id, boxes, &self.classes).encode_to_vec()
        };
        let channel = self.output_channel(Output::Boxes(ros2))?;
        self.write_message(channel, frame, &encoded)?;
        self.buffer = buffer;
        self.frames += 1;
        Ok(())
    }

    fn finish(&mut self) -> Result<()> {
        if let Some(mut writer) = self.writer.take() {
            writer.finish().map_err(|e| self.io(e))?;
            tracing::info!("{}: finished, {} frames", self.path.display(), self.frames);
        }
        Ok(())
    }

    fn outputs(&self) -> Vec<PathBuf> {
        vec![self.path.clone()]
    }
}
