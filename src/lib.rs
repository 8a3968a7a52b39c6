//! lidarflow: a streaming dataflow that parses LiDAR drive logs with almost no labels.
//!
//! Frames flow from a source (MCAP file, Zenoh, simulator) through processing
//! stages to sinks (MCAP, Zenoh, Rerun). The crate is organised one concern per module:
//!
//! - [`frame`]: the [`Frame`] that travels the pipeline and the shared [`ClassTable`];
//! - [`io`]: MCAP files and the point-cloud, box and label messages in them;
//! - [`geometry`]: octree, k-NN graph, normals and curvature;
//! - [`cluster`]: region expansion, pseudo labels, cluster statistics;
//! - [`eval`]: purity, pseudo-label quality, confusion and IoU;
//! - [`dist`]: edges between processes (work queue, workers, collector) over Zenoh;
//! - [`runtime`]: threads, bounded channels, replicas, metrics, stopping;
//! - [`pipeline`]: pipeline files (TOML), the operator registry, `--set` overrides;
//! - [`sim`]: the simulated drive log (scene, ray casting, truth, weak labels);
//! - [`ops`]: the built-in operators that are not tied to one format;
//! - [`bench`]: the measured benchmarks behind `lidarflow bench`;
//! - [`cli`]: the `lidarflow` command line.

pub mod bench;
pub mod cli;
pub mod cluster;
pub mod dist;
pub mod error;
pub mod eval;
pub mod frame;
pub mod geometry;
pub mod io;
pub mod ops;
pub mod pipeline;
pub mod runtime;
pub mod sim;

pub use error::{ConfigError, Error, Result};
pub use frame::{ClassTable, Frame, PointCloud};
pub use runtime::{Operator, Pipeline, RunOptions, RunReport, Sink, Source, StopHandle};
