//! Decoding MCAP logs written by the ecosystem's own Python writers
//! (`tests/python/make_fixtures.py`), checked against the values they wrote.

use std::path::{Path, PathBuf};

use lidarflow::frame::Ecosystem;
use lidarflow::io::mcap_reader::{McapReader, ReadOptions};
use lidarflow::Frame;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn read_all(name: &str, options: ReadOptions) -> (Vec<Frame>, Option<String>) {
    let mut source = McapReader::open(&fixture(name), options).unwrap();
    let mut frames = Vec::new();
    loop {
        match source.next_frame() {
            Ok(Some(f)) => frames.push(f),
            Ok(None) => return (frames, None),
            Err(e) => return (frames, Some(e.to_string())),
        }
    }
}

fn expected(name: &str) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(fixture(&format!("{name}.expected.json"))).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["frames"].as_array().unwrap().clone()
}

/// Compare a decoded frame with what the writer put in, point by point.
fn check_frame(frame: &Frame, want: &serde_json::Value, has_ring: bool) {
    assert_eq!(frame.stamp_ns, want["stamp_ns"].as_u64().unwrap());
    assert_eq!(frame.frame_id, want["frame_id"].as_str().unwrap());
    let xs = want["x"].as_array().unwrap();
    let n = xs.len();
    assert_eq!(frame.layout.input_points, n);
    let valid: Vec<usize> = (0..n).filter(|&i| !xs[i].is_null()).collect();
    assert_eq!(frame.len(), valid.len(), "non-finite points are dropped");
    match &frame.layout.kept {
        None => assert_eq!(valid.len(), n),
        Some(kept) => assert_eq!(kept.iter().map(|&k| k as usize).collect::<Vec<_>>(), valid),
    }
    let col = |name: &str, i: usize| want[name][i].as_f64().unwrap() as f32;
    for (w, &i) in valid.iter().enumerate() {
        assert_eq!(frame.points.x[w], col("x", i), "x of input point {i}");
        assert_eq!(frame.points.y[w], col("y", i), "y of input point {i}");
        assert_eq!(frame.points.z[w], col("z", i), "z of input point {i}");
        assert_eq!(
            frame.points.intensity[w],
            col("intensity", i),
            "intensity of input point {i}"
        );
        if has_ring {
            assert_eq!(
                frame.points.ring.as_ref().unwrap()[w] as f32,
                col("ring", i),
                "ring of input point {i}"
            );
        }
    }
}

#[test]
fn ros2_organised_cloud_with_padding_nans_and_lz4_chunks() {
    let (frames, err) = read_all("ros2_pointcloud2.mcap", ReadOptions::default());
    assert_eq!(err, None);
    let want = expected("ros2_pointcloud2");
    assert_eq!(frames.len(), want.len());
    for (i, (f, w)) in frames.iter().zip(&want).enumerate() {
        check_frame(f, w, true);
        assert_eq!(f.seq, i as u64);
        assert_eq!(f.topic, "/velodyne_points");
        assert_eq!(f.ecosystem, Ecosystem::Ros2);
        assert_eq!(
            f.log_time_ns,
            f.stamp_ns + 5_000_000,
            "log time is the record's, not the header's"
        );
        // Per-point time: uint32 ns offsets 0, 1000, ... relative to the earliest point.
        let t = f.points.time.as_ref().unwrap();
        assert_eq!(t[1] - t[0], 1e-6);
        assert_eq!(f.passthrough.len(), 1, "the cloud itself is carried for passthrough");
    }
    assert_eq!(frames[1].layout.kept.as_deref(), Some(&[0, 1, 2, 4, 5, 6, 7, 9][..]));
    let [x, _, _, _] = frames[1].layout.input_columns(&frames[1].points);
    assert!(
        x[3].is_infinite() && x[8].is_nan(),
        "dropped points keep their own values"
    );
}

#[test]
fn ros1_cloud_with_float64_x_reflectance_and_zstd_chunks() {
    let (frames, err) = read_all("ros1_pointcloud2.mcap", ReadOptions::default());
    assert_eq!(err, None);
    let want = expected("ros1_pointcloud2");
    assert_eq!(frames.len(), 2);
    for (f, w) in frames.iter().zip(&want) {
        check_frame(f, w, true);
        assert_eq!(f.ecosystem, Ecosystem::Ros1);
    }
}

