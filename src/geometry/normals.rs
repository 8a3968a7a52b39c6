//! Normals and curvature from the neighbour graph: PCA of each point's
//! neighbours, a closed-form symmetric 3×3 eigen solver, the normal (smallest
//! eigenvector) turned toward the sensor, curvature λ0/Σλ and its normalised
//! form 3·λ0/Σλ. Degenerate neighbourhoods are flagged, never NaN.

use rayon::prelude::*;

use crate::frame::{KnnGraph, PointCloud};

/// Fewer than 3 neighbours.
pub const FLAG_FEW: u8 = 1;
/// All neighbours at one position (duplicates): no plane.
pub const FLAG_POINT: u8 = 2;
/// Neighbours on a line: the normal is any perpendicular.
pub const FLAG_LINE: u8 = 4;

/// Eigenvalues (ascending) of a symmetric 3×3 matrix given as
/// `[a00, a11, a22, a01, a02, a12]` (trigonometric closed form).
pub fn sym3_eigenvalues(a: [f64; 6]) -> [f64; 3] {
    let [a00, a11, a22, a01, a02, a12] = a;
    let p1 = a01 * a01 + a02 * a02 + a12 * a12;
    if p1 <= 1e-30 * (a00 * a00 + a11 * a11 + a22 * a22).max(1e-300) {
        let mut d = [a00, a11, a22];
        d.sort_by(f64::total_cmp);
        return d;
    }
    let q = (a00 + a11 + a22) / 3.0;
    let p2 = (a00 - q).powi(2) + (a11 - q).powi(2) + (a22 - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    let (b00, b11, b22, b01, b02, b12) = ((a00 - q) / p, (a11 - q) / p, (a22 - q) / p, a01 / p, a02 / p, a12 / p);
    let det = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02);
    let phi = (det / 2.0).clamp(-1.0, 1.0).acos() / 3.0;
    let hi = q + 2.0 * p * phi.cos();
    let lo = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    [lo, 3.0 * q - hi - lo, hi]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn norm2(a: [f64; 3]) -> f64 {
    a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
}

/// A unit eigenvector of `a` for eigenvalue `lambda` (the largest cross product of
/// two rows of `a − λI`); `None` when λ is repeated.
pub fn sym3_eigenvector(a: [f64; 6], lambda: f64) -> Option<[f64; 3]> {
    let [a00, a11, a22, a01, a02, a12] = a;
    let rows = [
        [a00 - lambda, a01, a02],
        [a01, a11 - lambda, a12],
        [a02, a12, a22 - lambda],
    ];
    let candidates = [
        cross(rows[0], rows[1]),
        cross(rows[0], rows[2]),
        cross(rows[1], rows[2]),
    ];
    let best = candidates.into_iter().max_by(|x, y| norm2(*x).total_cmp(&norm2(*y)))?;
    let scale = rows.iter().map(|r| norm2(*r)).fold(0.0, f64::max);
    let n2 = norm2(best);
    if n2 <= 1e-20 * scale * scale || n2 == 0.0 {
        return None;
    }
    let n = n2.sqrt();
    Some([best[0] / n, best[1] / n, best[2] / n])
}

/// Normals, normalised curvature and flags of every point.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Surface {
    /// Unit normal per point, facing the sensor.
    pub normals: Vec<[f32; 3]>,
    /// 3·λ0/Σλ in [0, 1] per point (the raw curvature is a third of it).
    pub curvature: Vec<f32>,
    /// `FLAG_*` bits per point (0 = a well-defined surface).
    pub flags: Vec<u8>,
}

