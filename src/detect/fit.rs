//! A box from an object's points: in bird's-eye view, the rectangle whose
//! edges the points hug (the closeness criterion of L-shape fitting, Zhang et
//! al. 2017), searched over yaw; bounds trimmed so a few stray points do not
//! stretch it; z from the points' top down to the ground under the object
//! when it is known (a LiDAR sees a car's roof, rarely the gap under it), else
//! the points' extent. An object seen from one side gets its class's typical
//! size, grown away from the sensor from the visible face.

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
/// Fewer points than this are taken whole (trimming would cut real edges).
const TRIM_FROM: usize = 50;
/// Distance floor of the closeness criterion, metres.
const CLOSENESS_FLOOR: f64 = 0.01;
/// A side shorter than this share of its typical size is taken as a partial view.
const PARTIAL: f32 = 0.75;
/// Points used for the yaw search at most (every n-th beyond).
const SEARCH_POINTS: usize = 400;

/// The `lo`-th and `hi`-th smallest of `values` (reorders them).
fn trimmed_bounds(values: &mut [f64]) -> (f64, f64) {
    let n = values.len();
    let cut = if n >= TRIM_FROM { (n as f64 * TRIM) as usize } else { 0 };
    let (lo_i, hi_i) = (cut, n - 1 - cut);
    let lo = *values.select_nth_unstable_by(lo_i, f64::total_cmp).1;
    let hi = *values.select_nth_unstable_by(hi_i, f64::total_cmp).1;
    (lo, hi)
}

/// The points in the frame of a rectangle turned by `yaw`.
fn turned(points: &[Point2<f64>], yaw: f64) -> (Vec<f64>, Vec<f64>) {
    let to_box = Rotation2::new(-yaw);
    points.iter().map(|p| to_box * p).map(|q| (q.x, q.y)).unzip()
}

/// How closely the points hug the edges of their trimmed rectangle at `yaw`
/// (larger is better).
fn closeness(points: &[Point2<f64>], yaw: f64) -> f64 {
    let (u, v) = turned(points, yaw);
    let (u0, u1) = trimmed_bounds(&mut u.clone());
    let (v0, v1) = trimmed_bounds(&mut v.clone());
    u.iter()
        .zip(&v)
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
    let best_of = |candidates: &mut dyn Iterator<Item = f64>| {
        candidates
            .map(|yaw| (closeness(points, yaw), yaw))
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
    let (mut u, mut v) = turned(&footprint, yaw);
    let (u0, u1) = trimmed_bounds(&mut u);
    let (v0, v1) = trimmed_bounds(&mut v);
    let mut z: Vec<f64> = points.iter().map(|p| p[2] as f64).collect();
    let (z0, z1) = trimmed_bounds(&mut z);
    // Down to the ground when it lies below the lowest points (not above: a sign
    // on a pole, an object on a ledge).
    let z0 = ground.map_or(z0, |g| z0.min(g as f64));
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
