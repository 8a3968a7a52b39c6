//! The labelled cloud and the boxes as lidarflow publishes them, in the two
//! message families it writes (ROS 2 CDR, Foxglove protobuf). The MCAP output
//! log, the drive log and the Zenoh sink all encode through here.

use prost::Message as _;

use super::mcap_out::Schema;
use super::packed::{encode_labelled, labelled_fields, LabelSource, LABELLED_POINT_STEP};
use super::wire::{FramedMessage, WireWriter};
use super::{foxglove, ros};
use crate::frame::{Box3, ClassTable, Frame};

/// `sensor_msgs/msg/PointCloud2` in CDR.
pub const LABELS_ROS2: Schema = Schema {
    name: ros::POINTCLOUD2_ROS2,
    encoding: "ros2msg",
    data: ros::POINTCLOUD2_MSG.as_bytes(),
    message_encoding: "cdr",
};
/// `foxglove.PointCloud` in protobuf.
pub const LABELS_FOXGLOVE: Schema = Schema {
    name: foxglove::POINTCLOUD,
    encoding: "protobuf",
    data: foxglove::POINTCLOUD_DESCRIPTOR,
    message_encoding: "protobuf",
};
/// `vision_msgs/msg/Detection3DArray` in CDR.
pub const BOXES_ROS2: Schema = Schema {
    name: ros::DETECTION3D_ARRAY,
    encoding: "ros2msg",
    data: ros::DETECTION3D_ARRAY_MSG.as_bytes(),
    message_encoding: "cdr",
};
/// `foxglove.SceneUpdate` in protobuf.
pub const BOXES_FOXGLOVE: Schema = Schema {
    name: foxglove::SCENE_UPDATE,
    encoding: "protobuf",
    data: foxglove::SCENE_UPDATE_DESCRIPTOR,
    message_encoding: "protobuf",
};

/// A frame's labelled cloud, laid out and ready to be written into any buffer
/// of [`len`](Self::len) bytes: a `Vec`, or a shared-memory buffer (the Zenoh sink).
pub struct LabelledMessage<'a> {
    frame: &'a Frame,
    labels: LabelSource<'a>,
    framed: FramedMessage,
}

impl<'a> LabelledMessage<'a> {
    /// Lay out `frame`'s predictions (ROS 2 CDR or Foxglove protobuf), dense
    /// where every input point was kept.
    pub fn new(frame: &'a Frame, ros2: bool) -> Self {
        Self::with_labels(
            frame,
            LabelSource::predictions(frame),
            ros2,
            frame.layout.kept.is_none(),
        )
    }

    /// Lay out `labels` of `frame` (the drive log's truth, say), with PointCloud2's
    /// `is_dense` set to `dense` (Foxglove has no such field).
    pub fn with_labels(frame: &'a Frame, labels: LabelSource<'a>, ros2: bool, dense: bool) -> Self {
        let fields = labelled_fields();
        let n = frame.layout.input_points;
        let framed = if ros2 {
            let writer = WireWriter::cdr(ros::pointcloud2_capacity(fields.len(), 0, 0));
            ros::pointcloud2_framed(
                writer,
                frame.stamp_ns,
                &frame.frame_id,
                &fields,
                LABELLED_POINT_STEP,
                n,
                dense,
            )
        } else {
            foxglove::pointcloud_framed(frame.stamp_ns, &frame.frame_id, &fields, LABELLED_POINT_STEP, n)
        };
        Self { frame, labels, framed }
    }

    /// Bytes of the encoded message.
    pub fn len(&self) -> usize {
        self.framed.len()
    }

    /// Whether the message has no bytes (never: a cloud has a header).
    pub fn is_empty(&self) -> bool {
        self.framed.is_empty()
    }

    /// Encode into `out`, exactly [`len`](Self::len) bytes: header, then every point packed in place.
    pub fn write(&self, out: &mut [u8]) {
        self.framed
            .write(out, |data| encode_labelled(self.frame, self.labels, data));
    }

    /// The encoded message as a new `Vec`.
    pub fn to_vec(&self) -> Vec<u8> {
        self.framed
            .to_vec(|data| encode_labelled(self.frame, self.labels, data))
    }
}

/// Encode a frame's labelled cloud in lidarflow's labelled layout (ROS 2 CDR or
/// Foxglove protobuf) into `out`, reusing its allocation.
pub fn encode_labels(frame: &Frame, ros2: bool, out: &mut Vec<u8>) {
    let message = LabelledMessage::new(frame, ros2);
    out.clear();
    out.resize(message.len(), 0);
    message.write(out);
}

