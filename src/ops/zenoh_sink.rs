//! `zenoh-sink`: labelled clouds and boxes published over Zenoh (TCP), in the
//! MCAP sink's encodings.

use std::sync::Arc;

use zenoh::bytes::{Encoding, ZBytes};
use zenoh::qos::CongestionControl;
use zenoh::shm::{GarbageCollect, PosixShmProviderBackend, ShmProvider};
use zenoh::Wait;

use super::zenoh_params::{session_from, with_session_params};
use super::{OpSpec, ParamDefault, ParamKind, ParamSpec, Params};
use crate::error::{Error, Result};
use crate::frame::{ClassTable, Ecosystem, Frame};
use crate::io::labelled::{encode_boxes, LabelledMessage};
use crate::runtime::{NodeBody, Role, Sink};

pub(super) const SPEC: OpSpec = OpSpec {
    name: "zenoh-sink",
    role: Role::Sink,
    summary: "Publishes labelled clouds and boxes under a key prefix ({prefix}labels, {prefix}boxes) in the MCAP sink's encodings.",
    params: with_session_params![
        ParamSpec { name: "prefix", kind: ParamKind::Str, default: ParamDefault::Value("\"lidarflow/\""), doc: "key prefix of the outputs" },
        ParamSpec { name: "encoding", kind: ParamKind::Choice(&["auto", "foxglove", "ros2"]), default: ParamDefault::Value("\"auto\""), doc: "auto = ROS 2 CDR for ROS 2 input, Foxglove protobuf otherwise" },
        ParamSpec { name: "congestion", kind: ParamKind::Choice(&["block", "drop"]), default: ParamDefault::Value("\"block\""), doc: "block: reliable delivery of large clouds (drop loses them silently under load)" },
    ],
    replicable: false,
    build: |p, ctx| Ok(NodeBody::Sink(Box::new(ZenohSink::open(p, session_from(p, ctx)?, ctx.classes.clone())?))),
};

/// The session's shared-memory provider, when shared memory is on.
pub type ShmPool = Arc<ShmProvider<PosixShmProviderBackend>>;

/// The shared-memory provider of `session` (the pool its transport uses for
/// large payloads), or `None` where the session has shared memory off.
pub fn shm_pool(session: &zenoh::Session) -> Option<ShmPool> {
    session.get_shm_provider().wait()
}

/// `frame`'s labelled cloud as a Zenoh payload, encoded straight into a buffer
/// of `pool` when there is one with room (a peer on this host then reads it
/// in place; a remote one gets it through the socket as usual), else into a `Vec`.
pub fn labelled_payload(frame: &Frame, ros2: bool, pool: Option<&ShmPool>) -> ZBytes {
    let message = LabelledMessage::new(frame, ros2);
    // Reclaim the buffers subscribers have released before allocating, so that
    // the pool hands out the same few buffers, still in cache, instead of
    // walking its whole size (Zenoh collects only when an allocation fails:
    // each cloud was then written to, and read from, memory no cache held);
    // GarbageCollect again if the pool is full, and never block.
    let shared = pool.and_then(|p| {
        p.garbage_collect();
        p.alloc(message.len()).with_policy::<GarbageCollect>().wait().ok()
    });
    match shared {
        Some(mut buffer) => {
            message.write(&mut buffer);
            buffer.into()
        }
        None => message.to_vec().into(),
    }
}

/// Publishes labels and boxes.
pub struct ZenohSink {
    session: zenoh::Session,
    shm: Option<ShmPool>,
    prefix: String,
    encoding: String,
    congestion: CongestionControl,
    classes: Arc<ClassTable>,
}

impl ZenohSink {
    /// Publish on `session` as the parameters say.
    pub fn open(p: &Params, session: zenoh::Session, classes: Arc<ClassTable>) -> Result<Self> {
        let congestion = if p.str("congestion") == "drop" {
            CongestionControl::Drop
        } else {
            CongestionControl::Block
        };
        Ok(Self {
            shm: shm_pool(&session),
            session,
            prefix: p.str("prefix").to_string(),
            encoding: p.str("encoding").to_string(),
            congestion,
            classes,
        })
    }

    /// Publish `data`, handing the buffer to Zenoh (no copy).
    fn put(&self, key: &str, data: impl Into<ZBytes>, encoding: Encoding) -> Result<()> {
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
        let labels = labelled_payload(frame, ros2, self.shm.as_ref());
        let enc = if ros2 {
            Encoding::APPLICATION_CDR
        } else {
            Encoding::APPLICATION_PROTOBUF
        };
        self.put(&format!("{}labels", self.prefix), labels, enc.clone())?;
        let boxes = encode_boxes(frame, &frame.annotations.boxes, &self.classes, ros2);
        self.put(&format!("{}boxes", self.prefix), boxes, enc)
    }

    fn finish(&mut self) -> Result<()> {
        Ok(())
    }
}
