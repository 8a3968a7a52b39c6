//! Algorithm 1 at cluster level: region growing over the cluster graph.
//!
//! Seeds are first every cluster holding a weak label (their segments grow
//! together, breadth first, so no click races ahead of another), then every
//! other cluster from the largest down. A popped seed looks at its adjacent
//! clusters: Condition 3 (S ≥ `merge`) puts an unassigned neighbour in the
//! seed's segment, Condition 4 (S ≥ `seed`) also makes it a seed. When two
//! growing segments meet across an adjacency that passes Condition 4, a
//! union-find joins them. Segments carrying different weak labels never join.

use super::graph::ClusterGraph;
use super::similarity::{appearance_agreement, Appearance, ClusterExtras, Pair, SimilarityConfig, Term};
use crate::frame::ClusterStats;

/// Condition 3 and Condition 4 thresholds on S ∈ [0, 2], and the smallest segment kept on its own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thresholds {
    /// Condition 3: a neighbour at least this similar joins the segment (paper: 1.25).
    pub merge: f32,
    /// Condition 4: a neighbour at least this similar also grows it further (paper: 1.5).
    pub seed: f32,
    /// A segment of fewer points joins an adjacent one, chosen by `absorb_by`
    /// (0 = never; the paper has no such step).
    pub absorb: u32,
    /// How such a fragment picks the segment it joins.
    pub absorb_by: AbsorbRule,
}

/// How a fragment too small to stand alone (a segment under
/// [`Thresholds::absorb`] points) picks the segment it joins.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AbsorbRule {
    /// The adjacent segment its clusters share the most k-NN edges with,
    /// smallest fragment first.
    Edges,
    /// The adjacencies in order of how different their two clusters are,
    /// least first, each joining its two segments while either is still under
    /// the size: the minimum-size step of Felzenszwalb and Huttenlocher's graph
    /// segmentation. The difference is the height step between the clusters'
    /// centroids, plus `normal_weight` metres per unit of 1 − |cos| of the
    /// normals across the boundary. On real ground a fragment so joins the
    /// surface at its own height (the ground beside a bush rather than the
    /// bush), where the edge count often picks the wrong side.
    Height {
        /// Metres of height step that a right angle between the normals counts as.
        normal_weight: f32,
    },
}

/// Segments of a frame's clusters.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Segmentation {
    /// Segment id of each cluster (`of_cluster[id - 1]`), compact from 1.
    pub of_cluster: Vec<u32>,
    /// Weak label of each segment (`labels[segment - 1]`), 0 when none.
    pub labels: Vec<u16>,
}

impl Segmentation {
    /// Number of segments.
    pub fn segments(&self) -> usize {
        self.labels.len()
    }

    /// Label each segment that holds no weak label with the class its
    /// clusters' distributions agree on: the mean of `classes` (one
    /// distribution per cluster, class `k` meaning id `k + 1`) weighted by the
    /// clusters' sizes, where its largest probability reaches `min_probability`.
    /// Clicked segments keep their click. Returns how many segments took a class.
    pub fn label_confident(&mut self, stats: &[ClusterStats], classes: &[Vec<f32>], min_probability: f32) -> usize {
        assert_eq!(stats.len(), self.of_cluster.len(), "one statistics entry per cluster");
        assert_eq!(classes.len(), self.of_cluster.len(), "one distribution per cluster");
        let width = classes.first().map_or(0, Vec::len);
        let mut sums = vec![0f64; self.segments() * width];
        let mut sizes = vec![0f64; self.segments()];
        for ((&segment, cluster), distribution) in self.of_cluster.iter().zip(stats).zip(classes) {
            let s = segment as usize - 1;
            if self.labels[s] != 0 {
                continue;
            }
            let size = f64::from(cluster.size);
            sizes[s] += size;
            for (sum, &p) in sums[s * width..(s + 1) * width].iter_mut().zip(distribution) {
                *sum += size * f64::from(p);
            }
        }
        let mut labelled = 0;
        for (s, label) in self.labels.iter_mut().enumerate() {
            if *label != 0 || sizes[s] == 0.0 {
                continue;
            }
            let (best, sum) = sums[s * width..(s + 1) * width]
                .iter()
                .enumerate()
                .fold((0, f64::NEG_INFINITY), |b, (k, &v)| if v > b.1 { (k, v) } else { b });
            if sum / sizes[s] >= f64::from(min_probability) {
                *label = best as u16 + 1;
                labelled += 1;
            }
        }
        labelled
    }
}

/// Running sums of a segment's appearance.
#[derive(Debug, Clone, Copy, Default)]
struct AppearanceSums {
    intensity: f64,
    rgb: Option<[f64; 3]>,
    points: f64,
}

impl AppearanceSums {
    fn of(a: Appearance, points: u32) -> Self {
        let w = points.max(1) as f64;
        Self {
            intensity: a.intensity as f64 * w,
            rgb: a.rgb.map(|c| c.map(|v| v as f64 * w)),
            points: w,
        }
    }

