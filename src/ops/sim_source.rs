//! `sim-source`: the simulated drive log ([`Simulator`]) as a pipeline source,
//! lidarflow's built-in default input.

use super::pace::Pace;
use super::{OpSpec, ParamDefault, ParamKind, ParamSpec};
use crate::error::Result;
use crate::frame::{ClassTable, Frame};
use crate::runtime::{NodeBody, Role, Source, StopHandle};
use crate::sim::{Sensor, SimConfig, Simulator};
use crate::weak_labels::LabelCount;

pub(super) const SPEC: OpSpec = OpSpec {
    name: "sim-source",
    role: Role::Source,
    summary: "A simulated urban drive (HDL-64E-like by default) with per-point truth, boxes, ego pose and weak labels; deterministic for a seed.",
    params: &[
        ParamSpec { name: "frames", kind: ParamKind::Int { min: 1, max: 1_000_000 }, default: ParamDefault::Value("100"), doc: "frames in the drive (10 Hz)" },
        ParamSpec { name: "seed", kind: ParamKind::Int { min: 0, max: i64::MAX }, default: ParamDefault::Value("0"), doc: "seed of the scene and the sensor noise" },
        ParamSpec { name: "labels_per_frame", kind: ParamKind::Str, default: ParamDefault::Value("\"20\""), doc: "weak labels per frame: a count (20, 50, 100, 200) or a share (0.1%)" },
        ParamSpec { name: "sensor", kind: ParamKind::Choice(&["hdl64", "vlp32", "os128"]), default: ParamDefault::Value("\"hdl64\""), doc: "sensor preset" },
        ParamSpec { name: "rate", kind: ParamKind::Float { min: 0.0, max: 1000.0 }, default: ParamDefault::Value("0.0"), doc: "0 = as fast as possible, 1.0 = real time (10 Hz)" },
    ],
    replicable: false,
    build: |p, ctx| {
        let config = SimConfig {
            seed: p.int("seed") as u64,
            frames: p.int("frames") as u64,
            sensor: Sensor::preset(p.str("sensor")).expect("checked choice"),
            labels: LabelCount::parse(p.str("labels_per_frame"))?,
            ..SimConfig::default()
        };
        Ok(NodeBody::Source(Box::new(SimSource::new(config, &ctx.classes, p.float("rate")))))
    },
};

/// The simulator as a pipeline source.
pub struct SimSource {
    sim: Simulator,
    next: u64,
    pace: Pace,
}

impl SimSource {
    /// A source of `config.frames` frames; `rate` 1.0 = real time, 0 = as fast as possible.
    pub fn new(config: SimConfig, classes: &ClassTable, rate: f64) -> Self {
        Self {
            sim: Simulator::new(config, classes),
            next: 0,
            pace: Pace::new(rate),
        }
    }
}

impl Source for SimSource {
    fn next(&mut self, stop: &StopHandle) -> Result<Option<Frame>> {
        if self.next >= self.sim.config().frames {
            return Ok(None);
        }
        self.pace
            .wait(self.next as f64 / self.sim.config().rate_hz as f64, stop);
        let frame = self.sim.frame(self.next);
        self.next += 1;
        Ok(Some(frame))
    }

    fn len_hint(&self) -> Option<u64> {
        Some(self.sim.config().frames)
    }
}
