//! The two backbones behind one interface: how each lays a cloud out as the
//! network's units (the pixels of a range image, or the points of a
//! sub-cloud), and what a forward pass gives per unit. The trainer, the
//! losses and the model read units only; `range` (the default, for speed) and
//! `fgnet` (the paper's point network) differ below this line.

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use super::fg_net::{FgInput, FgNet, FgNetConfig};
use super::range_image::{RangeImage, RangeView, INPUT_CHANNELS};
use super::range_net::{RangeNet, RangeNetConfig, RangeOutput};
use super::sub_cloud::SubCloud;
use crate::frame::PointCloud;

/// A network's shape, as the model card stores it. A `fgnet` shape is told
/// from a `range` one by its `points` field (cards written before `fgnet`
/// existed read as `range`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum NetShape {
    /// The FG-Net-style point network.
    Points(FgNetConfig),
    /// The range-view U-Net.
    Range(RangeNetConfig),
}

impl NetShape {
    /// The backbone's name (`range` or `fgnet`), as `lidarflow train --backbone` takes it.
    pub fn backbone(&self) -> &'static str {
        match self {
            Self::Range(_) => "range",
            Self::Points(_) => "fgnet",
        }
    }

    /// Output classes.
    pub fn classes(&self) -> usize {
        match self {
            Self::Range(c) => c.classes,
            Self::Points(c) => c.classes,
        }
    }

    /// Channels per level, finest first.
    pub fn widths(&self) -> &[usize] {
        match self {
            Self::Range(c) => &c.widths,
            Self::Points(c) => &c.widths,
        }
    }

    /// Whether the network has the detection head (`range` only).
    pub fn detection(&self) -> bool {
        matches!(self, Self::Range(c) if c.detection)
    }

    /// Fresh weights on `device`.
    pub fn init(&self, device: &Device) -> Network {
        match self {
            Self::Range(c) => Network::Range(c.init(device)),
            Self::Points(c) => Network::Points(c.init(device)),
        }
    }

    /// Lay `points`, seen from `origin`, out as this network's units; `view`
    /// is the range image (`range`; `fgnet` reads only its intensity scale).
    pub fn lay_out(&self, view: &RangeView, points: &PointCloud, origin: [f32; 3]) -> Layout {
        match self {
            Self::Range(_) => Layout::Range(view.project(points, origin)),
            Self::Points(c) => Layout::Points(c.points.lay_out(points, origin, c.widths.len(), view.intensity_scale)),
        }
    }
}

/// A cloud laid out as a network's units.
#[derive(Debug, Clone)]
pub enum Layout {
    /// The pixels of a range image.
    Range(RangeImage),
    /// The points of a sub-cloud.
    Points(SubCloud),
}

impl Layout {
    /// Units: pixels (occupied or not) or sub-cloud points.
    pub fn units(&self) -> usize {
        self.winner().len()
    }

    /// The point each unit shows ([`super::range_image::NONE`] for an empty pixel).
    pub fn winner(&self) -> &[u32] {
        match self {
            Self::Range(image) => &image.winner,
            Self::Points(sub) => &sub.winner,
        }
    }

    /// The unit of each point: its pixel, or its nearest sub-cloud point
    /// ([`super::range_image::NONE`] for a point outside the image).
    pub fn unit_of_point(&self) -> &[u32] {
        match self {
            Self::Range(image) => &image.pixel_of_point,
            Self::Points(sub) => &sub.unit_of_point,
        }
    }

    /// The unit that shows point `i`: its pixel where the point is the
    /// pixel's winner (the nearest there), its nearest sub-cloud point for a
    /// sub-cloud.
    pub fn unit_showing(&self, i: usize) -> Option<u32> {
        match self {
            Self::Range(image) => {
                let p = image.pixel_of_point[i];
                (p != super::range_image::NONE && image.winner[p as usize] as usize == i).then_some(p)
            }
            Self::Points(sub) => Some(sub.unit_of_point[i]),
        }
    }

    /// The sensor's position the cloud was laid out from.
    pub fn origin(&self) -> [f32; 3] {
        match self {
            Self::Range(image) => image.origin,
            Self::Points(sub) => sub.origin,
        }
    }

    /// The range image, for what only the `range` backbone has (the detection head).
    pub fn image(&self) -> Option<&RangeImage> {
        match self {
            Self::Range(image) => Some(image),
            Self::Points(_) => None,
        }
    }

    /// Another cloud laid out the same way (the same image, or the same
    /// voxels and levels): the augmented copy of a training frame.
    pub fn same_for(&self, points: &PointCloud, origin: [f32; 3]) -> Layout {
        match self {
            Self::Range(image) => Self::Range(image.view.project(points, origin)),
            Self::Points(sub) => Self::Points(sub.spec.lay_out(points, origin, sub.levels.len(), sub.intensity_scale)),
        }
    }

    /// The network's input features of `points` in this layout.
    pub fn features(&self, points: &PointCloud, normals: Option<&[[f32; 3]]>, curvature: Option<&[f32]>) -> Vec<f32> {
        match self {
            Self::Range(image) => image.features(points, normals, curvature),
            Self::Points(sub) => sub.features(points, normals, curvature),
        }
    }

