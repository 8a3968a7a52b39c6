//! An octree for neighbour search with the three pruning rules of Behley et
//! al. (ICRA 2015): skip octants the query ball does not overlap (rule 1);
//! take every point of an octant the ball contains without distance tests
//! (rule 2, radius search); stop when the ball lies inside the current octant
//! (rule 3, k-NN).
//!
//! Points are reordered so each octant is a contiguous range; leaves hold up
//! to `bucket` points, stored as columns so leaf scans vectorise. The k-NN
//! graph of every point runs leaf by leaf: a leaf's queries share one list of
//! candidate leaves and each prunes it with its own bound. Ties are
//! broken by the point's original index, so results equal a brute-force
//! search exactly.

// Axis loops index several 3-arrays at once; `for a in 0..3` is the clearest form.
#![allow(clippy::needless_range_loop)]

use rayon::prelude::*;

use crate::frame::KnnGraph;

#[derive(Debug, Clone, Copy)]
struct Node {
    center: [f32; 3],
    extent: f32,
    start: u32,
    end: u32,
    /// First child in `nodes`; children are contiguous.
    first_child: u32,
    children: u8,
    /// Which octant of its parent this node is (bit 0: x, 1: y, 2: z above the centre).
    code: u8,
    /// The parent octant (the root is its own parent).
    parent: u32,
    /// A leaf whose points are all the same point (no-returns, a driver's
    /// repeated points), sorted by original index: a scan takes the first k.
    uniform: bool,
}

/// The octree over a cloud; see the module docs.
#[derive(Debug, Clone)]
pub struct Octree {
    xs: Vec<f32>,
    ys: Vec<f32>,
    zs: Vec<f32>,
    order: Vec<u32>,
    nodes: Vec<Node>,
}

/// Squared distance, computed the same way everywhere (and by the brute-force oracle).
#[inline(always)]
pub fn dist2(a: [f32; 3], b: [f32; 3]) -> f32 {
    let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    dx * dx + dy * dy + dz * dz
}

/// How far the pruning tests reach for a ball of radius `r`: a little beyond it,
/// so f32 rounding can never drop a point whose computed distance ties the
/// bound. `scale` is the query's largest |coordinate| plus the root's extent.
#[inline(always)]
fn reach(r: f32, scale: f32) -> f32 {
    r * (1.0 + 1e-5) + scale * 2e-6
}

/// A candidate as one sortable key: distance² bits above the original index.
/// Non-negative floats order like their bits, so (distance², index) order is
/// one integer compare.
#[inline(always)]
fn key(d2: f32, idx: u32) -> u64 {
    (d2.to_bits() as u64) << 32 | idx as u64
}

/// The k best candidates so far, nearest first, ordered by (distance², index).
#[derive(Debug, Clone)]
pub struct KBest {
    k: usize,
    len: usize,
    keys: Vec<u64>,
    /// Tree positions of the candidates (for warm starts).
    pos: Vec<u32>,
    /// The pruning reach of the bound (∞ until full), kept so tests need no square root.
    reach: f32,
    /// The query's scale for [`reach`].
    scale: f32,
}

impl KBest {
    /// An empty set for `k` neighbours.
    pub fn new(k: usize) -> Self {
        Self {
            k,
            len: 0,
            keys: vec![u64::MAX; k.max(1)],
            pos: vec![0; k.max(1)],
            reach: f32::INFINITY,
            scale: 0.0,
        }
    }

    fn reset(&mut self, k: usize) {
        if self.keys.len() < k {
            self.keys.resize(k, u64::MAX);
            self.pos.resize(k, 0);
        }
        self.k = k;
        self.len = 0;
        self.reach = f32::INFINITY;
    }

    /// Start from candidates known to be distinct points (the previous query's
    /// neighbours): sort them once instead of inserting one by one.
    fn warm_start(&mut self, candidates: impl Iterator<Item = (u64, u32)>, k: usize) {
        self.reset(k);
        let mut pairs: [(u64, u32); 128] = [(u64::MAX, 0); 128];
        let mut n = 0;
        for c in candidates.take(k.min(128)) {
            pairs[n] = c;
            n += 1;
        }
        pairs[..n].sort_unstable_by_key(|p| p.0);
        for (i, (key, pos)) in pairs[..n].iter().enumerate() {
            self.keys[i] = *key;
            self.pos[i] = *pos;
        }
        self.len = n;
        if n == self.k {
            self.reach = reach(self.worst_d2().sqrt(), self.scale);
        }
    }

