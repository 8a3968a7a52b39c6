//! Frames from an MCAP log: each point cloud with the log's truth, weak labels,
//! ego pose and lidarflow's earlier outputs read back into it, and every other
//! message of the log carried along for an output log to copy.
//!
//! Files with a summary are read through the chunk index (only the chunks in
//! use are in memory; the frame count is known up front); files without one
//! (still being written, truncated) are streamed linearly.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::{Channel, Message, Summary};

pub use super::mcap_feed::read_summary;
use super::mcap_feed::{usable_summary, Feed};

use super::cloud::{unsupported, CloudFormat, CloudMessage};
use super::foxglove;
use super::packed::DecodeOptions;
use super::tf::TfTree;
use crate::error::{Error, Result};
use crate::frame::{Annotations, ClassTable, Frame, GroundTruth, RecordedChannel, RecordedMessage, RecordedSchema};

/// What [`McapReader`] reads of a log.
#[derive(Debug, Clone)]
pub struct ReadOptions {
    /// Cloud topics to process; empty = every point-cloud topic but truth and our outputs.
    pub topics: Vec<String>,
    /// First log time, ns.
    pub start: u64,
    /// Log time to stop before, ns.
    pub end: u64,
    /// Start again at the end.
    pub looping: bool,
    /// Keep points at exactly (0, 0, 0) (by default they are no-returns: out of the working cloud).
    pub keep_no_returns: bool,
    /// How far apart, ns, a truth or annotation message and a cloud may be and
    /// still belong together: header stamps are compared where both carry one,
    /// log times otherwise.
    pub match_tolerance_ns: u64,
    /// The sensor's frame (`velodyne`, `lidar_top`): where it sits in each
    /// cloud's frame is looked up in the log's `/tf_static` and `/tf`; empty =
    /// the sensor is at the cloud's origin.
    pub sensor_frame: String,
    /// The sensor's position in the clouds' coordinates, given outright
    /// (overrides `sensor_frame`).
    pub sensor_origin: Option<[f32; 3]>,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            topics: Vec::new(),
            start: 0,
            end: u64::MAX,
            looping: false,
            keep_no_returns: false,
            match_tolerance_ns: DEFAULT_MATCH_TOLERANCE_NS,
            sensor_frame: String::new(),
            sensor_origin: None,
        }
    }
}

/// Default of [`ReadOptions::match_tolerance_ns`]: 5 ms, a twentieth of a
/// 10 Hz sweep, so a truth message a recorder stamped a few µs after its cloud
/// still belongs to it and never to the neighbouring sweep.
pub const DEFAULT_MATCH_TOLERANCE_NS: u64 = 5_000_000;

/// Channel metadata key lidarflow uses to mark its own and truth channels.
pub const ROLE_KEY: &str = "lidarflow.role";

/// What a channel means to the source.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ChannelRole {
    /// Clouds to process.
    Process(CloudFormat),
    /// Labelled truth clouds (semantic, instance).
    TruthCloud(CloudFormat),
    /// Truth boxes (foxglove.SceneUpdate).
    TruthBoxes,
    /// Regions ignored in evaluation (foxglove.SceneUpdate).
    TruthIgnore,
    /// Weak labels (`lidarflow.WeakLabels`, json).
    WeakLabels,
    /// Poses (foxglove.FrameTransform); the one whose child is the cloud's frame is the ego pose.
    Pose,
    /// Coordinate frames (`tf2_msgs/TFMessage` on `/tf` or `/tf_static`).
    Tf {
        /// ROS 1 serialisation (else CDR).
        ros1: bool,
    },
    /// lidarflow's labelled output clouds.
    OwnCloud(CloudFormat),
    /// lidarflow's output boxes (foxglove.SceneUpdate).
    OwnBoxes,
    /// lidarflow's output boxes as ROS 2 `vision_msgs/msg/Detection3DArray`.
    OwnDetections,
    /// Anything else: passed through.
    Other,
}

/// Whether a channel holds lidarflow's own outputs (labels or boxes).
fn is_own_output(channel: &Channel<'_>) -> bool {
    let role = channel.metadata.get(ROLE_KEY).map(String::as_str);
    role.is_some_and(|r| r == "labels" || r == "boxes") || channel.topic.starts_with("/lidarflow/")
}

