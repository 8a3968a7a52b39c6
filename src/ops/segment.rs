//! `segment`: the trained network labels every point ([`crate::learn::SegmentModel`]):
//! `semantic` and `semantic_score`, and each point's most probable thing class
//! with its probability (`thing_scores`, for `detect`'s candidates), then, if asked, votes them over the
//! expansion's clusters or the merge's segments ([`crate::learn::region_vote`]).
//! Inference only, no autodiff.

use std::sync::Arc;

use super::{OpSpec, ParamDefault, ParamKind, ParamSpec};
use crate::error::{Error, Result};
use crate::frame::{ClassTable, Frame};
use crate::learn::range_image::Vote;
use crate::learn::region_vote::{vote_over_regions, RegionVote, VoteRule};
use crate::learn::{inference_model, SegmentModel};
use crate::runtime::{NodeBody, Operator, Role};

pub(super) const SPEC: OpSpec = OpSpec {
    name: "segment",
    role: Role::Operator,
    summary: "Labels every point with the trained network (a `lidarflow train` model directory): semantic class and its softmax score; the range backbone labels pixels, then each point votes among its nearest pixels by range; the fgnet backbone labels a voxel sub-cloud, and each point takes its nearest sub-cloud point's label. A model trained with `--task detect` also gives each point its vote for an object's box, which `detect` groups into learned boxes. With `region_vote`, the labels are then voted over the expansion's clusters or the merge's segments.",
    params: &[
        ParamSpec { name: "model", kind: ParamKind::Path, default: ParamDefault::Value("\"models/sim-range-20\""), doc: "model directory (model.json + model.bpk), relative to the working directory; the default is the shipped model (simulated drives, 20 weak labels per frame)" },
        ParamSpec { name: "backend", kind: ParamKind::Choice(&["direct", "flex", "ndarray"]), default: ParamDefault::Value("\"direct\""), doc: "where the network runs: direct (lidarflow's own register-blocked convolutions over the burn weights, the fastest here: `lidarflow bench segment`), or burn's CPU backends flex and ndarray; all three give the same labels to float rounding (direct runs the range backbone; a fgnet model runs on flex there)" },
        ParamSpec { name: "vote_k", kind: ParamKind::Int { min: 1, max: 49 }, default: ParamDefault::Optional, doc: "pixels voting for each point (unset = the model's, 5)" },
        ParamSpec { name: "vote_window", kind: ParamKind::Int { min: 1, max: 15 }, default: ParamDefault::Optional, doc: "side of the image window the voters come from, odd (unset = the model's, 5)" },
        ParamSpec { name: "region_vote", kind: ParamKind::Choice(&["none", "clusters", "segments"]), default: ParamDefault::Value("\"none\""), doc: "after the network: every point of a region takes the class its points' scores favour most; clusters = the expansion's (needs `expand` before), segments = the merge's (needs `merge` before), none = each point keeps its own; the shipped pipelines vote over clusters (docs/results.md)" },
        ParamSpec { name: "region_vote_share", kind: ParamKind::Float { min: 0.0, max: 1.0 }, default: ParamDefault::Value("0.5"), doc: "a region is voted only where its winning class holds at least this share of its points' summed scores (0.5: chosen on simulated seeds 100-101)" },
        ParamSpec { name: "region_vote_keep_score", kind: ParamKind::Float { min: 0.0, max: 2.0 }, default: ParamDefault::Value("0.9"), doc: "a point the network scores at least this keeps its own label in the vote (0.9: chosen on simulated seeds 100-101; above 1, none does); points of thing classes always keep theirs" },
        ParamSpec { name: "vote_cutoff", kind: ParamKind::Float { min: 0.0, max: 100.0 }, default: ParamDefault::Optional, doc: "largest range difference of a voter, metres (unset = the model's, 1.0)" },
    ],
    replicable: true,
    build: |p, ctx| {
        let dir = p.path("model");
        if !dir.join("model.json").is_file() {
            return Err(Error::msg(format!(
                "model '{}' not found (no model.json there; run from the repository root for the shipped model, \
                 train one with `lidarflow train`, or set segment.model)",
                dir.display()
            )));
        }
        let mut model = inference_model(p.str("backend"), |device| SegmentModel::load(&dir, device, &ctx.classes))?;
        let v = model.card.vote;
        let window = p.optional_int("vote_window").map_or(v.window, |w| w as usize);
        if window % 2 == 0 {
            return Err(Error::msg(format!("vote_window must be odd, not {window}")));
        }
        model.card.vote = Vote {
            k: p.optional_int("vote_k").map_or(v.k, |k| k as usize),
            window,
            cutoff: p.optional_float("vote_cutoff").map_or(v.cutoff, |c| c as f32),
        };
        let region_vote = RegionVote::named(p.str("region_vote")).expect("a choice of the spec");
        let region_vote_rule = VoteRule {
            min_share: p.float("region_vote_share") as f32,
            keep_score: p.float("region_vote_keep_score") as f32,
        };
        let classes = ctx.classes.clone();
        Ok(NodeBody::Operator(Box::new(move || {
            Ok(Box::new(SegmentStage {
                model: model.clone(),
                classes: classes.clone(),
                region_vote,
                region_vote_rule,
            }) as Box<dyn Operator>)
        })))
    },
};

