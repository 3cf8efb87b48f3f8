"""One short synthetic clip through the real Snakemake workflow, scored on its burial depth."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from conftest import REPO
from poseidon.synth import generate_dive

SNAKEMAKE = str(Path(sys.executable).with_name("snakemake"))


def run_workflow(tmp_path: Path, dive: Path, **overrides) -> Path:
    """The whole workflow on ``dive`` with config ``overrides`` (VSD off); the results folder."""
    out = tmp_path / "out"
    cfg = {"dives": [str(dive)], "results_dir": str(out), "evaluate": {"vsd": False}, **overrides}
    cfg_path = tmp_path / "config.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    cmd = [SNAKEMAKE, "--cores", "2", "--nolock", "--configfile", str(cfg_path)]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=1500)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out


@pytest.mark.slow
def test_small_object_end_to_end_burial_error(tmp_path):
    dive = generate_dive(
        tmp_path / "dive",
        seed=3,
        n_objects=1,
        difficulty="easy",
        n_frames=14,
        width=480,
        height=270,
        models=["barrel"],
        name="itest",
    )
    out = run_workflow(
        tmp_path,
        dive,
        templates={"n_viewpoints": 24, "n_inplane": 8, "n_words": 64},
        refine_pose={"icp_samples": 1500, "icp_max_points": 5000},
    )
    obj = next(p for p in (out / "itest").iterdir() if (p / "burial.json").exists())
    burial = json.loads((obj / "burial.json").read_text())
    gt = json.loads((dive / obj.name / "gt.json").read_text())
    assert burial["status"] == "ok"
    assert abs(burial["burial_depth_m"] - gt["burial_depth_m"]) < 0.08
    metrics = json.loads((obj / "metrics.json").read_text())
    assert metrics["multiview"]["ar_mssd"] > 0.3
    table = (out / "itest" / "burial.csv").read_text()
    assert obj.name in table and ",ok," in table


@pytest.mark.slow
def test_object_whose_clip_cannot_be_reconstructed_keeps_its_row(tmp_path):
    dive = generate_dive(
        tmp_path / "dive", seed=5, n_objects=1, difficulty="easy", n_frames=6, width=320,
        height=180, models=["barrel"], name="broken",
    )  # fmt: skip
    obj = next(p for p in dive.iterdir() if (p / "frames").is_dir())
    rng = np.random.default_rng(0)
    for frame in (obj / "frames").iterdir():
        cv2.imwrite(str(frame), rng.integers(0, 256, (180, 320, 3), np.uint8))
    out = run_workflow(
        tmp_path, dive, templates={"n_viewpoints": 12, "n_inplane": 4, "n_words": 16}
    )
    burial = json.loads((out / "broken" / obj.name / "burial.json").read_text())
    assert burial["status"].startswith("sfm: ") and "no image pair" in burial["status"]
    with open(out / "broken" / "burial.csv", newline="") as fh:
        rows = {row["object_id"]: row for row in csv.DictReader(fh)}
    assert rows[obj.name]["status"] == burial["status"] and rows[obj.name]["burial_depth_m"] == ""
