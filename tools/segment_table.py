#!/usr/bin/env python3
"""Semantic figures of trained models on held-out drive logs, through the product.

For every model and log: `lidarflow run pipelines/replay.toml` (without its Rerun
node) with `segment.model` set, then `lidarflow eval --json`. The confusion matrices
`lidarflow eval` writes are summed over the logs of a model, and mIoU and per-class
IoU are computed from the pooled matrix (classes present in the truth). Prints a
Markdown table; with two or more models, also each one's mIoU as a share of the
first model's (put the fully supervised reference first).

    python3 tools/segment_table.py --models models/full models/sim-range-20 \
        --logs eval/sim-200.mcap eval/sim-201.mcap --work out/segment-table
"""

import argparse
import json
import pathlib
import re
import subprocess
import sys

CLASSES = [
    "unlabelled", "car", "bicycle", "motorcycle", "truck", "other-vehicle", "person", "bicyclist",
    "motorcyclist", "road", "parking", "sidewalk", "other-ground", "building", "fence", "vegetation",
    "trunk", "terrain", "pole", "traffic-sign",
]


def pipeline_without_viewer(replay: pathlib.Path) -> str:
    """replay.toml with its rerun-sink node removed (evaluation needs only the MCAP)."""
    text = replay.read_text()
    nodes = re.split(r"(?m)^(?=\[\[node\]\])", text)
    return "".join(n for n in nodes if 'op = "rerun-sink"' not in n)


def evaluate(binary, pipeline, model, log, work, sets=(), tag=""):
    """Run `pipeline` on `log` with `segment.model` and the `--set` overrides `sets`, then `lidarflow eval`."""
    name = f"{pathlib.Path(model).name}{tag}-{pathlib.Path(log).stem}"
    out = work / f"{name}.mcap"
    report = work / f"{name}.json"
    overrides = [a for s in sets for a in ("--set", s)]
    subprocess.run(
        [binary, "run", str(pipeline), "--no-progress", "--set", f"source.path={log}",
         "--set", f"sink.path={out}", "--set", f"segment.model={model}", *overrides],
        check=True, stdout=subprocess.DEVNULL)
    subprocess.run([binary, "eval", "--pred", str(out), "--truth", str(log), "--json", str(report)],
                   check=True, stdout=subprocess.DEVNULL)
    out.unlink()
    return json.loads(report.read_text())


def pooled(confusions):
    n = len(confusions[0])
    total = [[sum(c[t][p] for c in confusions) for p in range(n)] for t in range(n)]
    iou = {}
    for k in range(1, n):
        truth = sum(total[k])
        if truth == 0:
            continue
        tp = total[k][k]
        predicted = sum(total[t][k] for t in range(1, n))
        iou[CLASSES[k] if k < len(CLASSES) else str(k)] = tp / (truth + predicted - tp)
    return sum(iou.values()) / len(iou), iou


def table_setup(description, default_work, extra=()):
    """The arguments of a models × logs table (and the `extra` (flags, options) pairs), its work folder, and the
    replay pipeline it runs."""
    ap = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    for flags, options in extra:
        ap.add_argument(*flags, **options)
    ap.add_argument("--models", nargs="+", required=True)
    ap.add_argument("--logs", nargs="+", required=True)
    ap.add_argument("--work", default=default_work)
    ap.add_argument("--binary", default="lidarflow")
    ap.add_argument("--replay", default="pipelines/replay.toml")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="a pipeline override for every run (repeatable), e.g. detect.refit=false")
    args = ap.parse_args()
    work = pathlib.Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    pipeline = work / "replay-eval.toml"
    pipeline.write_text(pipeline_without_viewer(pathlib.Path(args.replay)))
    return args, work, pipeline


def main():
    args, work, pipeline = table_setup(__doc__, "out/segment-table")
    rows = []
    for model in args.models:
        reports = [evaluate(args.binary, pipeline, model, log, work, args.set) for log in args.logs]
        frames = sum(r["frames"]["paired"] for r in reports)
        miou, iou = pooled([r["semantic"]["confusion"] for r in reports])
        per_log = [r["semantic"]["miou"] for r in reports]
        rows.append((model, frames, miou, iou, per_log))
        print(f"{model}: mIoU {miou:.3f} over {frames} frames (per log {', '.join(f'{m:.3f}' for m in per_log)})",
              file=sys.stderr)
    classes = sorted({c for r in rows for c in r[3]}, key=CLASSES.index)
    print("| model | frames | mIoU | of first | " + " | ".join(classes) + " |")
    print("|---" * (4 + len(classes)) + "|")
    for model, frames, miou, iou, _ in rows:
        ratio = miou / rows[0][2] if rows[0][2] > 0 else float("nan")
        cells = " | ".join(f"{iou[c]:.2f}" if c in iou else "–" for c in classes)
        print(f"| {model} | {frames} | {miou:.3f} | {ratio:.2f} | {cells} |")


if __name__ == "__main__":
    main()
