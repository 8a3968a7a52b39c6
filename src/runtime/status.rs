//! The live status line: every few seconds, one line on stderr with each
//! node's frames in and out, drops and median time over the last interval, so
//! a live pipeline does not look dead until it stops.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError};
use hdrhistogram::Histogram;

use super::edge::EdgeStats;
use super::metrics::ThreadStats;

/// One node's counters as its threads publish them while the run goes on.
#[derive(Debug)]
pub(super) struct LiveCounts {
    frames_in: AtomicU64,
    frames_out: AtomicU64,
    failed: AtomicU64,
    dropped: AtomicU64,
    /// Time per frame since the last status line, nanoseconds, to 1%; only
    /// kept when a status line is shown.
    recent: Option<Mutex<Histogram<u32>>>,
}

impl LiveCounts {
    /// Counters; with `latency`, also the median time per interval.
    pub(super) fn new(latency: bool) -> Self {
        Self {
            frames_in: AtomicU64::new(0),
            frames_out: AtomicU64::new(0),
            failed: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            recent: latency.then(|| {
                Mutex::new(Histogram::new_with_bounds(1, 3_600_000_000_000, 2).expect("constant, valid bounds"))
            }),
        }
    }
}

/// A thread's running totals; also what it has already added to its node's
/// [`LiveCounts`], so a replica adds only what is new.
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub(super) struct Counts {
    pub(super) frames_in: u64,
    pub(super) frames_out: u64,
    pub(super) failed: u64,
    pub(super) dropped: u64,
}

impl Counts {
    /// The totals `stats` holds.
    pub(super) fn of(stats: &ThreadStats) -> Self {
        Self {
            frames_in: stats.frames_in,
            frames_out: stats.frames_out,
            failed: stats.failed,
            dropped: stats.dropped,
        }
    }
}

impl LiveCounts {
    /// Add what the thread counted since `published` (now `now`), and one frame's time.
    pub(super) fn publish(&self, now: Counts, published: &mut Counts, took: Option<Duration>) {
        let add = |counter: &AtomicU64, now: u64, before: &mut u64| {
            counter.fetch_add(now.saturating_sub(*before), Ordering::Relaxed);
            *before = now;
        };
        add(&self.frames_in, now.frames_in, &mut published.frames_in);
        add(&self.frames_out, now.frames_out, &mut published.frames_out);
        add(&self.failed, now.failed, &mut published.failed);
        add(&self.dropped, now.dropped, &mut published.dropped);
        if let (Some(took), Some(recent)) = (took, &self.recent) {
            let ns = took.as_nanos().min(u64::MAX as u128) as u64;
            recent.lock().unwrap().saturating_record(ns.max(1));
        }
    }
}

/// One node as the status line shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeStatus {
    /// Node id.
    pub id: String,
    /// Frames received (sources: none).
    pub frames_in: u64,
    /// Frames passed on or written.
    pub frames_out: u64,
    /// Frames dropped on the node's input edge or by a live source.
    pub dropped: u64,
    /// Frames that failed and were skipped.
    pub failed: u64,
    /// Median time per frame over the interval, ms (`None`: no frame in it).
    pub p50_ms: Option<f64>,
}

/// The status line: elapsed time, then each node.
pub fn status_line(elapsed: Duration, nodes: &[NodeStatus]) -> String {
    let parts: Vec<String> = nodes
        .iter()
        .map(|n| {
            let mut part = format!("{} {}/{}", n.id, n.frames_in, n.frames_out);
            if n.dropped > 0 {
                part += &format!(" drop {}", n.dropped);
            }
            if n.failed > 0 {
                part += &format!(" fail {}", n.failed);
            }
            match n.p50_ms {
                Some(ms) => part += &format!(" p50 {ms:.1} ms"),
                None => part += " idle",
            }
            part
        })
        .collect();
    format!("[{:>7.1} s] in/out: {}", elapsed.as_secs_f64(), parts.join(" | "))
}

/// What the status thread reads: each node's id, counters and input edge.
pub(super) struct Watched {
    pub(super) id: String,
    pub(super) live: Arc<LiveCounts>,
    pub(super) edge: Option<Arc<EdgeStats>>,
}

impl Watched {
    fn snapshot(&self) -> NodeStatus {
        let p50_ms = self.live.recent.as_ref().and_then(|recent| {
            let mut recent = recent.lock().unwrap();
            let p50 = (!recent.is_empty()).then(|| recent.value_at_quantile(0.5) as f64 / 1e6);
            recent.reset();
            p50
        });
        NodeStatus {
            id: self.id.clone(),
            frames_in: self.live.frames_in.load(Ordering::Relaxed),
            frames_out: self.live.frames_out.load(Ordering::Relaxed),
            dropped: self.live.dropped.load(Ordering::Relaxed)
                + self.edge.as_ref().map_or(0, |e| e.dropped.load(Ordering::Relaxed)),
            failed: self.live.failed.load(Ordering::Relaxed),
            p50_ms,
        }
    }
}

/// Print a status line every `every` until `done` closes.
pub(super) fn report_until(done: Receiver<()>, every: Duration, start: Instant, nodes: Vec<Watched>) {
    loop {
        match done.recv_timeout(every) {
            Err(RecvTimeoutError::Timeout) => {
                let snapshot: Vec<NodeStatus> = nodes.iter().map(Watched::snapshot).collect();
                eprintln!("{}", status_line(start.elapsed(), &snapshot));
            }
            _ => return,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_status_line_names_every_node_with_its_counts_drops_and_median() {
        let nodes = [
            NodeStatus {
                id: "source".into(),
                frames_in: 0,
                frames_out: 52,
                dropped: 3,
                failed: 0,
                p50_ms: Some(0.04),
            },
            NodeStatus {
                id: "segment".into(),
                frames_in: 49,
                frames_out: 48,
                dropped: 0,
                failed: 1,
                p50_ms: Some(61.31),
            },
            NodeStatus {
                id: "sink".into(),
                frames_in: 48,
                frames_out: 48,
                dropped: 0,
                failed: 0,
                p50_ms: None,
            },
        ];
        assert_eq!(
            status_line(Duration::from_millis(5_310), &nodes),
            "[    5.3 s] in/out: source 0/52 drop 3 p50 0.0 ms | segment 49/48 fail 1 p50 61.3 ms | sink 48/48 idle"
        );
    }

    #[test]
    fn replicas_add_only_what_is_new_and_the_median_covers_one_interval() {
        let live = LiveCounts::new(true);
        let (mut a, mut b) = (Counts::default(), Counts::default());
        let mut now = Counts {
            frames_in: 2,
            ..Counts::default()
        };
        live.publish(now, &mut a, Some(Duration::from_millis(10)));
        now.frames_in = 3;
        live.publish(now, &mut a, Some(Duration::from_millis(30)));
        live.publish(now, &mut b, None);
        let watched = Watched {
            id: "op".into(),
            live: Arc::new(live),
            edge: None,
        };
        let first = watched.snapshot();
        assert_eq!(first.frames_in, 6, "3 from each replica");
        assert!((first.p50_ms.unwrap() - 10.0).abs() < 0.1, "{first:?}");
        assert_eq!(watched.snapshot().p50_ms, None, "no frame since the last line");
    }
}
