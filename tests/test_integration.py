"""One short synthetic clip through the real Snakemake workflow, scored on its burial depth."""

from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pytest

from conftest import INTEGRATION_CONFIG, run_workflow
from poseidon.synth import generate_dive


@pytest.mark.slow
def test_small_object_end_to_end_burial_error(integration):
    dive, out = integration
    obj = next(p for p in (out / "itest").iterdir() if (p / "burial.json").exists())
    burial = json.loads((obj / "burial.json").read_text())
    gt = json.loads((dive / obj.name / "gt.json").read_text())
    assert burial["status"] == "ok"
    assert abs(burial["burial_depth_m"] - gt["burial_depth_m"]) < 0.08
    metrics = json.loads((obj / "metrics.json").read_text())
    assert metrics["multiview"]["ar_mssd"] > 0.3
    fit = json.loads((obj / "pose.json").read_text())["size_correction"]["fit"]
    assert fit["fit"] in ("symmetric", "one_sided") and fit["why"]
    assert burial["size_correction"]["fit"] == fit["fit"]
    table = (out / "itest" / "burial.csv").read_text()
    assert obj.name in table and ",ok," in table


@pytest.mark.slow
def test_object_whose_clip_cannot_be_reconstructed_keeps_its_row(tmp_path, integration):
    dive = generate_dive(
        tmp_path / "dive", seed=5, n_objects=1, difficulty="easy", n_frames=6, width=320,
        height=180, models=["barrel"], name="broken",
    )  # fmt: skip
    obj = next(p for p in dive.iterdir() if (p / "frames").is_dir())
    rng = np.random.default_rng(0)
    for frame in (obj / "frames").iterdir():
        cv2.imwrite(str(frame), rng.integers(0, 256, (180, 320, 3), np.uint8))
    shared = integration[1] / "templates"  # the barrel's set is there: not built again
    out = run_workflow(tmp_path, dive, **INTEGRATION_CONFIG, templates_dir=str(shared))
    burial = json.loads((out / "broken" / obj.name / "burial.json").read_text())
    assert burial["status"].startswith("sfm: ") and "no image pair" in burial["status"]
    with open(out / "broken" / "burial.csv", newline="") as fh:
        rows = {row["object_id"]: row for row in csv.DictReader(fh)}
    assert rows[obj.name]["status"] == burial["status"] and rows[obj.name]["burial_depth_m"] == ""