    /// The bound as a key (all ones until full).
    #[inline(always)]
    fn worst_key(&self) -> u64 {
        if self.len == self.k {
            self.keys[self.k - 1]
        } else {
            u64::MAX
        }
    }

    /// The bound as a squared distance (∞ until full).
    #[inline(always)]
    fn worst_d2(&self) -> f32 {
        if self.len == self.k {
            d2_of(self.keys[self.k - 1])
        } else {
            f32::INFINITY
        }
    }

    /// Insert a candidate that beats the bound; one already present (a
    /// warm-start candidate met again) is ignored.
    #[inline(always)]
    fn insert(&mut self, key: u64, pos: u32) {
        let mut at = self.len;
        while at > 0 && self.keys[at - 1] > key {
            at -= 1;
        }
        if at > 0 && self.keys[at - 1] == key {
            return;
        }
        let last = if self.len < self.k {
            self.len += 1;
            self.len - 1
        } else {
            self.k - 1
        };
        // Shift right by one; when full, the old worst falls off the end.
        let mut i = last;
        while i > at {
            self.keys[i] = self.keys[i - 1];
            self.pos[i] = self.pos[i - 1];
            i -= 1;
        }
        self.keys[at] = key;
        self.pos[at] = pos;
        if self.len == self.k {
            self.reach = reach(self.worst_d2().sqrt(), self.scale);
        }
    }

    /// Neighbour indices, nearest first.
    pub fn indices(&self) -> impl Iterator<Item = u32> + '_ {
        self.keys[..self.len].iter().map(|k| *k as u32)
    }

    /// Squared distances, nearest first.
    pub fn sq_dists(&self) -> impl Iterator<Item = f32> + '_ {
        self.keys[..self.len].iter().map(|&k| d2_of(k))
    }
}

/// What a leaf scan offers its points to: the k best so far.
trait Candidates {
    /// The bound as a squared distance (∞ until full).
    fn bound(&self) -> f32;
    /// Offer the point at tree position `pos`; it goes in if its key beats the bound.
    fn offer(&mut self, key: u64, pos: usize);
}

impl Candidates for KBest {
    #[inline(always)]
    fn bound(&self) -> f32 {
        self.worst_d2()
    }

    #[inline(always)]
    fn offer(&mut self, key: u64, pos: usize) {
        if key < self.worst_key() {
            self.insert(key, pos as u32);
        }
    }
}

/// One query's k best keys in the leaf-by-leaf search: full, sorted, and
/// never offered a point twice.
struct SortedKeys<'a> {
    keys: &'a mut [u64],
    /// Whether a point went in (the bound tightened).
    changed: bool,
}

impl Candidates for SortedKeys<'_> {
    #[inline(always)]
    fn bound(&self) -> f32 {
        d2_of(self.keys[self.keys.len() - 1])
    }

    #[inline(always)]
    fn offer(&mut self, key: u64, _pos: usize) {
        let k = self.keys.len();
        if key >= self.keys[k - 1] {
            return;
        }
        let mut at = k - 1;
        while at > 0 && self.keys[at - 1] > key {
            at -= 1;
        }
        // Insert in order; the old worst falls off the end.
        self.keys.copy_within(at..k - 1, at + 1);
        self.keys[at] = key;
        self.changed = true;
    }
}

const MAX_DEPTH: u32 = 24;

/// The most points a leaf's queries take their first candidates from (the
/// leaf, or its smallest ancestor with k points); beyond, the leaf searches
/// query by query (a query's cost would grow with it).
const MAX_SEEDS: usize = 512;

/// The tree while it is being built: points as rows, partitioned in place.
struct Builder {
    points: Vec<[f32; 3]>,
    order: Vec<u32>,
    nodes: Vec<Node>,
}

