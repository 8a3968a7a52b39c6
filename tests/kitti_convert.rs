//! The KITTI converter: real sweeps with exact coordinates, label_2 boxes in
//! the LiDAR frame against values computed by hand, SemanticKITTI labels, and
//! errors that name the file and line.

mod common;

use std::path::Path;

use lidarflow::convert::kitti::{convert, read_label2, VeloToRect};
use lidarflow::io::mcap_reader::{McapReader, ReadOptions};
use lidarflow::weak_labels::LabelCount;
use lidarflow::{ClassTable, Frame};

fn read_back(path: &Path) -> Vec<Frame> {
    let mut source = McapReader::open(path, ReadOptions::default()).unwrap();
    std::iter::from_fn(|| source.next_frame().unwrap()).collect()
}

fn write(path: &Path, text: &str) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, text).unwrap();
}

fn write_bin(path: &Path, points: &[[f32; 4]]) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(
        path,
        points
            .iter()
            .flatten()
            .flat_map(|v| v.to_le_bytes())
            .collect::<Vec<u8>>(),
    )
    .unwrap();
}

const TR: &str = "Tr_velo_to_cam: 0 -1 0 0 0 0 -1 -0.08 1 0 0 -0.27\n";

#[test]
fn real_sweeps_convert_with_exact_coordinates() {
    let Some(kitti) = common::shared_data("kitti") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("kitti.mcap");
    let report = convert(&kitti, &out, LabelCount::Count(20), 0).unwrap();
    assert_eq!(report.frames, 2);
    let frames = read_back(&out);
    for (frame, (name, n)) in frames
        .iter()
        .zip([("000000.bin", 125_635usize), ("000003.bin", 121_795)])
    {
        let bytes = std::fs::read(kitti.join(name)).unwrap();
        assert_eq!(frame.len(), n);
        assert_eq!(frame.frame_id, "velo_link");
        assert_eq!(frame.topic, "/kitti/velo/pointcloud");
        for (i, p) in bytes.chunks_exact(16).enumerate() {
            let v = |k: usize| f32::from_le_bytes(p[4 * k..4 * k + 4].try_into().unwrap()).to_bits();
            let got = [
                frame.points.x[i],
                frame.points.y[i],
                frame.points.z[i],
                frame.points.intensity[i],
            ]
            .map(f32::to_bits);
            assert_eq!(got, [v(0), v(1), v(2), v(3)], "point {i} of {name}");
        }
    }
    assert_eq!(
        frames[1].stamp_ns - frames[0].stamp_ns,
        100_000_000,
        "10 Hz without timestamps"
    );
}

#[test]
fn label2_boxes_reach_the_lidar_frame_as_computed_by_hand() {
    let dir = tempfile::tempdir().unwrap();
    let classes = ClassTable::default();
    let label = dir.path().join("label.txt");
    write(&label, "Car 0.00 0 -1.57 100 150 300 250 1.5 1.6 3.9 2.0 1.7 10.0 0.3\nDontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 -1000 -1000 -10\n");

    // R0_rect = identity: velo = Rᵀ(rect − t) with R the Tr rotation.
    // Centre (2.0, 1.7 − 0.75, 10.0) → velo (10.27, −2.0, −1.03); yaw = −ry − π/2.
    let calib = dir.path().join("calib_identity.txt");
    write(
        &calib,
        &format!("P2: 1 0 0 0 0 1 0 0 0 0 1 0\nR0_rect: 1 0 0 0 1 0 0 0 1\n{TR}"),
    );
    let (boxes, ignore) = read_label2(&label, &VeloToRect::from_calib(&calib).unwrap(), &classes).unwrap();
    assert_eq!(boxes.len(), 1);
    assert!(ignore.is_empty(), "a DontCare without 3D values gives no 3D region");
    let b = boxes[0];
    let close = |a: f32, b: f64| (a as f64 - b).abs() < 1e-5;
    assert!(
        close(b.center[0], 10.27) && close(b.center[1], -2.0) && close(b.center[2], -1.03),
        "{:?}",
        b.center
    );
    assert_eq!(b.size, [3.9, 1.6, 1.5]);
    assert!(close(b.yaw, -0.3 - std::f64::consts::FRAC_PI_2), "{}", b.yaw);
    assert_eq!(b.class, classes.id("car").unwrap());

    // R0_rect = 90° about the camera's y: cam = R0ᵀ·rect = (−10, 0.95, 2) → velo (2.27, 10.0, −1.03);
    // heading (cos .3, 0, −sin .3) → cam (sin .3, 0, cos .3) → velo (cos .3, −sin .3, 0): yaw = −0.3.
    let calib = dir.path().join("calib_rotated.txt");
    write(&calib, &format!("R0_rect: 0 0 1 0 1 0 -1 0 0\n{TR}"));
    let (boxes, _) = read_label2(&label, &VeloToRect::from_calib(&calib).unwrap(), &classes).unwrap();
    let b = boxes[0];
    assert!(
        close(b.center[0], 2.27) && close(b.center[1], 10.0) && close(b.center[2], -1.03),
        "{:?}",
        b.center
    );
    assert!(close(b.yaw, -0.3), "{}", b.yaw);
}

