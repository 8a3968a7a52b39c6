//! Writing MCAP: our output read back by the ecosystem's Python readers and by
//! our own source, and finished even when the pipeline fails.

mod common;

use std::path::Path;
use std::sync::Arc;

use common::{check_with_python, fixture, python_ready, root};
use lidarflow::frame::{Annotations, Box3, ClassTable, InputLayout};
use lidarflow::io::mcap_reader::{read_summary, McapReader, ReadOptions};
use lidarflow::io::output_log::{OutputEncoding, OutputLog, OutputLogOptions};
use lidarflow::ops::McapSource;
use lidarflow::pipeline::{BuildContext, PipelineFile};
use lidarflow::{Error, Frame, Operator, PointCloud, Result};

fn replay(input: &Path, output: &Path, sets: &[&str]) -> lidarflow::RunReport {
    let mut file = PipelineFile::load(&root().join("pipelines/replay.toml")).unwrap();
    file.set(&format!("source.path={}", input.display())).unwrap();
    file.set(&format!("sink.path={}", output.display())).unwrap();
    file.set(&format!("rerun.save={}", output.with_extension("rrd").display()))
        .unwrap();
    for s in sets {
        file.set(s).unwrap();
    }
    file.build(&BuildContext::default())
        .unwrap()
        .run(&Default::default())
        .unwrap()
}

#[test]
fn replayed_logs_are_read_back_by_the_python_readers() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("ros2_pointcloud2.mcap", "auto", "zstd", "sensor_msgs/msg/PointCloud2"),
        ("ros1_pointcloud2.mcap", "auto", "lz4", "foxglove.PointCloud"),
        (
            "foxglove_pointcloud.mcap",
            "ros2",
            "none",
            "sensor_msgs/msg/PointCloud2",
        ),
        ("foxglove_json.mcap", "foxglove", "zstd", "foxglove.PointCloud"),
    ];
    for (name, encoding, compression, schema) in cases {
        let out = dir.path().join(format!("{name}.{encoding}.{compression}.mcap"));
        let report = replay(
            &fixture(name),
            &out,
            &[
                &format!("sink.encoding={encoding}"),
                &format!("sink.compression={compression}"),
            ],
        );
        assert!(report.error.is_none(), "{name}: {:?}", report.error);
        assert_eq!(report.outputs, vec![out.clone(), out.with_extension("rrd")]);
        // Our own reader sees a finished, indexed file.
        let summary = read_summary(&mut std::fs::File::open(&out).unwrap())
            .unwrap()
            .expect("summary written");
        let expected_compression = if compression == "none" { "" } else { compression };
        assert!(summary
            .chunk_indexes
            .iter()
            .all(|c| c.compression == expected_compression));
        if !python_ready() {
            continue;
        }
        let verdict = check_with_python(&[Path::new("replay"), &fixture(name), &out]);
        assert!(verdict.contains(schema), "{name}: {verdict}");
    }
}

/// A frame of 5 input points, the third one NaN, with labels and two boxes.
fn labelled_frame() -> Frame {
    let mut points = PointCloud::default();
    for (x, y, z, i) in [
        (1.5f32, -2.0f32, 0.25f32, 7.0f32),
        (3.0, 4.0, -1.0, 0.0),
        (10.0, 0.125, 2.0, 255.0),
        (-0.5, -0.75, 0.0, 12.5),
    ] {
        points.push(x, y, z, i);
    }
    let mut frame = Frame::new(4, 1_700_000_000_123_456_789, "velo_link", points);
    frame.log_time_ns = 1_700_000_000_200_000_000;
    frame.layout = InputLayout {
        input_points: 5,
        kept: Some(vec![0, 1, 3, 4]),
        dropped: vec![[f32::NAN, 1.0, f32::NAN, 3.0]],
        voxels: None,
    };
    frame.annotations = Annotations {
        semantic: Some(vec![1, 9, 13, 6]),
        instance: Some(vec![101, 0, 0, 102]),
        cluster: Some(vec![5, 6, 7, 8]),
        segment: Some(vec![3, 3, 4, 4]),
        boxes: vec![
            Box3 {
                center: [10.0, 2.0, -0.8],
                size: [4.2, 1.8, 1.5],
                yaw: 0.5,
                class: 1,
                score: 0.9,
                instance: 101,
            },
            Box3 {
                center: [-3.0, 7.5, -1.0],
                size: [0.6, 0.6, 1.7],
                yaw: -1.25,
                class: 6,
                score: 0.75,
                instance: 102,
            },
        ],
        ..Default::default()
    };
    frame
}

