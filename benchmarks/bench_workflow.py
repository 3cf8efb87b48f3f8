"""Time and peak memory of every stage, the cost beside structure from motion, and scaling.

Synthetic dives (normal difficulty, ROV lenses) go through the real Snakemake workflow; each
rule's ``benchmark:`` file (wall seconds, CPU seconds, peak RSS) is read back. Three parts:

- ``object``: one object (default 40 frames of 1280x720): every stage's wall, CPU time and
  peak RSS, the total per object with and without evaluate, and those totals over the sfm
  stage. The templates are made first, once per CAD model and shared by every object of that
  model, so they are shown apart and do not run beside the object's stages.
- ``scaling``: the same object clip at each of ``--scaling`` frame counts: the total per
  object and its growth per doubling of the frames.
- ``survey``: ``--survey`` objects of one dive at ``--cores 1`` and ``--cores 2`` (templates
  included): wall time of the whole run and the speed-up.

    .venv/bin/python benchmarks/bench_workflow.py --work /tmp/bench-workflow \\
        --json benchmarks/figures/bench_workflow.json
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path

import yaml
from eval_workflow import provenance

from poseidon.core.io import read_json
from poseidon.synth import generate_dive

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = str(Path(sys.executable).with_name("snakemake"))
ORDER = [
    "check_object", "frames", "preprocess", "sfm", "undistort", "dense", "segment",
    "segment_cloud", "coarse_pose", "scale", "refine_pose", "burial", "uncertainty", "evaluate",
    "qa", "scene",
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


def run_workflow(
    dive: Path, results: Path, cores: int, log: Path, targets=(), fresh: bool = True
) -> float:
    """Wall seconds of ``snakemake --cores`` on ``dive`` into ``results`` (emptied first
    where ``fresh``)."""
    if fresh and results.exists():
        shutil.rmtree(results)
    cfg = results.parent / f"{results.name}.yaml"
    cfg.write_text(yaml.safe_dump({"dives": [str(dive)], "results_dir": str(results)}))
    cmd = [SNAKEMAKE, "--cores", str(cores), "--nolock", "--configfile", str(cfg), *targets]
    start = time.perf_counter()
    with open(log, "w") as fh:
        subprocess.run(cmd, cwd=REPO, stdout=fh, stderr=subprocess.STDOUT, check=True)
    return time.perf_counter() - start


def object_figures(obj: Path) -> dict:
    """Per-stage rows of one object's benchmarks and the totals over its sfm stage."""
    stages = {
        name: read_benchmark(obj / "benchmarks" / f"{name}.tsv")
        for name in ORDER
        if (obj / "benchmarks" / f"{name}.tsv").exists()
    }
    total = sum(r["seconds"] for r in stages.values())
    no_eval = total - stages.get("evaluate", {"seconds": 0.0})["seconds"]
    cpu = sum(r["cpu_s"] for r in stages.values())
    sfm = stages["sfm"]
    out = {
        "stages": stages,
        "n_frames": len(read_json(obj / "frames.json").get("frames", [])),
        "total_s": total,
        "total_without_evaluate_s": no_eval,
        "total_cpu_s": cpu,
        "sfm_s": sfm["seconds"],
        "total_over_sfm": total / sfm["seconds"],
        "total_without_evaluate_over_sfm": no_eval / sfm["seconds"],
        "peak_rss_mib": max(r["max_rss_mib"] for r in stages.values()),
    }
    if "evaluate" in stages:
        out["evaluate_over_sfm"] = stages["evaluate"]["seconds"] / sfm["seconds"]
    return out


def one_object(work: Path, args, frames: int) -> dict:
    """The object part (``frames`` frames): templates first, then the object's stages."""
    dive = work / f"dive-{frames}"
    if not (dive / "dive.yaml").exists():
        generate_dive(
            dive, args.seed, 1, "normal", frames, args.width, args.height,
            models=[args.model], name="bench",
        )  # fmt: skip
    results = work / f"results-{frames}"
    wall = run_workflow(dive, results, args.cores, work / f"templates-{frames}.log",
                        ["--until", "templates"])  # fmt: skip
    wall += run_workflow(dive, results, args.cores, work / f"object-{frames}.log", fresh=False)
    obj = next(p for p in (results / "bench").iterdir() if (p / "benchmarks").is_dir())
    templates = [read_benchmark(p) for p in results.glob("templates/*/benchmarks/*.tsv")]
    return {"frames": frames, **object_figures(obj), "templates": templates, "wall_s": wall}