/// The label columns of lidarflow's labelled cloud.
const OWN_LABELS: [&str; 4] = ["semantic", "instance", "cluster", "segment"];

/// A decoded label column by name.
fn label_column(decoded: &CloudMessage, name: &str) -> Option<Vec<u32>> {
    decoded
        .cloud
        .labels
        .iter()
        .find(|(n, _)| n == name)
        .map(|(_, v)| v.clone())
}

/// lidarflow's own label columns into the annotations they came from.
fn read_own_labels(decoded: &CloudMessage, a: &mut Annotations) {
    a.semantic = label_column(decoded, "semantic").map(|v| v.into_iter().map(|c| c as u16).collect());
    a.instance = label_column(decoded, "instance");
    a.cluster = label_column(decoded, "cluster");
    a.segment = label_column(decoded, "segment");
}

impl ChannelRole {
    /// Messages of this role belong to one cloud each (a pose stream does not):
    /// one that matches no cloud is counted as unmatched.
    fn is_per_frame(self) -> bool {
        !matches!(self, Self::Pose | Self::Tf { .. } | Self::Process(_) | Self::Other)
    }
}

/// The header stamp of a truth or annotation message, ns, where its format
/// carries one (PointCloud2 headers, SceneUpdate entities, FrameTransform,
/// the weak labels' `stamp_ns`); `None` for foxglove clouds, empty scene
/// updates and anything unreadable (the message is then matched by log time,
/// and a bad one is reported when it is attached).
fn stamp_of(role: ChannelRole, data: &[u8]) -> Option<u64> {
    let stamp = match role {
        ChannelRole::TruthCloud(CloudFormat::Ros2)
        | ChannelRole::OwnCloud(CloudFormat::Ros2)
        | ChannelRole::OwnDetections => super::ros::header_stamp_cdr(data).ok()?,
        ChannelRole::TruthCloud(CloudFormat::Ros1) | ChannelRole::OwnCloud(CloudFormat::Ros1) => {
            super::ros::header_stamp_ros1(data).ok()?
        }
        ChannelRole::TruthBoxes | ChannelRole::TruthIgnore | ChannelRole::OwnBoxes => {
            let update = <foxglove::SceneUpdate as prost::Message>::decode(data).ok()?;
            update.entities.first()?.timestamp?.to_ns()
        }
        ChannelRole::Pose => <foxglove::FrameTransform as prost::Message>::decode(data)
            .ok()?
            .timestamp?
            .to_ns(),
        ChannelRole::WeakLabels => serde_json::from_slice::<serde_json::Value>(data).ok()?["stamp_ns"].as_u64()?,
        _ => return None,
    };
    (stamp > 0).then_some(stamp)
}

fn classify(channel: &Channel<'_>, requested: &[String]) -> Result<ChannelRole> {
    let schema = channel.schema.as_ref().map_or("", |s| s.name.as_str());
    let role = channel.metadata.get(ROLE_KEY).map(String::as_str);
    let truth = role.is_some_and(|r| r.starts_with("truth")) || channel.topic.contains("/truth/");
    let own = is_own_output(channel);
    let format = CloudFormat::detect(schema, &channel.message_encoding);
    if requested.contains(&channel.topic) {
        return format
            .map(ChannelRole::Process)
            .ok_or_else(|| unsupported(&channel.topic, schema, &channel.message_encoding));
    }
    if schema == super::drive_log::WEAK_LABELS && channel.message_encoding == "json" {
        return Ok(ChannelRole::WeakLabels);
    }
    if schema == foxglove::FRAME_TRANSFORM && channel.message_encoding == "protobuf" {
        return Ok(ChannelRole::Pose);
    }
    match (schema, channel.message_encoding.as_str()) {
        (super::tf::TF_MESSAGE, "cdr") => return Ok(ChannelRole::Tf { ros1: false }),
        (super::tf::TF_MESSAGE_ROS1, "ros1") => return Ok(ChannelRole::Tf { ros1: true }),
        _ => {}
    }
    let ignore = role == Some("truth-ignore") || channel.topic.ends_with("/truth/ignore");
    Ok(match (format, schema) {
        (None, foxglove::SCENE_UPDATE) if channel.message_encoding == "protobuf" && ignore => ChannelRole::TruthIgnore,
        (Some(f), _) if truth => ChannelRole::TruthCloud(f),
        (Some(f), _) if own => ChannelRole::OwnCloud(f),
        (Some(f), _) if requested.is_empty() => ChannelRole::Process(f),
        (None, foxglove::SCENE_UPDATE) if channel.message_encoding == "protobuf" && truth => ChannelRole::TruthBoxes,
        (None, foxglove::SCENE_UPDATE) if channel.message_encoding == "protobuf" && own => ChannelRole::OwnBoxes,
        (None, super::ros::DETECTION3D_ARRAY) if channel.message_encoding == "cdr" && own => ChannelRole::OwnDetections,
        (None, s) if requested.is_empty() && CloudFormat::is_cloud_schema(s) && !truth && !own => {
            tracing::warn!("{}", unsupported(&channel.topic, s, &channel.message_encoding));
            ChannelRole::Other
        }
        _ => ChannelRole::Other,
    })
}

