#!/usr/bin/env python3
"""Check a .rrd written by lidarflow with the rerun-sdk wheel of the same version.

    check_rrd.py FILE.rrd EXPECTED.json

`rerun rrd verify` must pass; the recording (read through the SDK's dataframe
API, on a server bound to 127.0.0.1) must hold, for every expected frame, the
timelines `frame` and `sensor_time`, the lidar points with exactly the expected
count and class-id histogram, the truth box count and the predicted boxes drawn; the segments layer (a
colour per segment) and the truth points when EXPECTED's `layers` name them,
and no such entity when they do not; and `/world` must carry the class table as
an AnnotationContext.
Prints one JSON line; exits 1 with a message on any mismatch.
"""
import collections
import json
import subprocess
import sys

import rerun as rr


def fail(message):
    print(f"check_rrd: {message}", file=sys.stderr)
    sys.exit(1)


def has(ds, entity, component):
    table = ds.filter_contents([entity]).reader(index="frame").to_arrow_table()
    return f"{entity}:{component}" in table.column_names


def rows(ds, entity, component):
    table = ds.filter_contents([entity]).reader(index="frame").to_arrow_table()
    column = f"{entity}:{component}"
    if column not in table.column_names:
        fail(f"{column} not in the recording (columns: {table.column_names})")
    out = {}
    for row in table.to_pylist():
        if row[column] is not None:
            out[row["frame"]] = (row["sensor_time"], row[column])
    return out


def main(path, expected_path):
    want = json.load(open(expected_path))
    verify = subprocess.run(["rerun", "rrd", "verify", path], capture_output=True, text=True)
    if verify.returncode != 0:
        fail(f"rerun rrd verify: {verify.stderr}")
    printed = subprocess.run(["rerun", "rrd", "print", "-v", path], capture_output=True, text=True).stdout
    if "/world@AnnotationContext:context" not in printed:
        fail("no AnnotationContext on /world")
    srv = rr.server.Server(host="127.0.0.1", datasets={"rec": [path]})
    ds = srv.client().get_dataset("rec")
    points = rows(ds, "/world/ego/lidar/points", "Points3D:positions")
    classes = rows(ds, "/world/ego/lidar/points", "Points3D:class_ids")
    layers = want["layers"]
    optional = {"truth_points": ("/world/ego/truth/points", "Points3D:class_ids"),
                "segments": ("/world/ego/lidar/segments", "Points3D:colors"),
                "clusters": ("/world/ego/lidar/clusters", "Points3D:colors")}
    for layer, (entity, component) in optional.items():
        if layer not in layers and has(ds, entity, component):
            fail(f"{entity} is in the recording but layer {layer} was not asked for")
    truth = rows(ds, *optional["truth_points"]) if "truth_points" in layers else None
    segments = rows(ds, *optional["segments"]) if "segments" in layers else None
    boxes = rows(ds, "/world/ego/truth/boxes", "Boxes3D:centers")
    predicted = rows(ds, "/world/ego/lidar/boxes", "Boxes3D:centers") if has(ds, "/world/ego/lidar/boxes", "Boxes3D:centers") else {}
    for f in want["frames"]:
        seq = f["seq"]
        if seq not in points:
            fail(f"frame {seq} has no points")
        stamp, positions = points[seq]
        if int(stamp.value if hasattr(stamp, "value") else stamp.timestamp() * 1e9) // 1000 != f["stamp_ns"] // 1000:
            fail(f"frame {seq}: sensor_time {stamp} != {f['stamp_ns']}")
        if len(positions) != f["points"]:
            fail(f"frame {seq}: {len(positions)} points, expected {f['points']}")
        hist = {str(k): v for k, v in collections.Counter(classes[seq][1]).items()}
        if hist != f["class_histogram"]:
            fail(f"frame {seq}: class ids {hist} != {f['class_histogram']}")
        if truth is not None:
            thist = {str(k): v for k, v in collections.Counter(truth[seq][1]).items()}
            if thist != f["truth_histogram"]:
                fail(f"frame {seq}: truth class ids differ")
        # One colour per segment id: as many distinct colours as segments (ids hash to colours, rarely alike).
        if segments is not None:
            colours = segments.get(seq, (None, []))[1]
            if len(colours) != f["points"] or not (0.9 * f["segments"] <= len(set(colours)) <= f["segments"]):
                fail(f"frame {seq}: {len(colours)} segment points in {len(set(colours))} colours, expected {f['points']} in {f['segments']}")
        if len(boxes.get(seq, (None, []))[1]) != f["truth_boxes"]:
            fail(f"frame {seq}: {len(boxes.get(seq, (None, []))[1])} truth boxes, expected {f['truth_boxes']}")
        if len(predicted.get(seq, (None, []))[1]) != f["boxes"]:
            fail(f"frame {seq}: {len(predicted.get(seq, (None, []))[1])} predicted boxes drawn, expected {f['boxes']}")
    print(json.dumps({"frames": len(want["frames"]), "layers": layers}))


if __name__ == "__main__":
    if len(sys.argv) != 3:
        fail(__doc__)
    main(sys.argv[1], sys.argv[2])
