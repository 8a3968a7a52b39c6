//! A box from an object's points: in bird's-eye view, the rectangle whose
//! edges the points hug (the closeness criterion of L-shape fitting, Zhang et
//! al. 2017), searched over yaw; bounds trimmed so a few stray points do not
//! stretch it; z from the points' top down to the ground under the object
//! when it is known (a LiDAR sees a car's roof, rarely the gap under it), else
//! the points' extent. An object seen from one side gets its class's typical
//! size, grown away from the sensor from the visible face, and one seen only
//! low down its class's height, up from its bottom.

use nalgebra::{Point2, Rotation2, Vector2};

use crate::frame::Box3;

/// How boxes are oriented.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FitMode {
    /// Yaw fitted to the points (driving scenes).
    Oriented,
    /// Yaw 0, axis-aligned extents (the paper's indoor option).
    AxisAligned,
}

/// Typical full size (length, width, height), metres, of the thing classes,
/// for objects seen only in part (KITTI and SemanticKITTI averages, rounded).
pub fn typical_size(class: &str) -> Option<[f32; 3]> {
    Some(match class {
        "car" => [4.2, 1.8, 1.55],
        "truck" => [8.0, 2.6, 3.2],
        "other-vehicle" => [6.0, 2.5, 2.6],
        "person" => [0.8, 0.6, 1.75],
        "bicyclist" | "bicycle" => [1.8, 0.6, 1.7],
        "motorcyclist" | "motorcycle" => [2.0, 0.8, 1.6],
        _ => return None,
    })
}

/// Share of points left out at each end of an extent, so strays do not stretch the box.
const TRIM: f64 = 0.02;
/// Fewer points than this are taken whole (trimming would cut real edges);
/// from here on at least one is left out at each end. A far car of a dozen
/// points the network calls car often holds one road or wall point a metre
/// off, and that one stretched the box off the car: cutting it from 10 points
/// on raised car recall@0.5 from 0.720 to 0.735 on simulated seeds 100-101
/// (docs/results.md); from 5 points on, or more than one point below 50, did worse.
const TRIM_FROM: usize = 10;
/// Distance floor of the closeness criterion, metres.
const CLOSENESS_FLOOR: f64 = 0.01;
/// A side shorter than this share of its typical size is taken as a partial view.
const PARTIAL: f32 = 0.75;
/// Points used for the yaw search at most (every n-th beyond).
const SEARCH_POINTS: usize = 400;

/// Trims up to this many values off each end in one pass over them; more by selection.
const ONE_PASS_CUT: usize = 16;

/// Values cut off each end of `n` before taking bounds: [`TRIM`] of them, at
/// least one, from [`TRIM_FROM`] values on.
fn trim_count(n: usize) -> usize {
    if n >= TRIM_FROM {
        ((n as f64 * TRIM) as usize).max(1)
    } else {
        0
    }
}

/// The bounds of `values` once [`trim_count`] of them are cut off each end:
/// the `cut`-th smallest and largest, from 0.
fn trimmed_bounds(values: &[f64]) -> (f64, f64) {
    let n = values.len();
    let cut = trim_count(n);
    if cut < ONE_PASS_CUT {
        // Keep the cut + 1 smallest and (negated) largest so far, in order: few
        // values beat the last kept, and nothing is copied or reordered.
        let m = cut + 1;
        let (mut lo, mut hi) = ([f64::INFINITY; ONE_PASS_CUT], [f64::INFINITY; ONE_PASS_CUT]);
        for &x in values {
            keep_smallest(&mut lo[..m], x);
            keep_smallest(&mut hi[..m], -x);
        }
        return (lo[m - 1], -hi[m - 1]);
    }
    let mut v = values.to_vec();
    let (_, &mut lo, upper) = v.select_nth_unstable_by(cut, f64::total_cmp);
    // The cut-th largest is among the values above the cut-th smallest.
    let hi = *upper.select_nth_unstable_by(n - 1 - cut - (cut + 1), f64::total_cmp).1;
    (lo, hi)
}