/// Frames from an MCAP file; see the module docs.
pub struct McapReader {
    path: PathBuf,
    options: ReadOptions,
    summary: Option<Summary>,
    feed: Feed,
    roles: HashMap<u16, ChannelRole>,
    total: Option<u64>,
    lookahead: Option<Message<'static>>,
    carry: Vec<Message<'static>>,
    pending_error: Option<Error>,
    seq: u64,
    pass: u32,
    done: bool,
    processed_topics: BTreeMap<String, u64>,
    /// The input's channels as recorded, shared by every message of a channel.
    recorded_channels: HashMap<u16, Arc<RecordedChannel>>,
    /// Input messages of frames that failed, passed through with the next frame.
    orphans: Vec<RecordedMessage>,
    /// Truth and annotation messages that matched no cloud, by topic.
    unmatched: BTreeMap<String, u64>,
    /// The log's coordinate frames so far.
    frames: TfTree,
}

impl McapReader {
    /// Open a file; errors name the file.
    pub fn open(path: &Path, options: ReadOptions) -> Result<Self> {
        // A rosbag2 bag has no MCAP summary: its channels are classified as its messages come.
        let summary = if super::rosbag2::is_bag(path) {
            None
        } else {
            let mut file = File::open(path).map_err(|e| Error::file(path, e))?;
            usable_summary(&mut file, path)?
        };
        let mut roles = HashMap::new();
        let mut total = None;
        if let Some(summary) = summary.as_ref().filter(|s| !s.chunk_indexes.is_empty()) {
            for (id, channel) in &summary.channels {
                roles.insert(*id, classify(channel, &options.topics)?);
            }
            for t in &options.topics {
                if !summary.channels.values().any(|c| c.topic == *t) {
                    let clouds: Vec<&str> = summary
                        .channels
                        .values()
                        .filter(|c| c.schema.as_ref().is_some_and(|s| CloudFormat::is_cloud_schema(&s.name)))
                        .map(|c| c.topic.as_str())
                        .collect();
                    return Err(Error::Decode(format!(
                        "{}: no topic '{t}' (point-cloud topics: {})",
                        path.display(),
                        if clouds.is_empty() {
                            "none".into()
                        } else {
                            clouds.join(", ")
                        }
                    )));
                }
            }
            let unbounded = options.start == 0 && options.end == u64::MAX && !options.looping;
            if let (true, Some(stats)) = (unbounded, &summary.stats) {
                total = Some(
                    roles
                        .iter()
                        .filter(|(_, r)| matches!(r, ChannelRole::Process(_)))
                        .map(|(id, _)| stats.channel_message_counts.get(id).copied().unwrap_or(0))
                        .sum(),
                );
            }
        }
        let feed = Feed::open(path, summary.as_ref(), options.start, options.end)?;
        Ok(Self {
            path: path.to_path_buf(),
            options,
            summary,
            feed,
            roles,
            total,
            lookahead: None,
            carry: Vec::new(),
            pending_error: None,
            seq: 0,
            pass: 0,
            done: false,
            processed_topics: BTreeMap::new(),
            recorded_channels: HashMap::new(),
            orphans: Vec::new(),
            unmatched: BTreeMap::new(),
            frames: TfTree::default(),
        })
    }