/// The `segment` operator.
#[derive(Debug, Clone)]
pub struct SegmentStage {
    /// The network and how it reads a cloud.
    pub model: SegmentModel,
    /// The pipeline's classes (a point of a thing class keeps its label in the vote).
    pub classes: Arc<ClassTable>,
    /// The regions the labels are voted over after the network.
    pub region_vote: RegionVote,
    /// When the vote overrides a point's own label.
    pub region_vote_rule: VoteRule,
}

impl SegmentStage {
    /// The stage as a pipeline builds it with the parameters' defaults.
    pub fn new(model: SegmentModel, classes: Arc<ClassTable>) -> Self {
        Self {
            model,
            classes,
            region_vote: RegionVote::None,
            region_vote_rule: VoteRule::default(),
        }
    }
}

impl Operator for SegmentStage {
    fn process(&mut self, mut frame: Frame) -> Result<Frame> {
        let a = &frame.annotations;
        let (Some(normals), Some(curvature)) = (&a.normals, &a.curvature) else {
            return Err(Error::msg(
                "segment reads normals and curvature, as the network was trained: put a `geometry` node before it",
            ));
        };
        // The annotation voted over (checked before the network runs), with the choice's name, what it
        // holds and the node that fills it.
        let regions = match self.region_vote {
            RegionVote::None => None,
            RegionVote::Clusters => Some((&a.cluster, "clusters", "the expansion's clusters", "an `expand`")),
            RegionVote::Segments => Some((&a.segment, "segments", "the merge's segments", "a `merge`")),
        };
        let regions = regions
            .map(|(slot, choice, what, stage)| {
                slot.as_ref().ok_or_else(|| {
                    Error::msg(format!(
                        "segment.region_vote = \"{choice}\" reads {what}: put {stage} node before it"
                    ))
                })
            })
            .transpose()?;
        let things = self.classes.things();
        let mut prediction =
            self.model
                .predict(&frame.points, frame.sensor_origin, Some(normals), Some(curvature), &things);
        if let Some(region) = regions {
            let classes = &self.classes;
            vote_over_regions(&mut prediction.semantic, &mut prediction.score, region, self.region_vote_rule, |c| {
                classes.is_thing(c)
            });
        }
        frame.annotations.semantic = Some(prediction.semantic);
        frame.annotations.semantic_score = Some(prediction.score);
        frame.annotations.object_votes = prediction.votes;
        frame.annotations.thing_scores = prediction.things;
        Ok(frame)
    }
}
