//! A pipeline split across processes on loopback: one source process, workers
//! and a collector, each a `lidarflow run` of the files in
//! `pipelines/distributed/`. A worker is killed while it holds a frame, or the
//! collector is stopped and started again; the output must still equal,
//! message for message, what the same stages write in a single process.
#![cfg(feature = "zenoh")]

mod common;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use lidarflow::io::zenoh_session::open_session;
use lidarflow::pipeline::{BuildContext, PipelineFile};
use lidarflow::RunOptions;
use zenoh::Wait;

const FRAMES: usize = 16;

/// One job at a time: each is four processes, and two cores run one well.
static ONE_JOB: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_job() -> std::sync::MutexGuard<'static, ()> {
    ONE_JOB.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}
/// The drive every run processes: small clouds keep four processes on two cores quick.
const DRIVE: [&str; 3] = ["source.frames=16", "source.sensor=vlp32", "source.seed=3"];

/// `lidarflow run pipelines/distributed/{part}.toml --set ...`, its stderr
/// forwarded line by line to `lines`, tagged with `name`.
fn start(name: &str, part: &str, sets: &[String], lines: mpsc::Sender<(String, String)>) -> Child {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_lidarflow"));
    cmd.arg("run")
        .arg(common::root().join(format!("pipelines/distributed/{part}.toml")))
        .arg("--no-progress");
    for s in sets {
        cmd.args(["--set", s]);
    }
    let mut child = cmd
        .env("RUST_LOG", "info,zenoh=warn")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let name = name.to_string();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(|l| l.ok()) {
            let _ = lines.send((name.clone(), line));
        }
    });
    child
}

fn wait(child: &mut Child, what: &str, deadline: Instant) {
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            assert!(status.success(), "{what} exited with {status}");
            return;
        }
        assert!(Instant::now() < deadline, "{what} did not finish in time");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// (topic, log time, data) of every message, in file order.
fn messages(path: &Path) -> Vec<(String, u64, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.topic.clone(), m.log_time, m.data.into_owned())
        })
        .collect()
}

/// The same drive through the same stages in one process (`single.toml`).
fn single_process_reference(path: &Path) {
    let mut file = PipelineFile::load(&common::root().join("pipelines/distributed/single.toml")).unwrap();
    for s in DRIVE {
        file.set(s).unwrap();
    }
    file.set(&format!("sink.path={}", path.display())).unwrap();
    let report = file
        .build(&BuildContext::default())
        .unwrap()
        .run(&RunOptions {
            progress: false,
            ..RunOptions::default()
        })
        .unwrap();
    assert!(report.error.is_none(), "{:?}", report.error);
}

