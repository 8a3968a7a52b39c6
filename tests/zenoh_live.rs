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

/// zenoh-source → geometry → expand → zenoh-sink, both ends connecting to `port`.
fn live_pipeline(port: u16) -> lidarflow::Pipeline {
    let endpoint = format!("[\"tcp/127.0.0.1:{port}\"]");
    let text = format!(
        "[[node]]\nid = \"source\"\nop = \"zenoh-source\"\nkey = \"lidarflow-test/points\"\nconnect = {endpoint}\nbuffer = 64\n\n\
         [[node]]\nid = \"geometry\"\nop = \"geometry\"\ninputs = [\"source\"]\n\n\
         [[node]]\nid = \"expand\"\nop = \"expand\"\ninputs = [\"geometry\"]\n\n\
         [[node]]\nid = \"sink\"\nop = \"zenoh-sink\"\ninputs = [\"expand\"]\nconnect = {endpoint}\n"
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
    let stop = StopHandle::new();
    let options = RunOptions {
        stop: stop.clone(),
        progress: false,
    };
    let runner = std::thread::spawn(move || pipeline.run(&options).unwrap());
    check_peer(child, FRAMES);
    stop.stop();
    let report = runner.join().unwrap();
    assert!(report.error.is_none(), "{:?}", report.error);
    assert_eq!(
        report.node("source").unwrap().frames_out,
        FRAMES as u64,
        "every published cloud was decoded"
    );
    assert_eq!(report.node("sink").unwrap().frames_in, FRAMES as u64);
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
    let stop = StopHandle::new();
    let options = RunOptions {
        stop: stop.clone(),
        progress: false,
    };
    let runner = std::thread::spawn(move || pipeline.run(&options).unwrap());
    check_peer(first, 4);
    // The peer is gone; a new one takes its address and publishes frames 4..8.
    std::thread::sleep(std::time::Duration::from_millis(500));
    check_peer(peer(port, 4, 4), 4);
    stop.stop();
    let report = runner.join().unwrap();
    assert!(report.error.is_none(), "{:?}", report.error);
    assert_eq!(
        report.node("source").unwrap().frames_out,
        8,
        "frames from both peers were decoded"
    );
}