impl Builder {
    fn split(&mut self, node: usize, bucket: usize, depth: u32, scratch: &mut (Vec<[f32; 3]>, Vec<u32>)) {
        let Node {
            center,
            extent,
            start,
            end,
            ..
        } = self.nodes[node];
        let (start, end) = (start as usize, end as usize);
        if end - start <= bucket {
            return;
        }
        // Copies of one point cannot be split apart: one leaf, which a scan
        // reads in index order and leaves after k points, so 10,000 copies
        // cost about what as many distinct points do.
        let first = self.points[start];
        if self.points[start..end].iter().all(|p| *p == first) {
            self.nodes[node].uniform = true;
            self.order[start..end].sort_unstable();
            return;
        }
        if depth >= MAX_DEPTH || extent < 1e-7 {
            return;
        }
        let code_of = |p: &[f32; 3]| {
            (p[0] > center[0]) as usize | ((p[1] > center[1]) as usize) << 1 | ((p[2] > center[2]) as usize) << 2
        };
        let mut counts = [0usize; 8];
        for p in &self.points[start..end] {
            counts[code_of(p)] += 1;
        }
        let mut offsets = [0usize; 8];
        for c in 1..8 {
            offsets[c] = offsets[c - 1] + counts[c - 1];
        }
        let mut fill = offsets;
        for i in start..end {
            let c = code_of(&self.points[i]);
            scratch.0[start + fill[c]] = self.points[i];
            scratch.1[start + fill[c]] = self.order[i];
            fill[c] += 1;
        }
        self.points[start..end].copy_from_slice(&scratch.0[start..end]);
        self.order[start..end].copy_from_slice(&scratch.1[start..end]);
        let first = self.nodes.len();
        let half = extent / 2.0;
        for c in (0..8).filter(|&c| counts[c] > 0) {
            let sign = |bit: usize| if c >> bit & 1 == 1 { half } else { -half };
            self.nodes.push(Node {
                center: [center[0] + sign(0), center[1] + sign(1), center[2] + sign(2)],
                extent: half,
                start: (start + offsets[c]) as u32,
                end: (start + offsets[c] + counts[c]) as u32,
                first_child: 0,
                children: 0,
                code: c as u8,
                parent: node as u32,
                uniform: false,
            });
        }
        let children = self.nodes.len() - first;
        self.nodes[node].first_child = first as u32;
        self.nodes[node].children = children as u8;
        for child in first..first + children {
            self.split(child, bucket, depth + 1, scratch);
        }
    }
}

