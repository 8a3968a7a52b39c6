//! `lidarflow convert waymo`: Waymo Open Dataset segments (TFRecord files of
//! `waymo.open_dataset.Frame`) to drive logs, with no TensorFlow: our own
//! record reader ([`tfrecord`]), the message subset we read ([`proto`]) and
//! the range-image geometry ([`range_image`]).
//!
//! A log holds, under `/waymo`: the merged cloud of the chosen LiDARs in the
//! vehicle frame (`/waymo/lidar/pointcloud`), the 3D boxes as truth, per-point
//! labels where the frame has them (the v1.4 segmentation labels of the top
//! LiDAR; the other points unlabelled), weak labels sampled from those, and
//! the vehicle's pose. Each point's `ring` says where it came from:
//! `row + 256 × (2 × (lidar − 1) + return − 1)`, lidar 1 TOP … 5 REAR, return 1 or 2;
//! its `elongation` is the pulse elongation as recorded.

pub mod proto;
pub mod range_image;
pub mod tfrecord;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::Isometry3;
use prost::Message;
use rayon::prelude::*;

use super::ConvertReport;
use crate::error::{Error, Result};
use crate::frame::{Box3, ClassTable, Ecosystem, Frame, GroundTruth, PointCloud, Pose};
use crate::io::drive_log::DriveLogWriter;
use crate::rng::Rng;
use crate::weak_labels::{sample_weak_labels, LabelCount};
use range_image::{float_image, int_image, isometry, LaserGeometry};

/// The LiDARs by `LaserName.Name`, as `--lidars` names them.
pub const LIDARS: [(&str, i32); 5] = [
    ("TOP", 1),
    ("FRONT", 2),
    ("SIDE_LEFT", 3),
    ("SIDE_RIGHT", 4),
    ("REAR", 5),
];

/// What a conversion takes.
#[derive(Debug, Clone)]
pub struct WaymoOptions {
    /// LiDARs to merge, by `LaserName.Name` (1 TOP … 5 REAR).
    pub lidars: Vec<i32>,
    /// Also the second return.
    pub second_return: bool,
    /// Weak labels per frame, from the per-point labels where the frame has them.
    pub labels: LabelCount,
    /// Seed of the weak-label sampling.
    pub seed: u64,
}

impl Default for WaymoOptions {
    fn default() -> Self {
        Self {
            lidars: LIDARS.iter().map(|l| l.1).collect(),
            second_return: true,
            labels: LabelCount::Count(20),
            seed: 0,
        }
    }
}

/// Parse `--lidars TOP,FRONT`.
pub fn parse_lidars(text: &str) -> Result<Vec<i32>> {
    text.split(',')
        .map(|name| {
            let name = name.trim().to_ascii_uppercase();
            LIDARS.iter().find(|(n, _)| *n == name).map(|l| l.1).ok_or_else(|| {
                let known: Vec<&str> = LIDARS.iter().map(|l| l.0).collect();
                Error::msg(format!("unknown LiDAR '{name}' (LiDARs: {})", known.join(", ")))
            })
        })
        .collect()
}

/// Our class for a box's `Label.Type` (vehicle, pedestrian, sign, cyclist).
pub fn box_class(waymo_type: i32, classes: &ClassTable) -> u16 {
    let name = match waymo_type {
        1 => "car",
        2 => "person",
        3 => "traffic-sign",
        4 => "bicyclist",
        _ => return 0,
    };
    classes.id(name).unwrap_or(0)
}

/// Our class for a point's `Segmentation.Type` (the 23 classes of v1.4; the
/// map is `data_schema/waymo_classes.json`).
pub fn point_class(waymo_class: i32, classes: &ClassTable) -> u16 {
    let name = match waymo_class {
        1 => "car",
        2 => "truck",
        3 | 4 => "other-vehicle", // bus, other vehicle
        5 => "motorcyclist",
        6 => "bicyclist",
        7 => "person",
        8 => "traffic-sign",
        9 | 10 => "pole", // traffic light (on its pole), pole
        12 => "bicycle",
        13 => "motorcycle",
        14 => "building",
        15 => "vegetation",
        16 => "trunk",
        17 | 22 => "sidewalk", // curb, sidewalk
        18 | 19 => "road",     // road, lane marker
        20 => "other-ground",
        21 => "terrain", // walkable: grass, dirt paths
        _ => return 0,   // undefined, construction cone
    };
    classes.id(name).unwrap_or(0)
}

/// A decoded `Frame`'s message, with the record it came from for errors.
pub fn decode_frame(data: &[u8], path: &Path, record: u64) -> Result<proto::Frame> {
    proto::Frame::decode(data).map_err(|e| {
        Error::Decode(format!(
            "{}: record {record}: not a waymo.open_dataset.Frame ({e})",
            path.display()
        ))
    })
}

