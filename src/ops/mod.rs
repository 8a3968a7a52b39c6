//! The operators: one file each, holding its parameter spec, how the
//! parameters become the algorithm's config, and the
//! [`Source`](crate::Source) / [`Operator`](crate::Operator) / [`Sink`](crate::Sink)
//! that calls into the library ([`crate::geometry`], [`crate::cluster`],
//! [`crate::io`], [`crate::sim`], [`crate::dist`]).
//!
//! Adding an operator: write `ops/NAME.rs` with a `pub(super) const SPEC: OpSpec`
//! and its node type, then add `NAME,` to the `operators!` list below
//! (docs/architecture.md walks through it).

mod pace;
mod spec;
#[cfg(feature = "zenoh")]
mod zenoh_params;
mod zenoh_settings;

pub use bench_source::{synthetic_cloud, BenchSource};
pub use crop::CropStage;
pub use detect::DetectStage;
pub use expand::ExpandStage;
pub use geometry::GeometryStage;
pub use identity::Identity;
pub use mcap_source::McapSource;
pub use merge::MergeStage;
pub use null_sink::NullSink;
pub use outlier::OutlierStage;
pub use pace::Pace;
#[cfg(feature = "rerun")]
pub use rerun_sink::{Layer, RerunSink, RerunTarget, DEFAULT_DISPLAY_VOXEL, DEFAULT_MIN_BOX_SCORE};
pub use segment::SegmentStage;
pub use sim_source::SimSource;
pub use spec::{BuildContext, BuildFn, OpSpec, ParamDefault, ParamKind, ParamSpec, Params, Value};
pub use voxel::VoxelStage;
#[cfg(feature = "zenoh")]
pub use zenoh_params::SessionCache;
pub use zenoh_settings::{ZenohSettings, ZENOH_KEYS};
#[cfg(feature = "zenoh")]
pub use zenoh_sink::{labelled_payload, shm_pool, ShmPool, ZenohSink};
#[cfg(feature = "zenoh")]
pub use zenoh_source::ZenohSource;

use std::sync::LazyLock;

/// Declares each operator's module and lists its spec in [`ALL`], in order:
/// registering an operator is one line below.
macro_rules! operators {
    ($($(#[$cfg:meta])* $module:ident,)*) => {
        $($(#[$cfg])* mod $module;)*

        /// Every registered operator, in the order `lidarflow ops` lists them.
        pub static ALL: LazyLock<Vec<OpSpec>> = LazyLock::new(|| vec![$($(#[$cfg])* $module::SPEC,)*]);
    };
}

operators! {
    mcap_source,
    mcap_sink,
    #[cfg(feature = "rerun")]
    rerun_sink,
    #[cfg(feature = "zenoh")]
    zenoh_source,
    #[cfg(feature = "zenoh")]
    zenoh_sink,
    #[cfg(feature = "zenoh")]
    work_queue,
    #[cfg(feature = "zenoh")]
    worker_source,
    #[cfg(feature = "zenoh")]
    result_sink,
    #[cfg(feature = "zenoh")]
    collector,
    sim_source,
    drive_log_sink,
    crop,
    voxel,
    outlier,
    geometry,
    expand,
    merge,
    segment,
    detect,
    bench_source,
    identity,
    null_sink,
}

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
