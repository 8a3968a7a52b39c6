//! The cluster graph: which region-expansion clusters touch, and how.
//!
//! Two clusters are adjacent when a k-NN edge joins a point of one to a point
//! of the other. Each adjacency keeps the number of joining edges (boundary
//! strength), the mean |cos| of the normal angle across them and the mean
//! distance of a neighbour from the point's tangent plane (the step between
//! the two surfaces). One pass over the k-NN graph in point order finds the
//! edges that cross between clusters, each filed under its lower cluster;
//! then, cluster by cluster in parallel, a per-thread stamp array sums each
//! cluster's adjacencies to higher ones without hashing or sorting the edges.

use rayon::prelude::*;

use crate::frame::{KnnGraph, PointCloud};

/// One adjacency of the cluster graph, `a < b` (cluster ids from 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClusterEdge {
    /// The lower cluster id.
    pub a: u32,
    /// The higher cluster id.
    pub b: u32,
    /// k-NN edges joining the two, either direction.
    pub edges: u32,
    /// Mean |cos| of the angle between the normals at the two ends.
    pub mean_cos: f32,
    /// Mean distance of a neighbour from the point's tangent plane, metres.
    pub mean_offset: f32,
}

/// The adjacencies of a frame's clusters; see the module docs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ClusterGraph {
    /// Number of clusters (ids `1..=clusters`).
    pub clusters: usize,
    /// Every adjacency once, in order of (a, b).
    pub edges: Vec<ClusterEdge>,
    /// k-NN edges leaving each cluster for another, `cross[id - 1]`.
    pub cross: Vec<u32>,
    offsets: Vec<u32>,
    incident: Vec<u32>,
}

impl ClusterGraph {
    /// A graph of `clusters` clusters with these adjacencies (each pair once,
    /// `a < b`) and cross-edge counts per cluster.
    pub fn from_edges(clusters: usize, edges: Vec<ClusterEdge>, cross: Vec<u32>) -> Self {
        assert_eq!(cross.len(), clusters, "one cross-edge count per cluster");
        for e in &edges {
            assert!(
                e.a < e.b && e.b as usize <= clusters,
                "edge {}-{} out of range",
                e.a,
                e.b
            );
        }
        // Cluster `id`'s edges are `offsets[id - 1]..offsets[id]`.
        let offsets = starts_by_key(
            clusters,
            edges.iter().flat_map(|e| [e.a as usize - 1, e.b as usize - 1]),
        );
        let mut fill = offsets.clone();
        let mut incident = vec![0u32; offsets[clusters] as usize];
        for (k, e) in edges.iter().enumerate() {
            for c in [e.a, e.b] {
                let slot = &mut fill[c as usize - 1];
                incident[*slot as usize] = k as u32;
                *slot += 1;
            }
        }
        Self {
            clusters,
            edges,
            cross,
            offsets,
            incident,
        }
    }

