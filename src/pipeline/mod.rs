//! Pipeline files: parsed strictly ([`PipelineFile`]), overridden from the
//! command line (`--set node.key=value`), checked against the operator
//! registry ([`crate::ops`]) and built into a runnable
//! [`Pipeline`](crate::runtime::Pipeline).

mod file;
mod keys;
mod resolve;
mod schema;

pub use crate::ops::BuildContext;
pub use file::PipelineFile;
pub use keys::{NODE_KEYS, PIPELINE_KEYS};
pub use resolve::{ResolvedNode, ResolvedPipeline};
pub use schema::pipeline_schema;

use std::path::Path;

use crate::error::Result;
use crate::ops::{registry, ZENOH_KEYS};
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
    out += "\n[zenoh] table (the process's one Zenoh session; a Zenoh node's own mode, connect,\nlisten or scouting override it for that node, which then opens a session of its own):\n";
    for p in &ZENOH_KEYS {
        out += &format!(
            "  {:<12} {:<24} {:<20} {}\n",
            p.name,
            p.kind.describe(),
            p.default.describe(),
            p.doc
        );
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
            let default = p.default.describe();
            out += &format!("  {:<18} {:<24} {:<20} {}\n", p.name, p.kind.describe(), default, p.doc);
        }
    }
    let aliases = crate::ops::DEPRECATED;
    if !aliases.is_empty() {
        out += "\nDeprecated (still accepted, with a warning; removed in the next release):\n";
        for a in aliases {
            out += &format!("  {:<34} now `{}`\n", a.describe(), a.now);
        }
    }
    out
}
