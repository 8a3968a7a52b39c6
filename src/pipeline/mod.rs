//! Pipeline files and the operator registry.
//!
//! A pipeline file names nodes, their operators, inputs and parameters. It is
//! parsed strictly ([`PipelineFile`]), overridden from the command line
//! (`--set node.key=value`), checked against the [`registry`] and built into a
//! runnable [`Pipeline`](crate::runtime::Pipeline).

mod file;
mod registry;
mod schema;

pub use file::{PipelineFile, ResolvedNode, ResolvedPipeline, NODE_KEYS, PIPELINE_KEYS};
pub use registry::{find_op, registry, BuildContext, BuildFn, OpSpec, ParamKind, ParamSpec, Params, Value};
pub use schema::pipeline_schema;

use std::path::Path;

use crate::error::Result;
use crate::runtime::Pipeline;

/// Load a pipeline file, apply `--set` overrides and build it.
pub fn load(path: &Path, sets: &[String], ctx: &BuildContext) -> Result<Pipeline> {
    let mut file = PipelineFile::load(path)?;
    for s in sets {
        file.set(s)?;
    }
    file.build(ctx)
}

/// The operator list as `lidarflow ops` prints it.
pub fn describe_ops() -> String {
    let mut out = String::from("Common node keys:\n");
    for (k, kind, doc) in NODE_KEYS {
        out += &format!("  {k:<12} {:<24} {doc}\n", kind.describe());
    }
    for spec in registry() {
        out += &format!(
            "\n{} ({}{})\n  {}\n",
            spec.name,
            spec.role.name(),
            if spec.replicable { ", replicable" } else { "" },
            spec.summary
        );
        for p in spec.params {
            let default = p.default.map_or("required".to_string(), |d| format!("default {d}"));
            out += &format!("  {:<18} {:<24} {:<20} {}\n", p.name, p.kind.describe(), default, p.doc);
        }
    }
    out
}
