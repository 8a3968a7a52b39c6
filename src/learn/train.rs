//! Weak-label training (paper §III-B, DESIGN §5): one frame and its augmented
//! copy per step, the six losses, Adam with step decay, and the pseudo labels
//! grown again through the merge with the cluster network's class
//! distributions every few epochs, the semantic weight rising as training goes.
//! With [`Task::Detect`] the detection head trains beside them on the pseudo
//! boxes fitted to the merged segments (the truth's boxes with `full`).

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{activation, Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use super::backbone::{Layout, NetShape, Network};
use super::dataset::{presence, FrontEnd, TrainingFrame};
use super::detection::{self, detection_losses, DetectionTargets, PixelRays};
use super::fg_net::FgNetConfig;
use super::losses::{binary_cross_entropy, cross_entropy, js_divergence, one_hot, weighted_one_hot};
use super::range_image::{RangeView, NONE};
use super::range_net::RangeNetConfig;
use super::shared_clicks::{ShareClicks, ShareFrom};
use super::sub_cloud::SubCloudSpec;
use crate::frame::{Box3, ClassTable, PointCloud};
use crate::rng::Rng;

/// One number per loss: its weight in [`TrainConfig::weights`] (0 switches it
/// off), its value in [`StepLosses`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LossTerms {
    /// L_Cls: BCE of the scene class-presence head against the classes clicked.
    pub cls: f32,
    /// L_Clus: CE of cluster logits on segments holding weak labels.
    pub clus: f32,
    /// L_Aug: JS between P_out on the frame and on its augmented copy, over common points.
    pub aug: f32,
    /// L_Rec: JS between P_out and P'_out.
    pub rec: f32,
    /// L_Att: CE of P_out on the weak labels (all truth with `full`).
    pub att: f32,
    /// L_WSL: CE of P'_out on the pseudo labels.
    pub wsl: f32,
    /// The detection head's VoteNet terms (`--task detect`): objectness, centre
    /// offsets, sizes and yaw against the pseudo boxes (truth boxes with `full`).
    pub det: f32,
    /// L_Dice (`--task detect`): the predicted object masks against the instance segments.
    pub dice: f32,
}

impl LossTerms {
    /// Every term `v`.
    pub const fn all(v: f32) -> Self {
        Self {
            cls: v,
            clus: v,
            aug: v,
            rec: v,
            att: v,
            wsl: v,
            det: v,
            dice: v,
        }
    }

    /// The terms by name, in CSV order.
    pub fn named(&self) -> [(&'static str, f32); 8] {
        [
            ("cls", self.cls),
            ("clus", self.clus),
            ("aug", self.aug),
            ("rec", self.rec),
            ("att", self.att),
            ("wsl", self.wsl),
            ("det", self.det),
            ("dice", self.dice),
        ]
    }
}

/// The augmented copy of each step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Augment {
    /// Mirror left-right (y → −y) with probability ½.
    pub flip: bool,
    /// Rotate about z by a uniform angle.
    pub rotate: bool,
    /// Scale by a factor within 1 ± this.
    pub scale: f32,
    /// Share of points dropped.
    pub drop: f32,
}

impl Default for Augment {
    fn default() -> Self {
        Self {
            flip: true,
            rotate: true,
            scale: 0.05,
            drop: 0.1,
        }
    }
}

/// What a run trains the network for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Task {
    /// Semantic segmentation: the six losses.
    #[default]
    Segment,
    /// Segmentation and the detection head: L_Det = L_Seg,2 + the head's terms + L_Dice.
    Detect,
}

/// Everything a training run reads besides its data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Passes over the frames.
    pub epochs: usize,
    /// Adam's learning rate at the start.
    pub lr: f64,
    /// Fractions of the run after which the rate is multiplied by `decay`.
    pub decay_at: Vec<f64>,
    /// The step decay factor.
    pub decay: f64,
    /// Seed of weights, frame order and augmentation.
    pub seed: u64,
    /// Grow the pseudo labels again every this many epochs (0: never).
    pub refresh_every: usize,
    /// The merge's semantic weight `a` reaches this at the end of the run.
    pub semantic_weight: f32,
    /// Self-labelling at each refresh: a segment holding no click takes the
    /// class the cluster head gives its clusters where their size-weighted mean
    /// probability reaches this (0: off, pseudo labels from clicks alone).
    pub self_label: f32,
    /// The losses' weights.
    pub weights: LossTerms,
    /// The augmented copy.
    pub augment: Augment,
    /// Train on every truth label (the fully supervised reference) instead of weak ones.
    pub full: bool,
    /// Network widths, finest level first.
    pub widths: Vec<usize>,
    /// Class balancing of the per-point cross-entropies: class c weighs
    /// (n_max / n_c)^this, n_c its count among the training targets (clicks and
    /// pseudo labels, or the truth with `full`); 0 = off, 0.5 = inverse square root.
    pub class_balance: f32,
    /// The image layout and input scaling (the sensor's field of view).
    pub view: RangeView,
    /// Pseudo labels from the merged segments (true), or from the expansion's
    /// clusters alone (false: the ablation without the merge).
    pub merge: bool,
    /// Segmentation alone, or with the detection head.
    pub task: Task,
    /// The backbone: `range` (the range-view U-Net) or `fgnet` (the point network).
    #[serde(default = "range_backbone")]
    pub backbone: String,
    /// The `fgnet` backbone's sub-cloud.
    #[serde(default)]
    pub points: SubCloudSpec,
    /// FG-Conv residual blocks per level of the `fgnet` backbone.
    #[serde(default = "one_block")]
    pub blocks: usize,
    /// Share each log's clicks of static classes among its training sweeps
    /// through their ego poses ([`super::shared_clicks`]): `off`, `clicks` or
    /// `pseudo` (how the shared ones are trained on); the clicks per sweep
    /// stay the log's.
    #[serde(default)]
    pub share_clicks: ShareClicks,
    /// Which sweeps give the shared clicks: `log` (the default: every sweep of
    /// the log, the ones `--stride` skips too) or `trained` (those trained on).
    /// Cards written before the setting existed shared between trained sweeps.
    #[serde(default)]
    pub share_from: ShareFrom,
}

