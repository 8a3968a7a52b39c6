//! Bad input: malformed messages name topic, log time and what is wrong; an
//! unknown schema lists what we read; `on_error = "skip"` skips only the bad
//! message; `inspect` reports a log's contents.

mod common;

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;

use lidarflow::io::inspect::inspect;
use lidarflow::io::mcap_reader::{McapReader, ReadOptions};
use lidarflow::io::packed::PackedField;
use lidarflow::io::ros::{self, pointcloud2_capacity};
use lidarflow::io::scalar::Scalar;
use lidarflow::io::wire::WireWriter;
use lidarflow::pipeline::{BuildContext, PipelineFile};

fn f32_field(name: &str, offset: usize) -> PackedField {
    PackedField {
        name: name.into(),
        offset,
        scalar: Scalar::F32,
        count: 1,
    }
}

/// A valid PointCloud2 of `n` points with the given fields and step.
fn cloud(fields: &[PackedField], step: usize, n: usize) -> Vec<u8> {
    let w = WireWriter::cdr(pointcloud2_capacity(fields.len(), step, n));
    ros::write_pointcloud2(w, 5, "velo", fields, step, n, true, |d| {
        for (i, b) in d.iter_mut().enumerate() {
            *b = (i % 7) as u8;
        }
    })
}

/// A PointCloud2 whose width claims more points than its data holds.
fn short_data() -> Vec<u8> {
    let mut w = WireWriter::cdr(128);
    w.i32(0);
    w.u32(5);
    w.string("velo");
    w.u32(1);
    w.u32(10); // width 10 ...
    w.u32(3);
    for (i, n) in ["x", "y", "z"].iter().enumerate() {
        w.string(n);
        w.u32(4 * i as u32);
        w.u8(7);
        w.u32(1);
    }
    w.bool(false);
    w.u32(12);
    w.u32(120);
    w.byte_seq(60); // ... but 5 points of data
    w.bool(true);
    w.finish()
}

/// Write messages `(topic, schema, payload)` at log times 100, 200, ...
/// A log of `messages`, the i-th logged at 100·(i + 1) ns.
fn write_log(path: &Path, messages: &[(&str, &str, Vec<u8>)]) {
    let timed: Vec<(&str, &str, u64, Vec<u8>)> = messages
        .iter()
        .enumerate()
        .map(|(i, (topic, schema, data))| (*topic, *schema, 100 * (i as u64 + 1), data.clone()))
        .collect();
    write_log_at(path, &timed);
}

/// A log of `(topic, schema, log time, data)` messages, in that order.
fn write_log_at(path: &Path, messages: &[(&str, &str, u64, Vec<u8>)]) {
    let mut w = mcap::Writer::new(BufWriter::new(std::fs::File::create(path).unwrap())).unwrap();
    let mut ids = BTreeMap::new();
    for (i, (topic, schema, t, data)) in messages.iter().enumerate() {
        let id = *ids.entry((topic.to_string(), schema.to_string())).or_insert_with(|| {
            let s = w.add_schema(schema, "ros2msg", b"").unwrap();
            w.add_channel(s, topic, "cdr", &BTreeMap::new()).unwrap()
        });
        let t = *t;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: id,
                sequence: i as u32,
                log_time: t,
                publish_time: t,
            },
            data,
        )
        .unwrap();
    }
    w.finish().unwrap();
}

/// `input` through mcap-source (`on_error = "skip"`) into an mcap-sink writing `output`.
fn replay_skipping(input: &Path, output: &Path) -> lidarflow::RunReport {
    let text = format!(
        "[[node]]\nid = \"source\"\nop = \"mcap-source\"\npath = \"{}\"\non_error = \"skip\"\n\n[[node]]\nid = \"sink\"\nop = \"mcap-sink\"\ninputs = [\"source\"]\npath = \"{}\"\n",
        input.display(),
        output.display()
    );
    PipelineFile::parse(&text, "skip.toml")
        .unwrap()
        .build(&BuildContext::default())
        .unwrap()
        .run(&Default::default())
        .unwrap()
}

fn first_error(path: &Path, options: ReadOptions) -> String {
    let mut source = McapReader::open(path, options).unwrap();
    loop {
        match source.next_frame() {
            Ok(Some(_)) => continue,
            Ok(None) => panic!("expected an error from {}", path.display()),
            Err(e) => return e.to_string(),
        }
    }
}

#[test]
fn malformed_clouds_name_topic_log_time_and_fault() {
    let dir = tempfile::tempdir().unwrap();
    let xyz = [f32_field("x", 0), f32_field("y", 4), f32_field("z", 8)];
    let cases: [(&str, Vec<u8>, &str); 3] = [
        (
            "no_z",
            cloud(&xyz[..2], 8, 4),
            "x, y and z are required; the fields are: x, y",
        ),
        (
            "small_step",
            cloud(&xyz, 8, 4),
            "field 'z' (F32 × 1 at offset 8) does not fit in point_step 8",
        ),
        (
            "short_data",
            short_data(),
            "data is 60 bytes but height 1 × row_step 120 = 120",
        ),
    ];
    for (name, payload, fault) in cases {
        let path = dir.path().join(format!("{name}.mcap"));
        write_log(&path, &[("/points", ros::POINTCLOUD2_ROS2, payload)]);
        let err = first_error(&path, ReadOptions::default());
        assert!(
            err.contains(&format!("{name}.mcap")) && err.contains("topic '/points', log time 100"),
            "{err}"
        );
        assert!(err.contains(fault), "{name}: {err}");
    }
}

