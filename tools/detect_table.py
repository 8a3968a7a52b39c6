#!/usr/bin/env python3
"""Box figures of trained models on held-out drive logs, through the product.

For every model, every `detect.boxes` setting it supports (fitted for every model;
learned and both for a model trained with `--task detect`) and every log:
`lidarflow run pipelines/replay.toml` (without its Rerun node) and `lidarflow eval
--json` (see tools/segment_table.py). AP is computed per log by `lidarflow eval`;
the table gives the mean over the logs (and the range), for car, person and
bicyclist, with the instance AP50 and the mIoU beside them.

    python3 tools/detect_table.py --models models/sim-range-det-full models/sim-range-det-20 \\
        --logs eval/sim-200.mcap eval/sim-201.mcap --work out/detect-table
"""

import json
import pathlib
import sys

from segment_table import evaluate, table_setup

FIGURES = [
    ("car", "bev_ap_kitti", "car BEV AP@0.7"),
    ("car", "bev_ap50", "car BEV AP@0.5"),
    ("car", "bev_recall50", "car BEV recall@0.5"),
    ("car", "ap3d_50", "car 3D AP@0.5"),
    ("person", "bev_ap_kitti", "pedestrian BEV AP@0.5"),
    ("bicyclist", "bev_ap_kitti", "cyclist BEV AP@0.5"),
]


def has_detection_head(model):
    card = json.loads((pathlib.Path(model) / "model.json").read_text())
    return bool(card["net"].get("detection"))


def cell(values):
    values = [v for v in values if v is not None]
    if not values:
        return "–"
    mean = sum(values) / len(values)
    return f"{mean:.3f}" if len(values) == 1 else f"{mean:.3f} ({min(values):.2f}-{max(values):.2f})"


def main():
    args, work, pipeline = table_setup(__doc__, "out/detect-table", extra=[
        (("--modes",), dict(nargs="+", choices=["fitted", "learned", "both"],
                            help="the detect.boxes settings to run (default: every one the model supports)"))])
    print("| model | boxes | frames | mIoU | instance AP50 | " + " | ".join(f[2] for f in FIGURES) + " |")
    print("|---" * (5 + len(FIGURES)) + "|")
    for model in args.models:
        modes = ["fitted", "learned", "both"] if has_detection_head(model) else ["fitted"]
        modes = [m for m in modes if not args.modes or m in args.modes]
        for mode in modes:
            reports = [evaluate(args.binary, pipeline, model, log, work, [*args.set, f"detect.boxes={mode}"], f"-{mode}")
                       for log in args.logs]
            frames = sum(r["frames"]["paired"] for r in reports)
            miou = cell([r["semantic"]["miou"] for r in reports])
            ap50 = cell([r["instances"].get("ap50") for r in reports])
            figures = [cell([r["boxes"].get(c, {}).get(k) for r in reports]) for c, k, _ in FIGURES]
            print(f"| {model} | {mode} | {frames} | {miou} | {ap50} | " + " | ".join(figures) + " |", flush=True)
            print(f"{model} {mode}: done", file=sys.stderr)


if __name__ == "__main__":
    main()
