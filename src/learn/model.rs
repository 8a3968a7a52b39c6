//! A trained model on disk and in use: `model.bpk` (burn's burnpack record of
//! the weights) beside `model.json` (what the weights need: backbone, shape,
//! image layout, class table, and what they were trained on), and inference
//! from a cloud to per-point classes and scores (and, for a model with the
//! detection head, per-point votes).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use burn::module::Module;
use burn::tensor::Device;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::backbone::{Layout, NetShape, Network};
use super::detection::{self, PixelRays};
use super::range_image::{RangeView, Vote, NONE};
use super::range_net::PackedRangeNet;
use crate::error::{Error, Result};
use crate::frame::{ClassTable, ObjectVote, PointCloud, ThingScores, UNLABELLED};

/// The format tag of `model.json`.
pub const FORMAT: &str = "lidarflow-model/1";

/// Everything `model.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelCard {
    /// [`FORMAT`].
    pub format: String,
    /// The backbone (`range` or `fgnet`).
    pub backbone: String,
    /// The network's shape (for `fgnet`, with its sub-cloud).
    pub net: NetShape,
    /// The image layout (`fgnet` reads only its intensity scale).
    pub view: RangeView,
    /// The labels-to-points vote.
    pub vote: Vote,
    /// Class names by id, `unlabelled` (0) first.
    pub classes: Vec<String>,
    /// How it was trained (the trainer's settings, as JSON).
    pub training: serde_json::Value,
    /// The logs it was trained on.
    pub data: Vec<String>,
}

/// A model ready for inference (or for more training).
#[derive(Debug, Clone)]
pub struct SegmentModel {
    /// Its card.
    pub card: ModelCard,
    /// The network.
    pub net: Network,
    /// Where its tensors live.
    pub device: Device,
    /// The network packed for [`super::direct_conv`], when inference runs there
    /// instead of on `device` ([`SegmentModel::with_direct_inference`]).
    pub packed: Option<Arc<PackedRangeNet>>,
}

/// A prediction for every point of a cloud.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// Class id per point.
    pub semantic: Vec<u16>,
    /// Softmax probability of that class.
    pub score: Vec<f32>,
    /// The detection head's vote per point, when the model has the head.
    pub votes: Option<Vec<ObjectVote>>,
    /// The most probable of the asked thing classes per point, from its own
    /// unit (pixel or nearest sub-cloud point), when any were asked for.
    pub things: Option<ThingScores>,
}

/// What the network says of each unit of a layout (pixel or sub-cloud point).
#[derive(Debug, Clone, PartialEq)]
pub struct UnitPrediction {
    /// Class per unit (0 on empty pixels).
    pub class: Vec<u16>,
    /// Softmax probability of that class.
    pub score: Vec<f32>,
    /// The detection head's output `[detection::CHANNELS, pixels]`, channel-major, when the model has the head.
    pub detection: Option<Vec<f32>>,
    /// The most probable of the asked thing classes per unit (class 0 on empty pixels).
    pub things: ThingScores,
}

/// The weights file of a model directory.
pub fn weights_path(dir: &Path) -> PathBuf {
    dir.join("model.bpk")
}

/// The card of a model directory.
pub fn card_path(dir: &Path) -> PathBuf {
    dir.join("model.json")
}

impl ModelCard {
    /// The card of a model of shape `net` over `view` for `classes`, with
    /// the default vote.
    pub fn new(
        net: NetShape,
        view: RangeView,
        classes: &ClassTable,
        training: serde_json::Value,
        data: Vec<String>,
    ) -> Self {
        Self {
            format: FORMAT.into(),
            backbone: net.backbone().into(),
            net,
            view,
            vote: Vote::default(),
            classes: classes.iter().map(|c| c.name.clone()).collect(),
            training,
            data,
        }
    }
}

