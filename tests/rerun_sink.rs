//! The Rerun sink, checked with the `rerun` CLI of the `rerun-sdk` wheel of the
//! same version: the file verifies, and holds the entities, timelines, point
//! counts and class ids that were logged.
#![cfg(feature = "rerun")]

mod common;

use std::process::Command;
use std::sync::Arc;

use lidarflow::ops::{RerunSink, RerunTarget};
use lidarflow::sim::{SimConfig, Simulator};
use lidarflow::{ClassTable, Sink};

/// The `rerun` CLI, or `None` (skip, or fail under CI) when the wheel is not installed.
fn rerun_cli() -> Option<()> {
    let ok = Command::new("rerun")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must install rerun-sdk (tests/requirements.txt)"
        );
        eprintln!("SKIP: the rerun CLI (pip install rerun-sdk==0.36.3) is not installed");
        return None;
    }
    Some(())
}

#[test]
fn a_recorded_drive_verifies_and_holds_what_was_logged() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("drive.rrd");
    let classes = Arc::new(ClassTable::default());
    let sim = Simulator::new(
        SimConfig {
            frames: 3,
            ..Default::default()
        },
        &classes,
    );
    let mut sink = RerunSink::create("lidarflow-test", RerunTarget::Save(path.clone()), classes.clone()).unwrap();
    let mut frames = Vec::new();
    for k in 0..3 {
        let mut f = sim.frame(k);
        lidarflow::geometry::annotate(&mut f, Default::default());
        lidarflow::cluster::annotate(&mut f, lidarflow::cluster::ExpandConfig::OUTDOOR).unwrap();
        lidarflow::merge::annotate(&mut f, &lidarflow::merge::MergeConfig::outdoor(), &classes).unwrap();
        sink.write(&f).unwrap();
        frames.push(f);
    }
    sink.finish().unwrap();
    assert_eq!(sink.outputs(), vec![path.clone()]);
    if rerun_cli().is_none() {
        return;
    }
    let histogram = |ids: &[u16]| {
        let mut h = std::collections::BTreeMap::<String, usize>::new();
        for id in ids {
            *h.entry(id.to_string()).or_default() += 1;
        }
        h
    };
    let expected = serde_json::json!({
        "frames": frames.iter().map(|f| serde_json::json!({
            "seq": f.seq,
            "stamp_ns": f.stamp_ns,
            "points": f.len(),
            "class_histogram": histogram(f.annotations.semantic.as_ref().unwrap()),
            "truth_histogram": histogram(f.truth.as_ref().unwrap().semantic.as_ref().unwrap()),
            "truth_boxes": f.truth.as_ref().unwrap().boxes.len(),
            "segments": f.annotations.segments.len(),
        })).collect::<Vec<_>>(),
    });
    let want = dir.path().join("expected.json");
    std::fs::write(&want, expected.to_string()).unwrap();
    let out = Command::new("python3")
        .arg(common::root().join("tests/python/check_rrd.py"))
        .arg(&path)
        .arg(&want)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "check_rrd: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("\"frames\": 3"));
}
