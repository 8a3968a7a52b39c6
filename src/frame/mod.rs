//! The frame model: the one value that travels the pipeline.
//!
//! A [`Frame`] holds one LiDAR sweep as columns, what is known about it (weak
//! labels, optional ground truth), and the annotation slots the stages fill.
//! Frames are moved between stages; fan-out to several sinks shares one frame
//! behind an `Arc`. An operator whose input another node also takes gets its
//! own deep copy (it annotates in place).

mod classes;
mod recorded;
mod subset;

use std::borrow::Cow;

pub use classes::{ClassInfo, ClassTable, UNLABELLED};
pub use recorded::{RecordedChannel, RecordedMessage, RecordedSchema};

/// Point columns of one sweep. Every column has the same length.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// X coordinate, metres, in the frame named by [`Frame::frame_id`].
    pub x: Vec<f32>,
    /// Y coordinate, metres.
    pub y: Vec<f32>,
    /// Z coordinate, metres.
    pub z: Vec<f32>,
    /// Return intensity or reflectance, as recorded (KITTI: 0..1, Velodyne ROS: 0..255).
    pub intensity: Vec<f32>,
    /// Laser ring (beam) index, when the sensor reports it.
    pub ring: Option<Vec<u16>>,
    /// Per-point time offset from the sweep stamp, seconds, when reported.
    pub time: Option<Vec<f32>>,
    /// Packed colour, 0xRRGGBBAA, when reported.
    pub rgba: Option<Vec<u32>>,
    /// Pulse elongation (how much longer the return is than the pulse sent;
    /// Waymo's LiDARs report it), when reported.
    pub elongation: Option<Vec<f32>>,
}

impl PointCloud {
    /// An empty cloud with room for `n` points in the four required columns.
    pub fn with_capacity(n: usize) -> Self {
        Self {
            x: Vec::with_capacity(n),
            y: Vec::with_capacity(n),
            z: Vec::with_capacity(n),
            intensity: Vec::with_capacity(n),
            ..Self::default()
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// True when the cloud holds no point.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Append one point with the four required columns.
    pub fn push(&mut self, x: f32, y: f32, z: f32, intensity: f32) {
        self.x.push(x);
        self.y.push(y);
        self.z.push(z);
        self.intensity.push(intensity);
    }

    /// Position of point `i`.
    pub fn position(&self, i: usize) -> [f32; 3] {
        [self.x[i], self.y[i], self.z[i]]
    }

    /// Bytes held by the point columns (for throughput figures).
    pub fn payload_bytes(&self) -> usize {
        let n = self.len();
        16 * n
            + self.ring.as_ref().map_or(0, |_| 2 * n)
            + self.time.as_ref().map_or(0, |_| 4 * n)
            + self.rgba.as_ref().map_or(0, |_| 4 * n)
            + self.elongation.as_ref().map_or(0, |_| 4 * n)
    }
}

/// How the working cloud relates to the points of the input message.
///
/// Decoders drop NaN and infinite points from the working cloud; every output
/// must still refer to the input's own points in the input's order, so the
/// map from working index to input index is kept.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct InputLayout {
    /// Points in the input message, invalid ones included.
    pub input_points: usize,
    /// `kept[i]` is the input index of working point `i`; `None` means identity.
    pub kept: Option<Vec<u32>>,
    /// The dropped points' own x, y, z, intensity, in input order, so outputs
    /// can repeat the input's values bit for bit.
    pub dropped: Vec<[f32; 4]>,
    /// After voxel downsampling: which working point stands for each point of
    /// the cloud before it, whose own values it keeps.
    pub voxels: Option<VoxelMap>,
}

/// How a cloud before voxel downsampling maps onto the working points: outputs
/// still write every input point, with its own values and its voxel's labels.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct VoxelMap {
    /// For each point of the cloud before downsampling (the points `kept`
    /// names, in order), the working point standing for it, or
    /// [`VoxelMap::REMOVED`] when a later filter removed that working point.
    pub stands_for: Vec<u32>,
    /// That cloud's own x, y, z and intensity.
    pub before: [Vec<f32>; 4],
}

