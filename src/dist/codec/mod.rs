//! The whole [`Frame`] as one protobuf message (`lidarflow.EdgeFrame`,
//! `data_schema/lidarflow/edge_frame.proto`), for the edges between processes.
//!
//! Per-point columns travel as little-endian byte strings rather than
//! `repeated` fields: one length-checked copy per column instead of a varint
//! per value. Everything a stage may have added travels, except the k-NN graph
//! unless asked for: it is the largest annotation (8 bytes × k per point), and
//! a `geometry` node after the edge rebuilds it faster than it crosses the wire
//! (`expand` without one reports the missing graph).

mod schema;

use std::collections::HashMap;
use std::sync::Arc;

use prost::Message as _;

pub use schema::{
    AnnotationsMsg, BoxMsg, ClusterColumns, EdgeFrame, Knn, Label, Layout, Points, PoseMsg, Recorded, Truth,
};

use crate::error::{Error, Result};
use crate::frame::{
    Annotations, Box3, ClusterStats, Ecosystem, Frame, GroundTruth, InputLayout, KnnGraph, PointCloud, Pose,
    RecordedChannel, RecordedMessage, RecordedSchema, VoxelMap, WeakLabel,
};

/// A fixed-size value stored little-endian in a byte column.
trait LeValue: bytemuck::Pod {
    fn put(self, out: &mut Vec<u8>);
    fn get(bytes: &[u8]) -> Self;
}

macro_rules! le_value {
    ($($t:ty),*) => {$(
        impl LeValue for $t {
            fn put(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
            fn get(bytes: &[u8]) -> Self {
                <$t>::from_le_bytes(bytes.try_into().expect("chunk of the value's size"))
            }
        }
    )*};
}
le_value!(u8, u16, u32, f32);

/// A column as LE bytes: one copy on little-endian hosts (every host we target).
fn column_bytes<T: LeValue>(values: &[T]) -> Vec<u8> {
    if cfg!(target_endian = "little") {
        return bytemuck::cast_slice(values).to_vec();
    }
    let mut out = Vec::with_capacity(std::mem::size_of_val(values));
    for v in values {
        v.put(&mut out);
    }
    out
}

fn flat_bytes<const N: usize>(values: &[[f32; N]]) -> Vec<u8> {
    column_bytes(values.as_flattened())
}

/// Decode a column of `expected` values (any count when `None`), naming the field on error.
fn column<T: LeValue>(field: &str, bytes: &[u8], expected: Option<usize>) -> Result<Vec<T>> {
    let size = std::mem::size_of::<T>();
    if !bytes.len().is_multiple_of(size) || expected.is_some_and(|n| bytes.len() != n * size) {
        return Err(Error::Decode(format!(
            "edge frame: field '{field}' holds {} bytes, expected {} values of {} bytes",
            bytes.len(),
            expected.map_or("whole".to_string(), |n| n.to_string()),
            size
        )));
    }
    if cfg!(target_endian = "little") {
        // Copies into a buffer aligned for T (the message's bytes need not be).
        return Ok(bytemuck::pod_collect_to_vec(bytes));
    }
    Ok(bytes.chunks_exact(size).map(T::get).collect())
}

fn flat<const N: usize>(field: &str, bytes: &[u8], points: usize) -> Result<Vec<[f32; N]>> {
    let values: Vec<f32> = column(field, bytes, Some(points * N))?;
    Ok(values
        .chunks_exact(N)
        .map(|c| c.try_into().expect("chunk of N"))
        .collect())
}

fn fixed<const N: usize, T: Copy>(field: &str, values: &[T]) -> Result<[T; N]> {
    values.try_into().map_err(|_| {
        Error::Decode(format!(
            "edge frame: field '{field}' has {} values, expected {N}",
            values.len()
        ))
    })
}

fn invalid(what: String) -> Error {
    Error::Decode(format!("edge frame: {what}"))
}

/// The layout must describe the cloud: kept indices rising and within the
/// input, and the input exactly the kept points plus the dropped ones.
fn check_layout(layout: &InputLayout, count: usize) -> Result<()> {
    let count = match &layout.voxels {
        None => count,
        Some(v) => {
            if let Some(bad) = v
                .stands_for
                .iter()
                .find(|&&w| w != VoxelMap::REMOVED && w as usize >= count)
            {
                return Err(invalid(format!(
                    "layout.voxel_stands_for names point {bad} of a {count}-point cloud"
                )));
            }
            v.stands_for.len()
        }
    };
    let expected = count + layout.dropped.len();
    if layout.input_points != expected {
        return Err(invalid(format!(
            "layout.input_points is {} but the cloud keeps {count} and drops {} points",
            layout.input_points,
            layout.dropped.len()
        )));
    }
    match &layout.kept {
        None if !layout.dropped.is_empty() => Err(invalid("dropped points without the kept indices".into())),
        Some(kept) if kept.windows(2).any(|w| w[0] >= w[1]) => Err(invalid("layout.kept does not rise".into())),
        Some(kept) if kept.last().is_some_and(|&i| i as usize >= layout.input_points) => Err(invalid(format!(
            "layout.kept index {} is beyond the input's {} points",
            kept.last().unwrap(),
            layout.input_points
        ))),
        _ => Ok(()),
    }
}

/// Every index an annotation holds must point into the cloud or its statistics.
fn check_annotations(a: &Annotations, count: usize) -> Result<()> {
    if let Some(g) = &a.knn {
        if g.k == 0 && count > 0 {
            return Err(invalid("knn.k is 0".into()));
        }
        if let Some(bad) = g.indices.iter().find(|&&j| j as usize >= count) {
            return Err(invalid(format!("knn index {bad} in a {count}-point cloud")));
        }
    }
    let ids = |name: &str, ids: &Option<Vec<u32>>, stats: usize| -> Result<()> {
        match ids
            .as_ref()
            .and_then(|v| v.iter().find(|&&c| c == 0 || c as usize > stats))
        {
            Some(bad) if stats > 0 => Err(invalid(format!("{name} id {bad} outside 1..={stats} (its statistics)"))),
            _ => Ok(()),
        }
    };
    ids("cluster", &a.cluster, a.clusters.len())?;
    ids("segment", &a.segment, a.segments.len())
}

fn box_msg(b: &Box3) -> BoxMsg {
    BoxMsg {
        center: b.center.to_vec(),
        size: b.size.to_vec(),
        yaw: b.yaw,
        class: b.class as u32,
        score: b.score,
        instance: b.instance,
    }
}

fn box3(m: &BoxMsg) -> Result<Box3> {
    Ok(Box3 {
        center: fixed("box.center", &m.center)?,
        size: fixed("box.size", &m.size)?,
        yaw: m.yaw,
        class: m.class as u16,
        score: m.score,
        instance: m.instance,
    })
}

fn boxes(ms: &[BoxMsg]) -> Result<Vec<Box3>> {
    ms.iter().map(box3).collect()
}

/// What an edge carries besides the frame's own data.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EncodeOptions {
    /// Carry the k-NN graph (off by default: recomputing is cheaper than sending).
    pub knn: bool,
}