    fn add(&mut self, other: &Self) {
        self.intensity += other.intensity;
        self.rgb = match (self.rgb, other.rgb) {
            (Some(a), Some(b)) => Some([a[0] + b[0], a[1] + b[1], a[2] + b[2]]),
            _ => None,
        };
        self.points += other.points;
    }

    fn mean(&self) -> Appearance {
        Appearance {
            intensity: (self.intensity / self.points) as f32,
            rgb: self.rgb.map(|c| c.map(|v| (v / self.points) as f32)),
        }
    }
}

struct UnionFind {
    parent: Vec<u32>,
    label: Vec<u16>,
    appearance: Vec<AppearanceSums>,
}

impl UnionFind {
    fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let up = self.parent[self.parent[x as usize] as usize];
            self.parent[x as usize] = up;
            x = up;
        }
        x
    }

    /// Whether labels `a` and `b` may share a segment.
    fn compatible(a: u16, b: u16) -> bool {
        a == 0 || b == 0 || a == b
    }

    /// Join the sets of `a` and `b` unless their labels conflict; true when joined (or already one).
    fn union(&mut self, a: u32, b: u32) -> bool {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra == rb {
            return true;
        }
        let (la, lb) = (self.label[ra as usize], self.label[rb as usize]);
        if !Self::compatible(la, lb) {
            return false;
        }
        let (root, child) = (ra.min(rb), ra.max(rb));
        self.parent[child as usize] = root;
        self.label[root as usize] = la.max(lb);
        let moved = self.appearance[child as usize];
        self.appearance[root as usize].add(&moved);
        true
    }
}

/// Points in each set of `sets`, under its root (0 elsewhere).
fn points_per_root(stats: &[ClusterStats], sets: &mut UnionFind) -> Vec<u32> {
    let mut points = vec![0u32; stats.len()];
    for (c, s) in stats.iter().enumerate() {
        points[sets.find(c as u32) as usize] += s.size;
    }
    points
}

/// [`AbsorbRule::Edges`]: fragments too small to stand alone (segments under
/// `absorb` points) join the neighbour their clusters touch most (PCL's region growing drops such
/// clusters; here they keep a segment). Smallest cluster first, in passes
/// until none moves: a fragment that joined another one still too small goes
/// again. Only clusters under `absorb` points can be in such a segment.
fn absorb_by_edges(graph: &ClusterGraph, stats: &[ClusterStats], sets: &mut UnionFind, absorb: u32) {
    let mut points = points_per_root(stats, sets);
    // Smallest first, ties in id order (the sort is stable).
    let mut pending: Vec<u32> = (0..stats.len() as u32)
        .filter(|&c| stats[c as usize].size < absorb)
        .collect();
    pending.sort_by_key(|&c| stats[c as usize].size);
    let mut moved = true;
    while moved {
        moved = false;
        let mut still_small = Vec::new();
        for &c in &pending {
            let root = sets.find(c) as usize;
            if points[root] >= absorb {
                continue;
            }
            let best = graph
                .incident(c + 1)
                .iter()
                .map(|&e| &graph.edges[e as usize])
                .map(|e| (if e.a == c + 1 { e.b } else { e.a } - 1, e.edges))
                .filter(|&(o, _)| sets.find(o) as usize != root)
                .max_by_key(|&(o, edges)| (edges, std::cmp::Reverse(o)));
            if let Some((other, _)) = best {
                let total = points[root] + points[sets.find(other) as usize];
                if sets.union(c, other) {
                    points[sets.find(c) as usize] = total;
                    moved = true;
                }
            }
            if points[sets.find(c) as usize] < absorb {
                still_small.push(c);
            }
        }
        pending = still_small;
    }
}

/// [`AbsorbRule::Height`]: see there. Adjacencies between two segments
/// already large enough are left out before sorting (segments only grow, so
/// they can never join); ties go in adjacency order, so the result does not
/// depend on the sort.
fn absorb_by_height(
    graph: &ClusterGraph,
    stats: &[ClusterStats],
    sets: &mut UnionFind,
    absorb: u32,
    normal_weight: f32,
) {
    let mut points = points_per_root(stats, sets);
    let mut order: Vec<(u32, u32)> = Vec::new();
    for (k, e) in graph.edges.iter().enumerate() {
        let (a, b) = (e.a - 1, e.b - 1);
        if points[sets.find(a) as usize] >= absorb && points[sets.find(b) as usize] >= absorb {
            continue;
        }
        let step = (stats[a as usize].centroid[2] - stats[b as usize].centroid[2]).abs();
        let difference = step + normal_weight * (1.0 - e.mean_cos).max(0.0);
        // A non-negative float's bits sort as the float does.
        order.push((difference.to_bits(), k as u32));
    }
    order.sort_unstable();
    for (_, k) in order {
        let e = &graph.edges[k as usize];
        let (ra, rb) = (sets.find(e.a - 1), sets.find(e.b - 1));
        if ra == rb || (points[ra as usize] >= absorb && points[rb as usize] >= absorb) {
            continue;
        }
        let total = points[ra as usize] + points[rb as usize];
        if sets.union(ra, rb) {
            points[sets.find(ra) as usize] = total;
        }
    }
}

