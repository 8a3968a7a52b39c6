//! The `range` backbone: a U-Net over the range image (DESIGN §5), conv2d
//! throughout because dense convolution is the CPU backends' fast path.
//!
//! Encoder: a 3 × 3 stem, then per level a residual block (two 3 × 3
//! convolutions) and a stride-2 convolution to the next; at the coarsest level
//! the paper's reconstruction self-attention (Q = P·W1, K = P·W2,
//! A = softmax(Q·Kᵀ/√d), P' = A·P). Decoder: nearest ×2 upsampling, the
//! encoder's skip concatenated, one 3 × 3 convolution per level; P and P' go
//! through the same decoder as one batch, giving P_out and P'_out. Heads: 1 × 1
//! per-pixel logits, the last decoder features as per-pixel embeddings, a
//! max-pooled scene class-presence head, and the cluster head that turns an
//! embedding averaged over a cluster into cluster logits. Trained with
//! `--task detect`, a detection head over the same features as well.
//!
//! The convolutions are burn's `Conv2d` weights applied through
//! [`tap_conv`] (whose backward is matrix products); inference in the
//! pipelines runs the same weights through [`direct_conv`].

use std::time::Instant;

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Linear, LinearConfig, PaddingConfig2d};
use burn::tensor::{activation, Device, Tensor};
use serde::{Deserialize, Serialize};

use super::direct_conv::{self, DirectConv, Planes};
use super::range_image::{FEATURE_NORMAL, FEATURE_X, INPUT_CHANNELS};
use super::tap_conv;

/// Shape of a [`RangeNet`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RangeNetConfig {
    /// Channels per level, finest first; each level after the first halves rows and columns.
    pub widths: Vec<usize>,
    /// Output classes (the class table without `unlabelled`).
    pub classes: usize,
    /// Width of the attention's queries and keys.
    pub attention: usize,
    /// With the detection head (models trained with `--task detect`).
    #[serde(default)]
    pub detection: bool,
}

impl RangeNetConfig {
    /// The shipped shape: widths 16/32/64/64 (64 × 512 → 8 × 64 at the bottom).
    pub fn small(classes: usize) -> Self {
        Self {
            widths: vec![16, 32, 64, 64],
            classes,
            attention: 32,
            detection: false,
        }
    }

    /// Build the network with fresh weights on `device`.
    pub fn init(&self, device: &Device) -> RangeNet {
        let w = &self.widths;
        let conv = |cin: usize, cout: usize, k: usize, stride: usize| conv2d(cin, cout, k, stride, device);
        let block = |c: usize| ResidualBlock {
            first: conv(c, c, 3, 1),
            second: conv(c, c, 3, 1),
        };
        let levels = w.len();
        let bottom = w[levels - 1];
        RangeNet {
            stem: conv(INPUT_CHANNELS, w[0], 3, 1),
            encoder: w.iter().map(|&c| block(c)).collect(),
            down: (1..levels).map(|l| conv(w[l - 1], w[l], 3, 2)).collect(),
            query: LinearConfig::new(bottom, self.attention).with_bias(false).init(device),
            key: LinearConfig::new(bottom, self.attention).with_bias(false).init(device),
            // Decoder level l (from the bottom up) takes the upsampled level l+1 and the skip of level l.
            decoder: (0..levels - 1)
                .rev()
                .map(|l| conv(w[l + 1] + w[l], w[l], 3, 1))
                .collect(),
            head: conv(w[0], self.classes, 1, 1),
            presence: LinearConfig::new(bottom, self.classes).init(device),
            cluster_head: LinearConfig::new(w[0], self.classes).init(device),
            detection: self.detection.then(|| DetectionHead::new(w[0], device)),
        }
    }
}

/// A `k` × `k` convolution of the net (`k` 1 or 3), padded so that stride 1 keeps the size.
pub(crate) fn conv2d(cin: usize, cout: usize, k: usize, stride: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([cin, cout], [k, k])
        .with_stride([stride, stride])
        .with_padding(if k == 1 {
            PaddingConfig2d::Valid
        } else {
            PaddingConfig2d::Explicit(1, 1, 1, 1)
        })
        .init(device)
}

/// The detection head over the last decoder features and each pixel's normal
/// in its ray's frame: a 3 × 3 convolution, then 1 × 1 to the channels of
/// [`super::detection`] (objectness, centre offsets, log sizes, yaw bins and
/// residuals).
///
/// The head regresses the centre in the ray's frame (along, across), and the
/// visible face's normal turned into that frame says where behind the face the
/// centre lies; the backbone sees normals only in the sensor's frame, where
/// turning them by the azimuth is a product its convolutions would have to
/// learn.
#[derive(Module, Debug)]
pub struct DetectionHead {
    hidden: Conv2d,
    out: Conv2d,
}