#[test]
fn object_layout_with_semantic_labels_and_missing_files() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let pts = [[10.0, -2.0, -1.0, 0.5], [1.0, 1.0, -1.7, 0.1], [3.0, 4.0, 0.0, 0.9]];
    write_bin(&root.join("velodyne/000000.bin"), &pts);
    write_bin(&root.join("velodyne/000001.bin"), &pts);
    write(
        &root.join("label_2/000000.txt"),
        "Pedestrian 0 0 0 0 0 0 0 1.8 0.6 0.8 2.0 1.7 10.0 0.0\n",
    );
    write(&root.join("calib/000000.txt"), TR);
    // SemanticKITTI: car (10) instance 7, road (40), moving-person (254) instance 3.
    let raw: [u32; 3] = [7 << 16 | 10, 40, 3 << 16 | 254];
    std::fs::create_dir_all(root.join("labels")).unwrap();
    std::fs::write(
        root.join("labels/000000.label"),
        raw.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>(),
    )
    .unwrap();
    let out = root.join("out.mcap");
    let report = convert(root, &out, LabelCount::Count(2), 1).unwrap();
    assert_eq!((report.frames, report.with_boxes, report.with_labels), (2, 1, 1));
    // The object benchmark has no times: stamped at 10 Hz, said once.
    assert!(report.warnings[0].contains("10 Hz"), "{:?}", report.warnings);
    let frame_warnings = &report.warnings[1..];
    assert_eq!(
        frame_warnings.len(),
        2,
        "frame 1 has neither label_2/calib nor .label: {:?}",
        report.warnings
    );
    assert!(frame_warnings[0].contains("000001") && frame_warnings[0].contains("without boxes"));
    let frames = read_back(&out);
    let classes = ClassTable::default();
    let t = frames[0].truth.as_ref().unwrap();
    assert_eq!(
        t.semantic.as_deref(),
        Some(
            &[
                classes.id("car").unwrap(),
                classes.id("road").unwrap(),
                classes.id("person").unwrap()
            ][..]
        )
    );
    let inst = t.instance.as_ref().unwrap();
    assert!(inst[0] != 0 && inst[1] == 0 && inst[2] != 0 && inst[0] != inst[2]);
    assert_eq!(t.boxes.len(), 1);
    assert_eq!(t.boxes[0].class, classes.id("person").unwrap());
    assert_eq!(frames[0].weak_labels.len(), 2);
    for w in &frames[0].weak_labels {
        assert_eq!(t.semantic.as_ref().unwrap()[w.point as usize], w.class);
    }
    assert!(frames[1].truth.is_none());
}