    fn role(&mut self, channel: &Channel<'_>) -> Result<ChannelRole> {
        if let Some(role) = self.roles.get(&channel.id) {
            return Ok(*role);
        }
        let role = classify(channel, &self.options.topics)
            .map_err(|e| Error::Decode(format!("{}: {e}", self.path.display())))?;
        self.roles.insert(channel.id, role);
        Ok(role)
    }

    /// Whether truth or annotation message `m` (of `role`) belongs to `frame`'s
    /// cloud: header stamps within the tolerance where both have one, else log times.
    fn belongs(&self, frame: &Frame, role: ChannelRole, m: &Message<'_>) -> bool {
        let tolerance = self.options.match_tolerance_ns;
        match stamp_of(role, &m.data) {
            Some(stamp) if frame.stamp_ns > 0 => stamp.abs_diff(frame.stamp_ns) <= tolerance,
            _ => m.log_time.abs_diff(frame.log_time_ns) <= tolerance,
        }
    }

    /// Count a message that belongs to no cloud (poses and other messages are not counted).
    fn count_unmatched(&mut self, role: ChannelRole, m: &Message<'_>) {
        if role.is_per_frame() {
            *self.unmatched.entry(m.channel.topic.clone()).or_default() += 1;
        }
    }

    fn message_error(&self, m: &Message<'_>, e: Error) -> Error {
        Error::Decode(format!(
            "{}: topic '{}', log time {}: {e}",
            self.path.display(),
            m.channel.topic,
            m.log_time
        ))
    }

    fn decode_cloud(&self, format: CloudFormat, m: &Message<'_>, labels: &[&str]) -> Result<CloudMessage> {
        let options = DecodeOptions {
            keep_no_returns: self.options.keep_no_returns,
        };
        format
            .decode_with(&m.data, labels, options)
            .map_err(|e| self.message_error(m, e))
    }

    /// The boxes of a foxglove.SceneUpdate message.
    fn scene_boxes(&self, m: &Message<'_>) -> Result<Vec<crate::frame::Box3>> {
        let update = <foxglove::SceneUpdate as prost::Message>::decode(&m.data[..])
            .map_err(|e| self.message_error(m, Error::Decode(format!("invalid foxglove.SceneUpdate: {e}"))))?;
        Ok(foxglove::boxes_from_scene_update(&update))
    }