impl DetectionHead {
    fn new(channels: usize, device: &Device) -> Self {
        Self {
            hidden: Conv2dConfig::new([channels + RAY_NORMAL_CHANNELS, channels], [3, 3])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(device),
            out: Conv2dConfig::new([channels, super::detection::CHANNELS], [1, 1]).init(device),
        }
    }

    /// `features` `[batch, channels, rows, cols]` of the images `input`.
    fn forward(&self, features: Tensor<4>, input: &Tensor<4>) -> Tensor<4> {
        let x = Tensor::cat(vec![features, ray_frame_normal(input)], 1);
        tap_conv::forward(&self.out, activation::relu(tap_conv::forward(&self.hidden, x)))
    }
}

/// Components of the normal the head sees: along and across the ray.
const RAY_NORMAL_CHANNELS: usize = 2;

/// The normal of each pixel of `input` (`[batch, INPUT_CHANNELS, rows, cols]`)
/// along its ray (horizontal, from the sensor) and across it (to the left).
fn ray_frame_normal(input: &Tensor<4>) -> Tensor<4> {
    let channel = |c: usize| input.clone().narrow(1, c, 1);
    let (x, y) = (channel(FEATURE_X), channel(FEATURE_X + 1));
    let reach = (x.clone().powf_scalar(2.0) + y.clone().powf_scalar(2.0))
        .sqrt()
        .clamp_min(1e-6);
    let (cos, sin) = (x / reach.clone(), y / reach);
    let (nx, ny) = (channel(FEATURE_NORMAL), channel(FEATURE_NORMAL + 1));
    Tensor::cat(
        vec![nx.clone() * cos.clone() + ny.clone() * sin.clone(), ny * cos - nx * sin],
        1,
    )
}

/// Two 3 × 3 convolutions with a residual connection.
#[derive(Module, Debug)]
pub struct ResidualBlock {
    first: Conv2d,
    second: Conv2d,
}

impl ResidualBlock {
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = activation::relu(tap_conv::forward(&self.first, x.clone()));
        activation::relu(tap_conv::forward(&self.second, y) + x)
    }
}

/// The range-view U-Net; see the module docs.
#[derive(Module, Debug)]
pub struct RangeNet {
    stem: Conv2d,
    encoder: Vec<ResidualBlock>,
    down: Vec<Conv2d>,
    query: Linear,
    key: Linear,
    decoder: Vec<Conv2d>,
    head: Conv2d,
    presence: Linear,
    cluster_head: Linear,
    detection: Option<DetectionHead>,
}

/// What one forward pass gives.
#[derive(Debug, Clone)]
pub struct RangeOutput {
    /// P_out: per-pixel logits `[batch, classes, rows, cols]`.
    pub logits: Tensor<4>,
    /// P'_out, the decode of the attended bottom, for the first `reconstruct` images.
    pub reconstructed: Option<Tensor<4>>,
    /// Per-pixel embeddings of P_out `[batch, widths[0], rows, cols]`.
    pub embedding: Tensor<4>,
    /// Scene class-presence logits `[batch, classes]`.
    pub presence: Tensor<2>,
    /// The detection head's output `[batch, detection::CHANNELS, rows, cols]`, when the network has one.
    pub detection: Option<Tensor<4>>,
}

impl RangeNet {
    /// Forward `input` (`[batch, INPUT_CHANNELS, rows, cols]`, rows and columns
    /// divisible by 2^(levels − 1)); P'_out is decoded for the first
    /// `reconstruct` images of the batch (0: none, as at inference).
    pub fn forward(&self, input: Tensor<4>, reconstruct: usize) -> RangeOutput {
        let mut x = activation::relu(tap_conv::forward(&self.stem, input.clone()));
        let mut skips = Vec::with_capacity(self.encoder.len());
        for (level, block) in self.encoder.iter().enumerate() {
            if level > 0 {
                x = activation::relu(tap_conv::forward(&self.down[level - 1], x));
            }
            x = block.forward(x);
            skips.push(x.clone());
        }
        let bottom = skips.pop().expect("at least one level");
        let [batch, channels, h, w] = bottom.dims();
        let pooled = bottom
            .clone()
            .reshape([batch, channels, h * w])
            .max_dim(2)
            .reshape([batch, channels]);
        let presence = self.presence.forward(pooled);

        // Decode P for every image and P' for the first `reconstruct` ones, as one batch.
        let mut x = bottom.clone();
        if reconstruct > 0 {
            let attended = self.attend(bottom.narrow(0, 0, reconstruct));
            x = Tensor::cat(vec![x, attended], 0);
        }
        let decoded = batch + reconstruct;
        for (conv, skip) in self.decoder.iter().zip(skips.into_iter().rev()) {
            let skip = if reconstruct > 0 {
                Tensor::cat(vec![skip.clone(), skip.narrow(0, 0, reconstruct)], 0)
            } else {
                skip
            };
            x = activation::relu(tap_conv::forward(conv, Tensor::cat(vec![upsample(x), skip], 1)));
        }
        let logits = tap_conv::forward(&self.head, x.clone());
        let detection = self.detection.as_ref().map(|head| {
            head.forward(
                if reconstruct > 0 {
                    x.clone().narrow(0, 0, batch)
                } else {
                    x.clone()
                },
                &input,
            )
        });
        let (logits, reconstructed, embedding) = if reconstruct > 0 {
            (
                logits.clone().narrow(0, 0, batch),
                Some(logits.narrow(0, batch, decoded - batch)),
                x.narrow(0, 0, batch),
            )
        } else {
            (logits, None, x)
        };
        RangeOutput {
            logits,
            reconstructed,
            embedding,
            presence,
            detection,
        }
    }

