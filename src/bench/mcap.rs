//! MCAP throughput: decoding and encoding point clouds in each encoding, and
//! a replay (`mcap-source → mcap-sink`) against a plain read-and-copy of the
//! same file with the `mcap` crate.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Read};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use base64::Engine;
use mcap::records::MessageHeader;
use mcap::sans_io::{MessageReadEvent, MessageReader};
use mcap::{Compression, WriteOptions};
use prost::Message as _;

use super::median;
use lidarflow::convert::kitti::read_velodyne;
use lidarflow::error::{Error, Result};
use lidarflow::frame::{ClassTable, Frame, PointCloud};
use lidarflow::io::cloud::CloudFormat;
use lidarflow::io::labelled::encode_labels;
use lidarflow::io::mcap_reader::{McapReader, ReadOptions};
use lidarflow::io::output_log::{OutputLog, OutputLogOptions};
use lidarflow::io::packed::PackedField;
use lidarflow::io::scalar::Scalar;
use lidarflow::io::wire::WireWriter;
use lidarflow::io::{foxglove, ros};
use lidarflow::ops::synthetic_cloud;
use lidarflow::ops::McapSource;
use lidarflow::runtime::{Pipeline, RunOptions};

/// Settings of the MCAP benchmark.
#[derive(Debug, Clone)]
pub struct McapBench {
    /// A KITTI `.bin` sweep to use; `None` = a synthetic cloud of 125,635 points.
    pub kitti: Option<PathBuf>,
    /// Decode/encode repetitions per encoding (median reported).
    pub repeats: usize,
    /// Frames in the replay log.
    pub frames: usize,
    /// Chunk compression of the replay log and both copies.
    pub compression: Option<Compression>,
}

fn xyzi_fields() -> Vec<PackedField> {
    ["x", "y", "z", "intensity"]
        .iter()
        .enumerate()
        .map(|(k, n)| PackedField {
            name: n.to_string(),
            offset: 4 * k,
            scalar: Scalar::F32,
            count: 1,
        })
        .collect()
}

fn fill_xyzi(cloud: &PointCloud, data: &mut [u8]) {
    for (i, p) in data.chunks_exact_mut(16).enumerate() {
        p[0..4].copy_from_slice(&cloud.x[i].to_le_bytes());
        p[4..8].copy_from_slice(&cloud.y[i].to_le_bytes());
        p[8..12].copy_from_slice(&cloud.z[i].to_le_bytes());
        p[12..16].copy_from_slice(&cloud.intensity[i].to_le_bytes());
    }
}

