//! ROS messages: `sensor_msgs/PointCloud2` read from ROS 2 CDR and ROS 1,
//! written as ROS 2 CDR, and `vision_msgs/msg/Detection3DArray` written and
//! read as CDR.

use super::packed::{Packed, PackedField};
use super::scalar::Scalar;
use super::wire::{CdrReader, FramedMessage, Ros1Reader, WireRead, WireWriter};
use crate::error::{Error, Result};
use crate::frame::{Box3, ClassTable};

/// Schema name of ROS 2 point clouds.
pub const POINTCLOUD2_ROS2: &str = "sensor_msgs/msg/PointCloud2";
/// Schema name of ROS 1 point clouds.
pub const POINTCLOUD2_ROS1: &str = "sensor_msgs/PointCloud2";
/// Schema name of the ROS 2 boxes we write.
pub const DETECTION3D_ARRAY: &str = "vision_msgs/msg/Detection3DArray";

/// A parsed PointCloud2, its buffer borrowed from the message.
#[derive(Debug, Clone)]
pub struct PointCloud2<'a> {
    /// Header stamp, nanoseconds.
    pub stamp_ns: u64,
    /// Header frame id.
    pub frame_id: &'a str,
    /// The buffer and its layout.
    pub packed: Packed<'a>,
}

fn stamp_ns(sec: i64, nsec: u32) -> u64 {
    (sec.max(0) as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(nsec as u64)
}

fn parse_body<'a>(r: &mut impl WireRead<'a>, stamp_ns: u64) -> Result<PointCloud2<'a>> {
    let frame_id = r.string()?;
    let height = r.u32()? as usize;
    let width = r.u32()? as usize;
    // A PointField is at least 4 (name length) + 4 + 1 + 4 bytes.
    let n_fields = r.seq_len(13)?;
    let mut fields = Vec::with_capacity(n_fields);
    for _ in 0..n_fields {
        let name = r.string()?.to_string();
        let offset = r.u32()? as usize;
        let datatype = r.u8()?;
        let count = r.u32()? as usize;
        let scalar = Scalar::from_ros(datatype)
            .ok_or_else(|| Error::Decode(format!("field '{name}' has unknown PointField datatype {datatype}")))?;
        fields.push(PackedField {
            name,
            offset,
            scalar,
            count,
        });
    }
    let big_endian = r.u8()? != 0;
    let point_step = r.u32()? as usize;
    let row_step = r.u32()? as usize;
    let n = r.seq_len(1)?;
    let data = r.bytes(n)?;
    Ok(PointCloud2 {
        stamp_ns,
        frame_id,
        packed: Packed {
            fields,
            point_step,
            row_step,
            width,
            height,
            big_endian,
            data,
        },
    })
}

/// The stamp of the `std_msgs/Header` at the reader, ns (ROS 1 headers begin with a sequence number).
fn read_stamp<'a>(r: &mut impl WireRead<'a>, ros1: bool) -> Result<u64> {
    let sec = if ros1 {
        r.u32()?; // seq
        r.u32()? as i64
    } else {
        r.i32()? as i64
    };
    let nsec = r.u32()?;
    Ok(stamp_ns(sec, nsec))
}

/// The header stamp of a ROS 2 (CDR) message that begins with a
/// `std_msgs/Header` (PointCloud2, Detection3DArray), without reading the rest.
pub fn header_stamp_cdr(data: &[u8]) -> Result<u64> {
    read_stamp(&mut CdrReader::new(data)?, false)
}

/// [`header_stamp_cdr`] for a ROS 1 message.
pub fn header_stamp_ros1(data: &[u8]) -> Result<u64> {
    read_stamp(&mut Ros1Reader::new(data), true)
}

/// Parse a ROS 2 (CDR) PointCloud2.
pub fn parse_pointcloud2_cdr(data: &[u8]) -> Result<PointCloud2<'_>> {
    let mut r = CdrReader::new(data)?;
    let stamp = read_stamp(&mut r, false)?;
    parse_body(&mut r, stamp)
}

/// Parse a ROS 1 PointCloud2.
pub fn parse_pointcloud2_ros1(data: &[u8]) -> Result<PointCloud2<'_>> {
    let mut r = Ros1Reader::new(data);
    let stamp = read_stamp(&mut r, true)?;
    parse_body(&mut r, stamp)
}

fn header(w: &mut WireWriter, stamp_ns: u64, frame_id: &str) {
    if w.is_ros1() {
        w.u32(0); // seq
    }
    w.i32((stamp_ns / 1_000_000_000) as i32);
    w.u32((stamp_ns % 1_000_000_000) as u32);
    w.string(frame_id);
}

/// Write a one-row PointCloud2 in the writer's serialisation; `fill` writes the
/// `count × point_step` data bytes.
#[allow(clippy::too_many_arguments)]
pub fn write_pointcloud2(
    w: WireWriter,
    stamp_ns: u64,
    frame_id: &str,
    fields: &[PackedField],
    point_step: usize,
    count: usize,
    dense: bool,
    fill: impl FnOnce(&mut [u8]),
) -> Vec<u8> {
    pointcloud2_framed(w, stamp_ns, frame_id, fields, point_step, count, dense).to_vec(fill)
}