impl VoxelMap {
    /// A point whose voxel a later filter removed: outputs label it 0.
    pub const REMOVED: u32 = u32::MAX;
}

impl InputLayout {
    /// Layout of a cloud taken whole from its input.
    pub fn identity(n: usize) -> Self {
        Self {
            input_points: n,
            kept: None,
            dropped: Vec::new(),
            voxels: None,
        }
    }

    /// The four point columns in input order, dropped points with their own
    /// values; borrowed when the cloud is the input whole.
    pub fn input_columns<'a>(&'a self, points: &'a PointCloud) -> [Cow<'a, [f32]>; 4] {
        let columns: [&'a [f32]; 4] = match &self.voxels {
            Some(v) => [&v.before[0], &v.before[1], &v.before[2], &v.before[3]],
            None => [&points.x, &points.y, &points.z, &points.intensity],
        };
        let mut out = columns.map(|c| self.scatter_kept(c, f32::NAN));
        if let Some(kept) = &self.kept {
            let mut dropped = self.dropped.iter();
            let mut next_kept = kept.iter().peekable();
            for i in 0..self.input_points {
                if next_kept.peek() == Some(&&(i as u32)) {
                    next_kept.next();
                } else if let Some(values) = dropped.next() {
                    for (column, v) in out.iter_mut().zip(values) {
                        column.to_mut()[i] = *v;
                    }
                }
            }
        }
        out
    }

    /// Scatter a per-working-point column back to input order, filling points
    /// that were dropped with `fill`; borrowed when nothing was dropped. After
    /// voxel downsampling every point takes its voxel's value.
    pub fn scatter<'a, T: Copy>(&self, values: &'a [T], fill: T) -> Cow<'a, [T]> {
        match &self.voxels {
            None => self.scatter_kept(values, fill),
            Some(v) => {
                let before: Vec<T> = v
                    .stands_for
                    .iter()
                    .map(|&w| {
                        if w == VoxelMap::REMOVED {
                            fill
                        } else {
                            values[w as usize]
                        }
                    })
                    .collect();
                Cow::Owned(self.scatter_kept(&before, fill).into_owned())
            }
        }
    }

    /// The input index of working point `i` (after voxel downsampling, of the
    /// first input point its voxel stands for).
    pub fn input_index(&self, i: u32) -> u32 {
        let before = match &self.voxels {
            Some(v) => v.stands_for.iter().position(|&w| w == i).map_or(i, |j| j as u32),
            None => i,
        };
        self.kept.as_ref().map_or(before, |k| k[before as usize])
    }

    /// [`InputLayout::scatter`] of a column of the cloud `kept` describes.
    fn scatter_kept<'a, T: Copy>(&self, values: &'a [T], fill: T) -> Cow<'a, [T]> {
        match &self.kept {
            None => Cow::Borrowed(values),
            Some(kept) => {
                let mut out = vec![fill; self.input_points];
                for (&input_index, &v) in kept.iter().zip(values) {
                    out[input_index as usize] = v;
                }
                Cow::Owned(out)
            }
        }
    }
}

/// One weakly labelled point: an index into the working cloud and its class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WeakLabel {
    /// Index into the frame's working cloud.
    pub point: u32,
    /// Class id in the pipeline's [`ClassTable`].
    pub class: u16,
}

/// An oriented 3D box in the frame's coordinates (yaw about +z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Box3 {
    /// Box centre, metres.
    pub center: [f32; 3],
    /// Full extents along the box's own x (length), y (width) and z (height).
    pub size: [f32; 3],
    /// Rotation about +z, radians.
    pub yaw: f32,
    /// Class id.
    pub class: u16,
    /// Confidence in [0, 1] (1 for ground truth).
    pub score: f32,
    /// Instance id (0 when none).
    pub instance: u32,
}

/// A rigid transform: translation and unit quaternion (x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Translation, metres.
    pub translation: [f64; 3],
    /// Rotation as a unit quaternion (x, y, z, w).
    pub rotation: [f64; 4],
}