    /// The indices into [`ClusterGraph::edges`] of the adjacencies of cluster `id`.
    pub fn incident(&self, id: u32) -> &[u32] {
        let i = id as usize - 1;
        &self.incident[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }

    /// The adjacency of clusters `a` and `b`, when they touch.
    pub fn edge(&self, a: u32, b: u32) -> Option<&ClusterEdge> {
        let (a, b) = (a.min(b), a.max(b));
        self.incident(a)
            .iter()
            .map(|&e| &self.edges[e as usize])
            .find(|e| e.a == a && e.b == b)
    }
}

/// The first half of a counting sort: for items with keys in `0..keys`, the
/// starts of each key's run once the items are placed in key order (key `c`'s
/// are `start[c]..start[c + 1]`).
fn starts_by_key(keys: usize, of: impl Iterator<Item = usize>) -> Vec<u32> {
    let mut start = vec![0u32; keys + 1];
    for c in of {
        start[c + 1] += 1;
    }
    for i in 1..start.len() {
        start[i] += start[i - 1];
    }
    start
}

/// The running sums of one adjacency while it is being aggregated.
#[derive(Debug, Clone, Copy)]
struct Tally {
    b: u32,
    edges: u32,
    cos_sum: f32,
    offset_sum: f32,
}

/// Clusters per parallel task of the graph's aggregation.
const CHUNK: usize = 512;

/// Points per parallel task of the pass that finds crossing edges.
const BLOCK: usize = 8192;

/// One k-NN edge joining clusters `a < b`, either direction.
#[derive(Debug, Clone, Copy)]
struct Crossing {
    a: u32,
    b: u32,
    cos: f32,
    offset: f32,
}

/// One block's crossing edges, bucketed by the chunk of their lower cluster
/// (in point order within a bucket), and the edges leaving each cluster as
/// runs `(cluster, count)`: a scan keeps a cluster's points together, so
/// runs are few.
struct BlockCrossings {
    buckets: Vec<Vec<Crossing>>,
    leaving: Vec<(u32, u32)>,
}

/// The k-NN edges that leave their cluster, found in one pass over the points
/// in their own order (the cloud's scan order keeps a point's neighbours near
/// it in memory; visiting the points cluster by cluster jumped about), block
/// by block of points.
fn crossings(
    knn: &KnnGraph,
    k: usize,
    cluster: &[u32],
    chunks: usize,
    normals: &[[f32; 3]],
    points: &PointCloud,
) -> Vec<BlockCrossings> {
    (0..cluster.len().div_ceil(BLOCK))
        .into_par_iter()
        .map(|b| {
            let mut buckets = vec![Vec::new(); chunks];
            let mut leaving: Vec<(u32, u32)> = Vec::new();
            for i in b * BLOCK..((b + 1) * BLOCK).min(cluster.len()) {
                let from = cluster[i];
                let (ni, pi) = (normals[i], points.position(i));
                let mut left = 0;
                for &j in &knn.indices[i * knn.k..i * knn.k + k] {
                    let j = j as usize;
                    let to = cluster[j];
                    if to == from {
                        continue;
                    }
                    left += 1;
                    let nj = normals[j];
                    let pj = points.position(j);
                    let cos = (ni[0] * nj[0] + ni[1] * nj[1] + ni[2] * nj[2]).abs();
                    let offset = (ni[0] * (pj[0] - pi[0]) + ni[1] * (pj[1] - pi[1]) + ni[2] * (pj[2] - pi[2])).abs();
                    let (a, b) = (from.min(to), from.max(to));
                    buckets[(a as usize - 1) / CHUNK].push(Crossing { a, b, cos, offset });
                }
                match leaving.last_mut() {
                    Some((c, n)) if *c == from => *n += left,
                    _ if left > 0 => leaving.push((from, left)),
                    _ => {}
                }
            }
            BlockCrossings { buckets, leaving }
        })
        .collect()
}

/// The crossings of chunk `chunk` (clusters `lo..hi`, from 0) grouped by their
/// lower cluster with a counting sort, in point order within a cluster, so the
/// sums over them do not depend on the thread count: cluster `lo + c`'s are
/// `list[start[c]..start[c + 1]]`.
fn group_by_cluster(blocks: &[BlockCrossings], chunk: usize, lo: usize, hi: usize) -> (Vec<u32>, Vec<Crossing>) {
    let bucket = || blocks.iter().flat_map(|b| &b.buckets[chunk]);
    let start = starts_by_key(hi - lo, bucket().map(|x| x.a as usize - 1 - lo));
    let mut fill = start.clone();
    let mut list = vec![
        Crossing {
            a: 0,
            b: 0,
            cos: 0.0,
            offset: 0.0
        };
        start[hi - lo] as usize
    ];
    for &x in bucket() {
        let slot = &mut fill[x.a as usize - 1 - lo];
        list[*slot as usize] = x;
        *slot += 1;
    }
    (start, list)
}

/// Build the cluster graph of `cluster` (ids from 1, `clusters` of them) over
/// the `k` nearest neighbours of each point in `knn` (at most its own k).
pub fn cluster_graph(
    knn: &KnnGraph,
    k: usize,
    cluster: &[u32],
    clusters: usize,
    normals: &[[f32; 3]],
    points: &PointCloud,
) -> ClusterGraph {
    let k = k.clamp(1, knn.k.max(1)).min(knn.k);
    let chunk_count = clusters.div_ceil(CHUNK);
    let blocks = crossings(knn, k, cluster, chunk_count, normals, points);
    // Each chunk of lower clusters in parallel, with its own stamp array:
    // every adjacency once, in order of (a, b).
    let chunks: Vec<Vec<ClusterEdge>> = (0..chunk_count)
        .into_par_iter()
        .map_init(
            || vec![u32::MAX; clusters],
            |slot, chunk| {
                let (lo, hi) = (chunk * CHUNK, ((chunk + 1) * CHUNK).min(clusters));
                let (start, list) = group_by_cluster(&blocks, chunk, lo, hi);
                let mut edges = Vec::new();
                let mut tallies: Vec<Tally> = Vec::new();
                for c in 0..hi - lo {
                    tallies.clear();
                    for x in &list[start[c] as usize..start[c + 1] as usize] {
                        let s = &mut slot[x.b as usize - 1];
                        if *s == u32::MAX {
                            *s = tallies.len() as u32;
                            tallies.push(Tally {
                                b: x.b,
                                edges: 0,
                                cos_sum: 0.0,
                                offset_sum: 0.0,
                            });
                        }
                        let t = &mut tallies[*s as usize];
                        t.edges += 1;
                        t.cos_sum += x.cos;
                        t.offset_sum += x.offset;
                    }
                    for t in &tallies {
                        slot[t.b as usize - 1] = u32::MAX;
                    }
                    tallies.sort_unstable_by_key(|t| t.b);
                    edges.extend(tallies.iter().map(|t| ClusterEdge {
                        a: (lo + c) as u32 + 1,
                        b: t.b,
                        edges: t.edges,
                        mean_cos: t.cos_sum / t.edges as f32,
                        mean_offset: t.offset_sum / t.edges as f32,
                    }));
                }
                edges
            },
        )
        .collect();
    let mut cross = vec![0u32; clusters];
    for &(c, n) in blocks.iter().flat_map(|b| &b.leaving) {
        cross[c as usize - 1] += n;
    }
    ClusterGraph::from_edges(clusters, chunks.concat(), cross)
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;
    use crate::rng::Rng;

    /// A random cloud, clusters and k-NN lists (neighbours need not be near:
    /// the graph only reads the lists), spanning several point blocks and
    /// cluster chunks, against a brute-force tally of every crossing edge.
    #[test]
    fn graph_matches_a_brute_force_tally_across_blocks_and_chunks() {
        let (n, k, clusters) = (3 * BLOCK + 77, 6, 2 * CHUNK + 40);
        let mut rng = Rng::new(11, 0);
        let mut points = PointCloud::with_capacity(n);
        let mut normals = Vec::with_capacity(n);
        for _ in 0..n {
            points.push(
                rng.range(-20.0, 20.0),
                rng.range(-20.0, 20.0),
                rng.range(-2.0, 2.0),
                0.5,
            );
            let v = [rng.normal(), rng.normal(), rng.normal()];
            let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-6);
            normals.push(v.map(|c| c / len));
        }
        // Runs of points share a cluster, as in a scan, with every id used.
        let cluster: Vec<u32> = (0..n).map(|i| (i * clusters / n) as u32 + 1).collect();
        // Neighbours mostly close in index (the same or the next cluster), some far.
        let indices: Vec<u32> = (0..n * k)
            .map(|e| {
                let i = e / k;
                let j = if rng.chance(0.1) {
                    rng.below(n)
                } else {
                    (i + rng.below(40)).saturating_sub(20).min(n - 1)
                };
                j as u32
            })
            .collect();
        let knn = KnnGraph {
            k,
            sq_dists: vec![0.0; indices.len()],
            indices,
        };
        let used = 4;
        let graph = cluster_graph(&knn, used, &cluster, clusters, &normals, &points);

        let mut tally: BTreeMap<(u32, u32), (u32, f64, f64)> = BTreeMap::new();
        let mut cross = vec![0u32; clusters];
        for i in 0..n {
            for &j in &knn.indices[i * k..i * k + used] {
                let (ci, cj) = (cluster[i], cluster[j as usize]);
                if ci == cj {
                    continue;
                }
                cross[ci as usize - 1] += 1;
                let (ni, pi, pj) = (normals[i], points.position(i), points.position(j as usize));
                let nj = normals[j as usize];
                let cos = (0..3).map(|a| ni[a] * nj[a]).sum::<f32>().abs() as f64;
                let offset = (0..3).map(|a| ni[a] * (pj[a] - pi[a])).sum::<f32>().abs() as f64;
                let t = tally.entry((ci.min(cj), ci.max(cj))).or_default();
                t.0 += 1;
                t.1 += cos;
                t.2 += offset;
            }
        }
        assert!(tally.len() > clusters, "the test graph should have many adjacencies");
        assert_eq!(graph.cross, cross);
        assert_eq!(graph.edges.len(), tally.len());
        for (e, (&(a, b), &(edges, cos, offset))) in graph.edges.iter().zip(&tally) {
            assert_eq!((e.a, e.b, e.edges), (a, b, edges));
            assert!((e.mean_cos as f64 - cos / edges as f64).abs() < 1e-4, "{a}-{b} cos");
            assert!(
                (e.mean_offset as f64 - offset / edges as f64).abs() < 1e-3,
                "{a}-{b} offset"
            );
            assert_eq!(graph.edge(a, b), Some(e));
        }
    }
}
