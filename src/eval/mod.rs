//! Evaluation against ground truth: cluster purity, pseudo-label coverage and
//! precision, the semantic confusion matrix with per-class IoU, instance AP
//! ([`instances`]), box AP ([`boxes`]), and whole logs against each other
//! ([`logs`], `lidarflow eval`).

pub mod boxes;
pub mod instances;
pub mod logs;

pub use logs::{evaluate_logs, Report};

/// Share of points whose cluster's majority truth value is their own.
/// `cluster` ids are any u32 (0 included); `truth` any u32 labels.
pub fn purity(cluster: &[u32], truth: &[u32]) -> f64 {
    assert_eq!(cluster.len(), truth.len());
    if cluster.is_empty() {
        return 1.0;
    }
    let mut pairs: Vec<(u32, u32)> = cluster.iter().copied().zip(truth.iter().copied()).collect();
    pairs.sort_unstable();
    let mut majority_total = 0usize;
    let mut i = 0;
    while i < pairs.len() {
        let c = pairs[i].0;
        let mut best = 0;
        while i < pairs.len() && pairs[i].0 == c {
            let t = pairs[i].1;
            let mut run = 0;
            while i < pairs.len() && pairs[i] == (c, t) {
                run += 1;
                i += 1;
            }
            best = best.max(run);
        }
        majority_total += best;
    }
    majority_total as f64 / cluster.len() as f64
}

/// Class and instance purity of a segmentation, over the points whose truth
/// class is known.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SegmentPurity {
    /// Share of those points whose segment's majority class is theirs.
    pub class: f64,
    /// Share of those points whose segment's majority instance is theirs
    /// (instance 0, stuff, counts as an instance value of its own).
    pub instance: f64,
    /// How many points were scored (truth class not 0).
    pub points: usize,
}

/// [`purity`] of `segment` against the truth classes and instances, with the
/// points whose truth class is 0 (unlabelled) left out, as everywhere in
/// evaluation (SemanticKITTI's rule): a segment is not impure for holding
/// points nobody labelled.
pub fn segment_purity(segment: &[u32], semantic: &[u16], instance: &[u32]) -> SegmentPurity {
    assert_eq!(segment.len(), semantic.len());
    assert_eq!(segment.len(), instance.len());
    let kept: Vec<usize> = (0..segment.len()).filter(|&i| semantic[i] != 0).collect();
    let seg: Vec<u32> = kept.iter().map(|&i| segment[i]).collect();
    let class: Vec<u32> = kept.iter().map(|&i| u32::from(semantic[i])).collect();
    let inst: Vec<u32> = kept.iter().map(|&i| instance[i]).collect();
    SegmentPurity {
        class: purity(&seg, &class),
        instance: purity(&seg, &inst),
        points: kept.len(),
    }
}

/// Coverage (share of points with a pseudo label, i.e. not 0) and precision
/// (share of those whose pseudo label equals the truth), over the points whose
/// truth class is known: points with truth 0 (unlabelled) are left out of both,
/// as [`segment_purity`] and `lidarflow eval` leave them out.
pub fn pseudo_label_quality(pseudo: &[u16], truth: &[u16]) -> (f64, f64) {
    assert_eq!(pseudo.len(), truth.len());
    let scored = || pseudo.iter().zip(truth).filter(|(_, &t)| t != 0);
    let points = scored().count();
    let labelled = scored().filter(|(&p, _)| p != 0).count();
    let correct = scored().filter(|(&p, &t)| p != 0 && p == t).count();
    let coverage = if points == 0 {
        0.0
    } else {
        labelled as f64 / points as f64
    };
    let precision = if labelled == 0 {
        0.0
    } else {
        correct as f64 / labelled as f64
    };
    (coverage, precision)
}

/// A confusion matrix over `classes` ids: `counts[truth][predicted]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Confusion {
    /// Counts, row = truth, column = prediction.
    pub counts: Vec<Vec<u64>>,
}

impl Confusion {
    /// An empty matrix for ids `0..classes`.
    pub fn new(classes: usize) -> Self {
        Self {
            counts: vec![vec![0; classes]; classes],
        }
    }

    /// Add a frame's predictions; points whose truth is `ignore` are skipped.
    pub fn add(&mut self, truth: &[u16], predicted: &[u16], ignore: u16) {
        for (&t, &p) in truth.iter().zip(predicted) {
            if t != ignore && (t as usize) < self.counts.len() && (p as usize) < self.counts.len() {
                self.counts[t as usize][p as usize] += 1;
            }
        }
    }

    /// IoU of class `c`: TP / (TP + FP + FN); `None` when the class never occurs.
    pub fn iou(&self, c: usize) -> Option<f64> {
        let tp = self.counts[c][c];
        let fn_: u64 = self.counts[c].iter().sum::<u64>() - tp;
        let fp: u64 = self.counts.iter().map(|row| row[c]).sum::<u64>() - tp;
        let denom = tp + fp + fn_;
        (denom > 0).then(|| tp as f64 / denom as f64)
    }

