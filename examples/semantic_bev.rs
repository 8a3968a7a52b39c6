//! Bird's-eye pictures of what a trained model labels on a real KITTI sweep,
//! each point in its class's SemanticKITTI colour, beside the truth when a
//! SemanticKITTI `.label` is given; and the boxes `replay.toml`'s stages find
//! there (expand, merge, the model, detect) drawn over the same picture. Writes
//! `docs/img/semantic_kitti_NAME.png`, `boxes_kitti_NAME.png` (and
//! `semantic_kitti_NAME_truth.png`; with a model trained with `--task detect`,
//! also `boxes_learned_kitti_NAME.png`, the boxes grouped from its votes);
//! prints the share of points per class and every box. The pictures draw the
//! boxes the Rerun sink draws by default, those scoring at least
//! [`DRAWN_FROM`]. The labels are the network's own, without the
//! `segment` stage's vote over clusters.
//!
//! `cargo run --release --example semantic_bev -- models/sim-range-20 ../shared/data/kitti/000000.bin`

mod common;

use std::path::Path;

use lidarflow::convert::kitti::{read_semantic_labels, read_velodyne, without_no_returns};
use lidarflow::detect::{BoxSource, DetectConfig};
use lidarflow::frame::{Box3, ClassTable, Frame};
use lidarflow::learn::{cpu_device, SegmentModel};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(model_dir), Some(bin)) = (args.first(), args.get(1)) else {
        eprintln!("usage: semantic_bev MODEL_DIR SWEEP.bin [LABELS.label]");
        std::process::exit(2);
    };
    let classes = ClassTable::default();
    let device = cpu_device("flex").unwrap();
    let model = SegmentModel::load(Path::new(model_dir), &device, &classes).unwrap_or_else(|e| panic!("{e}"));
    let raw = read_velodyne(Path::new(bin)).unwrap_or_else(|e| panic!("{e}"));
    let (cloud, keep) = without_no_returns(&raw);
    let mut frame = Frame::new(0, 0, "velo_link", cloud);
    lidarflow::geometry::annotate(&mut frame, Default::default());
    let a = &frame.annotations;
    let prediction = model.predict(
        &frame.points,
        frame.sensor_origin,
        a.normals.as_deref(),
        a.curvature.as_deref(),
        &classes.things(),
    );
    prepare_detect(&mut frame, &prediction, &classes);
    let boxes = detect_boxes(&mut frame, BoxSource::Fitted, &classes);
    let mut counts = vec![0usize; classes.len()];
    for &c in &prediction.semantic {
        counts[c as usize] += 1;
    }
    println!("{bin}: {} points", frame.points.len());
    for (c, n) in counts.iter().enumerate().filter(|(_, &n)| n > 0) {
        let name = &classes.get(c as u16).unwrap().name;
        println!("  {name:<14} {:5.1}%", 100.0 * *n as f64 / frame.points.len() as f64);
    }
    let stem = Path::new(bin).file_stem().unwrap().to_string_lossy().to_string();
    std::fs::create_dir_all("docs/img").unwrap();
    let colour_of = |c: u16| classes.get(c).map_or([0, 0, 0], |k| k.color);
    let out = format!("docs/img/semantic_kitti_{stem}.png");
    common::bird_eye_png(
        &frame.points,
        50.0,
        |i| colour_of(prediction.semantic[i]),
        Path::new(&out),
    );
    let mut img = common::bird_eye_image(&frame.points, 50.0, |i| colour_of(prediction.semantic[i]));
    common::draw_boxes(&mut img, 50.0, &drawn(&boxes), |b| colour_of(b.class));
    common::write_png(&img, Path::new(&format!("docs/img/boxes_kitti_{stem}.png")));
    print_boxes("fitted", &boxes, &classes);
    if prediction.votes.is_some() {
        let learned = detect_boxes(&mut frame, BoxSource::Learned, &classes);
        let mut img = common::bird_eye_image(&frame.points, 50.0, |i| colour_of(prediction.semantic[i]));
        common::draw_boxes(&mut img, 50.0, &drawn(&learned), |b| colour_of(b.class));
        common::write_png(&img, Path::new(&format!("docs/img/boxes_learned_kitti_{stem}.png")));
        print_boxes("learned", &learned, &classes);
    }
    if let Some(label) = args.get(2) {
        let (truth, _) = read_semantic_labels(Path::new(label), raw.len(), &classes).unwrap_or_else(|e| panic!("{e}"));
        let truth: Vec<u16> = keep.iter().map(|&i| truth[i]).collect();
        let out = format!("docs/img/semantic_kitti_{stem}_truth.png");
        common::bird_eye_png(&frame.points, 50.0, |i| colour_of(truth[i]), Path::new(&out));
    }
}

/// What `replay.toml`'s stages give `detect`, with their defaults: expansion
/// and merge (outdoor profiles), then the model's classes and votes.
fn prepare_detect(frame: &mut Frame, prediction: &lidarflow::learn::Prediction, classes: &ClassTable) {
    lidarflow::cluster::annotate(frame, lidarflow::cluster::ExpandConfig::OUTDOOR).unwrap();
    lidarflow::merge::annotate(frame, &lidarflow::merge::MergeConfig::outdoor(), classes).unwrap();
    let a = &mut frame.annotations;
    a.semantic = Some(prediction.semantic.clone());
    a.semantic_score = Some(prediction.score.clone());
    a.object_votes = prediction.votes.clone();
    a.thing_scores = prediction.things.clone();
}

/// The score from which the pictures draw a box: the Rerun sink's default
/// `min_box_score` (`lidarflow::ops::DEFAULT_MIN_BOX_SCORE`, behind the
/// `rerun` feature, which this example does not need).
const DRAWN_FROM: f32 = 0.1;

/// The boxes a viewer shows by default: those scoring at least [`DRAWN_FROM`].
fn drawn(boxes: &[Box3]) -> Vec<Box3> {
    boxes.iter().filter(|b| b.score >= DRAWN_FROM).copied().collect()
}

/// `detect`'s boxes of a prepared frame, with its defaults but the box source.
fn detect_boxes(frame: &mut Frame, source: BoxSource, classes: &ClassTable) -> Vec<Box3> {
    let config = DetectConfig {
        source,
        ..DetectConfig::default()
    };
    lidarflow::detect::annotate(frame, &config, classes).unwrap();
    frame.annotations.boxes.clone()
}

fn print_boxes(kind: &str, boxes: &[Box3], classes: &ClassTable) {
    println!("{} {kind} boxes", boxes.len());
    for b in boxes {
        let [x, y, z] = b.center;
        let [l, w, h] = b.size;
        println!(
            "  box {:<12} at ({x:6.1}, {y:6.1}, {z:5.1}) m, {l:.1} × {w:.1} × {h:.1} m, yaw {:4.0}°, score {:.2}",
            classes.get(b.class).map_or("?", |c| c.name.as_str()),
            b.yaw.to_degrees(),
            b.score
        );
    }
}
