//! The `fgnet` backbone's view of a cloud (DESIGN §5): a voxel-downsampled
//! sub-cloud, coarser levels sampled from it at random, each level's
//! neighbour indices from our octree (computed here, outside autograd), and
//! each original point's nearest sub-cloud point, which gives the point its
//! label after inference.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::range_image::{point_features, INPUT_CHANNELS};
use crate::frame::PointCloud;
use crate::geometry::{KBest, Octree};
use crate::rng::Rng;

/// Points per octree leaf for the levels' searches.
const BUCKET: usize = 32;

/// How a cloud becomes the network's sub-cloud and levels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SubCloudSpec {
    /// Voxel edge of the downsampling, metres: one point per occupied voxel.
    pub voxel: f32,
    /// At most this many sub-cloud points; a denser frame keeps a random subset.
    pub max_points: usize,
    /// Neighbours per point at every level (the point itself included).
    pub neighbours: usize,
    /// Each level keeps one point in this many of the level before.
    pub sampling: usize,
}

impl Default for SubCloudSpec {
    /// 0.25 m voxels, at most 16,384 points, 16 neighbours, sampling by 4: an
    /// HDL-64 sweep comes to 14-16k points.
    fn default() -> Self {
        Self {
            voxel: 0.25,
            max_points: 16_384,
            neighbours: 16,
            sampling: 4,
        }
    }
}

/// One level of the sub-cloud, finest first.
#[derive(Debug, Clone, PartialEq)]
pub struct Level {
    /// Sensor-relative positions of the level's points.
    pub positions: Vec<[f32; 3]>,
    /// `neighbours[i * k + j]`: the j-th nearest point of the level to point `i`, itself first.
    pub neighbours: Vec<u32>,
    /// For every level but the first: each point's neighbours in the finer
    /// level (it is one of that level's points), `[points × k]`, for max-pooling down.
    pub pool: Vec<u32>,
    /// For every level but the last: each point's nearest point of the next,
    /// coarser level, for upsampling.
    pub up: Vec<u32>,
}

impl Level {
    /// Points of the level.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the level holds no point.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Each neighbour's offset from its point and the distance, `[points × k × 4]`.
    pub fn relative_positions(&self, k: usize) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.neighbours.len() * 4);
        for (i, row) in self.neighbours.chunks(k).enumerate() {
            let p = self.positions[i];
            for &j in row {
                let q = self.positions[j as usize];
                let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                out.extend_from_slice(&[d[0], d[1], d[2], (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()]);
            }
        }
        out
    }
}

/// A cloud laid out by [`SubCloudSpec::lay_out`].
#[derive(Debug, Clone, PartialEq)]
pub struct SubCloud {
    /// The spec it was laid out with.
    pub spec: SubCloudSpec,
    /// The sensor's position the cloud was seen from.
    pub origin: [f32; 3],
    /// Intensity is multiplied by this in the input (the sensor's
    /// [`super::range_image::RangeView::intensity_scale`]).
    pub intensity_scale: f32,
    /// The original point of each sub-cloud point (level 0).
    pub winner: Vec<u32>,
    /// The nearest sub-cloud point of each original point.
    pub unit_of_point: Vec<u32>,
    /// The levels, finest (the sub-cloud) first.
    pub levels: Vec<Level>,
}

impl SubCloudSpec {
    /// Downsample `points` (seen from `origin`, intensity to be scaled by
    /// `intensity_scale`) to one point per voxel, the lowest index, then sample
    /// `levels − 1` coarser levels and index every level's neighbours.
    /// Deterministic: the random choices are seeded by the cloud's size.
    pub fn lay_out(&self, points: &PointCloud, origin: [f32; 3], levels: usize, intensity_scale: f32) -> SubCloud {
        let n = points.len();
        let voxel = self.voxel.max(1e-3);
        let cell = |v: f32| ((v / voxel).floor() as i64 + (1 << 20)).clamp(0, (1 << 21) - 1) as u64;
        let mut keyed: Vec<(u64, u32)> = (0..n)
            .filter(|&i| points.position(i).iter().all(|v| v.is_finite()))
            .map(|i| {
                let [x, y, z] = points.position(i);
                (cell(x) << 42 | cell(y) << 21 | cell(z), i as u32)
            })
            .collect();
        keyed.par_sort_unstable();
        let mut winner: Vec<u32> = Vec::new();
        for (j, &(key, i)) in keyed.iter().enumerate() {
            if j == 0 || keyed[j - 1].0 != key {
                winner.push(i);
            }
        }
        let mut rng = Rng::new(n as u64, 0x5ab_c10d);
        if winner.len() > self.max_points {
            shuffle(&mut winner, &mut rng);
            winner.truncate(self.max_points);
        }
        winner.sort_unstable();
        let relative = |i: u32| {
            let p = points.position(i as usize);
            [p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]]
        };

