//! The simulated drive log: reproducible, consistent ground truth, weak labels
//! that are real points of their class, and a log `mcap-source` reads back.

use std::collections::HashMap;
use std::sync::Arc;

use lidarflow::io::drive_log::DriveLogWriter;
use lidarflow::io::mcap_reader::{McapReader, ReadOptions};
use lidarflow::ops::SimSource;
use lidarflow::sim::{SimConfig, Simulator};
use lidarflow::weak_labels::LabelCount;
use lidarflow::{ClassTable, Frame, Pipeline};

fn simulate_to(path: &std::path::Path, seed: u64, frames: u64) {
    let classes = Arc::new(ClassTable::default());
    let mut p = Pipeline::new("sim");
    p.source(
        "source",
        SimSource::new(
            SimConfig {
                seed,
                frames,
                ..Default::default()
            },
            &classes,
            0.0,
        ),
    );
    p.sink("sink", "source", DriveLogWriter::create(path, "/sim", classes).unwrap());
    p.run(&Default::default()).unwrap().into_result().unwrap();
}

#[test]
fn same_seed_same_bytes_other_seed_other_drive() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        dir.path().join("a.mcap"),
        dir.path().join("b.mcap"),
        dir.path().join("c.mcap"),
    );
    simulate_to(&a, 7, 3);
    simulate_to(&b, 7, 3);
    simulate_to(&c, 8, 3);
    let (a, b, c) = (
        std::fs::read(a).unwrap(),
        std::fs::read(b).unwrap(),
        std::fs::read(c).unwrap(),
    );
    assert!(a == b, "same seed must give the same bytes");
    assert!(a != c, "another seed gives another drive");
}

fn frames(seed: u64, n: u64) -> (Vec<Frame>, ClassTable) {
    let classes = ClassTable::default();
    let sim = Simulator::new(
        SimConfig {
            seed,
            frames: n,
            ..Default::default()
        },
        &classes,
    );
    ((0..n).map(|k| sim.frame(k)).collect(), classes)
}

#[test]
fn frames_look_like_an_hdl64_sweep() {
    let (frames, classes) = frames(3, 5);
    for f in &frames {
        assert!((100_000..=130_000).contains(&f.len()), "{} points", f.len());
        let semantic = f.truth.as_ref().unwrap().semantic.as_ref().unwrap();
        let share =
            |name: &str| semantic.iter().filter(|&&c| c == classes.id(name).unwrap()).count() as f64 / f.len() as f64;
        assert!(share("road") > 0.2, "road {:.2}", share("road"));
        for name in ["sidewalk", "terrain", "building", "car", "vegetation"] {
            assert!(share(name) > 0.001, "{name} missing");
        }
        assert_eq!(f.points.ring.as_ref().unwrap().iter().copied().max(), Some(63));
    }
    // The ego moves 1 m per frame at 10 m/s, 10 Hz.
    let dx = frames[1].ego_pose.unwrap().translation[0] - frames[0].ego_pose.unwrap().translation[0];
    assert!((dx - 1.0).abs() < 1e-6);
}

#[test]
fn class_and_instance_ids_are_consistent() {
    let (frames, classes) = frames(5, 3);
    for f in &frames {
        let t = f.truth.as_ref().unwrap();
        let (semantic, instance) = (t.semantic.as_ref().unwrap(), t.instance.as_ref().unwrap());
        let mut class_of: HashMap<u32, u16> = HashMap::new();
        for (&c, &i) in semantic.iter().zip(instance) {
            assert_ne!(c, 0, "every simulated point has a class");
            assert_eq!(
                i != 0,
                classes.is_thing(c),
                "instances exactly on thing classes ({})",
                classes.get(c).unwrap().name
            );
            if i != 0 {
                assert_eq!(*class_of.entry(i).or_insert(c), c, "instance {i} has one class");
            }
        }
        for b in &t.boxes {
            assert_eq!(
                class_of.get(&b.instance),
                Some(&b.class),
                "box {} has its points' class",
                b.instance
            );
        }
    }
}

