//! Coordinate frames from a log: `tf2_msgs/msg/TFMessage` (`/tf`, `/tf_static`,
//! ROS 2 CDR or ROS 1) and `foxglove.FrameTransform`, kept as a tree of
//! [`Isometry3`] edges, so a cloud recorded in `base_link` or `map` knows where
//! its sensor is.

use std::collections::HashMap;

use nalgebra::{Isometry3, Quaternion};

use super::foxglove;
use super::wire::{CdrReader, Ros1Reader, WireRead};
use crate::error::{Error, Result};
use crate::frame::Pose;

/// Schema name of ROS 2 transform messages.
pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";
/// Schema name of ROS 1 transform messages.
pub const TF_MESSAGE_ROS1: &str = "tf2_msgs/TFMessage";

/// One stamped transform: where `child` is in `parent` (a point in `child`'s
/// coordinates times `pose` is in `parent`'s).
#[derive(Debug, Clone, PartialEq)]
pub struct StampedTransform {
    /// The parent frame.
    pub parent: String,
    /// The child frame.
    pub child: String,
    /// Stamp, ns since the epoch.
    pub stamp_ns: u64,
    /// The child's pose in the parent.
    pub pose: Isometry3<f64>,
}

fn isometry(t: [f64; 3], q: [f64; 4]) -> Result<Isometry3<f64>> {
    let [x, y, z, w] = q;
    let quaternion = Quaternion::new(w, x, y, z);
    let norm = quaternion.norm();
    if norm.is_nan() || norm <= 1e-9 || t.iter().any(|v| !v.is_finite()) {
        return Err(Error::Decode(format!(
            "transform with translation {t:?} and rotation {q:?} is not rigid"
        )));
    }
    Ok(Pose {
        translation: t,
        rotation: q,
    }
    .isometry())
}

/// The transforms of a `tf2_msgs/TFMessage` (CDR for ROS 2, the ROS 1 format otherwise).
pub fn parse_tf_message(data: &[u8], ros1: bool) -> Result<Vec<StampedTransform>> {
    fn read<'a>(r: &mut impl WireRead<'a>, ros1: bool) -> Result<Vec<StampedTransform>> {
        // Each TransformStamped is at least a header, a child name and 7 doubles.
        let n = r.seq_len(8 + 4 + 4 + 56)?;
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            if ros1 {
                r.u32()?; // seq
            }
            let sec = r.i32()?;
            let nsec = r.u32()?;
            let parent = r.string()?.to_string();
            let child = r.string()?.to_string();
            let t = [r.f64()?, r.f64()?, r.f64()?];
            let q = [r.f64()?, r.f64()?, r.f64()?, r.f64()?];
            out.push(StampedTransform {
                parent,
                child,
                stamp_ns: (sec.max(0) as u64) * 1_000_000_000 + nsec as u64,
                pose: isometry(t, q)?,
            });
        }
        Ok(out)
    }
    if ros1 {
        read(&mut Ros1Reader::new(data), true)
    } else {
        read(&mut CdrReader::new(data)?, false)
    }
}

/// The transform of a `foxglove.FrameTransform`.
pub fn from_frame_transform(tf: &foxglove::FrameTransform) -> Result<StampedTransform> {
    let t = tf.translation.unwrap_or_default();
    let q = tf.rotation.unwrap_or(foxglove::Quaternion {
        w: 1.0,
        ..Default::default()
    });
    Ok(StampedTransform {
        parent: tf.parent_frame_id.clone(),
        child: tf.child_frame_id.clone(),
        stamp_ns: tf.timestamp.map_or(0, foxglove::Timestamp::to_ns),
        pose: isometry([t.x, t.y, t.z], [q.x, q.y, q.z, q.w])?,
    })
}

/// Stamped poses kept per child frame: enough for a sensor mount (static) or a
/// slowly moving one; older poses beyond this are forgotten.
const KEPT_PER_FRAME: usize = 256;

/// A child frame's link to its parent.
#[derive(Debug, Clone)]
struct Edge {
    parent: String,
    /// Poses of the child in the parent, sorted by stamp.
    poses: Vec<(u64, Isometry3<f64>)>,
    /// From `/tf_static`: holds at every time.
    is_static: bool,
}

/// The frames seen so far: each child's parent and its poses over time.
#[derive(Debug, Clone, Default)]
pub struct TfTree {
    /// By child frame.
    edges: HashMap<String, Edge>,
}

