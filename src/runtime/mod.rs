//! The dataflow runtime: one thread per node, bounded crossbeam channels
//! between them, in-order replicas, fan-out without copies, clean stops.
//!
//! A [`Pipeline`] is a graph of sources, operators and sinks. [`Pipeline::run`]
//! gives each node (each replica) its own thread, moves frames along bounded
//! edges, and returns a [`RunReport`] once every sink has finished, whether the
//! run ended normally, by an error, or by a stop request.

mod edge;
mod graph;
mod metrics;
mod operator;
mod reorder;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use crossbeam_channel::Receiver;
use indicatif::{ProgressBar, ProgressStyle};

pub use edge::Policy;
pub use graph::Role;
pub use metrics::{Latency, NodeReport, RunReport};
pub use operator::{Operator, OperatorFactory, Sink, Source, StopHandle};

pub(crate) use graph::{check_graph, GraphIssue, GraphNode};

use crate::error::{ConfigError, Error, Result, SeqLabel};
use crate::frame::Frame;
use edge::{EdgeStats, Outputs};
use metrics::ThreadStats;
use reorder::Reorder;

/// What a node does when its code fails on a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OnError {
    /// Report the error and stop the pipeline cleanly (sinks still finish).
    #[default]
    Stop,
    /// Report the frame as failed, count it, and carry on.
    Skip,
}

impl OnError {
    /// The name used in pipeline files.
    pub fn name(self) -> &'static str {
        match self {
            OnError::Stop => "stop",
            OnError::Skip => "skip",
        }
    }

    /// Parse a pipeline-file name.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "stop" => Some(OnError::Stop),
            "skip" => Some(OnError::Skip),
            _ => None,
        }
    }
}

/// Runtime settings of one node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NodeConfig {
    /// Capacity of the node's input edge, in frames.
    pub queue: usize,
    /// What the input edge does when full.
    pub policy: Policy,
    /// Parallel instances of a stateless operator (output order is kept).
    pub replicas: usize,
    /// What a failure on a frame does.
    pub on_error: OnError,
}

impl Default for NodeConfig {
    fn default() -> Self {
        Self {
            queue: 4,
            policy: Policy::Block,
            replicas: 1,
            on_error: OnError::Stop,
        }
    }
}

impl NodeConfig {
    /// Set the input queue capacity.
    pub fn queue(&mut self, frames: usize) -> &mut Self {
        self.queue = frames;
        self
    }
    /// Set the input edge policy.
    pub fn policy(&mut self, policy: Policy) -> &mut Self {
        self.policy = policy;
        self
    }
    /// Set the number of replicas (operators only).
    pub fn replicas(&mut self, n: usize) -> &mut Self {
        self.replicas = n;
        self
    }
    /// Set the error policy.
    pub fn on_error(&mut self, on_error: OnError) -> &mut Self {
        self.on_error = on_error;
        self
    }
}

/// The code a node runs.
pub enum NodeBody {
    /// A source instance.
    Source(Box<dyn Source>),
    /// A factory of operator instances (one per replica).
    Operator(OperatorFactory),
    /// A sink instance.
    Sink(Box<dyn Sink>),
}

impl NodeBody {
    /// The node's role in the graph.
    pub fn role(&self) -> Role {
        match self {
            NodeBody::Source(_) => Role::Source,
            NodeBody::Operator(_) => Role::Operator,
            NodeBody::Sink(_) => Role::Sink,
        }
    }
}

struct Node {
    id: String,
    op: String,
    inputs: Vec<String>,
    config: NodeConfig,
    body: NodeBody,
}

/// Options of one run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Setting this handle stops the run cleanly (Ctrl-C is wired to one by the CLI).
    pub stop: StopHandle,
    /// Show a progress bar on stderr when the sources know their length.
    pub progress: bool,
}

/// A graph of nodes, built from code or from a pipeline file.
pub struct Pipeline {
    name: String,
    nodes: Vec<Node>,
}

