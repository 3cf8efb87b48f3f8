"""Time and peak memory of every stage for one object, from the workflow's own benchmark files.

A one-object synthetic dive (default: 40 frames of 1280x720, normal difficulty) goes through
the real Snakemake workflow; each rule's ``benchmark:`` file (wall seconds, peak RSS, CPU
seconds) is printed, with the per-frame times the segment and coarse_pose stages record and
the total per object. The templates are made once per CAD model and shared by every object
of that model, so they are shown apart from the per-object total.

    .venv/bin/python benchmarks/bench_workflow.py --work /tmp/bench-workflow
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import yaml

from poseidon.core.io import read_json
from poseidon.synth import generate_dive

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = str(Path(sys.executable).with_name("snakemake"))
ORDER = [
    "check_object", "frames", "preprocess", "sfm", "dense", "segment", "segment_cloud",
    "coarse_pose", "scale", "refine_pose", "burial", "uncertainty", "evaluate", "qa",
]  # fmt: skip


def read_benchmark(path: Path) -> dict:
    """Last row of a Snakemake benchmark file: seconds, peak RSS (MiB), CPU seconds."""
    with open(path, newline="") as fh:
        row = list(csv.DictReader(fh, delimiter="\t"))[-1]

    def num(key):
        try:
            return float(row[key])
        except (KeyError, ValueError):
            return float("nan")

    return {"seconds": num("s"), "max_rss_mib": num("max_rss"), "cpu_s": num("cpu_time")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    parser.add_argument("--model", default="barrel")
    parser.add_argument("--cores", type=int, default=2)
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    work = args.work.resolve()
    dive = generate_dive(
        work / "dive", args.seed, 1, "normal", args.frames, args.width, args.height,
        models=[args.model], name="bench",
    )  # fmt: skip
    results = work / "results"
    cfg = work / "config.yaml"
    cfg.write_text(yaml.safe_dump({"dives": [str(dive)], "results_dir": str(results)}))
    cmd = [SNAKEMAKE, "--cores", str(args.cores), "--nolock", "--configfile", str(cfg)]
    start = time.perf_counter()
    with open(work / "snakemake.log", "w") as log:
        subprocess.run(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, check=True)
    wall = time.perf_counter() - start
    obj = next(p for p in (results / "bench").iterdir() if (p / "benchmarks").is_dir())
    rows = {}
    for name in ORDER:
        path = obj / "benchmarks" / f"{name}.tsv"
        if path.exists():
            rows[name] = read_benchmark(path)
    templates = [read_benchmark(p) for p in results.glob("templates/*/benchmarks/*.tsv")]
    n_frames = len(read_json(obj / "frames.json").get("frames", [])) or args.frames
    seg = read_json(obj / "masks.json").get("seconds_per_frame")
    pose = read_json(obj / "hypotheses.json").get("seconds_per_frame")
    print(f"{args.frames} frames of {args.width}x{args.height}, {args.cores} cores")
    print("stage | seconds | CPU s | peak RSS MiB | per frame (s)")
    print("--- | --- | --- | --- | ---")
    for name, r in rows.items():
        per = {"segment": seg, "coarse_pose": pose}.get(name)
        per = f"{per:.3f}" if per is not None else f"{r['seconds'] / n_frames:.2f}"
        print(f"{name} | {r['seconds']:.1f} | {r['cpu_s']:.1f} | {r['max_rss_mib']:.0f} | {per}")
    total = sum(r["seconds"] for r in rows.values())
    cpu = sum(r["cpu_s"] for r in rows.values())
    peak = max(r["max_rss_mib"] for r in rows.values())
    print(f"total per object | {total:.1f} | {cpu:.1f} | {peak:.0f} | {total / n_frames:.2f}")
    for t in templates:
        print(f"templates (once per CAD model) | {t['seconds']:.1f} | {t['cpu_s']:.1f} | "
              f"{t['max_rss_mib']:.0f} |")  # fmt: skip
    print(f"workflow wall time (with templates and dive tables): {wall:.1f} s")
    if args.json:
        args.json.write_text(
            json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "stages": rows,
                        "templates": templates, "total_s": total, "wall_s": wall}, indent=1)
        )  # fmt: skip


if __name__ == "__main__":
    main()
