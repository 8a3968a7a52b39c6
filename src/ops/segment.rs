//! `segment`: the trained network labels every point ([`crate::learn::SegmentModel`]):
//! `semantic` and `semantic_score`. Inference only, no autodiff.

use super::{OpSpec, ParamDefault, ParamKind, ParamSpec};
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::learn::range_image::Vote;
use crate::learn::{inference_model, SegmentModel};
use crate::runtime::{NodeBody, Operator, Role};

pub(super) const SPEC: OpSpec = OpSpec {
    name: "segment",
    role: Role::Operator,
    summary: "Labels every point with the trained network (a `lidarflow train` model directory): semantic class and its softmax score; the range backbone labels pixels, then each point votes among its nearest pixels by range. A model trained with `--task detect` also gives each point its vote for an object's box, which `detect` groups into learned boxes.",
    params: &[
        ParamSpec { name: "model", kind: ParamKind::Path, default: ParamDefault::Value("\"models/sim-range-20\""), doc: "model directory (model.json + model.bpk), relative to the working directory; the default is the shipped model (simulated drives, 20 weak labels per frame)" },
        ParamSpec { name: "backend", kind: ParamKind::Choice(&["direct", "flex", "ndarray"]), default: ParamDefault::Value("\"direct\""), doc: "where the network runs: direct (lidarflow's own register-blocked convolutions over the burn weights, the fastest here: `lidarflow bench segment`), or burn's CPU backends flex and ndarray; all three give the same labels to float rounding" },
        ParamSpec { name: "vote_k", kind: ParamKind::Int { min: 1, max: 49 }, default: ParamDefault::Optional, doc: "pixels voting for each point (unset = the model's, 5)" },
        ParamSpec { name: "vote_window", kind: ParamKind::Int { min: 1, max: 15 }, default: ParamDefault::Optional, doc: "side of the image window the voters come from, odd (unset = the model's, 5)" },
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
        Ok(NodeBody::Operator(Box::new(move || {
            Ok(Box::new(SegmentStage { model: model.clone() }) as Box<dyn Operator>)
        })))
    },
};

/// The `segment` operator.
#[derive(Debug, Clone)]
pub struct SegmentStage {
    /// The network and how it reads a cloud.
    pub model: SegmentModel,
}

impl Operator for SegmentStage {
    fn process(&mut self, mut frame: Frame) -> Result<Frame> {
        let a = &frame.annotations;
        let (Some(normals), Some(curvature)) = (&a.normals, &a.curvature) else {
            return Err(Error::msg(
                "segment reads normals and curvature, as the network was trained: put a `geometry` node before it",
            ));
        };
        let prediction = self.model.predict(&frame.points, frame.sensor_origin, Some(normals), Some(curvature));
        frame.annotations.semantic = Some(prediction.semantic);
        frame.annotations.semantic_score = Some(prediction.score);
        frame.annotations.object_votes = prediction.votes;
        Ok(frame)
    }
}