/// Child processes, killed if the test fails before they end.
struct Processes(Vec<(&'static str, Child)>);

impl Processes {
    fn get(&mut self, name: &str) -> &mut Child {
        &mut self.0.iter_mut().find(|(n, _)| *n == name).expect("started").1
    }
}

impl Drop for Processes {
    fn drop(&mut self) {
        for (_, child) in &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// One distributed job on loopback: its ports, key root, processes and logs.
struct Job {
    queue: String,
    collector: String,
    key: String,
    deadline: Instant,
    procs: Processes,
    lines: mpsc::Sender<(String, String)>,
    log: mpsc::Receiver<(String, String)>,
    _session: zenoh::Session,
    _sub: zenoh::pubsub::Subscriber<()>,
    assigned: mpsc::Receiver<String>,
}

impl Job {
    /// Start the source process, and watch its assignment notices before any
    /// worker exists.
    fn start(name: &str) -> Self {
        let p_queue = common::free_port();
        let key = format!("lidarflow-test/{}/{name}", std::process::id());
        let (lines, log) = mpsc::channel();
        let mut source_sets: Vec<String> = DRIVE.iter().map(|s| s.to_string()).collect();
        source_sets.extend([
            format!("sink.job={key}"),
            format!("sink.listen=[\"tcp/127.0.0.1:{p_queue}\"]"),
            "sink.window=6".into(),
        ]);
        let procs = Processes(vec![("source", start("source", "source", &source_sets, lines.clone()))]);
        let deadline = Instant::now() + Duration::from_secs(120);
        let session = open_session("peer", &[format!("tcp/127.0.0.1:{p_queue}")], &[], false).unwrap();
        let (assigned_tx, assigned) = mpsc::channel::<String>();
        let sub = session
            .declare_subscriber(format!("{key}/assigned"))
            .callback(move |s| {
                let _ = assigned_tx.send(s.payload().try_to_string().unwrap().into_owned());
            })
            .wait()
            .unwrap();
        while session.info().peers_zid().wait().next().is_none() {
            assert!(Instant::now() < deadline, "the source process never listened");
            std::thread::sleep(Duration::from_millis(20));
        }
        std::thread::sleep(Duration::from_millis(300));
        Self {
            queue: format!("\"tcp/127.0.0.1:{p_queue}\""),
            collector: format!("\"tcp/127.0.0.1:{}\"", common::free_port()),
            key,
            deadline,
            procs,
            lines,
            log,
            _session: session,
            _sub: sub,
            assigned,
        }
    }

    fn collector(&mut self, name: &'static str, output: &Path) {
        let sets = [
            format!("source.job={}", self.key),
            format!("source.listen=[{}]", self.collector),
            format!("source.connect=[{}]", self.queue),
            format!("sink.path={}", output.display()),
        ];
        self.procs
            .0
            .push((name, start(name, "collector", &sets, self.lines.clone())));
    }

    fn worker(&mut self, name: &'static str) {
        let sets = [
            format!("source.job={}", self.key),
            format!("sink.job={}", self.key),
            format!("source.connect=[{}, {}]", self.queue, self.collector),
            format!("sink.connect=[{}]", self.collector),
        ];
        self.procs
            .0
            .push((name, start(name, "worker", &sets, self.lines.clone())));
    }

    /// The worker id of the `n`-th assignment notice from now on (1-based).
    fn nth_assignment(&self, n: usize) -> String {
        let mut notice = String::new();
        for _ in 0..n {
            notice = self
                .assigned
                .recv_timeout(self.deadline - Instant::now())
                .expect("frames are handed out");
        }
        notice.split_whitespace().nth(1).unwrap().to_string()
    }

    /// Wait for process `name` to end well; on a failure or a timeout, show every log line.
    fn wait(&mut self, name: &str) {
        let deadline = self.deadline;
        let child = self.procs.get(name);
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| wait(child, name, deadline)));
        if let Err(panic) = outcome {
            let what = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            panic!("{what}\n{}", self.log_text());
        }
    }

    /// Every log line so far, `name: line`.
    fn log_text(&self) -> String {
        self.log
            .try_iter()
            .map(|(p, l)| format!("{p}: {l}"))
            .collect::<Vec<_>>()
            .join("\n")
    }
}

/// Assert `got`, the labelled clouds and boxes of the job's output files in
/// order, equals the single-process run message for message.
fn assert_same_as_single_process(got: &[(String, u64, Vec<u8>)], dir: &Path) {
    let reference = dir.join("single.mcap");
    single_process_reference(&reference);
    let want = messages(&reference);
    let labels = |m: &[(String, u64, Vec<u8>)]| m.iter().filter(|(t, _, _)| t == "/lidarflow/labels").count();
    assert_eq!(labels(&want), FRAMES);
    assert_eq!(labels(got), FRAMES, "every frame exactly once");
    assert_eq!(got.len(), want.len());
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        assert_eq!((&g.0, g.1), (&w.0, w.1), "message {i}: topic and time, in order");
        assert!(
            g.2 == w.2,
            "message {i} on {}: same bytes as the single-process run",
            g.0
        );
    }
}

#[test]
fn a_worker_killed_mid_run_loses_no_frame() {
    let _one = one_job();
    let dir = tempfile::tempdir().unwrap();
    let output = dir.path().join("distributed.mcap");
    let mut job = Job::start("kill");
    job.collector("collector", &output);
    job.worker("worker-a");
    job.worker("worker-b");

    // Each worker's id is in its log.
    let mut log = Vec::new();
    let mut worker_ids = std::collections::HashMap::new();
    while worker_ids.len() < 2 {
        let (name, line) = job
            .log
            .recv_timeout(job.deadline - Instant::now())
            .expect("workers start");
        if line.contains("joining job") {
            let id = line.split("worker ").nth(1).and_then(|r| r.split(':').next()).unwrap();
            worker_ids.insert(id.to_string(), name.clone());
        }
        log.push(format!("{name}: {line}"));
    }
    // Kill the worker handed the second frame, at once: it is processing that
    // frame, which dies with it.
    let victim = job.nth_assignment(2);
    let victim_name = worker_ids[&victim].clone();
    let survivor = if victim_name == "worker-a" {
        "worker-b"
    } else {
        "worker-a"
    };
    job.procs.get(&victim_name).kill().unwrap();
    job.procs.get(&victim_name).wait().unwrap();

    job.wait("collector");
    job.wait("source");
    job.wait(survivor);
    let log_text = log.join("\n") + "\n" + &job.log_text();
    assert!(
        log_text.contains(&format!("worker {victim} is gone holding tickets")),
        "the collector noticed the death:\n{log_text}"
    );
    assert!(log_text.contains("asked again for tickets"), "{log_text}");
    assert_same_as_single_process(&messages(&output), dir.path());
}

#[test]
fn a_collector_stopped_mid_run_and_started_again_resumes_where_it_stopped() {
    let _one = one_job();
    let dir = tempfile::tempdir().unwrap();
    let (first, second) = (dir.path().join("first.mcap"), dir.path().join("second.mcap"));
    let mut job = Job::start("restart");
    job.collector("collector-1", &first);
    job.worker("worker");
    // The dispatcher holds at most `window` (6) frames until the collector confirms
    // them, so an 8th hand-out means the first collector has taken at least two:
    // no guess about how many frames the worker's stages hold in flight.
    job.nth_assignment(8);
    // Ctrl-C: the first collector finishes its file with what it has written.
    let pid = job.procs.get("collector-1").id().to_string();
    assert!(Command::new("kill").args(["-INT", &pid]).status().unwrap().success());
    let status = job.procs.get("collector-1").wait().unwrap();
    assert_eq!(status.code(), Some(130), "stopped by Ctrl-C, outputs finished");
    job.collector("collector-2", &second);
    job.wait("collector-2");
    job.wait("source");
    job.wait("worker");

    let log_text = job.log_text();
    assert!(
        log_text.contains("written by an earlier collector; starting there"),
        "{log_text}"
    );
    let (a, b) = (messages(&first), messages(&second));
    assert!(
        !a.is_empty() && !b.is_empty(),
        "both collectors wrote frames:\n{log_text}"
    );
    let both: Vec<_> = a.into_iter().chain(b).collect();
    assert_same_as_single_process(&both, dir.path());
}

/// (topic, log time, data) of every message up to where the file ends or is
/// damaged: the file of a killed process has no summary, and may end mid-chunk.
fn messages_written(path: &Path) -> Vec<(String, u64, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map_while(|m| m.ok())
        .map(|m| (m.channel.topic.clone(), m.log_time, m.data.into_owned()))
        .collect()
}

#[test]
fn a_collector_killed_mid_run_loses_no_frame_it_confirmed() {
    let _one = one_job();
    let dir = tempfile::tempdir().unwrap();
    let (first, second) = (dir.path().join("first.mcap"), dir.path().join("second.mcap"));
    let mut job = Job::start("sigkill");
    job.collector("collector-1", &first);
    job.worker("worker");
    // As in the Ctrl-C test: an 8th hand-out means the first collector confirmed two frames.
    job.nth_assignment(8);
    // SIGKILL: no summary, no footer, frames still queued inside the process are gone.
    job.procs.get("collector-1").kill().unwrap();
    job.procs.get("collector-1").wait().unwrap();
    job.collector("collector-2", &second);
    job.wait("collector-2");
    job.wait("source");
    job.wait("worker");

    let log_text = job.log_text();
    let (a, b) = (messages_written(&first), messages_written(&second));
    assert!(
        !a.is_empty(),
        "the killed collector's file holds what it confirmed:\n{log_text}"
    );
    // What the killed collector wrote is still readable, by lidarflow inspect too.
    let inspect = Command::new(env!("CARGO_BIN_EXE_lidarflow"))
        .arg("inspect")
        .arg(&first)
        .output()
        .unwrap();
    assert!(inspect.status.success(), "{}", String::from_utf8_lossy(&inspect.stderr));
    assert!(String::from_utf8_lossy(&inspect.stdout).contains("/lidarflow/labels"));
    // A frame written in the instant between its flush and its confirmation is in
    // both files; the second collector's copy is then its first, in order.
    let repeated = b.iter().take_while(|m| a.contains(m)).count();
    assert!(
        b[repeated..].iter().all(|m| !a.contains(m)),
        "repeats only where the files meet"
    );
    let both: Vec<_> = a.into_iter().chain(b.into_iter().skip(repeated)).collect();
    assert_same_as_single_process(&both, dir.path());
}

#[test]
fn results_that_do_not_decode_are_dropped_and_the_job_completes() {
    let _one = one_job();
    use prost::Message as _;
    let dir = tempfile::tempdir().unwrap();
    let output = dir.path().join("distributed.mcap");
    let mut job = Job::start("corrupt");
    job.collector("collector", &output);
    job.worker("worker");
    job.nth_assignment(1);
    // Straight to the collector: flipped bytes, and a result for ticket 0 that parses but
    // whose k-NN graph points past its cloud (before decode checked, it would have been
    // written in place of the real frame 0, or made a later stage panic).
    let endpoint = job.collector.trim_matches('"').to_string();
    let session = open_session("peer", &[endpoint], &[], false).unwrap();
    while session.info().peers_zid().wait().next().is_none() {
        assert!(Instant::now() < job.deadline, "the collector never listened");
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut cloud = lidarflow::PointCloud::default();
    for i in 0..3 {
        cloud.push(i as f32, 0.0, 0.0, 0.5);
    }
    let mut bad = lidarflow::Frame::new(0, 0, "velo_link", cloud);
    bad.annotations.knn = Some(lidarflow::frame::KnnGraph {
        k: 1,
        indices: vec![0, 1, 99],
        sq_dists: vec![0.0; 3],
    });
    let lying = lidarflow::dist::codec::encode(&bad, 0, lidarflow::dist::codec::EncodeOptions { knn: true });
    let mut flipped = lying.clone();
    for b in flipped.iter_mut().step_by(3) {
        *b ^= 0xa5;
    }
    assert!(
        lidarflow::dist::codec::EdgeFrame::decode(lying.as_slice()).is_ok(),
        "well-formed protobuf"
    );
    let results = format!("{}/results", job.key);
    for payload in [flipped, lying] {
        session.put(&results, payload).wait().unwrap();
    }

    job.wait("collector");
    job.wait("source");
    job.wait("worker");
    let log_text = job.log_text();
    assert_eq!(
        log_text.matches("that does not decode").count(),
        2,
        "both were dropped:\n{log_text}"
    );
    assert_same_as_single_process(&messages(&output), dir.path());
}

#[test]
fn a_worker_started_before_the_collector_takes_work_only_once_it_reaches_it() {
    let _one = one_job();
    let dir = tempfile::tempdir().unwrap();
    let output = dir.path().join("distributed.mcap");
    let mut job = Job::start("early-worker");
    // The worker's connect to the collector's port fails: nothing listens there yet.
    job.worker("worker");
    std::thread::sleep(Duration::from_millis(1500));
    job.collector("collector", &output);
    job.wait("collector");
    job.wait("source");
    job.wait("worker");
    let log_text = job.log_text();
    assert!(log_text.contains("joined"), "the collector saw the worker:\n{log_text}");
    assert!(
        !log_text.contains("asking for it again"),
        "no result went where no collector was listening:\n{log_text}"
    );
    assert_same_as_single_process(&messages(&output), dir.path());
}
