//! The labelled cloud and the boxes as lidarflow publishes them, in the two
//! message families it writes (ROS 2 CDR, Foxglove protobuf). The MCAP output
//! log, the drive log and the Zenoh sink all encode through here.

use prost::Message as _;

use super::mcap_out::Schema;
use super::packed::{encode_labelled, labelled_fields, LabelSource, LABELLED_POINT_STEP};
use super::wire::WireWriter;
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

/// Encode a frame's labelled cloud in lidarflow's labelled layout (ROS 2 CDR or Foxglove protobuf).
pub fn encode_labels(frame: &Frame, ros2: bool, out: &mut Vec<u8>) {
    let fields = labelled_fields();
    let n = frame.layout.input_points;
    let labels = LabelSource::predictions(frame);
    out.clear();
    if ros2 {
        let writer = WireWriter::cdr(ros::pointcloud2_capacity(fields.len(), LABELLED_POINT_STEP, n));
        *out = ros::write_pointcloud2(
            writer,
            frame.stamp_ns,
            &frame.frame_id,
            &fields,
            LABELLED_POINT_STEP,
            n,
            frame.layout.kept.is_none(),
            |data| encode_labelled(frame, labels, data),
        );
    } else {
        let cloud = foxglove::pointcloud(
            frame.stamp_ns,
            &frame.frame_id,
            &fields,
            LABELLED_POINT_STEP,
            n,
            |data| encode_labelled(frame, labels, data),
        );
        cloud.encode(out).expect("a Vec grows as needed");
    }
}

/// Encode `boxes` of `frame` as `vision_msgs/msg/Detection3DArray` (ROS 2 CDR) or `foxglove.SceneUpdate`.
pub fn encode_boxes(frame: &Frame, boxes: &[Box3], classes: &ClassTable, ros2: bool) -> Vec<u8> {
    if ros2 {
        ros::write_detection3d_array_cdr(frame.stamp_ns, &frame.frame_id, boxes, classes)
    } else {
        foxglove::scene_update(frame.stamp_ns, &frame.frame_id, boxes, classes).encode_to_vec()
    }
}
