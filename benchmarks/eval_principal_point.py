"""How well the synthetic clips fix the principal point, and what it costs the focal length.

For every object of an eval_workflow.py work folder, sfm's last adjustment
(:func:`poseidon.reconstruct.sfm.final_adjustment`) is run again on the object's stored
model, three ways: the principal point free (as shipped, started from the frame centre as the
mapper leaves it), held at the frame centre, and held at the truth (gt.json's camera). Each
gives the focal-length error and the robust reprojection cost (the adjustment's own Cauchy
loss, summed over every observation). Where the true principal point costs as little as the
free one but the free one sits pixels away with the focal length 1-2 % off, the images do not
tell the two apart: only a principal point from outside the images can.

    PYTHONPATH=src .venv/bin/python benchmarks/eval_principal_point.py --work /tmp/eN09 \\
        --json benchmarks/figures/eval_principal_point-normal.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pycolmap

from poseidon.core.io import read_json, write_json
from poseidon.reconstruct import sfm

VARIANTS = ("free", "centre", "true")


def robust_cost(rec: pycolmap.Reconstruction, scale_px: float) -> float:
    """Sum of the Cauchy loss ``s^2 log(1 + e^2 / s^2)`` of every reprojection error e."""
    e = sfm.reprojection_errors(rec)
    return float(np.sum(scale_px**2 * np.log1p((e / scale_px) ** 2)))


def adjust(model: Path, variant: str, truth: list[float], conf: dict) -> dict:
    """The last adjustment of ``model`` with the principal point ``variant``; its figures.
    ``truth``: gt.json's OPENCV params (OpenCV pixels)."""
    rec = pycolmap.Reconstruction(model)
    cam = next(iter(rec.cameras.values()))
    params = cam.params.copy()
    ix, iy = cam.principal_point_idxs()
    if variant == "true":
        params[[ix, iy]] = truth[2] + 0.5, truth[3] + 0.5
    else:
        params[[ix, iy]] = cam.width / 2.0, cam.height / 2.0
    cam.params = params
    sfm.final_adjustment(rec, conf, refine_principal_point=variant == "free")
    p = next(iter(rec.cameras.values())).params
    return {
        "focal_err": float(p[cam.focal_length_idxs()[0]] / truth[0] - 1.0),
        "pp_err_px": [float(p[ix] - 0.5 - truth[2]), float(p[iy] - 0.5 - truth[3])],
        "cost": robust_cost(rec, conf["final_loss_scale_px"]),
    }


def summary(rows: list[dict]) -> dict:
    out = {"n": len(rows)}
    for v in VARIANTS:
        fe = np.array([abs(r[v]["focal_err"]) for r in rows])
        out[v] = {
            "focal_within_1pct": int(np.sum(fe <= 0.01)),
            "mean_abs_focal_err": float(fe.mean()),
            "max_abs_focal_err": float(fe.max()),
        }
    rel = np.array([r["true"]["cost"] / r["free"]["cost"] - 1.0 for r in rows])
    out["true_minus_free_cost_rel"] = {
        "max": float(rel.max()),
        "median": float(np.median(rel)),
        "n_true_cheaper": int(np.sum(rel < 0)),
    }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True, help="an eval_workflow.py --work")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    conf = {**sfm.default_conf, "num_threads": 1}
    rows = []
    for model in sorted(args.work.glob("results/*/*/sfm")):
        obj, dive = model.parent.name, model.parent.parent.name
        truth = read_json(args.work / "dives" / dive / obj / "gt.json")["camera"]["params"]
        row = {"dive": dive, "object": obj}
        row.update({v: adjust(model, v, truth, conf) for v in VARIANTS})
        rows.append(row)
        print(json.dumps(row), flush=True)
    result = {"work": str(args.work), "summary": summary(rows), "rows": rows}
    print(json.dumps(result["summary"], indent=1))
    if args.json:
        write_json(args.json, result)


if __name__ == "__main__":
    main()
