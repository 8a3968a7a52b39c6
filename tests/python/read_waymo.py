#!/usr/bin/env python3
"""Read a Waymo TFRecord independently of lidarflow: the TFRecord framing with
Python's struct (CRCs not checked here: lidarflow's own tests do), each record
parsed with the `protobuf` package against tests/python/waymo_subset.proto
(compiled with grpcio-tools' protoc into a temporary folder).

    read_waymo.py FILE.tfrecord

Prints one JSON line: per record the context name, timestamp, pose, laser
calibrations and laser labels, every double as the integer of its IEEE bits
(exact, whatever the JSON reader's float parsing).
"""
import importlib
import json
import os
import struct
import sys
import tempfile

from grpc_tools import protoc

HERE = os.path.dirname(os.path.abspath(__file__))


def load_module():
    out = tempfile.mkdtemp()
    rc = protoc.main(["protoc", f"-I{HERE}", f"--python_out={out}", os.path.join(HERE, "waymo_subset.proto")])
    if rc != 0:
        sys.exit(f"protoc failed ({rc})")
    sys.path.insert(0, out)
    return importlib.import_module("waymo_subset_pb2")


def records(path):
    data = open(path, "rb").read()
    pos = 0
    while pos < len(data):
        (length,) = struct.unpack_from("<Q", data, pos)
        pos += 12
        yield data[pos:pos + length]
        pos += length + 4


def bits(x):
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def all_bits(values):
    return [bits(v) for v in values]


def main(path):
    pb = load_module()
    out = []
    for raw in records(path):
        f = pb.Frame()
        f.ParseFromString(raw)
        out.append({
            "name": f.context.name,
            "timestamp_micros": f.timestamp_micros,
            "pose": all_bits(f.pose.transform),
            "calibrations": [{
                "name": c.name,
                "beam_inclinations": all_bits(c.beam_inclinations),
                "min": bits(c.beam_inclination_min),
                "max": bits(c.beam_inclination_max),
                "extrinsic": all_bits(c.extrinsic.transform),
            } for c in f.context.laser_calibrations],
            "labels": [{
                "box": all_bits([l.box.center_x, l.box.center_y, l.box.center_z, l.box.length, l.box.width,
                                 l.box.height, l.box.heading]),
                "type": l.type,
                "id": l.id,
                "points": l.num_lidar_points_in_box,
            } for l in f.laser_labels],
            "lasers": len(f.lasers),
        })
    print(json.dumps({"records": out}))


if __name__ == "__main__":
    main(sys.argv[1])
