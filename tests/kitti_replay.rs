//! The real KITTI sweeps in `../shared/data/kitti/` round-trip through the
//! replay pipeline: the MCAP is written by the Python ROS 2 writer, and our
//! output is read back by the Python readers and by us, positions bit for bit.

mod common;

use std::path::Path;
use std::process::Command;

use common::{check_with_python, python_ready, root, shared_data};
use lidarflow::io::mcap_reader::{McapReader, ReadOptions};
use lidarflow::pipeline::PipelineFile;

fn read_bin(path: &Path) -> Vec<[f32; 4]> {
    let bytes = std::fs::read(path).unwrap();
    bytes
        .chunks_exact(16)
        .map(|p| std::array::from_fn(|k| f32::from_le_bytes(p[4 * k..4 * k + 4].try_into().unwrap())))
        .collect()
}

#[test]
fn kitti_frames_round_trip_through_replay() {
    let Some(kitti) = shared_data("kitti") else { return };
    if !python_ready() {
        return;
    }
    let bins = [kitti.join("000000.bin"), kitti.join("000003.bin")];
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("kitti.mcap");
    let status = Command::new("python3")
        .arg(root().join("tests/python/kitti_to_mcap.py"))
        .arg(&input)
        .args(&bins)
        .status()
        .unwrap();
    assert!(status.success());

    let output = dir.path().join("kitti.labels.mcap");
    let mut file = PipelineFile::load(&root().join("pipelines/replay.toml")).unwrap();
    file.set(&format!("source.path={}", input.display())).unwrap();
    file.set(&format!("sink.path={}", output.display())).unwrap();
    file.set(&format!("rerun.save={}", dir.path().join("kitti.rrd").display()))
        .unwrap();
    let report = common::run_to_end(&file);
    assert_eq!(report.node("sink").unwrap().frames_in, 2);

    let verdict = check_with_python(&[Path::new("replay"), &input, &output]);
    assert!(verdict.contains("\"clouds\": 2"), "{verdict}");

    // Our reader on our output: the labelled clouds hold every KITTI point, bit for bit.
    let mut back = McapReader::open(
        &output,
        ReadOptions {
            topics: vec!["/lidarflow/labels".into()],
            ..Default::default()
        },
    )
    .unwrap();
    for (bin, expected_points) in bins.iter().zip([125_635usize, 121_795]) {
        let frame = back.next_frame().unwrap().unwrap();
        let want = read_bin(bin);
        assert_eq!(want.len(), expected_points);
        assert_eq!(frame.len(), expected_points);
        for (i, p) in want.iter().enumerate() {
            let got = [
                frame.points.x[i],
                frame.points.y[i],
                frame.points.z[i],
                frame.points.intensity[i],
            ];
            assert_eq!(
                got.map(f32::to_bits),
                p.map(f32::to_bits),
                "point {i} of {}",
                bin.display()
            );
        }
    }
}
