//! `lidarflow eval` against hand-computed cases: a known confusion gives a known
//! mIoU, hand-made instances a known AP, and a prediction missing a frame is
//! reported, not silently skipped.

use std::path::Path;
use std::process::Command;
use std::sync::Arc;

use lidarflow::eval::instances::{class_ap, mean_ap, InstanceMask};
use lidarflow::eval::logs::evaluate_frames;
use lidarflow::eval::Confusion;
use lidarflow::frame::{ClassTable, Frame, GroundTruth, PointCloud};
use lidarflow::io::drive_log::DriveLogWriter;
use lidarflow::io::output_log::{OutputLog, OutputLogOptions};

const ROAD: u16 = 9;
const SIDEWALK: u16 = 11;

/// Six points: truth road ×3, sidewalk ×2, unlabelled ×1.
fn truth_frame(stamp: u64) -> Frame {
    let mut cloud = PointCloud::default();
    for i in 0..6 {
        // Off the origin: a point at exactly (0, 0, 0) is a no-return.
        cloud.push(i as f32 + 1.0, 0.0, 0.0, 0.5);
    }
    let mut f = Frame::new(0, stamp, "velo_link", cloud);
    f.truth = Some(GroundTruth {
        semantic: Some(vec![ROAD, ROAD, ROAD, SIDEWALK, SIDEWALK, 0]),
        instance: Some(vec![0, 0, 0, 7, 7, 0]),
        ..Default::default()
    });
    f
}

/// The prediction for it: one road point called sidewalk, one sidewalk point unlabelled.
fn predicted_frame(stamp: u64) -> Frame {
    let mut f = truth_frame(stamp);
    f.truth = None;
    let a = &mut f.annotations;
    a.semantic = Some(vec![ROAD, ROAD, SIDEWALK, SIDEWALK, 0, 5]);
    a.segment = Some(vec![1, 1, 2, 2, 3, 4]);
    a.instance = Some(vec![0, 0, 5, 5, 0, 0]);
    f
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-12
}

#[test]
fn hand_made_predictions_give_hand_computed_figures() {
    let classes = ClassTable::default();
    let r = evaluate_frames(
        &[predicted_frame(10)],
        &[truth_frame(10)],
        &classes,
        Path::new("p"),
        Path::new("t"),
    )
    .unwrap();
    // Unlabelled truth ignored: 5 points. road: TP 2, FN 1 → 2/3; sidewalk: TP 1, FN 1, FP 1 → 1/3.
    assert_eq!(r.points, 5);
    assert!(close(r.semantic.iou["road"], 2.0 / 3.0));
    assert!(close(r.semantic.iou["sidewalk"], 1.0 / 3.0));
    assert_eq!(r.semantic.iou.len(), 2, "only classes present in the truth");
    assert!(close(r.semantic.miou, 0.5));
    assert!(close(r.semantic.accuracy, 3.0 / 5.0));
    assert_eq!(r.semantic.confusion[ROAD as usize][SIDEWALK as usize], 1);
    assert_eq!(r.semantic.confusion_classes[SIDEWALK as usize], "sidewalk");
    // road: 2 of its 3 points right, 1 taken for sidewalk; both points called road are road.
    let road = &r.semantic.per_class["road"];
    assert_eq!(road.points, 3);
    assert!(close(road.recall, 2.0 / 3.0));
    assert_eq!(road.precision, Some(1.0));
    assert_eq!(road.taken_for.len(), 1);
    assert_eq!(road.taken_for[0].0, "sidewalk");
    assert!(close(road.taken_for[0].1, 1.0 / 3.0));
    // sidewalk: 1 of 2 right, the other left unlabelled; 1 of the 2 points called sidewalk is one.
    let sidewalk = &r.semantic.per_class["sidewalk"];
    assert!(close(sidewalk.recall, 0.5));
    assert_eq!(sidewalk.precision, Some(0.5));
    assert_eq!(sidewalk.taken_for, vec![("unlabelled".to_string(), 0.5)]);
    // Pseudo labels: 4 of 5 labelled, 3 of those right.
    assert!(close(r.pseudo_labels.coverage, 0.8));
    assert!(close(r.pseudo_labels.precision, 0.75));
    // Segments {0,1} road road, {2,3} road sidewalk, {4} sidewalk: majorities 2 + 1 + 1 of 5.
    let s = r.segments.unwrap();
    assert!(close(s.class_purity, 0.8));
    assert_eq!(s.per_frame, 4.0);
    // One truth instance {3, 4}; the predicted {2, 3} (class sidewalk) overlaps it at IoU 1/3.
    assert_eq!((r.instances.predicted, r.instances.truth), (1, 1));
    assert_eq!(r.instances.ap50, Some(0.0));
    assert_eq!(r.instances.ap25, Some(1.0));
    assert_eq!(r.frames.paired, 1);
    assert!(r.frames.missing_in_prediction.is_empty());
}

