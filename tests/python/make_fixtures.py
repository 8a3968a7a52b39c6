#!/usr/bin/env python3
"""Write the MCAP fixtures of tests/fixtures/ with the ecosystem's own writers.

Each fixture has a `<name>.expected.json` beside it with the values a reader must
decode: x, y, z, intensity per *input* point (null where the point is NaN or
infinite and must be dropped), plus ring where present, stamp and frame id.

    python3 tests/python/make_fixtures.py
"""
import base64
import json
import math
import pathlib
import struct

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer as McapWriter
from mcap_ros2.writer import Writer as Ros2Writer
from mcap_ros1.writer import Writer as Ros1Writer
from mcap_ros1._vendor.genpy.dynamic import generate_dynamic
from mcap_protobuf.writer import Writer as ProtobufWriter
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField

OUT = pathlib.Path(__file__).resolve().parent.parent / "fixtures"
SEP = "=" * 80

ROS2_POINTCLOUD2 = f"""std_msgs/Header header
uint32 height
uint32 width
sensor_msgs/PointField[] fields
bool is_bigendian
uint32 point_step
uint32 row_step
uint8[] data
bool is_dense
{SEP}
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
{SEP}
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
{SEP}
MSG: sensor_msgs/PointField
uint8 INT8 = 1
uint8 UINT8 = 2
uint8 INT16 = 3
uint8 UINT16 = 4
uint8 INT32 = 5
uint8 UINT32 = 6
uint8 FLOAT32 = 7
uint8 FLOAT64 = 8
string name
uint32 offset
uint8 datatype
uint32 count
"""

ROS1_POINTCLOUD2 = f"""Header header
uint32 height
uint32 width
PointField[] fields
bool is_bigendian
uint32 point_step
uint32 row_step
uint8[] data
bool is_dense
{SEP}
MSG: std_msgs/Header
uint32 seq
time stamp
string frame_id
{SEP}
MSG: sensor_msgs/PointField
uint8 INT8    = 1
uint8 UINT8   = 2
uint8 INT16   = 3
uint8 UINT16  = 4
uint8 INT32   = 5
uint8 UINT32  = 6
uint8 FLOAT32 = 7
uint8 FLOAT64 = 8
string name
uint32 offset
uint8  datatype
uint32 count
"""

# ROS PointField datatypes and Foxglove NumericType differ for the integer types.
ROS = {"i8": 1, "u8": 2, "i16": 3, "u16": 4, "i32": 5, "u32": 6, "f32": 7, "f64": 8}
FOX = {"u8": 1, "i8": 2, "u16": 3, "i16": 4, "u32": 5, "i32": 6, "f32": 7, "f64": 8}
FMT = {"i8": "b", "u8": "B", "i16": "h", "u16": "H", "i32": "i", "u32": "I", "f32": "f", "f64": "d"}


def point(frame, i):
    """The values of point i of frame `frame` (exactly representable in float32)."""
    x = 0.5 * i - 3.0 + frame
    y = -0.25 * i
    z = 0.125 * (i % 7)
    intensity = (i * 13 + frame) % 200
    ring = i % 64
    return x, y, z, intensity, ring


def pack(layout, step, values, endian="<"):
    """Pack one point: layout is [(name, offset, type)], values a dict."""
    buf = bytearray(step)
    for name, offset, typ in layout:
        struct.pack_into(endian + FMT[typ], buf, offset, values[name])
    return bytes(buf)


def cloud_values(frame, n, invalid=()):
    pts = []
    for i in range(n):
        x, y, z, inten, ring = point(frame, i)
        if i in invalid:
            x = float("nan") if i % 2 == 0 else float("inf")
        pts.append({"x": x, "y": y, "z": z, "intensity": inten, "ring": ring, "t": i * 1000})
    return pts


