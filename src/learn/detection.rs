//! The detection head (paper §III-C, DESIGN §6): what each channel of its
//! per-pixel output means, the targets a frame's boxes give the pixels, the
//! head's losses, and the decoding of its output into per-point votes.
//!
//! A pixel regresses the box of the object its point lies on: the centre as
//! offsets along and across the pixel's own ray and up (LaserNet-style: how
//! far behind the visible face the centre lies does not depend on the
//! azimuth), the size as logarithms, and the yaw in the sensor's frame as one
//! of [`YAW_BINS`] bins over π plus a residual (a box turned by π is the same
//! box). The yaw is not taken relative to the ray: that target turns with the
//! pixel's column, which a range-image network, the same convolution at every
//! column, could not follow (trained so, its bins stayed at chance), while the
//! sensor-frame yaw follows the sensor-frame normals the network sees. Losses (L_Det beyond L_Seg,2): the
//! VoteNet terms (objectness BCE; Huber on the centre offsets, log sizes and
//! yaw residual; CE on the yaw bin) and L_Dice, the soft Dice overlap between
//! each object's pixels and the predicted mask of pixels that are object and
//! vote for its centre.

use burn::tensor::{activation, Device, Tensor, TensorData};
use rayon::prelude::*;

use super::losses::{cross_entropy, one_hot};
use super::range_image::{RangeImage, NONE};
use crate::frame::{Box3, ObjectVote, PointCloud};

/// Yaw bins over [0, π).
pub const YAW_BINS: usize = 12;
/// Output channels of the head: objectness, 3 centre offsets, 3 log sizes, the
/// yaw bins' logits and their residuals.
pub const CHANNELS: usize = 7 + 2 * YAW_BINS;
const OFFSET: usize = 1;
const SIZE: usize = 4;
const BIN: usize = 7;
const RESIDUAL: usize = 7 + YAW_BINS;
const BIN_WIDTH: f32 = std::f32::consts::PI / YAW_BINS as f32;
/// Smallest spread of an object's predicted mask around its centre, metres.
const MIN_SPREAD: f32 = 0.2;

/// One box as a pixel's regression target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Encoded {
    /// Centre minus the point: along the ray, across it (to the left), up; metres.
    pub offset: [f32; 3],
    /// Natural logarithms of length (≥ width), width and height.
    pub log_size: [f32; 3],
    /// Bin of the yaw (sensor frame, modulo π).
    pub bin: usize,
    /// Where in its bin, in bin widths from the bin's middle, in [−0.5, 0.5).
    pub residual: f32,
}

/// The box `b` as seen from `point` on a ray of `azimuth` (radians).
pub fn encode(b: &Box3, point: [f32; 3], azimuth: f32) -> Encoded {
    // One of the two equal descriptions: length along the yaw, the longer side.
    let (size, yaw) = if b.size[1] > b.size[0] {
        ([b.size[1], b.size[0], b.size[2]], b.yaw + std::f32::consts::FRAC_PI_2)
    } else {
        (b.size, b.yaw)
    };
    let (sin, cos) = azimuth.sin_cos();
    let d = [b.center[0] - point[0], b.center[1] - point[1]];
    let in_bins = yaw.rem_euclid(std::f32::consts::PI) / BIN_WIDTH;
    let bin = (in_bins.floor() as usize).min(YAW_BINS - 1);
    Encoded {
        offset: [
            cos * d[0] + sin * d[1],
            -sin * d[0] + cos * d[1],
            b.center[2] - point[2],
        ],
        log_size: size.map(|s| s.max(1e-3).ln()),
        bin,
        residual: (in_bins - bin as f32 - 0.5).clamp(-0.5, 0.5),
    }
}

/// The box `e` describes from `point` on a ray of `azimuth`: centre, size and yaw in [0, π).
pub fn decode(e: &Encoded, point: [f32; 3], azimuth: f32) -> ([f32; 3], [f32; 3], f32) {
    let (sin, cos) = azimuth.sin_cos();
    let [along, across, up] = e.offset;
    let center = [
        point[0] + cos * along - sin * across,
        point[1] + sin * along + cos * across,
        point[2] + up,
    ];
    let yaw = (e.bin as f32 + 0.5 + e.residual) * BIN_WIDTH;
    (center, e.log_size.map(f32::exp), yaw.rem_euclid(std::f32::consts::PI))
}

/// Each pixel's point and ray: what turns the head's output into centres.
#[derive(Debug, Clone, PartialEq)]
pub struct PixelRays {
    /// The winner point's x, y, z (0 on empty pixels).
    pub point: Vec<[f32; 3]>,
    /// Azimuth of the ray from the sensor to that point.
    pub azimuth: Vec<f32>,
}