/// One Waymo frame as a lidarflow frame: the chosen LiDARs' points merged, boxes, labels, pose.
pub fn to_frame(msg: &proto::Frame, seq: u64, options: &WaymoOptions, classes: &ClassTable) -> Result<Frame> {
    let stamp_ns = msg.timestamp_micros.unwrap_or(0).max(0) as u64 * 1000;
    let frame_pose = msg.pose.as_ref().map(|p| isometry(p, "frame pose")).transpose()?;
    let calibrations = msg.context.as_ref().map_or(&[][..], |c| &c.laser_calibrations[..]);
    let mut lasers: Vec<&proto::Laser> = msg
        .lasers
        .iter()
        .filter(|l| options.lidars.contains(&l.name.unwrap_or(0)))
        .collect();
    lasers.sort_by_key(|l| l.name);
    let mut images = Vec::new();
    let mut poses = Vec::new();
    for laser in lasers {
        let name = laser.name.unwrap_or(0);
        let calibration = calibrations
            .iter()
            .find(|c| c.name == laser.name)
            .ok_or_else(|| Error::Decode(format!("LiDAR {name} has no calibration in the frame's context")))?;
        // Upstream stores the top LiDAR's per-pixel pose with the first
        // return only and applies it to both; it is inflated once per LiDAR.
        let pose = [&laser.ri_return1, &laser.ri_return2]
            .into_iter()
            .find_map(|r| r.as_ref()?.range_image_pose_compressed.as_ref())
            .map(|bytes| {
                poses.push((name, bytes));
                poses.len() - 1
            });
        let returns = [(1u16, &laser.ri_return1), (2, &laser.ri_return2)];
        for (ret, image) in returns.into_iter().filter(|(r, _)| *r == 1 || options.second_return) {
            if let Some(image) = image.as_ref().filter(|i| i.range_image_compressed.is_some()) {
                images.push(Source {
                    lidar: name,
                    ret,
                    calibration,
                    image,
                    pose,
                });
            }
        }
    }
    // Every image and pose inflates on its own, then every image projects
    // on its own: the two cores share the top LiDAR's large images.
    let (poses, inflated) = rayon::join(
        || {
            poses
                .par_iter()
                .map(|(name, bytes)| float_image(bytes, 6, &format!("LiDAR {name} range image pose")))
                .collect::<Result<Vec<_>>>()
        },
        || images.par_iter().map(Source::inflate).collect::<Result<Vec<_>>>(),
    );
    let (poses, inflated) = (poses?, inflated?);
    let decoded: Vec<ImagePoints> = images
        .par_iter()
        .zip(inflated)
        .map(|(source, (range, labels))| {
            let pose = source.pose.map(|i| &poses[i]);
            source.points(range, labels, pose, frame_pose.as_ref())
        })
        .collect::<Result<_>>()?;
    let n: usize = decoded.iter().map(|d| d.points.len()).sum();
    let mut cloud = PointCloud::with_capacity(n);
    let mut ring = Vec::with_capacity(n);
    let mut elongation = Vec::with_capacity(n);
    let any_labels = decoded.iter().any(|d| d.labels.is_some());
    let (mut semantic, mut instance) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for d in &decoded {
        let source = 256 * (2 * (d.lidar as u16).saturating_sub(1) + d.ret - 1);
        for p in &d.points {
            cloud.push(p.position[0], p.position[1], p.position[2], p.intensity);
            ring.push(source + p.row);
            elongation.push(p.elongation);
            let (inst, class) = match &d.labels {
                Some(l) if !p.in_no_label_zone => (
                    l.at(p.row as usize, p.col as usize, 0),
                    l.at(p.row as usize, p.col as usize, 1),
                ),
                _ => (0, 0),
            };
            semantic.push(point_class(class, classes));
            instance.push(inst.max(0) as u32);
        }
    }
    cloud.ring = Some(ring);
    cloud.elongation = Some(elongation);
    let mut frame = Frame::new(seq, stamp_ns, "vehicle", cloud);
    frame.topic = "/waymo/lidar/pointcloud".into();
    frame.ecosystem = Ecosystem::Ros2;
    let boxes = msg
        .laser_labels
        .iter()
        .enumerate()
        .filter_map(|(i, label)| {
            let b = label.r#box.as_ref()?;
            let v = |x: Option<f64>| x.unwrap_or(0.0) as f32;
            Some(Box3 {
                center: [v(b.center_x), v(b.center_y), v(b.center_z)],
                size: [v(b.length), v(b.width), v(b.height)],
                yaw: v(b.heading),
                class: box_class(label.r#type.unwrap_or(0), classes),
                score: 1.0,
                instance: i as u32 + 1,
            })
        })
        .collect();
    let mut truth = GroundTruth {
        boxes,
        ..Default::default()
    };
    if any_labels {
        frame.weak_labels = sample_weak_labels(
            &semantic,
            options.labels.of(frame.len()),
            &mut Rng::new(options.seed, seq),
        );
        truth.semantic = Some(semantic);
        truth.instance = Some(instance);
    }
    frame.truth = Some(truth);
    frame.ego_pose = frame_pose.map(|p: Isometry3<f64>| Pose {
        translation: p.translation.vector.into(),
        rotation: p.rotation.coords.into(),
    });
    Ok(frame)
}

/// One return of one LiDAR, as the frame holds it.
struct Source<'a> {
    lidar: i32,
    ret: u16,
    calibration: &'a proto::LaserCalibration,
    image: &'a proto::RangeImage,
    /// Index of the LiDAR's per-pixel pose, where it has one.
    pose: Option<usize>,
}

