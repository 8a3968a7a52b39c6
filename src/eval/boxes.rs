//! Box detection figures: average precision by rotated bird's-eye or 3D IoU
//! with KITTI's 40 recall points, and recall. Truth boxes with fewer than
//! [`MIN_POINTS`] points, and predictions inside an ignore region (KITTI's
//! `DontCare`) or matching only such a truth box, neither count nor penalise.

use serde::Serialize;

use crate::detect::iou::{bev_contains, bev_iou, count_inside, iou_3d};
use crate::frame::{Box3, Frame};

/// Truth boxes with fewer points than this are not counted.
pub const MIN_POINTS: usize = 5;

/// Recall points of the interpolated AP (KITTI's R40: 1/40, 2/40, …, 1).
pub const RECALL_POINTS: usize = 40;

/// One frame's boxes.
#[derive(Debug, Clone, Default)]
pub struct BoxFrame {
    /// Predicted boxes, with scores.
    pub predicted: Vec<Box3>,
    /// Truth boxes.
    pub truth: Vec<Box3>,
    /// Points inside each truth box.
    pub truth_points: Vec<usize>,
    /// Regions where nothing counts.
    pub ignore: Vec<Box3>,
}

impl BoxFrame {
    /// `predicted` against the truth boxes of `truth` (its points counted in
    /// each box); `None` when that frame has no truth boxes.
    pub fn of(predicted: &[Box3], truth: &Frame) -> Option<Self> {
        let gt = truth.truth.as_ref().filter(|gt| !gt.boxes.is_empty())?;
        let p = &truth.points;
        let truth_points = gt.boxes.iter().map(|b| count_inside(b, &p.x, &p.y, &p.z)).collect();
        Some(Self {
            predicted: predicted.to_vec(),
            truth: gt.boxes.clone(),
            truth_points,
            ignore: gt.ignore.clone(),
        })
    }

    /// Whether truth box `i` counts: enough points, and outside every ignore region.
    pub fn counts(&self, i: usize) -> bool {
        let b = &self.truth[i];
        self.truth_points.get(i).copied().unwrap_or(usize::MAX) >= MIN_POINTS
            && !self.ignore.iter().any(|r| bev_contains(r, b.center[0], b.center[1]))
    }
}

/// Which overlap decides a match.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Overlap {
    /// Footprint IoU in bird's-eye view.
    Bev,
    /// IoU of the boxes in 3D.
    ThreeD,
}

impl Overlap {
    fn of(self, a: &Box3, b: &Box3) -> f64 {
        match self {
            Self::Bev => bev_iou(a, b),
            Self::ThreeD => iou_3d(a, b),
        }
    }
}

/// What the predictions of one class in one frame turned out to be.
struct Matched {
    /// (score, true positive) of every counted prediction.
    scored: Vec<(f32, bool)>,
    /// Truth boxes that count.
    counted_truth: usize,
    /// Per truth box of the frame: matched by a prediction of the class.
    taken: Vec<bool>,
}

/// Greedy matching by falling score: each prediction takes the unmatched
/// truth box it overlaps most at `threshold` or more.
fn match_frame(frame: &BoxFrame, class: u16, overlap: Overlap, threshold: f64) -> Matched {
    let counts = |i: usize| frame.counts(i);
    let truth: Vec<usize> = (0..frame.truth.len())
        .filter(|&i| frame.truth[i].class == class)
        .collect();
    let mut predicted: Vec<&Box3> = frame.predicted.iter().filter(|b| b.class == class).collect();
    predicted.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut taken = vec![false; frame.truth.len()];
    let mut scored = Vec::new();
    for p in predicted {
        let best = truth
            .iter()
            .filter(|&&t| !taken[t])
            .map(|&t| (t, overlap.of(p, &frame.truth[t])))
            .filter(|&(_, iou)| iou >= threshold)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            Some((t, _)) => {
                taken[t] = true;
                if counts(t) {
                    scored.push((p.score, true));
                }
            }
            None if frame.ignore.iter().any(|r| bev_contains(r, p.center[0], p.center[1])) => {}
            None => scored.push((p.score, false)),
        }
    }
    Matched {
        scored,
        counted_truth: truth.iter().filter(|&&t| counts(t)).count(),
        taken,
    }
}

