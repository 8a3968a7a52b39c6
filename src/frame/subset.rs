//! Taking points out of a frame's working cloud (crop, outlier removal) and
//! merging them (voxel downsampling) while every output still writes each
//! point of the input message: the layout remembers the input's own values,
//! and truth and weak labels follow their points.

use super::{Frame, InputLayout, PointCloud, VoxelMap, WeakLabel};

impl PointCloud {
    /// The points whose `keep` is true, every column, in order.
    pub fn retained(&self, keep: &[bool]) -> PointCloud {
        PointCloud {
            x: retain(&self.x, keep),
            y: retain(&self.y, keep),
            z: retain(&self.z, keep),
            intensity: retain(&self.intensity, keep),
            ring: self.ring.as_deref().map(|c| retain(c, keep)),
            time: self.time.as_deref().map(|c| retain(c, keep)),
            rgba: self.rgba.as_deref().map(|c| retain(c, keep)),
            elongation: self.elongation.as_deref().map(|c| retain(c, keep)),
        }
    }
}

impl Frame {
    /// Whether a stage has annotated the working cloud already: its points can
    /// then no longer be taken out or merged (the graph and labels index them).
    pub fn is_annotated(&self) -> bool {
        let a = &self.annotations;
        a.knn.is_some() || a.normals.is_some() || a.cluster.is_some() || a.semantic.is_some() || a.segment.is_some()
    }

    /// Keep the working points whose `keep` is true; the others stay in the
    /// outputs with their own values and label 0. Truth follows its points;
    /// a weak label on a removed point is removed with it.
    pub fn retain_points(&mut self, keep: &[bool]) {
        assert_eq!(keep.len(), self.points.len(), "one flag per working point");
        assert!(
            !self.is_annotated(),
            "points are taken out before any stage annotates them"
        );
        let new_index = renumber(keep);
        match &mut self.layout.voxels {
            Some(voxels) => {
                for w in &mut voxels.stands_for {
                    if *w != VoxelMap::REMOVED {
                        *w = new_index[*w as usize];
                    }
                }
            }
            None => drop_from_input(&mut self.layout, &self.points, keep),
        }
        self.points = self.points.retained(keep);
        if let Some(truth) = &mut self.truth {
            if let Some(semantic) = &mut truth.semantic {
                *semantic = retain(semantic, keep);
            }
            if let Some(instance) = &mut truth.instance {
                *instance = retain(instance, keep);
            }
        }
        self.weak_labels = self
            .weak_labels
            .iter()
            .filter_map(|l| {
                let to = new_index[l.point as usize];
                (to != VoxelMap::REMOVED).then_some(WeakLabel { point: to, ..*l })
            })
            .collect();
    }

    /// Replace the working cloud by `merged`, where working point `i` is now
    /// `merged`'s point `group[i]`. Every input point keeps its own values in
    /// the outputs and takes its group's labels; truth takes each group's most
    /// common class; a weak label moves to its group (the first one per group wins).
    pub fn merge_points(&mut self, group: &[u32], merged: PointCloud) {
        assert_eq!(group.len(), self.points.len(), "one group per working point");
        assert!(
            !self.is_annotated(),
            "points are merged before any stage annotates them"
        );
        let groups = merged.len();
        match &mut self.layout.voxels {
            Some(voxels) => {
                for w in &mut voxels.stands_for {
                    if *w != VoxelMap::REMOVED {
                        *w = group[*w as usize];
                    }
                }
            }
            None => {
                let before = std::mem::take(&mut self.points);
                self.layout.voxels = Some(VoxelMap {
                    stands_for: group.to_vec(),
                    before: [before.x, before.y, before.z, before.intensity],
                });
            }
        }
        self.points = merged;
        if let Some(truth) = &mut self.truth {
            if let Some(semantic) = &mut truth.semantic {
                *semantic = most_common(semantic, group, groups);
            }
            if let Some(instance) = &mut truth.instance {
                *instance = most_common(instance, group, groups);
            }
        }
        let mut labelled = vec![false; groups];
        self.weak_labels = self
            .weak_labels
            .iter()
            .filter_map(|l| {
                let to = group[l.point as usize];
                (!std::mem::replace(&mut labelled[to as usize], true)).then_some(WeakLabel { point: to, ..*l })
            })
            .collect();
    }
}

/// The new index of each kept point; [`VoxelMap::REMOVED`] for the others.
fn renumber(keep: &[bool]) -> Vec<u32> {
    let mut next = 0u32;
    keep.iter()
        .map(|&k| {
            if k {
                next += 1;
                next - 1
            } else {
                VoxelMap::REMOVED
            }
        })
        .collect()
}

fn retain<T: Copy>(column: &[T], keep: &[bool]) -> Vec<T> {
    column.iter().zip(keep).filter(|(_, &k)| k).map(|(&v, _)| v).collect()
}