#[test]
fn unknown_schema_on_a_requested_topic_lists_what_we_read() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("camera.mcap");
    write_log(&path, &[("/camera", "sensor_msgs/msg/Image", vec![0, 1, 0, 0])]);
    let options = ReadOptions {
        topics: vec!["/camera".into()],
        ..Default::default()
    };
    let err = McapReader::open(&path, options).err().unwrap().to_string();
    assert!(err.contains("'/camera' has schema 'sensor_msgs/msg/Image'"), "{err}");
    assert!(
        err.contains("sensor_msgs/msg/PointCloud2 (cdr)") && err.contains("foxglove.PointCloud"),
        "{err}"
    );
}

#[test]
fn on_error_skip_skips_only_the_bad_message() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("mixed.mcap");
    let xyz = [f32_field("x", 0), f32_field("y", 4), f32_field("z", 8)];
    let good = cloud(&xyz, 12, 3);
    write_log(
        &input,
        &[
            ("/points", ros::POINTCLOUD2_ROS2, good.clone()),
            ("/points", ros::POINTCLOUD2_ROS2, short_data()),
            ("/points", ros::POINTCLOUD2_ROS2, good),
        ],
    );
    let report = replay_skipping(&input, &dir.path().join("out.mcap"));
    assert!(report.error.is_none(), "{:?}", report.error);
    assert_eq!(report.node("source").unwrap().failed, 1);
    assert_eq!(report.node("sink").unwrap().frames_in, 2);
}

#[test]
fn mcap_source_requires_its_path() {
    let text = "[[node]]\nid = \"source\"\nop = \"mcap-source\"\n\n[[node]]\nid = \"sink\"\nop = \"null-sink\"\ninputs = [\"source\"]\n";
    let err = PipelineFile::parse(text, "p.toml")
        .unwrap()
        .resolve()
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.starts_with("p.toml:1: `source.path`: missing required parameter 'path'"),
        "{err}"
    );
    let missing = "[[node]]\nid = \"source\"\nop = \"mcap-source\"\npath = \"/nonexistent/x.mcap\"\n\n[[node]]\nid = \"sink\"\nop = \"null-sink\"\ninputs = [\"source\"]\n";
    let err = PipelineFile::parse(missing, "p.toml")
        .unwrap()
        .build(&BuildContext::default())
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("node 'source' (mcap-source)") && err.contains("/nonexistent/x.mcap"),
        "{err}"
    );
}

#[test]
fn inspect_reports_channels_fields_and_ranges() {
    let report = inspect(&common::fixture("foxglove_pointcloud.mcap")).unwrap();
    assert!(report.contains("2 messages"), "{report}");
    assert!(
        report.contains("/LIDAR_TOP") && report.contains("foxglove.PointCloud") && report.contains("protobuf"),
        "{report}"
    );
    assert!(
        report.contains("fields x:F32@0 y:F32@4 z:F32@8 intensity:U16@12 ring:I8@14"),
        "{report}"
    );
    assert!(report.contains("9 points, 8 finite"), "{report}");
    let damaged = inspect(&common::fixture("truncated.mcap")).unwrap();
    assert!(
        damaged.contains("warning:") && damaged.contains("truncated after byte"),
        "{damaged}"
    );
}

#[test]
fn frames_that_fail_still_pass_their_input_messages_through() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("mixed.mcap");
    let out = dir.path().join("out.mcap");
    let xyz = [f32_field("x", 0), f32_field("y", 4), f32_field("z", 8)];
    let good = cloud(&xyz, 12, 3);
    let pc = ros::POINTCLOUD2_ROS2;
    // A cloud that does not decode (300), and a frame whose truth does not (500).
    let messages = [
        ("/points", pc, 100, good.clone()),
        ("/imu", "sensor_msgs/msg/Imu", 200, vec![1, 2, 3]),
        ("/points", pc, 300, short_data()),
        ("/imu", "sensor_msgs/msg/Imu", 400, vec![4, 5, 6]),
        ("/points", pc, 500, good.clone()),
        ("/sim/truth/labels", pc, 500, short_data()),
        ("/imu", "sensor_msgs/msg/Imu", 600, vec![7, 8, 9]),
        ("/points", pc, 700, good),
    ];
    write_log_at(&input, &messages);
    let report = replay_skipping(&input, &out);
    assert!(report.error.is_none(), "{:?}", report.error);
    assert_eq!(report.node("source").unwrap().failed, 2);
    assert_eq!(report.node("sink").unwrap().frames_in, 2, "the frames at 100 and 700");
    // Every input message is in the output, unchanged.
    let bytes = std::fs::read(&out).unwrap();
    let mut got: Vec<(String, u64, Vec<u8>)> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| !m.channel.topic.starts_with("/lidarflow/"))
        .map(|m| (m.channel.topic.clone(), m.log_time, m.data.into_owned()))
        .collect();
    got.sort();
    let mut want: Vec<(String, u64, Vec<u8>)> = messages
        .iter()
        .map(|(topic, _, t, d)| (topic.to_string(), *t, d.clone()))
        .collect();
    want.sort();
    assert_eq!(got, want);
}
