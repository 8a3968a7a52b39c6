//! The runtime's own cost: frames through N no-op stages, against calling the
//! same stages in a plain loop.
//!
//! Frames are recycled (the sink hands each one back to the source), so the
//! measurement holds no allocation or generation of points: what is left is
//! the cost of channels, threads, wake-ups and bookkeeping per frame per hop.

use std::sync::Arc;
use std::time::Instant;

use crossbeam_channel::{Receiver, Sender};

use super::{median, process_cpu_time};
use lidarflow::error::Result;
use lidarflow::frame::Frame;
use lidarflow::ops::{synthetic_cloud, Identity};
use lidarflow::runtime::{Operator, Pipeline, RunOptions, Sink, Source, StopHandle};

/// Settings of the runtime benchmark.
#[derive(Debug, Clone, Copy)]
pub struct RuntimeBench {
    /// Frames per measured run.
    pub frames: u64,
    /// Points per frame.
    pub points: usize,
    /// No-op stages between source and sink.
    pub stages: usize,
    /// Runs per configuration (the median is reported).
    pub runs: usize,
}

/// Wall and CPU time per frame of one configuration.
#[derive(Debug, Clone, Copy, Default)]
pub struct Timing {
    /// Wall-clock time per frame, µs.
    pub wall_us: f64,
    /// Process CPU time per frame, µs (all threads).
    pub cpu_us: f64,
}

/// What the runtime benchmark measured.
#[derive(Debug, Clone, Copy)]
pub struct RuntimeFigures {
    /// The settings.
    pub bench: RuntimeBench,
    /// Source straight into sink.
    pub direct: Timing,
    /// Through `stages` identity stages.
    pub staged: Timing,
    /// The same stages called in a loop on one thread, per frame (all stages).
    pub loop_us: f64,
}

impl RuntimeFigures {
    /// Runtime wall time per frame per hop, µs.
    pub fn hop_wall_us(&self) -> f64 {
        (self.staged.wall_us - self.direct.wall_us) / self.bench.stages as f64
    }
    /// Runtime CPU time per frame per hop, µs.
    pub fn hop_cpu_us(&self) -> f64 {
        (self.staged.cpu_us - self.direct.cpu_us) / self.bench.stages as f64
    }
    /// A plain function call per frame per stage, µs.
    pub fn call_us(&self) -> f64 {
        self.loop_us / self.bench.stages as f64
    }

    /// The figures as a text report.
    pub fn report(&self) -> String {
        let b = self.bench;
        format!(
            "runtime: {} frames of {} points, {} identity stages, median of {} runs\n\
             {:<34} {:>12} {:>12}\n\
             {:<34} {:>12.2} {:>12.2}\n\
             {:<34} {:>12.2} {:>12.2}\n\
             {:<34} {:>12.2} {:>12.2}\n\
             {:<34} {:>12.4}\n\
             runtime cost per hop: {:.2} µs wall, {:.2} µs CPU ({:.0}x a direct call, goal < 20 µs)\n",
            b.frames,
            b.points,
            b.stages,
            b.runs,
            "",
            "wall µs/fr",
            "cpu µs/fr",
            "source -> sink",
            self.direct.wall_us,
            self.direct.cpu_us,
            format!("source -> {} stages -> sink", b.stages),
            self.staged.wall_us,
            self.staged.cpu_us,
            "per hop",
            self.hop_wall_us(),
            self.hop_cpu_us(),
            "plain loop, per stage call",
            self.call_us(),
            self.hop_wall_us(),
            self.hop_cpu_us(),
            self.hop_cpu_us() / self.call_us().max(1e-6),
        )
    }
}

/// Hands out recycled frames, renumbered.
struct PoolSource {
    back: Receiver<Frame>,
    remaining: u64,
    seq: u64,
}

