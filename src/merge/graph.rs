//! The cluster graph: which region-expansion clusters touch, and how.
//!
//! Two clusters are adjacent when a k-NN edge joins a point of one to a point
//! of the other. Each adjacency keeps the number of joining edges (boundary
//! strength), the mean |cos| of the normal angle across them and the mean
//! distance of a neighbour from the point's tangent plane (the step between
//! the two surfaces). One pass over the k-NN graph in point order finds the
//! edges that cross between clusters; then, cluster by cluster in parallel, a
//! per-thread stamp array collects each cluster's neighbours without hashing
//! or sorting the edges.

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
    /// Every adjacency once, in a deterministic order.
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

/// Directed counts from one cluster to a neighbour.
#[derive(Debug, Clone, Copy)]
struct Directed {
    to: u32,
    edges: u32,
    cos_sum: f32,
    offset_sum: f32,
}

/// Clusters per parallel task of the graph's aggregation.
const CHUNK: usize = 512;

/// Points per parallel task of the pass that finds crossing edges.
const BLOCK: usize = 8192;

/// One k-NN edge from a point of cluster `from` to a point of another cluster.
#[derive(Debug, Clone, Copy)]
struct Crossing {
    from: u32,
    to: u32,
    cos: f32,
    offset: f32,
}

/// The k-NN edges that leave their cluster, found in one pass over the points
/// in their own order (the cloud's scan order keeps a point's neighbours near
/// it in memory; visiting the points cluster by cluster jumped about). Block by
/// block of points, each block's bucketed by the chunk of clusters they leave:
/// `[block][chunk]`, in point order within a bucket.
fn crossings(
    knn: &KnnGraph,
    k: usize,
    cluster: &[u32],
    chunks: usize,
    normals: &[[f32; 3]],
    points: &PointCloud,
) -> Vec<Vec<Vec<Crossing>>> {
    (0..cluster.len().div_ceil(BLOCK))
        .into_par_iter()
        .map(|b| {
            let mut buckets = vec![Vec::new(); chunks];
            for i in b * BLOCK..((b + 1) * BLOCK).min(cluster.len()) {
                let from = cluster[i];
                let (ni, pi) = (normals[i], points.position(i));
                for &j in &knn.indices[i * knn.k..i * knn.k + k] {
                    let j = j as usize;
                    let to = cluster[j];
                    if to == from {
                        continue;
                    }
                    let nj = normals[j];
                    let pj = points.position(j);
                    let cos = (ni[0] * nj[0] + ni[1] * nj[1] + ni[2] * nj[2]).abs();
                    let offset = (ni[0] * (pj[0] - pi[0]) + ni[1] * (pj[1] - pi[1]) + ni[2] * (pj[2] - pi[2])).abs();
                    buckets[(from as usize - 1) / CHUNK].push(Crossing { from, to, cos, offset });
                }
            }
            buckets
        })
        .collect()
}

/// The crossings of chunk `chunk` (clusters `lo..hi`, from 0) grouped by cluster
/// with a counting sort, in point order within a cluster, so the sums over them
/// do not depend on the thread count: cluster `lo + c`'s are `list[start[c]..start[c + 1]]`.
fn group_by_cluster(blocks: &[Vec<Vec<Crossing>>], chunk: usize, lo: usize, hi: usize) -> (Vec<u32>, Vec<Crossing>) {
    let bucket = || blocks.iter().flat_map(|b| &b[chunk]);
    let start = starts_by_key(hi - lo, bucket().map(|x| x.from as usize - 1 - lo));
    let mut fill = start.clone();
    let mut list = vec![
        Crossing {
            from: 0,
            to: 0,
            cos: 0.0,
            offset: 0.0
        };
        start[hi - lo] as usize
    ];
    for &x in bucket() {
        let slot = &mut fill[x.from as usize - 1 - lo];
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
    // Directed neighbour lists per cluster, each sorted by neighbour id, in CSR
    // form: chunks of clusters in parallel, each with its own stamp array.
    let chunks: Vec<(Vec<u32>, Vec<Directed>)> = (0..chunk_count)
        .into_par_iter()
        .map_init(
            || vec![u32::MAX; clusters],
            |slot, chunk| {
                let (lo, hi) = (chunk * CHUNK, ((chunk + 1) * CHUNK).min(clusters));
                let (start, list) = group_by_cluster(&blocks, chunk, lo, hi);
                let mut counts = Vec::with_capacity(hi - lo);
                let mut flat: Vec<Directed> = Vec::new();
                for c in 0..hi - lo {
                    let first = flat.len();
                    for x in &list[start[c] as usize..start[c + 1] as usize] {
                        let s = &mut slot[x.to as usize - 1];
                        if *s == u32::MAX {
                            *s = flat.len() as u32;
                            flat.push(Directed {
                                to: x.to,
                                edges: 0,
                                cos_sum: 0.0,
                                offset_sum: 0.0,
                            });
                        }
                        let d = &mut flat[*s as usize];
                        d.edges += 1;
                        d.cos_sum += x.cos;
                        d.offset_sum += x.offset;
                    }
                    let list = &mut flat[first..];
                    for d in list.iter() {
                        slot[d.to as usize - 1] = u32::MAX;
                    }
                    list.sort_unstable_by_key(|d| d.to);
                    counts.push((flat.len() - first) as u32);
                }
                (counts, flat)
            },
        )
        .collect();
    // Each cluster's list, found in its chunk without copying the chunks together.
    let chunk_starts: Vec<Vec<u32>> = chunks
        .iter()
        .map(|(counts, _)| {
            let mut starts = Vec::with_capacity(counts.len() + 1);
            starts.push(0u32);
            for n in counts {
                starts.push(starts.last().unwrap() + n);
            }
            starts
        })
        .collect();
    let list_of = |c: usize| {
        let (chunk, i) = (c / CHUNK, c % CHUNK);
        let starts = &chunk_starts[chunk];
        &chunks[chunk].1[starts[i] as usize..starts[i + 1] as usize]
    };
    let cross: Vec<u32> = (0..clusters)
        .into_par_iter()
        .map(|c| list_of(c).iter().map(|d| d.edges).sum())
        .collect();
    // Undirected: (a, b) from a's list plus b's count back; pairs seen from b's side only are kept too.
    let back = |from: u32, to: u32| -> Option<Directed> {
        let list = list_of(from as usize - 1);
        list.binary_search_by_key(&to, |d| d.to).ok().map(|i| list[i])
    };
    // In the order of the lower cluster of each first sighting: deterministic, no sort needed.
    let edges: Vec<ClusterEdge> = (0..clusters)
        .into_par_iter()
        .flat_map_iter(|c| {
            let id = c as u32 + 1;
            list_of(c).iter().filter_map(move |d| {
                let other = back(d.to, id);
                if d.to < id && other.is_some() {
                    return None; // counted from the lower id
                }
                let (e, cs, os) = match other {
                    Some(o) => (d.edges + o.edges, d.cos_sum + o.cos_sum, d.offset_sum + o.offset_sum),
                    None => (d.edges, d.cos_sum, d.offset_sum),
                };
                Some(ClusterEdge {
                    a: id.min(d.to),
                    b: id.max(d.to),
                    edges: e,
                    mean_cos: cs / e as f32,
                    mean_offset: os / e as f32,
                })
            })
        })
        .collect();
    ClusterGraph::from_edges(clusters, edges, cross)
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
        let mut found: Vec<&ClusterEdge> = graph.edges.iter().collect();
        found.sort_by_key(|e| (e.a, e.b));
        for (e, (&(a, b), &(edges, cos, offset))) in found.into_iter().zip(&tally) {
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
