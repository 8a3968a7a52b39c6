#!/usr/bin/env python3
"""Write KITTI velodyne .bin sweeps (float32 x, y, z, reflectance) to an MCAP of
ROS 2 PointCloud2 messages with the mcap-ros2 writer, as a ROS 2 KITTI
converter would: topic /kitti/velo/pointcloud, frame velo_link, 10 Hz.

    kitti_to_mcap.py OUT.mcap FRAME.bin [FRAME.bin ...]
"""
import sys

import numpy as np
from mcap_ros2.writer import Writer

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from make_fixtures import ROS2_POINTCLOUD2  # noqa: E402


def main(out, bins):
    with open(out, "wb") as f:
        w = Writer(f)
        schema = w.register_msgdef("sensor_msgs/msg/PointCloud2", ROS2_POINTCLOUD2)
        for i, path in enumerate(bins):
            pts = np.fromfile(path, dtype="<f4").reshape(-1, 4)
            stamp = 1_317_000_000_000_000_000 + i * 100_000_000
            msg = {
                "header": {"stamp": {"sec": stamp // 10**9, "nanosec": stamp % 10**9}, "frame_id": "velo_link"},
                "height": 1, "width": len(pts),
                "fields": [{"name": n, "offset": 4 * k, "datatype": 7, "count": 1} for k, n in enumerate(["x", "y", "z", "intensity"])],
                "is_bigendian": False, "point_step": 16, "row_step": 16 * len(pts), "data": pts.tobytes(), "is_dense": True,
            }
            w.write_message("/kitti/velo/pointcloud", schema, msg, log_time=stamp, publish_time=stamp, sequence=i)
        w.finish()


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
