//! `zenoh-source`: point clouds from a Zenoh subscription (TCP).
//!
//! Payloads: ROS 2 `sensor_msgs/msg/PointCloud2` as CDR (as rmw_zenoh and
//! zenoh-bridge-ros2dds carry it, encapsulation header included), or
//! `foxglove.PointCloud` protobuf; chosen by the `encoding` parameter or, with
//! `auto`, by the sample's encoding (`application/protobuf` → Foxglove, else CDR).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender, TrySendError};
use zenoh::bytes::ZBytes;
use zenoh::Wait;

use super::zenoh_params::{session_from, with_session_params};
use super::{OpSpec, ParamDefault, ParamKind, ParamSpec, Params};
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::io::cloud::CloudFormat;
use crate::io::packed::DecodeOptions;
use crate::runtime::{NodeBody, Role, Source, SourceLosses, StopHandle};

pub(super) const SPEC: OpSpec = OpSpec {
    name: "zenoh-source",
    role: Role::Source,
    summary: "Subscribes to a key expression and decodes each sample as a point cloud (ROS 2 CDR PointCloud2 or foxglove.PointCloud protobuf). A sample that does not decode is skipped; a full queue drops the oldest sample; both are counted in the node's metrics (failed, dropped).",
    params: with_session_params![
        ParamSpec { name: "key", kind: ParamKind::Str, default: ParamDefault::Value("\"\""), doc: "key expression, e.g. 0/velodyne_points/** (rmw_zenoh) or velodyne_points (zenoh-bridge-ros2dds); must be set" },
        ParamSpec { name: "encoding", kind: ParamKind::Choice(&["auto", "ros2", "foxglove"]), default: ParamDefault::Value("\"auto\""), doc: "payload format; auto = by the sample's encoding" },
        ParamSpec { name: "keep_no_returns", kind: ParamKind::Bool, default: ParamDefault::Value("false"), doc: "keep points at exactly (0, 0, 0); by default they are no-returns, published back but not processed" },
        ParamSpec { name: "buffer", kind: ParamKind::Int { min: 1, max: 1024 }, default: ParamDefault::Value("4"), doc: "samples held before the oldest is dropped" },
        ParamSpec { name: "sensor_origin", kind: ParamKind::Floats { len: 3 }, default: ParamDefault::Value("[0.0, 0.0, 0.0]"), doc: "the sensor's position in the clouds' frame, metres (clouds published in base_link): normals face it and the range view is taken from it" },
    ],
    replicable: false,
    build: |p, ctx| Ok(NodeBody::Source(Box::new(ZenohSource::open(p, session_from(p, ctx)?)?))),
};

struct Received {
    key: String,
    encoding: String,
    /// The sample's own bytes (shared memory, or the transport's buffers): held, not copied.
    payload: ZBytes,
}

/// Point clouds from a Zenoh subscription.
pub struct ZenohSource {
    _session: zenoh::Session,
    _subscriber: zenoh::pubsub::Subscriber<()>,
    rx: Receiver<Received>,
    encoding: String,
    decode: DecodeOptions,
    dropped: Arc<AtomicU64>,
    malformed: u64,
    seq: u64,
    sensor_origin: [f32; 3],
}

impl ZenohSource {
    /// Subscribe on `session` as the parameters say.
    pub fn open(p: &Params, session: zenoh::Session) -> Result<Self> {
        let (tx, rx): (Sender<Received>, Receiver<Received>) = crossbeam_channel::bounded(p.int("buffer") as usize);
        let evict = rx.clone();
        let dropped = Arc::new(AtomicU64::new(0));
        let counter = dropped.clone();
        let key = p.str("key").to_string();
        if key.is_empty() {
            return Err(Error::msg("zenoh-source: `key` must name a key expression"));
        }
        let subscriber = session
            .declare_subscriber(&key)
            .callback(move |sample| {
                let mut item = Received {
                    key: sample.key_expr().to_string(),
                    encoding: sample.encoding().to_string(),
                    payload: sample.payload().clone(),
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
            decode: DecodeOptions {
                keep_no_returns: p.bool("keep_no_returns"),
            },
            dropped,
            malformed: 0,
            seq: 0,
            sensor_origin: {
                let o = p.optional_floats("sensor_origin").expect("has a default");
                [o[0] as f32, o[1] as f32, o[2] as f32]
            },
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
            // Borrowed where the payload is one run of bytes (a shared-memory buffer, a
            // sample that fit one batch); copied together only where it came in pieces.
            let bytes = r.payload.to_bytes();
            // A live sensor does not stop for one bad sample: skip it and count it.
            let decoded = match format.decode_with(&bytes, &[], self.decode) {
                Ok(d) => d,
                Err(e) => {
                    self.malformed += 1;
                    tracing::warn!("zenoh-source: skipped a sample on '{}' that does not decode: {e}", r.key);
                    continue;
                }
            };
            let mut frame = Frame::new(self.seq, decoded.stamp_ns, decoded.frame_id, decoded.cloud.points);
            frame.layout = decoded.cloud.layout;
            frame.topic = r.key;
            frame.ecosystem = format.ecosystem();
            frame.sensor_origin = self.sensor_origin;
            self.seq += 1;
            return Ok(Some(frame));
        }
    }

    fn finish(&mut self) -> Result<()> {
        let dropped = self.dropped.load(Ordering::Relaxed);
        if dropped > 0 {
            tracing::warn!("zenoh-source: {dropped} samples dropped (the pipeline was slower than the sensor)");
        }
        if self.malformed > 0 {
            tracing::warn!("zenoh-source: {} samples skipped that did not decode", self.malformed);
        }
        Ok(())
    }

    fn losses(&self) -> SourceLosses {
        SourceLosses {
            malformed: self.malformed,
            dropped: self.dropped.load(Ordering::Relaxed),
        }
    }
}