/// Encode `frame` as the edge message with `ticket`.
pub fn encode(frame: &Frame, ticket: u64, options: EncodeOptions) -> Vec<u8> {
    let p = &frame.points;
    let a = &frame.annotations;
    let msg = EdgeFrame {
        ticket,
        seq: frame.seq,
        stamp_ns: frame.stamp_ns,
        log_time_ns: frame.log_time_ns,
        frame_id: frame.frame_id.clone(),
        topic: frame.topic.clone(),
        ecosystem: match frame.ecosystem {
            Ecosystem::Foxglove => 0,
            Ecosystem::Ros2 => 1,
            Ecosystem::Ros1 => 2,
        },
        points: Some(Points {
            x: column_bytes(&p.x),
            y: column_bytes(&p.y),
            z: column_bytes(&p.z),
            intensity: column_bytes(&p.intensity),
            ring: p.ring.as_deref().map(column_bytes),
            time: p.time.as_deref().map(column_bytes),
            rgba: p.rgba.as_deref().map(column_bytes),
            elongation: p.elongation.as_deref().map(column_bytes),
        }),
        layout: Some(Layout {
            input_points: frame.layout.input_points as u32,
            kept: frame.layout.kept.as_deref().map(column_bytes),
            dropped: flat_bytes(&frame.layout.dropped),
            voxel_stands_for: frame.layout.voxels.as_ref().map(|v| column_bytes(&v.stands_for)),
            voxel_before: frame.layout.voxels.as_ref().map_or_else(Vec::new, |v| {
                v.before.concat().iter().flat_map(|x| x.to_le_bytes()).collect()
            }),
        }),
        weak_labels: frame
            .weak_labels
            .iter()
            .map(|l| Label {
                point: l.point,
                class: l.class as u32,
            })
            .collect(),
        truth: frame.truth.as_ref().map(|t| Truth {
            semantic: t.semantic.as_deref().map(column_bytes),
            instance: t.instance.as_deref().map(column_bytes),
            boxes: t.boxes.iter().map(box_msg).collect(),
            ignore: t.ignore.iter().map(box_msg).collect(),
        }),
        ego_pose: frame.ego_pose.map(|pose| PoseMsg {
            translation: pose.translation.to_vec(),
            rotation: pose.rotation.to_vec(),
        }),
        sensor_origin: if frame.sensor_origin == [0.0; 3] {
            Vec::new()
        } else {
            frame.sensor_origin.to_vec()
        },
        annotations: Some(AnnotationsMsg {
            knn: a.knn.as_ref().filter(|_| options.knn).map(|g| Knn {
                k: g.k as u32,
                indices: column_bytes(&g.indices),
                sq_dists: column_bytes(&g.sq_dists),
            }),
            normals: a.normals.as_deref().map(flat_bytes),
            curvature: a.curvature.as_deref().map(column_bytes),
            surface_flags: a.surface_flags.clone(),
            cluster: a.cluster.as_deref().map(column_bytes),
            clusters: (!a.clusters.is_empty()).then(|| cluster_columns(&a.clusters)),
            segments: (!a.segments.is_empty()).then(|| cluster_columns(&a.segments)),
            pseudo_labels: a.pseudo_labels.as_deref().map(column_bytes),
            segment: a.segment.as_deref().map(column_bytes),
            semantic: a.semantic.as_deref().map(column_bytes),
            semantic_score: a.semantic_score.as_deref().map(column_bytes),
            instance: a.instance.as_deref().map(column_bytes),
            boxes: a.boxes.iter().map(box_msg).collect(),
        }),
        passthrough: frame
            .passthrough
            .iter()
            .map(|m| {
                let schema = m.channel.schema.as_ref();
                Recorded {
                    channel_id: m.channel.id as u32,
                    topic: m.channel.topic.clone(),
                    message_encoding: m.channel.message_encoding.clone(),
                    metadata: m.channel.metadata.clone(),
                    schema_id: schema.map_or(0, |s| s.id as u32),
                    schema_name: schema.map_or(String::new(), |s| s.name.clone()),
                    schema_encoding: schema.map_or(String::new(), |s| s.encoding.clone()),
                    schema_data: schema.map_or(Vec::new(), |s| s.data.to_vec()),
                    sequence: m.sequence,
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                    data: m.data.clone(),
                }
            })
            .collect(),
    };
    msg.encode_to_vec()
}