impl Pipeline {
    /// An empty pipeline.
    pub fn new(name: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            nodes: Vec::new(),
        }
    }

    /// The pipeline's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Add a node of any kind; `op` names its operator in metrics.
    pub fn add(&mut self, id: &str, op: &str, inputs: &[&str], body: NodeBody) -> &mut NodeConfig {
        self.nodes.push(Node {
            id: id.into(),
            op: op.into(),
            inputs: inputs.iter().map(|s| s.to_string()).collect(),
            config: NodeConfig::default(),
            body,
        });
        &mut self.nodes.last_mut().unwrap().config
    }

    /// Add a source.
    pub fn source(&mut self, id: &str, source: impl Source + 'static) -> &mut NodeConfig {
        let op = short_type_name_of(&source);
        self.add(id, op, &[], NodeBody::Source(Box::new(source)))
    }

    /// Add an operator fed by `input`; `factory` builds one instance per replica.
    pub fn operator<O, F>(&mut self, id: &str, input: &str, factory: F) -> &mut NodeConfig
    where
        O: Operator + 'static,
        F: Fn() -> Result<O> + Send + Sync + 'static,
    {
        let op = short_type_name::<O>();
        let factory: OperatorFactory = Box::new(move || Ok(Box::new(factory()?) as Box<dyn Operator>));
        self.add(id, op, &[input], NodeBody::Operator(factory))
    }

    /// Add a sink fed by `input`.
    pub fn sink(&mut self, id: &str, input: &str, sink: impl Sink + 'static) -> &mut NodeConfig {
        let op = short_type_name_of(&sink);
        self.add(id, op, &[input], NodeBody::Sink(Box::new(sink)))
    }

    /// Check the graph's shape.
    pub(crate) fn topological_order(&self) -> std::result::Result<Vec<usize>, GraphIssue> {
        let view: Vec<GraphNode<'_>> = self
            .nodes
            .iter()
            .map(|n| GraphNode {
                id: &n.id,
                role: n.body.role(),
                inputs: &n.inputs,
            })
            .collect();
        check_graph(&view)
    }

    /// Run to the end of the sources, an error, or a stop request. Returns
    /// `Err` only when the graph is malformed; failures during the run are in
    /// [`RunReport::error`], after every sink has finished.
    pub fn run(self, options: &RunOptions) -> Result<RunReport> {
        let order = self.topological_order().map_err(|issue| {
            let node = issue.node.map(|i| format!("{}.", self.nodes[i].id)).unwrap_or_default();
            ConfigError {
                origin: format!("pipeline '{}'", self.name),
                line: None,
                key: Some(format!("{node}{}", issue.key)),
                message: issue.message,
            }
        })?;
        for n in &self.nodes {
            if n.config.replicas == 0 || n.config.queue == 0 {
                return Err(Error::msg(format!(
                    "node '{}': replicas and queue must be at least 1",
                    n.id
                )));
            }
            if n.config.replicas > 1 && n.body.role() != Role::Operator {
                return Err(Error::msg(format!("node '{}': only operators can have replicas", n.id)));
            }
        }
        execute(self.nodes, &order, options)
    }
}

fn short_type_name<T>() -> &'static str {
    let full = std::any::type_name::<T>();
    full.rsplit("::").next().unwrap_or(full)
}

fn short_type_name_of<T>(_: &T) -> &'static str {
    short_type_name::<T>()
}

