//! The `segment` stage with the shipped model, end to end: a simulated drive of
//! a seed never trained on, replayed through `pipelines/replay.toml` (every
//! stage), evaluated by `lidarflow eval`'s code against the log's truth; and
//! the errors a user meets with a missing model or a stage in the wrong place.

mod common;

use std::sync::Arc;

use common::root;
use lidarflow::eval::evaluate_logs;
use lidarflow::io::drive_log::DriveLogWriter;
use lidarflow::learn::{cpu_device, SegmentModel};
use lidarflow::ops::{BuildContext, SimSource};
use lidarflow::pipeline::PipelineFile;
use lidarflow::sim::SimConfig;
use lidarflow::weak_labels::LabelCount;
use lidarflow::{ClassTable, Pipeline};

/// A drive log of `frames` simulated frames of `seed`, `clicks` weak labels each.
fn drive_log(path: &std::path::Path, seed: u64, frames: u64, clicks: usize) {
    let classes = Arc::new(ClassTable::default());
    let config = SimConfig {
        seed,
        frames,
        labels: LabelCount::Count(clicks),
        ..Default::default()
    };
    let mut p = Pipeline::new("simulate");
    p.source("source", SimSource::new(config, &classes, 0.0));
    p.sink("sink", "source", DriveLogWriter::create(path, "/sim", classes).unwrap());
    p.run(&Default::default()).unwrap();
}

fn replay(sets: &[String]) -> lidarflow::Result<lidarflow::RunReport> {
    let mut file = PipelineFile::load(&root().join("pipelines/replay.toml"))?;
    for s in sets {
        file.set(s)?;
    }
    file.build(&BuildContext::default())?.run(&Default::default())
}

/// The first 3 frames of held-out seed 7 (20 clicks each; the shipped models trained on seeds
/// 300-315) through `replay.toml` with `sets` besides the paths, evaluated against the truth.
fn held_out_replay_evaluated(sets: &[String]) -> lidarflow::eval::Report {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("drive.mcap");
    let out = dir.path().join("labels.mcap");
    drive_log(&log, 7, 3, 20);
    let mut all = vec![
        format!("source.path={}", log.display()),
        format!("sink.path={}", out.display()),
        format!("rerun.save={}", dir.path().join("r.rrd").display()),
    ];
    all.extend_from_slice(sets);
    let report = replay(&all).unwrap();
    assert!(report.error.is_none(), "{:?}", report.error);
    let eval = evaluate_logs(&out, &log, "/lidarflow/labels", &ClassTable::default()).unwrap();
    assert_eq!(eval.frames.paired, 3);
    eval
}

#[test]
fn the_shipped_model_labels_every_point_of_a_held_out_drive_far_above_its_clicks() {
    let eval = held_out_replay_evaluated(&[]);
    // Every point gets a class (the merge alone labels about half of them from 20 clicks).
    assert!(eval.pseudo_labels.coverage > 0.999, "{:?}", eval.pseudo_labels);
    assert!(eval.semantic.accuracy > 0.8, "accuracy {}", eval.semantic.accuracy);
    assert!(eval.semantic.miou > 0.4, "mIoU {}", eval.semantic.miou);
    // The classes most clicked (docs/results.md: the small classes are not learned yet).
    for class in ["road", "sidewalk", "building", "car"] {
        assert!(eval.semantic.iou[class] > 0.6, "{class}: {:?}", eval.semantic.iou);
    }
}

#[test]
fn the_shipped_detection_model_boxes_the_cars_of_a_held_out_drive_from_its_votes() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("drive.mcap");
    let out = dir.path().join("boxes.mcap");
    // Seed 7: models/sim-range-det-20 trained on seeds 300-315, on pseudo boxes only.
    drive_log(&log, 7, 3, 20);
    let report = replay(&[
        format!("source.path={}", log.display()),
        format!("sink.path={}", out.display()),
        format!("rerun.save={}", dir.path().join("r.rrd").display()),
        "segment.model=models/sim-range-det-20".into(),
        "detect.boxes=learned".into(),
        // The head's boxes alone, without the candidates of the classes' scores
        // or of the car-shaped groups.
        "detect.candidates=2".into(),
        "detect.shapes=false".into(),
    ])
    .unwrap();
    assert!(report.error.is_none(), "{:?}", report.error);
    let eval = evaluate_logs(&out, &log, "/lidarflow/labels", &ClassTable::default()).unwrap();
    let car = &eval.boxes["car"];
    // Measured when it shipped: 24 of the 51 counted cars found at bird's-eye IoU 0.5 (docs/results.md).
    let recall = car.bev_recall50.unwrap();
    assert!(recall >= 0.35, "car BEV recall@0.5 {recall} of {} cars", car.truth);
    assert!(
        car.predicted < 4 * car.truth,
        "{} boxes for {} cars",
        car.predicted,
        car.truth
    );
}