/// Decode an edge message, every column checked against the point count; the
/// frame's [`Frame::edge_ticket`] holds the message's ticket.
pub fn decode(bytes: &[u8]) -> Result<Frame> {
    let msg = EdgeFrame::decode(bytes).map_err(|e| Error::Decode(format!("edge frame: {e}")))?;
    let p = msg.points.unwrap_or_default();
    let x: Vec<f32> = column("points.x", &p.x, None)?;
    let n = Some(x.len());
    let points = PointCloud {
        x,
        y: column("points.y", &p.y, n)?,
        z: column("points.z", &p.z, n)?,
        intensity: column("points.intensity", &p.intensity, n)?,
        ring: p.ring.map(|b| column("points.ring", &b, n)).transpose()?,
        time: p.time.map(|b| column("points.time", &b, n)).transpose()?,
        rgba: p.rgba.map(|b| column("points.rgba", &b, n)).transpose()?,
        elongation: p.elongation.map(|b| column("points.elongation", &b, n)).transpose()?,
    };
    let count = points.len();
    let layout = match msg.layout {
        None => InputLayout::identity(count),
        Some(l) => {
            let voxels = match l.voxel_stands_for {
                None => None,
                Some(b) => {
                    let stands_for: Vec<u32> = column("layout.voxel_stands_for", &b, None)?;
                    let m = stands_for.len();
                    let before: Vec<f32> = column("layout.voxel_before", &l.voxel_before, Some(4 * m))?;
                    let part = |k: usize| before[k * m..(k + 1) * m].to_vec();
                    Some(VoxelMap {
                        before: [part(0), part(1), part(2), part(3)],
                        stands_for,
                    })
                }
            };
            // `kept` describes the cloud before downsampling, when there was one.
            let kept_len = voxels.as_ref().map_or(n, |v| Some(v.stands_for.len()));
            InputLayout {
                input_points: l.input_points as usize,
                kept: l.kept.map(|b| column("layout.kept", &b, kept_len)).transpose()?,
                dropped: {
                    let values: Vec<f32> = column("layout.dropped", &l.dropped, None)?;
                    values
                        .chunks(4)
                        .map(|c| fixed("layout.dropped", c))
                        .collect::<Result<_>>()?
                },
                voxels,
            }
        }
    };
    check_layout(&layout, count)?;
    if let Some(bad) = msg.weak_labels.iter().find(|l| l.point as usize >= count) {
        return Err(Error::Decode(format!(
            "edge frame: weak label on point {} of a {count}-point cloud",
            bad.point
        )));
    }
    let truth = msg
        .truth
        .map(|t| -> Result<GroundTruth> {
            Ok(GroundTruth {
                semantic: t.semantic.map(|b| column("truth.semantic", &b, n)).transpose()?,
                instance: t.instance.map(|b| column("truth.instance", &b, n)).transpose()?,
                boxes: boxes(&t.boxes)?,
                ignore: boxes(&t.ignore)?,
            })
        })
        .transpose()?;
    let ego_pose = msg
        .ego_pose
        .map(|pose| -> Result<Pose> {
            Ok(Pose {
                translation: fixed("ego_pose.translation", &pose.translation)?,
                rotation: fixed("ego_pose.rotation", &pose.rotation)?,
            })
        })
        .transpose()?;
    let annotations = match msg.annotations {
        None => Annotations::default(),
        Some(a) => Annotations {
            knn: a
                .knn
                .map(|g| -> Result<KnnGraph> {
                    let entries = Some(count * g.k as usize);
                    Ok(KnnGraph {
                        k: g.k as usize,
                        indices: column("knn.indices", &g.indices, entries)?,
                        sq_dists: column("knn.sq_dists", &g.sq_dists, entries)?,
                    })
                })
                .transpose()?,
            normals: a.normals.map(|b| flat("normals", &b, count)).transpose()?,
            curvature: a.curvature.map(|b| column("curvature", &b, n)).transpose()?,
            surface_flags: a.surface_flags.map(|b| column("surface_flags", &b, n)).transpose()?,
            cluster: a.cluster.map(|b| column("cluster", &b, n)).transpose()?,
            clusters: a.clusters.map(|c| cluster_stats(&c)).transpose()?.unwrap_or_default(),
            segments: a.segments.map(|c| cluster_stats(&c)).transpose()?.unwrap_or_default(),
            pseudo_labels: a.pseudo_labels.map(|b| column("pseudo_labels", &b, n)).transpose()?,
            segment: a.segment.map(|b| column("segment", &b, n)).transpose()?,
            semantic: a.semantic.map(|b| column("semantic", &b, n)).transpose()?,
            semantic_score: a.semantic_score.map(|b| column("semantic_score", &b, n)).transpose()?,
            instance: a.instance.map(|b| column("instance", &b, n)).transpose()?,
            // The head's votes stay in the worker that runs `segment` and `detect`.
            object_votes: None,
            thing_scores: None,
            boxes: boxes(&a.boxes)?,
        },
    };
    check_annotations(&annotations, count)?;
    Ok(Frame {
        seq: msg.seq,
        edge_ticket: Some(msg.ticket),
        stamp_ns: msg.stamp_ns,
        log_time_ns: msg.log_time_ns,
        frame_id: msg.frame_id,
        topic: msg.topic,
        ecosystem: match msg.ecosystem {
            1 => Ecosystem::Ros2,
            2 => Ecosystem::Ros1,
            _ => Ecosystem::Foxglove,
        },
        points,
        layout,
        weak_labels: msg
            .weak_labels
            .iter()
            .map(|l| WeakLabel {
                point: l.point,
                class: l.class as u16,
            })
            .collect(),
        truth,
        ego_pose,
        sensor_origin: match msg.sensor_origin.as_slice() {
            [] => [0.0; 3],
            origin => fixed("sensor_origin", origin)?,
        },
        annotations,
        passthrough: recorded_messages(msg.passthrough),
    })
}

