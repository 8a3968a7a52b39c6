//! Overlap of oriented boxes: the bird's-eye rectangles intersected as convex
//! polygons (Sutherland–Hodgman), then the vertical overlap for 3D.

use nalgebra::{Isometry2, Point2, Vector2};

use crate::frame::Box3;

/// The box's footprint corners, counter-clockwise.
pub fn bev_corners(b: &Box3) -> [Point2<f64>; 4] {
    let pose = bev_pose(b);
    let (hl, hw) = (b.size[0] as f64 / 2.0, b.size[1] as f64 / 2.0);
    [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw)].map(|(x, y)| pose * Point2::new(x, y))
}

/// Twice the signed area of triangle (a, b, p): positive when p is left of a→b.
fn cross(a: &Point2<f64>, b: &Point2<f64>, p: &Point2<f64>) -> f64 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

/// Area of a simple polygon (shoelace), vertices in either order.
fn area(poly: &[Point2<f64>]) -> f64 {
    let n = poly.len();
    let twice: f64 = (0..n)
        .map(|i| {
            let (p, q) = (&poly[i], &poly[(i + 1) % n]);
            p.x * q.y - q.x * p.y
        })
        .sum();
    twice.abs() / 2.0
}

/// The part of convex polygon `subject` inside convex, counter-clockwise `clip`.
fn clip(subject: &[Point2<f64>], clip: &[Point2<f64>]) -> Vec<Point2<f64>> {
    let mut out = subject.to_vec();
    for i in 0..clip.len() {
        let (a, b) = (&clip[i], &clip[(i + 1) % clip.len()]);
        let input = std::mem::take(&mut out);
        for j in 0..input.len() {
            let (p, q) = (&input[j], &input[(j + 1) % input.len()]);
            let (dp, dq) = (cross(a, b, p), cross(a, b, q));
            if dp >= 0.0 {
                out.push(*p);
            }
            if (dp >= 0.0) != (dq >= 0.0) {
                let t = dp / (dp - dq);
                out.push(p + (q - p) * t);
            }
        }
        if out.is_empty() {
            break;
        }
    }
    out
}

/// Footprint intersection area, m².
pub fn bev_intersection(a: &Box3, b: &Box3) -> f64 {
    let inter = clip(&bev_corners(a), &bev_corners(b));
    if inter.len() < 3 {
        0.0
    } else {
        area(&inter)
    }
}

fn footprint(b: &Box3) -> f64 {
    b.size[0] as f64 * b.size[1] as f64
}

/// Bird's-eye intersection over union of the footprints.
pub fn bev_iou(a: &Box3, b: &Box3) -> f64 {
    let inter = bev_intersection(a, b);
    let union = footprint(a) + footprint(b) - inter;
    if union <= 0.0 {
        0.0
    } else {
        inter / union
    }
}

/// 3D intersection over union: footprint overlap times vertical overlap.
pub fn iou_3d(a: &Box3, b: &Box3) -> f64 {
    let span = |b: &Box3| {
        let (c, h) = (b.center[2] as f64, b.size[2] as f64 / 2.0);
        (c - h, c + h)
    };
    let ((a0, a1), (b0, b1)) = (span(a), span(b));
    let dz = (a1.min(b1) - a0.max(b0)).max(0.0);
    let inter = bev_intersection(a, b) * dz;
    let volume = |b: &Box3| footprint(b) * b.size[2] as f64;
    let union = volume(a) + volume(b) - inter;
    if union <= 0.0 {
        0.0
    } else {
        inter / union
    }
}

/// The box's footprint pose: centre and yaw in bird's-eye view.
fn bev_pose(b: &Box3) -> Isometry2<f64> {
    Isometry2::new(Vector2::new(b.center[0] as f64, b.center[1] as f64), b.yaw as f64)
}

/// Whether a point, in the frame of `pose` (the footprint's), lies in the box.
fn holds(b: &Box3, pose: &Isometry2<f64>, p: [f32; 3]) -> bool {
    let local = pose.inverse_transform_point(&Point2::new(p[0] as f64, p[1] as f64));
    (p[2] - b.center[2]).abs() <= b.size[2] / 2.0
        && local.x.abs() <= b.size[0] as f64 / 2.0
        && local.y.abs() <= b.size[1] as f64 / 2.0
}

/// Whether the footprint of `b` holds the point (x, y).
pub fn bev_contains(b: &Box3, x: f32, y: f32) -> bool {
    holds(b, &bev_pose(b), [x, y, b.center[2]])
}

/// Whether the box holds the point.
pub fn contains(b: &Box3, p: [f32; 3]) -> bool {
    holds(b, &bev_pose(b), p)
}

/// How many of the points (columns) the box holds; its pose is built once.
pub fn count_inside(b: &Box3, x: &[f32], y: &[f32], z: &[f32]) -> usize {
    let pose = bev_pose(b);
    (0..x.len()).filter(|&i| holds(b, &pose, [x[i], y[i], z[i]])).count()
}