impl Octree {
    /// Build over columns `x`, `y`, `z` with leaves of at most `bucket` points.
    pub fn build(x: &[f32], y: &[f32], z: &[f32], bucket: usize) -> Self {
        let n = x.len();
        let points: Vec<[f32; 3]> = (0..n).map(|i| [x[i], y[i], z[i]]).collect();
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in &points {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        if n == 0 {
            (lo, hi) = ([0.0; 3], [0.0; 3]);
        }
        let center = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, (lo[2] + hi[2]) / 2.0];
        let half = (0..3).map(|a| (hi[a] - lo[a]) / 2.0).fold(0.0f32, f32::max);
        // A hair larger than the bounds so every point is strictly inside.
        let extent = half * (1.0 + 1e-6) + 1e-6;
        let mut b = Builder {
            points,
            order: (0..n as u32).collect(),
            nodes: Vec::with_capacity(2 * n / bucket.max(1) + 1),
        };
        b.nodes.push(Node {
            center,
            extent,
            start: 0,
            end: n as u32,
            first_child: 0,
            children: 0,
            code: 0,
            parent: 0,
            uniform: false,
        });
        let mut scratch = (vec![[0.0f32; 3]; n], vec![0u32; n]);
        b.split(0, bucket.max(1), 0, &mut scratch);
        Octree {
            xs: b.points.iter().map(|p| p[0]).collect(),
            ys: b.points.iter().map(|p| p[1]).collect(),
            zs: b.points.iter().map(|p| p[2]).collect(),
            order: b.order,
            nodes: b.nodes,
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.order.len()
    }

    /// Whether the tree holds no point.
    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// Original indices in tree order (each octant is a contiguous range of it).
    pub fn order(&self) -> &[u32] {
        &self.order
    }

    /// Number of octants.
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// The scale of a query for [`reach`]: its largest |coordinate| plus the root's extent.
    #[inline(always)]
    fn scale_of(&self, q: [f32; 3]) -> f32 {
        q[0].abs().max(q[1].abs()).max(q[2].abs())
            + self.nodes.first().map_or(0.0, |r| {
                r.extent + r.center[0].abs().max(r.center[1].abs()).max(r.center[2].abs())
            })
    }

    #[inline(always)]
    fn point(&self, i: usize) -> [f32; 3] {
        [self.xs[i], self.ys[i], self.zs[i]]
    }

    /// Rule 1: the ball reaching `r` around `q` touches the octant.
    #[inline(always)]
    fn overlaps(q: [f32; 3], r: f32, n: &Node) -> bool {
        if r == f32::INFINITY {
            return true;
        }
        let mut d2 = 0.0;
        for a in 0..3 {
            let d = (q[a] - n.center[a]).abs() - n.extent;
            if d > 0.0 {
                d2 += d * d;
            }
        }
        d2 <= r * r
    }

    /// Rule 3: the ball lies strictly inside the octant.
    #[inline(always)]
    fn inside(q: [f32; 3], r: f32, n: &Node) -> bool {
        if r == f32::INFINITY {
            return false;
        }
        (0..3).all(|a| (q[a] - n.center[a]).abs() + r < n.extent)
    }

    /// Rule 2: the ball of radius `r` contains the whole octant (`scale` as for [`reach`]).
    #[inline(always)]
    fn contains(q: [f32; 3], scale: f32, r: f32, n: &Node) -> bool {
        let mut d2 = 0.0;
        for a in 0..3 {
            let d = (q[a] - n.center[a]).abs() + n.extent;
            d2 += d * d;
        }
        let r = r - (reach(r, scale) - r);
        r > 0.0 && d2 <= r * r
    }

    /// Scan the points of a leaf into `best`.
    #[inline(always)]
    fn scan_leaf(&self, n: &Node, q: [f32; 3], best: &mut KBest) {
        let (s, e) = (n.start as usize, n.end as usize);
        if n.uniform {
            // One distance for all; keys rise with the index, so stop at the first that loses.
            let d2 = dist2(self.point(s), q);
            for i in s..e {
                count_scanned(1);
                let k = key(d2, self.order[i]);
                if d2 > best.worst_d2() || k >= best.worst_key() {
                    break;
                }
                best.insert(k, i as u32);
            }
            return;
        }
        count_scanned(e - s);
        self.scan_range(s..e, q, best);
    }

    /// Offer the points at tree positions `range` to `best`: distances first,
    /// in a loop the compiler vectorises; then the points under the bound,
    /// marked in a bit mask built without branches, one by one.
    #[inline(always)]
    fn scan_range(&self, range: std::ops::Range<usize>, q: [f32; 3], best: &mut impl Candidates) {
        let s = range.start;
        let (xs, ys, zs) = (&self.xs[range.clone()], &self.ys[range.clone()], &self.zs[range]);
        let mut d2 = [0f32; 64];
        for chunk in 0..xs.len().div_ceil(64) {
            let (c0, c1) = (chunk * 64, ((chunk + 1) * 64).min(xs.len()));
            for i in c0..c1 {
                let (dx, dy, dz) = (xs[i] - q[0], ys[i] - q[1], zs[i] - q[2]);
                d2[i - c0] = dx * dx + dy * dy + dz * dz;
            }
            let bound = best.bound();
            let mut beat = 0u64;
            for (j, &d) in d2[..c1 - c0].iter().enumerate() {
                beat |= ((d <= bound) as u64) << j;
            }
            while beat != 0 {
                let j = beat.trailing_zeros() as usize;
                beat &= beat - 1;
                // The bound tightens as candidates go in: `offer` tests against the current one.
                best.offer(key(d2[j], self.order[s + c0 + j]), s + c0 + j);
            }
        }
    }

    /// Top-down search of a subtree; true when the ball lies inside it (done).
    fn knn_down(&self, node: usize, q: [f32; 3], best: &mut KBest) -> bool {
        let n = &self.nodes[node];
        if n.children == 0 {
            self.scan_leaf(n, q, best);
            return Self::inside(q, best.reach, n);
        }
        let code = (q[0] > n.center[0]) as u8 | ((q[1] > n.center[1]) as u8) << 1 | ((q[2] > n.center[2]) as u8) << 2;
        let children = n.first_child as usize..n.first_child as usize + n.children as usize;
        // The octant holding the query first: it shrinks the ball fastest.
        if let Some(c) = children.clone().find(|&c| self.nodes[c].code == code) {
            if self.knn_down(c, q, best) {
                return true;
            }
        }
        for c in children {
            if self.nodes[c].code != code && Self::overlaps(q, best.reach, &self.nodes[c]) && self.knn_down(c, q, best)
            {
                return true;
            }
        }
        Self::inside(q, best.reach, n)
    }

    /// Bottom-up search from `leaf` (the query's own): climb while the ball
    /// leaves the current octant, searching the siblings it touches.
    fn knn_up(&self, leaf: usize, q: [f32; 3], best: &mut KBest) {
        self.scan_leaf(&self.nodes[leaf], q, best);
        let mut child = leaf;
        while child != 0 && !Self::inside(q, best.reach, &self.nodes[child]) {
            let parent = self.nodes[child].parent as usize;
            let p = &self.nodes[parent];
            for c in p.first_child as usize..p.first_child as usize + p.children as usize {
                if c != child && Self::overlaps(q, best.reach, &self.nodes[c]) {
                    self.knn_down(c, q, best);
                }
            }
            child = parent;
        }
    }

    /// The `k` nearest neighbours of `q` (ties by index), into `best`.
    pub fn knn(&self, q: [f32; 3], k: usize, best: &mut KBest) {
        best.reset(k.min(self.len()));
        best.scale = self.scale_of(q);
        if best.k > 0 {
            self.knn_down(0, q, best);
        }
    }

    fn radius_node(&self, node: usize, q: [f32; 3], scale: f32, r: f32, out: &mut Vec<u32>) {
        let n = &self.nodes[node];
        if Self::contains(q, scale, r, n) {
            out.extend_from_slice(&self.order[n.start as usize..n.end as usize]);
        } else if n.uniform {
            if dist2(self.point(n.start as usize), q) <= r * r {
                out.extend_from_slice(&self.order[n.start as usize..n.end as usize]);
            }
        } else if n.children == 0 {
            let r2 = r * r;
            for i in n.start as usize..n.end as usize {
                if dist2(self.point(i), q) <= r2 {
                    out.push(self.order[i]);
                }
            }
        } else {
            for c in n.first_child as usize..n.first_child as usize + n.children as usize {
                if Self::overlaps(q, reach(r, scale), &self.nodes[c]) {
                    self.radius_node(c, q, scale, r, out);
                }
            }
        }
    }

    /// Original indices of every point within `radius` of `q` (distance ≤ radius), in no order.
    pub fn radius(&self, q: [f32; 3], radius: f32, out: &mut Vec<u32>) {
        out.clear();
        if !self.is_empty() {
            self.radius_node(0, q, self.scale_of(q), radius, out);
        }
    }

    /// The k-NN graph of the tree's own points, rows in original order.
    ///
    /// All points' neighbours are wanted at once, so the search runs leaf by
    /// leaf ([`Octree::knn_of_leaf`]): a leaf's queries share one candidate
    /// list of leaves, and each query prunes that list with its own bound as
    /// it tightens. Leaves the batch does not suit (fewer points than `k`,
    /// or all one point) search query by query, bottom-up from their leaf and
    /// warm-started with the previous query's neighbours.
    pub fn knn_graph(&self, k: usize) -> KnnGraph {
        let n = self.len();
        let k = k.min(n);
        let mut indices = vec![0u32; n * k];
        let mut sq_dists = vec![0f32; n * k];
        if k == 0 {
            return KnnGraph { k, indices, sq_dists };
        }
        let bounds = self.leaf_bounds();
        let leaves: Vec<u32> = (0..self.nodes.len() as u32)
            .filter(|&i| {
                self.nodes[i as usize].children == 0 && self.nodes[i as usize].end > self.nodes[i as usize].start
            })
            .collect();
        let rows = GraphRows {
            indices: indices.as_mut_ptr(),
            sq_dists: sq_dists.as_mut_ptr(),
            k,
        };
        leaves.par_iter().for_each_init(
            || LeafSearch::new(k),
            |search, &leaf| {
                let rows = &rows;
                // The leaf's points and, for a leaf of fewer than k, its smallest
                // ancestor's that has k: every query's first k candidates.
                let mut seed = leaf as usize;
                while seed != 0 && ((self.nodes[seed].end - self.nodes[seed].start) as usize) < k {
                    seed = self.nodes[seed].parent as usize;
                }
                let seeds = (self.nodes[seed].end - self.nodes[seed].start) as usize;
                if self.nodes[leaf as usize].uniform || seeds > MAX_SEEDS {
                    self.knn_of_leaf_query_by_query(leaf as usize, k, search, rows);
                } else {
                    self.knn_of_leaf(leaf as usize, seed, k, &bounds, search, rows);
                }
            },
        );
        KnnGraph { k, indices, sq_dists }
    }

    /// The tight bounds (lowest, highest corner) of each leaf's points, by node index.
    fn leaf_bounds(&self) -> Vec<([f32; 3], [f32; 3])> {
        self.nodes
            .par_iter()
            .map(|n| {
                let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
                if n.children == 0 {
                    for i in n.start as usize..n.end as usize {
                        let p = self.point(i);
                        for a in 0..3 {
                            lo[a] = lo[a].min(p[a]);
                            hi[a] = hi[a].max(p[a]);
                        }
                    }
                }
                (lo, hi)
            })
            .collect()
    }

    /// The neighbours of leaf `leaf`'s points, all at once. Each query's k
    /// nearest among the points of `seed` (the leaf, or its smallest ancestor
    /// holding k points; a selection, no insertions) bound its search; the
    /// largest of those bounds gathers the leaf's candidate leaves once,
    /// nearest first; each query then scans only the candidates its own,
    /// tightening bound still reaches.
    fn knn_of_leaf(
        &self,
        leaf: usize,
        seed: usize,
        k: usize,
        bounds: &[([f32; 3], [f32; 3])],
        s: &mut LeafSearch,
        rows: &GraphRows,
    ) {
        let node = &self.nodes[leaf];
        let (start, end) = (node.start as usize, node.end as usize);
        let m = end - start;
        s.keys.clear();
        s.keys.resize(m * k, u64::MAX);
        s.reach.clear();
        // 1. Among the seed's points.
        let (xs, ys, zs) = (&self.xs[start..end], &self.ys[start..end], &self.zs[start..end]);
        let seed_range = self.nodes[seed].start as usize..self.nodes[seed].end as usize;
        let (sx, sy, sz) = (
            &self.xs[seed_range.clone()],
            &self.ys[seed_range.clone()],
            &self.zs[seed_range.clone()],
        );
        let seed_order = &self.order[seed_range.clone()];
        let mut widest = 0f32;
        for qi in 0..m {
            let q = [xs[qi], ys[qi], zs[qi]];
            s.own.clear();
            s.own.extend((0..sx.len()).map(|j| {
                let (dx, dy, dz) = (sx[j] - q[0], sy[j] - q[1], sz[j] - q[2]);
                key(dx * dx + dy * dy + dz * dz, seed_order[j])
            }));
            if sx.len() > k {
                s.own.select_nth_unstable(k - 1);
            }
            let best = &mut s.keys[qi * k..(qi + 1) * k];
            best.copy_from_slice(&s.own[..k]);
            best.sort_unstable();
            let r = reach(d2_of(best[k - 1]).sqrt(), self.scale_of(q));
            s.reach.push(r);
            widest = widest.max(r);
        }
        // 2. The candidate leaves: every leaf within the widest reach of this leaf's points, nearest first.
        let (lo, hi) = bounds[leaf];
        let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, (lo[2] + hi[2]) / 2.0];
        s.candidates.clear();
        s.stack.clear();
        s.stack.push(0);
        while let Some(i) = s.stack.pop() {
            let n = &self.nodes[i as usize];
            let octant = (n.center.map(|c| c - n.extent), n.center.map(|c| c + n.extent));
            let gap2 = box_gap2((lo, hi), octant);
            if gap2 > widest * widest || n.end == n.start || i as usize == seed {
                continue;
            }
            if n.children > 0 {
                s.stack.extend(n.first_child..n.first_child + n.children as u32);
            } else {
                s.candidates.push((box_dist2(centre, bounds[i as usize]), i));
            }
        }
        s.candidates.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        // 3. Each query scans the candidates its own bound reaches.
        for qi in 0..m {
            let q = [xs[qi], ys[qi], zs[qi]];
            let scale = self.scale_of(q);
            let best = &mut s.keys[qi * k..(qi + 1) * k];
            let mut r = s.reach[qi];
            for &(_, c) in &s.candidates {
                if box_dist2(q, bounds[c as usize]) > r * r {
                    continue;
                }
                let c = &self.nodes[c as usize];
                let mut keys = SortedKeys {
                    keys: best,
                    changed: false,
                };
                self.scan_range(c.start as usize..c.end as usize, q, &mut keys);
                if keys.changed {
                    r = reach(d2_of(best[k - 1]).sqrt(), scale);
                }
            }
            // SAFETY: `order` is a permutation, so each row is written by exactly one query,
            // and the buffers outlive the parallel loop.
            unsafe { rows.write(self.order[start + qi] as usize, best) };
        }
    }