    /// Attach a truth or output message to the frame it belongs to.
    fn attach(&self, frame: &mut Frame, role: ChannelRole, m: &Message<'_>) -> Result<()> {
        let aligned = |decoded: &CloudMessage| -> Result<()> {
            if decoded.cloud.points.len() != frame.len() {
                return Err(self.message_error(
                    m,
                    Error::Decode(format!(
                        "has {} valid points but the cloud it labels has {}",
                        decoded.cloud.points.len(),
                        frame.len()
                    )),
                ));
            }
            Ok(())
        };
        match role {
            ChannelRole::TruthCloud(format) => {
                let decoded = self.decode_cloud(format, m, &["semantic", "instance"])?;
                aligned(&decoded)?;
                let truth = frame.truth.get_or_insert_with(GroundTruth::default);
                truth.semantic = label_column(&decoded, "semantic").map(|v| v.into_iter().map(|c| c as u16).collect());
                truth.instance = label_column(&decoded, "instance");
            }
            ChannelRole::OwnCloud(format) => {
                let decoded = self.decode_cloud(format, m, &OWN_LABELS)?;
                aligned(&decoded)?;
                read_own_labels(&decoded, &mut frame.annotations);
            }
            ChannelRole::WeakLabels => {
                let bad =
                    |what: &str| self.message_error(m, Error::Decode(format!("invalid lidarflow.WeakLabels: {what}")));
                let v: serde_json::Value = serde_json::from_slice(&m.data).map_err(|e| bad(&e.to_string()))?;
                let (Some(points), Some(classes)) = (v["points"].as_array(), v["classes"].as_array()) else {
                    return Err(bad("needs 'points' and 'classes' arrays"));
                };
                if points.len() != classes.len() {
                    return Err(bad("'points' and 'classes' differ in length"));
                }
                // Indices are the message's own; map them to the working cloud (dropped points have no label).
                let working: HashMap<u32, u32> = match &frame.layout.kept {
                    Some(kept) => kept.iter().enumerate().map(|(w, &i)| (i, w as u32)).collect(),
                    None => HashMap::new(),
                };
                frame.weak_labels.clear();
                for (p, c) in points.iter().zip(classes) {
                    let (Some(p), Some(c)) = (p.as_u64(), c.as_u64()) else {
                        return Err(bad("indices and classes must be integers"));
                    };
                    let point = if frame.layout.kept.is_some() {
                        working.get(&(p as u32)).copied()
                    } else {
                        Some(p as u32)
                    };
                    match point {
                        Some(point) if (point as usize) < frame.len() => frame
                            .weak_labels
                            .push(crate::frame::WeakLabel { point, class: c as u16 }),
                        Some(_) => {
                            return Err(bad(&format!(
                                "point {p} is beyond the cloud's {} points",
                                frame.layout.input_points
                            )))
                        }
                        None => {}
                    }
                }
            }
            ChannelRole::Pose => {
                let tf = <foxglove::FrameTransform as prost::Message>::decode(&m.data[..]).map_err(|e| {
                    self.message_error(m, Error::Decode(format!("invalid foxglove.FrameTransform: {e}")))
                })?;
                if tf.child_frame_id == frame.frame_id {
                    let t = tf.translation.unwrap_or_default();
                    let q = tf.rotation.unwrap_or(foxglove::Quaternion {
                        w: 1.0,
                        ..Default::default()
                    });
                    frame.ego_pose = Some(crate::frame::Pose {
                        translation: [t.x, t.y, t.z],
                        rotation: [q.x, q.y, q.z, q.w],
                    });
                }
            }
            ChannelRole::TruthIgnore => {
                frame.truth.get_or_insert_with(GroundTruth::default).ignore = self.scene_boxes(m)?;
            }
            ChannelRole::OwnDetections => {
                // Class names are looked up in lidarflow's default (SemanticKITTI) table.
                let (_, boxes) = super::ros::parse_detection3d_array_cdr(&m.data, &ClassTable::default())
                    .map_err(|e| self.message_error(m, e))?;
                frame.annotations.boxes = boxes;
            }
            ChannelRole::TruthBoxes | ChannelRole::OwnBoxes => {
                let boxes = self.scene_boxes(m)?;
                if role == ChannelRole::TruthBoxes {
                    frame.truth.get_or_insert_with(GroundTruth::default).boxes = boxes;
                } else {
                    frame.annotations.boxes = boxes;
                }
            }
            // Frames went into the tree as they were read.
            ChannelRole::Process(_) | ChannelRole::Other | ChannelRole::Tf { .. } => {}
        }
        Ok(())
    }