def survey(work: Path, args) -> dict:
    """The survey part: one dive of ``--survey`` objects at one and at two cores."""
    dive = work / "survey-dive"
    if not (dive / "dive.yaml").exists():
        generate_dive(
            dive, args.seed, args.survey, "normal", args.survey_frames, args.survey_width,
            args.survey_height, models=[args.model], name="survey",
        )  # fmt: skip
    walls = {}
    for cores in (1, 2):
        results = work / f"survey-results-{cores}"
        walls[cores] = run_workflow(dive, results, cores, work / f"survey-{cores}.log")
    n_rows = len(list((work / "survey-results-2" / "survey").glob("*/burial.json")))
    return {
        "n_objects": args.survey,
        "n_burial_json": n_rows,
        "frames": args.survey_frames,
        "size": f"{args.survey_width}x{args.survey_height}",
        "wall_s": {str(k): v for k, v in walls.items()},
        "speedup_2_over_1": walls[1] / walls[2],
    }


def print_object(fig: dict, args) -> None:
    print(f"\none object: {fig['n_frames']} frames of {args.width}x{args.height}, "
          f"{args.cores} cores")  # fmt: skip
    print("stage | wall s | CPU s | peak RSS MiB")
    print("--- | --- | --- | ---")
    for name, r in fig["stages"].items():
        print(f"{name} | {r['seconds']:.1f} | {r['cpu_s']:.1f} | {r['max_rss_mib']:.0f}")
    print(f"total per object | {fig['total_s']:.1f} | {fig['total_cpu_s']:.1f} | "
          f"{fig['peak_rss_mib']:.0f}")  # fmt: skip
    for t in fig["templates"]:
        print(f"templates (once per CAD model) | {t['seconds']:.1f} | {t['cpu_s']:.1f} | "
              f"{t['max_rss_mib']:.0f}")  # fmt: skip
    print(f"total / sfm: {fig['total_over_sfm']:.2f} with evaluate, "
          f"{fig['total_without_evaluate_over_sfm']:.2f} without; evaluate / sfm: "
          f"{fig.get('evaluate_over_sfm', float('nan')):.2f}")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    parser.add_argument("--model", default="barrel")
    parser.add_argument("--cores", type=int, default=2)
    parser.add_argument("--parts", default="object,scaling,survey")
    parser.add_argument("--scaling", default="20,40,80", help="frame counts of the scaling part")
    parser.add_argument("--survey", type=int, default=8, help="objects of the survey part")
    parser.add_argument("--survey-frames", type=int, default=24)
    parser.add_argument("--survey-width", type=int, default=960)
    parser.add_argument("--survey-height", type=int, default=540)
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    work = args.work.resolve()
    work.mkdir(parents=True, exist_ok=True)
    parts = set(args.parts.split(","))
    out: dict = {"run": provenance(args, "benchmarks/bench_workflow.py")}
    runs: dict[int, dict] = {}
    if "object" in parts:
        runs[args.frames] = one_object(work, args, args.frames)
        out["object"] = runs[args.frames]
        print_object(out["object"], args)
    if "scaling" in parts:
        counts = sorted(int(n) for n in args.scaling.split(","))
        for n in counts:
            if n not in runs:
                runs[n] = one_object(work, args, n)
        rows = [{"frames": n, "total_s": runs[n]["total_s"],
                 "total_without_evaluate_s": runs[n]["total_without_evaluate_s"],
                 "sfm_s": runs[n]["sfm_s"]} for n in counts]  # fmt: skip
        for a, b in zip(rows, rows[1:], strict=False):
            doublings = math.log2(b["frames"] / a["frames"])
            b["growth_per_doubling"] = (b["total_s"] / a["total_s"]) ** (1.0 / doublings)
        out["scaling"] = rows
        print("\nframes | total s | without evaluate s | sfm s | growth per doubling")
        print("--- | --- | --- | --- | ---")
        for r in rows:
            growth = r.get("growth_per_doubling", float("nan"))
            print(f"{r['frames']} | {r['total_s']:.1f} | {r['total_without_evaluate_s']:.1f} | "
                  f"{r['sfm_s']:.1f} | {growth:.2f}")  # fmt: skip
    if "survey" in parts and args.survey > 0:
        out["survey"] = survey(work, args)
        s = out["survey"]
        print(f"\nsurvey of {s['n_objects']} objects ({s['frames']} frames of {s['size']}): "
              f"{s['wall_s']['1']:.0f} s at --cores 1, {s['wall_s']['2']:.0f} s at --cores 2, "
              f"speed-up {s['speedup_2_over_1']:.2f}")  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
