#!/usr/bin/env python3
"""Waymo range images to points with numpy, independently of lidarflow: the
geometry the Open Dataset's own `range_image_utils` computes (per-row
inclination, per-column azimuth corrected by the extrinsic's yaw, range ×
direction, the extrinsic, then for the top LiDAR each pixel's vehicle pose and
the inverse of the frame's), written here from that description, vectorised
over whole images. Records are read with read_waymo.py's framing and
tests/python/waymo_subset.proto.

    waymo_points.py SEGMENT.tfrecord            # JSON: every frame's points
    waymo_points.py SEGMENT.tfrecord --time     # JSON: frames per second only

Points come LiDAR by LiDAR (by name), first return then second, each image row
by row: the order lidarflow writes them in. The top LiDAR's pose comes with its
first return and serves both, as upstream does.
"""
import json
import sys
import time
import zlib

import numpy as np

import read_waymo

TOP = 1


def matrix(pb, compressed, kind="float"):
    m = pb.MatrixFloat() if kind == "float" else pb.MatrixInt32()
    m.ParseFromString(zlib.decompress(compressed))
    dtype = np.float32 if kind == "float" else np.int32
    return np.asarray(m.data, dtype=dtype).reshape(tuple(m.shape.dims))


def rigid(transform):
    m = np.asarray(transform, dtype=np.float64).reshape(4, 4)
    return m[:3, :3], m[:3, 3]


def rotations(roll, pitch, yaw):
    """Rz(yaw) · Ry(pitch) · Rx(roll) per element, shape [..., 3, 3]."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
        np.stack([-sp, cp * sr, cp * cr], -1),
    ], -2)


def inclinations(calibration, rows):
    if len(calibration.beam_inclinations) == 0:
        lo, hi = calibration.beam_inclination_min, calibration.beam_inclination_max
        incl = lo + (hi - lo) * (np.arange(rows) + 0.5) / rows
    else:
        incl = np.asarray(calibration.beam_inclinations, dtype=np.float64)
    return incl[::-1]  # calibrations list the bottom beam first, images the top row


def image_points(image, calibration, pixel_pose, frame_pose):
    """[n, 5] points (x, y, z, intensity, elongation) and [n] rows of pixels with a positive range."""
    rows, cols, _ = image.shape
    rot, trans = rigid(calibration.extrinsic.transform)
    az_correction = np.arctan2(rot[1, 0], rot[0, 0])
    azimuth = ((cols - np.arange(cols) - 0.5) / cols * 2.0 - 1.0) * np.pi - az_correction
    incl = inclinations(calibration, rows)
    r = image[..., 0].astype(np.float64)
    cos_i = np.cos(incl)[:, None]
    xyz = np.stack([
        np.cos(azimuth)[None, :] * cos_i * r,
        np.sin(azimuth)[None, :] * cos_i * r,
        np.sin(incl)[:, None] * r,
    ], -1)
    xyz = xyz @ rot.T + trans
    if pixel_pose is not None:
        p = pixel_pose.astype(np.float64)
        r_pix = rotations(p[..., 0], p[..., 1], p[..., 2])
        xyz = np.einsum("hwij,hwj->hwi", r_pix, xyz) + p[..., 3:6]
        f_rot, f_trans = frame_pose
        xyz = (xyz - f_trans) @ f_rot  # the inverse of the frame's pose: Rᵀ (x − t)
    keep = r > 0
    out = np.concatenate([xyz[keep], image[..., 1:3][keep].astype(np.float64)], axis=1)
    row_of = np.broadcast_to(np.arange(rows)[:, None], (rows, cols))[keep]
    return out, row_of


def frame_points(pb, raw):
    f = pb.Frame()
    f.ParseFromString(raw)
    frame_pose = rigid(f.pose.transform)
    calibrations = {c.name: c for c in f.context.laser_calibrations}
    points, sources = [], []
    for laser in sorted(f.lasers, key=lambda l: l.name):
        pose = None
        if laser.name == TOP and laser.ri_return1.range_image_pose_compressed:
            pose = matrix(pb, laser.ri_return1.range_image_pose_compressed)
        for ret, ri in ((1, laser.ri_return1), (2, laser.ri_return2)):
            if not ri.range_image_compressed:
                continue
            image = matrix(pb, ri.range_image_compressed)
            pts, rows = image_points(image, calibrations[laser.name], pose, frame_pose)
            points.append(pts)
            sources.append(rows + 256 * (2 * (laser.name - 1) + ret - 1))
    return np.concatenate(points), np.concatenate(sources)


def main(argv):
    path, timing = argv[1], "--time" in argv[2:]
    pb = read_waymo.load_module()
    started = time.perf_counter()
    frames, points = [], 0
    for raw in read_waymo.records(path):
        pts, ring = frame_points(pb, raw)
        points += len(pts)
        if not timing:
            frames.append({"points": pts.tolist(), "ring": ring.tolist()})
        else:
            frames.append(None)
    seconds = time.perf_counter() - started
    if timing:
        print(json.dumps({"frames": len(frames), "seconds": seconds, "points": points}))
    else:
        print(json.dumps({"frames": frames}))


if __name__ == "__main__":
    main(sys.argv)
