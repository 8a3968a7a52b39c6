//! Zenoh in and out against an independent peer: the `eclipse-zenoh` Python
//! package publishes ROS 2 clouds on loopback and checks the labelled clouds
//! lidarflow publishes back.
#![cfg(feature = "zenoh")]

mod common;

use std::process::{Command, Stdio};

use lidarflow::pipeline::{BuildContext, PipelineFile};
use lidarflow::{RunOptions, StopHandle};

fn peer(port: u16, frames: u32, first: u32) -> std::process::Child {
    Command::new("python3")
        .arg(common::root().join("tests/python/zenoh_peer.py"))
        .args([port.to_string(), frames.to_string(), first.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn check_peer(child: std::process::Child, frames: u32) {
    let out = child.wait_with_output().unwrap();
    let verdict = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "peer: {verdict} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(verdict.contains(&format!("\"received\": {frames}")), "{verdict}");
}

/// Run `pipeline` in the background while `meanwhile` runs, then stop it; its report, which holds no error.
fn run_while(pipeline: lidarflow::Pipeline, meanwhile: impl FnOnce()) -> lidarflow::RunReport {
    let stop = StopHandle::new();
    let options = RunOptions {
        stop: stop.clone(),
        ..RunOptions::default()
    };
    let runner = std::thread::spawn(move || pipeline.run(&options).unwrap());
    meanwhile();
    stop.stop();
    let report = runner.join().unwrap();
    assert!(report.error.is_none(), "{:?}", report.error);
    report
}

/// zenoh-source → geometry → expand → zenoh-sink, the process's one session connecting to `port`.
fn live_pipeline(port: u16) -> lidarflow::Pipeline {
    let text = format!(
        "[zenoh]\nconnect = \"tcp/127.0.0.1:{port}\"\n\n\
         [[node]]\nid = \"source\"\nop = \"zenoh-source\"\nkey = \"lidarflow-test/points\"\nbuffer = 64\n\n\
         [[node]]\nid = \"geometry\"\nop = \"geometry\"\ninputs = [\"source\"]\n\n\
         [[node]]\nid = \"expand\"\nop = \"expand\"\ninputs = [\"geometry\"]\n\n\
         [[node]]\nid = \"sink\"\nop = \"zenoh-sink\"\ninputs = [\"expand\"]\n"
    );
    PipelineFile::parse(&text, "live-test.toml")
        .unwrap()
        .build(&BuildContext::default())
        .unwrap()
}

#[test]
fn clouds_from_a_python_peer_come_back_labelled() {
    if !common::python_imports("zenoh, mcap_ros2", "eclipse-zenoh") {
        return;
    }
    const FRAMES: u32 = 12;
    let port = common::free_port();
    let child = peer(port, FRAMES, 0);
    std::thread::sleep(std::time::Duration::from_millis(700));
    let pipeline = live_pipeline(port);
    let report = run_while(pipeline, || {
        check_peer(child, FRAMES);
    });
    assert_eq!(
        report.node("source").unwrap().frames_out,
        FRAMES as u64,
        "every published cloud was decoded"
    );
    assert_eq!(report.node("sink").unwrap().frames_in, FRAMES as u64);
}

/// The README's live command as a user types it: one `--set zenoh.connect`
/// (a single string for the list), every stage of `pipelines/live.toml`, and
/// the results reach the peer the clouds came from.
#[test]
fn the_shipped_live_pipeline_answers_the_peer_it_listens_to_with_one_connect() {
    if !common::python_imports("zenoh, mcap_ros2", "eclipse-zenoh") {
        return;
    }
    const FRAMES: u32 = 3;
    let port = common::free_port();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("live.mcap");
    let child = peer(port, FRAMES, 0);
    std::thread::sleep(std::time::Duration::from_millis(700));
    let mut file = PipelineFile::load(&common::root().join("pipelines/live.toml")).unwrap();
    for set in [
        format!("zenoh.connect=tcp/127.0.0.1:{port}"),
        "source.key=lidarflow-test/points".into(),
        format!("sink.path={}", out.display()),
        format!("segment.model={}", common::root().join("models/sim-range-20").display()),
    ] {
        file.set(&set).unwrap();
    }
    let ctx = BuildContext::default();
    let pipeline = file.build(&ctx).unwrap();
    assert_eq!(
        ctx.sessions.len(),
        1,
        "one Zenoh session for the source and the publisher"
    );
    let report = run_while(pipeline, || {
        check_peer(child, FRAMES);
    });
    assert_eq!(report.node("publish").unwrap().frames_in, FRAMES as u64);
    assert_eq!(report.node("sink").unwrap().frames_in, FRAMES as u64);
}