    /// The neighbours of leaf `leaf`'s points one query at a time.
    fn knn_of_leaf_query_by_query(&self, leaf: usize, k: usize, s: &mut LeafSearch, rows: &GraphRows) {
        let node = &self.nodes[leaf];
        s.warm.clear();
        for t in node.start as usize..node.end as usize {
            let q = self.point(t);
            let best = &mut s.best;
            best.scale = self.scale_of(q);
            best.warm_start(
                s.warm
                    .iter()
                    .map(|&p| (key(dist2(self.point(p as usize), q), self.order[p as usize]), p)),
                k,
            );
            self.knn_up(leaf, q, best);
            s.warm.clear();
            s.warm.extend_from_slice(&best.pos[..best.len]);
            // SAFETY: as in `knn_of_leaf`.
            unsafe { rows.write(self.order[t] as usize, &best.keys[..best.len]) };
        }
    }
}

/// The squared distance of a key.
#[inline(always)]
fn d2_of(key: u64) -> f32 {
    f32::from_bits((key >> 32) as u32)
}

/// Squared gap between two boxes given by (lowest, highest) corners (0 where they touch).
#[inline(always)]
fn box_gap2(a: ([f32; 3], [f32; 3]), b: ([f32; 3], [f32; 3])) -> f32 {
    let mut d2 = 0.0;
    for i in 0..3 {
        let g = (b.0[i] - a.1[i]).max(a.0[i] - b.1[i]).max(0.0);
        d2 += g * g;
    }
    d2
}

