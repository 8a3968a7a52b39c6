#!/usr/bin/env python3
"""A ROS 2 bag in rosbag2's SQLite storage, written by the `rosbags` package
(an independent writer), for lidarflow's rosbag2 and sensor-frame tests.

    write_rosbag2.py BAG_DIR

Writes /tf_static (base_link -> velodyne: translation 1.5, -0.25, 1.8), three
sensor_msgs/msg/PointCloud2 clouds on /points in base_link (a ground patch at
z = -0.3, a wall at x = 1.0 between base_link's origin and the sensor, one NaN
point; fields x, y, z, intensity f32 and ring u16) and a std_msgs/msg/String
on /chatter per cloud. Prints one JSON line with each cloud's stamp and its
points (x, y, z, intensity, ring) exactly as written.
"""
import json
import math
import struct
import sys

import numpy as np
from rosbags.rosbag2 import Writer
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types
SENSOR = (1.5, -0.25, 1.8)


def stamp(ns):
    return T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def header(ns, frame):
    return T["std_msgs/msg/Header"](stamp=stamp(ns), frame_id=frame)


def points(k):
    pts = []
    for i in range(12):
        for j in range(12):
            pts.append((3.0 + 0.25 * i + 0.01 * k, -1.5 + 0.25 * j, -0.3, float(i + j), 40))  # ground
    for i in range(10):
        for j in range(10):
            pts.append((1.0, -1.2 + 0.25 * i, 0.1 + 0.2 * j + 0.01 * k, 7.0, 20 + j))  # the wall
    pts.append((math.nan, 0.0, 0.0, 0.0, 0))
    # As stored: float32.
    return [tuple(struct.unpack("<4f", struct.pack("<4f", *p[:4]))) + (p[4],) for p in pts]


def cloud(ns, pts):
    pf = T["sensor_msgs/msg/PointField"]
    fields = [pf(name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate("x y z intensity".split())]
    fields.append(pf(name="ring", offset=16, datatype=4, count=1))
    data = b"".join(struct.pack("<4fH2x", *p) for p in pts)
    return T["sensor_msgs/msg/PointCloud2"](
        header=header(ns, "base_link"), height=1, width=len(pts), fields=fields, is_bigendian=False,
        point_step=20, row_step=20 * len(pts), data=np.frombuffer(data, dtype=np.uint8), is_dense=False)


def main(out):
    tf_type, pc_type, str_type = "tf2_msgs/msg/TFMessage", "sensor_msgs/msg/PointCloud2", "std_msgs/msg/String"
    t0 = 1_700_000_000_000_000_000
    frames = []
    with Writer(out, version=8) as w:
        tf = w.add_connection("/tf_static", tf_type, typestore=TS)
        pc = w.add_connection("/points", pc_type, typestore=TS)
        chatter = w.add_connection("/chatter", str_type, typestore=TS)
        mount = T["geometry_msgs/msg/TransformStamped"](
            header=header(t0, "base_link"), child_frame_id="velodyne",
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=SENSOR[0], y=SENSOR[1], z=SENSOR[2]),
                rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
        w.write(tf, t0, TS.serialize_cdr(T[tf_type](transforms=[mount]), tf_type))
        for k in range(3):
            ns = t0 + 100_000_000 * (k + 1)
            pts = points(k)
            w.write(pc, ns + 2_000_000, TS.serialize_cdr(cloud(ns, pts), pc_type))
            w.write(chatter, ns + 3_000_000, TS.serialize_cdr(T[str_type](data=f"hello {k}"), str_type))
            frames.append({"stamp_ns": ns, "points": [list(p) if not math.isnan(p[0]) else None for p in pts]})
    print(json.dumps({"frames": frames}))


if __name__ == "__main__":
    main(sys.argv[1])