/// Insert `x` into `kept` (sorted, smallest first) when it beats the last,
/// which falls off.
#[inline(always)]
fn keep_smallest(kept: &mut [f64], x: f64) {
    let mut at = kept.len() - 1;
    if x >= kept[at] {
        return;
    }
    while at > 0 && kept[at - 1] > x {
        kept[at] = kept[at - 1];
        at -= 1;
    }
    kept[at] = x;
}

/// The points in the frame of a rectangle turned by `yaw`, into `u`, `v`.
fn turn_into(points: &[Point2<f64>], yaw: f64, u: &mut Vec<f64>, v: &mut Vec<f64>) {
    let to_box = Rotation2::new(-yaw);
    u.clear();
    v.clear();
    for q in points.iter().map(|p| to_box * p) {
        u.push(q.x);
        v.push(q.y);
    }
}

/// How closely the points hug the edges of their trimmed rectangle at `yaw`
/// (larger is better); `u` and `v` are scratch.
fn closeness(points: &[Point2<f64>], yaw: f64, u: &mut Vec<f64>, v: &mut Vec<f64>) -> f64 {
    turn_into(points, yaw, u, v);
    let (u0, u1) = trimmed_bounds(u);
    let (v0, v1) = trimmed_bounds(v);
    u.iter()
        .zip(v.iter())
        .map(|(a, b)| {
            let du = (*a - u0).abs().min((u1 - *a).abs());
            let dv = (*b - v0).abs().min((v1 - *b).abs());
            1.0 / du.min(dv).max(CLOSENESS_FLOOR)
        })
        .sum()
}

/// The yaw in [0, π/2) whose rectangle the points hug best: 3° steps, then
/// 0.25° around the best.
fn search_yaw(points: &[Point2<f64>]) -> f64 {
    let (mut u, mut v) = (Vec::with_capacity(points.len()), Vec::with_capacity(points.len()));
    let mut best_of = |candidates: &mut dyn Iterator<Item = f64>| {
        candidates
            .map(|yaw| (closeness(points, yaw, &mut u, &mut v), yaw))
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .map_or(0.0, |(_, yaw)| yaw)
    };
    let degree = std::f64::consts::PI / 180.0;
    let coarse = best_of(&mut (0..30).map(|d| 3.0 * d as f64 * degree));
    best_of(&mut (-6..=6).map(|t| coarse + t as f64 * degree / 4.0))
}