#[test]
fn foxglove_protobuf_cloud_uses_foxglove_integer_numbering() {
    let (frames, err) = read_all("foxglove_pointcloud.mcap", ReadOptions::default());
    assert_eq!(err, None);
    let want = expected("foxglove_pointcloud");
    assert_eq!(frames.len(), 2);
    for (f, w) in frames.iter().zip(&want) {
        // intensity is UINT16 (3) and ring INT8 (2) in Foxglove's numbering; ROS's would misread both.
        check_frame(f, w, true);
        assert_eq!(f.ecosystem, Ecosystem::Foxglove);
    }
    assert_eq!(frames[0].len(), 8, "the NaN point is dropped");
}

#[test]
fn foxglove_json_cloud_with_base64_data() {
    let (frames, err) = read_all("foxglove_json.mcap", ReadOptions::default());
    assert_eq!(err, None);
    let want = expected("foxglove_json");
    for (f, w) in frames.iter().zip(&want) {
        check_frame(f, w, false);
    }
    assert_eq!(frames.len(), 2);
}

#[test]
fn truncated_file_yields_the_intact_frames_then_names_file_and_offset() {
    let (frames, err) = read_all("truncated.mcap", ReadOptions::default());
    let want = expected("ros2_pointcloud2");
    assert_eq!(frames.len(), 2, "the two intact chunks are decoded");
    for (f, w) in frames.iter().zip(&want) {
        check_frame(f, w, true);
    }
    let err = err.expect("the truncation is reported");
    assert!(
        err.contains("truncated.mcap") && err.contains("truncated after byte"),
        "{err}"
    );
}

#[test]
fn time_bounds_and_topic_selection() {
    let want = expected("ros2_pointcloud2");
    let second = want[1]["stamp_ns"].as_u64().unwrap() + 5_000_000;
    let options = ReadOptions {
        start: second,
        end: second + 1,
        ..Default::default()
    };
    let (frames, err) = read_all("ros2_pointcloud2.mcap", options);
    assert_eq!(err, None);
    assert_eq!(frames.len(), 1);
    check_frame(&frames[0], &want[1], true);

    let missing = ReadOptions {
        topics: vec!["/nope".into()],
        ..Default::default()
    };
    let err = McapReader::open(&fixture("ros2_pointcloud2.mcap"), missing)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("no topic '/nope'") && err.contains("/velodyne_points"),
        "{err}"
    );
}

#[test]
fn len_hint_comes_from_the_summary() {
    let source = McapReader::open(&fixture("ros2_pointcloud2.mcap"), ReadOptions::default()).unwrap();
    assert_eq!(source.len_hint(), Some(3));
    let source = McapReader::open(&fixture("truncated.mcap"), ReadOptions::default()).unwrap();
    assert_eq!(source.len_hint(), None, "a file without summary is streamed");
}

#[test]
fn looping_replays_the_file_with_increasing_sequence_numbers() {
    let mut source = McapReader::open(
        &fixture("ros1_pointcloud2.mcap"),
        ReadOptions {
            looping: true,
            ..Default::default()
        },
    )
    .unwrap();
    let seqs: Vec<(u64, usize)> = (0..5)
        .map(|_| source.next_frame().unwrap().unwrap())
        .map(|f| (f.seq, f.passthrough.len()))
        .collect();
    assert_eq!(
        seqs,
        vec![(0, 1), (1, 1), (2, 0), (3, 0), (4, 0)],
        "passthrough only on the first pass"
    );
}