    /// Recall of class `c`: TP / its points in the truth; `None` when it never occurs there.
    pub fn recall(&self, c: usize) -> Option<f64> {
        let total: u64 = self.counts[c].iter().sum();
        (total > 0).then(|| self.counts[c][c] as f64 / total as f64)
    }

    /// Precision of class `c`: TP / the points predicted as it; `None` when none is.
    pub fn precision(&self, c: usize) -> Option<f64> {
        let predicted: u64 = self.counts.iter().map(|row| row[c]).sum();
        (predicted > 0).then(|| self.counts[c][c] as f64 / predicted as f64)
    }

    /// The `n` other classes that points of truth class `c` are most often
    /// predicted as, each with its share of `c`'s points (largest first, then
    /// the lower id; classes never predicted for `c` are left out).
    pub fn taken_for(&self, c: usize, n: usize) -> Vec<(usize, f64)> {
        let row = &self.counts[c];
        let total: u64 = row.iter().sum();
        let mut wrong: Vec<(usize, u64)> = row
            .iter()
            .enumerate()
            .filter(|&(p, &k)| p != c && k > 0)
            .map(|(p, &k)| (p, k))
            .collect();
        wrong.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        wrong
            .into_iter()
            .take(n)
            .map(|(p, k)| (p, k as f64 / total as f64))
            .collect()
    }

    /// Mean IoU over the classes that occur, skipping `ignore`.
    pub fn miou(&self, ignore: usize) -> f64 {
        let ious: Vec<f64> = (0..self.counts.len())
            .filter(|&c| c != ignore)
            .filter_map(|c| self.iou(c))
            .collect();
        if ious.is_empty() {
            0.0
        } else {
            ious.iter().sum::<f64>() / ious.len() as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn purity_by_hand() {
        // Cluster 1: truth a a b → majority 2; cluster 2: c c → 2; cluster 3: d → 1. (2+2+1)/6.
        let cluster = [1, 1, 1, 2, 2, 3];
        let truth = [7, 7, 8, 9, 9, 4];
        assert!((purity(&cluster, &truth) - 5.0 / 6.0).abs() < 1e-12);
        assert_eq!(purity(&[5, 5], &[1, 1]), 1.0);
    }

    #[test]
    fn coverage_and_precision_by_hand() {
        let pseudo = [0, 1, 1, 2, 0];
        let truth = [1, 1, 2, 2, 3];
        let (c, p) = pseudo_label_quality(&pseudo, &truth);
        assert!((c - 0.6).abs() < 1e-12 && (p - 2.0 / 3.0).abs() < 1e-12);
        // Points with unlabelled truth count in neither figure, labelled or not.
        let (c, p) = pseudo_label_quality(&[0, 1, 1, 2, 0, 2, 0], &[1, 1, 2, 2, 3, 0, 0]);
        assert!((c - 0.6).abs() < 1e-12 && (p - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(pseudo_label_quality(&[1, 2], &[0, 0]), (0.0, 0.0));
    }

    #[test]
    fn segment_purity_leaves_unlabelled_truth_out() {
        // Segment 1: classes 3 3 4 and two unlabelled points; segment 2: class 5 and one unlabelled.
        let segment = [1, 1, 1, 1, 1, 2, 2];
        let semantic = [3, 3, 4, 0, 0, 5, 0];
        let instance = [7, 8, 8, 9, 9, 0, 0];
        let p = segment_purity(&segment, &semantic, &instance);
        assert_eq!(p.points, 4);
        // Classes: majority 3 holds 2 of 3, class 5 holds 1 of 1 → 3/4.
        assert!((p.class - 0.75).abs() < 1e-12);
        // Instances of the scored points: 7 8 8 | 0 → 2 + 1 of 4.
        assert!((p.instance - 0.75).abs() < 1e-12);
        // Counted as a class, the unlabelled points would make it (2 + 1) / 7.
        let all: Vec<u32> = semantic.iter().map(|&c| u32::from(c)).collect();
        assert!((purity(&segment, &all) - 3.0 / 7.0).abs() < 1e-12);
    }

    #[test]
    fn iou_by_hand() {
        let mut m = Confusion::new(3);
        // class 1: TP 2, FN 1 (predicted 2), FP 1 (truth 2 predicted 1) → 2/4.
        m.add(&[1, 1, 1, 2, 2, 0], &[1, 1, 2, 1, 2, 1], 0);
        assert_eq!(m.iou(1), Some(0.5));
        // class 2: TP 1, FN 1, FP 1 → 1/3.
        assert!((m.iou(2).unwrap() - 1.0 / 3.0).abs() < 1e-12);
        assert!((m.miou(0) - (0.5 + 1.0 / 3.0) / 2.0).abs() < 1e-12);
    }
}
