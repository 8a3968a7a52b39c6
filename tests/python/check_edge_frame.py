#!/usr/bin/env python3
"""Decode a lidarflow.EdgeFrame with the committed schema, compiled here by
protoc (grpcio-tools), independently of the Rust codec; print what it holds
as JSON for the Rust test to compare with the frame it encoded.

    python3 tests/python/check_edge_frame.py FRAME.bin data_schema/lidarflow
"""
import importlib, json, struct, sys, tempfile
from grpc_tools import protoc

frame_path, proto_dir = sys.argv[1], sys.argv[2]
out = tempfile.mkdtemp()
if protoc.main(["protoc", f"-I{proto_dir}", f"--python_out={out}", f"{proto_dir}/edge_frame.proto"]) != 0:
    sys.exit("protoc failed on edge_frame.proto")
sys.path.insert(0, out)
pb = importlib.import_module("edge_frame_pb2")

msg = pb.EdgeFrame()
msg.ParseFromString(open(frame_path, "rb").read())

def f32(b):
    return list(struct.unpack(f"<{len(b) // 4}f", b))

def u32(b):
    return list(struct.unpack(f"<{len(b) // 4}I", b))

def u16(b):
    return list(struct.unpack(f"<{len(b) // 2}H", b))

a = msg.annotations
print(json.dumps({
    "ticket": msg.ticket,
    "seq": msg.seq,
    "stamp_ns": msg.stamp_ns,
    "frame_id": msg.frame_id,
    "ecosystem": msg.ecosystem,
    "points": len(msg.points.x) // 4,
    "x_sum": sum(f32(msg.points.x)),
    "intensity_first": f32(msg.points.intensity)[:3],
    "weak_labels": [[l.point, l.__getattribute__("class")] for l in msg.weak_labels],
    "truth_boxes": len(msg.truth.boxes),
    "truth_semantic_sum": sum(u16(msg.truth.semantic)),
    "has_knn": a.HasField("knn"),
    "cluster_sum": sum(u32(a.cluster)),
    "clusters": len(a.clusters.size) // 4,
    "cluster_sizes_sum": sum(u32(a.clusters.size)),
    "pseudo_labels_sum": sum(u16(a.pseudo_labels)),
    "segment_sum": sum(u32(a.segment)),
    "segments": len(a.segments.size) // 4,
    "segment_sizes_sum": sum(u32(a.segments.size)),
    "instance_sum": sum(u32(a.instance)),
    "normals_z_first": f32(a.normals)[2:3],
    "ego_translation": list(msg.ego_pose.translation),
}))
