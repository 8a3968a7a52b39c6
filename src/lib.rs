//! lidarflow: a streaming dataflow that parses LiDAR drive logs with almost no labels.
//!
//! Frames flow from a source (MCAP file, Zenoh, simulator) through processing
//! stages to sinks (MCAP, Zenoh, Rerun). The crate is layered, each layer
//! using only those below it (docs/architecture.md):
//!
//! 1. the data and the engine: [`frame`] (the [`Frame`] that travels the
//!    pipeline, the shared [`ClassTable`]), [`runtime`] (threads, bounded
//!    channels, replicas, metrics, stopping), [`error`];
//! 2. the library, plain data in and out, knowing nothing of pipelines:
//!    [`geometry`] (octree, k-NN graph, normals, curvature), [`cluster`]
//!    (region expansion, pseudo labels, cluster statistics), [`merge`] (clusters
//!    into segments), [`learn`] (the network: training and inference), [`detect`]
//!    (instances and 3D boxes), [`eval`]
//!    (purity, pseudo-label quality, confusion, IoU), [`sim`] (the simulated
//!    drive), [`weak_labels`] and [`rng`], the formats in [`io`] (MCAP and the
//!    messages in it), the data-set converters in [`convert`], and [`dist`]
//!    (edges between processes over Zenoh);
//! 3. the operators, [`ops`]: one file each, a parameter spec and the node that
//!    calls the library, and the registry of them by name;
//! 4. pipeline files, [`pipeline`]: parsed, checked against the registry, built.
//!
//! The `lidarflow` binary (its command line and benchmarks) sits on top.

#![warn(missing_docs)]

pub mod cluster;
pub mod convert;
pub mod detect;
pub mod dist;
pub mod error;
pub mod eval;
pub mod filter;
pub mod frame;
pub mod geometry;
pub mod io;
pub mod learn;
pub mod merge;
pub mod ops;
pub mod pipeline;
pub mod rng;
pub mod runtime;
pub mod sim;
pub mod weak_labels;

pub use error::{ConfigError, Error, Result};
pub use frame::{ClassTable, Frame, PointCloud};
pub use runtime::{Operator, Pipeline, RunOptions, RunReport, Sink, Source, SourceLosses, StopHandle};

#[cfg(test)]
mod build_tests {
    #[test]
    fn arithmetic_overflow_panics_in_the_build_the_tests_use() {
        let max = std::hint::black_box(u32::MAX);
        let wrapped = std::panic::catch_unwind(|| max + std::hint::black_box(1));
        assert!(
            wrapped.is_err(),
            "overflow checks are off: [profile.release.package.lidarflow]"
        );
    }
}