/// Squared distance from `q` to a box (0 inside).
#[inline(always)]
fn box_dist2(q: [f32; 3], b: ([f32; 3], [f32; 3])) -> f32 {
    box_gap2((q, q), b)
}

/// What one thread reuses from leaf to leaf.
struct LeafSearch {
    /// Per query of the leaf, its k best keys, sorted.
    keys: Vec<u64>,
    /// Per query, the pruning reach of its bound.
    reach: Vec<f32>,
    /// One query's keys to the leaf's own points.
    own: Vec<u64>,
    /// Candidate leaves: (squared distance from the leaf's centre, node).
    candidates: Vec<(f32, u32)>,
    stack: Vec<u32>,
    /// The query-by-query search's set and warm start.
    best: KBest,
    warm: Vec<u32>,
}

impl LeafSearch {
    fn new(k: usize) -> Self {
        Self {
            keys: Vec::new(),
            reach: Vec::new(),
            own: Vec::new(),
            candidates: Vec::new(),
            stack: Vec::new(),
            best: KBest::new(k),
            warm: Vec::with_capacity(k),
        }
    }
}

/// The graph's two row buffers, written by many threads, each row by one.
struct GraphRows {
    indices: *mut u32,
    sq_dists: *mut f32,
    k: usize,
}

// SAFETY: threads write disjoint rows (see `write`).
unsafe impl Send for GraphRows {}
unsafe impl Sync for GraphRows {}

