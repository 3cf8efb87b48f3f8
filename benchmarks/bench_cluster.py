"""Wall time of a small survey on a one-node SLURM cluster against the same run on this machine.

One synthetic dive of 8 small objects (the integration clip's size: 14 frames of 480x270) runs
twice from scratch: locally with ``snakemake --cores 2``, then through ``profiles/slurm`` with
``--jobs 2`` on a one-node cluster started on this machine (tests/slurm_cluster.py; root,
Debian). The ratio is the scheduler's overhead (queueing, status checks, each job's Snakemake
start-up) on the same two cores. Burial depths of the two runs are compared too.

    .venv/bin/python benchmarks/bench_cluster.py --work /tmp/bc \
        --json benchmarks/figures/bench_cluster.json
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from poseidon.core.io import write_json
from poseidon.synth import generate_dive

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

import slurm_cluster  # noqa: E402

SNAKEMAKE = str(Path(sys.executable).with_name("snakemake"))
CONFIG = {
    "evaluate": {"vsd": False},
    "templates": {"n_viewpoints": 24, "n_inplane": 8, "n_words": 64},
    "refine_pose": {"icp_samples": 1500, "icp_max_points": 5000},
}


def run(cmd: list[str], log: Path) -> float:
    """Seconds ``cmd`` took in the repository; its output to ``log``."""
    t0 = time.perf_counter()
    with open(log, "w") as out:
        proc = subprocess.run(
            ["timeout", "-k", "30", "7200", *cmd], cwd=REPO, stdout=out, stderr=out
        )
    if proc.returncode:
        sys.exit(f"{cmd[:3]} failed ({proc.returncode}); see {log}")
    return time.perf_counter() - t0


def depths(out: Path) -> dict[str, float | None]:
    """Burial depth per object of one run."""
    return {
        p.parent.name: json.loads(p.read_text()).get("burial_depth_m")
        for p in sorted(out.rglob("burial.json"))
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=8)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--work", type=Path, default=None)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    root = (args.work or Path(tempfile.mkdtemp(prefix="bench_cluster-"))).resolve()
    dive = generate_dive(
        root / "dive", args.seed, name="survey", n_objects=args.objects, difficulty="easy",
        n_frames=14, width=480, height=270,
    )  # fmt: skip
    common = ["--nolock", "--keep-going"]
    results = {}
    for mode in ("local", "slurm"):
        out = root / mode / "out"
        cfg = root / mode / "config.yaml"
        cfg.parent.mkdir(parents=True, exist_ok=True)
        cfg.write_text(yaml.safe_dump({"dives": [str(dive)], "results_dir": str(out), **CONFIG}))
        if mode == "local":
            cmd = [SNAKEMAKE, "--cores", "2", "--configfile", str(cfg), *common]
            seconds = run(cmd, root / mode / "snakemake.log")
        else:
            state = root / "cluster"
            pids = slurm_cluster.up(state)
            try:
                cmd = [SNAKEMAKE, "--configfile", str(cfg), *common]
                cmd += slurm_cluster.snakemake_args(root / mode / "slurm_logs")
                seconds = run(cmd, root / mode / "snakemake.log")
            finally:
                slurm_cluster.down(state, pids)
        log = (root / mode / "snakemake.log").read_text()
        results[mode] = {
            "wall_s": round(seconds, 1),
            "jobs": log.count("has been submitted with SLURM jobid") if mode == "slurm" else None,
            "depths_m": depths(out),
        }
        print(f"{mode}: {seconds:.0f} s", flush=True)
    a, b = results["local"]["depths_m"], results["slurm"]["depths_m"]
    diffs = [abs(a[k] - b[k]) for k in a if a[k] is not None and b.get(k) is not None]
    ratio = results["slurm"]["wall_s"] / results["local"]["wall_s"]
    print("run | wall s | SLURM jobs")
    print("--- | --- | ---")
    for mode, r in results.items():
        print(f"{mode} | {r['wall_s']:.0f} | {r['jobs'] or '-'}")
    print(f"objects: {args.objects}; cluster / local wall time: {ratio:.2f}")
    worst = max(diffs) * 1000
    print(f"burial depths: {len(diffs)} objects compared, largest difference {worst:.3f} mm")
    if args.json:
        write_json(
            args.json,
            {
                "args": {"objects": args.objects, "seed": args.seed},
                "runs": results,
                "ratio_slurm_to_local": round(ratio, 3),
                "max_depth_difference_m": max(diffs),
            },
        )


if __name__ == "__main__":
    main()