/// AP of `class` at `threshold`, interpolated at [`RECALL_POINTS`] recall
/// points; `None` when no truth box of the class counts.
pub fn average_precision(frames: &[BoxFrame], class: u16, overlap: Overlap, threshold: f64) -> Option<f64> {
    let mut scored = Vec::new();
    let mut positives = 0;
    for f in frames {
        let m = match_frame(f, class, overlap, threshold);
        scored.extend(m.scored);
        positives += m.counted_truth;
    }
    if positives == 0 {
        return None;
    }
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    // (recall, precision) after each prediction.
    let mut curve = Vec::with_capacity(scored.len());
    let mut tp = 0usize;
    for (i, (_, hit)) in scored.iter().enumerate() {
        tp += *hit as usize;
        curve.push((tp as f64 / positives as f64, tp as f64 / (i + 1) as f64));
    }
    let sum: f64 = (1..=RECALL_POINTS)
        .map(|k| {
            let r = k as f64 / RECALL_POINTS as f64;
            curve
                .iter()
                .filter(|(recall, _)| *recall >= r - 1e-12)
                .map(|&(_, p)| p)
                .fold(0.0, f64::max)
        })
        .sum();
    Some(sum / RECALL_POINTS as f64)
}

/// Share of the counted truth boxes of `class` some prediction matches at
/// `threshold`; `None` when none counts.
pub fn recall(frames: &[BoxFrame], class: u16, overlap: Overlap, threshold: f64) -> Option<f64> {
    share_found(&recall_by_points(frames, class, overlap, threshold))
}

/// The recall over all `bands` (every counted truth box lies in one band);
/// `None` when they hold none.
pub fn share_found(bands: &[RecallBand]) -> Option<f64> {
    let (found, total) = bands.iter().fold((0, 0), |(f, t), b| (f + b.found, t + b.truth));
    (total > 0).then(|| found as f64 / total as f64)
}

/// Counted truth boxes of one band of points inside them, and how many were found.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq, Eq)]
pub struct RecallBand {
    /// Fewest points in the band's boxes.
    pub min_points: usize,
    /// Most points, where bounded.
    pub max_points: Option<usize>,
    /// Counted truth boxes of the class in the band.
    pub truth: usize,
    /// Of them, matched by a prediction.
    pub found: usize,
}

/// The bands of [`recall_by_points`]: far objects (a few points) to near ones.
pub const POINT_BANDS: [(usize, Option<usize>); 4] =
    [(MIN_POINTS, Some(9)), (10, Some(29)), (30, Some(99)), (100, None)];

/// [`recall`] of `class` split by the points inside each truth box
/// ([`POINT_BANDS`]): where the misses are, near or far.
pub fn recall_by_points(frames: &[BoxFrame], class: u16, overlap: Overlap, threshold: f64) -> Vec<RecallBand> {
    let mut bands: Vec<RecallBand> = POINT_BANDS
        .iter()
        .map(|&(min_points, max_points)| RecallBand {
            min_points,
            max_points,
            ..RecallBand::default()
        })
        .collect();
    for f in frames {
        let m = match_frame(f, class, overlap, threshold);
        for t in (0..f.truth.len()).filter(|&t| f.truth[t].class == class && f.counts(t)) {
            let n = f.truth_points.get(t).copied().unwrap_or(usize::MAX);
            if let Some(band) = bands
                .iter_mut()
                .find(|b| n >= b.min_points && b.max_points.is_none_or(|max| n <= max))
            {
                band.truth += 1;
                band.found += usize::from(m.taken[t]);
            }
        }
    }
    bands
}
