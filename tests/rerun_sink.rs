//! The Rerun sink, checked with the `rerun` CLI of the `rerun-sdk` wheel of the
//! same version: the file verifies, and holds the entities, timelines, point
//! counts and class ids that were logged.
#![cfg(feature = "rerun")]

mod common;

use std::process::Command;
use std::sync::Arc;

use lidarflow::ops::{Layer, RerunSink, RerunTarget, DEFAULT_DISPLAY_VOXEL, DEFAULT_MIN_BOX_SCORE};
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
fn a_recorded_drive_with_every_layer_and_point_verifies_and_holds_what_was_logged() {
    record_and_check(
        &Layer::ALL.map(|(_, l)| l),
        &["prediction", "truth_points", "segments", "clusters"],
        0.0,
        0.0,
    );
}

#[test]
fn the_default_layers_log_one_point_per_display_voxel_and_the_boxes_and_nothing_else() {
    record_and_check(
        &Layer::DEFAULT,
        &["prediction"],
        DEFAULT_DISPLAY_VOXEL,
        DEFAULT_MIN_BOX_SCORE,
    );
}

/// Log three simulated frames with `layers`, one point per `display_voxel`
/// (0: every point), the predicted boxes scoring at least `min_box_score`;
/// check the file holds exactly the point layers `expected` names, with the
/// points and classes of the points shown, and the boxes drawn.
fn record_and_check(layers: &[Layer], expected: &[&str], display_voxel: f32, min_box_score: f32) {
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
    let mut sink = RerunSink::create("lidarflow-test", RerunTarget::Save(path.clone()), classes.clone())
        .unwrap()
        .with_layers(layers)
        .with_display_voxel(display_voxel)
        .with_min_box_score(min_box_score);
    let mut frames = Vec::new();
    for k in 0..3 {
        let mut f = sim.frame(k);
        lidarflow::geometry::annotate(&mut f, Default::default());
        lidarflow::cluster::annotate(&mut f, lidarflow::cluster::ExpandConfig::OUTDOOR).unwrap();
        lidarflow::merge::annotate(&mut f, &lidarflow::merge::MergeConfig::outdoor(), &classes).unwrap();
        // Predicted boxes: the truth's, scored 0, 1/n, 2/n, … so that some fall under any floor.
        let truth = f.truth.as_ref().unwrap().boxes.clone();
        let n = truth.len() as f32;
        f.annotations.boxes = truth
            .into_iter()
            .enumerate()
            .map(|(k, b)| lidarflow::frame::Box3 {
                score: k as f32 / n,
                ..b
            })
            .collect();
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
    // The points shown: the first of each display voxel, or all.
    let shown = |f: &lidarflow::Frame| -> Vec<usize> {
        if display_voxel == 0.0 {
            return (0..f.len()).collect();
        }
        let inverse = 1.0 / display_voxel as f64;
        let mut seen = std::collections::HashSet::new();
        (0..f.len())
            .filter(|&i| seen.insert(f.points.position(i).map(|c| (c as f64 * inverse).floor() as i64)))
            .collect()
    };
    let of = |column: &[u16], f: &lidarflow::Frame| -> Vec<u16> { shown(f).iter().map(|&i| column[i]).collect() };
    let expected = serde_json::json!({
        "layers": expected,
        "frames": frames.iter().map(|f| serde_json::json!({
            "seq": f.seq,
            "stamp_ns": f.stamp_ns,
            "points": shown(f).len(),
            "class_histogram": histogram(&of(f.annotations.semantic.as_ref().unwrap(), f)),
            "truth_histogram": histogram(&of(f.truth.as_ref().unwrap().semantic.as_ref().unwrap(), f)),
            "truth_boxes": f.truth.as_ref().unwrap().boxes.len(),
            "boxes": f.annotations.boxes.iter().filter(|b| b.score >= min_box_score).count(),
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

/// The README's demo command writes a recording a user can open: its size with
/// the default layers is printed and kept under 60 MB.
#[test]
fn the_demo_recording_of_50_frames_fits_in_60_mb() {
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("demo.rrd");
    let mut file = lidarflow::pipeline::PipelineFile::load(&common::root().join("pipelines/demo.toml")).unwrap();
    for set in [
        format!("sink.path={}", dir.path().join("demo.mcap").display()),
        format!("rerun.save={}", rrd.display()),
        format!("segment.model={}", common::root().join("models/sim-range-20").display()),
    ] {
        file.set(&set).unwrap();
    }
    let report = common::run_to_end(&file);
    assert_eq!(report.node("rerun").unwrap().frames_out, 50);
    let mb = std::fs::metadata(&rrd).unwrap().len() as f64 / 1e6;
    println!("demo.rrd, 50 frames, default layers: {mb:.1} MB");
    assert!(mb < 60.0, "demo.rrd is {mb:.1} MB");
}