fn one_block() -> usize {
    1
}

fn range_backbone() -> String {
    "range".into()
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 12,
            lr: 1e-3,
            decay_at: vec![0.6, 0.85],
            decay: 0.2,
            seed: 1,
            refresh_every: 3,
            semantic_weight: 0.5,
            self_label: 0.0,
            weights: LossTerms::all(1.0),
            augment: Augment::default(),
            full: false,
            widths: RangeNetConfig::small(1).widths,
            class_balance: 0.5,
            view: RangeView::HDL64,
            merge: true,
            task: Task::Segment,
            backbone: range_backbone(),
            points: SubCloudSpec::default(),
            blocks: one_block(),
            share_clicks: ShareClicks::default(),
            share_from: ShareFrom::default(),
        }
    }
}

impl TrainConfig {
    /// The network this config trains for `classes` network classes.
    pub fn net(&self, classes: usize) -> crate::Result<NetShape> {
        match self.backbone.as_str() {
            "range" => Ok(NetShape::Range(RangeNetConfig {
                widths: self.widths.clone(),
                detection: self.task == Task::Detect,
                ..RangeNetConfig::small(classes)
            })),
            "fgnet" if self.task == Task::Detect => Err(crate::Error::msg(
                "the detection head is built for the range backbone only: --task detect needs --backbone range",
            )),
            "fgnet" => Ok(NetShape::Points(FgNetConfig {
                widths: self.widths.clone(),
                blocks: self.blocks,
                ..FgNetConfig::small(classes, self.points)
            })),
            other => Err(crate::Error::msg(format!(
                "unknown backbone '{other}' (range or fgnet)"
            ))),
        }
    }

    /// The learning rate at `fraction` of the run.
    pub fn lr_at(&self, fraction: f64) -> f64 {
        let decays = self.decay_at.iter().filter(|&&f| fraction >= f).count();
        self.lr * self.decay.powi(decays as i32)
    }
}

/// Loss values of one step (0 where switched off).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepLosses {
    /// Weighted sum.
    pub total: f32,
    /// Each loss.
    pub terms: LossTerms,
}

impl Default for StepLosses {
    fn default() -> Self {
        Self {
            total: 0.0,
            terms: LossTerms::all(0.0),
        }
    }
}

impl StepLosses {
    /// CSV header of [`StepLosses::csv`].
    pub const CSV_HEADER: &'static str = "total,cls,clus,aug,rec,att,wsl,det,dice";

    /// The values as one CSV row.
    pub fn csv(&self) -> String {
        let terms = self.terms.named().map(|(_, v)| format!("{v:.6}"));
        format!("{:.6},{}", self.total, terms.join(","))
    }
}

/// Where a loss's value goes in [`StepLosses`].
type LossSlot = fn(&mut StepLosses) -> &mut f32;

/// What the trainer reports as it goes.
pub trait TrainObserver {
    /// After every step.
    fn step(&mut self, _epoch: usize, _step: usize, _lr: f64, _losses: &StepLosses) {}
    /// After the pseudo labels were grown again (`a`: the semantic weight used),
    /// with their mean coverage and precision against the truth where the frames have it.
    fn refreshed(&mut self, _epoch: usize, _a: f32, _quality: Option<(f64, f64)>) {}
}

impl TrainObserver for () {}

/// A training run in progress: the network, its optimiser and the frames.
pub struct Trainer {
    /// The settings.
    pub config: TrainConfig,
    /// The network (on an autodiff device).
    pub net: Network,
    device: Device,
    inference: Device,
    classes: usize,
    /// Thing classes by class id.
    things: Vec<bool>,
    shape: NetShape,
    optimiser: burn::optim::ModuleOptimizer,
    rng: Rng,
    steps: usize,
    class_weight: Vec<f32>,
}

impl Trainer {
    /// A fresh network for `classes` on `device` (a plain device; autodiff
    /// is added here); an error for a backbone the config cannot build.
    pub fn new(config: TrainConfig, classes: &ClassTable, device: &Device) -> crate::Result<Self> {
        device.seed(config.seed);
        let train_device = device.clone().autodiff();
        let shape = config.net(classes.len() - 1)?;
        let net = shape.init(&train_device);
        Ok(Self {
            rng: Rng::new(config.seed, 0x7ea1),
            config,
            net,
            device: train_device,
            inference: device.clone(),
            classes: classes.len() - 1,
            things: (0..classes.len()).map(|c| classes.is_thing(c as u16)).collect(),
            shape,
            optimiser: AdamConfig::new().init(),
            steps: 0,
            class_weight: vec![1.0; classes.len() - 1],
        })
    }

    /// Weigh the classes by how often the training targets of `frames` hold
    /// them (see [`TrainConfig::class_balance`]); returns the weights.
    pub fn balance_classes(&mut self, frames: &[TrainingFrame]) -> &[f32] {
        let mut counts = vec![0u64; self.classes];
        for f in frames {
            let labels: Vec<u16> = if self.config.full {
                f.truth.clone().unwrap_or_default()
            } else {
                let mut l = f.pseudo_labels();
                l.extend(f.weak.iter().map(|w| w.class));
                l
            };
            for c in labels.into_iter().filter(|&c| c > 0 && (c as usize) <= self.classes) {
                counts[c as usize - 1] += 1;
            }
        }
        let most = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
        self.class_weight = counts
            .iter()
            .map(|&n| {
                if n == 0 {
                    0.0
                } else {
                    (most / n as f64).powf(self.config.class_balance as f64).min(100.0) as f32
                }
            })
            .collect();
        &self.class_weight
    }

