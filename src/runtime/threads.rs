//! What each node's thread does: a source's loop, an operator replica's loop
//! (tickets in arrival order, results reordered), a sink's loop, and how a
//! failure or a panic in any of them is handled.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use crossbeam_channel::Receiver;
use indicatif::ProgressBar;

use super::config::OnError;
use super::edge::Outputs;
use super::metrics::ThreadStats;
use super::operator::{Operator, Sink, Source, StopHandle};
use super::receipts::SinkProgress;
use super::reorder::Reorder;
use super::status::{Counts, LiveCounts};
use crate::error::{Error, Result, SeqLabel};
use crate::frame::Frame;

/// What every thread of a node shares: its id, error policy, the stop flag and
/// the pipeline's first error.
#[derive(Clone)]
pub(super) struct NodeContext {
    pub(super) id: Arc<str>,
    pub(super) on_error: OnError,
    pub(super) stop: StopHandle,
    pub(super) first_error: Arc<Mutex<Option<Error>>>,
    /// The node's counters for the status line.
    pub(super) live: Arc<LiveCounts>,
}

impl NodeContext {
    /// Handle a failure; returns true when the node should carry on normally.
    fn fail(&self, seq: SeqLabel, error: Error, stats: &mut ThreadStats) -> bool {
        let error = Error::Node {
            node: self.id.to_string(),
            seq,
            source: Box::new(error),
        };
        if self.on_error == OnError::Skip && seq != SeqLabel::Finish {
            tracing::warn!("skipped: {error}");
            stats.failed += 1;
            return true;
        }
        tracing::error!("{error}");
        let mut slot = self.first_error.lock().unwrap();
        if slot.is_none() {
            *slot = Some(error);
        }
        self.stop.stop();
        false
    }
}

/// Run `f`, turning a panic into an error so one node cannot take the pipeline down silently.
fn guarded<T>(f: impl FnOnce() -> Result<T>) -> Result<T> {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or_else(|panic| {
        let what = panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".into());
        Err(Error::msg(format!("panicked: {what}")))
    })
}

pub(super) fn run_source(
    mut source: Box<dyn Source>,
    out: Outputs,
    ctx: NodeContext,
    tick: Option<ProgressBar>,
) -> ThreadStats {
    let mut stats = ThreadStats::default();
    let mut published = Counts::default();
    while !ctx.stop.is_stopped() {
        let began = Instant::now();
        match guarded(|| source.next(&ctx.stop)) {
            Ok(Some(frame)) => {
                let took = began.elapsed();
                stats.record(took);
                stats.frames_out += 1;
                let losses = source.losses();
                let now = Counts {
                    failed: stats.failed + losses.malformed,
                    dropped: stats.dropped + losses.dropped,
                    ..Counts::of(&stats)
                };
                ctx.live.publish(now, &mut published, Some(took));
                out.send(Arc::new(frame));
                if let Some(bar) = &tick {
                    bar.inc(1);
                }
            }
            Ok(None) => break,
            Err(e) => {
                if !ctx.fail(SeqLabel::Next, e, &mut stats) {
                    break;
                }
            }
        }
    }
    if let Err(e) = guarded(|| source.finish()) {
        ctx.fail(SeqLabel::Finish, e, &mut stats);
    }
    let losses = source.losses();
    stats.failed += losses.malformed;
    stats.dropped += losses.dropped;
    stats
}

pub(super) struct Intake {
    pub(super) rx: Receiver<Arc<Frame>>,
    pub(super) next_ticket: u64,
}

/// What the replicas of one operator share: the input (tickets handed out in
/// arrival order) and the reorder buffer in front of the outputs.
pub(super) struct ReplicaShared {
    pub(super) intake: Mutex<Intake>,
    pub(super) ordered: Mutex<(Reorder, Outputs)>,
}

pub(super) fn run_replica(
    instance: Result<Box<dyn Operator>>,
    shared: &ReplicaShared,
    ctx: NodeContext,
) -> ThreadStats {
    let mut stats = ThreadStats::default();
    let mut op = match instance {
        Ok(op) => Some(op),
        Err(e) => {
            ctx.fail(SeqLabel::Finish, e, &mut stats);
            None
        }
    };
    let mut ready = Vec::with_capacity(4);
    let mut published = Counts::default();
    loop {
        let (ticket, frame) = {
            let mut intake = shared.intake.lock().unwrap();
            let Ok(frame) = intake.rx.recv() else { break };
            intake.next_ticket += 1;
            (intake.next_ticket - 1, frame)
        };
        stats.frames_in += 1;
        let result = op.as_mut().map(|op| {
            // Unique in a linear chain; a frame fanned out to operators is copied on write.
            let frame = Arc::try_unwrap(frame).unwrap_or_else(|shared| (*shared).clone());
            let seq = frame.seq;
            let began = Instant::now();
            let result = guarded(|| op.process(frame));
            stats.record(began.elapsed());
            (seq, result, began.elapsed())
        });
        let took = result.as_ref().map(|r| r.2);
        let done = match result {
            Some((_, Ok(frame), _)) => {
                stats.frames_out += 1;
                Some(Arc::new(frame))
            }
            Some((seq, Err(e), _)) => {
                ctx.fail(SeqLabel::Frame(seq), e, &mut stats);
                None
            }
            None => None,
        };
        ctx.live.publish(Counts::of(&stats), &mut published, took);
        let mut ordered = shared.ordered.lock().unwrap();
        let (reorder, outputs) = &mut *ordered;
        reorder.complete(ticket, done, &mut ready);
        for frame in ready.drain(..) {
            outputs.send(frame);
        }
    }
    if let Some(mut op) = op {
        if let Err(e) = guarded(|| op.finish()) {
            ctx.fail(SeqLabel::Finish, e, &mut stats);
        }
    }
    stats
}

pub(super) fn run_sink(
    mut sink: Box<dyn Sink>,
    rx: Receiver<Arc<Frame>>,
    ctx: NodeContext,
    tick: Option<ProgressBar>,
    receipts: Option<(Arc<SinkProgress>, usize)>,
) -> (ThreadStats, Vec<std::path::PathBuf>) {
    let mut stats = ThreadStats::default();
    let mut writing = true;
    let mut published = Counts::default();
    // Keep receiving after a write failure so upstream never blocks on a dead sink.
    for frame in rx {
        stats.frames_in += 1;
        let seq = frame.seq;
        if writing {
            let began = Instant::now();
            let result = guarded(|| {
                sink.consume(frame)?;
                if receipts.is_some() {
                    sink.sync()?;
                }
                Ok(())
            });
            let took = began.elapsed();
            stats.record(took);
            match result {
                Ok(()) => {
                    stats.frames_out += 1;
                    if let Some((progress, index)) = &receipts {
                        progress.wrote(*index, seq);
                    }
                }
                Err(e) => writing = ctx.fail(SeqLabel::Frame(seq), e, &mut stats),
            }
            ctx.live.publish(Counts::of(&stats), &mut published, Some(took));
        }
        if let Some(bar) = &tick {
            bar.inc(1);
        }
    }
    match guarded(|| sink.finish()) {
        Err(e) => {
            ctx.fail(SeqLabel::Finish, e, &mut stats);
        }
        // A finished output holds every frame it took; one that failed holds nobody's receipt.
        Ok(()) if writing => {
            if let Some((progress, index)) = &receipts {
                progress.finished(*index);
            }
        }
        Ok(()) => {}
    }
    (stats, sink.outputs())
}