impl TfTree {
    /// Add a transform; `is_static` ones (from `/tf_static`) hold at every time.
    pub fn insert(&mut self, t: StampedTransform, is_static: bool) {
        let fresh = || Edge {
            parent: t.parent.clone(),
            poses: Vec::new(),
            is_static,
        };
        let edge = self.edges.entry(t.child.clone()).or_insert_with(fresh);
        if edge.parent != t.parent || is_static {
            // A new parent, or a static transform restated: it replaces what was known.
            *edge = fresh();
        }
        let at = edge.poses.partition_point(|(s, _)| *s <= t.stamp_ns);
        edge.poses.insert(at, (t.stamp_ns, t.pose));
        if edge.poses.len() > KEPT_PER_FRAME {
            edge.poses.remove(0);
        }
    }

    /// The pose of `child` in its parent at time `at`: the latest at or before
    /// it (a static one at any time; the earliest when all are later).
    fn edge_at(&self, child: &str, at: u64) -> Option<(&str, Isometry3<f64>)> {
        let edge = self.edges.get(child)?;
        let pose = if edge.is_static {
            edge.poses.last()?.1
        } else {
            let i = edge.poses.partition_point(|(s, _)| *s <= at);
            edge.poses.get(i.saturating_sub(1))?.1
        };
        Some((&edge.parent, pose))
    }

    /// The chain from `frame` up to its root: each frame with its pose in the root.
    fn to_root(&self, frame: &str, at: u64) -> Vec<(String, Isometry3<f64>)> {
        let mut chain = vec![(frame.to_string(), Isometry3::identity())];
        let mut current = frame.to_string();
        let mut pose_in_ancestor = Isometry3::identity();
        while let Some((parent, pose)) = self.edge_at(&current, at) {
            if chain.iter().any(|(f, _)| f == parent) {
                break; // a loop in the recorded tree
            }
            pose_in_ancestor = pose * pose_in_ancestor;
            current = parent.to_string();
            chain.push((current.clone(), pose_in_ancestor));
        }
        chain
    }

    /// The pose of frame `source` in frame `target` at time `at` (a point in
    /// `source` coordinates times it is in `target`'s), when the tree links them.
    pub fn lookup(&self, target: &str, source: &str, at: u64) -> Option<Isometry3<f64>> {
        let up_from_source = self.to_root(source, at);
        let up_from_target = self.to_root(target, at);
        // The first common ancestor.
        for (frame, source_in_frame) in &up_from_source {
            if let Some((_, target_in_frame)) = up_from_target.iter().find(|(f, _)| f == frame) {
                return Some(target_in_frame.inverse() * source_in_frame);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn edge(parent: &str, child: &str, t: [f64; 3], yaw: f64) -> StampedTransform {
        let h = yaw / 2.0;
        StampedTransform {
            parent: parent.into(),
            child: child.into(),
            stamp_ns: 0,
            pose: isometry(t, [0.0, 0.0, h.sin(), h.cos()]).unwrap(),
        }
    }

    #[test]
    fn a_lookup_chains_through_the_common_ancestor() {
        let mut tree = TfTree::default();
        // base_link in odom: 10 m along x, turned 90°; the lidar 1.5 m ahead and 1.8 m up on the car.
        tree.insert(
            edge("odom", "base_link", [10.0, 0.0, 0.0], std::f64::consts::FRAC_PI_2),
            false,
        );
        tree.insert(edge("base_link", "velodyne", [1.5, 0.0, 1.8], 0.0), true);
        let lidar_in_base = tree.lookup("base_link", "velodyne", 0).unwrap();
        assert!((lidar_in_base.translation.vector - Vector3::new(1.5, 0.0, 1.8)).norm() < 1e-12);
        // In odom the car faces +y, so the lidar is at (10, 1.5, 1.8).
        let lidar_in_odom = tree.lookup("odom", "velodyne", 0).unwrap();
        assert!((lidar_in_odom.translation.vector - Vector3::new(10.0, 1.5, 1.8)).norm() < 1e-12);
        // The other way round, and to itself.
        let odom_in_lidar = tree.lookup("velodyne", "odom", 0).unwrap();
        assert!((odom_in_lidar * lidar_in_odom).translation.vector.norm() < 1e-12);
        assert_eq!(tree.lookup("velodyne", "velodyne", 0), Some(Isometry3::identity()));
        assert_eq!(tree.lookup("map", "velodyne", 0), None, "no link to map");
    }

    #[test]
    fn a_moving_frame_is_looked_up_at_the_time_asked() {
        let mut tree = TfTree::default();
        for (stamp, x) in [(100, 1.0), (300, 3.0), (200, 2.0)] {
            let mut t = edge("map", "car", [x, 0.0, 0.0], 0.0);
            t.stamp_ns = stamp;
            tree.insert(t, false);
        }
        let x_at = |at| tree.lookup("map", "car", at).unwrap().translation.x;
        assert_eq!((x_at(50), x_at(100), x_at(250), x_at(999)), (1.0, 1.0, 2.0, 3.0));
    }
}