/// The cloud as a message of `format`.
fn encode_input(cloud: &PointCloud, format: CloudFormat, stamp_ns: u64) -> Vec<u8> {
    let fields = xyzi_fields();
    let n = cloud.len();
    match format {
        CloudFormat::Ros2 | CloudFormat::Ros1 => {
            let cap = ros::pointcloud2_capacity(4, 16, n);
            let w = if format == CloudFormat::Ros2 {
                WireWriter::cdr(cap)
            } else {
                WireWriter::ros1(cap)
            };
            ros::write_pointcloud2(w, stamp_ns, "velo_link", &fields, 16, n, true, |d| fill_xyzi(cloud, d))
        }
        CloudFormat::FoxgloveProtobuf => {
            foxglove::pointcloud(stamp_ns, "velo_link", &fields, 16, n, |d| fill_xyzi(cloud, d)).encode_to_vec()
        }
        CloudFormat::FoxgloveJson => {
            let msg = foxglove::pointcloud(stamp_ns, "velo_link", &fields, 16, n, |d| fill_xyzi(cloud, d));
            serde_json::json!({
                "timestamp": {"sec": stamp_ns / 1_000_000_000, "nsec": stamp_ns % 1_000_000_000},
                "frame_id": msg.frame_id,
                "point_stride": 16,
                "fields": msg.fields.iter().map(|f| serde_json::json!({"name": f.name, "offset": f.offset, "type": f.r#type})).collect::<Vec<_>>(),
                "data": base64::engine::general_purpose::STANDARD.encode(&msg.data),
            })
            .to_string()
            .into_bytes()
        }
    }
}

fn time_ms(repeats: usize, mut f: impl FnMut()) -> f64 {
    let mut samples = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let t = Instant::now();
        f();
        samples.push(t.elapsed().as_secs_f64() * 1e3);
    }
    median(samples)
}

/// Write a log of `frames` copies of the cloud as ROS 2 PointCloud2.
fn write_log(path: &Path, cloud: &PointCloud, frames: usize, compression: Option<Compression>) -> Result<()> {
    let file = File::create(path).map_err(|e| Error::file(path, e))?;
    let mut w = WriteOptions::new()
        .compression(compression)
        .profile("ros2")
        .create(BufWriter::new(file))
        .map_err(|e| Error::msg(e.to_string()))?;
    let schema = w
        .add_schema(ros::POINTCLOUD2_ROS2, "ros2msg", ros::POINTCLOUD2_MSG.as_bytes())
        .map_err(|e| Error::msg(e.to_string()))?;
    let channel = w
        .add_channel(schema, "/velodyne_points", "cdr", &BTreeMap::new())
        .map_err(|e| Error::msg(e.to_string()))?;
    for i in 0..frames {
        let t = 1_700_000_000_000_000_000 + i as u64 * 100_000_000;
        let data = encode_input(cloud, CloudFormat::Ros2, t);
        w.write_to_known_channel(
            &MessageHeader {
                channel_id: channel,
                sequence: i as u32,
                log_time: t,
                publish_time: t,
            },
            &data,
        )
        .map_err(|e| Error::msg(e.to_string()))?;
    }
    w.finish().map_err(|e| Error::msg(e.to_string()))?;
    Ok(())
}

/// The peer: stream every message of `input` with the mcap crate and write it to `output`.
fn plain_copy(input: &Path, output: &Path, compression: Option<Compression>) -> Result<u64> {
    let mut file = File::open(input).map_err(|e| Error::file(input, e))?;
    let out = File::create(output).map_err(|e| Error::file(output, e))?;
    let mut w = WriteOptions::new()
        .compression(compression)
        .create(BufWriter::with_capacity(1 << 20, out))
        .map_err(|e| Error::msg(e.to_string()))?;
    let mut reader = MessageReader::new();
    let mut count = 0;
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| Error::msg(e.to_string()))? {
            MessageReadEvent::ReadRequest(n) => {
                let k = file.read(reader.insert(n)).map_err(|e| Error::file(input, e))?;
                reader.notify_read(k);
            }
            MessageReadEvent::Message(m) => {
                w.write(&m).map_err(|e| Error::msg(e.to_string()))?;
                count += 1;
            }
        }
    }
    w.finish().map_err(|e| Error::msg(e.to_string()))?;
    Ok(count)
}

fn replay(input: &Path, output: &Path, compression: Option<Compression>) -> Result<()> {
    let mut p = Pipeline::new("bench-replay");
    p.source(
        "source",
        McapSource::new(McapReader::open(input, ReadOptions::default())?, 0.0),
    );
    let options = OutputLogOptions {
        compression,
        ..Default::default()
    };
    p.sink(
        "sink",
        "source",
        OutputLog::create(output, options, Arc::new(ClassTable::default()))?,
    );
    p.run(&RunOptions::default())?.into_result().map(|_| ())
}

