//! `drive-log-sink`: frames recorded as a drive log ([`DriveLogWriter`]), what
//! `lidarflow simulate` writes.

use std::path::PathBuf;

use super::{OpSpec, ParamDefault, ParamKind, ParamSpec};
use crate::error::Result;
use crate::frame::Frame;
use crate::io::drive_log::DriveLogWriter;
use crate::runtime::{NodeBody, Role, Sink};

pub(super) const SPEC: OpSpec = OpSpec {
    name: "drive-log-sink",
    role: Role::Sink,
    summary: "Records frames as a drive log: the cloud, its ground truth (labels, boxes, ignore regions), weak labels and ego pose (what `lidarflow simulate` writes).",
    params: &[
        ParamSpec { name: "path", kind: ParamKind::Path, default: ParamDefault::Required, doc: "the output MCAP file" },
        ParamSpec { name: "prefix", kind: ParamKind::Str, default: ParamDefault::Value("\"/sim\""), doc: "topic prefix (/sim, /kitti)" },
    ],
    replicable: false,
    build: |p, ctx| Ok(NodeBody::Sink(Box::new(DriveLogWriter::create(&p.path("path"), p.str("prefix"), ctx.classes.clone())?))),
};

impl Sink for DriveLogWriter {
    fn write(&mut self, frame: &Frame) -> Result<()> {
        DriveLogWriter::write(self, frame)
    }

    fn finish(&mut self) -> Result<()> {
        DriveLogWriter::finish(self)
    }

    fn outputs(&self) -> Vec<PathBuf> {
        vec![self.path().to_path_buf()]
    }
}
