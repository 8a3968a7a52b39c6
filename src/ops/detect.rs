//! `detect`: instances and 3D boxes from the predicted classes and the merged
//! segments, or from the detection head's votes ([`crate::detect::annotate`]).

use std::sync::Arc;

use super::{OpSpec, ParamDefault, ParamKind, ParamSpec};
use crate::detect::{annotate, BoxSource, DetectConfig, FitMode, InstanceConfig, VoteGrouping};
use crate::error::Result;
use crate::frame::{ClassTable, Frame};
use crate::runtime::{NodeBody, Operator, Role};

pub(super) const SPEC: OpSpec = OpSpec {
    name: "detect",
    role: Role::Operator,
    summary: "Instances and 3D boxes: the points of each thing class in a merged segment become objects (split at bird's-eye gaps), each gets a fitted box (L-shape closeness fit over yaw, trimmed extents, partial views grown to the class's typical size); or boxes from the detection head's votes (refitted to their voters' points), or both; then candidate boxes where the network gives a thing class some probability without calling it (scored by that probability, after the others), and car-shaped groups of far standing points that complete a far car seen in part or become car candidates; thinned by NMS.",
    params: &[
        ParamSpec { name: "boxes", kind: ParamKind::Choice(&["fitted", "learned", "both"]), default: ParamDefault::Value("\"fitted\""), doc: "where boxes come from: fitted to each instance; learned = the detection head's votes grouped (a `segment` model trained with `--task detect`); both = the two merged by NMS, fitted boxes first (a learned box adds an object no fitted box covers)" },
        ParamSpec { name: "orientation", kind: ParamKind::Choice(&["oriented", "axis-aligned"]), default: ParamDefault::Value("\"oriented\""), doc: "oriented = yaw fitted (driving); axis-aligned = the paper's indoor boxes" },
        ParamSpec { name: "partial_views", kind: ParamKind::Bool, default: ParamDefault::Value("true"), doc: "grow the box of an object seen in part to its class's typical size, from the face towards the sensor" },
        ParamSpec { name: "gap", kind: ParamKind::Float { min: 0.05, max: 5.0 }, default: ParamDefault::Value("0.3"), doc: "bird's-eye cell, metres: a segment whose footprint has a gap of a cell or more is split into objects" },
        ParamSpec { name: "min_points", kind: ParamKind::Int { min: 1, max: 100_000 }, default: ParamDefault::Value("5"), doc: "points an object needs (5: as few as a truth box needs to count in `lidarflow eval`)" },
        ParamSpec { name: "support", kind: ParamKind::Float { min: 0.0, max: 100_000.0 }, default: ParamDefault::Value("30.0"), doc: "points at which a box's score is halved (score = confidence × n / (n + support) for n points; for learned boxes n voters and the confidence their objectness times their class share), so boxes of many points rank first; 0 = confidence alone" },
        ParamSpec { name: "nms", kind: ParamKind::Float { min: 0.0, max: 1.0 }, default: ParamDefault::Value("0.1"), doc: "same-class boxes overlapping by more bird's-eye IoU keep only the best-scoring" },
        ParamSpec { name: "objectness", kind: ParamKind::Float { min: 0.0, max: 1.0 }, default: ParamDefault::Value("0.5"), doc: "learned boxes: points the head gives less objectness do not vote" },
        ParamSpec { name: "vote_radius", kind: ParamKind::Float { min: 0.05, max: 10.0 }, default: ParamDefault::Value("1.0"), doc: "learned boxes: votes for centres within this bird's-eye distance (metres) of a group's most confident vote join it" },
        ParamSpec { name: "refit", kind: ParamKind::Bool, default: ParamDefault::Value("true"), doc: "learned boxes: refit each to the points that voted for it (the fitter's box with the head's class and score); false = the votes' mean box" },
        ParamSpec { name: "candidates", kind: ParamKind::Float { min: 0.0, max: 2.0 }, default: ParamDefault::Value("0.1"), doc: "points `segment` labels as a stuff class but gives a thing class at least this probability are boxed as that class: with the points it calls that class in their segment (one object, boxed from all of them), or alone as candidate objects, scored by that probability (after every other box, as they score lower) and kept where no other box of their class overlaps; needs `segment` in the same process (0.1: chosen on simulated seeds 100-101, where it raised car recall@0.5 from 0.659 to 0.715 for 1.8× the car boxes; above 1, none)" },
        ParamSpec { name: "shapes", kind: ParamKind::Bool, default: ParamDefault::Value("true"), doc: "group the points beyond 15 m standing 0.3-2.5 m above the ground (from 1 m cells, else 5 m or 40 m ones: far cars lie between the ground's scan lines) where they touch in bird's-eye view, join groups in line along the line of sight less than 1.7 m apart (a far car's front face and its windscreen, the bonnet between them unseen) while a car long, and keep the groups shaped like a car (footprint 1-5.5 m long and at most 2.5 m wide, top 0.8-2.2 m up): a group holding one car object of under 30 points completes it (a far car called car in part, pole or vegetation elsewhere), a group holding none becomes a car candidate, scored by the network's mean car probability over its points times its support (chosen on simulated seeds 100-101, where car recall@0.5 rose from 0.735 to 0.756 and AP stayed; the coarser ground and the joins took it to 0.809)" },
        ParamSpec { name: "min_votes", kind: ParamKind::Int { min: 1, max: 100_000 }, default: ParamDefault::Value("5"), doc: "learned boxes: votes a group needs to become a box (5, as `min_points`)" },
    ],
    replicable: true,
    build: |p, ctx| {
        let config = DetectConfig {
            instances: InstanceConfig {
                cell: p.float("gap") as f32,
                min_points: p.int("min_points") as usize,
            },
            mode: if p.str("orientation") == "axis-aligned" { FitMode::AxisAligned } else { FitMode::Oriented },
            partial_views: p.bool("partial_views"),
            support: p.float("support") as f32,
            nms: p.float("nms"),
            source: match p.str("boxes") {
                "learned" => BoxSource::Learned,
                "both" => BoxSource::Both,
                _ => BoxSource::Fitted,
            },
            votes: VoteGrouping {
                objectness: p.float("objectness") as f32,
                radius: p.float("vote_radius") as f32,
                min_votes: p.int("min_votes") as usize,
            },
            refit: p.bool("refit"),
            candidates: p.float("candidates") as f32,
            shapes: p.bool("shapes"),
        };
        let classes = ctx.classes.clone();
        Ok(NodeBody::Operator(Box::new(move || {
            Ok(Box::new(DetectStage { config, classes: classes.clone() }) as Box<dyn Operator>)
        })))
    },
};

/// The `detect` operator.
#[derive(Debug, Clone)]
pub struct DetectStage {
    /// Its settings.
    pub config: DetectConfig,
    /// The pipeline's class table (which classes are things, their names).
    pub classes: Arc<ClassTable>,
}

impl Operator for DetectStage {
    fn process(&mut self, mut frame: Frame) -> Result<Frame> {
        annotate(&mut frame, &self.config, &self.classes)?;
        Ok(frame)
    }
}
