#!/usr/bin/env python3
"""An independent Zenoh peer (eclipse-zenoh) for lidarflow's live tests.

    zenoh_peer.py PORT FRAMES [FIRST]

Listens on tcp/127.0.0.1:PORT (scouting off), subscribes to lidarflow/labels,
waits until lidarflow's subscriber is matched, then publishes FRAMES ROS 2
PointCloud2 messages (CDR, as rmw_zenoh carries them), numbered from FIRST, on
lidarflow-test/points. Every labelled cloud that comes back must carry
the published points bit for bit with one label per point. Prints one JSON
line; exits 1 on a mismatch or when not every frame came back within 30 s.
"""
import json
import struct
import sys
import threading
import time

import zenoh
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from make_fixtures import ROS2_POINTCLOUD2  # noqa: E402

NAME = "sensor_msgs/msg/PointCloud2"


def cloud(frame, n=200):
    pts = [(0.25 * i + frame, -0.5 * (i % 13), 0.125 * (i % 7) - 1.0, float(i % 50)) for i in range(n)]
    data = b"".join(struct.pack("<4f", *p) for p in pts)
    stamp = 1_700_000_000_000_000_000 + frame * 100_000_000
    msg = {
        "header": {"stamp": {"sec": stamp // 10**9, "nanosec": stamp % 10**9}, "frame_id": "velo_link"},
        "height": 1, "width": n,
        "fields": [{"name": f, "offset": 4 * k, "datatype": 7, "count": 1} for k, f in enumerate("x y z intensity".split())],
        "is_bigendian": False, "point_step": 16, "row_step": 16 * n, "data": data, "is_dense": True,
    }
    return pts, msg


def main(port, frames, first=0):
    encode = serialize_dynamic(NAME, ROS2_POINTCLOUD2)[NAME]
    decode = generate_dynamic(NAME, ROS2_POINTCLOUD2)[NAME]
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    sent, got, errors = {}, {}, []
    done = threading.Event()

    def on_labels(sample):
        msg = decode(bytes(sample.payload.to_bytes()))
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        frame = (stamp - 1_700_000_000_000_000_000) // 100_000_000
        names = [f.name for f in msg.fields]
        if "semantic" not in names or msg.width != len(sent.get(frame, [])):
            errors.append(f"frame {frame}: fields {names}, width {msg.width}")
        else:
            data = bytes(msg.data)
            for i, p in enumerate(sent[frame]):
                if struct.unpack_from("<4f", data, i * msg.point_step) != p:
                    errors.append(f"frame {frame} point {i} differs")
                    break
        if frame in sent:
            got[frame] = True
        if len(got) == frames:
            done.set()

    with zenoh.open(conf) as session:
        session.declare_subscriber("lidarflow/labels", on_labels)
        pub = session.declare_publisher("lidarflow-test/points", encoding=zenoh.Encoding.APPLICATION_CDR,
                                        congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.time() + 20
        while not pub.matching_status.matching and time.time() < deadline:
            time.sleep(0.05)  # lidarflow connects (or reconnects) and subscribes
        time.sleep(0.3)
        for f in range(first, first + frames):
            pts, msg = cloud(f)
            sent[f] = [struct.unpack("<4f", struct.pack("<4f", *p)) for p in pts]
            pub.put(encode(msg))
            time.sleep(0.1)
        done.wait(30)
    ok = len(got) == frames and not errors
    print(json.dumps({"sent": frames, "received": len(got), "errors": errors[:5]}))
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) > 3 else 0)