impl Source for PoolSource {
    fn next(&mut self, stop: &StopHandle) -> Result<Option<Frame>> {
        if self.remaining == 0 || stop.is_stopped() {
            return Ok(None);
        }
        let Ok(mut frame) = self.back.recv() else {
            return Ok(None);
        };
        self.remaining -= 1;
        frame.seq = self.seq;
        self.seq += 1;
        Ok(Some(frame))
    }
}

/// Sends each frame back to the source.
struct RecycleSink {
    back: Sender<Frame>,
}

impl Sink for RecycleSink {
    fn write(&mut self, _: &Frame) -> Result<()> {
        Ok(())
    }
    fn consume(&mut self, frame: Arc<Frame>) -> Result<()> {
        if let Ok(frame) = Arc::try_unwrap(frame) {
            let _ = self.back.send(frame);
        }
        Ok(())
    }
    fn finish(&mut self) -> Result<()> {
        Ok(())
    }
}

fn pool(frames: usize, points: usize) -> (Sender<Frame>, Receiver<Frame>) {
    let (tx, rx) = crossbeam_channel::unbounded();
    for i in 0..frames {
        tx.send(Frame::new(i as u64, 0, "bench", synthetic_cloud(points, i as u64)))
            .unwrap();
    }
    (tx, rx)
}

/// Enough frames in circulation to fill every queue of the pipeline.
fn in_flight(stages: usize) -> usize {
    4 * (stages + 1) + 4
}

fn run_pipeline(b: &RuntimeBench, stages: usize) -> Result<Timing> {
    let (tx, rx) = pool(in_flight(stages), b.points);
    let mut p = Pipeline::new("bench-runtime");
    p.source(
        "source",
        PoolSource {
            back: rx,
            remaining: b.frames,
            seq: 0,
        },
    );
    let mut last = "source".to_string();
    for s in 0..stages {
        let id = format!("stage{s}");
        p.operator(&id, &last, || Ok(Identity));
        last = id;
    }
    p.sink("sink", &last, RecycleSink { back: tx });
    let (cpu0, wall0) = (process_cpu_time(), Instant::now());
    p.run(&RunOptions::default())?.into_result()?;
    let (wall, cpu) = (wall0.elapsed(), process_cpu_time() - cpu0);
    Ok(Timing {
        wall_us: wall.as_secs_f64() * 1e6 / b.frames as f64,
        cpu_us: cpu.as_secs_f64() * 1e6 / b.frames as f64,
    })
}

fn run_loop(b: &RuntimeBench) -> Result<f64> {
    let mut stages: Vec<Box<dyn Operator>> = (0..b.stages).map(|_| Box::new(Identity) as Box<dyn Operator>).collect();
    let mut frames: Vec<Frame> = pool(4, b.points).1.try_iter().collect();
    let began = Instant::now();
    for i in 0..b.frames {
        let mut frame = frames.pop().unwrap();
        frame.seq = i;
        for stage in stages.iter_mut() {
            frame = stage.process(frame)?;
        }
        frames.insert(0, std::hint::black_box(frame));
    }
    Ok(began.elapsed().as_secs_f64() * 1e6 / b.frames as f64)
}

/// Run the benchmark.
pub fn run(b: RuntimeBench) -> Result<RuntimeFigures> {
    let mut direct = (Vec::new(), Vec::new());
    let mut staged = (Vec::new(), Vec::new());
    let mut looped = Vec::new();
    for _ in 0..b.runs {
        let t = run_pipeline(&b, 0)?;
        direct.0.push(t.wall_us);
        direct.1.push(t.cpu_us);
        let t = run_pipeline(&b, b.stages)?;
        staged.0.push(t.wall_us);
        staged.1.push(t.cpu_us);
        looped.push(run_loop(&b)?);
    }
    Ok(RuntimeFigures {
        bench: b,
        direct: Timing {
            wall_us: median(direct.0),
            cpu_us: median(direct.1),
        },
        staged: Timing {
            wall_us: median(staged.0),
            cpu_us: median(staged.1),
        },
        loop_us: median(looped),
    })
}