/// One range image's points, and its labels where it has them.
struct ImagePoints {
    lidar: i32,
    ret: u16,
    points: Vec<range_image::PixelPoint>,
    labels: Option<range_image::Image<i32>>,
}

impl Source<'_> {
    fn what(&self) -> String {
        format!("LiDAR {} return {}", self.lidar, self.ret)
    }

    /// The return's range image and segmentation labels, inflated and checked against each other.
    fn inflate(&self) -> Result<(range_image::Image<f32>, Option<range_image::Image<i32>>)> {
        let what = self.what();
        let compressed = self.image.range_image_compressed.as_ref().expect("filtered on it");
        let range = float_image(compressed, 4, &format!("{what} range image"))?;
        let labels = self
            .image
            .segmentation_label_compressed
            .as_ref()
            .map(|b| int_image(b, 2, &format!("{what} segmentation labels")))
            .transpose()?;
        if let Some(l) = &labels {
            if (l.rows, l.cols) != (range.rows, range.cols) {
                return Err(Error::Decode(format!(
                    "{what}: segmentation labels are {}×{}, the range image {}×{}",
                    l.rows, l.cols, range.rows, range.cols
                )));
            }
        }
        Ok((range, labels))
    }

    /// The return's points, moved by the LiDAR's per-pixel `pose` where it has one.
    fn points(
        &self,
        range: range_image::Image<f32>,
        labels: Option<range_image::Image<i32>>,
        pose: Option<&range_image::Image<f32>>,
        frame_pose: Option<&Isometry3<f64>>,
    ) -> Result<ImagePoints> {
        let error = |e: Error| Error::Decode(format!("{}: {e}", self.what()));
        let geometry = LaserGeometry::new(self.calibration, range.rows).map_err(error)?;
        let points = range_image::points(&range, &geometry, pose, frame_pose).map_err(error)?;
        Ok(ImagePoints {
            lidar: self.lidar,
            ret: self.ret,
            points,
            labels,
        })
    }
}

/// The `.tfrecord` files of `input`: the file itself, or every one in the folder, by name.
pub fn segments_in(input: &Path) -> Result<Vec<PathBuf>> {
    if input.is_dir() {
        let files = crate::io::files_with_extension(input, "tfrecord")?;
        if files.is_empty() {
            return Err(Error::msg(format!("{}: no .tfrecord files", input.display())));
        }
        Ok(files)
    } else {
        Ok(vec![input.to_path_buf()])
    }
}

/// Convert one segment file to the drive log `out`; `progress` hears each
/// frame. Frames are decoded while the previous one is written (a thread
/// compresses the log), and the log is finished whatever happens, so what was
/// converted before an error is kept.
pub fn convert_segment(
    path: &Path,
    out: &Path,
    options: &WaymoOptions,
    mut progress: impl FnMut(),
) -> Result<ConvertReport> {
    let classes = Arc::new(ClassTable::default());
    let mut records = tfrecord::TfRecordReader::open(path)?;
    let mut writer = DriveLogWriter::create(out, "/waymo", classes.clone())?.with_cloud_topic("lidar/pointcloud");
    let mut report = ConvertReport::default();
    let (tx, rx) = crossbeam_channel::bounded::<Frame>(2);
    let (decoded, written) = std::thread::scope(|scope| {
        let writing = scope.spawn(move || -> Result<()> {
            let mut wrote = Ok(());
            for frame in &rx {
                wrote = writer.write(&frame);
                if wrote.is_err() {
                    break;
                }
            }
            drop(rx); // a failed write stops the decoding
            let finished = writer.finish();
            wrote.and(finished)
        });
        let decoding = (|| -> Result<()> {
            while let Some(data) = records.next_record()? {
                let index = records.index() - 1;
                let msg = decode_frame(&data, path, index)?;
                let frame = to_frame(&msg, report.frames as u64, options, &classes)
                    .map_err(|e| Error::Decode(format!("{}: record {index}: {e}", path.display())))?;
                report.with_boxes += usize::from(!frame.truth.as_ref().is_none_or(|t| t.boxes.is_empty()));
                report.with_labels += usize::from(frame.truth.as_ref().is_some_and(|t| t.semantic.is_some()));
                if tx.send(frame).is_err() {
                    break; // the writer failed; its error follows
                }
                report.frames += 1;
                progress();
            }
            Ok(())
        })();
        drop(tx);
        (decoding, writing.join().expect("the log writer does not panic"))
    });
    decoded?;
    written?;
    Ok(report)
}