#[test]
fn labels_and_boxes_decode_to_exact_values_in_both_encodings() {
    let dir = tempfile::tempdir().unwrap();
    let frame = labelled_frame();
    let classes = Arc::new(ClassTable::default());
    for (encoding, labels_schema, boxes_schema) in [
        (OutputEncoding::Foxglove, "foxglove.PointCloud", "foxglove.SceneUpdate"),
        (
            OutputEncoding::Ros2,
            "sensor_msgs/msg/PointCloud2",
            "vision_msgs/msg/Detection3DArray",
        ),
    ] {
        let out = dir.path().join(format!("{labels_schema}.mcap").replace('/', "_"));
        let mut sink = OutputLog::create(
            &out,
            OutputLogOptions {
                encoding,
                ..Default::default()
            },
            classes.clone(),
        )
        .unwrap();
        sink.write(&frame).unwrap();
        sink.finish().unwrap();

        // Our own source reads our labels back into the annotations, aligned with the working points.
        let mut own = McapReader::open(&out, ReadOptions::default()).unwrap();
        let err = own.next_frame().unwrap_err().to_string();
        assert!(
            err.contains("no messages on any point-cloud topic"),
            "our output is not input by default: {err}"
        );
        let mut back = McapReader::open(
            &out,
            ReadOptions {
                topics: vec!["/lidarflow/labels".into()],
                ..Default::default()
            },
        )
        .unwrap();
        let read = back.next_frame().unwrap().unwrap();
        assert_eq!(read.points, frame.points);
        assert_eq!(read.layout.kept, frame.layout.kept);
        assert_eq!(read.annotations.segment, frame.annotations.segment);
        assert_eq!(read.annotations.cluster, frame.annotations.cluster);
        // The boxes come back too (what `lidarflow eval` scores), in either encoding.
        assert_eq!(read.annotations.boxes.len(), 2, "{labels_schema}");
        for (got, want) in read.annotations.boxes.iter().zip(&frame.annotations.boxes) {
            assert_eq!(
                (got.class, got.instance, got.center, got.size),
                (want.class, want.instance, want.center, want.size)
            );
            assert!(
                (got.score - want.score).abs() < 1e-6 && (got.yaw - want.yaw).abs() < 1e-5,
                "{got:?}"
            );
        }

        if !python_ready() {
            continue;
        }
        let bits = |col: usize| -> Vec<u32> {
            let [x, y, z, i] = frame.layout.input_columns(&frame.points);
            [x, y, z, i][col].iter().map(|v| v.to_bits()).collect()
        };
        let boxes: Vec<serde_json::Value> = frame
            .annotations
            .boxes
            .iter()
            .map(|b| {
                let h = b.yaw as f64 / 2.0;
                serde_json::json!({
                    "class": classes.get(b.class).unwrap().name, "score": b.score, "instance": b.instance,
                    "center": b.center, "size": b.size, "quaternion": [0.0, 0.0, h.sin(), h.cos()],
                })
            })
            .collect();
        let expected = serde_json::json!({
            "labels_topic": "/lidarflow/labels", "boxes_topic": "/lidarflow/boxes",
            "labels_schema": labels_schema, "boxes_schema": boxes_schema,
            "stamp_ns": frame.stamp_ns, "frame_id": "velo_link", "log_time_ns": frame.log_time_ns,
            // Input order; the NaN point (index 2) gets 0 "unlabelled".
            "semantic": [1, 9, 0, 13, 6], "instance": [101, 0, 0, 0, 102], "cluster": [5, 6, 0, 7, 8],
            "segment": [3, 3, 0, 4, 4],
            "x_bits": bits(0), "y_bits": bits(1), "z_bits": bits(2), "intensity_bits": bits(3),
            "boxes": boxes,
        });
        let want = dir.path().join("expected.json");
        std::fs::write(&want, expected.to_string()).unwrap();
        let verdict = check_with_python(&[Path::new("exact"), &out, &want]);
        assert!(verdict.contains(boxes_schema), "{verdict}");
    }
}

