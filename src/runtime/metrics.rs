//! Per-node run metrics: counts, latency percentiles, busy time, queue depth.

use std::path::PathBuf;
use std::time::Duration;

use serde::Serialize;

/// What one thread of a node measured; replicas' counts are merged.
#[derive(Debug, Default)]
pub(crate) struct ThreadStats {
    pub frames_in: u64,
    pub frames_out: u64,
    pub failed: u64,
    /// Input lost before the node's edges (a live source's own drops).
    pub dropped: u64,
    pub busy: Duration,
    /// Per-frame time spent in the node's own code, nanoseconds.
    pub latencies_ns: Vec<u64>,
}

impl ThreadStats {
    pub fn record(&mut self, took: Duration) {
        self.busy += took;
        self.latencies_ns.push(took.as_nanos() as u64);
    }

    pub fn merge(&mut self, other: ThreadStats) {
        self.frames_in += other.frames_in;
        self.frames_out += other.frames_out;
        self.failed += other.failed;
        self.dropped += other.dropped;
        self.busy += other.busy;
        self.latencies_ns.extend(other.latencies_ns);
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
    /// Percentiles of a set of durations in nanoseconds.
    pub fn from_ns(samples: &mut [u64]) -> Self {
        if samples.is_empty() {
            return Self::default();
        }
        samples.sort_unstable();
        let rank = |q: f64| {
            let r = (q * samples.len() as f64).ceil() as usize;
            samples[r.clamp(1, samples.len()) - 1] as f64 / 1e6
        };
        Self {
            p50: rank(0.50),
            p99: rank(0.99),
            max: *samples.last().unwrap() as f64 / 1e6,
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

    #[test]
    fn nearest_rank_percentiles() {
        let mut ns: Vec<u64> = (1..=100).map(|i| i * 1_000_000).collect();
        let l = Latency::from_ns(&mut ns);
        assert_eq!((l.p50, l.p99, l.max), (50.0, 99.0, 100.0));
        let mut one = vec![2_500_000];
        assert_eq!(Latency::from_ns(&mut one).p99, 2.5);
        assert_eq!(Latency::from_ns(&mut []), Latency::default());
    }
}