#[test]
fn bad_input_names_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    std::fs::create_dir_all(root.join("velodyne")).unwrap();
    std::fs::write(root.join("velodyne/000000.bin"), [0u8; 20]).unwrap();
    let err = convert(root, &root.join("a.mcap"), LabelCount::Count(0), 0)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("000000.bin") && err.contains("not a multiple of 16"),
        "{err}"
    );

    write_bin(&root.join("velodyne/000000.bin"), &[[1.0, 2.0, 3.0, 0.5]]);
    write(
        &root.join("label_2/000000.txt"),
        "Car 0 0 0 0 0 0 0 1.5 1.6 3.9 2.0 1.7 10.0 0.3\nCar 0 0 0 1.5 1.6\n",
    );
    write(&root.join("calib/000000.txt"), TR);
    let err = convert(root, &root.join("b.mcap"), LabelCount::Count(0), 0)
        .unwrap_err()
        .to_string();
    assert!(err.contains("label_2/000000.txt:2: 6 fields, expected 15"), "{err}");

    write(
        &root.join("label_2/000000.txt"),
        "Car 0 0 0 0 0 0 0 1.5 1.6 3.9 2.0 1.7 10.0 0.3\n",
    );
    write(&root.join("calib/000000.txt"), "R0_rect: 1 0 0 0 1 0 0 0 1\n");
    let err = convert(root, &root.join("c.mcap"), LabelCount::Count(0), 0)
        .unwrap_err()
        .to_string();
    assert!(err.contains("calib/000000.txt: no Tr_velo_to_cam"), "{err}");
    // What was written before the error is a finished log.
    assert!(
        lidarflow::io::mcap_reader::read_summary(&mut std::fs::File::open(root.join("c.mcap")).unwrap())
            .unwrap()
            .is_some()
    );
}

#[test]
fn no_return_padding_is_dropped_and_the_rest_kept_in_order() {
    let mut cloud = lidarflow::PointCloud::default();
    cloud.push(1.0, 2.0, 3.0, 0.5);
    cloud.push(0.0, 0.0, 0.0, 0.0);
    cloud.push(0.0, 0.0, -1.5, 0.25);
    let (kept, index) = lidarflow::convert::kitti::without_no_returns(&cloud);
    assert_eq!(index, vec![0, 2]);
    assert_eq!(kept.z, vec![3.0, -1.5]);
    assert_eq!(kept.intensity, vec![0.5, 0.25]);
}

/// A SemanticKITTI root converts every sequence, a log each; `--sequences`
/// chooses; a sequence without times.txt is stamped at 10 Hz with a warning.
#[test]
fn every_sequence_of_a_semantic_kitti_root_becomes_its_own_log() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("kitti");
    for (seq, frames) in [("00", 2), ("03", 3), ("07", 1)] {
        let velodyne = root.join(format!("sequences/{seq}/velodyne"));
        std::fs::create_dir_all(&velodyne).unwrap();
        for f in 0..frames {
            write_bin(
                &velodyne.join(format!("{f:06}.bin")),
                &[[1.0, 2.0, 3.0, 0.5], [4.0, 5.0, 6.0, 0.25]],
            );
        }
        if seq != "07" {
            let times: String = (0..frames).map(|f| format!("{:.6}\n", 0.125 * f as f64)).collect();
            write(&root.join(format!("sequences/{seq}/times.txt")), &times);
        }
    }
    let out = dir.path().join("log.mcap");
    let logs = lidarflow::convert::kitti::convert_all(&root, &out, LabelCount::Count(0), 0, None).unwrap();
    let names: Vec<String> = logs
        .iter()
        .map(|(p, _)| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["log-00.mcap", "log-03.mcap", "log-07.mcap"]);
    let frames: Vec<usize> = logs.iter().map(|(p, _)| read_back(p).len()).collect();
    assert_eq!(frames, [2, 3, 1]);
    let seq03 = read_back(&logs[1].0);
    assert_eq!(
        seq03[2].stamp_ns - seq03[0].stamp_ns,
        250_000_000,
        "stamps from times.txt"
    );
    assert!(logs[1].1.warnings.is_empty());
    assert!(
        logs[2]
            .1
            .warnings
            .iter()
            .any(|w| w.contains("times.txt") && w.contains("10 Hz")),
        "{:?}",
        logs[2].1.warnings
    );
    // One chosen sequence is written to `out` itself.
    let one = dir.path().join("one.mcap");
    let chosen = ["03".to_string()];
    let logs = lidarflow::convert::kitti::convert_all(&root, &one, LabelCount::Count(0), 0, Some(&chosen)).unwrap();
    assert_eq!(logs.len(), 1);
    assert_eq!(logs[0].0, one);
    assert_eq!(read_back(&one).len(), 3);
    let wrong = ["05".to_string()];
    let err = lidarflow::convert::kitti::convert_all(&root, &one, LabelCount::Count(0), 0, Some(&wrong))
        .unwrap_err()
        .to_string();
    assert!(err.contains("no sequence 05") && err.contains("00, 03, 07"), "{err}");
}