impl Pose {
    /// The pose as a rigid transform (child to parent); the quaternion is normalised.
    pub fn isometry(&self) -> nalgebra::Isometry3<f64> {
        let [x, y, z, w] = self.rotation;
        nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::from(nalgebra::Vector3::from(self.translation)),
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)),
        )
    }
}

/// Ground truth attached to a frame by the simulator or a converter.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GroundTruth {
    /// Semantic class per working point.
    pub semantic: Option<Vec<u16>>,
    /// Instance id per working point (0 = no instance).
    pub instance: Option<Vec<u32>>,
    /// Boxes of every visible object.
    pub boxes: Vec<Box3>,
    /// Regions whose points are ignored in evaluation (KITTI `DontCare`).
    pub ignore: Vec<Box3>,
}

/// The flat K-nearest-neighbour graph of a frame: `n·k` indices and squared
/// distances, row `i` holding point `i`'s neighbours nearest first.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct KnnGraph {
    /// Neighbours per point.
    pub k: usize,
    /// `indices[i*k + j]` is the j-th neighbour of point `i`.
    pub indices: Vec<u32>,
    /// Squared distance to that neighbour.
    pub sq_dists: Vec<f32>,
}

/// What the merge stage needs to know about one cluster.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ClusterStats {
    /// Points in the cluster.
    pub size: u32,
    /// Mean position.
    pub centroid: [f32; 3],
    /// Axis-aligned bounds: minimum corner.
    pub min: [f32; 3],
    /// Axis-aligned bounds: maximum corner.
    pub max: [f32; 3],
    /// Standard deviations along the principal axes, largest first (PCA extents).
    pub principal_sd: [f32; 3],
    /// Mean intensity.
    pub mean_intensity: f32,
    /// Mean of the members' unit normals (not renormalised: its length says how flat the cluster is).
    pub mean_normal: [f32; 3],
    /// Class of the weak label the cluster holds, 0 when none.
    pub label: u16,
}

/// The slots the stages fill, in the order the pipeline computes them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Annotations {
    /// Neighbour graph (geometry stage).
    pub knn: Option<KnnGraph>,
    /// Unit normal per point, oriented toward the sensor (geometry stage).
    pub normals: Option<Vec<[f32; 3]>>,
    /// Normalised curvature 3·λ0/Σλ in [0, 1] per point (geometry stage).
    pub curvature: Option<Vec<f32>>,
    /// Degenerate-neighbourhood flags per point (`geometry::normals::FLAG_*`; 0 = well defined).
    pub surface_flags: Option<Vec<u8>>,
    /// Region-expansion cluster id per point, from 1 (expansion stage).
    pub cluster: Option<Vec<u32>>,
    /// Statistics of each cluster; `clusters[id - 1]` describes cluster `id`.
    pub clusters: Vec<ClusterStats>,
    /// Pseudo label per point: the weak label of its cluster, 0 where none (expansion stage).
    pub pseudo_labels: Option<Vec<u16>>,
    /// Merged segment id per point, from 1 (merge stage).
    pub segment: Option<Vec<u32>>,
    /// Statistics of each segment; `segments[id - 1]` describes segment `id` (merge stage).
    pub segments: Vec<ClusterStats>,
    /// Predicted semantic class per point (network stage).
    pub semantic: Option<Vec<u16>>,
    /// Score of the predicted class per point.
    pub semantic_score: Option<Vec<f32>>,
    /// Instance id per point, unique in the frame (0 = none): the merge stage's
    /// instance candidates, or a later stage's instances.
    pub instance: Option<Vec<u32>>,
    /// The detection head's vote of each point (network stage, models trained
    /// with `--task detect`): what `detect` groups into learned boxes. Not
    /// carried across process edges (`segment` and `detect` run in one worker).
    pub object_votes: Option<Vec<ObjectVote>>,
    /// The most probable thing class of each point by the network, and its
    /// probability, whichever class won (network stage): where `detect` looks
    /// for objects the network leans towards without calling them. Not carried
    /// across process edges, as `object_votes`.
    pub thing_scores: Option<ThingScores>,
    /// Predicted boxes.
    pub boxes: Vec<Box3>,
}