/// A one-row PointCloud2 laid out around its `count × point_step` data bytes,
/// to be written in place by [`FramedMessage::write`].
pub fn pointcloud2_framed(
    mut w: WireWriter,
    stamp_ns: u64,
    frame_id: &str,
    fields: &[PackedField],
    point_step: usize,
    count: usize,
    dense: bool,
) -> FramedMessage {
    header(&mut w, stamp_ns, frame_id);
    w.u32(1);
    w.u32(count as u32);
    w.u32(fields.len() as u32);
    for f in fields {
        w.string(&f.name);
        w.u32(f.offset as u32);
        w.u8(f.scalar.to_ros());
        w.u32(f.count as u32);
    }
    w.bool(false);
    w.u32(point_step as u32);
    w.u32((count * point_step) as u32); // row_step: one row
    w.u32((count * point_step) as u32); // the data's sequence length
    FramedMessage {
        head: w.finish(),
        body: count * point_step,
        // `is_dense`: a bool needs no alignment, so it follows the data as is in either serialisation.
        tail: vec![dense as u8],
    }
}

/// Room a PointCloud2 of `count` points needs.
pub fn pointcloud2_capacity(fields: usize, point_step: usize, count: usize) -> usize {
    count * point_step + 64 * fields + 64
}

/// Rotation about +z as a quaternion (x, y, z, w).
pub fn yaw_quaternion(yaw: f32) -> [f64; 4] {
    let h = yaw as f64 / 2.0;
    [0.0, 0.0, h.sin(), h.cos()]
}

/// Write boxes as a ROS 2 `vision_msgs/msg/Detection3DArray`: class name as
/// `class_id`, the score, and the instance id as the detection `id`.
pub fn write_detection3d_array_cdr(stamp_ns: u64, frame_id: &str, boxes: &[Box3], classes: &ClassTable) -> Vec<u8> {
    let mut w = WireWriter::cdr(64 + boxes.len() * 512);
    header(&mut w, stamp_ns, frame_id);
    w.u32(boxes.len() as u32);
    for b in boxes {
        header(&mut w, stamp_ns, frame_id);
        w.u32(1); // one hypothesis
        w.string(classes.get(b.class).map_or("unlabelled", |c| c.name.as_str()));
        w.f64(b.score as f64);
        // PoseWithCovariance: the box pose, zero covariance.
        for v in b.center {
            w.f64(v as f64);
        }
        for v in yaw_quaternion(b.yaw) {
            w.f64(v);
        }
        for _ in 0..36 {
            w.f64(0.0);
        }
        // BoundingBox3D: centre pose and full size.
        for v in b.center {
            w.f64(v as f64);
        }
        for v in yaw_quaternion(b.yaw) {
            w.f64(v);
        }
        for v in b.size {
            w.f64(v as f64);
        }
        w.string(&b.instance.to_string());
    }
    w.finish()
}

/// Read a ROS 2 `vision_msgs/msg/Detection3DArray` as written by
/// [`write_detection3d_array_cdr`]: the first hypothesis gives the class (by
/// name; unknown names are class 0) and score, the bounding box the pose and
/// size (yaw from the quaternion), the detection id the instance (0 when not a number).
pub fn parse_detection3d_array_cdr(data: &[u8], classes: &ClassTable) -> Result<(u64, Vec<Box3>)> {
    let mut r = CdrReader::new(data)?;
    let read_header = |r: &mut CdrReader<'_>| -> Result<u64> {
        let stamp = read_stamp(r, false)?;
        r.string()?; // frame id
        Ok(stamp)
    };
    let stamp = read_header(&mut r)?;
    // A detection is at least its header, one hypothesis and two poses: 400 bytes.
    let n = r.seq_len(400)?;
    let mut boxes = Vec::with_capacity(n);
    for _ in 0..n {
        read_header(&mut r)?;
        let hypotheses = r.seq_len(12)?;
        let (mut class, mut score) = (0u16, 0.0f32);
        for h in 0..hypotheses {
            let name = r.string()?;
            let s = r.f64()?;
            for _ in 0..7 + 36 {
                r.f64()?; // the hypothesis pose and covariance
            }
            if h == 0 {
                class = classes.id(name).unwrap_or(0);
                score = s as f32;
            }
        }
        let mut v = [0f64; 10];
        for x in &mut v {
            *x = r.f64()?;
        }
        let [cx, cy, cz, qx, qy, qz, qw, l, w, h] = v;
        let yaw = (2.0 * (qw * qz + qx * qy)).atan2(1.0 - 2.0 * (qy * qy + qz * qz));
        let instance = r.string()?.parse().unwrap_or(0);
        boxes.push(Box3 {
            center: [cx as f32, cy as f32, cz as f32],
            size: [l as f32, w as f32, h as f32],
            yaw: yaw as f32,
            class,
            score,
            instance,
        });
    }
    Ok((stamp, boxes))
}

/// The `ros2msg` schema text of `sensor_msgs/msg/PointCloud2`, dependencies appended as rosbag2 does.
pub const POINTCLOUD2_MSG: &str = include_str!("../../data_schema/ros2/sensor_msgs/msg/PointCloud2.msg");
/// The `ros2msg` schema text of `vision_msgs/msg/Detection3DArray`.
pub const DETECTION3D_ARRAY_MSG: &str = include_str!("../../data_schema/ros2/vision_msgs/msg/Detection3DArray.msg");
