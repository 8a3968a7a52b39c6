//! The dataflow runtime: one thread per node, bounded crossbeam channels
//! between them, in-order replicas, fan-out (shared by sinks; an operator
//! sharing its input gets its own copy), clean stops.
//!
//! A [`Pipeline`] is a graph of sources, operators and sinks. [`Pipeline::run`]
//! gives each node (each replica) its own thread, moves frames along bounded
//! edges, and returns a [`RunReport`] once every sink has finished, whether the
//! run ended normally, by an error, or by a stop request.
//!
//! One concept per file: [`config`](NodeConfig) (a node's settings), the
//! builder ([`Pipeline`]), the executor (wiring edges and threads), the node
//! threads' loops, and below them edges, the graph check, metrics and the
//! reorder buffer.

mod builder;
mod config;
mod edge;
mod execute;
mod graph;
mod metrics;
mod operator;
mod receipts;
mod reorder;
mod status;
mod threads;

pub use builder::{NodeBody, Pipeline, RunOptions};
pub use config::{NodeConfig, OnError};
pub use edge::Policy;
pub use graph::Role;
pub use metrics::{Latency, NodeReport, RunReport};
pub use operator::{Operator, OperatorFactory, Sink, Source, SourceLosses, StopHandle, WriteReceipts};
pub use status::{status_line, NodeStatus};

pub(crate) use graph::{check_graph, GraphNode};
