//! Building a pipeline from code: nodes, their bodies and settings, checked
//! before the run.

use super::config::NodeConfig;
use super::execute::execute;
use super::graph::{check_graph, GraphIssue, GraphNode, Role};
use super::metrics::RunReport;
use super::operator::{Operator, OperatorFactory, Sink, Source, StopHandle};
use crate::error::{ConfigError, Error, Result};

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

pub(super) struct Node {
    pub(super) id: String,
    pub(super) op: String,
    pub(super) inputs: Vec<String>,
    pub(super) config: NodeConfig,
    pub(super) body: NodeBody,
}

/// Options of one run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Setting this handle stops the run cleanly (Ctrl-C is wired to one by the CLI).
    pub stop: StopHandle,
    /// Show a progress bar on stderr when the sources know their length.
    pub progress: bool,
    /// Print a status line on stderr this often (frames in and out per node,
    /// drops, median time); `None`: only the report at the end. Replaces the
    /// progress bar when set.
    pub status: Option<std::time::Duration>,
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

    /// Whether a source runs until stopped, not knowing its length (a live
    /// feed): such a run shows the status line by default.
    pub fn is_live(&self) -> bool {
        self.nodes
            .iter()
            .any(|n| matches!(&n.body, NodeBody::Source(s) if s.len_hint().is_none()))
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