    /// The input tensors of `features` on `device`.
    pub fn input(&self, features: Vec<f32>, device: &Device) -> NetInput {
        match self {
            Self::Range(image) => {
                let v = image.view;
                NetInput::Image(Tensor::from_data(
                    TensorData::new(features, [1, INPUT_CHANNELS, v.rows, v.cols]),
                    device,
                ))
            }
            Self::Points(sub) => NetInput::Points(FgInput::new(sub, features, device)),
        }
    }
}

/// One cloud's input on a device.
#[derive(Debug, Clone)]
pub enum NetInput {
    /// `[1, INPUT_CHANNELS, rows, cols]`.
    Image(Tensor<4>),
    /// Features and level indices.
    Points(FgInput),
}

/// Either backbone's network.
// One per model, never in a collection: the variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum Network {
    /// The range-view U-Net.
    Range(RangeNet),
    /// The FG-Net-style point network.
    Points(FgNet),
}

/// What a forward pass gives for one cloud, channel-major over its units.
#[derive(Debug, Clone)]
pub struct UnitOutput {
    /// P_out: `[classes, units]`.
    pub logits: Tensor<2>,
    /// P'_out `[classes, units]`, when asked for.
    pub reconstructed: Option<Tensor<2>>,
    /// Embeddings of P_out `[widths[0], units]`.
    pub embedding: Tensor<2>,
    /// Scene class-presence logits `[1, classes]`.
    pub presence: Tensor<2>,
    /// The detection head's output `[1, detection::CHANNELS, rows, cols]`, when the network has one.
    pub detection: Option<Tensor<4>>,
}

impl Network {
    /// Forward a frame (with P'_out when `reconstruct`) and its augmented
    /// copy. The range net takes both as one batch of two images.
    pub fn forward_pair(&self, frame: &NetInput, copy: &NetInput, reconstruct: bool) -> (UnitOutput, UnitOutput) {
        match (self, frame, copy) {
            (Self::Range(net), NetInput::Image(a), NetInput::Image(b)) => {
                let out = net.forward(Tensor::cat(vec![a.clone(), b.clone()], 0), usize::from(reconstruct));
                (image_output(&out, 0), image_output(&out, 1))
            }
            (Self::Points(_), NetInput::Points(_), NetInput::Points(_)) => {
                (self.forward(frame, reconstruct), self.forward(copy, false))
            }
            _ => panic!("a network fed another backbone's input"),
        }
    }

    /// Forward one cloud; P'_out too when `reconstruct`.
    pub fn forward(&self, input: &NetInput, reconstruct: bool) -> UnitOutput {
        match (self, input) {
            (Self::Range(net), NetInput::Image(image)) => {
                image_output(&net.forward(image.clone(), usize::from(reconstruct)), 0)
            }
            (Self::Points(net), NetInput::Points(points)) => net.forward(points, reconstruct),
            _ => panic!("a network fed another backbone's input"),
        }
    }

    /// Cluster logits `[clusters, classes]` from embeddings averaged over each cluster.
    pub fn cluster_logits(&self, mean_embedding: Tensor<2>) -> Tensor<2> {
        match self {
            Self::Range(net) => net.cluster_logits(mean_embedding),
            Self::Points(net) => net.cluster_logits(mean_embedding),
        }
    }

    /// The range net, for what only it has (direct inference, the detection head).
    pub fn range(&self) -> Option<&RangeNet> {
        match self {
            Self::Range(net) => Some(net),
            Self::Points(_) => None,
        }
    }

    /// Save the weights to `path` (burn's burnpack file of the backbone's own
    /// module, so `range` files are those written before `fgnet` existed).
    pub fn save_weights(&self, path: &std::path::Path) -> Result<(), String> {
        match self {
            Self::Range(net) => net.clone().save_file(path).map_err(|e| format!("{e:?}")),
            Self::Points(net) => net.clone().save_file(path).map_err(|e| format!("{e:?}")),
        }
    }

    /// Load the weights of `path` into this network.
    pub fn load_weights(self, path: &std::path::Path) -> Result<Self, String> {
        match self {
            Self::Range(net) => net.try_load_file(path).map(Self::Range).map_err(|e| format!("{e:?}")),
            Self::Points(net) => net.try_load_file(path).map(Self::Points).map_err(|e| format!("{e:?}")),
        }
    }
}

/// Image `i` of a range net's batch, channel-major over its pixels. P'_out
/// and the detection head's output go with the first image only (the frame,
/// not its augmented copy).
fn image_output(out: &RangeOutput, i: usize) -> UnitOutput {
    let [_, c, rows, cols] = out.logits.dims();
    let e = out.embedding.dims()[1];
    let plane = rows * cols;
    let take = |t: &Tensor<4>, channels: usize| t.clone().narrow(0, i, 1).reshape([channels, plane]);
    let first = i == 0;
    UnitOutput {
        logits: take(&out.logits, c),
        reconstructed: out
            .reconstructed
            .as_ref()
            .filter(|_| first)
            .map(|r| r.clone().reshape([c, plane])),
        embedding: take(&out.embedding, e),
        presence: out.presence.clone().narrow(0, i, 1),
        detection: out
            .detection
            .as_ref()
            .filter(|_| first)
            .map(|d| d.clone().narrow(0, 0, 1)),
    }
}