    fn next_message(&mut self) -> Result<Option<Message<'static>>> {
        if let Some(m) = self.lookahead.take() {
            return Ok(Some(m));
        }
        self.feed.next(&self.path)
    }

    fn restart(&mut self) -> Result<()> {
        self.feed = Feed::open(&self.path, self.summary.as_ref(), self.options.start, self.options.end)?;
        self.pass += 1;
        Ok(())
    }

    fn frame_from(&mut self, format: CloudFormat, m: Message<'static>) -> Result<Frame> {
        // Reading lidarflow's own output as the cloud (`lidarflow eval` does): its labels come along.
        let own = is_own_output(&m.channel);
        let decoded = match self.decode_cloud(format, &m, if own { &OWN_LABELS } else { &[] }) {
            Ok(d) => d,
            Err(e) => {
                self.orphan(m);
                return Err(e);
            }
        };
        let mut annotations = Annotations::default();
        if own {
            read_own_labels(&decoded, &mut annotations);
        }
        let mut frame = Frame::new(self.seq, decoded.stamp_ns, decoded.frame_id, decoded.cloud.points);
        frame.annotations = annotations;
        frame.layout = decoded.cloud.layout;
        frame.log_time_ns = m.log_time;
        frame.topic = m.channel.topic.clone();
        frame.ecosystem = format.ecosystem();
        *self.processed_topics.entry(frame.topic.clone()).or_default() += 1;
        // Input messages of frames that failed before this one go out with it.
        frame.passthrough.append(&mut self.orphans);
        // Truth read before the cloud (logged earlier, or after the previous
        // cloud but not its own) belongs to it when its time matches.
        let mut early = std::mem::take(&mut self.carry).into_iter();
        while let Some(e) = early.next() {
            let attached = self.role(&e.channel).and_then(|role| {
                if self.belongs(&frame, role, &e) {
                    self.attach(&mut frame, role, &e)
                } else {
                    self.count_unmatched(role, &e);
                    Ok(())
                }
            });
            self.keep(&mut frame, e);
            if let Err(err) = attached {
                self.abandon(frame, early.chain([m]));
                return Err(err);
            }
        }
        self.keep(&mut frame, m);
        Ok(frame)
    }

    /// Keep an input message of a frame that failed, for the next frame's passthrough.
    fn orphan(&mut self, m: Message<'static>) {
        if self.pass == 0 {
            let recorded = self.recorded(m);
            self.orphans.push(recorded);
        }
    }

    /// A frame that failed: its input messages, and `rest` taken for it, go out with the next frame.
    fn abandon(&mut self, frame: Frame, rest: impl IntoIterator<Item = Message<'static>>) {
        self.orphans.extend(frame.passthrough);
        for m in rest {
            self.orphan(m);
        }
    }

    fn recorded(&mut self, m: Message<'static>) -> RecordedMessage {
        let channel = self
            .recorded_channels
            .entry(m.channel.id)
            .or_insert_with(|| Arc::new(recorded_channel(&m.channel)))
            .clone();
        RecordedMessage {
            channel,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
            data: m.data.into_owned(),
        }
    }

    fn keep(&mut self, frame: &mut Frame, m: Message<'static>) {
        if self.pass == 0 {
            let recorded = self.recorded(m);
            frame.passthrough.push(recorded);
        }
    }
}

impl McapReader {
    /// The next frame, or `None` at the end of the log. Frames read intact
    /// before a damaged part are returned first; the error follows.
    pub fn next_frame(&mut self) -> Result<Option<Frame>> {
        if let Some(e) = self.pending_error.take() {
            self.done = true;
            return Err(e);
        }
        let mut current: Option<Frame> = None;
        while !self.done {
            let m = match self.next_message() {
                Ok(Some(m)) => m,
                Ok(None) if current.is_none() && self.options.looping && self.seq > 0 => {
                    self.restart()?;
                    continue;
                }
                Ok(None) => {
                    // A looping source restarts on the next call, after emitting this frame.
                    self.done = !(self.options.looping && current.is_some());
                    if self.seq == 0 && current.is_none() {
                        let wanted = if self.options.topics.is_empty() {
                            "any point-cloud topic".to_string()
                        } else {
                            self.options.topics.join(", ")
                        };
                        return Err(Error::Decode(format!(
                            "{}: no messages on {wanted} (lidarflow reads {})",
                            self.path.display(),
                            super::cloud::SUPPORTED
                        )));
                    }
                    break;
                }
                Err(e) => {
                    // Emit what was read intact first; the error follows.
                    if current.is_some() {
                        self.pending_error = Some(e);
                        break;
                    }
                    self.done = true;
                    return Err(e);
                }
            };
            let role = self.role(&m.channel)?;
            self.learn_frames(role, &m)?;
            match (role, current.as_mut()) {
                (ChannelRole::Process(_), Some(_)) => {
                    self.lookahead = Some(m);
                    break;
                }
                (ChannelRole::Process(format), None) => current = Some(self.frame_from(format, m)?),
                (ChannelRole::Other, Some(frame)) => self.keep(frame, m),
                (_, Some(frame)) if self.belongs(frame, role, &m) => {
                    if let Err(e) = self.attach(frame, role, &m) {
                        let failed = current.take().expect("matched Some");
                        self.abandon(failed, [m]);
                        return Err(e);
                    }
                    self.keep(frame, m);
                }
                (_, _) => self.carry.push(m),
            }
        }
        if let Some(frame) = current.as_mut() {
            self.place_sensor(frame)?;
            self.seq += 1;
        }
        Ok(current)
    }