#[test]
fn a_node_that_sets_its_own_endpoint_gets_a_session_of_its_own() {
    let port = common::free_port();
    let text = format!(
        "[zenoh]\nlisten = [\"tcp/127.0.0.1:{port}\"]\n\n\
         [[node]]\nid = \"source\"\nop = \"zenoh-source\"\nkey = \"a\"\n\n\
         [[node]]\nid = \"sink\"\nop = \"zenoh-sink\"\ninputs = [\"source\"]\nlisten = []\n"
    );
    let ctx = BuildContext::default();
    let _pipeline = PipelineFile::parse(&text, "override.toml")
        .unwrap()
        .build(&ctx)
        .unwrap();
    assert_eq!(ctx.sessions.len(), 2);
    let unknown = PipelineFile::parse(
        "[zenoh]\nconect = []\n[[node]]\nid = \"source\"\nop = \"bench-source\"\n",
        "typo.toml",
    )
    .unwrap()
    .resolve()
    .err()
    .expect("an unknown [zenoh] key is refused");
    assert!(unknown.to_string().contains("zenoh.conect"), "{unknown}");
}

#[test]
fn a_peer_that_goes_away_and_comes_back_is_picked_up_again() {
    if !common::python_imports("zenoh, mcap_ros2", "eclipse-zenoh") {
        return;
    }
    let port = common::free_port();
    let first = peer(port, 4, 0);
    std::thread::sleep(std::time::Duration::from_millis(700));
    let pipeline = live_pipeline(port);
    let report = run_while(pipeline, || {
        check_peer(first, 4);
        // The peer is gone; a new one takes its address and publishes frames 4..8.
        std::thread::sleep(std::time::Duration::from_millis(500));
        check_peer(peer(port, 4, 4), 4);
    });
    assert_eq!(
        report.node("source").unwrap().frames_out,
        8,
        "frames from both peers were decoded"
    );
}

#[test]
fn a_sample_that_does_not_decode_is_skipped_and_counted() {
    use zenoh::Wait;
    // Our own publisher listens; the pipeline connects to it.
    let port = common::free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let publisher =
        lidarflow::io::zenoh_session::open_session("peer", &[], std::slice::from_ref(&endpoint), false).unwrap();
    let text = format!(
        "[[node]]\nid = \"source\"\nop = \"zenoh-source\"\nkey = \"lidarflow-test/bad\"\nconnect = [\"{endpoint}\"]\nbuffer = 16\n\n\
         [[node]]\nid = \"sink\"\nop = \"null-sink\"\ninputs = [\"source\"]\n"
    );
    let pipeline = PipelineFile::parse(&text, "bad-sample.toml")
        .unwrap()
        .build(&BuildContext::default())
        .unwrap();
    let report = run_while(pipeline, || {
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
        while publisher.info().peers_zid().wait().next().is_none() {
            assert!(std::time::Instant::now() < deadline, "the pipeline never connected");
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        std::thread::sleep(std::time::Duration::from_millis(500)); // the subscription reaches us
        let mut cloud = lidarflow::PointCloud::default();
        for i in 0..100 {
            cloud.push(i as f32 * 0.1, 1.0, 2.0, 0.5);
        }
        let frame = lidarflow::Frame::new(0, 1_000, "velo_link", cloud);
        let mut good = Vec::new();
        lidarflow::io::labelled::encode_labels(&frame, true, &mut good);
        let key = "lidarflow-test/bad";
        publisher.put(key, good.clone()).wait().unwrap();
        publisher.put(key, vec![0u8, 1, 0, 0, 9, 9, 9]).wait().unwrap(); // a CDR header and nothing after
        publisher.put(key, good.clone()).wait().unwrap();
        publisher.put(key, good).wait().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(800));
    });
    // The live pipeline kept running (run_while checks it ended without an error).
    let source = report.node("source").unwrap();
    assert_eq!(source.frames_out, 3, "the three good clouds");
    assert_eq!(source.failed, 1, "the bad one, counted in the metrics");
    assert_eq!(report.node("sink").unwrap().frames_in, 3);
}