/// Encode `boxes` of `frame` as `vision_msgs/msg/Detection3DArray` (ROS 2 CDR) or `foxglove.SceneUpdate`.
pub fn encode_boxes(frame: &Frame, boxes: &[Box3], classes: &ClassTable, ros2: bool) -> Vec<u8> {
    if ros2 {
        ros::write_detection3d_array_cdr(frame.stamp_ns, &frame.frame_id, boxes, classes)
    } else {
        foxglove::scene_update(frame.stamp_ns, &frame.frame_id, boxes, classes).encode_to_vec()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::PointCloud;
    use crate::io::cloud::CloudFormat;

    fn labelled_frame() -> Frame {
        let mut points = PointCloud::with_capacity(3);
        points.push(1.0, 2.0, 3.0, 0.25);
        points.push(-4.0, 5.5, 0.5, 0.75);
        points.push(10.0, 0.0, -1.5, 1.0);
        let mut frame = Frame::new(7, 1_700_000_000_123_456_789, "velodyne", points);
        frame.annotations.semantic = Some(vec![9, 1, 0]);
        frame.annotations.semantic_score = Some(vec![0.5, 0.25, 0.0]);
        frame
    }

    /// The message written over a buffer of 0xAA, so that a byte left unwritten shows.
    fn written_in_place(frame: &Frame, ros2: bool) -> Vec<u8> {
        let message = LabelledMessage::new(frame, ros2);
        let mut in_place = vec![0xAA; message.len()];
        message.write(&mut in_place);
        in_place
    }

    #[test]
    fn laid_out_foxglove_bytes_equal_prost_encoding_the_whole_message() {
        let frame = labelled_frame();
        let in_place = written_in_place(&frame, false);
        let whole = foxglove::pointcloud(
            frame.stamp_ns,
            &frame.frame_id,
            &labelled_fields(),
            LABELLED_POINT_STEP,
            3,
            |d| encode_labelled(&frame, LabelSource::predictions(&frame), d),
        );
        assert_eq!(in_place, whole.encode_to_vec());
    }

    /// A cloud of several encoding blocks, with some points dropped at decode
    /// and only some label columns present: every input point is written, each
    /// value in place, absent labels as zeros over a buffer of 0xAA.
    #[test]
    fn labelled_points_are_written_whole_across_blocks_with_absent_labels_zero() {
        let n = 700;
        let mut points = PointCloud::with_capacity(n);
        for i in 0..n {
            points.push(i as f32, -(i as f32), 0.5 * i as f32, (i % 10) as f32 / 10.0);
        }
        let mut frame = Frame::new(3, 1_000, "velodyne", points);
        frame.annotations.semantic = Some((0..n).map(|i| (i % 19) as u16 + 1).collect());
        frame.annotations.segment = Some((0..n).map(|i| i as u32 * 3).collect());
        frame.annotations.semantic_score = Some((0..n).map(|i| i as f32 / n as f32).collect());
        let bytes = written_in_place(&frame, true);
        let m = CloudFormat::Ros2
            .decode(&bytes, &["semantic", "instance", "cluster", "segment"])
            .unwrap();
        assert_eq!(m.cloud.points.len(), n - 1, "point 0 is at the origin: a no-return");
        let kept = m.cloud.layout.kept.as_ref().unwrap();
        assert_eq!(kept[0], 1);
        let column = |name: &str| &m.cloud.labels.iter().find(|(l, _)| l == name).unwrap().1;
        for (w, &i) in kept.iter().enumerate() {
            let i = i as usize;
            assert_eq!(m.cloud.points.x[w], i as f32);
            assert_eq!(m.cloud.points.y[w], -(i as f32));
            assert_eq!(m.cloud.points.z[w], 0.5 * i as f32);
            assert_eq!(m.cloud.points.intensity[w], (i % 10) as f32 / 10.0);
            assert_eq!(column("semantic")[w], (i % 19) as u32 + 1);
            assert_eq!(column("segment")[w], i as u32 * 3);
            assert_eq!(column("instance")[w], 0);
            assert_eq!(column("cluster")[w], 0);
        }
        // The score and the padding, straight from the bytes of the last point.
        let cloud = ros::parse_pointcloud2_cdr(&bytes).unwrap();
        let data = &cloud.packed.data[(n - 1) * LABELLED_POINT_STEP..];
        assert_eq!(&data[26..28], &[0, 0]);
        assert_eq!(f32::from_le_bytes(data[32..36].try_into().unwrap()), 699.0 / 700.0);
    }

    #[test]
    fn laid_out_cdr_decodes_to_the_frame_it_came_from() {
        let frame = labelled_frame();
        let in_place = written_in_place(&frame, true);
        let mut grown = Vec::new();
        encode_labels(&frame, true, &mut grown);
        assert_eq!(in_place, grown);
        let decoded = CloudFormat::Ros2.decode(&in_place, &["semantic"]).unwrap();
        assert_eq!(decoded.stamp_ns, frame.stamp_ns);
        assert_eq!(decoded.frame_id, "velodyne");
        let cloud = decoded.cloud.points;
        assert_eq!(
            (cloud.x.clone(), cloud.y.clone(), cloud.z.clone()),
            (frame.points.x.clone(), frame.points.y.clone(), frame.points.z.clone())
        );
        assert_eq!(cloud.intensity, vec![0.25, 0.75, 1.0]);
        // `is_dense` (the tail after the data): every input point is in the message.
        assert_eq!(*in_place.last().unwrap(), 1);
        // The network's score, float32 at offset 32 of each point.
        let data = &in_place[in_place.len() - 1 - 3 * LABELLED_POINT_STEP..in_place.len() - 1];
        let scores: Vec<f32> = data
            .chunks_exact(LABELLED_POINT_STEP)
            .map(|p| f32::from_le_bytes(p[32..36].try_into().unwrap()))
            .collect();
        assert_eq!(scores, vec![0.5, 0.25, 0.0]);
    }
}
