//! Per-group statistics: of region-expansion clusters for the merge stage, and
//! of the merged segments.

use crate::frame::{ClusterStats, PointCloud};
use crate::geometry::normals::sym3_eigenvalues;

#[derive(Default, Clone, Copy)]
struct Sums {
    n: u64,
    s: [f64; 3],
    ss: [f64; 6],
    lo: [f32; 3],
    hi: [f32; 3],
    intensity: f64,
    normal: [f64; 3],
}

/// Size, centroid, bounds, principal spreads, mean intensity and mean normal of
/// every group: `group[i]` is point `i`'s id, from 1 to `labels.len()`, and
/// `labels[id - 1]` the group's weak label.
pub fn cluster_stats(points: &PointCloud, normals: &[[f32; 3]], group: &[u32], labels: &[u16]) -> Vec<ClusterStats> {
    let mut sums = vec![
        Sums {
            lo: [f32::INFINITY; 3],
            hi: [f32::NEG_INFINITY; 3],
            ..Sums::default()
        };
        labels.len()
    ];
    for (i, &c) in group.iter().enumerate() {
        let s = &mut sums[c as usize - 1];
        let p = points.position(i);
        s.n += 1;
        for a in 0..3 {
            s.s[a] += p[a] as f64;
            s.lo[a] = s.lo[a].min(p[a]);
            s.hi[a] = s.hi[a].max(p[a]);
            s.normal[a] += normals[i][a] as f64;
        }
        let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
        for (slot, v) in s.ss.iter_mut().zip([x * x, y * y, z * z, x * y, x * z, y * z]) {
            *slot += v;
        }
        s.intensity += points.intensity[i] as f64;
    }
    sums.iter()
        .zip(labels)
        .map(|(s, &label)| {
            let n = s.n.max(1) as f64;
            let m = s.s.map(|v| v / n);
            let cov = [
                s.ss[0] / n - m[0] * m[0],
                s.ss[1] / n - m[1] * m[1],
                s.ss[2] / n - m[2] * m[2],
                s.ss[3] / n - m[0] * m[1],
                s.ss[4] / n - m[0] * m[2],
                s.ss[5] / n - m[1] * m[2],
            ];
            let [l0, l1, l2] = sym3_eigenvalues(cov);
            ClusterStats {
                size: s.n as u32,
                centroid: m.map(|v| v as f32),
                min: s.lo,
                max: s.hi,
                principal_sd: [l2, l1, l0].map(|l| l.max(0.0).sqrt() as f32),
                mean_intensity: (s.intensity / n) as f32,
                mean_normal: s.normal.map(|v| (v / n) as f32),
                label,
            }
        })
        .collect()
}
