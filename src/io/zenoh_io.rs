//! `zenoh-source` and `zenoh-sink`: point clouds in and labels and boxes out
//! over a Zenoh session (TCP).
//!
//! Payloads: ROS 2 `sensor_msgs/msg/PointCloud2` as CDR (as rmw_zenoh and
//! zenoh-bridge-ros2dds carry it, encapsulation header included), or
//! `foxglove.PointCloud` protobuf; chosen by the `encoding` parameter or, with
//! `auto`, by the sample's encoding (`application/protobuf` → Foxglove, else CDR).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender, TrySendError};
use prost::Message as _;
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

use super::cloud::CloudFormat;
use super::mcap_sink::encode_labels;
use super::{foxglove, ros};
use crate::dist;
use crate::error::{Error, Result};
use crate::frame::{ClassTable, Ecosystem, Frame};
use crate::pipeline::{OpSpec, ParamKind, ParamSpec, Params};
use crate::runtime::{NodeBody, Role, Sink, Source, StopHandle};

const SESSION_PARAMS: [ParamSpec; 4] = [
    ParamSpec {
        name: "mode",
        kind: ParamKind::Choice(&["peer", "client"]),
        default: Some("\"peer\""),
        doc: "Zenoh session mode",
    },
    ParamSpec {
        name: "connect",
        kind: ParamKind::StrList,
        default: Some("[]"),
        doc: "endpoints to connect to, e.g. [\"tcp/127.0.0.1:7447\"]",
    },
    ParamSpec {
        name: "listen",
        kind: ParamKind::StrList,
        default: Some("[]"),
        doc: "endpoints to listen on, e.g. [\"tcp/127.0.0.1:7448\"]",
    },
    ParamSpec {
        name: "scouting",
        kind: ParamKind::Bool,
        default: Some("false"),
        doc: "multicast scouting (off: connect explicitly)",
    },
];

/// Open a Zenoh session: `mode` peer or client, endpoints to connect to and
/// listen on, multicast scouting on or off.
pub fn open_session(mode: &str, connect: &[String], listen: &[String], scouting: bool) -> Result<zenoh::Session> {
    let mut config = zenoh::Config::default();
    let mut set = |key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .map_err(|e| Error::msg(format!("zenoh config {key} = {value}: {e}")))
    };
    set("mode", format!("\"{mode}\""))?;
    set(
        "connect/endpoints",
        serde_json::to_string(connect).expect("strings serialise"),
    )?;
    set(
        "listen/endpoints",
        serde_json::to_string(listen).expect("strings serialise"),
    )?;
    set("scouting/multicast/enabled", scouting.to_string())?;
    zenoh::open(config)
        .wait()
        .map_err(|e| Error::msg(format!("cannot open the Zenoh session: {e}")))
}

/// A Zenoh session from the operators' common parameters.
fn session_from(p: &Params) -> Result<zenoh::Session> {
    open_session(
        p.str("mode"),
        &p.str_list("connect"),
        &p.str_list("listen"),
        p.bool("scouting"),
    )
}

pub(crate) const SOURCE_SPEC: OpSpec = OpSpec {
    name: "zenoh-source",
    role: Role::Source,
    summary: "Subscribes to a key expression and decodes each sample as a point cloud (ROS 2 CDR PointCloud2 or foxglove.PointCloud protobuf). A full queue drops the oldest sample; drops are counted. With `edge` set, the receiving end of an edge between processes: a worker taking frames from a job's work queue, or the collector of its results.",
    params: &[
        ParamSpec { name: "key", kind: ParamKind::Str, default: Some("\"\""), doc: "key expression, e.g. 0/velodyne_points/** (rmw_zenoh) or velodyne_points (zenoh-bridge-ros2dds); required unless `edge` is set" },
        EDGE_PARAMS[0],
        EDGE_PARAMS[1],
        ParamSpec { name: "redo_after", kind: ParamKind::Float { min: 0.1, max: f64::INFINITY }, default: Some("30.0"), doc: "edge = results: seconds without progress before an awaited frame is asked for again" },
        ParamSpec { name: "encoding", kind: ParamKind::Choice(&["auto", "ros2", "foxglove"]), default: Some("\"auto\""), doc: "payload format; auto = by the sample's encoding" },
        ParamSpec { name: "buffer", kind: ParamKind::Int { min: 1, max: 1024 }, default: Some("4"), doc: "samples held before the oldest is dropped" },
        SESSION_PARAMS[0],
        SESSION_PARAMS[1],
        SESSION_PARAMS[2],
        SESSION_PARAMS[3],
    ],
    replicable: false,
    build: |p, _| {
        let keys = dist::Keys::new(p.str("job"));
        Ok(NodeBody::Source(match p.str("edge") {
            "work" => Box::new(dist::WorkSource::open(session_from(p)?, keys)?),
            "results" => {
                let options = dist::CollectorOptions {
                    redo_after: Duration::from_secs_f64(p.float("redo_after")),
                    max_attempts: 5,
                };
                Box::new(dist::Collector::open(session_from(p)?, keys, options)?)
            }
            _ => Box::new(ZenohSource::open(p)?),
        }))
    },
};

