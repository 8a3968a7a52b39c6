//! `outlier`: statistical or radius outlier removal ([`crate::filter::outlier`]).

use super::{OpSpec, ParamDefault, ParamKind, ParamSpec};
use crate::error::Result;
use crate::filter::outlier::{remove_outliers, OutlierConfig};
use crate::frame::Frame;
use crate::runtime::{NodeBody, Operator, Role};

/// The `outlier` operator.
#[derive(Debug, Clone, Copy)]
pub struct OutlierStage(pub OutlierConfig);

impl Operator for OutlierStage {
    fn process(&mut self, mut frame: Frame) -> Result<Frame> {
        let removed = remove_outliers(&mut frame, &self.0)?;
        tracing::debug!("outlier: frame {}: {removed} points removed", frame.seq);
        Ok(frame)
    }
}

pub(super) const SPEC: OpSpec = OpSpec {
    name: "outlier",
    role: Role::Operator,
    summary: "Removes isolated points as PCL: statistical (mean distance to the k nearest neighbours above the cloud's mean + std_mul·σ) or radius (fewer than min_neighbors other points within radius). Removed points are still written, with label 0. Put it before geometry.",
    params: &[
        ParamSpec { name: "method", kind: ParamKind::Choice(&["statistical", "radius"]), default: ParamDefault::Value("\"statistical\""), doc: "which test" },
        ParamSpec { name: "k", kind: ParamKind::Int { min: 1, max: 256 }, default: ParamDefault::Value("16"), doc: "statistical: neighbours per point (PCL mean_k)" },
        ParamSpec { name: "std_mul", kind: ParamKind::Float { min: 0.0, max: 100.0 }, default: ParamDefault::Value("2.0"), doc: "statistical: standard deviations above the mean (PCL stddev_mul_thresh)" },
        ParamSpec { name: "radius", kind: ParamKind::Float { min: 0.001, max: 100.0 }, default: ParamDefault::Value("0.5"), doc: "radius: search radius, metres" },
        ParamSpec { name: "min_neighbors", kind: ParamKind::Int { min: 0, max: 100_000 }, default: ParamDefault::Value("2"), doc: "radius: other points needed within the radius to stay" },
    ],
    replicable: true,
    build: |p, _| {
        let config = if p.str("method") == "radius" {
            OutlierConfig::Radius { radius: p.float("radius") as f32, min_neighbors: p.int("min_neighbors") as usize }
        } else {
            OutlierConfig::Statistical { k: p.int("k") as usize, std_mul: p.float("std_mul") as f32 }
        };
        Ok(NodeBody::Operator(Box::new(move || Ok(Box::new(OutlierStage(config)) as Box<dyn Operator>))))
    },
};
