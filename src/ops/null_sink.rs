//! `null-sink`: consumes frames and counts them.

use super::OpSpec;
use crate::error::Result;
use crate::frame::Frame;
use crate::runtime::{NodeBody, Role, Sink};

pub(super) const SPEC: OpSpec = OpSpec {
    name: "null-sink",
    role: Role::Sink,
    summary: "Discards frames, logging how many frames and points it saw.",
    params: &[],
    replicable: false,
    build: |p, _| Ok(NodeBody::Sink(Box::new(NullSink::named(p.node())))),
};

/// Counts frames and points, then forgets them.
#[derive(Debug, Clone, Default)]
pub struct NullSink {
    name: String,
    /// Frames seen.
    pub frames: u64,
    /// Points seen.
    pub points: u64,
}

impl NullSink {
    /// A sink that logs its totals under `name`.
    pub fn named(name: &str) -> Self {
        Self {
            name: name.into(),
            ..Self::default()
        }
    }
}

impl Sink for NullSink {
    fn write(&mut self, frame: &Frame) -> Result<()> {
        self.frames += 1;
        self.points += frame.len() as u64;
        Ok(())
    }

    fn finish(&mut self) -> Result<()> {
        tracing::info!("{}: {} frames, {} points", self.name, self.frames, self.points);
        Ok(())
    }
}
