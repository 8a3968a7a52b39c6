//! Pipelines split across processes: the `work-queue` → `worker-source` and
//! `result-sink` → `collector` operator pairs are edges between processes.
//!
//! One job has three kinds of process, all ordinary lidarflow pipelines:
//!
//! - the **dispatcher** (`work-queue`, at the end of
//!   the source process) holds frames in a bounded window and hands them out
//!   through a queryable work queue;
//! - **workers** (`worker-source` at the front, `result-sink` at the back) pull one frame at a
//!   time, process it and publish the result;
//! - the **collector** (`collector`) restores the
//!   dispatcher's order and feeds its own sinks (an MCAP file).
//!
//! Why a work queue rather than a partition of sequence numbers: a worker asks
//! for a frame only when it is free, so a slow host or a busy core takes
//! fewer frames without any tuning, a worker can join mid-run, and when one
//! dies only the frames it had taken are at stake; a fixed partition would stall
//! on the slowest worker and would have to be recomputed whenever membership
//! changes.
//!
//! Exactly once: the dispatcher numbers the frames it receives with gapless
//! tickets and keeps each frame until the collector reports it written
//! (`written`, a watermark). It publishes every assignment (`assigned`).
//! Workers hold a liveliness token; when one disappears, the collector asks
//! the dispatcher (`redo`, a queryable) to queue again the tickets that worker
//! had taken and not delivered. A ticket the collector waits for too long is
//! asked for again as well. Duplicates (a worker thought dead that was only
//! slow) are dropped by ticket, so the output holds every frame once, in order.
//!
//! Keys under the job's root `J` (the `job` parameter):
//!
//! | key | kind | from → to |
//! |---|---|---|
//! | `J/work` | queryable; reply: a frame, `idle` or `end` | worker → dispatcher |
//! | `J/assigned` | put `"TICKET WORKER"` | dispatcher → collector |
//! | `J/redo` | queryable; payload `"T1 T2 …"` | collector → dispatcher |
//! | `J/status` | queryable; reply JSON `{tickets, finished, written}` | collector → dispatcher |
//! | `J/written` | put `"W"` (tickets below W are written) | collector → dispatcher |
//! | `J/results` | put `lidarflow.EdgeFrame` | workers → collector |
//! | `J/workers/ID` | liveliness token | worker |
//! | `J/collector` | liveliness token (no work is handed out without one) | collector |
//!
//! Frames travel as `lidarflow.EdgeFrame` protobuf ([`codec`],
//! `data_schema/lidarflow/edge_frame.proto`).

pub mod codec;
#[cfg(feature = "zenoh")]
mod collector;
#[cfg(feature = "zenoh")]
mod dispatch;
#[cfg(feature = "zenoh")]
mod worker;

#[cfg(feature = "zenoh")]
pub use collector::{Collector, CollectorOptions};
#[cfg(feature = "zenoh")]
pub use dispatch::{WorkQueue, WorkQueueOptions};
#[cfg(feature = "zenoh")]
pub use worker::{ResultPublisher, WorkSource};

/// Default root of an edge's keys.
pub const DEFAULT_JOB: &str = "lidarflow/job";

/// Encoding schema name of frames on an edge.
pub const EDGE_FRAME_SCHEMA: &str = "lidarflow.EdgeFrame";

/// The keys of one job (see the module docs).
#[derive(Debug, Clone)]
pub struct Keys {
    root: String,
}

impl Keys {
    /// Keys under `root` (a trailing `/` is ignored).
    pub fn new(root: &str) -> Self {
        Self {
            root: root.trim_end_matches('/').to_string(),
        }
    }

    /// The job's root.
    pub fn root(&self) -> &str {
        &self.root
    }

    fn key(&self, leaf: &str) -> String {
        format!("{}/{leaf}", self.root)
    }

    /// The work queue.
    pub fn work(&self) -> String {
        self.key("work")
    }

    /// Assignment notices.
    pub fn assigned(&self) -> String {
        self.key("assigned")
    }

    /// Re-queue requests.
    pub fn redo(&self) -> String {
        self.key("redo")
    }

    /// The dispatcher's status.
    pub fn status(&self) -> String {
        self.key("status")
    }

    /// The collector's watermark.
    pub fn written(&self) -> String {
        self.key("written")
    }

    /// Processed frames.
    pub fn results(&self) -> String {
        self.key("results")
    }

    /// One worker's liveliness token.
    pub fn worker(&self, id: &str) -> String {
        self.key(&format!("workers/{id}"))
    }

    /// Every worker's token.
    pub fn workers(&self) -> String {
        self.key("workers/*")
    }

    /// The collector's liveliness token.
    pub fn collector(&self) -> String {
        self.key("collector")
    }
}

/// The worker id at the end of a worker token's key.
pub fn worker_id_of(token_key: &str) -> &str {
    token_key.rsplit('/').next().unwrap_or(token_key)
}

/// A control payload as text (empty when it is not UTF-8).
#[cfg(feature = "zenoh")]
fn payload_text(payload: &zenoh::bytes::ZBytes) -> String {
    payload.try_to_string().map(|s| s.into_owned()).unwrap_or_default()
}

/// Parse a whitespace-separated list of tickets.
pub fn parse_tickets(text: &str) -> Vec<u64> {
    text.split_whitespace().filter_map(|t| t.parse().ok()).collect()
}

/// The dispatcher's answer to `J/status`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Status {
    /// Tickets issued so far (the total once `finished`).
    pub tickets: u64,
    /// The source has ended: no ticket will be added.
    pub finished: bool,
    /// The collector's last watermark.
    pub written: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_sit_under_the_root() {
        let keys = Keys::new("fleet/run7/");
        assert_eq!(keys.work(), "fleet/run7/work");
        assert_eq!(keys.worker("abc"), "fleet/run7/workers/abc");
        assert_eq!(worker_id_of(&keys.worker("abc")), "abc");
        assert_eq!(parse_tickets(" 3 5\n9 x"), vec![3, 5, 9]);
    }
}