fn cluster_columns(clusters: &[ClusterStats]) -> ClusterColumns {
    let gather3 = |f: fn(&ClusterStats) -> [f32; 3]| flat_bytes(&clusters.iter().map(f).collect::<Vec<_>>());
    ClusterColumns {
        size: column_bytes(&clusters.iter().map(|c| c.size).collect::<Vec<_>>()),
        centroid: gather3(|c| c.centroid),
        min: gather3(|c| c.min),
        max: gather3(|c| c.max),
        principal_sd: gather3(|c| c.principal_sd),
        mean_intensity: column_bytes(&clusters.iter().map(|c| c.mean_intensity).collect::<Vec<_>>()),
        mean_normal: gather3(|c| c.mean_normal),
        label: column_bytes(&clusters.iter().map(|c| c.label).collect::<Vec<_>>()),
    }
}

fn cluster_stats(c: &ClusterColumns) -> Result<Vec<ClusterStats>> {
    let size: Vec<u32> = column("clusters.size", &c.size, None)?;
    let n = size.len();
    let centroid = flat::<3>("clusters.centroid", &c.centroid, n)?;
    let min = flat::<3>("clusters.min", &c.min, n)?;
    let max = flat::<3>("clusters.max", &c.max, n)?;
    let principal_sd = flat::<3>("clusters.principal_sd", &c.principal_sd, n)?;
    let mean_intensity: Vec<f32> = column("clusters.mean_intensity", &c.mean_intensity, Some(n))?;
    let mean_normal = flat::<3>("clusters.mean_normal", &c.mean_normal, n)?;
    let label: Vec<u16> = column("clusters.label", &c.label, Some(n))?;
    Ok((0..n)
        .map(|i| ClusterStats {
            size: size[i],
            centroid: centroid[i],
            min: min[i],
            max: max[i],
            principal_sd: principal_sd[i],
            mean_intensity: mean_intensity[i],
            mean_normal: mean_normal[i],
            label: label[i],
        })
        .collect())
}

