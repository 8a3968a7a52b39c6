//! `mcap-sink`: labelled clouds and boxes written to an MCAP output log
//! ([`OutputLog`]), with the input log's channels copied through.

use std::path::PathBuf;

use mcap::Compression;

use super::{OpSpec, ParamDefault, ParamKind, ParamSpec};
use crate::error::Result;
use crate::frame::Frame;
use crate::io::output_log::{OutputEncoding, OutputLog, OutputLogOptions};
use crate::runtime::{NodeBody, Role, Sink};

pub(super) const SPEC: OpSpec = OpSpec {
    name: "mcap-sink",
    role: Role::Sink,
    summary: "Writes per-point labels (semantic u16, instance u32, cluster u32, segment u32 beside the input's x, y, z, intensity) and boxes to MCAP, with the input log's channels copied through.",
    params: &[
        ParamSpec { name: "path", kind: ParamKind::Path, default: ParamDefault::Required, doc: "the output MCAP file (its folder is created)" },
        ParamSpec { name: "encoding", kind: ParamKind::Choice(&["auto", "foxglove", "ros2"]), default: ParamDefault::Value("\"auto\""), doc: "auto = ROS 2 messages for ROS 2 input, Foxglove schemas otherwise" },
        ParamSpec { name: "labels_topic", kind: ParamKind::Str, default: ParamDefault::Value("\"/lidarflow/labels\""), doc: "topic of the labelled clouds" },
        ParamSpec { name: "boxes_topic", kind: ParamKind::Str, default: ParamDefault::Value("\"/lidarflow/boxes\""), doc: "topic of the boxes" },
        ParamSpec { name: "passthrough", kind: ParamKind::Bool, default: ParamDefault::Value("true"), doc: "copy every channel of the input log" },
        ParamSpec { name: "compression", kind: ParamKind::Choice(&["zstd", "lz4", "none"]), default: ParamDefault::Value("\"zstd\""), doc: "chunk compression" },
    ],
    replicable: false,
    build: |p, ctx| {
        let options = OutputLogOptions {
            encoding: match p.str("encoding") {
                "foxglove" => OutputEncoding::Foxglove,
                "ros2" => OutputEncoding::Ros2,
                _ => OutputEncoding::Auto,
            },
            labels_topic: p.str("labels_topic").into(),
            boxes_topic: p.str("boxes_topic").into(),
            passthrough: p.bool("passthrough"),
            compression: match p.str("compression") {
                "lz4" => Some(Compression::Lz4),
                "none" => None,
                _ => Some(Compression::Zstd),
            },
        };
        Ok(NodeBody::Sink(Box::new(OutputLog::create(&p.path("path"), options, ctx.classes.clone())?)))
    },
};

impl Sink for OutputLog {
    fn write(&mut self, frame: &Frame) -> Result<()> {
        OutputLog::write(self, frame)
    }

    fn sync(&mut self) -> Result<()> {
        OutputLog::sync(self)
    }

    fn finish(&mut self) -> Result<()> {
        OutputLog::finish(self)
    }

    fn outputs(&self) -> Vec<PathBuf> {
        vec![self.path().to_path_buf()]
    }
}
