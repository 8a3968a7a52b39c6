//! `lidarflow bench distributed`: frames/s of the stages in
//! `pipelines/distributed/` split across processes on loopback (one source,
//! N workers, one collector, each a `lidarflow run` child of this process)
//! against the same stages in one process, on the same drive, in the same run.
//! Wall time runs from the first process started to the collector's exit, so
//! process start-up and Zenoh session set-up are included.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use super::free_loopback_port;
use lidarflow::error::{Error, Result};
use lidarflow::pipeline::{BuildContext, PipelineFile};
use lidarflow::runtime::RunOptions;

const PARTS: [(&str, &str); 4] = [
    ("source", include_str!("../../pipelines/distributed/source.toml")),
    ("worker", include_str!("../../pipelines/distributed/worker.toml")),
    ("collector", include_str!("../../pipelines/distributed/collector.toml")),
    ("single", include_str!("../../pipelines/distributed/single.toml")),
];

/// What to measure.
#[derive(Debug, Clone)]
pub struct DistributedBench {
    /// Frames of the simulated drive.
    pub frames: u64,
    /// Worker counts to measure.
    pub workers: Vec<usize>,
    /// Simulated sensor preset.
    pub sensor: String,
}

struct Run {
    dir: PathBuf,
    children: Vec<(String, Child)>,
}

impl Run {
    fn start(&mut self, name: &str, part: &str, sets: &[String]) -> Result<()> {
        let log = self.dir.join(format!("{name}.log"));
        let stderr = std::fs::File::create(&log).map_err(|e| Error::file(&log, e))?;
        let exe = std::env::current_exe().map_err(|e| Error::msg(format!("cannot find this executable: {e}")))?;
        let mut cmd = Command::new(exe);
        cmd.arg("run")
            .arg(self.dir.join(format!("{part}.toml")))
            .arg("--no-progress");
        for s in sets {
            cmd.args(["--set", s]);
        }
        let child = cmd
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .map_err(|e| Error::msg(format!("cannot start {name}: {e}")))?;
        self.children.push((name.to_string(), child));
        Ok(())
    }