/// Rebuild recorded messages, sharing one channel value per input channel.
fn recorded_messages(recorded: Vec<Recorded>) -> Vec<RecordedMessage> {
    let mut channels: HashMap<(u32, String), Arc<RecordedChannel>> = HashMap::new();
    recorded
        .into_iter()
        .map(|r| {
            let channel = channels
                .entry((r.channel_id, r.topic.clone()))
                .or_insert_with(|| {
                    Arc::new(RecordedChannel {
                        id: r.channel_id as u16,
                        topic: r.topic,
                        schema: (r.schema_id != 0).then_some(RecordedSchema {
                            id: r.schema_id as u16,
                            name: r.schema_name,
                            encoding: r.schema_encoding,
                            data: r.schema_data,
                        }),
                        message_encoding: r.message_encoding,
                        metadata: r.metadata,
                    })
                })
                .clone();
            RecordedMessage {
                channel,
                sequence: r.sequence,
                log_time: r.log_time,
                publish_time: r.publish_time,
                data: r.data,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;

    fn full_frame() -> Frame {
        let mut points = PointCloud::default();
        for i in 0..5 {
            points.push(i as f32, -(i as f32) * 0.5, 1.25, 0.1 * i as f32);
        }
        points.ring = Some(vec![0, 1, 2, 3, 65535]);
        points.time = Some(vec![0.0, 1e-3, 2e-3, 3e-3, f32::MAX]);
        points.rgba = Some(vec![0xff0000ff, 1, 2, 3, u32::MAX]);
        points.elongation = Some(vec![0.0, 0.25, 1.5, f32::MIN_POSITIVE, 7.0]);
        let b = Box3 {
            center: [1.0, 2.0, 3.0],
            size: [4.0, 2.0, 1.5],
            yaw: 0.25,
            class: 1,
            score: 0.5,
            instance: 7,
        };
        let schema = RecordedSchema {
            id: 3,
            name: "sensor_msgs/msg/Imu".into(),
            encoding: "ros2msg".into(),
            data: b"float64 x".to_vec(),
        };
        let channel = Arc::new(RecordedChannel {
            id: 9,
            topic: "/imu".into(),
            schema: Some(schema),
            message_encoding: "cdr".into(),
            metadata: BTreeMap::from([("k".to_string(), "v".to_string())]),
        });
        Frame {
            seq: 41,
            edge_ticket: None,
            stamp_ns: 1_700_000_000_123_456_789,
            log_time_ns: 1_700_000_000_200_000_000,
            frame_id: "velo_link".into(),
            topic: "/points".into(),
            ecosystem: Ecosystem::Ros1,
            layout: InputLayout {
                input_points: 7,
                kept: Some(vec![0, 1, 3, 4, 6]),
                dropped: vec![[f32::NAN, 0.0, 0.0, 1.0], [f32::INFINITY, 1.0, 2.0, 3.0]],
                voxels: None,
            },
            points,
            weak_labels: vec![WeakLabel { point: 4, class: 13 }],
            truth: Some(GroundTruth {
                semantic: Some(vec![1, 2, 3, 4, 5]),
                instance: Some(vec![0, 0, 9, 9, 1]),
                boxes: vec![b],
                ignore: vec![Box3 { class: 0, ..b }],
            }),
            ego_pose: Some(Pose {
                translation: [1.0, -2.0, 0.5],
                rotation: [0.0, 0.0, 0.6, 0.8],
            }),
            sensor_origin: [1.5, -0.25, 1.8],
            annotations: Annotations {
                knn: Some(KnnGraph {
                    k: 2,
                    indices: (0..10).map(|j| j % 5).collect(),
                    sq_dists: (0..10).map(|v| v as f32).collect(),
                }),
                normals: Some(vec![[0.0, 0.0, 1.0]; 5]),
                curvature: Some(vec![0.0, 0.1, 0.2, 0.3, 1.0]),
                surface_flags: Some(vec![0, 1, 2, 0, 4]),
                cluster: Some(vec![1, 1, 2, 2, 3]),
                clusters: vec![
                    ClusterStats {
                        size: 2,
                        centroid: [0.5, 0.0, 1.25],
                        label: 13,
                        ..ClusterStats::default()
                    },
                    ClusterStats {
                        size: 2,
                        ..ClusterStats::default()
                    },
                    ClusterStats {
                        size: 1,
                        ..ClusterStats::default()
                    },
                ],
                pseudo_labels: Some(vec![0, 0, 13, 13, 0]),
                segment: Some(vec![1, 1, 1, 2, 2]),
                segments: vec![
                    ClusterStats {
                        size: 3,
                        max: [2.0, 0.0, 1.25],
                        label: 13,
                        ..ClusterStats::default()
                    },
                    ClusterStats {
                        size: 2,
                        mean_intensity: 0.35,
                        ..ClusterStats::default()
                    },
                ],
                semantic: Some(vec![9, 9, 13, 13, 0]),
                semantic_score: Some(vec![0.9; 5]),
                instance: Some(vec![0, 0, 1, 1, 0]),
                // Not carried across the edge (see decode).
                object_votes: None,
                thing_scores: None,
                boxes: vec![b],
            },
            passthrough: vec![RecordedMessage {
                channel,
                sequence: 5,
                log_time: 10,
                publish_time: 11,
                data: vec![1, 2, 3],
            }],
        }
    }

    /// Bit-level comparison, so NaN payloads count as equal.
    fn same(a: &Frame, b: &Frame) -> bool {
        format!("{a:?}") == format!("{b:?}")
    }

    #[test]
    fn every_field_survives_the_round_trip() {
        let frame = full_frame();
        let back = decode(&encode(&frame, 12, EncodeOptions { knn: true })).unwrap();
        assert_eq!(back.edge_ticket, Some(12));
        let back = Frame {
            edge_ticket: None,
            ..back
        };
        assert!(same(&frame, &back), "{frame:?}\n!=\n{back:?}");
        assert_eq!(back.layout.dropped[0][0].to_bits(), f32::NAN.to_bits());
    }

    #[test]
    fn a_voxel_downsampled_layout_survives_the_round_trip() {
        let mut cloud = PointCloud::with_capacity(4);
        for i in 0..4 {
            cloud.push(i as f32, 0.0, 0.0, 1.0);
        }
        let mut frame = Frame::new(3, 10, "velo", cloud);
        let mut merged = PointCloud::with_capacity(2);
        merged.push(0.5, 0.0, 0.0, 1.0);
        merged.push(2.5, 0.0, 0.0, 1.0);
        frame.merge_points(&[0, 0, 1, 1], merged);
        frame.retain_points(&[true, false]);
        let back = decode(&encode(&frame, 0, EncodeOptions::default())).unwrap();
        assert_eq!(back.layout, frame.layout);
        assert_eq!(*back.layout.scatter(&[7u16], 0), [7, 7, 0, 0]);
        // A voxel map naming a point the cloud does not have is refused.
        let mut msg = EdgeFrame::decode(encode(&frame, 0, EncodeOptions::default()).as_slice()).unwrap();
        msg.layout.as_mut().unwrap().voxel_stands_for = Some(column_bytes(&[0u32, 0, 1, 5]));
        let e = decode(&msg.encode_to_vec()).unwrap_err().to_string();
        assert!(e.contains("voxel_stands_for names point 1"), "{e}");
    }

    #[test]
    fn the_knn_graph_stays_behind_unless_asked_for() {
        let frame = full_frame();
        let back = decode(&encode(&frame, 0, EncodeOptions::default())).unwrap();
        assert_eq!(back.annotations.knn, None);
        assert_eq!(back.annotations.cluster, frame.annotations.cluster);
    }

    #[test]
    fn a_column_of_the_wrong_length_is_an_error_naming_it() {
        let frame = full_frame();
        let mut msg = EdgeFrame::decode(encode(&frame, 0, EncodeOptions::default()).as_slice()).unwrap();
        msg.annotations.as_mut().unwrap().semantic = Some(vec![0; 4]);
        let err = decode(&msg.encode_to_vec()).unwrap_err().to_string();
        assert!(err.contains("'semantic'"), "{err}");
        let err = decode(&[0xff, 0xff, 0xff]).unwrap_err().to_string();
        assert!(err.starts_with("edge frame:"), "{err}");
    }

    /// The frame's message with one change made to it, decoded.
    fn decode_changed(change: impl FnOnce(&mut EdgeFrame)) -> Result<Frame> {
        let mut msg = EdgeFrame::decode(encode(&full_frame(), 0, EncodeOptions { knn: true }).as_slice()).unwrap();
        change(&mut msg);
        decode(&msg.encode_to_vec())
    }

    #[test]
    fn indices_out_of_range_are_refused_in_decode() {
        let err = |change: fn(&mut EdgeFrame)| decode_changed(change).unwrap_err().to_string();
        let e = err(|m| m.layout.as_mut().unwrap().kept = Some(column_bytes(&[0u32, 1, 3, 4, 7])));
        assert!(e.contains("beyond the input's 7 points"), "{e}");
        let e = err(|m| m.layout.as_mut().unwrap().kept = Some(column_bytes(&[0u32, 3, 1, 4, 6])));
        assert!(e.contains("does not rise"), "{e}");
        let e = err(|m| m.layout.as_mut().unwrap().input_points = 9);
        assert!(e.contains("input_points is 9"), "{e}");
        let e = err(|m| {
            let knn = m.annotations.as_mut().unwrap().knn.as_mut().unwrap();
            knn.indices = column_bytes(&[0u32, 1, 2, 3, 4, 5, 0, 1, 2, 3]);
        });
        assert!(e.contains("knn index 5 in a 5-point cloud"), "{e}");
        let e = err(|m| m.annotations.as_mut().unwrap().cluster = Some(column_bytes(&[1u32, 1, 2, 2, 4])));
        assert!(e.contains("cluster id 4 outside 1..=3"), "{e}");
        let e = err(|m| m.annotations.as_mut().unwrap().segment = Some(column_bytes(&[0u32, 1, 1, 2, 2])));
        assert!(e.contains("segment id 0"), "{e}");
        assert!(decode_changed(|_| {}).is_ok(), "the unchanged frame decodes");
    }

    #[test]
    fn flipped_bytes_decode_to_an_error_or_a_consistent_frame_never_a_panic() {
        let bytes = encode(&full_frame(), 3, EncodeOptions { knn: true });
        for i in 0..bytes.len() {
            for flip in [0x01u8, 0x80, 0xff] {
                let mut b = bytes.clone();
                b[i] ^= flip;
                if let Ok(f) = decode(&b) {
                    // Whatever decodes is safe for every stage and sink to index with.
                    assert!(f
                        .layout
                        .kept
                        .as_ref()
                        .is_none_or(|k| k.iter().all(|&j| (j as usize) < f.layout.input_points)));
                    assert!(f
                        .annotations
                        .knn
                        .as_ref()
                        .is_none_or(|g| g.indices.iter().all(|&j| (j as usize) < f.len())));
                }
            }
        }
    }
}
