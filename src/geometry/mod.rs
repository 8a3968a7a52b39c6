//! Geometry of a frame: the octree, the k-NN graph every later stage reuses,
//! normals and curvature. The `geometry` operator computes all three.

pub mod normals;
pub mod octree;

pub use normals::{surface, Surface, FLAG_FEW, FLAG_LINE, FLAG_POINT};
pub use octree::{brute_knn, dist2, KBest, Octree};

use crate::error::Result;
use crate::frame::Frame;
use crate::pipeline::{OpSpec, ParamKind, ParamSpec};
use crate::runtime::{NodeBody, Operator, Role};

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
    let s = surface(p, &graph, config.k, [0.0; 3]);
    let a = &mut frame.annotations;
    a.knn = Some(graph);
    a.normals = Some(s.normals);
    a.curvature = Some(s.curvature);
    a.surface_flags = Some(s.flags);
}

/// The `geometry` operator.
#[derive(Debug, Clone, Copy)]
pub struct GeometryStage(pub GeometryConfig);

impl Operator for GeometryStage {
    fn process(&mut self, mut frame: Frame) -> Result<Frame> {
        annotate(&mut frame, self.0);
        Ok(frame)
    }
}

pub(crate) const SPEC: OpSpec = OpSpec {
    name: "geometry",
    role: Role::Operator,
    summary: "Octree k-NN graph of the frame (kept for every later stage), normals facing the sensor and curvature 3·λ0/Σλ by PCA of each point's neighbours.",
    params: &[
        ParamSpec { name: "k", kind: ParamKind::Int { min: 3, max: 128 }, default: Some("16"), doc: "neighbours per point, the point itself included" },
        ParamSpec { name: "bucket", kind: ParamKind::Int { min: 1, max: 4096 }, default: Some("64"), doc: "points per octree leaf (64 measured fastest for 16-NN on KITTI)" },
    ],
    replicable: true,
    build: |p, _| {
        let config = GeometryConfig { k: p.int("k") as usize, bucket: p.int("bucket") as usize };
        Ok(NodeBody::Operator(Box::new(move || Ok(Box::new(GeometryStage(config)) as Box<dyn Operator>))))
    },
};