/// Grow segments over `graph`; see the module docs. `classes[id - 1]` is a
/// cluster's class distribution, when a network has given them.
pub fn grow(
    graph: &ClusterGraph,
    stats: &[ClusterStats],
    extras: &[ClusterExtras],
    classes: Option<&[Vec<f32>]>,
    similarity: &SimilarityConfig,
    thresholds: Thresholds,
) -> Segmentation {
    let n = graph.clusters;
    assert_eq!(stats.len(), n, "one statistics entry per cluster");
    let mut sets = UnionFind {
        parent: (0..n as u32).collect(),
        label: stats.iter().map(|s| s.label).collect(),
        appearance: stats
            .iter()
            .zip(extras)
            .map(|(s, e)| AppearanceSums::of(Appearance::of(s, e), s.size))
            .collect(),
    };
    let mut assigned = vec![false; n];
    // S of a neighbour: M_color against the whole growing segment's appearance
    // (so a chain of small steps cannot drift from road to sidewalk), the
    // other terms between the two clusters.
    let score = |sets: &mut UnionFind, s: usize, other: usize, e: usize| {
        let edge = &graph.edges[e];
        let (a, b) = (edge.a as usize - 1, edge.b as usize - 1);
        let pair = Pair {
            edge,
            stats: (&stats[a], &stats[b]),
            extras: (&extras[a], &extras[b]),
            cross: (graph.cross[a], graph.cross[b]),
            classes: classes.map(|c| (c[a].as_slice(), c[b].as_slice())),
        };
        let root = sets.find(s as u32) as usize;
        let segment = sets.appearance[root].mean();
        let neighbour = Appearance::of(&stats[other], &extras[other]);
        similarity.score_with(&pair, |t| match t {
            Term::Color => appearance_agreement(segment, neighbour),
            t => similarity.term(t, &pair),
        })
    };
    let mut queue: Vec<u32> = Vec::new();
    let run = |queue: &mut Vec<u32>, sets: &mut UnionFind, assigned: &mut [bool]| {
        let mut head = 0;
        while head < queue.len() {
            let s = queue[head] as usize;
            head += 1;
            for &e in graph.incident(s as u32 + 1) {
                let edge = &graph.edges[e as usize];
                let other = if edge.a as usize == s + 1 { edge.b } else { edge.a } as usize - 1;
                if assigned[other] && sets.find(other as u32) == sets.find(s as u32) {
                    continue;
                }
                let si = score(sets, s, other, e as usize);
                if si < thresholds.merge {
                    continue;
                }
                if !assigned[other] {
                    if sets.union(s as u32, other as u32) {
                        assigned[other] = true;
                        if si >= thresholds.seed {
                            queue.push(other as u32);
                        }
                    }
                } else if si >= thresholds.seed {
                    sets.union(s as u32, other as u32);
                }
            }
        }
        queue.clear();
    };
    // S never exceeds 2: thresholds above that (no merging) skip the growing.
    if thresholds.merge <= 2.0 {
        // The clicks grow together.
        for (c, s) in stats.iter().enumerate() {
            if s.label != 0 {
                assigned[c] = true;
                queue.push(c as u32);
            }
        }
        run(&mut queue, &mut sets, &mut assigned);
        // Then every other cluster, largest first.
        let mut rest: Vec<u32> = (0..n as u32).filter(|&c| !assigned[c as usize]).collect();
        rest.sort_by_key(|&c| std::cmp::Reverse(stats[c as usize].size));
        for c in rest {
            if !assigned[c as usize] {
                assigned[c as usize] = true;
                queue.push(c);
                run(&mut queue, &mut sets, &mut assigned);
            }
        }
    }
    if thresholds.absorb > 0 {
        match thresholds.absorb_by {
            AbsorbRule::Edges => absorb_by_edges(graph, stats, &mut sets, thresholds.absorb),
            AbsorbRule::Height { normal_weight } => {
                absorb_by_height(graph, stats, &mut sets, thresholds.absorb, normal_weight)
            }
        }
    }
    // Compact segment ids in order of the clusters' ids.
    let mut id_of_root = vec![0u32; n];
    let mut of_cluster = Vec::with_capacity(n);
    let mut labels = Vec::new();
    for c in 0..n as u32 {
        let root = sets.find(c) as usize;
        if id_of_root[root] == 0 {
            labels.push(sets.label[root]);
            id_of_root[root] = labels.len() as u32;
        }
        of_cluster.push(id_of_root[root]);
    }
    Segmentation { of_cluster, labels }
}
