//! A user's own operator in a pipeline built from code, no pipeline file.
//!
//! `cargo run --release --example custom_operator`
//!
//! The operator keeps the points within a height band (a crude ground and
//! overhang filter) and records how many it removed; it runs as two replicas,
//! and the runtime still delivers frames to the sink in sequence order.

use lidarflow::ops::BenchSource;
use lidarflow::{Frame, Operator, Pipeline, PointCloud, Result, RunOptions, Sink};

/// Keeps points with `min_z <= z <= max_z`.
struct HeightBand {
    min_z: f32,
    max_z: f32,
}

impl Operator for HeightBand {
    fn process(&mut self, mut frame: Frame) -> Result<Frame> {
        let p = &frame.points;
        let mut kept = PointCloud::with_capacity(p.len());
        for i in 0..p.len() {
            if (self.min_z..=self.max_z).contains(&p.z[i]) {
                kept.push(p.x[i], p.y[i], p.z[i], p.intensity[i]);
            }
        }
        tracing::debug!("frame {}: kept {} of {} points", frame.seq, kept.len(), p.len());
        frame.points = kept;
        frame.layout = lidarflow::frame::InputLayout::identity(frame.points.len());
        Ok(frame)
    }
}

/// Prints one line per frame.
struct Print;

impl Sink for Print {
    fn write(&mut self, frame: &Frame) -> Result<()> {
        println!("frame {:>3}: {:>6} points", frame.seq, frame.len());
        Ok(())
    }
    fn finish(&mut self) -> Result<()> {
        println!("done");
        Ok(())
    }
}

fn main() -> Result<()> {
    let mut pipeline = Pipeline::new("custom");
    pipeline.source("source", BenchSource::new(10, 50_000));
    pipeline
        .operator("band", "source", || {
            Ok(HeightBand {
                min_z: -1.0,
                max_z: 1.0,
            })
        })
        .replicas(2);
    pipeline.sink("print", "band", Print);
    let report = pipeline.run(&RunOptions::default())?.into_result()?;
    print!("{}", report.table());
    Ok(())
}
