//! `merge`: region-expansion clusters merged into segments
//! ([`crate::merge::annotate`]), spreading each weak label over its segment.

use super::{OpSpec, ParamDefault, ParamKind, ParamSpec};
use crate::error::{Error, Result};
use crate::frame::{ClassTable, Frame};
use crate::merge::{annotate, AbsorbRule, MergeConfig, Term, HEIGHT_NORMAL_WEIGHT};
use crate::runtime::{NodeBody, Operator, Role};
use std::sync::Arc;

pub(super) const SPEC: OpSpec = OpSpec {
    name: "merge",
    role: Role::Operator,
    summary: "Merges the expansion's clusters into segments over the cluster graph (Algorithm 1 at cluster level, S = 2·[(1 − a)·mean(geometric terms) + a·M_seg]): segment ids and statistics, pseudo labels spread over each labelled segment, instance candidates for thing classes.",
    params: &[
        ParamSpec { name: "profile", kind: ParamKind::Choice(&["outdoor", "indoor", "paper", "noisy"]), default: ParamDefault::Value("\"outdoor\""), doc: "parameter set: paper = its three terms; indoor = the paper's; outdoor = tuned on simulated LiDAR; noisy = real sweeps with noisy normals: no merging by similarity, fragments under 28 points absorbed by height (with expand's noisy profile)" },
        ParamSpec { name: "terms", kind: ParamKind::StrList, default: ParamDefault::Optional, doc: "geometric terms averaged: color, scale, iou (the paper's), boundary, continuity, step (unset = the profile's)" },
        ParamSpec { name: "merge_threshold", kind: ParamKind::Float { min: 0.0, max: 2.0 }, default: ParamDefault::Optional, doc: "Condition 3: S at which a neighbour joins the segment (unset = the profile's, 1.25)" },
        ParamSpec { name: "seed_threshold", kind: ParamKind::Float { min: 0.0, max: 2.0 }, default: ParamDefault::Optional, doc: "Condition 4: S at which it also grows the segment further (unset = the profile's, 1.5)" },
        ParamSpec { name: "absorb", kind: ParamKind::Int { min: 0, max: 1_000_000 }, default: ParamDefault::Optional, doc: "a segment of fewer points joins an adjacent one (see absorb_by); 0 = never (unset = the profile's: outdoor 5, noisy 28, paper 0)" },
        ParamSpec { name: "absorb_by", kind: ParamKind::Choice(&["edges", "height"]), default: ParamDefault::Optional, doc: "how a fragment picks the segment it joins: edges = the one it shares most k-NN edges with, smallest fragment first; height = adjacencies taken by the smallest height step between cluster centroids (plus 0.1 m per unit of normal disagreement), each joining while either side is under the size (unset = the profile's: noisy height, others edges)" },
        ParamSpec { name: "semantic_weight", kind: ParamKind::Float { min: 0.0, max: 1.0 }, default: ParamDefault::Value("0.0"), doc: "a: weight of M_seg (used only where class distributions exist)" },
        ParamSpec { name: "dilation", kind: ParamKind::Float { min: 0.0, max: 10.0 }, default: ParamDefault::Optional, doc: "metres each box grows by before M_iou (unset = the profile's)" },
        ParamSpec { name: "step_scale", kind: ParamKind::Float { min: 0.001, max: 10.0 }, default: ParamDefault::Optional, doc: "metres of tangent-plane offset at which the step term falls to 1/e (unset = the profile's)" },
    ],
    replicable: true,
    build: |p, ctx| {
        let mut config = match p.str("profile") {
            "indoor" => MergeConfig::indoor(),
            "paper" => MergeConfig::paper(),
            "noisy" => MergeConfig::noisy(),
            _ => MergeConfig::outdoor(),
        };
        if p.has("terms") {
            config.similarity.terms = p
                .str_list("terms")
                .iter()
                .map(|name| {
                    Term::from_name(name).ok_or_else(|| {
                        Error::msg(format!("unknown term '{name}' (terms: color, scale, iou, boundary, continuity, step)"))
                    })
                })
                .collect::<Result<_>>()?;
        }
        let s = &mut config.similarity;
        s.semantic_weight = p.float("semantic_weight") as f32;
        s.dilation = p.optional_float("dilation").map_or(s.dilation, |v| v as f32);
        s.step_scale = p.optional_float("step_scale").map_or(s.step_scale, |v| v as f32);
        let t = &mut config.thresholds;
        t.merge = p.optional_float("merge_threshold").map_or(t.merge, |v| v as f32);
        t.seed = p.optional_float("seed_threshold").map_or(t.seed, |v| v as f32);
        t.absorb = p.optional_int("absorb").map_or(t.absorb, |v| v as u32);
        if p.has("absorb_by") {
            t.absorb_by = match p.str("absorb_by") {
                "height" => AbsorbRule::Height {
                    normal_weight: HEIGHT_NORMAL_WEIGHT,
                },
                _ => AbsorbRule::Edges,
            };
        }
        let classes = ctx.classes.clone();
        Ok(NodeBody::Operator(Box::new(move || {
            Ok(Box::new(MergeStage { config: config.clone(), classes: classes.clone() }) as Box<dyn Operator>)
        })))
    },
};

/// The `merge` operator.
#[derive(Debug, Clone)]
pub struct MergeStage {
    /// Its settings.
    pub config: MergeConfig,
    /// The pipeline's class table (which classes are things).
    pub classes: Arc<ClassTable>,
}

impl Operator for MergeStage {
    fn process(&mut self, mut frame: Frame) -> Result<Frame> {
        annotate(&mut frame, &self.config, &self.classes)?;
        Ok(frame)
    }
}
