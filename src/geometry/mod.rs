//! Geometry of a frame: the octree, the k-NN graph every later stage reuses,
//! normals and curvature ([`annotate`] computes all three; the `geometry`
//! operator runs it in a pipeline).

pub mod normals;
pub mod octree;

pub use normals::{surface, Surface, FLAG_FEW, FLAG_LINE, FLAG_POINT};
pub use octree::{brute_knn, dist2, KBest, Octree};

use crate::frame::Frame;

/// Settings of the geometry stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GeometryConfig {
    /// Neighbours per point in the graph (the point itself included).
    pub k: usize,
    /// Points per octree leaf.
    pub bucket: usize,
}

impl Default for GeometryConfig {
    fn default() -> Self {
        Self { k: 16, bucket: 64 }
    }
}

/// Build the graph, normals and curvature of a frame in place.
pub fn annotate(frame: &mut Frame, config: GeometryConfig) {
    let p = &frame.points;
    let tree = Octree::build(&p.x, &p.y, &p.z, config.bucket);
    let graph = tree.knn_graph(config.k);
    let s = surface(p, &graph, config.k, frame.sensor_origin);
    let a = &mut frame.annotations;
    a.knn = Some(graph);
    a.normals = Some(s.normals);
    a.curvature = Some(s.curvature);
    a.surface_flags = Some(s.flags);
}
