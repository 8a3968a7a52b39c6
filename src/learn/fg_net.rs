//! The `fgnet` backbone: the paper's FG-Net-style point encoder-decoder
//! (DESIGN §5) over a [`SubCloud`], in burn.
//!
//! A 1 × 1 stem, then per level residual blocks of FG-Conv (1 × 1 down,
//! FG-Conv, 1 × 1 up, residual) and, between levels, max-pooling over each
//! sampled point's neighbours in the finer level and a 1 × 1 widening. FG-Conv
//! encodes each of the K neighbours' relative position, weighs their features
//! by their correlation with the point's own (a softmax over K), and pools
//! them attentively (per-channel scores, a softmax over K). At the coarsest
//! level, the paper's reconstruction self-attention gives P'. Decoder: each
//! point takes its nearest coarser point's features beside the encoder's skip,
//! one 1 × 1 layer per level; P and P' go through it stacked, giving P_out and
//! P'_out. Heads as the `range` backbone's: per-point logits, the last
//! decoder features as embeddings, a max-pooled presence head and the cluster
//! head. Neighbour indices are integer tensors built outside autograd.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{activation, Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use super::backbone::UnitOutput;
use super::range_image::INPUT_CHANNELS;
use super::sub_cloud::{SubCloud, SubCloudSpec};

/// Shape of an [`FgNet`] and the sub-cloud it reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FgNetConfig {
    /// Channels per level, finest first; each level keeps one point in `points.sampling` of the one before.
    pub widths: Vec<usize>,
    /// Output classes (the class table without `unlabelled`).
    pub classes: usize,
    /// Width of the attention's queries and keys.
    pub attention: usize,
    /// FG-Conv residual blocks per level.
    pub blocks: usize,
    /// How a cloud becomes the sub-cloud and its levels.
    pub points: SubCloudSpec,
}

impl FgNetConfig {
    /// The design's widths, 16/32/64/128 (`lidarflow train` takes its
    /// config's, 16/32/64/64 by default), with one block a level where the
    /// design has two (half the blocks' cost), and attention width 32.
    pub fn small(classes: usize, points: SubCloudSpec) -> Self {
        Self {
            widths: vec![16, 32, 64, 128],
            classes,
            attention: 32,
            blocks: 1,
            points,
        }
    }

    /// Build the network with fresh weights on `device`.
    pub fn init(&self, device: &Device) -> FgNet {
        let w = &self.widths;
        let linear = |i: usize, o: usize| LinearConfig::new(i, o).init(device);
        let levels = w.len();
        let bottom = w[levels - 1];
        FgNet {
            stem: linear(INPUT_CHANNELS, w[0]),
            blocks: w
                .iter()
                .flat_map(|&c| std::iter::repeat_n(c, self.blocks.max(1)))
                .map(|c| FgBlock::new(c, device))
                .collect(),
            widen: (1..levels).map(|l| linear(w[l - 1], w[l])).collect(),
            query: LinearConfig::new(bottom, self.attention).with_bias(false).init(device),
            key: LinearConfig::new(bottom, self.attention).with_bias(false).init(device),
            decoder: (0..levels - 1).rev().map(|l| linear(w[l + 1] + w[l], w[l])).collect(),
            head: linear(w[0], self.classes),
            presence: linear(bottom, self.classes),
            cluster_head: linear(w[0], self.classes),
        }
    }
}

/// One residual block: 1 × 1 down to half the channels, FG-Conv, 1 × 1 up, residual.
#[derive(Module, Debug)]
pub struct FgBlock {
    down: Linear,
    position: Linear,
    score: Linear,
    up: Linear,
}

impl FgBlock {
    fn new(channels: usize, device: &Device) -> Self {
        let hidden = (channels / 2).max(4);
        Self {
            down: LinearConfig::new(channels, hidden).init(device),
            position: LinearConfig::new(4, hidden).init(device),
            score: LinearConfig::new(hidden, hidden).init(device),
            up: LinearConfig::new(hidden, channels).init(device),
        }
    }

