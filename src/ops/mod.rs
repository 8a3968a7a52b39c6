//! Built-in operators that belong to no format: synthetic frames, a pass-through
//! and a discarding sink. They exercise the runtime and serve its benchmarks.

mod bench_source;
mod identity;
mod null_sink;

pub use bench_source::{synthetic_cloud, BenchSource};
pub use identity::Identity;
pub use null_sink::NullSink;

use std::sync::LazyLock;

use crate::pipeline::OpSpec;

/// Every registered operator, in the order `lidarflow ops` lists them.
pub static ALL: LazyLock<Vec<OpSpec>> = LazyLock::new(|| {
    let mut ops = vec![crate::io::OPS[0], crate::io::OPS[1]];
    #[cfg(feature = "rerun")]
    ops.push(crate::io::rerun_sink::SPEC);
    #[cfg(feature = "zenoh")]
    ops.extend([crate::io::zenoh_io::SOURCE_SPEC, crate::io::zenoh_io::SINK_SPEC]);
    ops.extend([
        crate::sim::SPEC,
        crate::io::OPS[2],
        crate::geometry::SPEC,
        crate::cluster::SPEC,
        bench_source::SPEC,
        identity::SPEC,
        null_sink::SPEC,
    ]);
    ops
});