/// Frame 0 of simulated seed 7 (the shipped models trained on seeds 300-315), through `geometry`.
fn held_out_frame(classes: &ClassTable) -> lidarflow::Frame {
    let config = SimConfig {
        seed: 7,
        labels: LabelCount::Count(20),
        ..Default::default()
    };
    let mut frame = lidarflow::sim::Simulator::new(config, classes).frame(0);
    lidarflow::geometry::annotate(&mut frame, lidarflow::geometry::GeometryConfig::default());
    frame
}

#[test]
fn each_pixel_reports_its_most_probable_thing_class_beside_its_winner() {
    // `detect.candidates` reads these: the best thing class of a pixel and its softmax probability,
    // the winner's own where a thing class wins, never more than the winner's elsewhere.
    let classes = ClassTable::default();
    let frame = held_out_frame(&classes);
    let a = &frame.annotations;
    let model = SegmentModel::load(
        &root().join("models/sim-range-20"),
        &cpu_device("flex").unwrap(),
        &classes,
    )
    .unwrap()
    .with_direct_inference();
    let layout = model.lay_out(&frame.points, frame.sensor_origin);
    let features = layout.features(&frame.points, a.normals.as_deref(), a.curvature.as_deref());
    let things = classes.things();
    let plain = model.classify_units(&layout, features.clone(), &[]);
    let px = model.classify_units(&layout, features, &things);
    assert!(plain.things.class.is_empty() && plain.things.score.is_empty());
    assert_eq!(
        (&px.class, &px.score),
        (&plain.class, &plain.score),
        "asking for things changes no label"
    );
    let (mut thing_won, mut stuff_won) = (0, 0);
    for p in (0..px.class.len()).filter(|&p| px.class[p] != 0) {
        let (c, s) = (px.things.class[p], px.things.score[p]);
        assert!(things.contains(&c), "pixel {p}: class {c} is no thing class");
        if classes.is_thing(px.class[p]) {
            thing_won += 1;
            assert_eq!(c, px.class[p], "pixel {p}");
            assert!((s - px.score[p]).abs() < 1e-6, "pixel {p}: {s} against {}", px.score[p]);
        } else {
            stuff_won += 1;
            assert!(
                (0.0..=px.score[p]).contains(&s),
                "pixel {p}: {s} against {}",
                px.score[p]
            );
        }
    }
    assert!(
        thing_won > 100 && stuff_won > 1000,
        "{thing_won} thing and {stuff_won} stuff pixels"
    );
    // Per point, the own pixel's.
    let prediction = model.predict(
        &frame.points,
        frame.sensor_origin,
        a.normals.as_deref(),
        a.curvature.as_deref(),
        &things,
    );
    let per_point = prediction.things.expect("asked for");
    for (i, &p) in layout
        .unit_of_point()
        .iter()
        .enumerate()
        .filter(|(_, &p)| p != u32::MAX)
    {
        assert_eq!(
            (per_point.class[i], per_point.score[i]),
            (px.things.class[p as usize], px.things.score[p as usize])
        );
    }
}

#[test]
fn the_direct_backend_labels_a_held_out_frame_as_burn_does() {
    // `segment.backend = "direct"` (the default) runs lidarflow's own convolutions over
    // the burn weights; burn's Flex backend is the reference. Sums in another order
    // may flip a point whose two best classes tie to float rounding, no more.
    let classes = ClassTable::default();
    let frame = held_out_frame(&classes);
    let a = &frame.annotations;
    let (normals, curvature) = (a.normals.as_deref(), a.curvature.as_deref());
    for model in ["models/sim-range-20", "models/sim-range-det-20"] {
        let flex = SegmentModel::load(&root().join(model), &cpu_device("flex").unwrap(), &classes).unwrap();
        let direct = flex.clone().with_direct_inference();
        let things = classes.things();
        let want = flex.predict(&frame.points, frame.sensor_origin, normals, curvature, &things);
        let got = direct.predict(&frame.points, frame.sensor_origin, normals, curvature, &things);
        let n = frame.points.len();
        let differ = want.semantic.iter().zip(&got.semantic).filter(|(a, b)| a != b).count();
        assert!(
            differ * 1000 <= n,
            "{model}: {differ} of {n} points labelled differently"
        );
        let worst = want
            .score
            .iter()
            .zip(&got.score)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(worst < 1e-3, "{model}: scores differ by up to {worst}");
        assert_eq!(want.votes.is_some(), got.votes.is_some(), "{model}: votes");
        for (w, g) in want.votes.iter().flatten().zip(got.votes.iter().flatten()) {
            // Yaw lives in [0, π): a box turned by π is the same box.
            let yaw = (w.yaw - g.yaw).abs();
            let yaw = yaw.min(std::f32::consts::PI - yaw);
            let centre = (0..3).map(|i| (w.center[i] - g.center[i]).abs()).fold(0f32, f32::max);
            let objectness = (w.objectness - g.objectness).abs();
            assert!(
                objectness < 1e-3 && centre < 1e-2 && yaw < 1e-2,
                "{model}: votes {w:?} against {g:?}"
            );
        }
    }
}