    /// `x` `[points, channels]` of `level`.
    fn forward(&self, x: Tensor<2>, level: &LevelTensors) -> Tensor<2> {
        let n = level.len;
        let k = level.k;
        let y = activation::relu(self.down.forward(x.clone()));
        let h = y.dims()[1];
        let neighbours = y.clone().select(0, level.neighbours.clone()).reshape([n, k, h]);
        // Correlation of each neighbour's features with the point's own, a softmax over K,
        // scaled by K so that equal weights leave the features as they are.
        let centre = y.reshape([n, 1, h]);
        let correlation = activation::softmax(
            (neighbours.clone() * centre).sum_dim(2).div_scalar((h as f64).sqrt()),
            1,
        );
        let position = activation::relu(self.position.forward(level.relative.clone()));
        let g = neighbours * correlation.mul_scalar(k as f64) + position;
        // Attentive pooling: per-channel scores, a softmax over K.
        let weights = activation::softmax(self.score.forward(g.clone()), 1);
        let pooled = (weights * g).sum_dim(1).reshape([n, h]);
        activation::relu(self.up.forward(pooled) + x)
    }
}

/// The FG-Net-style point network; see the module docs.
#[derive(Module, Debug)]
pub struct FgNet {
    stem: Linear,
    /// The residual blocks, level by level (the same number at each).
    blocks: Vec<FgBlock>,
    /// Per level after the first: the widening after max-pooling down.
    widen: Vec<Linear>,
    query: Linear,
    key: Linear,
    /// From the coarsest level up.
    decoder: Vec<Linear>,
    head: Linear,
    presence: Linear,
    cluster_head: Linear,
}

/// One level's index tensors and relative positions on a device.
#[derive(Debug, Clone)]
pub struct LevelTensors {
    len: usize,
    k: usize,
    /// `[points × k]` indices into the level.
    neighbours: Tensor<1, Int>,
    /// `[points, k, 4]`: each neighbour's offset and distance, over the level's spacing.
    relative: Tensor<3>,
    /// `[points × k]` indices into the finer level (every level but the first).
    pool: Option<Tensor<1, Int>>,
    /// `[2 × finer points]`: for every level but the first, each finer point's
    /// nearest point of this level, then the same shifted by this level's size
    /// (the decoder's P and P' stacked).
    up: Option<Tensor<1, Int>>,
}

/// A cloud ready for [`FgNet::forward`]: its features and levels on a device.
#[derive(Debug, Clone)]
pub struct FgInput {
    /// `[points, INPUT_CHANNELS]`.
    features: Tensor<2>,
    levels: Vec<LevelTensors>,
}

impl FgInput {
    /// The input of `sub` with its `features` (point-major, [`SubCloud::features`]).
    pub fn new(sub: &SubCloud, features: Vec<f32>, device: &Device) -> Self {
        let k = sub.spec.neighbours.max(1);
        let ints = |v: &[u32]| {
            let v: Vec<i64> = v.iter().map(|&i| i as i64).collect();
            let n = v.len();
            Tensor::<1, Int>::from_data(TensorData::new(v, [n]), device)
        };
        let mut spacing = sub.spec.voxel.max(1e-3);
        let mut levels: Vec<LevelTensors> = Vec::with_capacity(sub.levels.len());
        for (l, level) in sub.levels.iter().enumerate() {
            let n = level.len();
            let relative: Vec<f32> = level.relative_positions(k).iter().map(|v| v / spacing).collect();
            let up = (l > 0).then(|| {
                let finer = &sub.levels[l - 1].up;
                let both: Vec<u32> = finer
                    .iter()
                    .copied()
                    .chain(finer.iter().map(|&u| u + n as u32))
                    .collect();
                ints(&both)
            });
            levels.push(LevelTensors {
                len: n,
                k,
                neighbours: ints(&level.neighbours),
                relative: Tensor::from_data(TensorData::new(relative, [n, k, 4]), device),
                pool: (l > 0).then(|| ints(&level.pool)),
                up,
            });
            // Sampling by 4 over a surface about doubles the spacing.
            spacing *= (sub.spec.sampling.max(1) as f32).sqrt();
        }
        let n = sub.len();
        Self {
            features: Tensor::from_data(TensorData::new(features, [n, INPUT_CHANNELS]), device),
            levels,
        }
    }