impl PixelRays {
    /// The rays of `image`'s pixels through `points`.
    pub fn of(image: &RangeImage, points: &PointCloud) -> Self {
        let o = image.origin;
        let (point, azimuth) = image
            .winner
            .iter()
            .map(|&w| {
                if w == NONE {
                    return ([0.0; 3], 0.0);
                }
                let p = points.position(w as usize);
                (p, (p[1] - o[1]).atan2(p[0] - o[0]))
            })
            .unzip();
        Self { point, azimuth }
    }
}

/// What a frame's objects ask of each pixel of the head.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectionTargets {
    /// 1 on an object's pixels, 0 elsewhere.
    pub objectness: Vec<f32>,
    /// 1 where the objectness target is known: an object's pixels and
    /// background the labels tell (in weak training, unlabelled points and
    /// thing points without a box are not called background).
    pub known: Vec<f32>,
    /// Box index (into `boxes`) of each pixel, `usize::MAX` where none.
    pub object: Vec<usize>,
    /// Each object pixel's target.
    pub encoded: Vec<Option<Encoded>>,
    /// The boxes of the objects some pixel shows.
    pub boxes: Vec<Box3>,
}

impl DetectionTargets {
    /// Targets of `image` from per-point `instance` ids and the `boxes` naming
    /// them (`Box3::instance`); `background(i)` tells whether point `i`, on
    /// no boxed instance, is known not to be an object.
    pub fn new(
        image: &RangeImage,
        rays: &PixelRays,
        instance: &[u32],
        boxes: &[Box3],
        background: impl Fn(usize) -> bool,
    ) -> Self {
        let plane = image.winner.len();
        let by_instance: std::collections::HashMap<u32, usize> = boxes
            .iter()
            .enumerate()
            .filter(|(_, b)| b.instance != 0)
            .map(|(k, b)| (b.instance, k))
            .collect();
        let mut t = Self {
            objectness: vec![0.0; plane],
            known: vec![0.0; plane],
            object: vec![usize::MAX; plane],
            encoded: vec![None; plane],
            boxes: Vec::new(),
        };
        for (p, &w) in image.winner.iter().enumerate() {
            if w == NONE {
                continue;
            }
            let i = w as usize;
            match instance.get(i).and_then(|id| by_instance.get(id)) {
                Some(&k) => {
                    t.objectness[p] = 1.0;
                    t.known[p] = 1.0;
                    t.object[p] = k;
                    t.encoded[p] = Some(encode(&boxes[k], rays.point[p], rays.azimuth[p]));
                }
                None if background(i) => t.known[p] = 1.0,
                None => {}
            }
        }
        // Boxes no pixel shows (every point of theirs hidden behind another) ask nothing.
        let mut shown = vec![usize::MAX; boxes.len()];
        let mut kept = Vec::new();
        for k in t.object.iter_mut().filter(|k| **k != usize::MAX) {
            if shown[*k] == usize::MAX {
                shown[*k] = kept.len();
                kept.push(boxes[*k]);
            }
            *k = shown[*k];
        }
        t.boxes = kept;
        t
    }

    /// Object pixels.
    pub fn positives(&self) -> usize {
        self.encoded.iter().flatten().count()
    }
}

/// Huber (smooth L1, δ = 1) of `prediction − target`, elementwise.
fn huber<const D: usize>(prediction: Tensor<D>, target: Tensor<D>) -> Tensor<D> {
    let d = (prediction - target).abs();
    let m = d.clone().clamp_max(1.0);
    m.clone() * m.clone() * 0.5 + (d - m)
}