    /// The network's shape.
    pub fn net_config(&self) -> NetShape {
        self.shape.clone()
    }

    /// Start from a trained model's weights (`weights`, a network of `shape`)
    /// instead of fresh ones; a run with `--task detect` adds a fresh detection
    /// head where the model has none.
    pub fn start_from(&mut self, shape: &NetShape, weights: &std::path::Path) -> crate::Result<()> {
        if shape.classes() != self.classes {
            return Err(crate::Error::msg(format!(
                "{}: a network of {} classes, this class table has {}",
                weights.display(),
                shape.classes(),
                self.classes
            )));
        }
        if shape.backbone() != self.shape.backbone() {
            return Err(crate::Error::msg(format!(
                "{}: a '{}' network, this run trains '{}'",
                weights.display(),
                shape.backbone(),
                self.shape.backbone()
            )));
        }
        let base = shape
            .init(&self.device)
            .load_weights(weights)
            .map_err(|e| crate::Error::msg(format!("{}: cannot load the weights: {e}", weights.display())))?;
        let detect = self.config.task == Task::Detect;
        (self.net, self.shape) = match (base, shape) {
            (Network::Range(net), NetShape::Range(range)) if detect => (
                Network::Range(net.with_detection_head(&self.device)),
                NetShape::Range(RangeNetConfig {
                    detection: true,
                    ..range.clone()
                }),
            ),
            (net, shape) => (net, shape.clone()),
        };
        Ok(())
    }

    /// Steps taken.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Train for the configured epochs over `frames`.
    pub fn run(&mut self, frames: &mut [TrainingFrame], front: &FrontEnd, observer: &mut impl TrainObserver) {
        let epochs = self.config.epochs;
        let total_steps = (epochs * frames.len()).max(1);
        self.balance_classes(frames);
        for epoch in 0..epochs {
            let mut order: Vec<usize> = (0..frames.len()).collect();
            for i in (1..order.len()).rev() {
                order.swap(i, self.rng.below(i + 1));
            }
            for (k, &f) in order.iter().enumerate() {
                let lr = self.config.lr_at(self.steps as f64 / total_steps as f64);
                let losses = self.step(&frames[f], lr);
                observer.step(epoch, epoch * frames.len() + k, lr, &losses);
            }
            let refresh = self.config.refresh_every;
            if !self.config.full && refresh > 0 && (epoch + 1) % refresh == 0 && epoch + 1 < epochs {
                let a = self.config.semantic_weight * (epoch + 1) as f32 / epochs as f32;
                for frame in frames.iter_mut() {
                    let distributions = self.cluster_distributions(frame);
                    frame.regrow(front, &distributions, a, self.config.self_label);
                }
                observer.refreshed(epoch, a, pseudo_quality(frames));
            }
        }
    }

    /// One optimiser step on `frame` and its augmented copy.
    pub fn step(&mut self, frame: &TrainingFrame, lr: f64) -> StepLosses {
        let net = self.net.clone();
        let (total, mut losses) = self.losses(&net, frame);
        let Some(total) = total else {
            return losses;
        };
        losses.total = total.clone().into_scalar::<f32>();
        let grads = GradientsParams::from_grads(total.backward(), &net);
        self.net = self.optimiser.step(lr, net, grads);
        self.steps += 1;
        losses
    }

    /// The weighted loss of `net` on `frame` and a fresh augmented copy (for tests and probes).
    pub fn loss_of(&mut self, net: &Network, frame: &TrainingFrame) -> Tensor<1> {
        let (total, _) = self.losses(net, frame);
        total.unwrap_or_else(|| Tensor::zeros([1], &self.device))
    }