    /// This network with a fresh detection head on `device` (to train one on a
    /// segmentation model's weights); unchanged if it has one.
    pub fn with_detection_head(mut self, device: &Device) -> Self {
        if self.detection.is_none() {
            let channels = self.head.weight.val().dims()[1];
            self.detection = Some(DetectionHead::new(channels, device));
        }
        self
    }

    /// The reconstruction module's self-attention over the bottom's pixels.
    fn attend(&self, bottom: Tensor<4>) -> Tensor<4> {
        let [batch, channels, h, w] = bottom.dims();
        let tokens = bottom.reshape([batch, channels, h * w]).swap_dims(1, 2); // [b, hw, c]
        let q = self.query.forward(tokens.clone());
        let k = self.key.forward(tokens.clone());
        let d = q.dims()[2] as f64;
        let attention = activation::softmax(q.matmul(k.swap_dims(1, 2)).div_scalar(d.sqrt()), 2);
        attention
            .matmul(tokens)
            .swap_dims(1, 2)
            .reshape([batch, channels, h, w])
    }

    /// Cluster logits `[clusters, classes]` from embeddings averaged over each cluster `[clusters, widths[0]]`.
    pub fn cluster_logits(&self, mean_embedding: Tensor<2>) -> Tensor<2> {
        self.cluster_head.forward(mean_embedding)
    }
}

/// A [`RangeNet`]'s inference path packed for [`direct_conv`]: the same
/// layers in the same order as [`RangeNet::forward`] with no reconstruction,
/// giving P_out's logits and the detection head's output. Built once per
/// model ([`RangeNet::packed`]); a change to the forward pass is a change here
/// too, and `packed_forward_equals_burns` checks the two agree.
#[derive(Debug, Clone)]
pub struct PackedRangeNet {
    stem: DirectConv,
    /// Per level, the residual block's two convolutions.
    encoder: Vec<[DirectConv; 2]>,
    down: Vec<DirectConv>,
    decoder: Vec<DirectConv>,
    head: DirectConv,
    /// The detection head's 3 × 3 and 1 × 1 convolutions.
    detection: Option<[DirectConv; 2]>,
}

/// What [`PackedRangeNet::forward`] gives, channel-major.
#[derive(Debug, Clone)]
pub struct PackedOutput {
    /// Per-pixel logits `[classes, rows, cols]`.
    pub logits: Vec<f32>,
    /// The detection head's output `[detection::CHANNELS, rows, cols]`, when the network has one.
    pub detection: Option<Vec<f32>>,
    /// Where the pass spent its time.
    pub times: LevelTimes,
}

/// Milliseconds of one [`PackedRangeNet::forward`] by level, finest first
/// (`lidarflow bench segment` prints them).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LevelTimes {
    /// Per level: its stem or stride-2 convolution and its residual block.
    pub encoder: Vec<f64>,
    /// Per level but the coarsest: the upsampling and the decoder convolution that end there.
    pub decoder: Vec<f64>,
    /// The 1 × 1 logits head, and the detection head where there is one.
    pub heads: f64,
    /// Laying the input out and the outputs back, channel-major.
    pub layout: f64,
}

impl RangeNet {
    /// This network's inference path packed for [`direct_conv`].
    pub fn packed(&self) -> PackedRangeNet {
        PackedRangeNet {
            stem: DirectConv::from_burn(&self.stem),
            encoder: self
                .encoder
                .iter()
                .map(|b| [DirectConv::from_burn(&b.first), DirectConv::from_burn(&b.second)])
                .collect(),
            down: self.down.iter().map(DirectConv::from_burn).collect(),
            decoder: self.decoder.iter().map(DirectConv::from_burn).collect(),
            head: DirectConv::from_burn(&self.head),
            detection: self
                .detection
                .as_ref()
                .map(|d| [DirectConv::from_burn(&d.hidden), DirectConv::from_burn(&d.out)]),
        }
    }
}