#[test]
fn every_truth_box_contains_the_points_of_its_instance() {
    let (frames, _) = frames(11, 4);
    let mut checked = 0;
    for f in &frames {
        let t = f.truth.as_ref().unwrap();
        let instance = t.instance.as_ref().unwrap();
        for b in &t.boxes {
            let (s, c) = b.yaw.sin_cos();
            let margin = 0.1; // range noise σ = 2 cm
            let mut count = 0;
            for i in (0..f.len()).filter(|&i| instance[i] == b.instance) {
                let (dx, dy, dz) = (
                    f.points.x[i] - b.center[0],
                    f.points.y[i] - b.center[1],
                    f.points.z[i] - b.center[2],
                );
                let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
                assert!(
                    lx.abs() <= b.size[0] / 2.0 + margin
                        && ly.abs() <= b.size[1] / 2.0 + margin
                        && dz.abs() <= b.size[2] / 2.0 + margin,
                    "point {i} outside box of instance {}",
                    b.instance
                );
                count += 1;
            }
            assert!(count >= 5, "boxes are given for things with at least 5 points");
            checked += 1;
        }
        let boxed: std::collections::HashSet<u32> = t.boxes.iter().map(|b| b.instance).collect();
        let mut counts: HashMap<u32, usize> = HashMap::new();
        for &i in instance.iter().filter(|&&i| i != 0) {
            *counts.entry(i).or_default() += 1;
        }
        for (i, n) in counts {
            assert_eq!(boxed.contains(&i), n >= 5, "instance {i} with {n} points");
        }
    }
    assert!(checked > 10, "only {checked} boxes checked");
}

#[test]
fn weak_labels_are_real_points_of_their_class() {
    let classes = ClassTable::default();
    for (labels, expected) in [
        (LabelCount::Count(20), 20usize),
        (LabelCount::Count(200), 200),
        (LabelCount::Fraction(0.001), 0),
    ] {
        let sim = Simulator::new(
            SimConfig {
                seed: 2,
                frames: 1,
                labels,
                ..Default::default()
            },
            &classes,
        );
        let f = sim.frame(0);
        let semantic = f.truth.as_ref().unwrap().semantic.as_ref().unwrap();
        let want = if expected == 0 {
            (f.len() as f64 * 0.001).round() as usize
        } else {
            expected
        };
        assert_eq!(f.weak_labels.len(), want);
        let mut seen = std::collections::HashSet::new();
        for w in &f.weak_labels {
            assert!(seen.insert(w.point), "labels are distinct points");
            assert_eq!(semantic[w.point as usize], w.class);
        }
    }
    assert_eq!(LabelCount::parse("0.1%").unwrap(), LabelCount::Fraction(0.001));
    assert_eq!(LabelCount::parse("50").unwrap(), LabelCount::Count(50));
    assert!(LabelCount::parse("lots").is_err());
}

#[test]
fn the_log_reads_back_into_the_same_frames() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("drive.mcap");
    simulate_to(&path, 4, 2);
    let (direct, _) = frames(4, 2);
    let mut source = McapReader::open(&path, ReadOptions::default()).unwrap();
    assert_eq!(source.len_hint(), Some(2), "truth clouds are not counted as input");
    for want in &direct {
        let got = source.next_frame().unwrap().unwrap();
        assert_eq!(got.topic, "/sim/velo/pointcloud");
        assert_eq!(got.points, want.points);
        assert_eq!(
            (got.stamp_ns, got.log_time_ns, &got.frame_id),
            (want.stamp_ns, want.log_time_ns, &want.frame_id)
        );
        assert_eq!(got.weak_labels, want.weak_labels);
        assert_eq!(got.ego_pose, want.ego_pose);
        let (gt, wt) = (got.truth.unwrap(), want.truth.as_ref().unwrap());
        assert_eq!(gt.semantic, wt.semantic);
        assert_eq!(gt.instance, wt.instance);
        assert_eq!(gt.boxes.len(), wt.boxes.len());
        for (g, w) in gt.boxes.iter().zip(&wt.boxes) {
            assert_eq!((g.class, g.instance), (w.class, w.instance));
            assert!(g.center.iter().zip(w.center).all(|(a, b)| (a - b).abs() < 1e-5));
            assert!((g.yaw - w.yaw).abs() < 1e-6);
        }
    }
    assert!(source.next_frame().unwrap().is_none());
}
