//! A pipeline split across processes on loopback: one source process, two
//! workers and a collector, each a `lidarflow run` of the files in
//! `pipelines/distributed/`. One worker is killed while it holds a frame; the
//! collector's MCAP must still equal, message for message, what the same stages
//! write in a single process.
#![cfg(feature = "zenoh")]

mod common;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use lidarflow::io::zenoh_io::open_session;
use lidarflow::pipeline::{BuildContext, PipelineFile};
use lidarflow::RunOptions;
use zenoh::Wait;

const FRAMES: usize = 16;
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

#[test]
fn a_worker_killed_mid_run_loses_no_frame() {
    let dir = tempfile::tempdir().unwrap();
    let (p_queue, p_collector) = (common::free_port(), common::free_port());
    let job = format!("lidarflow-test/{}", std::process::id());
    let queue = format!("\"tcp/127.0.0.1:{p_queue}\"");
    let collector = format!("\"tcp/127.0.0.1:{p_collector}\"");
    let output = dir.path().join("distributed.mcap");
    let deadline = Instant::now() + Duration::from_secs(120);
    let (tx, rx) = mpsc::channel();
    let job_set = |node: &str| format!("{node}.job={job}");

    let mut procs = Processes(Vec::new());
    let collector_sets = [
        job_set("source"),
        format!("source.listen=[{collector}]"),
        format!("source.connect=[{queue}]"),
        format!("sink.path={}", output.display()),
    ];
    procs.0.push((
        "collector",
        start("collector", "collector", &collector_sets, tx.clone()),
    ));
    let mut source_sets: Vec<String> = DRIVE.iter().map(|s| s.to_string()).collect();
    source_sets.extend([
        job_set("sink"),
        format!("sink.listen=[{queue}]"),
        "sink.window=6".into(),
    ]);
    procs
        .0
        .push(("source", start("source", "source", &source_sets, tx.clone())));

    // Watch the dispatcher's assignment notices; subscribe before any worker exists.
    let session = open_session("peer", &[format!("tcp/127.0.0.1:{p_queue}")], &[], false).unwrap();
    let (assigned_tx, assigned) = mpsc::channel::<String>();
    let _sub = session
        .declare_subscriber(format!("{job}/assigned"))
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

    let worker_sets = [
        job_set("source"),
        job_set("sink"),
        format!("source.connect=[{queue}, {collector}]"),
        format!("sink.connect=[{collector}]"),
    ];
    for name in ["worker-a", "worker-b"] {
        procs.0.push((name, start(name, "worker", &worker_sets, tx.clone())));
    }
    drop(tx);

    // Each worker's id is in its log.
    let mut log = Vec::new();
    let mut worker_ids = std::collections::HashMap::new();
    while worker_ids.len() < 2 {
        let (name, line) = rx.recv_timeout(deadline - Instant::now()).expect("workers start");
        if line.contains("joining job") {
            let id = line.split("worker ").nth(1).and_then(|r| r.split(':').next()).unwrap();
            worker_ids.insert(id.to_string(), name.clone());
        }
        log.push(format!("{name}: {line}"));
    }
    // Kill the worker handed the second frame, at once: it is processing that
    // frame, which dies with it.
    let mut notice = String::new();
    for _ in 0..2 {
        notice = assigned
            .recv_timeout(deadline - Instant::now())
            .expect("frames are handed out");
    }
    let victim = notice.split_whitespace().nth(1).unwrap().to_string();
    let victim_name = worker_ids[&victim].clone();
    let survivor_name = if victim_name == "worker-a" {
        "worker-b"
    } else {
        "worker-a"
    };
    procs.get(&victim_name).kill().unwrap();
    procs.get(&victim_name).wait().unwrap();

    wait(procs.get("collector"), "collector", deadline);
    wait(procs.get("source"), "source", deadline);
    wait(procs.get(survivor_name), "surviving worker", deadline);
    let log: Vec<String> = log
        .into_iter()
        .chain(rx.try_iter().map(|(p, l)| format!("{p}: {l}")))
        .collect();
    let log_text = log.join("\n");
    assert!(
        log_text.contains(&format!("worker {victim} is gone holding tickets")),
        "the collector noticed the death:\n{log_text}"
    );
    assert!(log_text.contains("asked again for tickets"), "{log_text}");

    let reference = dir.path().join("single.mcap");
    single_process_reference(&reference);
    let got = messages(&output);
    let want = messages(&reference);
    let labels = |m: &[(String, u64, Vec<u8>)]| m.iter().filter(|(t, _, _)| t == "/lidarflow/labels").count();
    assert_eq!(labels(&want), FRAMES);
    assert_eq!(labels(&got), FRAMES, "every frame exactly once");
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