impl PackedRangeNet {
    /// Forward one image's `features` (`[INPUT_CHANNELS, rows, cols]`, rows and
    /// columns divisible by 2^(levels − 1)).
    pub fn forward(&self, features: &[f32], rows: usize, cols: usize) -> PackedOutput {
        let mut times = LevelTimes::default();
        let mut clock = Instant::now();
        let mut lap = || {
            let now = Instant::now();
            let ms = now.duration_since(clock).as_secs_f64() * 1e3;
            clock = now;
            ms
        };
        let input = Planes::from_channel_major(features, INPUT_CHANNELS, rows, cols);
        times.layout += lap();
        let mut skips: Vec<Planes> = Vec::with_capacity(self.encoder.len());
        for (level, [first, second]) in self.encoder.iter().enumerate() {
            let x = match skips.last() {
                None => self.stem.forward(&[&input], None, true),
                Some(above) => self.down[level - 1].forward(&[above], None, true),
            };
            let y = first.forward(&[&x], None, true);
            skips.push(second.forward(&[&y], Some(&x), true));
            times.encoder.push(lap());
        }
        let mut x = skips.pop().expect("at least one level");
        times.decoder = vec![0.0; skips.len()];
        for (level, (conv, skip)) in self.decoder.iter().zip(skips.iter().rev()).enumerate() {
            x = conv.forward(&[&x.upsampled(), skip], None, true);
            times.decoder[skips.len() - 1 - level] = lap();
        }
        let logits = self.head.forward(&[&x], None, false);
        let detection = self.detection.as_ref().map(|[hidden, out]| {
            let normals = direct_conv::ray_frame_normal(&input, FEATURE_X, FEATURE_NORMAL);
            let hidden = hidden.forward(&[&x, &normals], None, true);
            out.forward(&[&hidden], None, false)
        });
        times.heads = lap();
        let (logits, detection) = (logits.to_channel_major(), detection.map(|d| d.to_channel_major()));
        times.layout += lap();
        PackedOutput {
            logits,
            detection,
            times,
        }
    }
}

/// Nearest-neighbour ×2 upsampling of `[b, c, h, w]`.
fn upsample(x: Tensor<4>) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    x.reshape([b, c, h, 1, w, 1])
        .expand([b, c, h, 2, w, 2])
        .reshape([b, c, 2 * h, 2 * w])
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    #[test]
    fn packed_forward_equals_burns() {
        // Three levels and a detection head, on an image whose columns are no multiple of 16 at any level.
        let device = Device::flex();
        let config = RangeNetConfig {
            widths: vec![4, 8, 12],
            classes: 5,
            attention: 4,
            detection: true,
        };
        let net = config.init(&device);
        let (rows, cols) = (8, 40);
        let features: Vec<f32> = (0..INPUT_CHANNELS * rows * cols)
            .map(|i| ((i * 7919) % 997) as f32 / 997.0 - 0.5)
            .collect();
        let input = Tensor::<4>::from_data(
            TensorData::new(features.clone(), [1, INPUT_CHANNELS, rows, cols]),
            &device,
        );
        let reference = net.forward(input, 0);
        let packed = net.packed().forward(&features, rows, cols);
        let pairs = [
            (packed.logits, reference.logits),
            (
                packed.detection.expect("a detection head"),
                reference.detection.expect("a detection head"),
            ),
        ];
        for (direct, burn) in pairs {
            let burn: Vec<f32> = burn.into_data().try_into_vec::<f32>().expect("f32");
            crate::learn::direct_conv::tests::assert_close(&direct, &burn);
        }
    }

    #[test]
    fn the_head_sees_normals_in_the_frame_of_their_ray() {
        // Two pixels: a point straight left of the sensor (0, 10) on a wall
        // facing it (normal −y), and one straight ahead (10, 0) on a wall
        // seen edge-on (normal +y).
        let mut data = vec![0f32; INPUT_CHANNELS * 2];
        let mut set = |c: usize, p: usize, v: f32| data[c * 2 + p] = v;
        set(FEATURE_X + 1, 0, 10.0 / 50.0);
        set(FEATURE_NORMAL + 1, 0, -1.0);
        set(FEATURE_X, 1, 10.0 / 50.0);
        set(FEATURE_NORMAL + 1, 1, 1.0);
        let input = Tensor::<4>::from_data(TensorData::new(data, [1, INPUT_CHANNELS, 1, 2]), &Device::flex());
        let turned: Vec<f32> = ray_frame_normal(&input).into_data().try_into_vec::<f32>().expect("f32");
        // Channel-major: along (pixel 0, pixel 1), then across.
        let expected = [-1.0, 0.0, 0.0, 1.0];
        for (got, want) in turned.iter().zip(expected) {
            assert!((got - want).abs() < 1e-6, "{turned:?}");
        }
    }
}