    /// Wait for every child; an error carries the failing one's log.
    fn wait_all(&mut self, timeout: Duration) -> Result<()> {
        let deadline = Instant::now() + timeout;
        for (name, child) in &mut self.children {
            loop {
                if let Some(status) = child.try_wait().map_err(|e| Error::msg(e.to_string()))? {
                    if !status.success() {
                        let log = std::fs::read_to_string(self.dir.join(format!("{name}.log"))).unwrap_or_default();
                        return Err(Error::msg(format!("{name} exited with {status}:\n{log}")));
                    }
                    break;
                }
                if Instant::now() > deadline {
                    return Err(Error::msg(format!("{name} did not finish within {timeout:?}")));
                }
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        Ok(())
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        for (_, child) in &mut self.children {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Labelled-cloud messages in an output MCAP.
fn labelled_frames(path: &Path) -> Result<usize> {
    let bytes = std::fs::read(path).map_err(|e| Error::file(path, e))?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| Error::msg(format!("{}: {e}", path.display())))?;
    let mut n = 0;
    for m in stream {
        let m = m.map_err(|e| Error::msg(format!("{}: {e}", path.display())))?;
        n += usize::from(m.channel.topic == "/lidarflow/labels");
    }
    Ok(n)
}

fn distributed(b: &DistributedBench, dir: &Path, workers: usize) -> Result<f64> {
    let (p_queue, p_collector) = (free_loopback_port()?, free_loopback_port()?);
    let job = format!("lidarflow-bench/{}/{workers}", std::process::id());
    let queue = format!("\"tcp/127.0.0.1:{p_queue}\"");
    let collector = format!("\"tcp/127.0.0.1:{p_collector}\"");
    let output = dir.join(format!("distributed-{workers}.mcap"));
    let mut run = Run {
        dir: dir.to_path_buf(),
        children: Vec::new(),
    };
    let t0 = Instant::now();
    run.start(
        "collector",
        "collector",
        &[
            format!("source.job={job}"),
            format!("source.listen=[{collector}]"),
            format!("source.connect=[{queue}]"),
            format!("sink.path={}", output.display()),
        ],
    )?;
    run.start(
        "source",
        "source",
        &[
            format!("source.frames={}", b.frames),
            format!("source.sensor={}", b.sensor),
            format!("sink.job={job}"),
            format!("sink.listen=[{queue}]"),
        ],
    )?;
    for w in 0..workers {
        run.start(
            &format!("worker-{w}"),
            "worker",
            &[
                format!("source.job={job}"),
                format!("sink.job={job}"),
                format!("source.connect=[{queue}, {collector}]"),
                format!("sink.connect=[{collector}]"),
            ],
        )?;
    }
    // The collector ends once every frame is written: that is the wall time.
    let collector_done = {
        let (_, child) = &mut run.children[0];
        loop {
            if child.try_wait().map_err(|e| Error::msg(e.to_string()))?.is_some() {
                break t0.elapsed();
            }
            if t0.elapsed() > Duration::from_secs(1800) {
                return Err(Error::msg("the distributed run did not finish within 30 minutes"));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    };
    run.wait_all(Duration::from_secs(60))?;
    let written = labelled_frames(&output)?;
    if written as u64 != b.frames {
        return Err(Error::msg(format!(
            "the collector wrote {written} of {} frames",
            b.frames
        )));
    }
    Ok(collector_done.as_secs_f64())
}

fn single(b: &DistributedBench, dir: &Path) -> Result<f64> {
    let output = dir.join("single.mcap");
    let mut file = PipelineFile::load(&dir.join("single.toml"))?;
    for s in [
        format!("source.frames={}", b.frames),
        format!("source.sensor={}", b.sensor),
        format!("sink.path={}", output.display()),
    ] {
        file.set(&s)?;
    }
    let t0 = Instant::now();
    let report = file.build(&BuildContext::default())?.run(&RunOptions {
        progress: false,
        ..RunOptions::default()
    })?;
    let wall = t0.elapsed().as_secs_f64();
    if let Some(e) = report.error {
        return Err(e);
    }
    let written = labelled_frames(&output)?;
    if written as u64 != b.frames {
        return Err(Error::msg(format!(
            "the single process wrote {written} of {} frames",
            b.frames
        )));
    }
    Ok(wall)
}

/// Run the benchmark; returns the report text.
pub fn run(b: &DistributedBench) -> Result<String> {
    let dir = std::env::temp_dir().join(format!("lidarflow-bench-distributed-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| Error::file(&dir, e))?;
    for (name, text) in PARTS {
        let path = dir.join(format!("{name}.toml"));
        std::fs::write(&path, text).map_err(|e| Error::file(&path, e))?;
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let base = single(b, &dir)?;
    let mut out = format!(
        "distributed: {} simulated {} frames through geometry → expand → MCAP, {cores} cores, Zenoh on loopback\n\
         {:<34} {:>10} {:>10} {:>10}\n\
         {:<34} {:>10.2} {:>10.2} {:>10}\n",
        b.frames,
        b.sensor,
        "",
        "wall s",
        "frames/s",
        "× single",
        "single process (pipeline threads)",
        base,
        b.frames as f64 / base,
        "1.00"
    );
    for &w in &b.workers {
        let wall = distributed(b, &dir, w)?;
        out.push_str(&format!(
            "{:<34} {:>10.2} {:>10.2} {:>10.2}\n",
            format!("{w} worker{} + source + collector", if w == 1 { "" } else { "s" }),
            wall,
            b.frames as f64 / wall,
            base / wall
        ));
    }
    out.push_str("wall time includes starting the processes and their Zenoh sessions\n");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(out)
}
