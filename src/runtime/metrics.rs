//! Per-node run metrics: counts, latency percentiles, busy time, queue depth.

use std::path::PathBuf;
use std::time::Duration;

use hdrhistogram::Histogram;
use serde::Serialize;

/// Latencies from 1 ns to an hour, to 3 significant digits (±0.1%): a few
/// hundred KB per node however long a live run goes.
fn latency_histogram() -> Histogram<u32> {
    Histogram::new_with_bounds(1, 3_600_000_000_000, 3).expect("constant, valid bounds")
}

/// What one thread of a node measured; replicas' counts are merged.
#[derive(Debug)]
pub(crate) struct ThreadStats {
    pub frames_in: u64,
    pub frames_out: u64,
    pub failed: u64,
    /// Input lost before the node's edges (a live source's own drops).
    pub dropped: u64,
    pub busy: Duration,
    /// Per-frame time spent in the node's own code, nanoseconds.
    pub latencies: Histogram<u32>,
    /// The slowest frame exactly, nanoseconds.
    pub max_ns: u64,
}

impl Default for ThreadStats {
    fn default() -> Self {
        Self {
            frames_in: 0,
            frames_out: 0,
            failed: 0,
            dropped: 0,
            busy: Duration::ZERO,
            latencies: latency_histogram(),
            max_ns: 0,
        }
    }
}

impl ThreadStats {
    pub fn record(&mut self, took: Duration) {
        self.busy += took;
        let ns = took.as_nanos().min(u64::MAX as u128) as u64;
        self.latencies.saturating_record(ns.max(1));
        self.max_ns = self.max_ns.max(ns);
    }

    pub fn merge(&mut self, other: ThreadStats) {
        self.frames_in += other.frames_in;
        self.frames_out += other.frames_out;
        self.failed += other.failed;
        self.dropped += other.dropped;
        self.busy += other.busy;
        self.latencies
            .add(&other.latencies)
            .expect("histograms of the same bounds");
        self.max_ns = self.max_ns.max(other.max_ns);
    }
}

/// Latency percentiles of a node, milliseconds (nearest rank).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Latency {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Slowest frame.
    pub max: f64,
}

impl Latency {
    /// Percentiles of a node's latency histogram (to its ±0.1%), and its exact maximum, in ms.
    pub(crate) fn of(stats: &ThreadStats) -> Self {
        let h = &stats.latencies;
        if h.is_empty() {
            return Self::default();
        }
        let ms = |ns: u64| ns as f64 / 1e6;
        Self {
            p50: ms(h.value_at_quantile(0.50)),
            p99: ms(h.value_at_quantile(0.99)),
            max: ms(stats.max_ns),
        }
    }
}

/// One node's figures for a whole run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NodeReport {
    /// Node id.
    pub id: String,
    /// Operator name.
    pub op: String,
    /// Frames received.
    pub frames_in: u64,
    /// Frames passed on (sources: produced).
    pub frames_out: u64,
    /// Frames dropped on this node's input edge (`drop-oldest`); for a live
    /// source, the samples it dropped because the pipeline was behind.
    pub dropped: u64,
    /// Frames that failed and were skipped (`on_error = "skip"`); for a live
    /// source, also the samples it could not decode.
    pub failed: u64,
    /// Time per frame in the node's own code.
    pub latency_ms: Latency,
    /// Total time in the node's own code, all replicas.
    pub busy_s: f64,
    /// Highest number of frames waiting on the input edge.
    pub queue_max: usize,
}

/// The outcome of a run: metrics, files written, and the error that stopped it.
#[derive(Debug, Serialize)]
pub struct RunReport {
    /// Wall-clock duration of the run, seconds.
    pub wall_s: f64,
    /// Per-node figures, in pipeline order.
    pub nodes: Vec<NodeReport>,
    /// Files the sinks wrote.
    #[serde(skip)]
    pub outputs: Vec<PathBuf>,
    /// Whether a stop request (Ctrl-C, SIGTERM, [`StopHandle`](super::StopHandle)) ended the run early.
    #[serde(skip)]
    pub interrupted: bool,
    /// The first error that stopped the pipeline; later ones are logged.
    #[serde(skip)]
    pub error: Option<crate::Error>,
}

impl RunReport {
    /// The figures of node `id`.
    pub fn node(&self, id: &str) -> Option<&NodeReport> {
        self.nodes.iter().find(|n| n.id == id)
    }

    /// `Err` with the stopping error, if any; the metrics are lost with it.
    pub fn into_result(self) -> crate::Result<RunReport> {
        match self.error {
            Some(_) => Err(self.error.unwrap()),
            None => Ok(self),
        }
    }

    /// The metrics as JSON, in the shape scripts rely on.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("metrics serialise")
    }

    /// The metrics as an aligned text table.
    pub fn table(&self) -> String {
        let mut out = format!(
            "{:<14} {:<14} {:>8} {:>8} {:>7} {:>6} {:>9} {:>9} {:>9} {:>8} {:>6}\n",
            "node", "op", "in", "out", "dropped", "failed", "p50 ms", "p99 ms", "max ms", "busy s", "queue"
        );
        for n in &self.nodes {
            out += &format!(
                "{:<14} {:<14} {:>8} {:>8} {:>7} {:>6} {:>9.3} {:>9.3} {:>9.3} {:>8.3} {:>6}\n",
                n.id,
                n.op,
                n.frames_in,
                n.frames_out,
                n.dropped,
                n.failed,
                n.latency_ms.p50,
                n.latency_ms.p99,
                n.latency_ms.max,
                n.busy_s,
                n.queue_max
            );
        }
        out + &format!("wall time {:.3} s\n", self.wall_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats_of(ms: impl IntoIterator<Item = f64>) -> ThreadStats {
        let mut s = ThreadStats::default();
        for v in ms {
            s.record(Duration::from_secs_f64(v / 1e3));
        }
        s
    }

    fn within(got: f64, want: f64) -> bool {
        (got - want).abs() <= want * 1e-3
    }

    #[test]
    fn percentiles_to_a_tenth_of_a_percent_and_the_exact_maximum() {
        let l = Latency::of(&stats_of((1..=100).map(|i| i as f64)));
        assert!(within(l.p50, 50.0) && within(l.p99, 99.0), "{l:?}");
        assert_eq!(l.max, 100.0);
        assert!(within(Latency::of(&stats_of([2.5])).p99, 2.5));
        assert_eq!(Latency::of(&ThreadStats::default()), Latency::default());
    }

    #[test]
    fn replicas_merge_and_memory_does_not_grow_with_frames() {
        let (mut a, b) = (
            stats_of((1..=50).map(|i| i as f64)),
            stats_of((51..=100).map(|i| i as f64)),
        );
        let size = a.latencies.distinct_values();
        a.merge(b);
        let l = Latency::of(&a);
        assert!(within(l.p50, 50.0) && within(l.p99, 99.0) && l.max == 100.0, "{l:?}");
        // A million more frames: the same histogram, no per-frame storage.
        let counts = a.latencies.distinct_values();
        for i in 0..1_000_000u64 {
            a.record(Duration::from_nanos(1_000_000 + i % 5_000_000));
        }
        assert_eq!(
            a.latencies.distinct_values(),
            counts,
            "the histogram's buckets are fixed"
        );
        assert_eq!(size, counts);
        assert_eq!(a.latencies.len(), 1_000_100);
    }
}