/// Per point, the thing class the network gives the highest probability and
/// that probability (class 0 and probability 0 where no thing class applies).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ThingScores {
    /// Class id per point.
    pub class: Vec<u16>,
    /// Its softmax probability per point.
    pub score: Vec<f32>,
}

/// One point's vote for the object it belongs to (VoteNet-style): how sure
/// the network is that the point lies on an object, and that object's box.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ObjectVote {
    /// Probability that the point belongs to an object, in [0, 1].
    pub objectness: f32,
    /// The object's centre, metres, in the cloud's coordinates.
    pub center: [f32; 3],
    /// The object's full extents (length ≥ width, height), metres.
    pub size: [f32; 3],
    /// The object's yaw about +z, radians, in [0, π) (a box is the same turned by π).
    pub yaw: f32,
}

/// Which message ecosystem a frame came from, so sinks can answer in kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Ecosystem {
    /// ROS 2 (`sensor_msgs/msg/PointCloud2`, CDR).
    Ros2,
    /// ROS 1 (`sensor_msgs/PointCloud2`, ros1 serialisation).
    Ros1,
    /// Foxglove schemas (`foxglove.PointCloud`, protobuf or JSON).
    #[default]
    Foxglove,
}

/// One LiDAR sweep and everything the pipeline knows and computes about it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Frame {
    /// Position in the source's stream, from 0; sinks see frames in this order.
    pub seq: u64,
    /// Position in the stream of the process edge the frame last crossed
    /// (`dist`), when it came through one; the collector orders by it.
    pub edge_ticket: Option<u64>,
    /// Sensor stamp, nanoseconds since the Unix epoch.
    pub stamp_ns: u64,
    /// Log (receive) time, nanoseconds; outputs are logged at the same time.
    pub log_time_ns: u64,
    /// Coordinate frame of the points (`velo_link`, `lidar_top`, ...).
    pub frame_id: String,
    /// Topic or key the cloud came from.
    pub topic: String,
    /// The ecosystem of the input message.
    pub ecosystem: Ecosystem,
    /// The working cloud (finite points only).
    pub points: PointCloud,
    /// How the working cloud maps back to the input message's points.
    pub layout: InputLayout,
    /// The few labelled points (20-200 per scene in the paper's setting).
    pub weak_labels: Vec<WeakLabel>,
    /// Ground truth, when the source has it.
    pub truth: Option<GroundTruth>,
    /// Ego pose in the world frame, when known.
    pub ego_pose: Option<Pose>,
    /// Where the sensor is in the cloud's coordinates (the origin unless the
    /// cloud was recorded in another frame, e.g. `base_link`): normals face it
    /// and the range view is taken from it.
    pub sensor_origin: [f32; 3],
    /// What the stages computed.
    pub annotations: Annotations,
    /// Recorded messages carried to the sinks unchanged (the input log's other
    /// channels, the cloud itself), so an output log can contain its input.
    pub passthrough: Vec<RecordedMessage>,
}

impl Frame {
    /// A frame holding `points`, taken whole from its input.
    pub fn new(seq: u64, stamp_ns: u64, frame_id: impl Into<String>, points: PointCloud) -> Self {
        let n = points.len();
        Self {
            seq,
            stamp_ns,
            log_time_ns: stamp_ns,
            frame_id: frame_id.into(),
            points,
            layout: InputLayout::identity(n),
            ..Self::default()
        }
    }

    /// Number of working points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when the frame holds no working point.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scatter_restores_input_order_and_fills_dropped_points() {
        let layout = InputLayout {
            input_points: 5,
            kept: Some(vec![0, 2, 3]),
            dropped: vec![[f32::NAN; 4]; 2],
            voxels: None,
        };
        assert_eq!(*layout.scatter(&[7u16, 8, 9], 0), [7, 0, 8, 9, 0]);
        assert_eq!(*InputLayout::identity(2).scatter(&[1u32, 2], 0), [1, 2]);
    }
}