#[test]
fn the_sink_encodes_into_shared_memory_that_a_subscriber_on_this_host_reads_in_place() {
    use zenoh::Wait;
    let port = common::free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let subscriber_session =
        lidarflow::io::zenoh_session::open_session("peer", &[], std::slice::from_ref(&endpoint), false).unwrap();
    let (tx, rx) = crossbeam_channel::unbounded();
    let _subscriber = subscriber_session
        .declare_subscriber("lidarflow-test/shm/labels")
        .callback(move |sample| {
            let payload = sample.payload();
            let points = lidarflow::io::cloud::CloudFormat::Ros2
                .decode(&payload.to_bytes(), &["semantic"])
                .map(|m| m.cloud.points.len());
            let _ = tx.send((payload.as_shm().is_some(), points.ok()));
        })
        .wait()
        .unwrap();
    let text = format!(
        "[[node]]\nid = \"source\"\nop = \"bench-source\"\nframes = 0\npoints = 20000\nrate_hz = 20.0\n\n\
         [[node]]\nid = \"sink\"\nop = \"zenoh-sink\"\ninputs = [\"source\"]\nprefix = \"lidarflow-test/shm/\"\n\
         encoding = \"ros2\"\nconnect = [\"{endpoint}\"]\n"
    );
    let pipeline = PipelineFile::parse(&text, "shm.toml")
        .unwrap()
        .build(&BuildContext::default())
        .unwrap();
    let mut received = Vec::new();
    run_while(pipeline, || {
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
        while received.len() < 5 && std::time::Instant::now() < deadline {
            if let Ok(r) = rx.recv_timeout(std::time::Duration::from_millis(100)) {
                received.push(r);
            }
        }
    });
    assert!(received.len() >= 5, "only {} labelled clouds arrived", received.len());
    for (in_shared_memory, points) in received {
        assert_eq!(points, Some(20000), "every point decodes from the borrowed buffer");
        assert!(
            in_shared_memory,
            "the cloud came as a shared-memory buffer, not through the socket"
        );
    }
    // What the sink hands Zenoh: a buffer of the session's pool, holding the same bytes a Vec would.
    let mut cloud = lidarflow::PointCloud::default();
    for i in 0..1000 {
        cloud.push(i as f32 * 0.01, -1.0, 0.5, 0.25);
    }
    let frame = lidarflow::Frame::new(3, 42, "velo_link", cloud);
    let pool = lidarflow::ops::shm_pool(&subscriber_session);
    assert!(pool.is_some(), "shared memory is on in lidarflow's sessions");
    let shared = lidarflow::ops::labelled_payload(&frame, true, pool.as_ref());
    let plain = lidarflow::ops::labelled_payload(&frame, true, None);
    assert!(shared.as_shm().is_some() && plain.as_shm().is_none());
    let mut vec = Vec::new();
    lidarflow::io::labelled::encode_labels(&frame, true, &mut vec);
    assert_eq!(
        (shared.to_bytes().as_ref(), plain.to_bytes().as_ref()),
        (&vec[..], &vec[..])
    );
}