/// Fit a box to an object's points (frame coordinates; the sensor at the
/// origin). `typical` is the class's typical size, used for partial views;
/// `ground` the height of the ground under the object, where known.
/// Class, score and instance are left for the caller (0, 1.0, 0).
pub fn fit_box(points: &[[f32; 3]], mode: FitMode, typical: Option<[f32; 3]>, ground: Option<f32>) -> Option<Box3> {
    if points.len() < 3 {
        return None;
    }
    let footprint: Vec<Point2<f64>> = points.iter().map(|p| Point2::new(p[0] as f64, p[1] as f64)).collect();
    let step = footprint.len().div_ceil(SEARCH_POINTS);
    let sample: Vec<Point2<f64>> = footprint.iter().step_by(step).copied().collect();
    let mut yaw = match mode {
        FitMode::Oriented => search_yaw(&sample),
        FitMode::AxisAligned => 0.0,
    };
    let (mut u, mut v) = (Vec::new(), Vec::new());
    turn_into(&footprint, yaw, &mut u, &mut v);
    let (u0, u1) = trimmed_bounds(&u);
    let (v0, v1) = trimmed_bounds(&v);
    let z: Vec<f64> = points.iter().map(|p| p[2] as f64).collect();
    let (z0, z1) = trimmed_bounds(&z);
    // Down to the ground when it lies below the lowest points (not above: a sign
    // on a pole, an object on a ledge).
    let z0 = ground.map_or(z0, |g| z0.min(g as f64));
    // Seen in part in height too: the merge often leaves a car's cabin and roof
    // in a segment of their own, and the box of the body alone stood 0.5 m
    // short of the truth (docs/results.md). Up from the bottom to the class's height.
    let z1 = match typical {
        Some([_, _, th]) if ((z1 - z0) as f32) < th * PARTIAL => z0 + th as f64,
        _ => z1,
    };
    let mut centre = Rotation2::new(yaw) * Vector2::new((u0 + u1) / 2.0, (v0 + v1) / 2.0);
    let (mut length, mut width) = ((u1 - u0) as f32, (v1 - v0) as f32);
    if mode == FitMode::Oriented {
        if width > length {
            std::mem::swap(&mut length, &mut width);
            yaw += std::f64::consts::FRAC_PI_2;
        }
        if let Some([tl, tw, _]) = typical {
            // No visible side longer than the class's width: a patch of the object
            // (a car ahead or behind: its rear face and the trunk or roof above), and
            // what is hidden lies behind it, along the line of sight. So the length
            // is the box's axis nearer the ray, whichever visible side is longer.
            if length <= tw * 1.15 {
                let ray = centre.normalize();
                let along = (Rotation2::new(yaw) * Vector2::x()).dot(&ray).abs();
                if along < std::f64::consts::FRAC_1_SQRT_2 {
                    std::mem::swap(&mut length, &mut width);
                    yaw += std::f64::consts::FRAC_PI_2;
                }
            }
            let axes = Rotation2::new(yaw);
            for (extent, full, axis) in [(&mut length, tl, Vector2::x()), (&mut width, tw, Vector2::y())] {
                if *extent < full * PARTIAL {
                    // Keep the face towards the sensor; grow away from it.
                    let e = axes * axis;
                    let away = if e.dot(&centre) >= 0.0 { 1.0 } else { -1.0 };
                    centre += e * away * (full - *extent) as f64 / 2.0;
                    *extent = full;
                }
            }
        }
    }
    // Yaw in (-π/2, π/2]: a box is the same turned by π.
    let mut yaw = yaw.rem_euclid(std::f64::consts::PI);
    if yaw > std::f64::consts::FRAC_PI_2 {
        yaw -= std::f64::consts::PI;
    }
    Some(Box3 {
        center: [centre.x as f32, centre.y as f32, ((z0 + z1) / 2.0) as f32],
        size: [length.max(0.05), width.max(0.05), ((z1 - z0) as f32).max(0.05)],
        yaw: yaw as f32,
        class: 0,
        score: 1.0,
        instance: 0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// Both ways of trimming (one pass for small cuts, selection for large)
    /// give the sorted values' `cut`-th from each end, ties and all.
    #[test]
    fn trimmed_bounds_are_the_sorted_values_cut_from_each_end() {
        let mut rng = Rng::new(5, 0);
        // Whole below 10 values; then one off each end, until 2 % is more.
        let cuts: Vec<usize> = [9, 10, 49, 99, 100, 150].map(trim_count).to_vec();
        assert_eq!(cuts, vec![0, 1, 1, 1, 2, 3]);
        for n in [3, 9, 10, 11, 49, 50, 51, 120, 400, 799, 800, 801, 5000] {
            // Coarse values so that ties occur.
            let values: Vec<f64> = (0..n)
                .map(|_| (rng.range(-10.0, 10.0) * 4.0).round() as f64 / 4.0)
                .collect();
            let mut sorted = values.clone();
            sorted.sort_by(f64::total_cmp);
            let cut = trim_count(n);
            assert_eq!(
                trimmed_bounds(&values),
                (sorted[cut], sorted[n - 1 - cut]),
                "{n} values, cut {cut}"
            );
        }
    }
}