/// What every thread of a node shares: its id, error policy, the stop flag and
/// the pipeline's first error.
#[derive(Clone)]
struct NodeContext {
    id: Arc<str>,
    on_error: OnError,
    stop: StopHandle,
    first_error: Arc<Mutex<Option<Error>>>,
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

struct Spawned {
    node: usize,
    handle: std::thread::JoinHandle<(ThreadStats, Vec<std::path::PathBuf>)>,
}

fn execute(mut nodes: Vec<Node>, order: &[usize], options: &RunOptions) -> Result<RunReport> {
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
    let progress = progress_bar(&nodes, options);
    let first_error = Arc::new(Mutex::new(None));
    let mut spawned = Vec::new();
    let mut bodies: Vec<Option<NodeBody>> = nodes.iter_mut().map(|_| None).collect();
    for (i, n) in nodes.iter_mut().enumerate() {
        bodies[i] = Some(std::mem::replace(&mut n.body, NodeBody::Sink(Box::new(Discard))));
    }

    let mut outputs: Vec<Option<Outputs>> = outputs.into_iter().map(Some).collect();
    for &i in order {
        let ctx = NodeContext {
            id: nodes[i].id.as_str().into(),
            on_error: nodes[i].config.on_error,
            stop: options.stop.clone(),
            first_error: first_error.clone(),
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
                let handle = spawn(Box::new(move || run_sink(sink, rx, ctx, tick)))?;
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

    let reports = nodes
        .iter()
        .zip(merged.iter_mut())
        .zip(edge_stats)
        .map(|((n, stats), edge)| NodeReport {
            id: n.id.clone(),
            op: n.op.clone(),
            frames_in: stats.frames_in,
            frames_out: stats.frames_out,
            dropped: edge
                .as_ref()
                .map_or(0, |e| e.dropped.load(std::sync::atomic::Ordering::Relaxed)),
            failed: stats.failed,
            latency_ms: Latency::from_ns(&mut stats.latencies_ns),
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

fn run_source(mut source: Box<dyn Source>, out: Outputs, ctx: NodeContext, tick: Option<ProgressBar>) -> ThreadStats {
    let mut stats = ThreadStats::default();
    while !ctx.stop.is_stopped() {
        let began = Instant::now();
        match guarded(|| source.next(&ctx.stop)) {
            Ok(Some(frame)) => {
                stats.record(began.elapsed());
                stats.frames_out += 1;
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
    stats
}

struct Intake {
    rx: Receiver<Arc<Frame>>,
    next_ticket: u64,
}

/// What the replicas of one operator share: the input (tickets handed out in
/// arrival order) and the reorder buffer in front of the outputs.
struct ReplicaShared {
    intake: Mutex<Intake>,
    ordered: Mutex<(Reorder, Outputs)>,
}

fn run_replica(instance: Result<Box<dyn Operator>>, shared: &ReplicaShared, ctx: NodeContext) -> ThreadStats {
    let mut stats = ThreadStats::default();
    let mut op = match instance {
        Ok(op) => Some(op),
        Err(e) => {
            ctx.fail(SeqLabel::Finish, e, &mut stats);
            None
        }
    };
    let mut ready = Vec::with_capacity(4);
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
            (seq, result)
        });
        let done = match result {
            Some((_, Ok(frame))) => {
                stats.frames_out += 1;
                Some(Arc::new(frame))
            }
            Some((seq, Err(e))) => {
                ctx.fail(SeqLabel::Frame(seq), e, &mut stats);
                None
            }
            None => None,
        };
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

fn run_sink(
    mut sink: Box<dyn Sink>,
    rx: Receiver<Arc<Frame>>,
    ctx: NodeContext,
    tick: Option<ProgressBar>,
) -> (ThreadStats, Vec<std::path::PathBuf>) {
    let mut stats = ThreadStats::default();
    let mut writing = true;
    // Keep receiving after a write failure so upstream never blocks on a dead sink.
    for frame in rx {
        stats.frames_in += 1;
        let seq = frame.seq;
        if writing {
            let began = Instant::now();
            let result = guarded(|| sink.consume(frame));
            stats.record(began.elapsed());
            match result {
                Ok(()) => stats.frames_out += 1,
                Err(e) => writing = ctx.fail(SeqLabel::Frame(seq), e, &mut stats),
            }
        }
        if let Some(bar) = &tick {
            bar.inc(1);
        }
    }
    if let Err(e) = guarded(|| sink.finish()) {
        ctx.fail(SeqLabel::Finish, e, &mut stats);
    }
    (stats, sink.outputs())
}
