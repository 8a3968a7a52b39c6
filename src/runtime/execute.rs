//! Running a checked pipeline: edges wired, one thread per node (per
//! replica), joined in order, the report assembled.

use std::sync::{Arc, Mutex};
use std::time::Instant;

use crossbeam_channel::Receiver;
use indicatif::{ProgressBar, ProgressStyle};

use super::builder::{Node, NodeBody, RunOptions};
use super::edge::{self, EdgeStats, Outputs};
use super::graph::Role;
use super::metrics::{Latency, NodeReport, RunReport, ThreadStats};
use super::operator::Sink;
use super::receipts::SinkProgress;
use super::reorder::Reorder;
use super::status::{report_until, LiveCounts, Watched};
use super::threads::{run_replica, run_sink, run_source, Intake, NodeContext, ReplicaShared};
use crate::error::{Error, Result};
use crate::frame::Frame;

struct Spawned {
    node: usize,
    handle: std::thread::JoinHandle<(ThreadStats, Vec<std::path::PathBuf>)>,
}

pub(super) fn execute(mut nodes: Vec<Node>, order: &[usize], options: &RunOptions) -> Result<RunReport> {
    let start = Instant::now();
    let index: std::collections::HashMap<String, usize> =
        nodes.iter().enumerate().map(|(i, n)| (n.id.clone(), i)).collect();

    // Edges: each non-source node owns its input edge; producers hold the senders.
    let mut outputs: Vec<Outputs> = nodes.iter().map(|_| Outputs::default()).collect();
    let mut inputs: Vec<Option<Receiver<Arc<Frame>>>> = nodes.iter().map(|_| None).collect();
    let mut edge_stats: Vec<Option<Arc<EdgeStats>>> = nodes.iter().map(|_| None).collect();
    for (i, n) in nodes.iter().enumerate() {
        if let Some(input) = n.inputs.first() {
            let (tx, rx, stats) = edge::edge(n.config.queue, n.config.policy);
            outputs[index[input]].push(tx);
            inputs[i] = Some(rx);
            edge_stats[i] = Some(stats);
        }
    }

    let first_sink = order.iter().copied().find(|&i| nodes[i].body.role() == Role::Sink);
    let progress = if options.status.is_some() {
        None
    } else {
        progress_bar(&nodes, options)
    };
    let live: Vec<Arc<LiveCounts>> = nodes
        .iter()
        .map(|_| Arc::new(LiveCounts::new(options.status.is_some())))
        .collect();
    let first_error = Arc::new(Mutex::new(None));
    let mut spawned = Vec::new();
    let mut bodies: Vec<Option<NodeBody>> = nodes.iter_mut().map(|_| None).collect();
    for (i, n) in nodes.iter_mut().enumerate() {
        bodies[i] = Some(std::mem::replace(&mut n.body, NodeBody::Sink(Box::new(Discard))));
    }

    // Sources that must hear what is written make every sink sync each frame.
    let receipts: Vec<_> = bodies
        .iter()
        .filter_map(|b| match b {
            Some(NodeBody::Source(source)) => source.write_receipts(),
            _ => None,
        })
        .collect();
    let sinks = bodies.iter().filter(|b| matches!(b, Some(NodeBody::Sink(_)))).count();
    let sink_progress = (!receipts.is_empty()).then(|| Arc::new(SinkProgress::new(sinks, receipts)));
    let mut sink_index = 0;

    let mut outputs: Vec<Option<Outputs>> = outputs.into_iter().map(Some).collect();
    for &i in order {
        let ctx = NodeContext {
            id: nodes[i].id.as_str().into(),
            on_error: nodes[i].config.on_error,
            stop: options.stop.clone(),
            first_error: first_error.clone(),
            live: live[i].clone(),
        };
        let out = outputs[i].take().unwrap();
        let tick = if Some(i) == first_sink || (first_sink.is_none() && nodes[i].body.role() == Role::Source) {
            progress.clone()
        } else {
            None
        };
        let name = format!("lf-{}", nodes[i].id);
        let spawn = |f: Box<dyn FnOnce() -> (ThreadStats, Vec<std::path::PathBuf>) + Send>| {
            std::thread::Builder::new()
                .name(name.clone())
                .spawn(f)
                .map_err(|e| Error::msg(format!("cannot start a thread for node '{}': {e}", nodes[i].id)))
        };
        match bodies[i].take().unwrap() {
            NodeBody::Source(source) => {
                let handle = spawn(Box::new(move || (run_source(source, out, ctx, tick), Vec::new())))?;
                spawned.push(Spawned { node: i, handle });
            }
            NodeBody::Sink(sink) => {
                let rx = inputs[i].take().unwrap();
                let receipts = sink_progress.clone().map(|p| (p, sink_index));
                sink_index += 1;
                let handle = spawn(Box::new(move || run_sink(sink, rx, ctx, tick, receipts)))?;
                spawned.push(Spawned { node: i, handle });
            }
            NodeBody::Operator(factory) => {
                let shared = Arc::new(ReplicaShared {
                    intake: Mutex::new(Intake {
                        rx: inputs[i].take().unwrap(),
                        next_ticket: 0,
                    }),
                    ordered: Mutex::new((Reorder::new(), out)),
                });
                for _ in 0..nodes[i].config.replicas {
                    // An instance that fails to build stops the pipeline like a failing frame.
                    let instance = factory();
                    let (shared, ctx) = (shared.clone(), ctx.clone());
                    let handle = spawn(Box::new(move || (run_replica(instance, &shared, ctx), Vec::new())))?;
                    spawned.push(Spawned { node: i, handle });
                }
            }
        }
    }
    drop(inputs);
    let (status_done, status_thread) = match options.status {
        Some(every) => {
            let watched = nodes
                .iter()
                .zip(&live)
                .zip(&edge_stats)
                .map(|((n, live), edge)| Watched {
                    id: n.id.clone(),
                    live: live.clone(),
                    edge: edge.clone(),
                })
                .collect();
            let (done, until) = crossbeam_channel::bounded::<()>(0);
            let thread = std::thread::Builder::new()
                .name("lf-status".into())
                .spawn(move || report_until(until, every, start, watched))
                .map_err(|e| Error::msg(format!("cannot start the status thread: {e}")))?;
            (Some(done), Some(thread))
        }
        None => (None, None),
    };

    let mut merged: Vec<ThreadStats> = nodes.iter().map(|_| ThreadStats::default()).collect();
    let mut written = Vec::new();
    for s in spawned {
        let (stats, files) = s.handle.join().expect("node threads catch their panics");
        merged[s.node].merge(stats);
        written.extend(files);
    }
    if let Some(bar) = progress {
        bar.finish_and_clear();
    }
    drop(status_done);
    if let Some(thread) = status_thread {
        thread.join().expect("the status thread does not panic");
    }

    let reports = nodes
        .iter()
        .zip(merged.iter_mut())
        .zip(edge_stats)
        .map(|((n, stats), edge)| NodeReport {
            id: n.id.clone(),
            op: n.op.clone(),
            frames_in: stats.frames_in,
            frames_out: stats.frames_out,
            dropped: stats.dropped
                + edge
                    .as_ref()
                    .map_or(0, |e| e.dropped.load(std::sync::atomic::Ordering::Relaxed)),
            failed: stats.failed,
            latency_ms: Latency::of(stats),
            busy_s: stats.busy.as_secs_f64(),
            queue_max: edge
                .as_ref()
                .map_or(0, |e| e.high_water.load(std::sync::atomic::Ordering::Relaxed)),
        })
        .collect();
    let error = first_error.lock().unwrap().take();
    Ok(RunReport {
        wall_s: start.elapsed().as_secs_f64(),
        nodes: reports,
        outputs: written,
        interrupted: options.stop.is_stopped() && error.is_none(),
        error,
    })
}

fn progress_bar(nodes: &[Node], options: &RunOptions) -> Option<ProgressBar> {
    if !options.progress {
        return None;
    }
    let mut total = 0;
    for n in nodes {
        if let NodeBody::Source(s) = &n.body {
            total += s.len_hint()?;
        }
    }
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} frames ({per_sec}, eta {eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    Some(bar)
}

/// Placeholder left behind when a node's body moves into its thread.
struct Discard;
impl Sink for Discard {
    fn write(&mut self, _: &Frame) -> Result<()> {
        Ok(())
    }
    fn finish(&mut self) -> Result<()> {
        Ok(())
    }
}