    /// Every switched-on loss of `net` on `frame` and its augmented copy: the
    /// weighted sum (`None` when none applies) and each value.
    fn losses(&mut self, net: &Network, frame: &TrainingFrame) -> (Option<Tensor<1>>, StepLosses) {
        let w = self.config.weights;
        let c = self.classes;
        let plane = frame.layout.units();
        let copy = augmented(frame, self.config.augment, &mut self.rng);
        let copy_layout = frame.layout.same_for(&copy.points, copy.sensor_origin);
        let copy_features = copy_layout.features(&copy.points, Some(&copy.normals), Some(&copy.curvature));
        let reconstruct = w.rec > 0.0 || w.wsl > 0.0;
        let (out, copy_out) = net.forward_pair(
            &frame.layout.input(frame.features.clone(), &self.device),
            &copy_layout.input(copy_features, &self.device),
            reconstruct,
        );
        let p_out = out.logits.clone();
        let mut terms: Vec<(f32, Tensor<1>, LossSlot)> = Vec::new();

        // L_Att: the clicks (or, fully supervised, every truth label) on P_out.
        let supervised: Vec<Option<usize>> = if self.config.full {
            let truth = frame.truth.as_deref().unwrap_or(&[]);
            target_per_unit(&frame.layout, truth)
        } else {
            let mut t = vec![None; plane];
            for (p, class) in frame.weak_units() {
                t[p] = (class > 0).then(|| class as usize - 1);
            }
            t
        };
        if w.att > 0.0 {
            let target = weighted_one_hot(&self.class_weight, &supervised, &self.device);
            terms.push((w.att, cross_entropy(p_out.clone(), target), |l| &mut l.terms.att));
        }
        let occupied: Vec<f32> = frame
            .layout
            .winner()
            .iter()
            .map(|&v| f32::from(u8::from(v != NONE)))
            .collect();
        if let Some(rec) = out.reconstructed {
            if w.wsl > 0.0 && !self.config.full {
                let pseudo = target_per_unit(&frame.layout, &frame.pseudo_labels());
                let target = weighted_one_hot(&self.class_weight, &pseudo, &self.device);
                terms.push((w.wsl, cross_entropy(rec.clone(), target), |l| &mut l.terms.wsl));
            }
            if w.rec > 0.0 {
                let weight = Tensor::from_data(TensorData::new(occupied.clone(), [plane]), &self.device);
                terms.push((w.rec, js_divergence(p_out.clone(), rec, weight), |l| &mut l.terms.rec));
            }
        }
        if w.aug > 0.0 {
            let (here, there) = common_units(&frame.layout, &copy_layout, &copy.source);
            if !here.is_empty() {
                let m = here.len();
                let index = |v: Vec<i64>| Tensor::from_data(TensorData::new(v, [m]), &self.device);
                let a = p_out.clone().select(1, index(here));
                let b = copy_out.logits.select(1, index(there));
                let ones = Tensor::ones([m], &self.device);
                terms.push((w.aug, js_divergence(a, b, ones), |l| &mut l.terms.aug));
            }
        }
        if w.cls > 0.0 {
            let present = if self.config.full {
                presence(frame.truth.iter().flatten().copied(), c)
            } else {
                presence(frame.weak.iter().map(|l| l.class), c)
            };
            let mut both = present.clone();
            both.extend_from_slice(&present);
            let target = Tensor::from_data(TensorData::new(both, [2, c]), &self.device);
            let presence = Tensor::cat(vec![out.presence.clone(), copy_out.presence], 0);
            terms.push((w.cls, binary_cross_entropy(presence, target), |l| &mut l.terms.cls));
        }
        if w.clus > 0.0 && !self.config.full {
            if let Some((averaging, labels)) = labelled_segment_means(frame) {
                let l = labels.len();
                let averaging = Tensor::from_data(TensorData::new(averaging, [plane, l]), &self.device);
                let means = out.embedding.clone().matmul(averaging).swap_dims(0, 1); // [l, e]
                let cluster_logits = net.cluster_logits(means).swap_dims(0, 1); // [c, l]
                let target = one_hot(c, &labels.iter().map(|&k| Some(k)).collect::<Vec<_>>(), &self.device);
                terms.push((w.clus, cross_entropy(cluster_logits, target), |l| &mut l.terms.clus));
            }
        }

        if let (Some(detection), Some(image), Task::Detect) = (out.detection, frame.layout.image(), self.config.task) {
            // Borrow the truth; only the pseudo labels have to be derived.
            let pseudo;
            let (objects, labels): (_, &[u16]) = if self.config.full {
                (frame.truth_objects.as_ref(), frame.truth.as_deref().unwrap_or(&[]))
            } else {
                pseudo = frame.pseudo_labels();
                (frame.pseudo_objects.as_ref(), &pseudo)
            };
            if let Some(objects) = objects.filter(|_| w.det > 0.0 || w.dice > 0.0) {
                let rays = PixelRays::of(image, &frame.points);
                let things = &self.things;
                let background = |i: usize| {
                    labels
                        .get(i)
                        .is_some_and(|&l| l > 0 && !things.get(l as usize).copied().unwrap_or(false))
                };
                let targets = DetectionTargets::new(image, &rays, &objects.instance, &objects.boxes, background);
                let head = detection.reshape([detection::CHANNELS, plane]);
                let (det, dice) = detection_losses(head, &targets, &rays, &self.device);
                if w.det > 0.0 {
                    terms.push((w.det, det, |l| &mut l.terms.det));
                }
                if let Some(dice) = dice.filter(|_| w.dice > 0.0) {
                    terms.push((w.dice, dice, |l| &mut l.terms.dice));
                }
            }
        }

        let mut losses = StepLosses::default();
        let mut total: Option<Tensor<1>> = None;
        for (weight, value, slot) in terms {
            *slot(&mut losses) = value.clone().into_scalar::<f32>();
            let weighted = value * weight;
            total = Some(match total {
                Some(t) => t + weighted,
                None => weighted,
            });
        }
        (total, losses)
    }

    /// Class distribution of each expansion cluster of `frame` from the
    /// current cluster head ([`cluster_distributions`]).
    pub fn cluster_distributions(&self, frame: &TrainingFrame) -> Vec<Vec<f32>> {
        cluster_distributions(&self.net.valid(), &self.inference, frame)
    }
}

/// Class distribution of each expansion cluster of `frame` from the cluster
/// head on the cluster's mean embedding (uniform for clusters no unit shows):
/// what M_seg reads when the merge grows the segments again.
pub fn cluster_distributions(net: &Network, device: &Device, frame: &TrainingFrame) -> Vec<Vec<f32>> {
    let plane = frame.layout.units();
    let embedding = net
        .forward(&frame.layout.input(frame.features.clone(), device), false)
        .embedding;
    let e = embedding.dims()[0];
    let values: Vec<f32> = embedding.into_data().try_into_vec::<f32>().expect("float embeddings");
    let clusters = frame.merge.stats.len();
    let mut sums = vec![0f32; clusters * e];
    let mut counts = vec![0u32; clusters];
    for (p, &w) in frame.layout.winner().iter().enumerate() {
        if w == NONE {
            continue;
        }
        let k = frame.cluster[w as usize] as usize - 1;
        counts[k] += 1;
        for ch in 0..e {
            sums[k * e + ch] += values[ch * plane + p];
        }
    }
    for (k, &n) in counts.iter().enumerate() {
        for ch in 0..e {
            sums[k * e + ch] /= n.max(1) as f32;
        }
    }
    let means = Tensor::from_data(TensorData::new(sums, [clusters, e]), device);
    let probabilities = activation::softmax(net.cluster_logits(means), 1);
    let p: Vec<f32> = probabilities
        .into_data()
        .try_into_vec::<f32>()
        .expect("float probabilities");
    let c = p.len() / clusters.max(1);
    (0..clusters)
        .map(|k| {
            if counts[k] == 0 {
                vec![1.0 / c as f32; c]
            } else {
                p[k * c..(k + 1) * c].to_vec()
            }
        })
        .collect()
}