/// Parameters shared by both ends of an edge between processes.
const EDGE_PARAMS: [ParamSpec; 2] = [
    ParamSpec {
        name: "edge",
        kind: ParamKind::Choice(&["none", "work", "results"]),
        default: Some("\"none\""),
        doc: "an edge between processes: work = the job's work queue (sink: serve frames; source: take them as a worker), results = processed frames (sink: a worker's output; source: the collector)",
    },
    ParamSpec {
        name: "job",
        kind: ParamKind::Str,
        default: Some("\"lidarflow/job\""),
        doc: "root key of the edge's keys (edge = work | results)",
    },
];

struct Received {
    key: String,
    encoding: String,
    payload: Vec<u8>,
}

/// Point clouds from a Zenoh subscription.
pub struct ZenohSource {
    _session: zenoh::Session,
    _subscriber: zenoh::pubsub::Subscriber<()>,
    rx: Receiver<Received>,
    encoding: String,
    dropped: Arc<AtomicU64>,
    seq: u64,
}

impl ZenohSource {
    /// Subscribe as the parameters say.
    pub fn open(p: &Params) -> Result<Self> {
        let session = session_from(p)?;
        let (tx, rx): (Sender<Received>, Receiver<Received>) = crossbeam_channel::bounded(p.int("buffer") as usize);
        let evict = rx.clone();
        let dropped = Arc::new(AtomicU64::new(0));
        let counter = dropped.clone();
        let key = p.str("key").to_string();
        if key.is_empty() {
            return Err(Error::msg("zenoh-source: `key` is required (or set `edge`)"));
        }
        let subscriber = session
            .declare_subscriber(&key)
            .callback(move |sample| {
                let mut item = Received {
                    key: sample.key_expr().to_string(),
                    encoding: sample.encoding().to_string(),
                    payload: sample.payload().to_bytes().into_owned(),
                };
                // Live data must not fall behind: drop the oldest sample, and count it.
                loop {
                    match tx.try_send(item) {
                        Ok(()) => break,
                        Err(TrySendError::Full(back)) => {
                            item = back;
                            if evict.try_recv().is_ok() {
                                counter.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                        Err(TrySendError::Disconnected(_)) => break,
                    }
                }
            })
            .wait()
            .map_err(|e| Error::msg(format!("cannot subscribe to '{key}': {e}")))?;
        Ok(Self {
            _session: session,
            _subscriber: subscriber,
            rx,
            encoding: p.str("encoding").to_string(),
            dropped,
            seq: 0,
        })
    }

    fn format(&self, sample_encoding: &str) -> CloudFormat {
        match self.encoding.as_str() {
            "ros2" => CloudFormat::Ros2,
            "foxglove" => CloudFormat::FoxgloveProtobuf,
            _ if sample_encoding.contains("protobuf") => CloudFormat::FoxgloveProtobuf,
            _ => CloudFormat::Ros2,
        }
    }
}

impl Source for ZenohSource {
    fn next(&mut self, stop: &StopHandle) -> Result<Option<Frame>> {
        loop {
            if stop.is_stopped() {
                return Ok(None);
            }
            let Ok(r) = self.rx.recv_timeout(Duration::from_millis(50)) else {
                continue;
            };
            let format = self.format(&r.encoding);
            let decoded = format
                .decode(&r.payload, &[])
                .map_err(|e| Error::Decode(format!("zenoh key '{}': {e}", r.key)))?;
            let mut frame = Frame::new(self.seq, decoded.stamp_ns, decoded.frame_id, decoded.cloud.points);
            frame.layout = decoded.cloud.layout;
            frame.topic = r.key;
            frame.ecosystem = format.ecosystem();
            self.seq += 1;
            return Ok(Some(frame));
        }
    }

    fn finish(&mut self) -> Result<()> {
        let dropped = self.dropped.load(Ordering::Relaxed);
        if dropped > 0 {
            tracing::warn!("zenoh-source: {dropped} samples dropped (the pipeline was slower than the sensor)");
        }
        Ok(())
    }
}

pub(crate) const SINK_SPEC: OpSpec = OpSpec {
    name: "zenoh-sink",
    role: Role::Sink,
    summary: "Publishes labelled clouds and boxes under a key prefix ({prefix}labels, {prefix}boxes) in the MCAP sink's encodings. With `edge` set, the sending end of an edge between processes: the work queue of a job, or a worker's results.",
    params: &[
        ParamSpec { name: "prefix", kind: ParamKind::Str, default: Some("\"lidarflow/\""), doc: "key prefix of the outputs" },
        EDGE_PARAMS[0],
        EDGE_PARAMS[1],
        ParamSpec { name: "window", kind: ParamKind::Int { min: 1, max: 4096 }, default: Some("16"), doc: "edge = work: frames held until the collector confirms them (the source waits beyond)" },
        ParamSpec { name: "drain_timeout", kind: ParamKind::Float { min: 0.0, max: f64::INFINITY }, default: Some("600.0"), doc: "edge = work: seconds the end of the run waits for the collector to confirm every frame" },
        ParamSpec { name: "knn", kind: ParamKind::Bool, default: Some("false"), doc: "edge = work | results: carry the k-NN graph (else put a `geometry` node after the edge if a later stage needs it)" },
        ParamSpec { name: "encoding", kind: ParamKind::Choice(&["auto", "foxglove", "ros2"]), default: Some("\"auto\""), doc: "auto = ROS 2 CDR for ROS 2 input, Foxglove protobuf otherwise" },
        ParamSpec { name: "congestion", kind: ParamKind::Choice(&["block", "drop"]), default: Some("\"block\""), doc: "block: reliable delivery of large clouds (drop loses them silently under load)" },
        SESSION_PARAMS[0],
        SESSION_PARAMS[1],
        SESSION_PARAMS[2],
        SESSION_PARAMS[3],
    ],
    replicable: false,
    build: |p, ctx| {
        let keys = dist::Keys::new(p.str("job"));
        let encode = dist::codec::EncodeOptions { knn: p.bool("knn") };
        Ok(NodeBody::Sink(match p.str("edge") {
            "work" => {
                let options = dist::WorkQueueOptions {
                    window: p.int("window") as usize,
                    drain_timeout: Duration::from_secs_f64(p.float("drain_timeout")),
                    encode,
                };
                Box::new(dist::WorkQueue::open(session_from(p)?, keys, options)?)
            }
            "results" => Box::new(dist::ResultPublisher::open(session_from(p)?, keys, encode)?),
            _ => Box::new(ZenohSink::open(p, ctx.classes.clone())?),
        }))
    },
};

/// Publishes labels and boxes.
pub struct ZenohSink {
    session: zenoh::Session,
    prefix: String,
    encoding: String,
    congestion: CongestionControl,
    classes: Arc<ClassTable>,
}

impl ZenohSink {
    /// Open the session as the parameters say.
    pub fn open(p: &Params, classes: Arc<ClassTable>) -> Result<Self> {
        let congestion = if p.str("congestion") == "drop" {
            CongestionControl::Drop
        } else {
            CongestionControl::Block
        };
        Ok(Self {
            session: session_from(p)?,
            prefix: p.str("prefix").to_string(),
            encoding: p.str("encoding").to_string(),
            congestion,
            classes,
        })
    }

    /// Publish `data`, handing the buffer to Zenoh (no copy).
    fn put(&self, key: &str, data: Vec<u8>, encoding: Encoding) -> Result<()> {
        self.session
            .put(key, data)
            .encoding(encoding)
            .congestion_control(self.congestion)
            .wait()
            .map_err(|e| Error::msg(format!("zenoh put on '{key}': {e}")))
    }
}

impl Sink for ZenohSink {
    fn write(&mut self, frame: &Frame) -> Result<()> {
        let ros2 = match self.encoding.as_str() {
            "ros2" => true,
            "foxglove" => false,
            _ => frame.ecosystem == Ecosystem::Ros2,
        };
        let mut labels = Vec::new();
        encode_labels(frame, ros2, &mut labels);
        let enc = if ros2 {
            Encoding::APPLICATION_CDR
        } else {
            Encoding::APPLICATION_PROTOBUF
        };
        self.put(&format!("{}labels", self.prefix), labels, enc.clone())?;
        let boxes = if ros2 {
            ros::write_detection3d_array_cdr(frame.stamp_ns, &frame.frame_id, &frame.annotations.boxes, &self.classes)
        } else {
            foxglove::scene_update(frame.stamp_ns, &frame.frame_id, &frame.annotations.boxes, &self.classes)
                .encode_to_vec()
        };
        self.put(&format!("{}boxes", self.prefix), boxes, enc)
    }

    fn finish(&mut self) -> Result<()> {
        Ok(())
    }
}
