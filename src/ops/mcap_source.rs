//! `mcap-source`: point clouds from an MCAP log, with the log's truth and
//! lidarflow's earlier outputs read back into the frame
//! ([`McapReader`]), replayed as fast as possible or at recorded speed.

use super::pace::Pace;
use super::{OpSpec, ParamDefault, ParamKind, ParamSpec};
use crate::error::Result;
use crate::frame::Frame;
use crate::io::mcap_reader::{McapReader, ReadOptions};
use crate::runtime::{NodeBody, Role, Source, StopHandle};

pub(super) const SPEC: OpSpec = OpSpec {
    name: "mcap-source",
    role: Role::Source,
    summary: "Reads point clouds from an MCAP file or a ROS 2 bag in rosbag2's SQLite storage (PointCloud2 cdr/ros1, foxglove.PointCloud protobuf/json); truth topics and lidarflow's own outputs are read back into the frame; the sensor's place in the cloud's frame from /tf_static and /tf.",
    params: &[
        ParamSpec { name: "path", kind: ParamKind::Path, default: ParamDefault::Required, doc: "the MCAP file, or a rosbag2 SQLite bag (its folder or a .db3 file)" },
        ParamSpec { name: "topic", kind: ParamKind::Str, default: ParamDefault::Value("\"\""), doc: "point-cloud topic to process; empty = every point-cloud topic except truth and lidarflow outputs" },
        ParamSpec { name: "start", kind: ParamKind::Int { min: 0, max: i64::MAX }, default: ParamDefault::Value("0"), doc: "first log time to read, ns since the epoch (0 = from the start)" },
        ParamSpec { name: "end", kind: ParamKind::Int { min: 0, max: i64::MAX }, default: ParamDefault::Value("0"), doc: "log time to stop before, ns (0 = to the end)" },
        ParamSpec { name: "rate", kind: ParamKind::Float { min: 0.0, max: 1000.0 }, default: ParamDefault::Value("0.0"), doc: "replay speed: 0 = as fast as possible, 1.0 = recorded speed" },
        ParamSpec { name: "keep_no_returns", kind: ParamKind::Bool, default: ParamDefault::Value("false"), doc: "keep points at exactly (0, 0, 0); by default they are no-returns, written back but not processed" },
        ParamSpec { name: "match_tolerance", kind: ParamKind::Float { min: 0.0, max: 10.0 }, default: ParamDefault::Value("0.005"), doc: "seconds a truth, weak-label, box or pose message may be from its cloud (header stamps where both have one, else log times); what matches no cloud is counted and reported" },
        ParamSpec { name: "loop", kind: ParamKind::Bool, default: ParamDefault::Value("false"), doc: "start again at the end (passthrough messages are copied on the first pass only)" },
        ParamSpec { name: "sensor_frame", kind: ParamKind::Str, default: ParamDefault::Value("\"\""), doc: "the sensor's TF frame (e.g. velodyne) when clouds are recorded in another (base_link): normals face it and the range view is taken from it; empty = the sensor is at the cloud's origin" },
        ParamSpec { name: "sensor_origin", kind: ParamKind::Floats { len: 3 }, default: ParamDefault::Optional, doc: "the sensor's position in the clouds' frame, metres (instead of looking it up with sensor_frame)" },
    ],
    replicable: false,
    build: |p, _| {
        let topic = p.str("topic");
        let options = ReadOptions {
            topics: if topic.is_empty() { Vec::new() } else { vec![topic.to_string()] },
            start: p.int("start") as u64,
            end: match p.int("end") { 0 => u64::MAX, e => e as u64 },
            looping: p.bool("loop"),
            keep_no_returns: p.bool("keep_no_returns"),
            match_tolerance_ns: (p.float("match_tolerance") * 1e9).round() as u64,
            sensor_frame: p.str("sensor_frame").to_string(),
            sensor_origin: p.optional_floats("sensor_origin").map(|o| [o[0] as f32, o[1] as f32, o[2] as f32]),
        };
        let reader = McapReader::open(&p.path("path"), options)?;
        Ok(NodeBody::Source(Box::new(McapSource::new(reader, p.float("rate")))))
    },
};

/// An MCAP log as a pipeline source.
pub struct McapSource {
    reader: McapReader,
    pace: Pace,
    /// The reader's pass the pace's origin belongs to.
    pass: u32,
}

impl McapSource {
    /// Frames of `reader` at `rate` × recorded speed (0 = as fast as possible).
    pub fn new(reader: McapReader, rate: f64) -> Self {
        Self {
            reader,
            pace: Pace::new(rate),
            pass: 0,
        }
    }
}

impl Source for McapSource {
    fn next(&mut self, stop: &StopHandle) -> Result<Option<Frame>> {
        let frame = self.reader.next_frame()?;
        if let Some(frame) = &frame {
            // A looping log starts over, and so does the pace's origin.
            if self.reader.pass() != self.pass {
                self.pass = self.reader.pass();
                self.pace.restart();
            }
            self.pace.wait(frame.log_time_ns as f64 / 1e9, stop);
        }
        Ok(frame)
    }

    fn len_hint(&self) -> Option<u64> {
        self.reader.len_hint()
    }

    fn finish(&mut self) -> Result<()> {
        self.reader.report();
        Ok(())
    }
}