        // Level l + 1 keeps the first 1/sampling of a shuffle of level l's points.
        let mut members: Vec<Vec<u32>> = vec![(0..winner.len() as u32).collect()];
        for _ in 1..levels.max(1) {
            let finer = members.last().expect("level 0");
            let mut picked: Vec<u32> = (0..finer.len() as u32).collect();
            shuffle(&mut picked, &mut rng);
            picked.truncate(finer.len().div_ceil(self.sampling.max(1)).max(1));
            picked.sort_unstable();
            members.push(picked);
        }
        let k = self.neighbours.max(1);
        let mut out: Vec<Level> = Vec::with_capacity(members.len());
        let mut trees: Vec<Octree> = Vec::with_capacity(members.len());
        for (l, picked) in members.iter().enumerate() {
            let positions: Vec<[f32; 3]> = if l == 0 {
                winner.iter().map(|&i| relative(i)).collect()
            } else {
                picked.iter().map(|&p| out[l - 1].positions[p as usize]).collect()
            };
            let tree = tree_of(&positions);
            let neighbours = padded_graph(&tree, k);
            let pool = if l > 0 {
                let finer = &out[l - 1].neighbours;
                picked
                    .iter()
                    .flat_map(|&p| finer[p as usize * k..(p as usize + 1) * k].iter().copied())
                    .collect()
            } else {
                Vec::new()
            };
            out.push(Level {
                positions,
                neighbours,
                pool,
                up: Vec::new(),
            });
            trees.push(tree);
        }
        for l in 0..out.len().saturating_sub(1) {
            let up = nearest_of(&trees[l + 1], &out[l].positions);
            out[l].up = up;
        }
        let originals: Vec<[f32; 3]> = (0..n as u32).map(relative).collect();
        let unit_of_point = nearest_of(&trees[0], &originals);
        SubCloud {
            spec: *self,
            origin,
            intensity_scale,
            winner,
            unit_of_point,
            levels: out,
        }
    }
}

impl SubCloud {
    /// Sub-cloud points.
    pub fn len(&self) -> usize {
        self.winner.len()
    }

    /// Whether the sub-cloud is empty.
    pub fn is_empty(&self) -> bool {
        self.winner.is_empty()
    }

    /// The network's input, point-major (`[points, INPUT_CHANNELS]`): the
    /// range image's features ([`point_features`]) of each sub-cloud point.
    pub fn features(&self, points: &PointCloud, normals: Option<&[[f32; 3]]>, curvature: Option<&[f32]>) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.len() * INPUT_CHANNELS);
        for &w in &self.winner {
            let i = w as usize;
            let p = points.position(i);
            let relative = [p[0] - self.origin[0], p[1] - self.origin[1], p[2] - self.origin[2]];
            let range = relative.iter().map(|v| v * v).sum::<f32>().sqrt();
            out.extend_from_slice(&point_features(
                relative,
                range,
                points.intensity[i] * self.intensity_scale,
                normals.map_or([0.0; 3], |n| n[i]),
                curvature.map_or(0.0, |c| c[i]),
            ));
        }
        out
    }
}

/// Shuffle in place (Fisher-Yates).
fn shuffle(v: &mut [u32], rng: &mut Rng) {
    for i in (1..v.len()).rev() {
        v.swap(i, rng.below(i + 1));
    }
}

fn tree_of(points: &[[f32; 3]]) -> Octree {
    let col = |a: usize| points.iter().map(|p| p[a]).collect::<Vec<f32>>();
    Octree::build(&col(0), &col(1), &col(2), BUCKET)
}

/// The k-NN graph of a tree's points with exactly `k` per row: a level of
/// fewer than `k` points repeats each row's farthest neighbour.
fn padded_graph(tree: &Octree, k: usize) -> Vec<u32> {
    let graph = tree.knn_graph(k);
    if graph.k == k {
        return graph.indices;
    }
    let mut out = Vec::with_capacity(tree.len() * k);
    for row in graph.indices.chunks(graph.k.max(1)) {
        out.extend_from_slice(row);
        out.extend(std::iter::repeat_n(*row.last().unwrap_or(&0), k - row.len()));
    }
    out
}

