#!/usr/bin/env python3
"""Check an MCAP written by lidarflow with the ecosystem's own readers.

    check_output.py replay INPUT.mcap OUTPUT.mcap
        Every input message is in the output unchanged (passthrough); every input
        cloud has a labelled cloud on /lidarflow/labels with the same log time,
        stamp and frame id, one entry per input point, x/y/z/intensity equal to the
        input's bit for bit (NaN included), and a boxes message on /lidarflow/boxes.

    check_output.py exact OUTPUT.mcap EXPECTED.json
        The labelled clouds and boxes decode to exactly the values in EXPECTED.json.

Prints one JSON line of what it checked; exits 1 with a message on any mismatch.
"""
import base64
import json
import sys
from types import SimpleNamespace

import numpy as np
from mcap.reader import make_reader
from mcap_ros1.decoder import DecoderFactory as Ros1Decoder
from mcap_ros2.decoder import DecoderFactory as Ros2Decoder
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoder

CLOUD_SCHEMAS = {"sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2", "foxglove.PointCloud"}
ROS_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
FOX_TYPES = {1: "u1", 2: "i1", 3: "u2", 4: "i2", 5: "u4", 6: "i4", 7: "f4", 8: "f8"}


def fail(message):
    print(f"check_output: {message}", file=sys.stderr)
    sys.exit(1)


FOX_NAMES = ["UNKNOWN", "UINT8", "INT8", "UINT16", "INT16", "UINT32", "INT32", "FLOAT32", "FLOAT64"]


def json_pointcloud(data):
    """foxglove.PointCloud in JSON, shaped like the protobuf message (no JSON decoder ships with mcap)."""
    v = json.loads(data)
    fields = [SimpleNamespace(name=f["name"], offset=f["offset"],
                              type=f["type"] if isinstance(f["type"], int) else FOX_NAMES.index(f["type"]))
              for f in v["fields"]]
    ts = SimpleNamespace(seconds=v["timestamp"]["sec"], nanos=v["timestamp"]["nsec"])
    return SimpleNamespace(timestamp=ts, frame_id=v["frame_id"], point_stride=v["point_stride"],
                           fields=fields, data=base64.b64decode(v["data"]))


