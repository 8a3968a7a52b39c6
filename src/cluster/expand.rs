//! Region expansion, as Algorithm 1 of the paper and DESIGN §3.
//!
//! Seeds: every weakly labelled point first (each starts its own cluster
//! carrying its label, and they grow together), then the `seed_fraction` of
//! points with the lowest curvature, one at a time: a seed still unassigned
//! when its turn comes grows its own region to the end. A popped seed looks at
//! its unassigned neighbours: Condition 1
//! (angle between normals ≤ γ) puts a neighbour in the seed's cluster, and
//! if Condition 2 also holds (|Δcurvature| ≤ σ) it becomes a seed; when
//! Condition 1 fails the neighbour starts a new cluster and becomes a seed,
//! whose growth waits until the waves of the clusters already growing are done.
//! The loop ends when every point is assigned or no seed is left; points
//! still unassigned (pieces no seed reached) start from their lowest-curvature
//! point, one piece at a time.

use crate::frame::{KnnGraph, WeakLabel};

/// Parameters of region expansion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpandConfig {
    /// Condition 1: largest angle between normals, degrees (γ).
    pub angle_deg: f32,
    /// Condition 2: largest difference of normalised curvature (σ, on 3·λ0/Σλ ∈ [0, 1]).
    pub curvature: f32,
    /// Share of points seeded by lowest curvature (the paper: 2‰).
    pub seed_fraction: f32,
    /// Neighbours compared per seed (at most the graph's k).
    pub k: usize,
}

impl ExpandConfig {
    /// The paper's indoor values (ScanNet, S3DIS): γ = 2.2°, σ = 0.35.
    pub const INDOOR: ExpandConfig = ExpandConfig {
        angle_deg: 2.2,
        curvature: 0.35,
        seed_fraction: 0.002,
        k: 16,
    };
    /// Tuned on simulated HDL-64E frames against their ground truth (see `lidarflow bench expand`).
    /// γ = 10°, σ = 0.10, k = 8: class purity 0.98 with margin over the 0.97 goal, the best
    /// pseudo-label precision of the sweep and a third of the points covered from 20 labels.
    /// LiDAR normals are noisy at range, so 2.2° shatters surfaces; wider angles leak
    /// across class boundaries.
    pub const OUTDOOR: ExpandConfig = ExpandConfig {
        angle_deg: 10.0,
        curvature: 0.10,
        seed_fraction: 0.002,
        k: 8,
    };
    /// Real sweeps whose normals are too noisy for the merge's terms, tuned on
    /// the real off-road sensor's sequences 01-03 together with `merge`'s
    /// noisy profile, which gathers the fragments this leaves (`lidarflow bench
    /// merge --tune`): γ = 5°. Of the angles swept (1° to 15°), it gave the
    /// largest segments at class purity ≥ 0.955 with pseudo-label precision
    /// ≥ 0.95; 15° leaks ground into vegetation.
    pub const NOISY: ExpandConfig = ExpandConfig {
        angle_deg: 5.0,
        curvature: 0.10,
        seed_fraction: 0.002,
        k: 8,
    };
}

/// The result of region expansion.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Expansion {
    /// Cluster id per point, from 1.
    pub cluster: Vec<u32>,
    /// Weak label of each cluster (`labels[id - 1]`), 0 when it holds none.
    pub labels: Vec<u16>,
    /// Pseudo label per point: its cluster's label.
    pub pseudo_labels: Vec<u16>,
}

impl Expansion {
    /// Number of clusters.
    pub fn clusters(&self) -> usize {
        self.labels.len()
    }
}