    /// Points of the sub-cloud.
    pub fn len(&self) -> usize {
        self.levels.first().map_or(0, |l| l.len)
    }

    /// Whether the sub-cloud is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl FgNet {
    /// Forward one cloud; P'_out too when `reconstruct`. The heads come
    /// channel-major, as the trainer reads every backbone's.
    pub fn forward(&self, input: &FgInput, reconstruct: bool) -> UnitOutput {
        let levels = input.levels.len();
        let per_level = self.blocks.len() / levels.max(1);
        let mut x = activation::relu(self.stem.forward(input.features.clone()));
        let mut skips: Vec<Tensor<2>> = Vec::with_capacity(levels);
        for (l, level) in input.levels.iter().enumerate() {
            if l > 0 {
                let pool = level.pool.clone().expect("levels after the first pool");
                let c = x.dims()[1];
                let pooled = x
                    .select(0, pool)
                    .reshape([level.len, level.k, c])
                    .max_dim(1)
                    .reshape([level.len, c]);
                x = activation::relu(self.widen[l - 1].forward(pooled));
            }
            for block in &self.blocks[l * per_level..(l + 1) * per_level] {
                x = block.forward(x, level);
            }
            skips.push(x.clone());
        }
        let bottom = skips.pop().expect("at least one level");
        let presence = self.presence.forward(bottom.clone().max_dim(0));

        // Decode P, and P' below it when asked, as one stack of rows.
        let copies = if reconstruct { 2 } else { 1 };
        let mut x = if reconstruct {
            Tensor::cat(vec![bottom.clone(), self.attend(bottom)], 0)
        } else {
            bottom
        };
        for (decoder, l) in self.decoder.iter().zip((0..levels - 1).rev()) {
            let finer = input.levels[l].len;
            let up = input.levels[l + 1].up.clone().expect("levels after the first upsample");
            let up = if reconstruct { up } else { up.narrow(0, 0, finer) };
            let skip = skips.pop().expect("one skip per level");
            let skip = if reconstruct {
                Tensor::cat(vec![skip.clone(), skip], 0)
            } else {
                skip
            };
            x = activation::relu(decoder.forward(Tensor::cat(vec![x.select(0, up), skip], 1)));
        }
        let n = input.len();
        let logits = self.head.forward(x.clone());
        let (logits, reconstructed) = if copies == 2 {
            (
                logits.clone().narrow(0, 0, n),
                Some(logits.narrow(0, n, n).swap_dims(0, 1)),
            )
        } else {
            (logits, None)
        };
        UnitOutput {
            logits: logits.swap_dims(0, 1),
            reconstructed,
            embedding: x.narrow(0, 0, n).swap_dims(0, 1),
            presence,
            detection: None,
        }
    }

    /// The reconstruction module's self-attention over the coarsest level's points.
    fn attend(&self, bottom: Tensor<2>) -> Tensor<2> {
        let q = self.query.forward(bottom.clone());
        let k = self.key.forward(bottom.clone());
        let d = q.dims()[1] as f64;
        activation::softmax(q.matmul(k.swap_dims(0, 1)).div_scalar(d.sqrt()), 1).matmul(bottom)
    }

    /// Cluster logits `[clusters, classes]` from embeddings averaged over each cluster `[clusters, widths[0]]`.
    pub fn cluster_logits(&self, mean_embedding: Tensor<2>) -> Tensor<2> {
        self.cluster_head.forward(mean_embedding)
    }
}
