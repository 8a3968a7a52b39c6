//! Instance segmentation AP at a mask IoU threshold, ScanNet-style: per class,
//! predictions sorted by score are matched greedily to unmatched truth
//! instances of the same class at IoU ≥ the threshold; AP is the area under the
//! precision-recall curve with precision made monotone (the envelope), and the
//! figure is the mean over the classes that have truth instances.

use std::collections::{BTreeMap, HashMap};

/// One instance mask of one frame: its points (indices into the frame), class and score.
#[derive(Debug, Clone, PartialEq)]
pub struct InstanceMask {
    /// Which frame it is in (masks of different frames never match).
    pub frame: usize,
    /// Class id.
    pub class: u16,
    /// Confidence; ties keep the larger mask first.
    pub score: f32,
    /// Point indices, sorted.
    pub points: Vec<u32>,
}

/// Masks from per-point instance ids (0 = none), each taking the majority of
/// `semantic` over its points as its class; score = 1.
pub fn masks_from_ids(frame: usize, instance: &[u32], semantic: &[u16]) -> Vec<InstanceMask> {
    let mut by_id: BTreeMap<u32, Vec<u32>> = BTreeMap::new();
    for (i, &id) in instance.iter().enumerate() {
        if id != 0 {
            by_id.entry(id).or_default().push(i as u32);
        }
    }
    by_id
        .into_values()
        .map(|points| {
            let mut votes: HashMap<u16, usize> = HashMap::new();
            for &p in &points {
                *votes.entry(semantic[p as usize]).or_default() += 1;
            }
            let class = votes
                .into_iter()
                .max_by_key(|&(c, n)| (n, std::cmp::Reverse(c)))
                .map_or(0, |(c, _)| c);
            InstanceMask {
                frame,
                class,
                score: 1.0,
                points,
            }
        })
        .collect()
}

/// IoU of two sorted point sets.
pub fn mask_iou(a: &[u32], b: &[u32]) -> f64 {
    let (mut i, mut j, mut inter) = (0, 0, 0usize);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                inter += 1;
                i += 1;
                j += 1;
            }
        }
    }
    let union = a.len() + b.len() - inter;
    if union == 0 {
        0.0
    } else {
        inter as f64 / union as f64
    }
}

/// AP of one class: `None` when the truth has no instance of it.
pub fn class_ap(predicted: &[&InstanceMask], truth: &[&InstanceMask], threshold: f64) -> Option<f64> {
    if truth.is_empty() {
        return None;
    }
    let mut order: Vec<&InstanceMask> = predicted.to_vec();
    order.sort_by(|a, b| b.score.total_cmp(&a.score).then(b.points.len().cmp(&a.points.len())));
    let mut taken = vec![false; truth.len()];
    let mut hits = Vec::with_capacity(order.len());
    for p in order {
        let best = truth
            .iter()
            .enumerate()
            .filter(|(k, t)| !taken[*k] && t.frame == p.frame)
            .map(|(k, t)| (k, mask_iou(&p.points, &t.points)))
            .filter(|&(_, iou)| iou >= threshold)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            Some((k, _)) => {
                taken[k] = true;
                hits.push(true);
            }
            None => hits.push(false),
        }
    }
    // Precision-recall points, then the monotone envelope, summed over recall steps.
    let (mut tp, mut curve) = (0usize, Vec::with_capacity(hits.len()));
    for (i, &hit) in hits.iter().enumerate() {
        tp += hit as usize;
        curve.push((tp as f64 / truth.len() as f64, tp as f64 / (i + 1) as f64));
    }
    for i in (0..curve.len().saturating_sub(1)).rev() {
        curve[i].1 = curve[i].1.max(curve[i + 1].1);
    }
    let mut ap = 0.0;
    let mut last_recall = 0.0;
    for (recall, precision) in curve {
        ap += (recall - last_recall) * precision;
        last_recall = recall;
    }
    Some(ap)
}

/// Mean AP over the classes with truth instances, and the AP of each.
pub fn mean_ap(
    predicted: &[InstanceMask],
    truth: &[InstanceMask],
    threshold: f64,
) -> (Option<f64>, BTreeMap<u16, f64>) {
    let mut classes: Vec<u16> = truth.iter().map(|t| t.class).collect();
    classes.sort_unstable();
    classes.dedup();
    let per_class: BTreeMap<u16, f64> = classes
        .into_iter()
        .filter_map(|c| {
            let p: Vec<&InstanceMask> = predicted.iter().filter(|m| m.class == c).collect();
            let t: Vec<&InstanceMask> = truth.iter().filter(|m| m.class == c).collect();
            class_ap(&p, &t, threshold).map(|ap| (c, ap))
        })
        .collect();
    let mean = (!per_class.is_empty()).then(|| per_class.values().sum::<f64>() / per_class.len() as f64);
    (mean, per_class)
}