/// Move the removed working points into the layout's dropped points, keeping
/// both lists in input order.
fn drop_from_input(layout: &mut InputLayout, points: &PointCloud, keep: &[bool]) {
    let working_of_input = |kept: &Option<Vec<u32>>, i: usize| -> Option<usize> {
        match kept {
            None => Some(i),
            Some(k) => k.binary_search(&(i as u32)).ok(),
        }
    };
    let mut kept = Vec::with_capacity(keep.iter().filter(|&&k| k).count());
    let mut dropped = Vec::with_capacity(layout.dropped.len() + keep.len() - kept.capacity());
    let mut earlier = layout.dropped.iter();
    for i in 0..layout.input_points {
        match working_of_input(&layout.kept, i) {
            Some(w) if keep[w] => kept.push(i as u32),
            Some(w) => dropped.push([points.x[w], points.y[w], points.z[w], points.intensity[w]]),
            None => dropped.extend(earlier.next().copied()),
        }
    }
    layout.kept = Some(kept);
    layout.dropped = dropped;
}

/// Per group, the most common value of its members (ties: the smallest value).
fn most_common<T: Copy + Ord + Default>(values: &[T], group: &[u32], groups: usize) -> Vec<T> {
    let mut members: Vec<(u32, T)> = group.iter().copied().zip(values.iter().copied()).collect();
    members.sort_unstable();
    let mut out = vec![T::default(); groups];
    let mut best = vec![0usize; groups];
    let mut i = 0;
    while i < members.len() {
        let mut j = i;
        while j < members.len() && members[j] == members[i] {
            j += 1;
        }
        let (g, v) = members[i];
        if j - i > best[g as usize] {
            best[g as usize] = j - i;
            out[g as usize] = v;
        }
        i = j;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::GroundTruth;

    fn frame_of(n: usize) -> Frame {
        let mut points = PointCloud::with_capacity(n);
        for i in 0..n {
            points.push(i as f32, 10.0 + i as f32, 20.0 + i as f32, 0.5 * i as f32);
        }
        let mut frame = Frame::new(0, 0, "velo", points);
        frame.truth = Some(GroundTruth {
            semantic: Some((0..n as u16).map(|i| 100 + i).collect()),
            ..Default::default()
        });
        frame.weak_labels = vec![WeakLabel { point: 1, class: 7 }, WeakLabel { point: 3, class: 9 }];
        frame
    }

    #[test]
    fn removed_points_keep_their_own_values_and_label_zero_in_input_order() {
        let mut frame = frame_of(5);
        // A point the decoder dropped already: input 6 points, working 5.
        frame.layout = InputLayout {
            input_points: 6,
            kept: Some(vec![0, 1, 3, 4, 5]),
            dropped: vec![[f32::NAN, 0.0, 0.0, 9.0]],
            voxels: None,
        };
        frame.retain_points(&[true, false, true, false, true]);
        assert_eq!(frame.points.x, [0.0, 2.0, 4.0]);
        assert_eq!(frame.layout.kept.as_deref(), Some(&[0, 3, 5][..]));
        let [x, _, _, intensity] = frame.layout.input_columns(&frame.points);
        assert_eq!(x[0], 0.0);
        assert_eq!(x[1], 1.0, "the removed point's own x");
        assert!(x[2].is_nan(), "the decoder's dropped point");
        assert_eq!(&x[3..], [2.0, 3.0, 4.0]);
        assert_eq!(intensity[2], 9.0);
        assert_eq!(*frame.layout.scatter(&[5u16, 6, 7], 0), [5, 0, 0, 6, 0, 7]);
        assert_eq!(
            frame.truth.as_ref().unwrap().semantic.as_deref(),
            Some(&[100, 102, 104][..])
        );
        assert_eq!(frame.weak_labels, [], "both weak labels sat on removed points");
    }

    #[test]
    fn merged_points_give_every_input_point_its_groups_label() {
        let mut frame = frame_of(5);
        frame.truth.as_mut().unwrap().semantic = Some(vec![4, 4, 2, 2, 2]);
        let mut merged = PointCloud::with_capacity(2);
        merged.push(0.5, 10.5, 20.5, 0.25);
        merged.push(3.0, 13.0, 23.0, 1.5);
        frame.merge_points(&[0, 0, 1, 1, 1], merged);
        assert_eq!(frame.len(), 2);
        assert_eq!(*frame.layout.scatter(&[11u16, 12], 0), [11, 11, 12, 12, 12]);
        let [x, y, _, _] = frame.layout.input_columns(&frame.points);
        assert_eq!(*x, [0.0, 1.0, 2.0, 3.0, 4.0], "the input's own positions");
        assert_eq!(y[4], 14.0);
        assert_eq!(frame.truth.as_ref().unwrap().semantic.as_deref(), Some(&[4, 2][..]));
        assert_eq!(
            frame.weak_labels,
            [WeakLabel { point: 0, class: 7 }, WeakLabel { point: 1, class: 9 }]
        );
        // A crop after the voxel grid: the second voxel's input points get 0.
        frame.retain_points(&[true, false]);
        assert_eq!(*frame.layout.scatter(&[11u16], 0), [11, 11, 0, 0, 0]);
        assert_eq!(*frame.layout.input_columns(&frame.points)[0], [0.0, 1.0, 2.0, 3.0, 4.0]);
    }

    #[test]
    fn ties_go_to_the_smallest_value() {
        assert_eq!(most_common(&[3u16, 1, 1, 3, 5], &[0, 0, 0, 0, 1], 2), [1, 5]);
    }
}