def decoded(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        factories = [Ros2Decoder(), Ros1Decoder(), ProtobufDecoder()]
        decoders = {}
        out = []
        for s, c, m in reader.iter_messages(log_time_order=False):
            if c.message_encoding == "json":
                if s.name != "foxglove.PointCloud":
                    continue
                out.append((s, c, m, json_pointcloud(m.data)))
                continue
            key = (c.message_encoding, s.id)
            if key not in decoders:
                decoders[key] = next(d for d in (fac.decoder_for(c.message_encoding, s) for fac in factories) if d)
            out.append((s, c, m, decoders[key](m.data)))
        return out


def raw(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        return summary, [(s, c, m) for s, c, m in reader.iter_messages(log_time_order=False)]


def cloud_arrays(schema_name, msg, raw_data=None):
    """Columns of a cloud as numpy arrays in input order, by field name."""
    if schema_name == "foxglove.PointCloud":
        fields = [(f.name, f.offset, FOX_TYPES[f.type]) for f in msg.fields]
        step, data, big, width, height, row_step = msg.point_stride, bytes(msg.data), False, None, 1, None
        width = len(data) // step if step else 0
        row_step = width * step
        stamp = msg.timestamp.seconds * 10**9 + msg.timestamp.nanos
        frame_id = msg.frame_id
    else:
        fields = [(f.name, f.offset, ROS_TYPES[f.datatype]) for f in msg.fields]
        step, data, big = msg.point_step, bytes(msg.data), bool(msg.is_bigendian)
        width, height, row_step = msg.width, msg.height, msg.row_step
        st = msg.header.stamp
        stamp = (st.sec * 10**9 + st.nanosec) if hasattr(st, "nanosec") else (st.secs * 10**9 + st.nsecs)
        frame_id = msg.header.frame_id
    order = ">" if big else "<"
    rows = [data[r * row_step : r * row_step + width * step] for r in range(height)]
    packed = b"".join(rows)
    cols = {}
    for name, offset, typ in fields:
        dt = np.dtype({"names": [name], "formats": [order + typ], "offsets": [offset], "itemsize": step})
        cols[name] = np.frombuffer(packed, dtype=dt)[name]
    return cols, stamp, frame_id, width * height


def intensity_of(cols):
    for n in ("intensity", "i", "reflectance", "reflectivity"):
        if n in cols:
            return cols[n].astype(np.float32)
    return None


def replay(input_path, output_path):
    _, inputs = raw(input_path)
    out_summary, outputs = raw(output_path)
    out_by_topic = {}
    for s, c, m in outputs:
        out_by_topic.setdefault(c.topic, []).append(m)
    # Passthrough: same topic, same bytes, same times, same schema.
    for s, c, m in inputs:
        if c.topic.startswith("/lidarflow/"):
            continue
        got = out_by_topic.get(c.topic, [])
        if not any(o.data == m.data and o.log_time == m.log_time and o.publish_time == m.publish_time for o in got):
            fail(f"input message on {c.topic} at {m.log_time} is not in the output unchanged")
    for s, c, _ in outputs:
        if c.topic.startswith("/lidarflow/"):
            continue
        src = next(sc for sc, cc, _ in inputs if cc.topic == c.topic)
        if src is not None and (s.name, s.encoding, s.data) != (src.name, src.encoding, src.data):
            fail(f"schema of {c.topic} changed in passthrough")

    in_clouds = [(s, c, m, d) for s, c, m, d in decoded(input_path) if s.name in CLOUD_SCHEMAS and not c.topic.startswith("/lidarflow/") and "/truth/" not in c.topic]
    out_dec = decoded(output_path)
    labels = [(s, c, m, d) for s, c, m, d in out_dec if c.topic == "/lidarflow/labels"]
    boxes = [(s, c, m, d) for s, c, m, d in out_dec if c.topic == "/lidarflow/boxes"]
    if len(labels) != len(in_clouds) or len(boxes) != len(in_clouds):
        fail(f"{len(in_clouds)} input clouds but {len(labels)} labelled clouds and {len(boxes)} box messages")
    for (si, ci, mi, di), (so, co, mo, do) in zip(sorted(in_clouds, key=lambda t: t[2].log_time), sorted(labels, key=lambda t: t[2].log_time)):
        if mi.log_time != mo.log_time:
            fail(f"labels logged at {mo.log_time}, input at {mi.log_time}")
        icols, istamp, iframe, n = cloud_arrays(si.name, di)
        ocols, ostamp, oframe, m = cloud_arrays(so.name, do)
        if (istamp, iframe) != (ostamp, oframe):
            fail(f"stamp/frame {ostamp}/{oframe} != input {istamp}/{iframe}")
        if m != n:
            fail(f"labelled cloud has {m} points, input {n}")
        for name in ("x", "y", "z"):
            a = icols[name].astype(np.float32).view(np.uint32)
            b = ocols[name].astype(np.float32).view(np.uint32)
            if not np.array_equal(a, b):
                fail(f"{name} differs from the input at log time {mi.log_time}")
        inten = intensity_of(icols)
        if inten is not None and not np.array_equal(inten.view(np.uint32), ocols["intensity"].view(np.uint32)):
            fail("intensity differs from the input")
        for name, typ in (("semantic", np.uint16), ("instance", np.uint32), ("cluster", np.uint32), ("segment", np.uint32)):
            if name not in ocols or ocols[name].dtype.type != typ or len(ocols[name]) != n:
                fail(f"label field {name} missing, mistyped or of the wrong length")
    encodings = sorted({so.name for so, _, _, _ in labels} | {so.name for so, _, _, _ in boxes})
    print(json.dumps({"clouds": len(in_clouds), "passthrough_messages": len(inputs), "schemas": encodings,
                      "compression": sorted({ci.compression for ci in out_summary.chunk_indexes})}))


def exact(output_path, expected_path):
    want = json.load(open(expected_path))
    out = decoded(output_path)
    labels = [(s, m, d) for s, c, m, d in out if c.topic == want["labels_topic"]]
    boxes = [(s, m, d) for s, c, m, d in out if c.topic == want["boxes_topic"]]
    if len(labels) != 1 or len(boxes) != 1:
        fail(f"expected one labelled cloud and one boxes message, got {len(labels)} and {len(boxes)}")
    s, m, d = labels[0]
    cols, stamp, frame_id, n = cloud_arrays(s.name, d)
    if s.name != want["labels_schema"]:
        fail(f"labels schema {s.name}, expected {want['labels_schema']}")
    if (stamp, frame_id, m.log_time) != (want["stamp_ns"], want["frame_id"], want["log_time_ns"]):
        fail(f"stamp/frame/log time {stamp}/{frame_id}/{m.log_time}")
    for name in ("semantic", "instance", "cluster", "segment"):
        if cols[name].tolist() != want[name]:
            fail(f"{name}: {cols[name].tolist()} != {want[name]}")
    for name in ("x", "y", "z", "intensity"):
        got = cols[name].astype(np.float32).view(np.uint32).tolist()
        if got != want[name + "_bits"]:
            fail(f"{name} bits {got} != {want[name + '_bits']}")
    s, m, d = boxes[0]
    got = []
    if s.name == "foxglove.SceneUpdate":
        if [x.type for x in d.deletions] != [1]:
            fail("a scene update must first delete the previous boxes")
        for e in d.entities:
            cube = e.cubes[0]
            meta = {kv.key: kv.value for kv in e.metadata}
            q = cube.pose.orientation
            got.append({"class": meta["class"], "score": float(meta["score"]), "instance": int(meta["instance"]),
                        "center": [cube.pose.position.x, cube.pose.position.y, cube.pose.position.z],
                        "size": [cube.size.x, cube.size.y, cube.size.z], "quaternion": [q.x, q.y, q.z, q.w]})
    else:
        for det in d.detections:
            h = det.results[0].hypothesis
            p, q, sz = det.bbox.center.position, det.bbox.center.orientation, det.bbox.size
            got.append({"class": h.class_id, "score": h.score, "instance": int(det.id),
                        "center": [p.x, p.y, p.z], "size": [sz.x, sz.y, sz.z], "quaternion": [q.x, q.y, q.z, q.w]})
    if s.name != want["boxes_schema"]:
        fail(f"boxes schema {s.name}, expected {want['boxes_schema']}")
    if len(got) != len(want["boxes"]):
        fail(f"{len(got)} boxes, expected {len(want['boxes'])}")
    for g, w in zip(got, want["boxes"]):
        for k in ("class", "instance"):
            if g[k] != w[k]:
                fail(f"box {k} {g[k]} != {w[k]}")
        for k in ("score",):
            if abs(g[k] - w[k]) > 1e-6:
                fail(f"box score {g[k]} != {w[k]}")
        for k in ("center", "size", "quaternion"):
            if any(abs(a - b) > 1e-6 for a, b in zip(g[k], w[k])):
                fail(f"box {k} {g[k]} != {w[k]}")
    print(json.dumps({"points": n, "boxes": len(got), "labels_schema": want["labels_schema"], "boxes_schema": s.name}))


if __name__ == "__main__":
    if len(sys.argv) != 4 or sys.argv[1] not in ("replay", "exact"):
        fail(__doc__)
    (replay if sys.argv[1] == "replay" else exact)(sys.argv[2], sys.argv[3])
