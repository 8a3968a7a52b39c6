//! lidarflow's output log: labelled clouds and boxes written to MCAP, usually
//! together with every channel of the input log (the `mcap-sink` operator).

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use mcap::Compression;

use super::labelled::{encode_boxes, encode_labels, BOXES_FOXGLOVE, BOXES_ROS2, LABELS_FOXGLOVE, LABELS_ROS2};
use super::mcap_out::McapOut;
use crate::error::Result;
use crate::frame::{ClassTable, Ecosystem, Frame};

/// Which message family the log is written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputEncoding {
    /// ROS 2 for ROS 2 input, Foxglove otherwise.
    Auto,
    /// `foxglove.PointCloud` + `foxglove.SceneUpdate` (protobuf).
    Foxglove,
    /// `sensor_msgs/msg/PointCloud2` + `vision_msgs/msg/Detection3DArray` (cdr).
    Ros2,
}

/// Options of [`OutputLog`].
#[derive(Debug, Clone)]
pub struct OutputLogOptions {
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

impl Default for OutputLogOptions {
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

/// Writes labels and boxes per frame; the file is finished by [`OutputLog::finish`]
/// (the `mcap-sink` operator calls it after errors and Ctrl-C too) or, failing that, on drop.
pub struct OutputLog {
    out: McapOut,
    options: OutputLogOptions,
    classes: Arc<ClassTable>,
    passthrough_channels: HashMap<(u16, String), u16>,
    frames: u64,
    buffer: Vec<u8>,
}

impl OutputLog {
    /// Create the output file (and its folder).
    pub fn create(path: &Path, options: OutputLogOptions, classes: Arc<ClassTable>) -> Result<Self> {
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

impl OutputLog {
    /// Write one frame: its input's channels (when passed through), labels and boxes.
    pub fn write(&mut self, frame: &Frame) -> Result<()> {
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
        let encoded = encode_boxes(frame, &frame.annotations.boxes, &self.classes, ros2);
        let channel = self.out.channel(
            &self.options.boxes_topic,
            if ros2 { BOXES_ROS2 } else { BOXES_FOXGLOVE },
            Some("boxes"),
        )?;
        self.out.write(channel, seq, t, t, &encoded)?;
        self.frames += 1;
        Ok(())
    }

    /// Make every frame written so far readable from the file now ([`McapOut::sync`]).
    pub fn sync(&mut self) -> Result<()> {
        self.out.sync()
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