#[test]
fn output_is_finished_when_a_stage_fails() {
    struct FailSecond;
    impl Operator for FailSecond {
        fn process(&mut self, frame: Frame) -> Result<Frame> {
            if frame.seq == 1 {
                return Err(Error::msg("stage broke"));
            }
            Ok(frame)
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("partial.mcap");
    let mut p = lidarflow::Pipeline::new("fails");
    p.source(
        "source",
        McapSource::new(
            McapReader::open(&fixture("ros2_pointcloud2.mcap"), ReadOptions::default()).unwrap(),
            0.0,
        ),
    );
    p.operator("stage", "source", || Ok(FailSecond));
    p.sink(
        "sink",
        "stage",
        OutputLog::create(&out, OutputLogOptions::default(), Arc::new(ClassTable::default())).unwrap(),
    );
    let report = p.run(&Default::default()).unwrap();
    let message = report.error.unwrap().to_string();
    assert!(message.contains("node 'stage' failed on frame 1"), "{message}");
    assert!(
        read_summary(&mut std::fs::File::open(&out).unwrap()).unwrap().is_some(),
        "the file is finished"
    );
    // Frame 0 was written before the failure; frame 2 may have been in flight and drained; frame 1 is absent.
    let mut back = McapReader::open(
        &out,
        ReadOptions {
            topics: vec!["/lidarflow/labels".into()],
            ..Default::default()
        },
    )
    .unwrap();
    let mut stamps = Vec::new();
    while let Some(f) = back.next_frame().unwrap() {
        stamps.push(f.stamp_ns);
    }
    let base = 1_700_000_000_000_000_000u64;
    assert_eq!(stamps[0], base);
    assert!(
        !stamps.contains(&(base + 100_000_000)),
        "the failed frame is not written: {stamps:?}"
    );
    assert!(stamps.len() <= 2);
}

#[test]
fn no_return_points_are_written_back_but_not_processed() {
    use lidarflow::frame::GroundTruth;
    use lidarflow::io::drive_log::DriveLogWriter;
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("log.mcap");
    let classes = Arc::new(ClassTable::default());
    let mut cloud = PointCloud::default();
    for p in [[1.0, 2.0, 3.0], [0.0, 0.0, 0.0], [4.0, 5.0, 6.0]] {
        cloud.push(p[0], p[1], p[2], 0.5);
    }
    let mut frame = Frame::new(0, 1_000, "os_lidar", cloud);
    frame.truth = Some(GroundTruth {
        semantic: Some(vec![9, 0, 11]),
        instance: Some(vec![0, 0, 0]),
        ..Default::default()
    });
    let mut w = DriveLogWriter::create(&log, "/sim", classes.clone()).unwrap();
    w.write(&frame).unwrap();
    w.finish().unwrap();

    // By default the origin point is a no-return: out of the working cloud, truth aligned without it.
    let read = McapReader::open(&log, ReadOptions::default())
        .unwrap()
        .next_frame()
        .unwrap()
        .unwrap();
    assert_eq!(read.points.x, vec![1.0, 4.0]);
    assert_eq!(read.layout.input_points, 3);
    assert_eq!(read.truth.as_ref().unwrap().semantic.as_deref(), Some(&[9u16, 11][..]));
    // Every input point is still written, the no-return with label 0 and its own coordinates.
    let out = dir.path().join("out.mcap");
    let mut labelled = read.clone();
    labelled.annotations.semantic = Some(vec![9, 11]);
    let mut sink = OutputLog::create(&out, OutputLogOptions::default(), classes).unwrap();
    sink.write(&labelled).unwrap();
    sink.finish().unwrap();
    let topics = ReadOptions {
        topics: vec!["/lidarflow/labels".into()],
        keep_no_returns: true,
        ..Default::default()
    };
    let back = McapReader::open(&out, topics).unwrap().next_frame().unwrap().unwrap();
    assert_eq!(back.points.x, vec![1.0, 0.0, 4.0]);
    assert_eq!(back.annotations.semantic.as_deref(), Some(&[9u16, 0, 11][..]));
    // Asked to keep them, the reader processes all three.
    let keep = ReadOptions {
        keep_no_returns: true,
        ..Default::default()
    };
    let all = McapReader::open(&log, keep).unwrap().next_frame().unwrap().unwrap();
    assert_eq!(all.len(), 3);
    assert_eq!(all.layout.kept, None);
}