#[test]
fn a_known_confusion_matrix_gives_a_known_miou() {
    let mut m = Confusion::new(4);
    // Truth 1: 8 right, 2 as 2. Truth 2: 5 right, 5 as 3. Class 3 never in the truth.
    m.add(&[1; 10], &[1, 1, 1, 1, 1, 1, 1, 1, 2, 2], 0);
    m.add(&[2; 10], &[2, 2, 2, 2, 2, 3, 3, 3, 3, 3], 0);
    // IoU 1 = 8 / 10; IoU 2 = 5 / (5 + 5 + 2); IoU 3 = 0 / 5.
    assert!(close(m.iou(1).unwrap(), 0.8));
    assert!(close(m.iou(2).unwrap(), 5.0 / 12.0));
    assert_eq!(m.iou(3), Some(0.0));
    // Recall 1 = 8 / 10, 2 = 5 / 10; precision 1 = 8 / 8, 2 = 5 / 7, 3 = 0 / 5.
    assert!(close(m.recall(1).unwrap(), 0.8));
    assert!(close(m.recall(2).unwrap(), 0.5));
    assert_eq!(m.recall(3), None, "class 3 never occurs in the truth");
    assert!(close(m.precision(1).unwrap(), 1.0));
    assert!(close(m.precision(2).unwrap(), 5.0 / 7.0));
    assert_eq!(m.precision(3), Some(0.0));
    // Truth 1 went to 2 only; truth 2 to 3 only; class 3 has no row.
    assert_eq!(m.taken_for(1, 2), vec![(2, 0.2)]);
    assert_eq!(m.taken_for(2, 2), vec![(3, 0.5)]);
    assert!(m.taken_for(3, 2).is_empty());
    // Ties go to the lower id, and `n` caps the list.
    let mut tied = Confusion::new(4);
    tied.add(&[1; 4], &[3, 2, 1, 0], 9);
    assert_eq!(tied.taken_for(1, 2), vec![(0, 0.25), (2, 0.25)]);
}

fn mask(frame: usize, class: u16, score: f32, points: std::ops::Range<u32>) -> InstanceMask {
    InstanceMask {
        frame,
        class,
        score,
        points: points.collect(),
    }
}

#[test]
fn hand_made_instances_give_a_known_ap() {
    let truth = vec![mask(0, 1, 1.0, 0..10), mask(0, 1, 1.0, 10..20)];
    // 0.9: IoU 0.8 with the first; 0.8: no overlap; 0.7: IoU 0.6 with the second.
    let predicted = vec![mask(0, 1, 0.9, 0..8), mask(0, 1, 0.8, 20..23), mask(0, 1, 0.7, 10..16)];
    let p: Vec<&InstanceMask> = predicted.iter().collect();
    let t: Vec<&InstanceMask> = truth.iter().collect();
    // Hits T F T: precision 1, 1/2, 2/3 at recall 1/2, 1/2, 1; envelope 1, 2/3, 2/3 → 1/2·1 + 1/2·2/3.
    assert!(close(class_ap(&p, &t, 0.5).unwrap(), 0.5 + 1.0 / 3.0));
    // At 0.7 only the first matches: 1/2·1.
    assert!(close(class_ap(&p, &t, 0.7).unwrap(), 0.5));
    // A mask in another frame never matches.
    let elsewhere = [mask(1, 1, 0.9, 0..10)];
    assert_eq!(class_ap(&[&elsewhere[0]], &t, 0.5), Some(0.0));
    // Classes without truth do not count; the mean is over the classes with truth.
    let (mean, per) = mean_ap(
        &[predicted.clone(), vec![mask(0, 2, 1.0, 30..40)]].concat(),
        &truth,
        0.5,
    );
    assert_eq!(per.len(), 1);
    assert!(close(mean.unwrap(), 0.5 + 1.0 / 3.0));
}