def expected(pts, stamp_ns, frame_id, fields, width, height):
    def num(v):
        return None if not math.isfinite(v) else v
    return {
        "stamp_ns": stamp_ns,
        "frame_id": frame_id,
        "width": width,
        "height": height,
        "fields": fields,
        "x": [num(p["x"]) for p in pts],
        "y": [p["y"] for p in pts],
        "z": [p["z"] for p in pts],
        "intensity": [p["intensity"] for p in pts],
        "ring": [p["ring"] for p in pts],
    }


def ros2_fixture():
    """Organised cloud (2 rows) with row padding, float32 xyz, uint8 intensity, uint16 ring,
    uint32 t, 3 bytes of point padding, NaN/inf points; lz4 chunks."""
    layout = [("x", 0, "f32"), ("y", 4, "f32"), ("z", 8, "f32"), ("intensity", 12, "u8"), ("ring", 14, "u16"), ("t", 16, "u32")]
    step, width, height = 23, 5, 2
    row_step = width * step + 6
    frames = []
    with open(OUT / "ros2_pointcloud2.mcap", "wb") as f:
        w = Ros2Writer(f, chunk_size=200, compression=CompressionType.LZ4)  # a chunk per message
        schema = w.register_msgdef("sensor_msgs/msg/PointCloud2", ROS2_POINTCLOUD2)
        for frame in range(3):
            pts = cloud_values(frame, width * height, invalid={3, 8} if frame == 1 else ())
            data = b""
            for r in range(height):
                data += b"".join(pack(layout, step, p) for p in pts[r * width:(r + 1) * width]) + b"\xee" * 6
            stamp = 1_700_000_000_000_000_000 + frame * 100_000_000
            msg = {
                "header": {"stamp": {"sec": stamp // 10**9, "nanosec": stamp % 10**9}, "frame_id": "velo_link"},
                "height": height, "width": width,
                "fields": [{"name": n, "offset": o, "datatype": ROS[t], "count": 1} for n, o, t in layout],
                "is_bigendian": False, "point_step": step, "row_step": row_step, "data": data, "is_dense": frame != 1,
            }
            w.write_message("/velodyne_points", schema, msg, log_time=stamp + 5_000_000, publish_time=stamp, sequence=frame)
            frames.append(expected(pts, stamp, "velo_link", [n for n, _, _ in layout], width, height))
        w.finish()
    return frames


def ros1_fixture():
    """ROS 1 cloud: float64 x, float32 y and z, intensity named 'reflectance', uint16 ring; zstd chunks."""
    layout = [("x", 0, "f64"), ("y", 8, "f32"), ("z", 12, "f32"), ("reflectance", 16, "f32"), ("ring", 20, "u16")]
    step, n = 24, 7
    exec_types = generate_dynamic("sensor_msgs/PointCloud2", ROS1_POINTCLOUD2)
    PointCloud2 = exec_types["sensor_msgs/PointCloud2"]
    PointField = exec_types["sensor_msgs/PointField"]
    frames = []
    with open(OUT / "ros1_pointcloud2.mcap", "wb") as f:
        w = Ros1Writer(f, compression=CompressionType.ZSTD)
        for frame in range(2):
            pts = cloud_values(frame, n)
            for p in pts:
                p["reflectance"] = float(p["intensity"])
            msg = PointCloud2()
            msg.header.seq = frame
            stamp = 1_600_000_000_000_000_000 + frame * 100_000_000
            msg.header.stamp.secs = stamp // 10**9
            msg.header.stamp.nsecs = stamp % 10**9
            msg.header.frame_id = "velodyne"
            msg.height, msg.width = 1, n
            msg.fields = []
            for name, o, t in layout:
                pf = PointField()
                pf.name, pf.offset, pf.datatype, pf.count = name, o, ROS[t], 1
                msg.fields.append(pf)
            msg.is_bigendian = False
            msg.point_step, msg.row_step = step, step * n
            msg.data = b"".join(pack(layout, step, p) for p in pts)
            msg.is_dense = True
            w.write_message("/points_raw", msg, log_time=stamp, publish_time=stamp, sequence=frame)
            frames.append(expected(pts, stamp, "velodyne", [n_ for n_, _, _ in layout], n, 1))
        w.finish()
    return frames


def foxglove_fixture():
    """foxglove.PointCloud protobuf: Foxglove numbering of the integer types (uint16 intensity,
    int8 ring), float32 xyz, stride with padding; uncompressed chunks; a truth cloud and boxes."""
    layout = [("x", 0, "f32"), ("y", 4, "f32"), ("z", 8, "f32"), ("intensity", 12, "u16"), ("ring", 14, "i8")]
    step, n = 20, 9
    frames = []
    with open(OUT / "foxglove_pointcloud.mcap", "wb") as f:
        w = ProtobufWriter(f, compression=CompressionType.NONE)
        for frame in range(2):
            pts = cloud_values(frame, n, invalid={4} if frame == 0 else ())
            stamp = 1_650_000_000_000_000_000 + frame * 100_000_000
            msg = PointCloud()
            msg.timestamp.FromNanoseconds(stamp)
            msg.frame_id = "lidar_top"
            msg.pose.orientation.w = 1.0
            msg.point_stride = step
            for name, o, t in layout:
                msg.fields.append(PackedElementField(name=name, offset=o, type=FOX[t]))
            msg.data = b"".join(pack(layout, step, p) for p in pts)
            w.write_message("/LIDAR_TOP", msg, log_time=stamp, publish_time=stamp, sequence=frame)
            frames.append(expected(pts, stamp, "lidar_top", [n_ for n_, _, _ in layout], n, 1))
        w.finish()
    return frames


def foxglove_json_fixture():
    """foxglove.PointCloud as JSON (base64 data, type given by name and by number)."""
    layout = [("x", 0, "f32"), ("y", 4, "f32"), ("z", 8, "f32"), ("i", 12, "f32")]
    step, n = 16, 4
    frames = []
    with open(OUT / "foxglove_json.mcap", "wb") as f:
        w = McapWriter(f, compression=CompressionType.ZSTD)
        w.start()
        sid = w.register_schema("foxglove.PointCloud", "jsonschema", b'{"type":"object"}')
        cid = w.register_channel("/lidar/json", "json", sid)
        for frame in range(2):
            pts = cloud_values(frame, n)
            for p in pts:
                p["i"] = float(p["intensity"])
            stamp = 1_660_000_000_000_000_000 + frame * 100_000_000
            names = {"f32": "FLOAT32"}
            body = {
                "timestamp": {"sec": stamp // 10**9, "nsec": stamp % 10**9},
                "frame_id": "lidar",
                "pose": {"position": {"x": 0, "y": 0, "z": 0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
                "point_stride": step,
                "fields": [{"name": nm, "offset": o, "type": (names[t] if k % 2 else FOX[t])} for k, (nm, o, t) in enumerate(layout)],
                "data": base64.b64encode(b"".join(pack(layout, step, p) for p in pts)).decode(),
            }
            w.add_message(cid, log_time=stamp, data=json.dumps(body).encode(), publish_time=stamp, sequence=frame)
            frames.append(expected(pts, stamp, "lidar", [nm for nm, _, _ in layout], n, 1))
        w.finish()
    return frames


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    for name, make in [("ros2_pointcloud2", ros2_fixture), ("ros1_pointcloud2", ros1_fixture),
                       ("foxglove_pointcloud", foxglove_fixture), ("foxglove_json", foxglove_json_fixture)]:
        frames = make()
        (OUT / f"{name}.expected.json").write_text(json.dumps({"frames": frames}, indent=1) + "\n")
        print(f"{name}: {len(frames)} frames")
    # A truncated copy of the ROS 2 file, cut inside its third chunk: two frames intact.
    data = (OUT / "ros2_pointcloud2.mcap").read_bytes()
    with open(OUT / "ros2_pointcloud2.mcap", "rb") as f:
        last = make_reader(f).get_summary().chunk_indexes[-1]
    (OUT / "truncated.mcap").write_bytes(data[: last.chunk_start_offset + last.chunk_length // 2])


if __name__ == "__main__":
    main()
