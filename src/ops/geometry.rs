//! `geometry`: the octree k-NN graph, normals and curvature of each frame
//! ([`crate::geometry::annotate`]).

use super::{OpSpec, ParamDefault, ParamKind, ParamSpec};
use crate::error::Result;
use crate::frame::Frame;
use crate::geometry::{annotate, GeometryConfig};
use crate::runtime::{NodeBody, Operator, Role};

/// The `geometry` operator.
#[derive(Debug, Clone, Copy)]
pub struct GeometryStage(pub GeometryConfig);

impl Operator for GeometryStage {
    fn process(&mut self, mut frame: Frame) -> Result<Frame> {
        annotate(&mut frame, self.0);
        Ok(frame)
    }
}

pub(super) const SPEC: OpSpec = OpSpec {
    name: "geometry",
    role: Role::Operator,
    summary: "Octree k-NN graph of the frame (kept for every later stage), normals facing the sensor and curvature 3·λ0/Σλ by PCA of each point's neighbours.",
    params: &[
        ParamSpec { name: "k", kind: ParamKind::Int { min: 3, max: 128 }, default: ParamDefault::Value("16"), doc: "neighbours per point, the point itself included" },
        ParamSpec { name: "bucket", kind: ParamKind::Int { min: 1, max: 4096 }, default: ParamDefault::Value("64"), doc: "points per octree leaf (64 measured fastest for 16-NN on KITTI)" },
    ],
    replicable: true,
    build: |p, _| {
        let config = GeometryConfig { k: p.int("k") as usize, bucket: p.int("bucket") as usize };
        Ok(NodeBody::Operator(Box::new(move || Ok(Box::new(GeometryStage(config)) as Box<dyn Operator>))))
    },
};
