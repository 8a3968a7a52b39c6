//! Restores input order after a replicated stage.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::frame::Frame;

/// Frames leave a replicated node in the order they entered it: each frame gets
/// a ticket at intake, and a completed frame waits here until every earlier
/// ticket is done. A skipped frame completes its ticket with `None`.
pub(crate) struct Reorder {
    next: u64,
    pending: BTreeMap<u64, Option<Arc<Frame>>>,
}

impl Reorder {
    pub fn new() -> Self {
        Self {
            next: 0,
            pending: BTreeMap::new(),
        }
    }

    /// Record ticket `ticket` as done and return the frames now releasable, in order.
    pub fn complete(&mut self, ticket: u64, frame: Option<Arc<Frame>>, out: &mut Vec<Arc<Frame>>) {
        self.pending.insert(ticket, frame);
        while let Some(item) = self.pending.remove(&self.next) {
            out.extend(item);
            self.next += 1;
        }
    }

    /// Frames waiting for an earlier ticket.
    #[cfg(test)]
    pub fn waiting(&self) -> usize {
        self.pending.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(seq: u64) -> Arc<Frame> {
        Arc::new(Frame {
            seq,
            ..Frame::default()
        })
    }

    #[test]
    fn releases_in_ticket_order_and_skips_empty_tickets() {
        let mut r = Reorder::new();
        let mut out = Vec::new();
        r.complete(2, Some(frame(2)), &mut out);
        r.complete(1, None, &mut out);
        assert!(out.is_empty());
        assert_eq!(r.waiting(), 2);
        r.complete(0, Some(frame(0)), &mut out);
        let seqs: Vec<u64> = out.iter().map(|f| f.seq).collect();
        assert_eq!(seqs, vec![0, 2]);
        assert_eq!(r.waiting(), 0);
    }
}