/// A truth log of three frames and an output log missing the middle one.
fn logs(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let classes = Arc::new(ClassTable::default());
    let truth = dir.join("log.mcap");
    let mut w = DriveLogWriter::create(&truth, "/sim", classes.clone()).unwrap();
    for (i, stamp) in [100u64, 200, 300].into_iter().enumerate() {
        let mut f = truth_frame(stamp);
        f.seq = i as u64;
        f.log_time_ns = stamp;
        w.write(&f).unwrap();
    }
    w.finish().unwrap();
    let pred = dir.join("out.mcap");
    let options = OutputLogOptions {
        passthrough: false,
        ..OutputLogOptions::default()
    };
    let mut o = OutputLog::create(&pred, options, classes).unwrap();
    for stamp in [100u64, 300] {
        let mut f = predicted_frame(stamp);
        f.log_time_ns = stamp + 7; // written later: pairing is by header stamp
        o.write(&f).unwrap();
    }
    o.finish().unwrap();
    (pred, truth)
}

#[test]
fn a_prediction_missing_a_frame_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let (pred, truth) = logs(dir.path());
    let r = lidarflow::eval::evaluate_logs(&pred, &truth, "/lidarflow/labels", &ClassTable::default()).unwrap();
    assert_eq!((r.frames.predicted, r.frames.truth, r.frames.paired), (2, 3, 2));
    assert_eq!(r.frames.missing_in_prediction, vec![200]);
    assert!(r.frames.missing_in_truth.is_empty());
    // The two paired frames are the hand-made case twice: the same ratios.
    assert!(close(r.semantic.miou, 0.5));
    assert!(close(r.pseudo_labels.precision, 0.75));
    assert!(r.table().contains("missing in the prediction: 1"));
}

#[test]
fn files_without_labels_or_truth_get_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (pred, truth) = logs(dir.path());
    let classes = ClassTable::default();
    let e = lidarflow::eval::evaluate_logs(&truth, &truth, "/lidarflow/labels", &classes).unwrap_err();
    assert!(e.to_string().contains("no lidarflow labels"), "{e}");
    assert!(e.to_string().contains("log.mcap"), "{e}");
    // An output log alone has no input clouds to carry truth.
    let e = lidarflow::eval::evaluate_logs(&pred, &pred, "/lidarflow/labels", &classes).unwrap_err();
    assert!(
        e.to_string().contains("cannot read the truth frames") && e.to_string().contains("out.mcap"),
        "{e}"
    );
    // A log with clouds but no truth labels.
    let bare = dir.path().join("bare.mcap");
    let mut w = DriveLogWriter::create(&bare, "/sim", Arc::new(ClassTable::default())).unwrap();
    let mut f = truth_frame(100);
    f.truth = None;
    w.write(&f).unwrap();
    w.finish().unwrap();
    let e = lidarflow::eval::evaluate_logs(&pred, &bare, "/lidarflow/labels", &classes).unwrap_err();
    assert!(e.to_string().contains("no frame has per-point truth"), "{e}");
}

#[test]
fn the_command_prints_a_table_and_writes_the_json() {
    let dir = tempfile::tempdir().unwrap();
    let (pred, truth) = logs(dir.path());
    let json = dir.path().join("eval.json");
    let out = Command::new(env!("CARGO_BIN_EXE_lidarflow"))
        .args(["eval", "--pred"])
        .arg(&pred)
        .arg("--truth")
        .arg(&truth)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("mIoU 0.5000"), "{table}");
    assert!(
        table
            .lines()
            .any(|l| l.trim_start().starts_with("road") && l.ends_with("sidewalk 33 %")),
        "road's row names what it was taken for: {table}"
    );
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(close(v["semantic"]["miou"].as_f64().unwrap(), 0.5));
    assert_eq!(v["frames"]["missing_in_prediction"], serde_json::json!([200]));
    assert_eq!(v["instances"]["ap25"], 1.0);
}