/// The head's losses on one image: `det` [CHANNELS, pixels] against `t`:
/// the VoteNet terms (objectness over the known pixels, regression over the
/// object pixels) and L_Dice (`None` when the frame has no object).
pub fn detection_losses(
    det: Tensor<2>,
    t: &DetectionTargets,
    rays: &PixelRays,
    device: &Device,
) -> (Tensor<1>, Option<Tensor<1>>) {
    let plane = t.objectness.len();
    let row = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [1, plane]), device);
    let known = row(t.known.clone());
    let logit = det.clone().narrow(0, 0, 1);
    let softplus = logit.clone().abs().neg().exp().log1p();
    let bce = logit.clone().clamp_min(0.0) - logit.clone() * row(t.objectness.clone()) + softplus;
    let mut loss = (bce * known.clone()).sum() / known.clone().sum().clamp_min(1.0);

    let positives = t.positives();
    if positives == 0 {
        return (loss, None);
    }
    let mask = row(t.objectness.clone()) * known.clone();
    let npos = positives as f32;
    let mut offset = vec![0f32; 3 * plane];
    let mut size = vec![0f32; 3 * plane];
    let mut residual = vec![0f32; plane];
    let mut bins = vec![None; plane];
    for (p, e) in t.encoded.iter().enumerate() {
        let Some(e) = e else { continue };
        for k in 0..3 {
            offset[k * plane + p] = e.offset[k];
            size[k * plane + p] = e.log_size[k];
        }
        residual[p] = e.residual;
        bins[p] = Some(e.bin);
    }
    let three = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [3, plane]), device);
    let mask3 = mask.clone().expand([3, plane]);
    let regression = huber(det.clone().narrow(0, OFFSET, 3), three(offset)) * mask3.clone()
        + huber(det.clone().narrow(0, SIZE, 3), three(size)) * mask3;
    loss = loss + regression.sum() / npos;
    let bin_target = one_hot(YAW_BINS, &bins, device);
    loss = loss + cross_entropy(det.clone().narrow(0, BIN, YAW_BINS), bin_target.clone());
    let at_bin = (det.clone().narrow(0, RESIDUAL, YAW_BINS) * bin_target).sum_dim(0);
    loss = loss + (huber(at_bin, row(residual)) * mask).sum() / npos;

    (loss, Some(dice_loss(det, t, rays, device)))
}

/// L_Dice: 1 − the mean over objects of the soft Dice overlap 2|M∩Q|/(|M| + |Q|)
/// between the object's pixels Q and its predicted mask M: a known pixel's
/// objectness times a Gaussian of how far its vote falls from the object's
/// centre (spread a quarter of the box's mean side, at least 0.2 m).
pub fn dice_loss(det: Tensor<2>, t: &DetectionTargets, rays: &PixelRays, device: &Device) -> Tensor<1> {
    let plane = t.objectness.len();
    let j = t.boxes.len();
    let row = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [1, plane]), device).expand([j, plane]);
    let column = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [j, 1]), device).expand([j, plane]);
    let (sin, cos): (Vec<f32>, Vec<f32>) = rays.azimuth.iter().map(|a| a.sin_cos()).unzip();
    let along = det.clone().narrow(0, OFFSET, 1);
    let across = det.clone().narrow(0, OFFSET + 1, 1);
    let (cos_row, sin_row) = (
        Tensor::<2>::from_data(TensorData::new(cos, [1, plane]), device),
        Tensor::<2>::from_data(TensorData::new(sin, [1, plane]), device),
    );
    let px: Vec<f32> = rays.point.iter().map(|p| p[0]).collect();
    let py: Vec<f32> = rays.point.iter().map(|p| p[1]).collect();
    let vote_x = (along.clone() * cos_row.clone() - across.clone() * sin_row.clone()).expand([j, plane]) + row(px);
    let vote_y = (along * sin_row + across * cos_row).expand([j, plane]) + row(py);
    let cx = column(t.boxes.iter().map(|b| b.center[0]).collect());
    let cy = column(t.boxes.iter().map(|b| b.center[1]).collect());
    let inverse_spread = column(
        t.boxes
            .iter()
            .map(|b| {
                let s = (0.125 * (b.size[0] + b.size[1])).max(MIN_SPREAD);
                1.0 / (2.0 * s * s)
            })
            .collect(),
    );
    let distance2 = (vote_x - cx).powf_scalar(2.0) + (vote_y - cy).powf_scalar(2.0);
    let objectness = activation::sigmoid(det.narrow(0, 0, 1)) * row_of(&t.known, device);
    let mask = objectness.expand([j, plane]) * (distance2 * inverse_spread).neg().exp();
    let mut members = vec![0f32; j * plane];
    for (p, &k) in t.object.iter().enumerate() {
        if k != usize::MAX {
            members[k * plane + p] = 1.0;
        }
    }
    let members = Tensor::<2>::from_data(TensorData::new(members, [j, plane]), device);
    let overlap = (mask.clone() * members.clone()).sum_dim(1);
    let sizes = mask.sum_dim(1) + members.sum_dim(1);
    let dice = (overlap * 2.0 + 1e-3) / (sizes + 1e-3);
    dice.mean().neg() + 1.0
}

fn row_of(values: &[f32], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(values.to_vec(), [1, values.len()]), device)
}

