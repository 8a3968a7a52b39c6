//! Clustering: region expansion over the frame's neighbour graph (the paper's
//! Algorithm 1), the pseudo labels it yields, and per-cluster statistics for
//! the merge stage. The `expand` operator runs it in a pipeline.

mod expand;
mod stats;

pub use expand::{expand, ExpandConfig, Expansion};
pub use stats::cluster_stats;

use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::pipeline::{OpSpec, ParamKind, ParamSpec};
use crate::runtime::{NodeBody, Operator, Role};

/// The `expand` operator: clusters, pseudo labels and statistics from the geometry stage's output.
#[derive(Debug, Clone, Copy)]
pub struct ExpandStage(pub ExpandConfig);

/// Run region expansion on a frame that has been through the geometry stage.
pub fn annotate(frame: &mut Frame, config: ExpandConfig) -> Result<()> {
    let a = &frame.annotations;
    let (Some(graph), Some(normals), Some(curvature)) = (&a.knn, &a.normals, &a.curvature) else {
        return Err(Error::msg(
            "region expansion needs the neighbour graph, normals and curvature: put a `geometry` node before `expand`",
        ));
    };
    let flags = a.surface_flags.as_deref();
    let e = expand(graph, normals, curvature, flags, &frame.weak_labels, config);
    let stats = cluster_stats(&frame.points, normals, &e);
    let a = &mut frame.annotations;
    if a.semantic.is_none() {
        // Until a network stage predicts classes, the pseudo labels are the best labels there are.
        a.semantic = Some(e.pseudo_labels.clone());
    }
    a.pseudo_labels = Some(e.pseudo_labels);
    a.cluster = Some(e.cluster);
    a.clusters = stats;
    Ok(())
}

impl Operator for ExpandStage {
    fn process(&mut self, mut frame: Frame) -> Result<Frame> {
        annotate(&mut frame, self.0)?;
        Ok(frame)
    }
}

pub(crate) const SPEC: OpSpec = OpSpec {
    name: "expand",
    role: Role::Operator,
    summary: "Region expansion (the paper's Algorithm 1) over the geometry stage's graph: clusters, pseudo labels from the weak labels they hold, and per-cluster statistics.",
    params: &[
        ParamSpec { name: "profile", kind: ParamKind::Choice(&["outdoor", "indoor"]), default: Some("\"outdoor\""), doc: "parameter set: indoor = the paper's 2.2° and 0.35; outdoor = tuned on simulated LiDAR" },
        ParamSpec { name: "angle_deg", kind: ParamKind::Float { min: 0.0, max: 90.0 }, default: Some("0.0"), doc: "Condition 1: largest normal angle to join a cluster, degrees (0 = the profile's)" },
        ParamSpec { name: "curvature", kind: ParamKind::Float { min: 0.0, max: 1.0 }, default: Some("0.0"), doc: "Condition 2: largest normalised-curvature difference to become a seed (0 = the profile's)" },
        ParamSpec { name: "seed_fraction", kind: ParamKind::Float { min: 0.0, max: 1.0 }, default: Some("0.0"), doc: "share of lowest-curvature points seeded after the weak labels (0 = the profile's, 2‰)" },
        ParamSpec { name: "k", kind: ParamKind::Int { min: 0, max: 128 }, default: Some("0"), doc: "neighbours compared per seed (0 = the profile's; at most the graph's k)" },
    ],
    replicable: true,
    build: |p, _| {
        let base = if p.str("profile") == "indoor" { ExpandConfig::INDOOR } else { ExpandConfig::OUTDOOR };
        let or = |v: f64, d: f32| if v > 0.0 { v as f32 } else { d };
        let config = ExpandConfig {
            angle_deg: or(p.float("angle_deg"), base.angle_deg),
            curvature: or(p.float("curvature"), base.curvature),
            seed_fraction: or(p.float("seed_fraction"), base.seed_fraction),
            k: if p.int("k") > 0 { p.int("k") as usize } else { base.k },
        };
        Ok(NodeBody::Operator(Box::new(move || Ok(Box::new(ExpandStage(config)) as Box<dyn Operator>))))
    },
};