impl GraphRows {
    /// Write row `row` from sorted keys.
    ///
    /// # Safety
    /// No other thread writes `row`, and the buffers outlive the call.
    unsafe fn write(&self, row: usize, keys: &[u64]) {
        for (j, &key) in keys.iter().enumerate().take(self.k) {
            *self.indices.add(row * self.k + j) = key as u32;
            *self.sq_dists.add(row * self.k + j) = d2_of(key);
        }
    }
}

#[cfg(test)]
thread_local! {
    /// Points a leaf scan looked at on this thread (tests only).
    static SCANNED: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// Count points a leaf scan looked at (tests only; nothing in the product build).
#[inline(always)]
fn count_scanned(_n: usize) {
    #[cfg(test)]
    SCANNED.with(|c| c.set(c.get() + _n as u64));
}

/// The brute-force oracle: the `k` nearest of `points` to `q` by (distance², index).
pub fn brute_knn(points: &[[f32; 3]], q: [f32; 3], k: usize) -> Vec<(f32, u32)> {
    let mut all: Vec<(f32, u32)> = points
        .iter()
        .enumerate()
        .map(|(i, p)| (dist2(*p, q), i as u32))
        .collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    all.truncate(k);
    all
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` points scattered over a 40 m × 40 m × 3 m block (a xorshift, fixed seed).
    fn scattered(n: usize) -> Vec<[f32; 3]> {
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        (0..n)
            .map(|_| [next() * 40.0 - 20.0, next() * 40.0 - 20.0, next() * 3.0])
            .collect()
    }

    fn tree_of(points: &[[f32; 3]]) -> Octree {
        let col = |a: usize| points.iter().map(|p| p[a]).collect::<Vec<_>>();
        Octree::build(&col(0), &col(1), &col(2), 32)
    }

    /// Points every query's leaf scans look at, for a k-NN query of each point.
    fn scanned_for_all(tree: &Octree, points: &[[f32; 3]], k: usize) -> u64 {
        SCANNED.with(|c| c.set(0));
        let mut best = KBest::new(k);
        for &q in points {
            tree.knn(q, k, &mut best);
        }
        SCANNED.with(|c| c.get())
    }

    #[test]
    fn every_way_a_leaf_is_searched_equals_brute_force() {
        // Leaves of at most 8 points: with k = 4 a leaf seeds its own queries, with k = 40 its
        // ancestor does, and with k = 700 no ancestor under MAX_SEEDS holds k (query by query).
        let points = scattered(3_000);
        let col = |a: usize| points.iter().map(|p| p[a]).collect::<Vec<_>>();
        let tree = Octree::build(&col(0), &col(1), &col(2), 8);
        for k in [4, 40, 700] {
            let graph = tree.knn_graph(k);
            for q in (0..points.len()).step_by(37) {
                let want = brute_knn(&points, points[q], k);
                let got: Vec<(f32, u32)> = (0..k)
                    .map(|j| (graph.sq_dists[q * k + j], graph.indices[q * k + j]))
                    .collect();
                assert_eq!(got, want, "k = {k}, query {q}");
            }
        }
    }

    #[test]
    fn ten_thousand_copies_of_one_point_cost_no_more_than_twice_the_cloud_without_them() {
        let real = scattered(30_000);
        let mut with_copies = real.clone();
        // Spread among the real points, as a driver's no-returns are.
        for i in 0..10_000 {
            with_copies.insert(i * 3, [1.25, -3.5, 0.75]);
        }
        let k = 16;
        let without = scanned_for_all(&tree_of(&real), &real, k);
        let tree = tree_of(&with_copies);
        let with = scanned_for_all(&tree, &with_copies, k);
        assert!(
            with <= 2 * without,
            "{with} points scanned with the copies, {without} without"
        );
        // Still exact: every copy's neighbours are the 16 lowest-indexed copies, and
        // the graph equals brute force for copies and for real points alike.
        let graph = tree.knn_graph(k);
        for q in (0..with_copies.len()).step_by(997).chain([0, 3, 29_997]) {
            let want: Vec<u32> = brute_knn(&with_copies, with_copies[q], k).iter().map(|p| p.1).collect();
            assert_eq!(&graph.indices[q * k..(q + 1) * k], &want[..], "query {q}");
        }
        let mut near = Vec::new();
        tree.radius([1.25, -3.5, 0.75], 0.01, &mut near);
        assert_eq!(near.len(), 10_000, "a radius search takes every copy at once");
    }
}
