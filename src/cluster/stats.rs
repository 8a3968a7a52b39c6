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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// Each group's figures equal a two-pass brute force over its own points
    /// (the one-pass sums of squares must not lose the spread to rounding).
    #[test]
    fn statistics_match_a_brute_force_per_group() {
        let (n, groups) = (100_017, 3);
        let mut rng = Rng::new(5, 0);
        let mut points = PointCloud::with_capacity(n);
        let mut normals = Vec::with_capacity(n);
        let mut group = Vec::with_capacity(n);
        for i in 0..n {
            let g = (i * 7 + i / 1000) % groups;
            let centre = [10.0 * g as f32, -3.0 * g as f32, 0.5];
            points.push(
                centre[0] + rng.range(-2.0, 2.0),
                centre[1] + rng.range(-0.5, 0.5),
                centre[2] + rng.range(-0.1, 0.1),
                g as f32 + rng.range(0.0, 1.0),
            );
            normals.push([0.0, 0.0, if rng.chance(0.5) { 1.0 } else { -1.0 }]);
            group.push(g as u32 + 1);
        }
        let labels = [0u16, 9, 0];
        let stats = cluster_stats(&points, &normals, &group, &labels);
        assert_eq!(stats.len(), groups);
        for (g, s) in stats.iter().enumerate() {
            let members: Vec<usize> = (0..n).filter(|&i| group[i] as usize == g + 1).collect();
            let m = members.len() as f64;
            let mean = |f: &dyn Fn(usize) -> f64| members.iter().map(|&i| f(i)).sum::<f64>() / m;
            let c = [
                mean(&|i| points.x[i] as f64),
                mean(&|i| points.y[i] as f64),
                mean(&|i| points.z[i] as f64),
            ];
            assert_eq!(s.size as usize, members.len());
            assert_eq!(s.label, labels[g]);
            for (a, &centre) in c.iter().enumerate() {
                assert!((s.centroid[a] as f64 - centre).abs() < 1e-4, "group {g} centroid {a}");
                let axis = |i: usize| points.position(i)[a];
                let lo = members.iter().map(|&i| axis(i)).fold(f32::INFINITY, f32::min);
                let hi = members.iter().map(|&i| axis(i)).fold(f32::NEG_INFINITY, f32::max);
                assert_eq!((s.min[a], s.max[a]), (lo, hi), "group {g} bounds {a}");
            }
            let intensity = mean(&|i| points.intensity[i] as f64);
            assert!((s.mean_intensity as f64 - intensity).abs() < 1e-5);
            let nz = mean(&|i| normals[i][2] as f64);
            assert!((s.mean_normal[2] as f64 - nz).abs() < 1e-5);
            // The spread along x dominates: uniform on [-2, 2] has sd 2/√3.
            let var_x = mean(&|i| (points.x[i] as f64 - c[0]).powi(2));
            assert!(
                (s.principal_sd[0] as f64 - var_x.sqrt()).abs() < 1e-3,
                "group {g} spread"
            );
            assert!((s.principal_sd[0] - 2.0 / 3f32.sqrt()).abs() < 0.02);
        }
    }
}