#[test]
fn a_missing_model_is_named_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("drive.mcap");
    drive_log(&log, 9, 1, 20);
    let e = replay(&[
        format!("source.path={}", log.display()),
        "segment.model=models/no-such-model".into(),
    ])
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("models/no-such-model") && e.contains("lidarflow train"),
        "{e}"
    );
}

/// The error `replay.toml` stops with on a one-frame drive log, with `change` set too.
fn replay_error(change: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("drive.mcap");
    drive_log(&log, 8, 1, 20);
    let report = replay(&[
        format!("source.path={}", log.display()),
        format!("sink.path={}", dir.path().join("o.mcap").display()),
        format!("rerun.save={}", dir.path().join("r.rrd").display()),
        change.into(),
    ]);
    match report {
        Ok(r) => r.error.map(|e| e.to_string()).unwrap_or_default(),
        Err(e) => e.to_string(),
    }
}

#[test]
fn segment_without_geometry_says_what_to_put_before_it() {
    let message = replay_error("segment.inputs=[\"source\"]");
    assert!(message.contains("geometry"), "{message}");
}

#[test]
fn a_vote_over_clusters_without_expand_says_what_to_put_before_it() {
    let message = replay_error("segment.inputs=[\"geometry\"]");
    assert!(
        message.contains("region_vote") && message.contains("expand"),
        "{message}"
    );
}

#[test]
fn training_on_a_log_without_clicks_names_the_frame_and_the_fix() {
    use lidarflow::learn::dataset::{load, DataSpec, FrontEnd};
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("no-clicks.mcap");
    drive_log(&log, 3, 1, 0);
    let spec = |resample| DataSpec {
        logs: vec![log.clone()],
        stride: 1,
        resample,
        seed: 0,
        full: false,
        share_clicks: lidarflow::learn::shared_clicks::ShareClicks::Off,
        share_from: lidarflow::learn::shared_clicks::ShareFrom::Trained,
    };
    let e = load(&spec(None), &FrontEnd::default(), |_| {}).unwrap_err().to_string();
    assert!(e.contains("no-clicks.mcap#0") && e.contains("--labels N"), "{e}");
    // Resampling from the log's truth gives the frame its clicks.
    let frames = load(&spec(Some(20)), &FrontEnd::default(), |_| {}).unwrap();
    assert_eq!(frames[0].weak.len(), 20);
}