/// Mean pseudo-label coverage and precision over the frames with truth (the
/// truth is only measured against, never trained on).
pub fn pseudo_quality(frames: &[TrainingFrame]) -> Option<(f64, f64)> {
    let measured: Vec<(f64, f64)> = frames
        .iter()
        .filter_map(|f| Some(crate::eval::pseudo_label_quality(&f.pseudo_labels(), f.truth.as_ref()?)))
        .collect();
    let n = measured.len() as f64;
    (n > 0.0).then(|| {
        let (c, p) = measured.iter().fold((0.0, 0.0), |a, m| (a.0 + m.0, a.1 + m.1));
        (c / n, p / n)
    })
}

/// How the pseudo boxes compare with the truth's boxes, over the frames that
/// have both (measured only, never trained on).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PseudoBoxQuality {
    /// Pseudo boxes.
    pub pseudo: usize,
    /// Truth boxes.
    pub truth: usize,
    /// Pseudo boxes on a truth box of their class at bird's-eye IoU ≥ 0.5.
    pub matched: usize,
    /// Truth boxes some pseudo box of their class overlaps at IoU ≥ 0.5.
    pub found: usize,
}

/// [`PseudoBoxQuality`] of `frames`; `None` when no frame has both boxes.
pub fn pseudo_box_quality(frames: &[TrainingFrame]) -> Option<PseudoBoxQuality> {
    let matches = |a: &Box3, b: &Box3| a.class == b.class && crate::detect::bev_iou(a, b) >= 0.5;
    let mut q = PseudoBoxQuality {
        pseudo: 0,
        truth: 0,
        matched: 0,
        found: 0,
    };
    let mut any = false;
    for f in frames {
        let (Some(pseudo), Some(truth)) = (&f.pseudo_objects, &f.truth_objects) else {
            continue;
        };
        any = true;
        q.pseudo += pseudo.boxes.len();
        q.truth += truth.boxes.len();
        q.matched += pseudo
            .boxes
            .iter()
            .filter(|p| truth.boxes.iter().any(|t| matches(p, t)))
            .count();
        q.found += truth
            .boxes
            .iter()
            .filter(|t| pseudo.boxes.iter().any(|p| matches(p, t)))
            .count();
    }
    any.then_some(q)
}

/// Network class of each unit from per-point labels (`None` for 0 and empty pixels).
fn target_per_unit(layout: &Layout, labels: &[u16]) -> Vec<Option<usize>> {
    layout
        .winner()
        .iter()
        .map(|&w| {
            let l = *labels.get(w as usize)?;
            (l > 0).then(|| l as usize - 1)
        })
        .collect()
}

/// The augmented copy of a frame and, per copied point, the original point it came from.
struct Copy {
    points: PointCloud,
    normals: Vec<[f32; 3]>,
    curvature: Vec<f32>,
    source: Vec<u32>,
    /// The sensor, moved with the points.
    sensor_origin: [f32; 3],
}

/// Flip, rotate, scale and drop points of `frame` as `augment` says.
fn augmented(frame: &TrainingFrame, augment: Augment, rng: &mut Rng) -> Copy {
    let flip = augment.flip && rng.chance(0.5);
    let angle = if augment.rotate {
        rng.range(0.0, std::f32::consts::TAU)
    } else {
        0.0
    };
    let scale = 1.0 + rng.range(-augment.scale, augment.scale);
    let rotation = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), angle);
    let mirror = nalgebra::Vector3::new(1.0, if flip { -1.0 } else { 1.0 }, 1.0);
    let p = &frame.points;
    let mut out = Copy {
        points: PointCloud::with_capacity(p.len()),
        normals: Vec::with_capacity(p.len()),
        curvature: Vec::with_capacity(p.len()),
        source: Vec::with_capacity(p.len()),
        sensor_origin: {
            let o = rotation * nalgebra::Vector3::from(frame.layout.origin()).component_mul(&mirror) * scale;
            [o.x, o.y, o.z]
        },
    };
    let mut ring = p.ring.as_ref().map(|_| Vec::with_capacity(p.len()));
    for i in 0..p.len() {
        if augment.drop > 0.0 && rng.chance(augment.drop) {
            continue;
        }
        let v = rotation * nalgebra::Vector3::from(p.position(i)).component_mul(&mirror) * scale;
        let n = rotation * nalgebra::Vector3::from(frame.normals[i]).component_mul(&mirror);
        out.points.push(v.x, v.y, v.z, p.intensity[i]);
        out.normals.push([n.x, n.y, n.z]);
        out.curvature.push(frame.curvature[i]);
        out.source.push(i as u32);
        if let (Some(r), Some(src)) = (ring.as_mut(), p.ring.as_ref()) {
            r.push(src[i]);
        }
    }
    out.points.ring = ring;
    out
}

/// Units of the frame and of its copy that show the same point (see
/// [`Layout::unit_showing`]): `(frame units, copy units)`.
fn common_units(layout: &Layout, copy: &Layout, source: &[u32]) -> (Vec<i64>, Vec<i64>) {
    let mut here = Vec::new();
    let mut there = Vec::new();
    for (q, &w) in copy.winner().iter().enumerate() {
        if w == NONE {
            continue;
        }
        if let Some(p) = layout.unit_showing(source[w as usize] as usize) {
            here.push(p as i64);
            there.push(q as i64);
        }
    }
    (here, there)
}

