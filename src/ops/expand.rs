//! `expand`: region expansion over the geometry stage's graph
//! ([`crate::cluster::annotate`]).

use super::{OpSpec, ParamDefault, ParamKind, ParamSpec};
use crate::cluster::{annotate, ExpandConfig};
use crate::error::Result;
use crate::frame::Frame;
use crate::runtime::{NodeBody, Operator, Role};

/// The `expand` operator: clusters, pseudo labels and statistics from the geometry stage's output.
#[derive(Debug, Clone, Copy)]
pub struct ExpandStage(pub ExpandConfig);

impl Operator for ExpandStage {
    fn process(&mut self, mut frame: Frame) -> Result<Frame> {
        annotate(&mut frame, self.0)?;
        Ok(frame)
    }
}

pub(super) const SPEC: OpSpec = OpSpec {
    name: "expand",
    role: Role::Operator,
    summary: "Region expansion (the paper's Algorithm 1) over the geometry stage's graph: clusters, pseudo labels from the weak labels they hold, and per-cluster statistics.",
    params: &[
        ParamSpec { name: "profile", kind: ParamKind::Choice(&["outdoor", "indoor", "noisy"]), default: ParamDefault::Value("\"outdoor\""), doc: "parameter set: indoor = the paper's 2.2° and 0.35; outdoor = tuned on simulated LiDAR; noisy = real sweeps with noisy normals, 5° (tuned on the real off-road sensor with merge's noisy profile)" },
        ParamSpec { name: "angle_deg", kind: ParamKind::Float { min: 0.0, max: 90.0 }, default: ParamDefault::Optional, doc: "Condition 1: largest normal angle to join a cluster, degrees (unset = the profile's)" },
        ParamSpec { name: "curvature", kind: ParamKind::Float { min: 0.0, max: 1.0 }, default: ParamDefault::Optional, doc: "Condition 2: largest normalised-curvature difference to become a seed (unset = the profile's)" },
        ParamSpec { name: "seed_fraction", kind: ParamKind::Float { min: 0.0, max: 1.0 }, default: ParamDefault::Optional, doc: "share of lowest-curvature points seeded after the weak labels (unset = the profile's, 2‰)" },
        ParamSpec { name: "k", kind: ParamKind::Int { min: 1, max: 128 }, default: ParamDefault::Optional, doc: "neighbours compared per seed (unset = the profile's; at most the graph's k)" },
    ],
    replicable: true,
    build: |p, _| {
        let base = match p.str("profile") {
            "indoor" => ExpandConfig::INDOOR,
            "noisy" => ExpandConfig::NOISY,
            _ => ExpandConfig::OUTDOOR,
        };
        let or = |name: &str, profile: f32| p.optional_float(name).map_or(profile, |v| v as f32);
        let config = ExpandConfig {
            angle_deg: or("angle_deg", base.angle_deg),
            curvature: or("curvature", base.curvature),
            seed_fraction: or("seed_fraction", base.seed_fraction),
            k: p.optional_int("k").map_or(base.k, |k| k as usize),
        };
        Ok(NodeBody::Operator(Box::new(move || Ok(Box::new(ExpandStage(config)) as Box<dyn Operator>))))
    },
};
