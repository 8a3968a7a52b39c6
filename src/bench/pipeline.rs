//! `lidarflow bench pipeline`: frames per second of a whole pipeline file
//! (`pipelines/replay.toml` by default: every stage, MCAP and Rerun out) on a
//! simulated HDL-64 drive, on the KITTI sweeps and on logs given, with the
//! per-stage table and how many cores the run kept busy, against the sensor's
//! 10 Hz. Wall time includes start-up (the model's loading among it), so a
//! short drive understates the steady rate; the slowest stage's time per frame
//! says what bounds it.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::process_cpu_time;
use lidarflow::error::{Error, Result};
use lidarflow::io::drive_log::DriveLogWriter;
use lidarflow::pipeline::{BuildContext, PipelineFile};
use lidarflow::runtime::{RunOptions, RunReport};
use lidarflow::sim::{SimConfig, Simulator};
use lidarflow::weak_labels::LabelCount;
use lidarflow::ClassTable;

/// The sensor's rate the pipeline has to keep up with.
const SENSOR_HZ: f64 = 10.0;

/// Seed of the simulated drive: one no tuning or training used.
const SIM_SEED: u64 = 300;

/// What to measure.
#[derive(Debug, Clone)]
pub struct PipelineBench {
    /// The pipeline file; its `source` reads an MCAP log (`path`) and its `sink` writes one.
    pub pipeline: PathBuf,
    /// Drive logs to run it on; none: a simulated HDL-64 drive of `frames` frames.
    pub logs: Vec<PathBuf>,
    /// Frames of the simulated drive, and of the KITTI drive (its sweeps in turn).
    pub frames: u64,
    /// KITTI velodyne `.bin` sweeps, made into a drive log of `frames` frames.
    pub kitti: Vec<PathBuf>,
}

/// One input's run.
struct Measured {
    input: String,
    frames: u64,
    report: RunReport,
    cores: f64,
}

impl Measured {
    fn summary(&self) -> String {
        let fps = self.frames as f64 / self.report.wall_s;
        let slowest = self
            .report
            .nodes
            .iter()
            .max_by(|a, b| a.busy_s.total_cmp(&b.busy_s))
            .map(|n| {
                format!(
                    "; slowest stage {} ({}) {:.1} ms per frame",
                    n.id,
                    n.op,
                    1e3 * n.busy_s / n.frames_in.max(n.frames_out).max(1) as f64
                )
            })
            .unwrap_or_default();
        format!(
            "{}: {} frames in {:.2} s, {:.2} frames/s ({:.2}× the sensor's {SENSOR_HZ} Hz), {:.2} cores busy{slowest}\n{}",
            self.input,
            self.frames,
            self.report.wall_s,
            fps,
            fps / SENSOR_HZ,
            self.cores,
            self.report.table()
        )
    }
}

/// Write a simulated HDL-64 drive of `frames` frames to `out`.
fn simulated_drive(frames: u64, out: &Path) -> Result<()> {
    let classes = Arc::new(ClassTable::default());
    let config = SimConfig {
        seed: SIM_SEED,
        frames,
        labels: LabelCount::Count(20),
        ..Default::default()
    };
    let sim = Simulator::new(config, &classes);
    let mut log = DriveLogWriter::create(out, "/sim", classes)?;
    for k in 0..frames {
        log.write(&sim.frame(k))?;
    }
    log.finish()
}

/// Make a KITTI drive of `frames` frames from `sweeps` (each in turn) with `convert kitti`.
fn kitti_drive(sweeps: &[PathBuf], frames: u64, dir: &Path, out: &Path) -> Result<()> {
    let velodyne = dir.join("kitti").join("velodyne");
    std::fs::create_dir_all(&velodyne).map_err(|e| Error::file(&velodyne, e))?;
    for k in 0..frames as usize {
        let from = &sweeps[k % sweeps.len()];
        let to = velodyne.join(format!("{k:06}.bin"));
        std::fs::copy(from, &to).map_err(|e| Error::file(from, e))?;
    }
    lidarflow::convert::kitti::convert(&dir.join("kitti"), out, LabelCount::Count(20), 0)?;
    Ok(())
}

/// Run the pipeline on `log`, its outputs into `dir`.
fn measure(b: &PipelineBench, input: String, log: &Path, dir: &Path) -> Result<Measured> {
    let mut file = PipelineFile::load(&b.pipeline)?;
    let mut sets = vec![
        format!("source.path={}", log.display()),
        format!("sink.path={}", dir.join("out.mcap").display()),
    ];
    if file.node_ids().iter().any(|id| id == "rerun") {
        sets.push(format!("rerun.save={}", dir.join("out.rrd").display()));
    }
    for s in &sets {
        file.set(s)
            .map_err(|e| Error::msg(format!("{}: --set {s}: {e}", b.pipeline.display())))?;
    }
    let pipeline = file.build(&BuildContext::default())?;
    let cpu = process_cpu_time();
    let report = pipeline
        .run(&RunOptions {
            stop: Default::default(),
            progress: false,
            status: None,
        })?
        .into_result()?;
    let cores = (process_cpu_time() - cpu).as_secs_f64() / report.wall_s;
    let frames = report.node("source").map_or(0, |n| n.frames_out);
    Ok(Measured {
        input,
        frames,
        report,
        cores,
    })
}

/// Run the benchmark; the report it prints.
pub fn run(b: &PipelineBench) -> Result<String> {
    let dir = std::env::temp_dir().join(format!("lidarflow-bench-pipeline-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| Error::file(&dir, e))?;
    let result = (|| {
        let mut inputs: Vec<(String, PathBuf)> = b.logs.iter().map(|l| (l.display().to_string(), l.clone())).collect();
        if inputs.is_empty() {
            let log = dir.join("sim.mcap");
            simulated_drive(b.frames, &log)?;
            inputs.push((
                format!("simulated HDL-64 drive (seed {SIM_SEED}, ~107k points a frame)"),
                log,
            ));
        }
        if !b.kitti.is_empty() {
            let log = dir.join("kitti.mcap");
            kitti_drive(&b.kitti, b.frames, &dir, &log)?;
            let names: Vec<String> = b
                .kitti
                .iter()
                .map(|p| p.file_name().unwrap_or_default().to_string_lossy().into_owned())
                .collect();
            inputs.push((format!("KITTI sweeps {} in turn", names.join(", ")), log));
        }
        let mut out = format!(
            "pipeline {}, {} threads; wall time includes start-up\n",
            b.pipeline.display(),
            rayon::current_num_threads()
        );
        for (input, log) in inputs {
            out.push_str(&measure(b, input, &log, &dir)?.summary());
        }
        Ok(out)
    })();
    let _ = std::fs::remove_dir_all(&dir);
    result
}