impl SegmentModel {
    /// Save to `dir` (created if needed): `model.bpk` and `model.json`.
    pub fn save(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| Error::file(dir, e))?;
        let json = serde_json::to_string_pretty(&self.card).map_err(|e| Error::msg(e.to_string()))?;
        std::fs::write(card_path(dir), json + "\n").map_err(|e| Error::file(card_path(dir), e))?;
        self.net.valid().save_weights(&weights_path(dir)).map_err(|e| {
            Error::msg(format!(
                "{}: cannot write the weights: {e}",
                weights_path(dir).display()
            ))
        })
    }

    /// Load from `dir` onto `device`, checking that its backbone is built and
    /// that it was trained for `classes`.
    pub fn load(dir: &Path, device: &Device, classes: &ClassTable) -> Result<Self> {
        let card_file = card_path(dir);
        let text = std::fs::read_to_string(&card_file).map_err(|e| Error::file(&card_file, e))?;
        let card: ModelCard = serde_json::from_str(&text)
            .map_err(|e| Error::msg(format!("{}: not a lidarflow model card: {e}", card_file.display())))?;
        if card.format != FORMAT {
            return Err(Error::msg(format!(
                "{}: format '{}', this build reads '{FORMAT}'",
                card_file.display(),
                card.format
            )));
        }
        if card.backbone != card.net.backbone() {
            return Err(Error::msg(format!(
                "{}: backbone '{}' with the shape of a '{}' network (this build knows 'range' and 'fgnet')",
                card_file.display(),
                card.backbone,
                card.net.backbone()
            )));
        }
        let ours: Vec<String> = classes.iter().map(|c| c.name.clone()).collect();
        if card.classes != ours {
            return Err(Error::msg(format!(
                "{}: trained for another class table ({} classes: {}…), the pipeline's has {}",
                card_file.display(),
                card.classes.len(),
                card.classes
                    .iter()
                    .skip(1)
                    .take(3)
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", "),
                ours.len()
            )));
        }
        let weights = weights_path(dir);
        let net = card
            .net
            .init(device)
            .load_weights(&weights)
            .map_err(|e| Error::msg(format!("{}: cannot load the weights: {e}", weights.display())))?;
        Ok(Self {
            card,
            net,
            device: device.clone(),
            packed: None,
        })
    }

    /// Run inference through [`super::direct_conv`] rather than burn: the same
    /// outputs to float rounding, in less time on the CPU (`lidarflow bench
    /// segment`). Training still runs in burn on `device`. A `fgnet` model has
    /// no direct path and stays on `device`.
    pub fn with_direct_inference(mut self) -> Self {
        self.packed = self.net.range().map(|net| Arc::new(net.packed()));
        self
    }

    /// Lay `points`, seen from `origin`, out as this model's units.
    pub fn lay_out(&self, points: &PointCloud, origin: [f32; 3]) -> Layout {
        self.card.net.lay_out(&self.card.view, points, origin)
    }

    /// Class and probability per unit of `layout` (class 0 on empty pixels),
    /// from P_out, the most probable of the classes `things` (ids) per unit,
    /// and the detection head's output where there is one.
    pub fn classify_units(&self, layout: &Layout, features: Vec<f32>, things: &[u16]) -> UnitPrediction {
        let (logits, detection) = match (&self.packed, layout.image()) {
            (Some(packed), Some(image)) => {
                let out = packed.forward(&features, image.view.rows, image.view.cols);
                (out.logits, out.detection)
            }
            _ => {
                let out = self.net.forward(&layout.input(features, &self.device), false);
                let detection = out
                    .detection
                    .map(|d| d.into_data().try_into_vec::<f32>().expect("float network output"));
                (
                    out.logits
                        .into_data()
                        .try_into_vec::<f32>()
                        .expect("float network output"),
                    detection,
                )
            }
        };
        let classes = self.card.net.classes();
        let plane = layout.units();
        let mut class = vec![UNLABELLED; plane];
        let mut score = vec![0f32; plane];
        let mut thing_class = vec![UNLABELLED; if things.is_empty() { 0 } else { plane }];
        let mut thing_score = vec![0f32; thing_class.len()];
        // Per unit and independent; in parallel, as the 19 exponentials a unit
        // cost as much as a small layer of the network.
        let classify = |p: usize, class: &mut u16, score: &mut f32| {
            let (mut best, mut best_logit) = (0, f32::NEG_INFINITY);
            for c in 0..classes {
                let l = logits[c * plane + p];
                if l > best_logit {
                    (best, best_logit) = (c, l);
                }
            }
            let sum: f32 = (0..classes).map(|c| (logits[c * plane + p] - best_logit).exp()).sum();
            *class = best as u16 + 1;
            *score = 1.0 / sum;
            (best_logit, sum)
        };
        let winner = layout.winner();
        let occupied = |p: &usize| winner[*p] != NONE;
        if things.is_empty() {
            class
                .par_iter_mut()
                .zip(score.par_iter_mut())
                .enumerate()
                .filter(|(p, _)| occupied(p))
                .for_each(|(p, (class, score))| {
                    classify(p, class, score);
                });
        } else {
            class
                .par_iter_mut()
                .zip(score.par_iter_mut())
                .zip(thing_class.par_iter_mut().zip(thing_score.par_iter_mut()))
                .enumerate()
                .filter(|(p, _)| occupied(p))
                .for_each(|(p, ((class, score), (thing_class, thing_score)))| {
                    let (best_logit, sum) = classify(p, class, score);
                    let (c, l) = things
                        .iter()
                        .map(|&c| (c, logits[(c as usize - 1) * plane + p]))
                        .fold((UNLABELLED, f32::NEG_INFINITY), |b, t| if t.1 > b.1 { t } else { b });
                    *thing_class = c;
                    *thing_score = (l - best_logit).exp() / sum;
                });
        }
        UnitPrediction {
            class,
            score,
            detection,
            things: ThingScores {
                class: thing_class,
                score: thing_score,
            },
        }
    }

    /// Classes and scores for every point of `points`, seen from a sensor at
    /// `origin`, and the most probable of the classes `things` (ids; none
    /// when empty) per point.
    pub fn predict(
        &self,
        points: &PointCloud,
        origin: [f32; 3],
        normals: Option<&[[f32; 3]]>,
        curvature: Option<&[f32]>,
        things: &[u16],
    ) -> Prediction {
        let layout = self.lay_out(points, origin);
        let features = layout.features(points, normals, curvature);
        let units = self.classify_units(&layout, features, things);
        let (semantic, score) = self.labels_to_points(&layout, &units);
        let votes = match (units.detection.as_deref(), layout.image()) {
            (Some(d), Some(image)) => Some(detection::votes_of_points(d, image, &PixelRays::of(image, points))),
            _ => None,
        };
        let things = (!things.is_empty()).then(|| {
            let unit = |p: u32| (p != NONE).then_some(p as usize);
            let per_point = layout.unit_of_point().iter().map(|&p| unit(p));
            ThingScores {
                class: per_point
                    .clone()
                    .map(|p| p.map_or(UNLABELLED, |p| units.things.class[p]))
                    .collect(),
                score: per_point.map(|p| p.map_or(0.0, |p| units.things.score[p])).collect(),
            }
        });
        Prediction {
            semantic,
            score,
            votes,
            things,
        }
    }

    /// Labels for every point from per-unit classes and scores: the range
    /// image's vote ([`super::range_image::RangeImage::labels_to_points`]), or the nearest
    /// sub-cloud point's label.
    pub fn labels_to_points(&self, layout: &Layout, units: &UnitPrediction) -> (Vec<u16>, Vec<f32>) {
        match layout {
            Layout::Range(image) => image.labels_to_points(&units.class, &units.score, self.card.vote),
            Layout::Points(sub) => sub
                .unit_of_point
                .iter()
                .map(|&u| (units.class[u as usize], units.score[u as usize]))
                .unzip(),
        }
    }
}
