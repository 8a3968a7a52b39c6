//! `voxel`: voxel-grid downsampling, every input point still labelled
//! ([`crate::filter::voxel`]).

use super::{OpSpec, ParamDefault, ParamKind, ParamSpec};
use crate::error::Result;
use crate::filter::voxel::{downsample, VoxelConfig};
use crate::frame::Frame;
use crate::runtime::{NodeBody, Operator, Role};

/// The `voxel` operator.
#[derive(Debug, Clone, Copy)]
pub struct VoxelStage(pub VoxelConfig);

impl Operator for VoxelStage {
    fn process(&mut self, mut frame: Frame) -> Result<Frame> {
        let before = frame.len();
        let voxels = downsample(&mut frame, &self.0)?;
        tracing::debug!("voxel: frame {}: {before} points to {voxels}", frame.seq);
        Ok(frame)
    }
}

pub(super) const SPEC: OpSpec = OpSpec {
    name: "voxel",
    role: Role::Operator,
    summary: "Voxel-grid downsampling as PCL VoxelGrid: each voxel's points become their centroid (intensity averaged). The later stages see the voxels; the sinks write every input point with its own values and its voxel's labels. Put it before geometry.",
    params: &[
        ParamSpec { name: "size", kind: ParamKind::Float { min: 0.001, max: 100.0 }, default: ParamDefault::Value("0.1"), doc: "voxel edge, metres" },
        ParamSpec { name: "min_points", kind: ParamKind::Int { min: 1, max: 1_000_000 }, default: ParamDefault::Value("1"), doc: "voxels with fewer points are removed (their points written with label 0)" },
    ],
    replicable: true,
    build: |p, _| {
        let config = VoxelConfig { size: p.float("size") as f32, min_points: p.int("min_points") as usize };
        Ok(NodeBody::Operator(Box::new(move || Ok(Box::new(VoxelStage(config)) as Box<dyn Operator>))))
    },
};