#[test]
fn clicks_on_static_classes_are_shared_between_the_sweeps_of_a_log() {
    use lidarflow::learn::dataset::{load, DataSpec, FrontEnd, TrainingFrame};
    use lidarflow::learn::shared_clicks::{ShareClicks, ShareFrom, MOVABLE};
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("drive.mcap");
    // Four sweeps 0.5 s apart (every 5th of 20), 20 clicks each; the log carries the ego poses.
    drive_log(&log, 11, 20, 20);
    let spec_from = |share_clicks, share_from| DataSpec {
        logs: vec![log.clone()],
        stride: 5,
        resample: None,
        seed: 0,
        full: false,
        share_clicks,
        share_from,
    };
    let spec = |share_clicks| spec_from(share_clicks, ShareFrom::Trained);
    let own = load(&spec(ShareClicks::Off), &FrontEnd::default(), |_| {}).unwrap();
    let shared = load(&spec(ShareClicks::Clicks), &FrontEnd::default(), |_| {}).unwrap();
    let classes = ClassTable::default();
    let movable: Vec<u16> = MOVABLE.iter().filter_map(|n| classes.id(n)).collect();
    // Clicks `after` holds beyond `before`, and how many sit on a point of
    // their class; every sweep keeps its clicks and gains none of a movable class.
    let gained = |before: &[TrainingFrame], after: &[TrainingFrame]| {
        let (mut added, mut right) = (0, 0);
        for (b, a) in before.iter().zip(after) {
            assert!(b.weak.iter().all(|w| a.weak.contains(w)), "{}", a.origin);
            let truth = a.truth.as_ref().unwrap();
            for w in a.weak.iter().filter(|w| !b.weak.contains(w)) {
                assert!(
                    !movable.contains(&w.class),
                    "{}: a shared click of class {}",
                    a.origin,
                    w.class
                );
                added += 1;
                right += usize::from(truth[w.point as usize] == w.class);
            }
        }
        (added, right)
    };
    for o in &own {
        assert_eq!(o.weak.len(), 20);
    }
    let (added, right) = gained(&own, &shared);
    assert!(added >= 20, "only {added} clicks shared over four sweeps");
    assert!(
        right * 10 >= added * 9,
        "{right} of {added} shared clicks on a point of their class"
    );
    // As pseudo labels only: the click terms see each sweep's own clicks, and
    // the shared ones reach the network through the merge's pseudo labels.
    let pseudo = load(&spec(ShareClicks::Pseudo), &FrontEnd::default(), |_| {}).unwrap();
    let labelled = |frames: &[TrainingFrame]| -> usize {
        frames
            .iter()
            .map(|f| f.pseudo_labels().iter().filter(|&&c| c != 0).count())
            .sum()
    };
    for (o, p) in own.iter().zip(&pseudo) {
        assert_eq!(o.weak, p.weak, "{}", p.origin);
    }
    assert_eq!(labelled(&pseudo), labelled(&shared));
    assert!(labelled(&pseudo) > labelled(&own));
    // The 16 sweeps the stride skips give their clicks too: every sweep keeps
    // what the trained ones shared and gains more, as accurate.
    let from_log = load(
        &spec_from(ShareClicks::Clicks, ShareFrom::Log),
        &FrontEnd::default(),
        |_| {},
    )
    .unwrap();
    let (more, more_right) = gained(&shared, &from_log);
    assert!(
        more >= added,
        "{more} clicks donated by 16 untrained sweeps, {added} shared by the 4 trained"
    );
    assert!(
        more_right * 10 >= more * 9,
        "{more_right} of {more} donated clicks on a point of their class"
    );
}

#[test]
fn learned_boxes_from_a_model_without_the_detection_head_say_how_to_get_one() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("drive.mcap");
    let out = dir.path().join("o.mcap");
    drive_log(&log, 10, 2, 20);
    let report = replay(&[
        format!("source.path={}", log.display()),
        format!("sink.path={}", out.display()),
        format!("rerun.save={}", dir.path().join("r.rrd").display()),
        "detect.boxes=learned".into(),
    ])
    .unwrap();
    let message = report.error.map(|e| e.to_string()).unwrap_or_default();
    assert!(
        message.contains("detect") && message.contains("--task detect") && message.contains("fitted"),
        "{message}"
    );
    // The output log that was started is finished (its summary written), not left truncated.
    let bytes = std::fs::read(&out).unwrap();
    assert!(
        mcap::Summary::read(&bytes).unwrap().is_some(),
        "no summary in {}",
        out.display()
    );
}

#[test]
fn the_shipped_point_backbone_model_labels_every_point_of_a_held_out_drive() {
    // The pipelines' default backend (`direct`) runs the point net on Flex.
    let model = root().join("models/sim-fgnet-20");
    let eval = held_out_replay_evaluated(&[format!("segment.model={}", model.display())]);
    assert!(eval.pseudo_labels.coverage > 0.999, "{:?}", eval.pseudo_labels);
    let unlabelled: u64 = eval.semantic.confusion.iter().map(|row| row[0]).sum();
    assert_eq!(unlabelled, 0, "every point carries its nearest sub-cloud point's class");
    // Measured 0.39 and 0.89 on these frames (docs/results.md: the point net is weaker than `range`).
    assert!(eval.semantic.miou > 0.33, "mIoU {}", eval.semantic.miou);
    assert!(eval.semantic.accuracy > 0.8, "accuracy {}", eval.semantic.accuracy);
    for class in ["road", "building", "car"] {
        assert!(eval.semantic.iou[class] > 0.8, "{class}: {:?}", eval.semantic.iou);
    }
}