/// Run region expansion over the graph. `flags` (degenerate neighbourhoods)
/// keep points out of the curvature seeds.
pub fn expand(
    graph: &KnnGraph,
    normals: &[[f32; 3]],
    curvature: &[f32],
    flags: Option<&[u8]>,
    weak: &[WeakLabel],
    config: ExpandConfig,
) -> Expansion {
    let n = normals.len();
    let k = config.k.clamp(1, graph.k.max(1)).min(graph.k);
    let cos_gamma = config.angle_deg.to_radians().cos();
    let mut cluster = vec![0u32; n];
    let mut labels: Vec<u16> = Vec::new();
    let mut queue: Vec<u32> = Vec::with_capacity(n);
    let mut assigned = 0usize;

    let open = |p: u32, label: u16, cluster: &mut [u32], queue: &mut Vec<u32>, labels: &mut Vec<u16>| {
        labels.push(label);
        cluster[p as usize] = labels.len() as u32;
        queue.push(p);
    };
    for w in weak {
        if (w.point as usize) < n && cluster[w.point as usize] == 0 {
            open(w.point, w.class, &mut cluster, &mut queue, &mut labels);
            assigned += 1;
        }
    }
    // The lowest-curvature well-defined points, ordered by (curvature, index).
    let by_curvature = |a: &u32, b: &u32| curvature[*a as usize].total_cmp(&curvature[*b as usize]).then(a.cmp(b));
    let mut flat: Vec<u32> = (0..n as u32)
        .filter(|&i| flags.is_none_or(|f| f[i as usize] == 0))
        .collect();
    let m = ((config.seed_fraction as f64 * n as f64).ceil() as usize).min(flat.len());
    if m > 0 && m < flat.len() {
        flat.select_nth_unstable_by(m - 1, by_curvature);
    }
    flat.truncate(m);
    flat.sort_unstable_by(by_curvature);

    // Seeds of existing clusters are processed first; a point that starts a new
    // cluster (Condition 1 failed) waits until those waves are done, so a
    // cluster born at a crease cannot race a surface's own wave across it.
    let grow = |queue: &mut Vec<u32>, cluster: &mut [u32], labels: &mut Vec<u16>, assigned: &mut usize| {
        let mut spawned: Vec<u32> = Vec::new();
        let (mut head, mut spawned_head) = (0, 0);
        while *assigned < n {
            let s = if head < queue.len() {
                head += 1;
                queue[head - 1] as usize
            } else if spawned_head < spawned.len() {
                spawned_head += 1;
                spawned[spawned_head - 1] as usize
            } else {
                break;
            };
            let (ns, cs, id) = (normals[s], curvature[s], cluster[s]);
            for &j in &graph.indices[s * graph.k..s * graph.k + k] {
                let j = j as usize;
                if cluster[j] != 0 {
                    continue;
                }
                let nj = normals[j];
                let dot = (ns[0] * nj[0] + ns[1] * nj[1] + ns[2] * nj[2]).abs();
                *assigned += 1;
                if dot >= cos_gamma {
                    cluster[j] = id;
                    if (cs - curvature[j]).abs() <= config.curvature {
                        queue.push(j as u32);
                    }
                } else {
                    labels.push(0);
                    cluster[j] = labels.len() as u32;
                    spawned.push(j as u32);
                }
            }
        }
        queue.clear();
    };
    // The weak labels grow together, each its own cluster.
    grow(&mut queue, &mut cluster, &mut labels, &mut assigned);
    // Then each curvature seed still unassigned grows its region to the end, then the next.
    let seed_from =
        |p: u32, cluster: &mut Vec<u32>, queue: &mut Vec<u32>, labels: &mut Vec<u16>, assigned: &mut usize| {
            if cluster[p as usize] == 0 {
                open(p, 0, cluster, queue, labels);
                *assigned += 1;
                grow(queue, cluster, labels, assigned);
            }
        };
    for p in flat {
        seed_from(p, &mut cluster, &mut queue, &mut labels, &mut assigned);
    }
    // Pieces no seed reached start from their lowest-curvature point.
    if assigned < n {
        let mut rest: Vec<u32> = (0..n as u32).filter(|&i| cluster[i as usize] == 0).collect();
        rest.sort_unstable_by(by_curvature);
        for p in rest {
            seed_from(p, &mut cluster, &mut queue, &mut labels, &mut assigned);
        }
    }
    let pseudo_labels = cluster.iter().map(|&c| labels[c as usize - 1]).collect();
    Expansion {
        cluster,
        labels,
        pseudo_labels,
    }
}
