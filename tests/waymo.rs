//! `lidarflow convert waymo`: the real (stripped) validation record against
//! the Python `protobuf` package's reading of it, simulated drives through
//! range images, zlib and TFRecord and back, and damaged input.

mod common;

use std::io::Write;
use std::path::Path;

use lidarflow::convert::waymo::proto::{
    Context, Frame as WaymoFrame, Label, LabelBox, Laser, LaserCalibration, MatrixFloat, MatrixInt32, MatrixShape,
    RangeImage, Transform,
};
use lidarflow::convert::waymo::tfrecord::{write_record, TfRecordReader};
use lidarflow::convert::waymo::{convert_segment, decode_frame, WaymoOptions};
use lidarflow::io::mcap_reader::{McapReader, ReadOptions};
use lidarflow::sim::{SimConfig, Simulator};
use lidarflow::{ClassTable, Frame};
use proptest::prelude::*;
use prost::Message;

fn read_back(path: &Path) -> Vec<Frame> {
    let mut source = McapReader::open(path, ReadOptions::default()).unwrap();
    std::iter::from_fn(|| source.next_frame().unwrap()).collect()
}

/// What `tests/python/SCRIPT FILE` prints, as JSON.
fn python_json(script: &str, file: &Path) -> serde_json::Value {
    let out = std::process::Command::new("python3")
        .arg(common::root().join("tests/python").join(script))
        .arg(file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{script}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn bits(values: &[f64]) -> Vec<u64> {
    values.iter().map(|v| v.to_bits()).collect()
}

#[test]
fn the_real_validation_record_decodes_as_the_protobuf_package_reads_it() {
    let Some(path) = common::shared_data("waymo/val.tfrecord") else {
        return;
    };
    if !common::python_imports("grpc_tools, google.protobuf", "grpcio-tools") {
        return;
    }
    let want = python_json("read_waymo.py", &path);
    let want = want["records"].as_array().unwrap();
    let mut records = TfRecordReader::open(&path).unwrap();
    let mut n = 0;
    while let Some(data) = records.next_record().unwrap() {
        let got = decode_frame(&data, &path, n).unwrap();
        let w = &want[n as usize];
        let u64s =
            |v: &serde_json::Value| -> Vec<u64> { v.as_array().unwrap().iter().map(|x| x.as_u64().unwrap()).collect() };
        let context = got.context.as_ref().unwrap();
        assert_eq!(context.name.as_deref(), w["name"].as_str());
        assert_eq!(got.timestamp_micros, w["timestamp_micros"].as_i64());
        assert_eq!(bits(&got.pose.as_ref().unwrap().transform), u64s(&w["pose"]));
        let calibrations = w["calibrations"].as_array().unwrap();
        assert_eq!(context.laser_calibrations.len(), calibrations.len());
        for (c, wc) in context.laser_calibrations.iter().zip(calibrations) {
            assert_eq!(c.name, wc["name"].as_i64().map(|v| v as i32));
            assert_eq!(bits(&c.beam_inclinations), u64s(&wc["beam_inclinations"]));
            assert_eq!(c.beam_inclination_min.map(f64::to_bits), wc["min"].as_u64());
            assert_eq!(c.beam_inclination_max.map(f64::to_bits), wc["max"].as_u64());
            assert_eq!(bits(&c.extrinsic.as_ref().unwrap().transform), u64s(&wc["extrinsic"]));
        }
        let labels = w["labels"].as_array().unwrap();
        assert_eq!(got.laser_labels.len(), labels.len());
        for (l, wl) in got.laser_labels.iter().zip(labels) {
            let b = l.r#box.as_ref().unwrap();
            let v = [
                b.center_x, b.center_y, b.center_z, b.length, b.width, b.height, b.heading,
            ]
            .map(Option::unwrap);
            assert_eq!(bits(&v), u64s(&wl["box"]));
            assert_eq!(l.r#type, wl["type"].as_i64().map(|t| t as i32));
            assert_eq!(l.id.as_deref(), wl["id"].as_str());
            assert_eq!(l.num_lidar_points_in_box, wl["points"].as_i64().map(|t| t as i32));
        }
        assert_eq!(
            got.lasers.len() as u64,
            w["lasers"].as_u64().unwrap(),
            "the stripped record has no range images"
        );
        n += 1;
    }
    assert_eq!(n as usize, want.len());
    // Converted: one frame, its 18 boxes as truth with our classes, the pose as the ego pose.
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("val.mcap");
    let report = convert_segment(&path, &log, &WaymoOptions::default(), || {}).unwrap();
    assert_eq!((report.frames, report.with_boxes, report.with_labels), (1, 1, 0));
}

/// Our classes back to Waymo's, for the classes with one Waymo class each.
fn waymo_class(ours: u16, classes: &ClassTable) -> i32 {
    let name = classes.get(ours).map_or("", |c| c.name.as_str());
    match name {
        "car" => 1,
        "truck" => 2,
        "person" => 7,
        "bicyclist" => 6,
        "traffic-sign" => 8,
        "building" => 14,
        "vegetation" => 15,
        "trunk" => 16,
        "road" => 18,
        "terrain" => 21,
        "sidewalk" => 22,
        _ => 0,
    }
}

fn zlib(bytes: &[u8]) -> Vec<u8> {
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
    z.write_all(bytes).unwrap();
    z.finish().unwrap()
}

fn identity() -> Transform {
    Transform {
        transform: vec![
            1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
        ],
    }
}

/// A simulated frame as a Waymo top LiDAR: the simulator's beam `b` is row `b`
/// and its column `k` (azimuth 2πk/W) Waymo's column W/2 − k − 1 (azimuth
/// 2πk/W + π/W: half a column off, the image's quantisation); range, intensity
/// and the truth classes per pixel. Returns the message and, per kept pixel in
/// row-major order, the simulator's point index.
fn as_waymo(
    frame: &Frame,
    beams: usize,
    cols: usize,
    elevations: &[f64],
    classes: &ClassTable,
) -> (WaymoFrame, Vec<usize>) {
    let p = &frame.points;
    let ring = p.ring.as_ref().unwrap();
    let semantic = frame.truth.as_ref().unwrap().semantic.as_ref().unwrap();
    let mut range = vec![0f32; beams * cols * 4];
    let mut labels = vec![0i32; beams * cols * 2];
    let mut point_of_pixel = vec![usize::MAX; beams * cols];
    for i in 0..p.len() {
        let [x, y, z] = p.position(i);
        let k = ((y.atan2(x) / std::f32::consts::TAU * cols as f32).round() as isize).rem_euclid(cols as isize);
        let col = (cols as isize / 2 - k - 1).rem_euclid(cols as isize) as usize;
        let pixel = ring[i] as usize * cols + col;
        point_of_pixel[pixel] = i;
        range[pixel * 4] = (x * x + y * y + z * z).sqrt();
        range[pixel * 4 + 1] = p.intensity[i];
        labels[pixel * 2] = frame.truth.as_ref().unwrap().instance.as_ref().unwrap()[i] as i32;
        labels[pixel * 2 + 1] = waymo_class(semantic[i], classes);
    }
    let shape = Some(MatrixShape {
        dims: vec![beams as i32, cols as i32, 4],
    });
    let image = RangeImage {
        range_image_compressed: Some(zlib(&MatrixFloat { data: range, shape }.encode_to_vec())),
        range_image_pose_compressed: None,
        segmentation_label_compressed: Some(zlib(
            &MatrixInt32 {
                data: labels,
                shape: Some(MatrixShape {
                    dims: vec![beams as i32, cols as i32, 2],
                }),
            }
            .encode_to_vec(),
        )),
    };
    let boxes = frame.truth.as_ref().unwrap().boxes.iter().map(|b| Label {
        r#box: Some(LabelBox {
            center_x: Some(b.center[0] as f64),
            center_y: Some(b.center[1] as f64),
            center_z: Some(b.center[2] as f64),
            width: Some(b.size[1] as f64),
            length: Some(b.size[0] as f64),
            height: Some(b.size[2] as f64),
            heading: Some(b.yaw as f64),
        }),
        r#type: Some(1),
        id: Some(format!("box-{}", b.instance)),
        num_lidar_points_in_box: Some(10),
    });
    let msg = WaymoFrame {
        context: Some(Context {
            name: Some("sim".into()),
            laser_calibrations: vec![LaserCalibration {
                name: Some(1),
                beam_inclinations: elevations.iter().rev().copied().collect(),
                beam_inclination_min: None,
                beam_inclination_max: None,
                extrinsic: Some(identity()),
            }],
        }),
        timestamp_micros: Some(1_700_000_000_000_000 + frame.seq as i64 * 100_000),
        pose: Some(identity()),
        lasers: vec![Laser {
            name: Some(1),
            ri_return1: Some(image),
            ri_return2: None,
        }],
        laser_labels: boxes.collect(),
    };
    let kept = point_of_pixel.into_iter().filter(|&i| i != usize::MAX).collect();
    (msg, kept)
}

#[test]
fn a_simulated_drive_survives_range_images_zlib_and_a_tfrecord() {
    let classes = ClassTable::default();
    let config = SimConfig {
        frames: 2,
        ..Default::default()
    };
    let s = config.sensor;
    let sim = Simulator::new(config, &std::sync::Arc::new(classes.clone()));
    let elevations: Vec<f64> = (0..s.beams)
        .map(|b| ((s.top_deg + (s.bottom_deg - s.top_deg) * b as f32 / (s.beams - 1) as f32).to_radians()) as f64)
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let segment = dir.path().join("segment.tfrecord");
    let mut bytes = Vec::new();
    let mut frames = Vec::new();
    for k in 0..2 {
        let frame = sim.frame(k);
        let (msg, kept) = as_waymo(&frame, s.beams, s.columns, &elevations, &classes);
        write_record(&mut bytes, &msg.encode_to_vec());
        frames.push((frame, kept));
    }
    std::fs::write(&segment, &bytes).unwrap();
    let log = dir.path().join("segment.mcap");
    let options = WaymoOptions {
        lidars: vec![1],
        ..Default::default()
    };
    let report = convert_segment(&segment, &log, &options, || {}).unwrap();
    assert_eq!((report.frames, report.with_boxes, report.with_labels), (2, 2, 2));
    let back = read_back(&log);
    assert_eq!(back.len(), 2);
    let half_column = std::f64::consts::PI / s.columns as f64;
    for ((original, kept), got) in frames.iter().zip(&back) {
        assert_eq!(got.topic, "/waymo/lidar/pointcloud");
        assert_eq!(got.stamp_ns, 1_700_000_000_000_000_000 + original.seq * 100_000_000);
        assert_eq!(got.len(), kept.len(), "one point per pixel with a return");
        let ring = got.points.ring.as_ref().unwrap();
        let semantic = got.truth.as_ref().unwrap().semantic.as_ref().unwrap();
        let truth = original.truth.as_ref().unwrap().semantic.as_ref().unwrap();
        for (j, &i) in kept.iter().enumerate() {
            let a = original.points.position(i);
            let b = got.points.position(j);
            let r = (a[0] as f64).hypot(a[1] as f64).hypot(a[2] as f64);
            let d = ((a[0] - b[0]) as f64)
                .hypot((a[1] - b[1]) as f64)
                .hypot((a[2] - b[2]) as f64);
            assert!(
                d <= r * half_column + 1e-3,
                "point {i}: {a:?} came back {b:?} ({d} m off at {r} m)"
            );
            assert_eq!(
                ring[j],
                original.points.ring.as_ref().unwrap()[i],
                "row = beam, top LiDAR first return"
            );
            assert_eq!(got.points.intensity[j], original.points.intensity[i]);
            let expected = if waymo_class(truth[i], &classes) == 0 {
                0
            } else {
                truth[i]
            };
            assert_eq!(semantic[j], expected, "point {i}");
        }
        let (ob, gb) = (
            &original.truth.as_ref().unwrap().boxes,
            &got.truth.as_ref().unwrap().boxes,
        );
        assert_eq!(ob.len(), gb.len());
        for (o, g) in ob.iter().zip(gb) {
            assert_eq!((o.center, o.size, o.yaw), (g.center, g.size, g.yaw));
            assert_eq!(classes.get(g.class).unwrap().name, "car");
        }
        assert_eq!(got.weak_labels.len(), 20);
    }
}

/// A one-frame segment with a 2×3 top LiDAR image (as the range-image unit test), written to `dir`.
fn tiny_segment(dir: &Path, change: impl FnOnce(&mut WaymoFrame, &mut Vec<u8>)) -> std::path::PathBuf {
    let range = MatrixFloat {
        data: vec![
            10.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0, 0.2, 0.0, 0.0, 1.0, 0.1, 0.0, 0.0, 8.0, 0.7, 0.0, 0.0, 3.0,
            0.3, 0.0, 0.0,
        ],
        shape: Some(MatrixShape { dims: vec![2, 3, 4] }),
    };
    let mut msg = WaymoFrame {
        context: Some(Context {
            name: Some("tiny".into()),
            laser_calibrations: vec![LaserCalibration {
                name: Some(1),
                beam_inclinations: vec![-0.1, 0.2],
                beam_inclination_min: None,
                beam_inclination_max: None,
                extrinsic: Some(identity()),
            }],
        }),
        timestamp_micros: Some(1),
        pose: Some(identity()),
        lasers: vec![Laser {
            name: Some(1),
            ri_return1: Some(RangeImage {
                range_image_compressed: Some(zlib(&range.encode_to_vec())),
                range_image_pose_compressed: None,
                segmentation_label_compressed: None,
            }),
            ri_return2: None,
        }],
        laser_labels: Vec::new(),
    };
    let mut bytes = Vec::new();
    write_record(&mut bytes, &msg.clone().encode_to_vec());
    change(&mut msg, &mut bytes);
    let path = dir.join("tiny.tfrecord");
    std::fs::write(&path, &bytes).unwrap();
    path
}

/// A change to the tiny segment: to its message and to the file's bytes.
type Damage = dyn Fn(&mut WaymoFrame, &mut Vec<u8>);

fn error_of(path: &Path) -> String {
    let out = path.with_extension("mcap");
    convert_segment(path, &out, &WaymoOptions::default(), || {})
        .unwrap_err()
        .to_string()
}

#[test]
fn damaged_segments_are_errors_naming_file_and_record() {
    let dir = tempfile::tempdir().unwrap();
    let good = tiny_segment(dir.path(), |_, _| {});
    let out = dir.path().join("good.mcap");
    assert_eq!(
        convert_segment(&good, &out, &WaymoOptions::default(), || {})
            .unwrap()
            .frames,
        1
    );
    assert_eq!(read_back(&out)[0].len(), 5, "five pixels with a range");
    fn second(bytes: &mut Vec<u8>, msg: &WaymoFrame) {
        write_record(bytes, &msg.encode_to_vec());
    }
    // A second record whose length CRC, data CRC, zlib stream or shape is wrong.
    let cases: Vec<(&str, Box<Damage>)> = vec![
        (
            "the CRC of its length",
            Box::new(|m, b| {
                let at = b.len();
                second(b, m);
                b[at] ^= 0x40;
            }),
        ),
        (
            "the CRC of its data",
            Box::new(|m, b| {
                let at = b.len();
                second(b, m);
                b[at + 14] ^= 1;
            }),
        ),
        (
            "truncated",
            Box::new(|m, b| {
                second(b, m);
                b.truncate(b.len() - 3);
            }),
        ),
        (
            "not a zlib stream",
            Box::new(|m, b| {
                m.lasers[0].ri_return1.as_mut().unwrap().range_image_compressed = Some(b"garbage".to_vec());
                second(b, m);
            }),
        ),
        (
            "holds 24 values, the data 23",
            Box::new(|m, b| {
                let bad = MatrixFloat {
                    data: vec![1.0; 23],
                    shape: Some(MatrixShape { dims: vec![2, 3, 4] }),
                };
                m.lasers[0].ri_return1.as_mut().unwrap().range_image_compressed = Some(zlib(&bad.encode_to_vec()));
                second(b, m);
            }),
        ),
        (
            "3 beam inclinations for a 2-row range image",
            Box::new(|m, b| {
                m.context.as_mut().unwrap().laser_calibrations[0]
                    .beam_inclinations
                    .push(0.3);
                second(b, m);
            }),
        ),
    ];
    for (what, change) in cases {
        let path = tiny_segment(dir.path(), |m, b| change(m, b));
        let e = error_of(&path);
        assert!(
            e.contains("tiny.tfrecord") && e.contains("record 1") && e.contains(what),
            "{what}: {e}"
        );
        // What came before the damage is kept: the first frame is in the finished log.
        assert_eq!(read_back(&path.with_extension("mcap")).len(), 1, "{what}");
    }
}

#[test]
fn the_second_return_is_moved_by_the_pose_that_comes_with_the_first() {
    // The Open Dataset stores the top LiDAR's per-pixel pose with the first return only; upstream
    // applies it to both. Here every pixel was fired with the vehicle 3 m along the world's y, and
    // the frame's pose is the origin: both returns' points move 3 m along y.
    let dir = tempfile::tempdir().unwrap();
    let plain = tiny_segment(dir.path(), |_, _| {});
    let plain_log = dir.path().join("plain.mcap");
    convert_segment(&plain, &plain_log, &WaymoOptions::default(), || {}).unwrap();
    let still = read_back(&plain_log).remove(0);
    let moved_segment = tiny_segment(dir.path(), |m, b| {
        b.clear();
        let pose = MatrixFloat {
            data: [0.0, 0.0, 0.0, 0.0, 3.0, 0.0].repeat(6),
            shape: Some(MatrixShape { dims: vec![2, 3, 6] }),
        };
        let laser = &mut m.lasers[0];
        let mut second = laser.ri_return1.clone().unwrap();
        laser.ri_return1.as_mut().unwrap().range_image_pose_compressed = Some(zlib(&pose.encode_to_vec()));
        second.range_image_pose_compressed = None;
        laser.ri_return2 = Some(second);
        write_record(b, &m.encode_to_vec());
    });
    let moved_log = dir.path().join("moved.mcap");
    convert_segment(&moved_segment, &moved_log, &WaymoOptions::default(), || {}).unwrap();
    let moved = read_back(&moved_log).remove(0);
    assert_eq!(
        (still.len(), moved.len()),
        (5, 10),
        "return 2 repeats return 1's five pixels"
    );
    let ring = moved.points.ring.as_ref().unwrap();
    for (j, &r) in ring.iter().enumerate() {
        let i = j % 5;
        assert_eq!(r, still.points.ring.as_ref().unwrap()[i] + if j < 5 { 0 } else { 256 });
        let (a, b) = (still.points.position(i), moved.points.position(j));
        assert!(
            (b[0] - a[0]).abs() < 1e-5 && (b[1] - a[1] - 3.0).abs() < 1e-5 && (b[2] - a[2]).abs() < 1e-5,
            "point {j}: {a:?} moved to {b:?}"
        );
    }
}

/// A rigid transform as Waymo's 4×4 row-major `Transform`: rotation
/// Rz(yaw)·Ry(pitch)·Rx(roll), then translation.
fn waymo_transform(roll: f64, pitch: f64, yaw: f64, t: [f64; 3]) -> Transform {
    let r = nalgebra::Rotation3::from_euler_angles(roll, pitch, yaw);
    let m = r.matrix();
    Transform {
        transform: vec![
            m[(0, 0)],
            m[(0, 1)],
            m[(0, 2)],
            t[0],
            m[(1, 0)],
            m[(1, 1)],
            m[(1, 2)],
            t[1],
            m[(2, 0)],
            m[(2, 1)],
            m[(2, 2)],
            t[2],
            0.0,
            0.0,
            0.0,
            1.0,
        ],
    }
}

fn zlib_matrix(data: Vec<f32>, dims: [i32; 3]) -> Vec<u8> {
    zlib(
        &MatrixFloat {
            data,
            shape: Some(MatrixShape { dims: dims.to_vec() }),
        }
        .encode_to_vec(),
    )
}

/// A range image of `rows × cols` where about `valid` of the pixels have a return.
fn random_image(rows: usize, cols: usize, valid: f32, rng: &mut lidarflow::rng::Rng) -> Vec<f32> {
    let mut data = vec![0f32; rows * cols * 4];
    for px in data.chunks_exact_mut(4) {
        if rng.unit() < valid {
            px[0] = 1.0 + 60.0 * rng.unit();
            px[1] = rng.unit();
            px[2] = 0.2 * rng.unit();
        }
    }
    data
}

/// Frames shaped like the Open Dataset's: a top LiDAR with listed (uneven)
/// inclinations, a tilted extrinsic, both returns and a per-pixel pose that
/// changes column by column (one pixel with a pose of its own), under a
/// frame pose far from the world's origin; a side LiDAR with uniform
/// inclinations, turned 90°.
fn sensor_like_frame(k: u64, rng: &mut lidarflow::rng::Rng) -> WaymoFrame {
    let (rows, cols) = (8usize, 40usize);
    let mut pose = vec![0f32; rows * cols * 6];
    for (p, px) in pose.chunks_exact_mut(6).enumerate() {
        let col = (p % cols) as f32;
        px.copy_from_slice(&[0.01, -0.02, 0.5 + 0.01 * col, 1200.0 + 0.05 * col, -340.0, 3.0]);
    }
    pose[(5 * cols + 7) * 6 + 4] += 0.75;
    let top_image = |valid, pose: Option<Vec<f32>>, rng: &mut lidarflow::rng::Rng| RangeImage {
        range_image_compressed: Some(zlib_matrix(random_image(rows, cols, valid, rng), [8, 40, 4])),
        range_image_pose_compressed: pose.map(|p| zlib_matrix(p, [8, 40, 6])),
        segmentation_label_compressed: None,
    };
    let top = Laser {
        name: Some(1),
        ri_return1: Some(top_image(0.9, Some(pose), rng)),
        ri_return2: Some(top_image(0.2, None, rng)),
    };
    let side = Laser {
        name: Some(3),
        ri_return1: Some(RangeImage {
            range_image_compressed: Some(zlib_matrix(random_image(6, 20, 0.5, rng), [6, 20, 4])),
            range_image_pose_compressed: None,
            segmentation_label_compressed: None,
        }),
        ri_return2: None,
    };
    WaymoFrame {
        context: Some(Context {
            name: Some("sensor-like".into()),
            laser_calibrations: vec![
                LaserCalibration {
                    name: Some(3),
                    beam_inclinations: Vec::new(),
                    beam_inclination_min: Some(-1.2),
                    beam_inclination_max: Some(0.3),
                    extrinsic: Some(waymo_transform(0.0, 0.0, std::f64::consts::FRAC_PI_2, [0.9, 1.0, 0.9])),
                },
                LaserCalibration {
                    name: Some(1),
                    beam_inclinations: vec![-0.31, -0.22, -0.16, -0.1, -0.05, -0.01, 0.02, 0.04],
                    beam_inclination_min: None,
                    beam_inclination_max: None,
                    extrinsic: Some(waymo_transform(0.004, -0.012, 0.3, [1.43, 0.02, 2.18])),
                },
            ],
        }),
        timestamp_micros: Some(1_600_000_000_000_000 + k as i64 * 100_000),
        pose: Some(waymo_transform(0.01, -0.02, 0.6, [1201.0, -340.0, 3.0])),
        lasers: vec![side, top],
        laser_labels: Vec::new(),
    }
}

#[test]
fn points_match_an_independent_numpy_conversion_of_the_same_records() {
    if !common::python_imports("grpc_tools, google.protobuf, numpy", "grpcio-tools and numpy") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let segment = dir.path().join("sensor-like.tfrecord");
    let mut rng = lidarflow::rng::Rng::new(11, 0);
    let mut bytes = Vec::new();
    for k in 0..3 {
        write_record(&mut bytes, &sensor_like_frame(k, &mut rng).encode_to_vec());
    }
    std::fs::write(&segment, &bytes).unwrap();
    let log = dir.path().join("sensor-like.mcap");
    assert_eq!(
        convert_segment(&segment, &log, &WaymoOptions::default(), || {})
            .unwrap()
            .frames,
        3
    );
    let ours = read_back(&log);
    let theirs = python_json("waymo_points.py", &segment);
    let theirs = theirs["frames"].as_array().unwrap();
    assert_eq!(ours.len(), theirs.len());
    for (k, (got, want)) in ours.iter().zip(theirs).enumerate() {
        let points = want["points"].as_array().unwrap();
        let ring = want["ring"].as_array().unwrap();
        assert_eq!(got.len(), points.len(), "frame {k}: one point per pixel with a range");
        let got_ring = got.points.ring.as_ref().unwrap();
        let mut worst = 0f64;
        for (j, (p, r)) in points.iter().zip(ring).enumerate() {
            let p: Vec<f64> = p.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            assert_eq!(
                got_ring[j] as u64,
                r.as_u64().unwrap(),
                "frame {k} point {j}: LiDAR, return and row"
            );
            let q = got.points.position(j);
            let d = (0..3).map(|c| (q[c] as f64 - p[c]).abs()).fold(0.0, f64::max);
            worst = worst.max(d);
            // float32 of a point within ~70 m of the vehicle: a few micrometres.
            assert!(
                d < 2e-5 * (1.0 + p[..3].iter().map(|v| v.abs()).fold(0.0, f64::max)),
                "frame {k} point {j}: ours {q:?}, numpy {p:?}"
            );
            // (as f32: JSON's decimal of the float64 may come back an ulp off in float64.)
            assert_eq!(got.points.intensity[j], p[3] as f32, "frame {k} point {j}: intensity");
            assert_eq!(
                got.points.elongation.as_ref().unwrap()[j],
                p[4] as f32,
                "frame {k} point {j}: elongation"
            );
        }
        eprintln!(
            "frame {k}: {} points, largest difference from numpy {worst:.2e} m",
            points.len()
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn any_bytes_are_records_or_an_error_never_a_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
        let mut r = TfRecordReader::new(&bytes[..], Path::new("fuzz.tfrecord"), bytes.len() as u64);
        while let Ok(Some(_)) = r.next_record() {}
    }

    #[test]
    fn a_flipped_byte_in_a_frame_decodes_or_errs_never_panics(at in 0usize..4096, bit in 0u8..8) {
        let dir = tempfile::tempdir().unwrap();
        let path = tiny_segment(dir.path(), |_, _| {});
        let mut bytes = std::fs::read(&path).unwrap();
        // Past the 12-byte header, inside the message (the CRC would catch it otherwise: recompute it).
        let data_len = bytes.len() - 16;
        let i = 12 + at % data_len;
        bytes[i] ^= 1 << bit;
        let data = bytes[12..12 + data_len].to_vec();
        if let Ok(msg) = decode_frame(&data, &path, 0) {
            let _ = lidarflow::convert::waymo::to_frame(&msg, 0, &WaymoOptions::default(), &ClassTable::default());
        }
    }
}

#[test]
fn the_class_map_in_data_schema_is_the_one_the_converter_uses() {
    let classes = ClassTable::default();
    let text = std::fs::read_to_string(common::root().join("data_schema/waymo_classes.json")).unwrap();
    let map: serde_json::Value = serde_json::from_str(&text).unwrap();
    let name_of = |id: u16| classes.get(id).unwrap().name.clone();
    for (table, class_of) in [
        (
            "segmentation_types",
            lidarflow::convert::waymo::point_class as fn(i32, &ClassTable) -> u16,
        ),
        ("box_types", lidarflow::convert::waymo::box_class),
    ] {
        let entries = map[table].as_object().unwrap();
        for (key, ours) in entries {
            let waymo: i32 = key.split(' ').next().unwrap().parse().unwrap();
            assert_eq!(
                name_of(class_of(waymo, &classes)),
                ours.as_str().unwrap(),
                "{table} {key}"
            );
        }
    }
    assert_eq!(map["segmentation_types"].as_object().unwrap().len(), 23);
}
