"""How much an object's burial depth depends on which frames were used (paper section 5.1).

The paper reran its pipeline on n = 6 random samples of each video's frames and reports the
standard deviation of the burial depths. Here the scale, refine_pose and burial stages run
again on random subsets of the frames (their hypotheses and cameras) of the one
reconstruction; each subset's files go to a temporary folder, only the summary is kept.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

from poseidon.aggregate import burial, refine_pose, scale
from poseidon.core.config import merge_conf
from poseidon.core.io import read_json, write_json
from poseidon.inputs.cad import CadModel, cad_for

default_conf = {"enabled": False, "n_subsets": 6, "fraction": 0.7, "seed": 0}
MEASURES = {
    "burial_depth_m": ("burial_depth_mean_m", "burial_depth_std_m"),
    "burial_ratio": ("burial_ratio_mean", "burial_ratio_std"),
    "buried_volume_fraction": ("buried_volume_fraction_mean", "buried_volume_fraction_std"),
    "tilt_rad": ("tilt_mean_rad", "tilt_std_rad"),
}
"""burial.json measures summarised, and the names of their mean and standard deviation."""


def frame_subsets(stems: list[str], n: int, fraction: float, seed: int) -> list[list[str]]:
    """``n`` random subsets of ``stems``, each ``fraction`` of them (at least 3), sorted."""
    rng = np.random.default_rng(seed)
    k = min(len(stems), max(3, round(fraction * len(stems))))
    return [sorted(rng.choice(stems, size=k, replace=False).tolist()) for _ in range(n)]


def subset_files(hyps: dict, cams: dict, keep: list[str]) -> tuple[dict, dict]:
    """hypotheses.json and cameras.json restricted to the frames in ``keep``."""
    keep_set = set(keep)
    h = {**hyps, "frames": {s: v for s, v in hyps.get("frames", {}).items() if s in keep_set}}
    c = {**cams, "frames": {s: v for s, v in cams.get("frames", {}).items() if s in keep_set}}
    return h, c


def summarise(runs: list[dict]) -> dict:
    """Mean and sample standard deviation of each measure over the runs that succeeded."""
    ok = [r for r in runs if r["status"] == "ok"]
    out = {"n_ok": len(ok)}
    for key, (mean, std) in MEASURES.items():
        values = np.array([r[key] for r in ok], dtype=float)
        out[mean] = float(values.mean()) if len(values) else None
        out[std] = float(values.std(ddof=1)) if len(values) >= 2 else None
    return out


def run(
    *,
    hypotheses: Path,
    cameras: Path,
    cloud_object: Path,
    cloud_floor: Path,
    masks: Path,
    masks_dir: Path,
    uncertainty: Path,
    cad: dict | CadModel,
    conf: dict | None = None,
    stages: dict | None = None,
) -> dict:
    """The uncertainty stage: scale, refine_pose and burial on ``n_subsets`` random subsets of
    the frames, the spread of the burial measures to ``uncertainty`` (uncertainty.json);
    returns its content. ``stages`` holds the ``scale``, ``refine_pose`` and ``burial``
    settings (those of the main run, so the spread is that of the frames alone); ``masks``
    (masks.json next to ``masks_dir``) go to refine_pose and burial as in the main run.
    """
    conf = merge_conf(default_conf, conf, "uncertainty")
    cad = cad_for(cad)
    stage_confs = stages or {}
    out_json = uncertainty
    hyps, cams = read_json(hypotheses), read_json(cameras)
    stems = sorted(set(hyps.get("frames", {})) & set(cams.get("frames", {})))
    result = {
        "units": "m",
        "stage": "uncertainty",
        "n_subsets": conf["n_subsets"],
        "fraction": conf["fraction"],
        "seed": conf["seed"],
        "n_frames": len(stems),
    }
    runs = []
    with tempfile.TemporaryDirectory(prefix="poseidon-uncertainty-") as tmp:
        for i, keep in enumerate(
            frame_subsets(stems, conf["n_subsets"], conf["fraction"], conf["seed"])
        ):
            d = Path(tmp) / f"subset_{i}"
            h, c = subset_files(hyps, cams, keep)
            write_json(d / "hypotheses.json", h)
            write_json(d / "cameras.json", c)
            scale.run(
                hypotheses=d / "hypotheses.json",
                cameras=d / "cameras.json",
                cloud_object=cloud_object,
                cloud_floor=cloud_floor,
                scale=d / "scale.json",
                scaled=d / "scaled",
                conf=stage_confs.get("scale"),
            )
            refine_pose.run(
                hypotheses=d / "hypotheses.json",
                scale=d / "scale.json",
                scaled=d / "scaled",
                pose=d / "pose.json",
                cad=cad,
                masks=masks,
                masks_dir=masks_dir,
                conf=stage_confs.get("refine_pose"),
            )
            b = burial.run(
                pose=d / "pose.json",
                scale=d / "scale.json",
                scaled=d / "scaled",
                cameras=d / "cameras.json",
                burial=d / "burial.json",
                cad=cad,
                masks=masks,
                masks_dir=masks_dir,
                conf=stage_confs.get("burial"),
            )
            runs.append({"frames": keep, "status": b["status"], **{k: b.get(k) for k in MEASURES}})
    summary = summarise(runs)
    status = "ok" if summary["n_ok"] >= 2 else f"uncertainty: {summary['n_ok']} subset(s) succeeded"
    result.update({"status": status, **summary, "subsets": runs})
    write_json(out_json, result)
    print(
        f"status {status}, {summary['n_ok']} of {conf['n_subsets']} subsets, "
        f"burial depth std {summary.get('burial_depth_std_m')}",
        file=sys.stderr,
    )
    return result
