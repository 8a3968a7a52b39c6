//! Outlier removal from each point's neighbourhood, as PCL's filters:
//! statistical (StatisticalOutlierRemoval: a point whose mean distance to its
//! `k` nearest neighbours exceeds the cloud's mean of those distances by more
//! than `std_mul` sample standard deviations) or radius (RadiusOutlierRemoval:
//! a point with fewer than `min_neighbors` other points within `radius`).
//! Neighbours come from our octree, the point itself not counted.

use rayon::prelude::*;

use super::check_unannotated;
use crate::error::Result;
use crate::frame::Frame;
use crate::geometry::octree::Octree;

/// Which test removes a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OutlierConfig {
    /// Mean distance to the `k` nearest neighbours above mean + `std_mul`·σ of the cloud.
    Statistical {
        /// Neighbours per point (PCL's `mean_k`).
        k: usize,
        /// Standard deviations above the mean (PCL's `stddev_mul_thresh`).
        std_mul: f32,
    },
    /// Fewer than `min_neighbors` other points within `radius` metres.
    Radius {
        /// Search radius, metres.
        radius: f32,
        /// Neighbours needed to stay.
        min_neighbors: usize,
    },
}

/// Which points stay under `config` (one flag per working point).
pub fn inliers(frame: &Frame, config: &OutlierConfig) -> Vec<bool> {
    let p = &frame.points;
    let n = p.len();
    if n == 0 {
        return Vec::new();
    }
    let tree = Octree::build(&p.x, &p.y, &p.z, 32);
    match *config {
        OutlierConfig::Statistical { k, std_mul } => {
            // k + 1: each point finds itself, which does not count.
            let graph = tree.knn_graph(k + 1);
            let mean_distance: Vec<f64> = (0..n)
                .map(|i| {
                    let row = i * graph.k..(i + 1) * graph.k;
                    let others: Vec<f64> = graph.indices[row.clone()]
                        .iter()
                        .zip(&graph.sq_dists[row])
                        .filter(|(&j, _)| j as usize != i)
                        .take(k)
                        .map(|(_, &d)| (d as f64).sqrt())
                        .collect();
                    if others.is_empty() {
                        0.0
                    } else {
                        others.iter().sum::<f64>() / others.len() as f64
                    }
                })
                .collect();
            let mean = mean_distance.iter().sum::<f64>() / n as f64;
            let var = if n > 1 {
                mean_distance.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n - 1) as f64
            } else {
                0.0
            };
            let threshold = mean + std_mul as f64 * var.sqrt();
            mean_distance.iter().map(|&d| d <= threshold).collect()
        }
        OutlierConfig::Radius { radius, min_neighbors } => (0..n)
            .into_par_iter()
            .map_init(Vec::new, |found, i| {
                tree.radius(p.position(i), radius, found);
                found.iter().filter(|&&j| j as usize != i).count() >= min_neighbors
            })
            .collect(),
    }
}

/// Remove the outliers from the frame's working cloud; returns how many.
pub fn remove_outliers(frame: &mut Frame, config: &OutlierConfig) -> Result<usize> {
    check_unannotated(frame, "outlier")?;
    let keep = inliers(frame, config);
    let removed = keep.iter().filter(|&&k| !k).count();
    if removed > 0 {
        frame.retain_points(&keep);
    }
    Ok(removed)
}