/// For the segments holding weak labels (clicks: L_Clus is supervised by true
/// labels only, never by self-labelled segments): a `[units, segments]`
/// averaging matrix (column j is 1/n on the n units of segment j) and the
/// segments' network classes. `None` when no segment holds a label.
fn labelled_segment_means(frame: &TrainingFrame) -> Option<(Vec<f32>, Vec<usize>)> {
    let labels = &frame.segmentation.labels;
    let mut clicked = vec![false; labels.len()];
    for w in &frame.weak {
        if let Some(&c) = frame.cluster.get(w.point as usize) {
            clicked[frame.segmentation.of_cluster[c as usize - 1] as usize - 1] = true;
        }
    }
    let mut column = vec![usize::MAX; labels.len()];
    let mut classes = Vec::new();
    for (s, &l) in labels.iter().enumerate() {
        if l > 0 && clicked[s] {
            column[s] = classes.len();
            classes.push(l as usize - 1);
        }
    }
    if classes.is_empty() {
        return None;
    }
    let plane = frame.layout.units();
    let l = classes.len();
    let mut averaging = vec![0f32; plane * l];
    let mut counts = vec![0u32; l];
    let mut member = vec![usize::MAX; plane];
    for (p, &w) in frame.layout.winner().iter().enumerate() {
        if w == NONE {
            continue;
        }
        let c = frame.cluster[w as usize] as usize - 1;
        let s = frame.segmentation.of_cluster[c] as usize - 1;
        if column[s] != usize::MAX {
            member[p] = column[s];
            counts[column[s]] += 1;
        }
    }
    for (p, &j) in member.iter().enumerate() {
        if j != usize::MAX {
            averaging[p * l + j] = 1.0 / counts[j] as f32;
        }
    }
    Some((averaging, classes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{Frame, GroundTruth, WeakLabel};
    use burn::module::{ModuleVisitor, Param};
    use burn::tensor::Gradients;

    const ROAD: u16 = 9;
    const CAR: u16 = 1;

    /// The backend's seed is global: tests that seed and train take turns.
    static ONE_TRAINER: std::sync::Mutex<()> = std::sync::Mutex::new(());

    /// A road grid with a car-like wall on it: 441 + 63 points, 4 clicks, full truth.
    fn tiny_frame() -> TrainingFrame {
        tiny_frame_for(&tiny_front(&tiny_config()))
    }

    /// The tiny frame, its pseudo labels boxed for the detection head.
    fn tiny_detect_frame() -> TrainingFrame {
        tiny_frame_for(&tiny_front(&tiny_detect_config()))
    }

    /// The tiny frame as the `fgnet` backbone's sub-cloud.
    fn tiny_points_frame() -> TrainingFrame {
        tiny_frame_for(&tiny_front(&tiny_points_config()))
    }

    fn tiny_frame_for(front: &FrontEnd) -> TrainingFrame {
        let mut points = PointCloud::with_capacity(512);
        let mut truth = Vec::new();
        for i in 0..21 {
            for j in 0..21 {
                points.push(2.0 + 0.5 * i as f32, -5.0 + 0.5 * j as f32, -1.7, 0.3);
                truth.push(ROAD);
            }
        }
        for i in 0..9 {
            for j in 0..7 {
                points.push(6.0, -1.0 + 0.25 * i as f32, -1.45 + 0.2 * j as f32, 0.8);
                truth.push(CAR);
            }
        }
        let mut frame = Frame::new(0, 0, "base_link", points);
        frame.weak_labels = [(3, ROAD), (400, ROAD), (445, CAR), (490, CAR)]
            .map(|(point, class)| WeakLabel { point, class })
            .to_vec();
        frame.truth = Some(GroundTruth {
            semantic: Some(truth),
            ..Default::default()
        });
        TrainingFrame::prepare(frame, front, "tiny".into()).unwrap()
    }

    /// An 8 × 32 image, the network of `config`, boxes for `--task detect`.
    fn tiny_front(config: &TrainConfig) -> FrontEnd {
        FrontEnd {
            view: RangeView {
                rows: 8,
                cols: 32,
                fov_up_deg: 0.0,
                fov_down_deg: -40.0,
                ..RangeView::HDL64
            },
            net: config.net(classes().len() - 1).unwrap(),
            detect: (config.task == Task::Detect).then(crate::detect::DetectConfig::default),
            ..FrontEnd::default()
        }
    }

    fn tiny_config() -> TrainConfig {
        TrainConfig {
            widths: vec![4, 8],
            epochs: 1,
            ..TrainConfig::default()
        }
    }

    /// The `fgnet` backbone, two levels of 8 and 16 channels.
    fn tiny_points_config() -> TrainConfig {
        TrainConfig {
            backbone: "fgnet".into(),
            widths: vec![8, 16],
            ..tiny_config()
        }
    }

    fn classes() -> ClassTable {
        ClassTable::default()
    }

    /// Parameters with and without a non-zero gradient, by module path.
    struct GradientCheck<'a> {
        grads: &'a Gradients,
        path: Vec<String>,
        missing: Vec<String>,
        seen: usize,
    }

    impl ModuleVisitor for GradientCheck<'_> {
        fn enter_module(&mut self, name: &str, _: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _: &str, _: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            self.seen += 1;
            let reached = param
                .val()
                .grad(self.grads)
                .is_some_and(|g| g.abs().sum().into_scalar::<f32>() > 0.0);
            if !reached {
                self.missing.push(self.path.join("."));
            }
        }
    }

    #[test]
    fn every_point_lands_in_a_unit_and_the_clicks_in_units_of_either_backbone() {
        for frame in [tiny_frame(), tiny_points_frame()] {
            assert!(frame.layout.unit_of_point().iter().all(|&p| p != NONE));
            assert_eq!(frame.weak_units().len(), 4);
            assert!(frame.pseudo_labels().iter().filter(|&&l| l > 0).count() >= 4);
        }
        // The road's 0.5 m grid keeps all its 441 points in 0.25 m voxels; the wall's 63 points
        // (0.25 × 0.2 m apart) share theirs.
        let frame = tiny_points_frame();
        assert!((441..504).contains(&frame.layout.units()), "{}", frame.layout.units());
        assert_eq!(
            frame.features.len(),
            frame.layout.units() * super::super::range_image::INPUT_CHANNELS
        );
    }

    #[test]
    fn the_point_backbone_refuses_the_detection_head() {
        let config = TrainConfig {
            task: Task::Detect,
            ..tiny_points_config()
        };
        let e = Trainer::new(config, &classes(), &Device::flex())
            .err()
            .expect("refused");
        assert!(e.to_string().contains("--backbone range"), "{e}");
    }

    fn tiny_detect_config() -> TrainConfig {
        TrainConfig {
            task: Task::Detect,
            ..tiny_config()
        }
    }

    #[test]
    fn the_pseudo_boxes_hold_the_clicked_car() {
        let frame = tiny_detect_frame();
        let objects = frame.pseudo_objects.as_ref().expect("boxed");
        assert_eq!(objects.boxes.len(), 1, "{:?}", objects.boxes);
        let b = objects.boxes[0];
        assert_eq!(b.class, CAR);
        // The wall stands at x = 6 across y ∈ [−1, 1], seen only from the sensor's
        // side: the box keeps that face and grows to a car's length behind it.
        assert!(b.yaw.abs() < 0.05 && (b.size[0] - 4.2).abs() < 0.01, "{b:?}");
        assert!(
            (b.center[0] - b.size[0] / 2.0 - 6.0).abs() < 0.05 && b.center[1].abs() < 0.1,
            "{b:?}"
        );
        let members = objects.instance.iter().filter(|&&i| i == b.instance).count();
        assert!(members >= 50, "{members} of the wall's 63 points");
        assert!(tiny_frame().pseudo_objects.is_none());
    }

    #[test]
    fn pseudo_boxes_are_scored_against_the_truth_boxes_of_their_class() {
        use super::super::dataset::Objects;
        let mut frame = tiny_detect_frame();
        let pseudo = frame.pseudo_objects.as_ref().expect("boxed").boxes[0];
        let far = Box3 {
            center: [30.0, 0.0, -1.0],
            ..pseudo
        };
        let mut other_class = pseudo;
        other_class.class = CAR + 1;
        let mut score = |truth: Vec<Box3>| {
            frame.truth_objects = Some(Objects {
                instance: Vec::new(),
                boxes: truth,
            });
            let q = pseudo_box_quality(std::slice::from_ref(&frame)).expect("both kinds of box");
            (q.matched, q.pseudo, q.found, q.truth)
        };
        assert_eq!(score(vec![pseudo, far]), (1, 1, 1, 2));
        assert_eq!(score(vec![other_class]), (0, 1, 0, 1));
        assert!(pseudo_box_quality(&[tiny_frame()]).is_none());
    }

    #[test]
    fn gradients_reach_every_head_and_layer() {
        let _one = ONE_TRAINER.lock().unwrap_or_else(|e| e.into_inner());
        let device = Device::flex();
        // The range net with its detection head (all eight losses); the point net (the six).
        for (config, frame, losses_on) in [
            (tiny_detect_config(), tiny_detect_frame(), 8),
            (tiny_points_config(), tiny_points_frame(), 6),
        ] {
            let backbone = config.backbone.clone();
            let mut trainer = Trainer::new(config, &classes(), &device).unwrap();
            // Build the same loss as a step, but keep the gradients to look at them.
            let before = trainer.net.clone();
            let losses = trainer.step(&frame, 1e-3);
            let on = losses.terms.named().iter().filter(|(_, v)| *v > 0.0).count();
            assert_eq!(on, losses_on, "{backbone}: {losses:?}");
            let total = trainer.loss_of(&before, &frame);
            let grads = total.backward();
            let mut check = GradientCheck {
                grads: &grads,
                path: Vec::new(),
                missing: Vec::new(),
                seen: 0,
            };
            before.visit(&mut check);
            assert!(check.seen > 20, "{backbone}: {} parameters", check.seen);
            assert!(
                check.missing.is_empty(),
                "{backbone}: no gradient reaches {:?}",
                check.missing
            );
        }
    }

    #[test]
    fn a_few_steps_on_a_tiny_scene_reduce_the_loss() {
        let _one = ONE_TRAINER.lock().unwrap_or_else(|e| e.into_inner());
        for (config, frame) in [
            (tiny_config(), tiny_frame()),
            (tiny_points_config(), tiny_points_frame()),
        ] {
            let backbone = config.backbone.clone();
            let mut trainer = Trainer::new(config, &classes(), &Device::flex()).unwrap();
            let totals: Vec<f32> = (0..40).map(|_| trainer.step(&frame, 1e-2).total).collect();
            let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
            let (first, last) = (mean(&totals[..5]), mean(&totals[35..]));
            assert!(last < 0.7 * first, "{backbone}: loss {first} → {last}: {totals:?}");
        }
    }

    #[test]
    fn a_few_steps_on_a_tiny_scene_reduce_the_detection_losses() {
        let _one = ONE_TRAINER.lock().unwrap_or_else(|e| e.into_inner());
        let frame = tiny_detect_frame();
        let mut trainer = Trainer::new(tiny_detect_config(), &classes(), &Device::flex()).unwrap();
        let head: Vec<f32> = (0..40)
            .map(|_| {
                let l = trainer.step(&frame, 1e-2);
                l.terms.det + l.terms.dice
            })
            .collect();
        let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
        let (first, last) = (mean(&head[..5]), mean(&head[35..]));
        assert!(last < 0.7 * first, "det + dice {first} → {last}: {head:?}");
    }

    #[test]
    fn a_segmentation_model_starts_a_detection_run() {
        let _one = ONE_TRAINER.lock().unwrap_or_else(|e| e.into_inner());
        use crate::learn::model::{ModelCard, SegmentModel};
        let frame = tiny_detect_frame();
        let mut seg = Trainer::new(tiny_config(), &classes(), &Device::flex()).unwrap();
        seg.step(&frame, 1e-2);
        let dir = tempfile::tempdir().unwrap();
        let card = ModelCard::new(
            seg.net_config(),
            tiny_front(&tiny_config()).view,
            &classes(),
            serde_json::json!({}),
            vec![],
        );
        SegmentModel {
            card: card.clone(),
            net: seg.net.valid(),
            device: Device::flex(),
            packed: None,
        }
        .save(dir.path())
        .unwrap();
        let mut det = Trainer::new(tiny_detect_config(), &classes(), &Device::flex()).unwrap();
        det.start_from(&card.net, &crate::learn::model::weights_path(dir.path()))
            .unwrap();
        assert!(det.net_config().detection() && !card.net.detection());
        // The segmentation weights carried over: the same cluster head output as the source run.
        assert_eq!(det.cluster_distributions(&frame), seg.cluster_distributions(&frame));
        let l = det.step(&frame, 1e-3);
        assert!(l.terms.det > 0.0 && l.terms.dice > 0.0, "{l:?}");
    }

    #[test]
    fn training_is_reproducible_for_a_seed() {
        let _one = ONE_TRAINER.lock().unwrap_or_else(|e| e.into_inner());
        for (config, frame) in [
            (tiny_config(), tiny_frame()),
            (tiny_points_config(), tiny_points_frame()),
        ] {
            let run = |seed| {
                let config = TrainConfig { seed, ..config.clone() };
                let mut trainer = Trainer::new(config, &classes(), &Device::flex()).unwrap();
                let losses: Vec<f32> = (0..3).map(|_| trainer.step(&frame, 1e-3).total).collect();
                let probe = trainer.cluster_distributions(&frame);
                (losses, probe)
            };
            let (a, b, c) = (run(7), run(7), run(8));
            assert_eq!(a, b, "{}", config.backbone);
            assert_ne!(a.0, c.0, "{}", config.backbone);
        }
    }

    /// Three steps of `config` on `frame`; the network as a model, and that model saved to `dir`
    /// and loaded again (with the same card).
    fn trained_saved_loaded(
        config: TrainConfig,
        frame: &TrainingFrame,
        dir: &std::path::Path,
    ) -> (crate::learn::SegmentModel, crate::learn::SegmentModel) {
        use crate::learn::model::{ModelCard, SegmentModel};
        let mut trainer = Trainer::new(config.clone(), &classes(), &Device::flex()).unwrap();
        for _ in 0..3 {
            trainer.step(frame, 1e-2);
        }
        let table = classes();
        let model = SegmentModel {
            card: ModelCard::new(
                trainer.net_config(),
                tiny_front(&config).view,
                &table,
                serde_json::to_value(&trainer.config).unwrap(),
                vec!["tiny".into()],
            ),
            net: trainer.net.valid(),
            device: Device::flex(),
            packed: None,
        };
        model.save(dir).unwrap();
        let loaded = SegmentModel::load(dir, &Device::flex(), &table).unwrap();
        assert_eq!(loaded.card, model.card);
        (model, loaded)
    }

    /// What `model` predicts for every point of `frame`, asked for the thing classes.
    fn predicted(model: &crate::learn::SegmentModel, frame: &TrainingFrame) -> crate::learn::Prediction {
        model.predict(
            &frame.points,
            frame.layout.origin(),
            Some(&frame.normals),
            Some(&frame.curvature),
            &classes().things(),
        )
    }

    #[test]
    fn a_point_checkpoint_saves_and_loads_to_identical_labels_of_every_point() {
        let _one = ONE_TRAINER.lock().unwrap_or_else(|e| e.into_inner());
        let frame = tiny_points_frame();
        let dir = tempfile::tempdir().unwrap();
        let (model, loaded) = trained_saved_loaded(tiny_points_config(), &frame, dir.path());
        assert_eq!(loaded.card.backbone, "fgnet");
        // The direct path is the range net's; a point model stays in burn.
        let loaded = loaded.with_direct_inference();
        assert!(loaded.packed.is_none());
        let (a, b) = (predicted(&model, &frame), predicted(&loaded, &frame));
        assert_eq!(a, b);
        assert!(a.semantic.iter().all(|&c| c > 0));
        assert_eq!(a.semantic.len(), frame.points.len());
        assert!(a.votes.is_none());
        // Each point carries its nearest sub-cloud point's label: the wall's points that share
        // a voxel share a label.
        let Layout::Points(sub) = &frame.layout else {
            panic!("a sub-cloud")
        };
        for (i, &u) in sub.unit_of_point.iter().enumerate() {
            let w = sub.winner[u as usize] as usize;
            assert_eq!(a.semantic[i], a.semantic[w], "point {i} and its unit's point {w}");
        }
    }

    #[test]
    fn a_checkpoint_saves_and_loads_to_identical_outputs() {
        let _one = ONE_TRAINER.lock().unwrap_or_else(|e| e.into_inner());
        let frame = tiny_detect_frame();
        let dir = tempfile::tempdir().unwrap();
        let (model, loaded) = trained_saved_loaded(tiny_detect_config(), &frame, dir.path());
        let (a, b) = (predicted(&model, &frame), predicted(&loaded, &frame));
        assert_eq!(a, b);
        // Every point is labelled with a real class, and has the head's vote.
        assert!(a.semantic.iter().all(|&c| c > 0));
        assert_eq!(a.votes.as_ref().map(Vec::len), Some(frame.points.len()));
        // Another class table is refused by name.
        let other = ClassTable::new([("tree", [0, 200, 0], false)]);
        let e = crate::learn::SegmentModel::load(dir.path(), &Device::flex(), &other)
            .unwrap_err()
            .to_string();
        assert!(e.contains("another class table"), "{e}");
    }
}
