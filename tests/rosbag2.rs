//! ROS 2 bags in rosbag2's SQLite storage, written by the Python `rosbags`
//! package (an independent writer): the clouds decode to exactly the values
//! written, the other topics pass through, and the sensor's place in the
//! cloud's frame comes from the bag's /tf_static.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use lidarflow::io::mcap_reader::{McapReader, ReadOptions};
use lidarflow::Frame;

/// Write the test bag into `dir`; its expected clouds (`None` when `rosbags` is missing).
fn write_bag(dir: &Path) -> Option<(PathBuf, serde_json::Value)> {
    if !common::python_imports("rosbags", "rosbags") {
        return None;
    }
    let bag = dir.join("bag");
    let out = Command::new("python3")
        .arg(common::root().join("tests/python/write_rosbag2.py"))
        .arg(&bag)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    Some((bag, serde_json::from_slice(&out.stdout).unwrap()))
}

fn frames_of(path: &Path, options: ReadOptions) -> Vec<Frame> {
    let mut reader = McapReader::open(path, options).unwrap();
    let mut frames = Vec::new();
    while let Some(f) = reader.next_frame().unwrap() {
        frames.push(f);
    }
    frames
}

#[test]
fn a_rosbag2_sqlite_bag_decodes_to_exactly_what_was_written() {
    let dir = tempfile::tempdir().unwrap();
    let Some((bag, expected)) = write_bag(dir.path()) else {
        return;
    };
    // The folder and its .db3 file read the same.
    for path in [bag.clone(), bag.join("bag.db3")] {
        let frames = frames_of(&path, ReadOptions::default());
        let want = expected["frames"].as_array().unwrap();
        assert_eq!(frames.len(), want.len());
        for (frame, want) in frames.iter().zip(want) {
            assert_eq!(frame.stamp_ns, want["stamp_ns"].as_u64().unwrap());
            assert_eq!(frame.topic, "/points");
            assert_eq!(frame.frame_id, "base_link");
            assert_eq!(frame.ecosystem, lidarflow::frame::Ecosystem::Ros2);
            let points: Vec<&serde_json::Value> = want["points"].as_array().unwrap().iter().collect();
            assert_eq!(frame.layout.input_points, points.len(), "the NaN point is counted");
            let valid: Vec<&serde_json::Value> = points.into_iter().filter(|p| !p.is_null()).collect();
            assert_eq!(frame.len(), valid.len(), "and kept out of the working cloud");
            let ring = frame.points.ring.as_ref().expect("the ring field");
            for (i, p) in valid.iter().enumerate() {
                // The f32 written, printed as a double by Python: its nearest f32 is exact.
                let v: Vec<f32> = p
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap() as f32)
                    .collect();
                let got = [
                    frame.points.x[i],
                    frame.points.y[i],
                    frame.points.z[i],
                    frame.points.intensity[i],
                ];
                assert_eq!(got, [v[0], v[1], v[2], v[3]], "point {i}");
                assert_eq!(ring[i] as f32, v[4]);
            }
        }
    }
}

#[test]
fn a_bag_through_a_pipeline_keeps_its_other_topics() {
    let dir = tempfile::tempdir().unwrap();
    let Some((bag, _)) = write_bag(dir.path()) else { return };
    let out = dir.path().join("out.mcap");
    let text = format!(
        "[[node]]\nid = \"source\"\nop = \"mcap-source\"\npath = \"{}\"\nsensor_frame = \"velodyne\"\n\n\
         [[node]]\nid = \"geometry\"\nop = \"geometry\"\ninputs = [\"source\"]\n\n\
         [[node]]\nid = \"sink\"\nop = \"mcap-sink\"\ninputs = [\"geometry\"]\npath = \"{}\"\n",
        bag.display(),
        out.display()
    );
    common::run_text(&text, "bag.toml");
    let bytes = std::fs::read(&out).unwrap();
    let mut topics = std::collections::BTreeMap::<String, (usize, String)>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().map_or(String::new(), |s| s.name.clone());
        topics.entry(m.channel.topic.clone()).or_insert((0, schema)).0 += 1;
        if m.channel.topic == "/chatter" {
            // CDR string: encapsulation, length, "hello k\0".
            assert!(m.data.windows(7).any(|w| w.starts_with(b"hello ")), "copied unchanged");
        }
    }
    assert_eq!(topics["/chatter"], (3, "std_msgs/msg/String".to_string()));
    assert_eq!(topics["/tf_static"], (1, "tf2_msgs/msg/TFMessage".to_string()));
    assert_eq!(topics["/points"].0, 3, "the input clouds pass through");
    assert_eq!(topics["/lidarflow/labels"].0, 3);
}

/// Mean x of the normals of the wall at x = 1.0, which stands between
/// base_link's origin and the sensor.
fn wall_normal_x(frame: &mut Frame) -> f32 {
    lidarflow::geometry::annotate(frame, Default::default());
    let normals = frame.annotations.normals.as_ref().unwrap();
    let wall: Vec<usize> = (0..frame.len()).filter(|&i| frame.points.x[i] == 1.0).collect();
    assert_eq!(wall.len(), 100);
    wall.iter().map(|&i| normals[i][0]).sum::<f32>() / wall.len() as f32
}

#[test]
fn normals_face_the_sensor_the_bags_tf_static_places_in_base_link() {
    let dir = tempfile::tempdir().unwrap();
    let Some((bag, _)) = write_bag(dir.path()) else { return };
    let options = ReadOptions {
        sensor_frame: "velodyne".into(),
        ..Default::default()
    };
    let mut placed = frames_of(&bag, options);
    assert_eq!(placed[0].sensor_origin, [1.5, -0.25, 1.8]);
    // The sensor is at x = 1.5, in front of the wall: its normals face +x.
    assert!(wall_normal_x(&mut placed[0]) > 0.99);
    // Taken at base_link's origin (behind the wall) they would face -x.
    let mut at_origin = frames_of(&bag, ReadOptions::default());
    assert_eq!(at_origin[0].sensor_origin, [0.0; 3]);
    assert!(wall_normal_x(&mut at_origin[0]) < -0.99);
    // Given outright, the same.
    let given = ReadOptions {
        sensor_origin: Some([1.5, -0.25, 1.8]),
        ..Default::default()
    };
    assert!(wall_normal_x(&mut frames_of(&bag, given)[1]) > 0.99);
    // A sensor frame the bag does not know is an error naming it.
    let unknown = ReadOptions {
        sensor_frame: "lidar_top".into(),
        ..Default::default()
    };
    let err = McapReader::open(&bag, unknown)
        .unwrap()
        .next_frame()
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("'lidar_top'") && err.contains("'base_link'") && err.contains("/points"),
        "{err}"
    );
}