/// Rewrite `input` to `output` message by message: `shift` gives a message's
/// new log time (its header stamp stays), `None` leaves the message out.
fn rewrite(input: &Path, output: &Path, shift: impl Fn(&mcap::Message<'_>, usize) -> Option<u64>) {
    let bytes = std::fs::read(input).unwrap();
    let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(output).unwrap())).unwrap();
    let mut channels = std::collections::HashMap::new();
    let mut seen = std::collections::HashMap::<String, usize>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let nth = seen.entry(m.channel.topic.clone()).or_default();
        let Some(log_time) = shift(&m, *nth) else {
            *nth += 1;
            continue;
        };
        *nth += 1;
        let id = *channels.entry(m.channel.id).or_insert_with(|| {
            let schema = m
                .channel
                .schema
                .as_ref()
                .map_or(0, |s| w.add_schema(&s.name, &s.encoding, &s.data).unwrap());
            w.add_channel(
                schema,
                &m.channel.topic,
                &m.channel.message_encoding,
                &m.channel.metadata,
            )
            .unwrap()
        });
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: m.sequence,
            log_time,
            publish_time: m.publish_time,
        };
        w.write_to_known_channel(&header, &m.data).unwrap();
    }
    w.finish().unwrap();
}

/// Three small frames 100 ms apart, each with truth and two weak labels, as a drive log.
fn small_drive_log(path: &Path) {
    use lidarflow::frame::{GroundTruth, WeakLabel};
    use lidarflow::io::drive_log::DriveLogWriter;
    let mut w = DriveLogWriter::create(path, "/sim", std::sync::Arc::new(lidarflow::ClassTable::default())).unwrap();
    for seq in 0..3u64 {
        let mut cloud = lidarflow::PointCloud::default();
        for i in 0..4 {
            cloud.push(i as f32 + seq as f32, 1.0, 0.5, 0.25);
        }
        let mut frame = Frame::new(seq, 1_000_000_000 + seq * 100_000_000, "velodyne", cloud);
        frame.log_time_ns = frame.stamp_ns;
        frame.truth = Some(GroundTruth {
            semantic: Some(vec![9, 9, 10 + seq as u16, 11]),
            instance: Some(vec![0; 4]),
            ..Default::default()
        });
        frame.weak_labels = vec![WeakLabel { point: 0, class: 9 }, WeakLabel { point: 3, class: 11 }];
        w.write(&frame).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn truth_recorded_a_few_microseconds_after_its_cloud_still_belongs_to_it() {
    let dir = tempfile::tempdir().unwrap();
    let (log, late) = (dir.path().join("log.mcap"), dir.path().join("late.mcap"));
    small_drive_log(&log);
    // Truth and weak labels logged 3 µs after their cloud (their stamps are the cloud's), and
    // the second cloud missing altogether: its truth matches no cloud.
    rewrite(&log, &late, |m, nth| {
        let truth = m.channel.topic.contains("/truth/") || m.channel.topic.ends_with("/weak_labels");
        match m.channel.topic.as_str() {
            "/sim/velo/pointcloud" if nth == 1 => None,
            _ if truth => Some(m.log_time + 3_000),
            _ => Some(m.log_time),
        }
    });
    let mut reader = McapReader::open(&late, ReadOptions::default()).unwrap();
    let mut frames = Vec::new();
    while let Some(f) = reader.next_frame().unwrap() {
        frames.push(f);
    }
    assert_eq!(frames.len(), 2);
    for (f, third) in frames.iter().zip([10u16, 12]) {
        let truth = f.truth.as_ref().expect("truth attached despite the 3 µs");
        assert_eq!(
            truth.semantic.as_deref(),
            Some(&[9, 9, third, 11][..]),
            "frame at {}",
            f.stamp_ns
        );
        assert_eq!(f.weak_labels.len(), 2);
    }
    let unmatched = reader.unmatched();
    assert_eq!(unmatched.get("/sim/truth/labels"), Some(&1), "{unmatched:?}");
    assert_eq!(unmatched.get("/sim/weak_labels"), Some(&1), "{unmatched:?}");

    // Header stamps decide where both carry one: a tolerance of 1 µs still matches.
    let strict = ReadOptions {
        match_tolerance_ns: 1_000,
        ..ReadOptions::default()
    };
    let mut reader = McapReader::open(&late, strict).unwrap();
    let first = reader.next_frame().unwrap().unwrap();
    assert!(
        first.truth.is_some(),
        "matched by its header stamp, which equals the cloud's"
    );
}
