"""Time of refine_pose with and without the basin search, per object and per CAD model.

Reruns the refine_pose stage on the objects of eval_workflow.py ``--work`` folders (their
hypotheses, scale and scaled clouds), once with ``refine_pose.basin_search`` on and once off,
into a scratch folder, and reads pose.json's ``basin_search`` report: how many starts were
tried and whether the pose switched. Prints and writes the wall seconds of each run, those
of the search itself (timed around its call, free of the runs' noise), and the medians per
model. Single-threaded timings on whatever else the machine
is doing: run it alone.

    .venv/bin/python benchmarks/bench_basin_search.py --work /tmp/eN0_4 /tmp/eH59 \\
        --json benchmarks/figures/bench_basin_search.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import yaml
from eval_workflow import provenance

from poseidon.aggregate import refine_pose
from poseidon.core.io import read_json, write_json
from poseidon.inputs.cad import cad_for

REPO = Path(__file__).resolve().parents[1]


def objects(works: list[Path]) -> list[Path]:
    """The object result folders whose pose.json and burial.json are ok (burial.json names
    the CAD model), in order."""
    out = []
    for work in works:
        for pose in sorted(Path(work, "results").glob("*/*/pose.json")):
            burial = pose.with_name("burial.json")
            if read_json(pose).get("status") == "ok" and burial.exists():
                if read_json(burial).get("status") == "ok":
                    out.append(pose.parent)
    return out


SEARCH_S = []
"""Wall seconds of each :func:`poseidon.aggregate.refine_pose.basin_search` call."""


def _timed_search(search):
    def wrapped(*a, **k):
        start = time.perf_counter()
        try:
            return search(*a, **k)
        finally:
            SEARCH_S.append(time.perf_counter() - start)

    return wrapped


refine_pose.basin_search = _timed_search(refine_pose.basin_search)


def timed(res: Path, out: Path, cad, conf: dict) -> tuple[float, dict]:
    """Wall seconds of one refine_pose run on ``res``'s inputs, and its pose.json
    (:data:`SEARCH_S` then holds the search's own seconds)."""
    SEARCH_S.clear()
    start = time.perf_counter()
    result = refine_pose.run(
        hypotheses=res / "hypotheses.json",
        scale=res / "scale.json",
        scaled=res / "scaled",
        pose=out,
        cad=cad,
        masks=res / "masks.json",
        masks_dir=res / "masks",
        conf=conf,
    )
    return time.perf_counter() - start, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, nargs="+", required=True, help="eval folders")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    conf = yaml.safe_load((REPO / "config" / "config.yaml").read_text())["refine_pose"]
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        for res in objects(args.work):
            cad = cad_for(
                {"cad_model": read_json(res / "burial.json")["cad_model"], "cad_path": ""}
            )
            off_s, _ = timed(res, Path(scratch, "off.json"), cad, {**conf, "basin_search": False})
            on_s, on = timed(res, Path(scratch, "on.json"), cad, {**conf, "basin_search": True})
            search_s = sum(SEARCH_S)
            search = on.get("basin_search") or {}
            rows.append(
                {
                    "object": f"{res.parent.name}/{res.name}",
                    "model": cad.name,
                    "seconds_off": round(off_s, 2),
                    "seconds_on": round(on_s, 2),
                    "search_s": round(search_s, 2),
                    "starts": len(search.get("tried", [])),
                    "switched": bool(search.get("switched")),
                    "reason": search.get("reason"),
                }
            )
            r = rows[-1]
            print(f"{r['object']:40s} off {r['seconds_off']:6.2f} s  on {r['seconds_on']:6.2f} s  "
                  f"search {r['search_s']:5.2f} s  starts {r['starts']:2d} "
                  f"switched {r['switched']}", flush=True)  # fmt: skip
    models = {}
    for model in sorted({r["model"] for r in rows}):
        mine = [r for r in rows if r["model"] == model]
        models[model] = {
            "objects": len(mine),
            "median_seconds_off": statistics.median(r["seconds_off"] for r in mine),
            "median_seconds_on": statistics.median(r["seconds_on"] for r in mine),
            "median_search_s": statistics.median(r["search_s"] for r in mine),
            "max_search_s": max(r["search_s"] for r in mine),
        }
    out = {"run": provenance(args, "benchmarks/bench_basin_search.py"), "models": models,
           "rows": rows}  # fmt: skip
    print(json.dumps(models, indent=1))
    if args.json:
        write_json(args.json, out)


if __name__ == "__main__":
    main()
