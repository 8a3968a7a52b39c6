//! `identity`: passes frames through unchanged.

use super::OpSpec;
use crate::error::Result;
use crate::frame::Frame;
use crate::runtime::{NodeBody, Operator, Role};

pub(super) const SPEC: OpSpec = OpSpec {
    name: "identity",
    role: Role::Operator,
    summary: "Passes every frame through unchanged; measures the runtime's own cost per hop.",
    params: &[],
    replicable: true,
    build: |_, _| {
        Ok(NodeBody::Operator(Box::new(|| {
            Ok(Box::new(Identity) as Box<dyn Operator>)
        })))
    },
};

/// The no-op stage.
#[derive(Debug, Clone, Copy, Default)]
pub struct Identity;

impl Operator for Identity {
    fn process(&mut self, frame: Frame) -> Result<Frame> {
        Ok(frame)
    }
}
