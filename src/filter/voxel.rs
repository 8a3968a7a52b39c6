//! Voxel-grid downsampling as PCL's VoxelGrid: the points of each cubic voxel
//! (index ⌊p / size⌋ per axis) become one point at their centroid, intensity
//! averaged; voxels with fewer than `min_points` are removed (PCL's
//! `setMinimumPointsNumberPerVoxel`). Unlike PCL, which orders its output by
//! voxel index, voxels come out in the order of their first point, and ring,
//! time and colour are the first point's. Every input point keeps a link to its
//! voxel, so the outputs label it.

use std::collections::HashMap;

use super::check_unannotated;
use crate::error::{Error, Result};
use crate::frame::{Frame, PointCloud};

/// Voxel-grid settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoxelConfig {
    /// Edge of a voxel, metres.
    pub size: f32,
    /// Voxels with fewer points are removed.
    pub min_points: usize,
}

/// The voxel of each point (in order of first appearance) and how many voxels there are.
pub fn voxel_of(points: &PointCloud, size: f32) -> (Vec<u32>, usize) {
    let mut ids: HashMap<[i64; 3], u32> = HashMap::with_capacity(points.len() / 4 + 1);
    let inverse = 1.0 / size as f64;
    let group = (0..points.len())
        .map(|i| {
            let key = points.position(i).map(|c| (c as f64 * inverse).floor() as i64);
            let next = ids.len() as u32;
            *ids.entry(key).or_insert(next)
        })
        .collect();
    (group, ids.len())
}

/// Downsample the frame's working cloud; returns the number of voxels kept.
pub fn downsample(frame: &mut Frame, config: &VoxelConfig) -> Result<usize> {
    check_unannotated(frame, "voxel")?;
    if !(config.size > 0.0 && config.size.is_finite()) {
        return Err(Error::msg(format!(
            "voxel: size {} must be a positive length",
            config.size
        )));
    }
    let (group, voxels) = voxel_of(&frame.points, config.size);
    let p = &frame.points;
    let mut sums = vec![[0f64; 4]; voxels];
    let mut counts = vec![0usize; voxels];
    let mut first = vec![usize::MAX; voxels];
    for (i, &g) in group.iter().enumerate() {
        let g = g as usize;
        for (sum, v) in sums[g].iter_mut().zip([p.x[i], p.y[i], p.z[i], p.intensity[i]]) {
            *sum += v as f64;
        }
        counts[g] += 1;
        first[g] = first[g].min(i);
    }
    let mut merged = PointCloud::with_capacity(voxels);
    for (sum, &count) in sums.iter().zip(&counts) {
        let [x, y, z, intensity] = sum.map(|s| (s / count as f64) as f32);
        merged.push(x, y, z, intensity);
    }
    merged.ring = p.ring.as_ref().map(|r| first.iter().map(|&i| r[i]).collect());
    merged.time = p.time.as_ref().map(|t| first.iter().map(|&i| t[i]).collect());
    merged.rgba = p.rgba.as_ref().map(|c| first.iter().map(|&i| c[i]).collect());
    merged.elongation = p.elongation.as_ref().map(|e| first.iter().map(|&i| e[i]).collect());
    frame.merge_points(&group, merged);
    // Sparse voxels go after the merge: their input points are then written with label 0.
    let kept: Vec<bool> = counts.iter().map(|&c| c >= config.min_points.max(1)).collect();
    let out = kept.iter().filter(|&&k| k).count();
    if out < voxels {
        frame.retain_points(&kept);
    }
    Ok(out)
}
