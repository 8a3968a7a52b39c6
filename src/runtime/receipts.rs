//! Write receipts: how far every sink has written, for the sources that ask
//! ([`super::Source::write_receipts`]).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use super::operator::WriteReceipts;

/// The sinks' progress: per sink, one past the last sequence number it wrote
/// and synced; the minimum over the sinks is reported to the receipts.
pub(super) struct SinkProgress {
    written: Vec<AtomicU64>,
    /// The last minimum reported (reports only rise).
    reported: Mutex<u64>,
    receipts: Vec<Arc<dyn WriteReceipts>>,
}

impl SinkProgress {
    /// Progress of `sinks` sinks, reported to `receipts`.
    pub(super) fn new(sinks: usize, receipts: Vec<Arc<dyn WriteReceipts>>) -> Self {
        Self {
            written: (0..sinks).map(|_| AtomicU64::new(0)).collect(),
            reported: Mutex::new(0),
            receipts,
        }
    }

    /// Sink `sink` wrote and synced frame `seq` (sinks see frames in order).
    pub(super) fn wrote(&self, sink: usize, seq: u64) {
        self.written[sink].fetch_max(seq + 1, Ordering::SeqCst);
        self.report();
    }

    /// Sink `sink` has finished: it holds nobody back any more.
    pub(super) fn finished(&self, sink: usize) {
        self.written[sink].store(u64::MAX, Ordering::SeqCst);
        self.report();
    }

    fn report(&self) {
        let below = self
            .written
            .iter()
            .map(|w| w.load(Ordering::SeqCst))
            .min()
            .unwrap_or(u64::MAX);
        let mut reported = self.reported.lock().unwrap_or_else(|p| p.into_inner());
        if below > *reported && below != u64::MAX {
            *reported = below;
            for r in &self.receipts {
                r.written_below(below);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Default)]
    struct Heard(Mutex<Vec<u64>>);
    impl WriteReceipts for Heard {
        fn written_below(&self, seq: u64) {
            self.0.lock().unwrap().push(seq);
        }
    }

    #[test]
    fn a_frame_counts_as_written_once_every_sink_has_it() {
        let heard = Arc::new(Heard::default());
        let progress = SinkProgress::new(2, vec![heard.clone()]);
        progress.wrote(0, 0);
        progress.wrote(0, 1);
        assert!(heard.0.lock().unwrap().is_empty(), "sink 1 has written nothing");
        progress.wrote(1, 0);
        progress.wrote(1, 2); // frame 1 never reached sink 1 (dropped before it)
        progress.finished(0);
        assert_eq!(*heard.0.lock().unwrap(), vec![1, 2, 3]);
    }
}
