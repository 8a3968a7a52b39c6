//! Non-maximum suppression by rotated bird's-eye IoU, per class.

use super::iou::bev_iou;
use crate::frame::Box3;

/// Keep the best-scoring box of every group of same-class boxes overlapping
/// by more than `threshold` (bird's-eye IoU); survivors by falling score
/// (ties: the earlier box first).
pub fn nms(boxes: &[Box3], threshold: f64) -> Vec<Box3> {
    let mut order: Vec<usize> = (0..boxes.len()).collect();
    order.sort_by(|&a, &b| boxes[b].score.total_cmp(&boxes[a].score).then(a.cmp(&b)));
    let mut kept: Vec<Box3> = Vec::new();
    for i in order {
        let b = &boxes[i];
        if kept.iter().all(|k| k.class != b.class || bev_iou(k, b) <= threshold) {
            kept.push(*b);
        }
    }
    kept
}

/// NMS over two lists where every box of `first` outranks every box of
/// `then` (within each list, the higher score first): a box of `then` is kept
/// only where no kept box of its class overlaps it by more than `threshold`.
/// Survivors by falling score.
pub fn nms_first_then(first: &[Box3], then: &[Box3], threshold: f64) -> Vec<Box3> {
    let mut kept = nms(first, threshold);
    for b in nms(then, threshold) {
        if kept.iter().all(|k| k.class != b.class || bev_iou(k, &b) <= threshold) {
            kept.push(b);
        }
    }
    kept.sort_by(|a, b| b.score.total_cmp(&a.score));
    kept
}