/// Each point's vote from the head's output `det` (`[CHANNELS, pixels]`,
/// channel-major): the vote its pixel's point casts (objectness by the sigmoid,
/// the yaw bin by the largest logit); points no pixel holds get objectness 0.
pub fn votes_of_points(det: &[f32], image: &RangeImage, rays: &PixelRays) -> Vec<ObjectVote> {
    let plane = image.winner.len();
    let at = |c: usize, p: usize| det[c * plane + p];
    // Two parallel maps: the pixels' decode, then the points' copies (125k for an HDL-64 sweep).
    let per_pixel: Vec<ObjectVote> = (0..plane)
        .into_par_iter()
        .map(|p| {
            if image.winner[p] == NONE {
                return ObjectVote::default();
            }
            let bin = (0..YAW_BINS)
                .max_by(|&a, &b| at(BIN + a, p).total_cmp(&at(BIN + b, p)))
                .expect("bins");
            let e = Encoded {
                offset: [at(OFFSET, p), at(OFFSET + 1, p), at(OFFSET + 2, p)],
                log_size: [at(SIZE, p), at(SIZE + 1, p), at(SIZE + 2, p)].map(|v| v.clamp(-5.0, 3.0)),
                bin,
                residual: at(RESIDUAL + bin, p).clamp(-0.5, 0.5),
            };
            let (center, size, yaw) = decode(&e, rays.point[p], rays.azimuth[p]);
            ObjectVote {
                objectness: 1.0 / (1.0 + (-at(0, p)).exp()),
                center,
                size,
                yaw,
            }
        })
        .collect();
    image
        .pixel_of_point
        .par_iter()
        .map(|&p| {
            if p == NONE {
                ObjectVote::default()
            } else {
                per_pixel[p as usize]
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(center: [f32; 3], size: [f32; 3], yaw: f32) -> Box3 {
        Box3 {
            center,
            size,
            yaw,
            class: 1,
            score: 1.0,
            instance: 1,
        }
    }

    fn same_box(a: ([f32; 3], [f32; 3], f32), b: &Box3) -> bool {
        let iou = crate::detect::bev_iou(
            &Box3 {
                center: a.0,
                size: a.1,
                yaw: a.2,
                ..*b
            },
            b,
        );
        a.0.iter().zip(&b.center).all(|(x, y)| (x - y).abs() < 1e-4) && iou > 0.9999
    }

    #[test]
    fn a_box_encodes_and_decodes_to_itself_from_any_point_and_ray() {
        let boxes = [
            car([10.0, 3.0, -0.9], [4.2, 1.8, 1.5], 0.3),
            car([-7.0, -12.0, -1.0], [1.8, 4.2, 1.5], -2.9), // width > length: turned by π/2
            car([0.5, 20.0, 0.0], [0.8, 0.6, 1.7], std::f32::consts::PI - 1e-4),
        ];
        for b in &boxes {
            for (point, azimuth) in [
                ([9.0, 2.0, -1.2], 0.2),
                ([-6.0, -11.0, -0.5], -2.0),
                ([1.0, 19.0, 0.3], 1.5),
            ] {
                let e = encode(b, point, azimuth);
                assert!(e.bin < YAW_BINS && (-0.5..=0.5).contains(&e.residual), "{e:?}");
                assert!(e.log_size[0] >= e.log_size[1], "length is the longer side: {e:?}");
                let decoded = decode(&e, point, azimuth);
                assert!(same_box(decoded, b), "{b:?} from {point:?} → {decoded:?}");
                assert!((0.0..=std::f32::consts::PI).contains(&decoded.2));
                // The yaw is the sensor frame's: every ray asks the same bin of one box.
                let first = encode(b, [9.0, 2.0, -1.2], 0.2);
                assert_eq!((e.bin, e.residual), (first.bin, first.residual));
            }
        }
        // Along the ray and across it: a centre 2 m straight ahead of a point on the x axis.
        let e = encode(&car([12.0, 0.0, 0.0], [4.0, 2.0, 1.5], 0.0), [10.0, 0.0, 0.0], 0.0);
        assert_eq!(e.offset, [2.0, 0.0, 0.0]);
        let e = encode(&car([10.0, 2.0, 0.0], [4.0, 2.0, 1.5], 0.0), [10.0, 0.0, 0.0], 0.0);
        assert!((e.offset[1] - 2.0).abs() < 1e-6 && e.offset[0].abs() < 1e-6);
    }

    /// An image of four pixels in a row: object, object, background, unknown.
    fn four_pixels() -> (RangeImage, PixelRays, DetectionTargets) {
        let mut points = PointCloud::with_capacity(4);
        for k in 0..4 {
            points.push(10.0, k as f32, 0.0, 0.5);
        }
        let image = RangeImage {
            view: super::super::range_image::RangeView::HDL64,
            origin: [0.0; 3],
            pixel_of_point: vec![0, 1, 2, 3],
            range_of_point: vec![10.0; 4],
            winner: vec![0, 1, 2, 3],
        };
        let rays = PixelRays::of(&image, &points);
        let b = car([10.0, 0.5, 0.0], [4.0, 2.0, 1.5], 0.0);
        let t = DetectionTargets::new(&image, &rays, &[1, 1, 0, 0], &[b], |i| i == 2);
        (image, rays, t)
    }

    #[test]
    fn targets_mark_objects_background_and_the_unknown() {
        let (_, _, t) = four_pixels();
        assert_eq!(t.objectness, vec![1.0, 1.0, 0.0, 0.0]);
        assert_eq!(t.known, vec![1.0, 1.0, 1.0, 0.0]);
        assert_eq!(t.object[..2], [0, 0]);
        assert_eq!(t.positives(), 2);
    }

    #[test]
    fn a_perfect_head_scores_near_zero_and_decodes_to_the_box() {
        let (image, rays, t) = four_pixels();
        let plane = 4;
        let mut det = vec![0f32; CHANNELS * plane];
        for p in 0..plane {
            det[p] = if t.objectness[p] > 0.0 { 30.0 } else { -30.0 };
            if let Some(e) = t.encoded[p] {
                for k in 0..3 {
                    det[(OFFSET + k) * plane + p] = e.offset[k];
                    det[(SIZE + k) * plane + p] = e.log_size[k];
                }
                for b in 0..YAW_BINS {
                    det[(BIN + b) * plane + p] = if b == e.bin { 30.0 } else { -30.0 };
                }
                det[(RESIDUAL + e.bin) * plane + p] = e.residual;
            }
        }
        let device = Device::flex();
        let tensor = Tensor::<2>::from_data(TensorData::new(det.clone(), [CHANNELS, plane]), &device);
        let (loss, dice) = detection_losses(tensor, &t, &rays, &device);
        assert!(loss.into_scalar::<f32>() < 1e-6);
        // Dice: both object pixels vote exactly on the centre with objectness 1 → M = Q.
        assert!(dice.unwrap().into_scalar::<f32>() < 1e-5);
        let votes = votes_of_points(&det, &image, &rays);
        for v in &votes[..2] {
            assert!(v.objectness > 0.999);
            assert!(same_box((v.center, v.size, v.yaw), &t.boxes[0]), "{v:?}");
        }
        assert!(votes[2].objectness < 1e-6);
    }

    #[test]
    fn the_losses_of_a_blank_head_equal_the_hand_computed_values() {
        let (_, rays, t) = four_pixels();
        let plane = 4;
        let device = Device::flex();
        let zeros = Tensor::<2>::zeros([CHANNELS, plane], &device);
        let (loss, dice) = detection_losses(zeros, &t, &rays, &device);
        // Objectness: logit 0 on three known pixels → ln 2. Bins: uniform → ln 12.
        // Regression: Huber of each target, per object pixel; the residual's Huber likewise.
        let mut regression = 0.0f64;
        for e in t.encoded.iter().flatten() {
            for v in e.offset.iter().chain(&e.log_size).chain([&e.residual]) {
                let d = v.abs() as f64;
                regression += if d < 1.0 { 0.5 * d * d } else { d - 0.5 };
            }
        }
        let expected = 2f64.ln() + (YAW_BINS as f64).ln() + regression / 2.0;
        let got = loss.into_scalar::<f32>() as f64;
        assert!((got - expected).abs() < 1e-4, "{got} vs {expected}");
        // Dice: objectness ½ on the known pixels; both object pixels vote from
        // their own points (offset 0), at 0.5 m from the centre, spread 0.75 m;
        // the background pixel at 1.5 m.
        let g = |d: f64| (-(d * d) / (2.0 * 0.75 * 0.75)).exp();
        let m_in = 0.5 * g(0.5);
        let m_out = 0.5 * g(1.5);
        let dice_value = (2.0 * 2.0 * m_in + 1e-3) / (2.0 * m_in + m_out + 2.0 + 1e-3);
        let got = dice.unwrap().into_scalar::<f32>() as f64;
        assert!((got - (1.0 - dice_value)).abs() < 1e-5, "{got} vs {}", 1.0 - dice_value);
    }
}