/// The normal, curvature and flags of one neighbourhood.
pub fn estimate(points: &PointCloud, neighbours: &[u32], origin: [f32; 3], at: usize) -> ([f32; 3], f32, u8) {
    let p0 = [points.x[at] as f64, points.y[at] as f64, points.z[at] as f64];
    if neighbours.len() < 3 {
        return ([0.0, 0.0, 1.0], 0.0, FLAG_FEW);
    }
    // Centre on the query point first: keeps precision with large coordinates.
    let mut mean = [0.0f64; 3];
    let rel = |j: u32| {
        let j = j as usize;
        [
            points.x[j] as f64 - p0[0],
            points.y[j] as f64 - p0[1],
            points.z[j] as f64 - p0[2],
        ]
    };
    for &j in neighbours {
        let r = rel(j);
        for a in 0..3 {
            mean[a] += r[a];
        }
    }
    let inv = 1.0 / neighbours.len() as f64;
    mean = mean.map(|m| m * inv);
    let mut c = [0.0f64; 6];
    for &j in neighbours {
        let r = rel(j);
        let d = [r[0] - mean[0], r[1] - mean[1], r[2] - mean[2]];
        c[0] += d[0] * d[0];
        c[1] += d[1] * d[1];
        c[2] += d[2] * d[2];
        c[3] += d[0] * d[1];
        c[4] += d[0] * d[2];
        c[5] += d[1] * d[2];
    }
    let c = c.map(|v| v * inv);
    let [l0, l1, l2] = sym3_eigenvalues(c);
    let sum = l0.max(0.0) + l1.max(0.0) + l2.max(0.0);
    if sum <= 1e-24 * (1.0 + norm2(p0)) {
        return ([0.0, 0.0, 1.0], 0.0, FLAG_POINT);
    }
    let mut flags = 0;
    // The closed form is accurate to ~√ε·Σλ near repeated eigenvalues, hence 1e-6, not ε.
    let normal = if l1.max(0.0) <= 1e-6 * sum {
        // Collinear: any perpendicular of the line, chosen deterministically.
        flags |= FLAG_LINE;
        let line = sym3_eigenvector(c, l2).unwrap_or([1.0, 0.0, 0.0]);
        let axis = if line[2].abs() < 0.9 {
            [0.0, 0.0, 1.0]
        } else {
            [1.0, 0.0, 0.0]
        };
        let n = cross(line, axis);
        let len = norm2(n).sqrt();
        n.map(|v| v / len)
    } else {
        sym3_eigenvector(c, l0).unwrap_or_else(|| {
            // λ0 ≈ λ1: the plane normal is the cross of the largest direction with one other axis.
            let major = sym3_eigenvector(c, l2).unwrap_or([1.0, 0.0, 0.0]);
            let mid = sym3_eigenvector(c, l1).unwrap_or([0.0, 1.0, 0.0]);
            let n = cross(major, mid);
            let len = norm2(n).sqrt().max(1e-300);
            n.map(|v| v / len)
        })
    };
    // Face the sensor.
    let to_sensor = [
        origin[0] as f64 - p0[0],
        origin[1] as f64 - p0[1],
        origin[2] as f64 - p0[2],
    ];
    let sign = if normal[0] * to_sensor[0] + normal[1] * to_sensor[1] + normal[2] * to_sensor[2] < 0.0 {
        -1.0
    } else {
        1.0
    };
    let curvature = (3.0 * l0.max(0.0) / sum).clamp(0.0, 1.0) as f32;
    (normal.map(|v| (sign * v) as f32), curvature, flags)
}

/// Normals and curvature of every point from the first `k` neighbours of each
/// row of `graph` (the point itself included), on rayon.
pub fn surface(points: &PointCloud, graph: &KnnGraph, k: usize, origin: [f32; 3]) -> Surface {
    let n = points.len();
    let k = k.min(graph.k);
    let mut out = Surface {
        normals: vec![[0.0; 3]; n],
        curvature: vec![0.0; n],
        flags: vec![0; n],
    };
    out.normals
        .par_iter_mut()
        .zip(out.curvature.par_iter_mut())
        .zip(out.flags.par_iter_mut())
        .enumerate()
        .with_min_len(512)
        .for_each(|(i, ((normal, curvature), flag))| {
            let row = &graph.indices[i * graph.k..i * graph.k + k];
            (*normal, *curvature, *flag) = estimate(points, row, origin, i);
        });
    out
}
