//! `bench-source`: synthetic frames of a given size.

use std::time::{Duration, Instant};

use super::{OpSpec, ParamDefault, ParamKind, ParamSpec};
use crate::error::Result;
use crate::frame::{Frame, PointCloud};
use crate::runtime::{NodeBody, Role, Source, StopHandle};

pub(super) const SPEC: OpSpec = OpSpec {
    name: "bench-source",
    role: Role::Source,
    summary: "Emits synthetic frames of a fixed size (deterministic pseudo-random points), for exercising and benchmarking pipelines.",
    params: &[
        ParamSpec { name: "frames", kind: ParamKind::Int { min: 0, max: i64::MAX }, default: ParamDefault::Value("100"), doc: "frames to emit; 0 = until stopped" },
        ParamSpec { name: "points", kind: ParamKind::Int { min: 0, max: 100_000_000 }, default: ParamDefault::Value("125000"), doc: "points per frame" },
        ParamSpec { name: "seed", kind: ParamKind::Int { min: 0, max: i64::MAX }, default: ParamDefault::Value("0"), doc: "seed of the point generator" },
        ParamSpec { name: "rate_hz", kind: ParamKind::Float { min: 0.0, max: f64::INFINITY }, default: ParamDefault::Value("0.0"), doc: "frames per second; 0 = as fast as possible" },
    ],
    replicable: false,
    build: |p, _| {
        Ok(NodeBody::Source(Box::new(BenchSource {
            frames: p.int("frames") as u64,
            points: p.int("points") as usize,
            seed: p.int("seed") as u64,
            period: (p.float("rate_hz") > 0.0).then(|| Duration::from_secs_f64(1.0 / p.float("rate_hz"))),
            emitted: 0,
            next_at: None,
        })))
    },
};

/// Synthetic frames: `points` pseudo-random points in a 100 m box, 10 Hz stamps.
#[derive(Debug, Clone)]
pub struct BenchSource {
    frames: u64,
    points: usize,
    seed: u64,
    period: Option<Duration>,
    emitted: u64,
    next_at: Option<Instant>,
}

impl BenchSource {
    /// `frames` frames (0 = endless) of `points` points, as fast as possible.
    pub fn new(frames: u64, points: usize) -> Self {
        Self {
            frames,
            points,
            seed: 0,
            period: None,
            emitted: 0,
            next_at: None,
        }
    }
}

/// A deterministic pseudo-random cloud of `n` points (xorshift; cheap, not statistical).
pub fn synthetic_cloud(n: usize, seed: u64) -> PointCloud {
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 40) as f32 / (1u64 << 24) as f32
    };
    let mut cloud = PointCloud::with_capacity(n);
    for _ in 0..n {
        let (x, y, z, i) = (next(), next(), next(), next());
        cloud.push(100.0 * x - 50.0, 100.0 * y - 50.0, 4.0 * z - 2.0, i);
    }
    cloud
}

impl Source for BenchSource {
    fn next(&mut self, stop: &StopHandle) -> Result<Option<Frame>> {
        if self.frames != 0 && self.emitted >= self.frames {
            return Ok(None);
        }
        if let Some(period) = self.period {
            let due = *self.next_at.get_or_insert_with(Instant::now);
            while Instant::now() < due {
                if stop.is_stopped() {
                    return Ok(None);
                }
                std::thread::sleep((due - Instant::now()).min(Duration::from_millis(20)));
            }
            self.next_at = Some(due + period);
        }
        let seq = self.emitted;
        self.emitted += 1;
        let cloud = synthetic_cloud(self.points, self.seed.wrapping_add(seq));
        let mut frame = Frame::new(seq, 1_000_000_000 + seq * 100_000_000, "bench", cloud);
        frame.topic = "/bench/points".into();
        Ok(Some(frame))
    }

    fn len_hint(&self) -> Option<u64> {
        (self.frames != 0).then_some(self.frames)
    }
}