/// The nearest point of `tree` to each of `queries`.
fn nearest_of(tree: &Octree, queries: &[[f32; 3]]) -> Vec<u32> {
    queries
        .par_iter()
        .map_init(
            || KBest::new(1),
            |best, &q| {
                tree.knn(q, 1, best);
                best.indices().next().unwrap_or(0)
            },
        )
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::brute_knn;

    /// A 40 × 40 grid of 0.1 m with every point doubled: 3,200 points in 0.25 m voxels.
    fn doubled_grid() -> PointCloud {
        let mut p = PointCloud::with_capacity(3_200);
        for copy in 0..2 {
            for i in 0..40 {
                for j in 0..40 {
                    p.push(
                        i as f32 * 0.1 + 0.01,
                        j as f32 * 0.1 + 0.01 + copy as f32 * 0.001,
                        0.0,
                        0.5,
                    );
                }
            }
        }
        p
    }

    #[test]
    fn one_point_per_voxel_and_every_point_mapped_to_its_nearest_unit() {
        let points = doubled_grid();
        let spec = SubCloudSpec::default();
        let sub = spec.lay_out(&points, [0.0; 3], 4, 1.0);
        // 4 m / 0.25 m = 16 voxels a side.
        assert_eq!(sub.len(), 256);
        let mut seen = std::collections::HashSet::new();
        for &w in &sub.winner {
            let [x, y, _] = points.position(w as usize);
            assert!(seen.insert(((x / 0.25).floor() as i32, (y / 0.25).floor() as i32)));
        }
        let units: Vec<[f32; 3]> = sub.winner.iter().map(|&w| points.position(w as usize)).collect();
        for i in (0..points.len()).step_by(7) {
            let want = brute_knn(&units, points.position(i), 1)[0].1;
            assert_eq!(sub.unit_of_point[i], want, "point {i}");
        }
    }

    #[test]
    fn levels_shrink_by_the_sampling_and_index_their_own_points() {
        let points = doubled_grid();
        let sub = SubCloudSpec::default().lay_out(&points, [0.0; 3], 4, 1.0);
        let sizes: Vec<usize> = sub.levels.iter().map(Level::len).collect();
        assert_eq!(sizes, vec![256, 64, 16, 4]);
        let k = 16;
        for (l, level) in sub.levels.iter().enumerate() {
            assert_eq!(level.neighbours.len(), level.len() * k);
            // Each row starts with the point itself and holds the level's nearest points.
            for (i, row) in level.neighbours.chunks(k).enumerate() {
                assert_eq!(row[0] as usize, i, "level {l}");
                if level.len() >= k {
                    let want: Vec<u32> = brute_knn(&level.positions, level.positions[i], k)
                        .iter()
                        .map(|p| p.1)
                        .collect();
                    assert_eq!(row, &want[..], "level {l} point {i}");
                }
            }
            if l > 0 {
                assert_eq!(level.pool.len(), level.len() * k);
                assert!(level.pool.iter().all(|&p| (p as usize) < sub.levels[l - 1].len()));
            }
            if l + 1 < sub.levels.len() {
                assert_eq!(level.up.len(), level.len());
                let coarser = &sub.levels[l + 1].positions;
                for (i, &u) in level.up.iter().enumerate() {
                    assert_eq!(u, brute_knn(coarser, level.positions[i], 1)[0].1);
                }
            }
        }
        // The last level has 4 points and 16 neighbours a row: padded with its farthest.
        for row in sub.levels[3].neighbours.chunks(k) {
            assert!(row[4..].iter().all(|&j| j == row[3]), "{row:?}");
        }
    }

    #[test]
    fn a_dense_frame_keeps_at_most_max_points_and_the_same_layout_twice() {
        let points = doubled_grid();
        let spec = SubCloudSpec {
            max_points: 100,
            ..SubCloudSpec::default()
        };
        let a = spec.lay_out(&points, [0.0; 3], 3, 1.0);
        assert_eq!(a.len(), 100);
        assert_eq!(a, spec.lay_out(&points, [0.0; 3], 3, 1.0));
        let features = a.features(&points, None, None);
        assert_eq!(features.len(), 100 * INPUT_CHANNELS);
    }
}
