//! The edge frame against an independent decoder: the committed schema
//! (`data_schema/lidarflow/edge_frame.proto`) compiled by protoc in Python reads
//! what the Rust codec writes, value for value.

mod common;

use std::process::Command;

use lidarflow::dist::codec::{encode, EncodeOptions};
use lidarflow::frame::Ecosystem;
use lidarflow::sim::{SimConfig, Simulator};
use lidarflow::ClassTable;

#[test]
fn the_committed_schema_reads_a_processed_frame() {
    if !common::python_imports("grpc_tools.protoc", "grpcio-tools") {
        return;
    }
    let classes = ClassTable::default();
    let sim = Simulator::new(
        SimConfig {
            seed: 5,
            frames: 2,
            ..Default::default()
        },
        &classes,
    );
    let mut frame = sim.frame(1);
    frame.ecosystem = Ecosystem::Ros2;
    lidarflow::geometry::annotate(&mut frame, Default::default());
    lidarflow::cluster::annotate(&mut frame, lidarflow::cluster::ExpandConfig::OUTDOOR).unwrap();
    lidarflow::merge::annotate(&mut frame, &lidarflow::merge::MergeConfig::outdoor(), &classes).unwrap();

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("frame.bin");
    std::fs::write(&path, encode(&frame, 77, EncodeOptions::default())).unwrap();
    let out = Command::new("python3")
        .arg(common::root().join("tests/python/check_edge_frame.py"))
        .arg(&path)
        .arg(common::root().join("data_schema/lidarflow"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let got: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();

    let a = &frame.annotations;
    let truth = frame.truth.as_ref().unwrap();
    let sum_u32 = |v: &[u32]| v.iter().map(|&x| x as u64).sum::<u64>();
    let sum_u16 = |v: &[u16]| v.iter().map(|&x| x as u64).sum::<u64>();
    assert_eq!(got["ticket"], 77);
    assert_eq!(got["seq"], frame.seq);
    assert_eq!(got["stamp_ns"], frame.stamp_ns);
    assert_eq!(got["frame_id"], frame.frame_id.as_str());
    assert_eq!(got["ecosystem"], 1);
    assert_eq!(got["points"], frame.len());
    // Python sums the f32 values as doubles in order: so does this.
    let x_sum: f64 = frame.points.x.iter().map(|&v| v as f64).sum();
    assert_eq!(got["x_sum"].as_f64().unwrap(), x_sum);
    let first: Vec<f64> = frame.points.intensity[..3].iter().map(|&v| v as f64).collect();
    assert_eq!(got["intensity_first"], serde_json::json!(first));
    let labels: Vec<[u64; 2]> = frame
        .weak_labels
        .iter()
        .map(|l| [l.point as u64, l.class as u64])
        .collect();
    assert_eq!(got["weak_labels"], serde_json::json!(labels));
    assert!(!labels.is_empty());
    assert_eq!(got["truth_boxes"], truth.boxes.len());
    assert_eq!(got["truth_semantic_sum"], sum_u16(truth.semantic.as_ref().unwrap()));
    assert_eq!(got["has_knn"], false, "the graph stays behind by default");
    assert_eq!(got["cluster_sum"], sum_u32(a.cluster.as_ref().unwrap()));
    assert_eq!(got["clusters"], a.clusters.len());
    assert_eq!(got["cluster_sizes_sum"], frame.len() as u64);
    assert_eq!(got["pseudo_labels_sum"], sum_u16(a.pseudo_labels.as_ref().unwrap()));
    assert_eq!(got["segment_sum"], sum_u32(a.segment.as_ref().unwrap()));
    assert_eq!(got["segments"], a.segments.len());
    assert!(a.segments.len() < a.clusters.len(), "the merge joined clusters");
    assert_eq!(got["segment_sizes_sum"], frame.len() as u64);
    assert_eq!(got["instance_sum"], sum_u32(a.instance.as_ref().unwrap()));
    assert_eq!(
        got["normals_z_first"],
        serde_json::json!([a.normals.as_ref().unwrap()[0][2] as f64])
    );
    let ego = frame.ego_pose.unwrap().translation;
    assert_eq!(got["ego_translation"], serde_json::json!(ego));
}
