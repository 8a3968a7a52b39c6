//! Edges: bounded channels between nodes, with their overflow policy.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;

use crossbeam_channel::{Receiver, Sender, TrySendError};

use crate::frame::Frame;

/// What a full edge does with a new frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Policy {
    /// Wait until the consumer takes a frame: nothing is lost, backpressure
    /// reaches the source. The default for replay.
    #[default]
    Block,
    /// Drop the oldest queued frame to make room: live sources never fall
    /// behind. Every drop is counted.
    DropOldest,
}

impl Policy {
    /// The name used in pipeline files.
    pub fn name(self) -> &'static str {
        match self {
            Policy::Block => "block",
            Policy::DropOldest => "drop-oldest",
        }
    }

    /// Parse a pipeline-file name.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "block" => Some(Policy::Block),
            "drop-oldest" => Some(Policy::DropOldest),
            _ => None,
        }
    }
}

/// Counters of one edge, read by the metrics.
#[derive(Debug, Default)]
pub(crate) struct EdgeStats {
    pub dropped: AtomicU64,
    pub high_water: AtomicUsize,
}

/// The sending end of one edge.
pub(crate) struct EdgeTx {
    tx: Sender<Arc<Frame>>,
    /// Kept only for `drop-oldest`, to evict from the front of a full queue.
    evict: Option<Receiver<Arc<Frame>>>,
    stats: Arc<EdgeStats>,
}

/// Create an edge of `capacity` frames with `policy`.
pub(crate) fn edge(capacity: usize, policy: Policy) -> (EdgeTx, Receiver<Arc<Frame>>, Arc<EdgeStats>) {
    let (tx, rx) = crossbeam_channel::bounded(capacity.max(1));
    let stats = Arc::new(EdgeStats::default());
    let evict = (policy == Policy::DropOldest).then(|| rx.clone());
    (
        EdgeTx {
            tx,
            evict,
            stats: stats.clone(),
        },
        rx,
        stats,
    )
}

impl EdgeTx {
    /// Send a frame under the edge's policy. Returns false when the consumer is gone.
    pub fn send(&self, mut frame: Arc<Frame>) -> bool {
        match &self.evict {
            None => {
                if self.tx.send(frame).is_err() {
                    return false;
                }
            }
            Some(evict) => loop {
                match self.tx.try_send(frame) {
                    Ok(()) => break,
                    Err(TrySendError::Full(back)) => {
                        frame = back;
                        if evict.try_recv().is_ok() {
                            self.stats.dropped.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    Err(TrySendError::Disconnected(_)) => return false,
                }
            },
        }
        self.stats.high_water.fetch_max(self.tx.len(), Ordering::Relaxed);
        true
    }
}

/// All edges leaving one node: fan-out shares the frame, never its points.
#[derive(Default)]
pub(crate) struct Outputs {
    edges: Vec<EdgeTx>,
}

impl Outputs {
    pub fn push(&mut self, edge: EdgeTx) {
        self.edges.push(edge);
    }

    /// Send the frame to every consumer; the last one gets the original `Arc`.
    pub fn send(&self, frame: Arc<Frame>) {
        if let Some((last, rest)) = self.edges.split_last() {
            for edge in rest {
                edge.send(frame.clone());
            }
            last.send(frame);
        }
    }
}