/// Run the benchmark; returns the report text.
pub fn run(b: &McapBench) -> Result<String> {
    let cloud = match &b.kitti {
        Some(path) => read_velodyne(path)?,
        None => synthetic_cloud(125_635, 7),
    };
    let n = cloud.len();
    let point_mb = (n * 16) as f64 / 1e6;
    let mut out = format!(
        "mcap: {} points ({}), point data {:.2} MB, median of {} runs\n\n",
        n,
        b.kitti.as_ref().map_or("synthetic".into(), |p| p.display().to_string()),
        point_mb,
        b.repeats
    );

    // The ceiling a decoder is compared with: copying the same bytes once.
    let raw = encode_input(&cloud, CloudFormat::Ros2, 0);
    let mut sink = vec![0u8; raw.len()];
    let memcpy_ms = time_ms(b.repeats * 4, || sink.copy_from_slice(std::hint::black_box(&raw)));
    out += &format!("{:<38} {:>9} {:>10} {:>12}\n", "decode", "ms", "MB/s", "vs memcpy");
    out += &format!(
        "{:<38} {:>9.3} {:>10.0} {:>12}\n",
        "memcpy of the message (peer ceiling)",
        memcpy_ms,
        point_mb / memcpy_ms * 1e3,
        "1.00x"
    );
    for (name, format) in [
        ("sensor_msgs/msg/PointCloud2 (cdr)", CloudFormat::Ros2),
        ("sensor_msgs/PointCloud2 (ros1)", CloudFormat::Ros1),
        ("foxglove.PointCloud (protobuf)", CloudFormat::FoxgloveProtobuf),
        ("foxglove.PointCloud (json)", CloudFormat::FoxgloveJson),
    ] {
        let msg = encode_input(&cloud, format, 0);
        let mut check = 0;
        let ms = time_ms(b.repeats, || {
            check = format
                .decode(std::hint::black_box(&msg), &[])
                .map(|m| m.cloud.points.len())
                .unwrap_or(0)
        });
        if check != n {
            return Err(Error::msg(format!("{name}: decoded {check} points, expected {n}")));
        }
        out += &format!(
            "{:<38} {:>9.3} {:>10.0} {:>11.2}x\n",
            name,
            ms,
            point_mb / ms * 1e3,
            ms / memcpy_ms
        );
    }

    let mut frame = Frame::new(0, 0, "velo_link", cloud.clone());
    frame.annotations.semantic = Some(vec![3; n]);
    frame.annotations.instance = Some(vec![0; n]);
    frame.annotations.cluster = Some((0..n as u32).collect());
    out += &format!(
        "\n{:<38} {:>9} {:>10}\n",
        "encode labelled cloud (28 B/point)", "ms", "MB/s out"
    );
    let mut buf = Vec::new();
    for (name, ros2) in [
        ("sensor_msgs/msg/PointCloud2 (cdr)", true),
        ("foxglove.PointCloud (protobuf)", false),
    ] {
        let ms = time_ms(b.repeats, || {
            encode_labels(std::hint::black_box(&frame), ros2, &mut buf)
        });
        out += &format!("{:<38} {:>9.3} {:>10.0}\n", name, ms, buf.len() as f64 / 1e6 / ms * 1e3);
    }

    let dir = std::env::temp_dir().join(format!("lidarflow-bench-mcap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| Error::file(&dir, e))?;
    let log = dir.join("input.mcap");
    write_log(&log, &cloud, b.frames, b.compression)?;
    let size = std::fs::metadata(&log).map_err(|e| Error::file(&log, e))?.len();
    let runs = b.repeats.clamp(1, 5);
    let mut copied = 0;
    let copy_ms = time_ms(runs, || {
        copied = plain_copy(&log, &dir.join("copy.mcap"), b.compression).unwrap_or(0)
    });
    if copied != b.frames as u64 {
        return Err(Error::msg(format!(
            "plain copy moved {copied} messages, expected {}",
            b.frames
        )));
    }
    let mut failure = None;
    let replay_ms = time_ms(runs, || {
        if let Err(e) = replay(&log, &dir.join("replay.mcap"), b.compression) {
            failure = Some(e);
        }
    });
    if let Some(e) = failure {
        return Err(e);
    }
    let size_of = |name: &str| std::fs::metadata(dir.join(name)).map(|m| m.len() as f64).unwrap_or(0.0);
    let (copy_bytes, replay_bytes) = (size_of("copy.mcap"), size_of("replay.mcap"));
    let compression = match b.compression {
        Some(Compression::Zstd) => "zstd",
        Some(Compression::Lz4) => "lz4",
        None => "none",
    };
    out += &format!(
        "\nreplay of a {}-frame log ({:.0} MB, {compression} chunks)\n\
         {:<38} {:>9.1} ms {:>7.1} frames/s\n\
         {:<38} {:>9.1} ms {:>7.1} frames/s\n\
         replay / plain copy: {:.2}x (goal <= 1.5x); it writes {:.0} MB against the copy's {:.0} MB\n\
         (the input log plus a {:.1} MB labelled cloud per frame): per MB written, {:.2}x the copy's time\n",
        b.frames,
        size as f64 / 1e6,
        "plain read-and-copy (mcap crate)",
        copy_ms,
        b.frames as f64 / copy_ms * 1e3,
        "lidarflow source -> sink",
        replay_ms,
        b.frames as f64 / replay_ms * 1e3,
        replay_ms / copy_ms,
        replay_bytes / 1e6,
        copy_bytes / 1e6,
        (n * 28) as f64 / 1e6,
        (replay_ms / replay_bytes.max(1.0)) / (copy_ms / copy_bytes.max(1.0)),
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(out)
}
