//! Bird's-eye pictures of the merge stage's segments on real sweeps: a KITTI
//! velodyne `.bin`, or an off-road SemanticKITTI-layout frame (its `.label`
//! gives the weak labels, 20 sampled points). Each segment its own colour;
//! unlabelled-return padding (exactly 0, 0, 0) is dropped. Writes
//! `docs/img/segments_NAME.png` and prints the clusters and segments. With
//! `--noisy`, `expand` and `merge` use their noisy profiles (real sweeps) and
//! the picture is `docs/img/segments_NAME_noisy.png`.
//!
//! `cargo run --release --example segments_bev -- ../shared/data/kitti/000000.bin`
//! `cargo run --release --example segments_bev -- ../shared/data/offroad/sequences/05/velodyne/000010.bin ../shared/data/offroad/sequences/05/labels/000010.label`

mod common;

use std::path::Path;

use lidarflow::cluster::ExpandConfig;
use lidarflow::convert::kitti::{read_semantic_labels, read_velodyne, without_no_returns};
use lidarflow::frame::{ClassTable, Frame};
use lidarflow::merge::MergeConfig;
use lidarflow::rng::{id_colour, Rng};
use lidarflow::weak_labels::sample_weak_labels;

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let noisy = args.iter().any(|a| a == "--noisy");
    args.retain(|a| a != "--noisy");
    let (expand, merge) = if noisy {
        (ExpandConfig::NOISY, MergeConfig::noisy())
    } else {
        (ExpandConfig::OUTDOOR, MergeConfig::outdoor())
    };
    let Some(bin) = args.first() else {
        eprintln!("usage: segments_bev SWEEP.bin [LABELS.label] [--noisy]");
        std::process::exit(2);
    };
    let classes = ClassTable::default();
    let raw = read_velodyne(Path::new(bin)).unwrap_or_else(|e| panic!("{e}"));
    let (cloud, keep) = without_no_returns(&raw);
    let mut frame = Frame::new(0, 0, "velo_link", cloud);
    if let Some(label) = args.get(1) {
        let (semantic, _) =
            read_semantic_labels(Path::new(label), raw.len(), &classes).unwrap_or_else(|e| panic!("{e}"));
        let semantic: Vec<u16> = keep.iter().map(|&i| semantic[i]).collect();
        frame.weak_labels = sample_weak_labels(&semantic, 20, &mut Rng::new(0, 7));
    }
    lidarflow::geometry::annotate(&mut frame, Default::default());
    lidarflow::cluster::annotate(&mut frame, expand).unwrap();
    lidarflow::merge::annotate(&mut frame, &merge, &classes).unwrap();
    let a = &frame.annotations;
    let segment = a.segment.as_ref().unwrap();
    println!(
        "{bin}: {} points, {} clusters, {} segments ({:.1} points each)",
        frame.len(),
        a.clusters.len(),
        a.segments.len(),
        frame.len() as f64 / a.segments.len() as f64
    );
    let name = Path::new(bin).file_stem().unwrap().to_string_lossy();
    // `kitti/000000.bin` → kitti_000000; `sequences/05/velodyne/000010.bin` → 05_000010.
    let mut dir = Path::new(bin).parent();
    if dir.and_then(|d| d.file_name()).is_some_and(|n| n == "velodyne") {
        dir = dir.and_then(|d| d.parent());
    }
    let parent = dir
        .and_then(|p| p.file_name())
        .map_or(String::new(), |p| format!("{}_", p.to_string_lossy()));
    std::fs::create_dir_all("docs/img").unwrap();
    let colour = |i: usize| id_colour(segment[i]);
    let out = format!(
        "docs/img/segments_{parent}{name}{}.png",
        if noisy { "_noisy" } else { "" }
    );
    common::bird_eye_png(&frame.points, 50.0, colour, Path::new(&out));
}
