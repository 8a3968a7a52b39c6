//! A node's runtime settings: its input queue, what a full queue does,
//! replicas, and what a failure does.

use super::edge::Policy;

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