    /// Add a transform message's frames to the tree.
    fn learn_frames(&mut self, role: ChannelRole, m: &Message<'_>) -> Result<()> {
        let is_static = m.channel.topic.ends_with("tf_static");
        let transforms = match role {
            ChannelRole::Tf { ros1 } => {
                super::tf::parse_tf_message(&m.data, ros1).map_err(|e| self.message_error(m, e))?
            }
            ChannelRole::Pose => {
                let tf = <foxglove::FrameTransform as prost::Message>::decode(&m.data[..]).map_err(|e| {
                    self.message_error(m, Error::Decode(format!("invalid foxglove.FrameTransform: {e}")))
                })?;
                vec![super::tf::from_frame_transform(&tf).map_err(|e| self.message_error(m, e))?]
            }
            _ => return Ok(()),
        };
        for t in transforms {
            self.frames.insert(t, is_static);
        }
        Ok(())
    }

    /// Where the frame's sensor is, from the options or the log's frames.
    fn place_sensor(&self, frame: &mut Frame) -> Result<()> {
        if let Some(origin) = self.options.sensor_origin {
            frame.sensor_origin = origin;
            return Ok(());
        }
        let sensor = &self.options.sensor_frame;
        if sensor.is_empty() || *sensor == frame.frame_id {
            return Ok(());
        }
        let pose = self.frames.lookup(&frame.frame_id, sensor, frame.stamp_ns).ok_or_else(|| {
            Error::Decode(format!(
                "{}: topic '{}', log time {}: no transform from sensor frame '{sensor}' to the cloud's frame '{}' in /tf_static, /tf or foxglove.FrameTransform so far",
                self.path.display(),
                frame.topic,
                frame.log_time_ns,
                frame.frame_id
            ))
        })?;
        let t = pose.translation.vector;
        frame.sensor_origin = [t.x as f32, t.y as f32, t.z as f32];
        Ok(())
    }

    /// How many times the log was started again (`looping`), 0 on the first pass.
    pub fn pass(&self) -> u32 {
        self.pass
    }

    /// How many frames the log holds, when its summary tells and the whole log is read once.
    pub fn len_hint(&self) -> Option<u64> {
        self.total
    }

    /// Truth and annotation messages that matched no cloud within the
    /// tolerance, by topic (those still waiting at the end of the log included).
    pub fn unmatched(&self) -> BTreeMap<String, u64> {
        let mut unmatched = self.unmatched.clone();
        for m in &self.carry {
            if self.roles.get(&m.channel.id).is_some_and(|r| r.is_per_frame()) {
                *unmatched.entry(m.channel.topic.clone()).or_default() += 1;
            }
        }
        unmatched
    }

    /// Log how many clouds were read from each topic, and what matched none.
    pub fn report(&self) {
        for (topic, n) in &self.processed_topics {
            tracing::info!("{}: read {n} clouds from {topic}", self.path.display());
        }
        for (topic, n) in self.unmatched() {
            tracing::warn!(
                "{}: {n} messages on {topic} matched no cloud within {} ms (header stamp, else log time); \
                 they were passed through but not attached (mcap-source's match_tolerance)",
                self.path.display(),
                self.options.match_tolerance_ns as f64 / 1e6
            );
        }
        if !self.orphans.is_empty() {
            tracing::warn!(
                "{}: {} input messages of frames that failed at the end of the log had no later frame to go out with",
                self.path.display(),
                self.orphans.len()
            );
        }
    }
}

/// A channel of the input log as the frame carries it.
fn recorded_channel(channel: &Channel<'_>) -> RecordedChannel {
    RecordedChannel {
        id: channel.id,
        topic: channel.topic.clone(),
        message_encoding: channel.message_encoding.clone(),
        metadata: channel.metadata.clone(),
        schema: channel.schema.as_ref().map(|s| RecordedSchema {
            id: s.id,
            name: s.name.clone(),
            encoding: s.encoding.clone(),
            data: s.data.to_vec(),
        }),
    }
}
