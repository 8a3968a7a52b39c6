//! The operators: one file each, holding its parameter spec, how the
//! parameters become the algorithm's config, and the
//! [`Source`](crate::Source) / [`Operator`](crate::Operator) / [`Sink`](crate::Sink)
//! that calls into the library ([`crate::geometry`], [`crate::cluster`],
//! [`crate::io`], [`crate::sim`], [`crate::dist`]).
//!
//! Adding an operator: write `ops/NAME.rs` with a `pub(super) const SPEC: OpSpec`
//! and its node type, then add `mod NAME;` and one line to [`ALL`]
//! (docs/architecture.md walks through it).

mod bench_source;
#[cfg(feature = "zenoh")]
mod collector;
mod drive_log_sink;
mod expand;
mod geometry;
mod identity;
mod mcap_sink;
mod mcap_source;
mod null_sink;
mod pace;
#[cfg(feature = "rerun")]
pub mod rerun_sink;
#[cfg(feature = "zenoh")]
mod result_sink;
mod sim_source;
mod spec;
#[cfg(feature = "zenoh")]
mod work_queue;
#[cfg(feature = "zenoh")]
mod worker_source;
#[cfg(feature = "zenoh")]
mod zenoh_params;
#[cfg(feature = "zenoh")]
mod zenoh_sink;
#[cfg(feature = "zenoh")]
mod zenoh_source;

pub use bench_source::{synthetic_cloud, BenchSource};
pub use expand::ExpandStage;
pub use geometry::GeometryStage;
pub use identity::Identity;
pub use mcap_source::McapSource;
pub use null_sink::NullSink;
pub use pace::Pace;
pub use sim_source::SimSource;
pub use spec::{BuildContext, BuildFn, OpSpec, ParamDefault, ParamKind, ParamSpec, Params, Value};
#[cfg(feature = "zenoh")]
pub use zenoh_sink::ZenohSink;
#[cfg(feature = "zenoh")]
pub use zenoh_source::ZenohSource;

use std::sync::LazyLock;

/// Every registered operator, in the order `lidarflow ops` lists them.
pub static ALL: LazyLock<Vec<OpSpec>> = LazyLock::new(|| {
    let mut ops = vec![mcap_source::SPEC, mcap_sink::SPEC];
    #[cfg(feature = "rerun")]
    ops.push(rerun_sink::SPEC);
    #[cfg(feature = "zenoh")]
    ops.extend([
        zenoh_source::SPEC,
        zenoh_sink::SPEC,
        work_queue::SPEC,
        worker_source::SPEC,
        result_sink::SPEC,
        collector::SPEC,
    ]);
    ops.extend([
        sim_source::SPEC,
        drive_log_sink::SPEC,
        geometry::SPEC,
        expand::SPEC,
        bench_source::SPEC,
        identity::SPEC,
        null_sink::SPEC,
    ]);
    ops
});

/// Every operator lidarflow knows, in the order `lidarflow ops` lists them.
pub fn registry() -> &'static [OpSpec] {
    &ALL
}

/// The operator called `name`.
pub fn find_op(name: &str) -> Option<&'static OpSpec> {
    registry().iter().find(|s| s.name == name)
}

/// An operator name kept for one release: a node `op = OP` with `edge = EDGE`
/// is built as operator `now`, with a warning.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Deprecated {
    /// The old operator name.
    pub op: &'static str,
    /// The old `edge` value that selected the behaviour.
    pub edge: &'static str,
    /// The operator to use instead.
    pub now: &'static str,
}

impl Deprecated {
    /// `zenoh-source with edge = "work"`.
    pub fn describe(&self) -> String {
        format!("{} with edge = \"{}\"", self.op, self.edge)
    }
}

/// The `edge` switch of `zenoh-source` / `zenoh-sink` (before 0.2), now four operators.
pub const DEPRECATED: &[Deprecated] = &[
    Deprecated {
        op: "zenoh-sink",
        edge: "work",
        now: "work-queue",
    },
    Deprecated {
        op: "zenoh-source",
        edge: "work",
        now: "worker-source",
    },
    Deprecated {
        op: "zenoh-sink",
        edge: "results",
        now: "result-sink",
    },
    Deprecated {
        op: "zenoh-source",
        edge: "results",
        now: "collector",
    },
];

/// The operator that `op` with `edge = EDGE` now is.
pub fn deprecated_alias(op: &str, edge: &str) -> Option<&'static Deprecated> {
    DEPRECATED.iter().find(|d| d.op == op && d.edge == edge)
}
