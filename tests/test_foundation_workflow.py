"""The workflow on the foundation-model backends (segment: grounded_sam, templates: dinov2),
with tiny random-weight models in a local models_dir: the wiring, not the accuracy."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import subprocess

import numpy as np
import pytest

from conftest import REPO, workflow_command
from poseidon.inputs.models import missing_message, resolve_device
from poseidon.synth import generate_dive
from tiny_models import build_models_dir

IDS = {
    "grounding_dino": "IDEA-Research/grounding-dino-tiny",
    "sam": "facebook/sam-vit-base",
    "dinov2": "facebook/dinov2-with-registers-small",
}
"""The ids config/config.yaml names: the tiny models are saved under them."""
PCA = 24
"""templates.pca_components, below the tiny DINOv2's width of 32."""


def settings(segment_dir, dinov2_dir) -> dict:
    """Config overrides: both foundation backends, their models_dir, small templates."""
    segment = {"models_dir": str(segment_dir), "device": "cpu", "batch_size": 2}
    # Random weights score every box near 0: keep them all, so that SAM runs.
    segment.update(box_threshold=0.0, text_threshold=0.0)
    templates = {"n_viewpoints": 6, "n_inplane": 2, "n_words": 16, "crop_size": 168}
    templates.update(pca_components=PCA, backend="dinov2")
    templates["dinov2"] = {"models_dir": str(dinov2_dir), "device": "auto", "batch_size": 3}
    return {"segment": {"backend": "grounded_sam", "grounded_sam": segment}, "templates": templates}


def snakemake(cmd: list[str], tmp_path, *args: str) -> subprocess.CompletedProcess:
    """``cmd`` with ``args`` (targets, options) offline, with an empty Hugging Face cache."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_HUB_CACHE": str(tmp_path / "hub")}
    cmd = [cmd[0], *args, *cmd[1:]]  # before --configfile, which takes every name after it
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=1500, env=env)


@pytest.fixture(scope="module")
def dive(tmp_path_factory):
    """One barrel, 8 small frames that sfm registers, no gt.json (nothing to evaluate)."""
    root = tmp_path_factory.mktemp("fm_dive")
    dive = generate_dive(
        root / "dive", seed=3, n_objects=1, difficulty="easy", n_frames=8, width=320,
        height=180, models=["barrel"], name="fm",
    )  # fmt: skip
    for gt in dive.glob("*/gt.json"):
        gt.unlink()
    return dive


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """The tiny models under the config's ids in a models_dir."""
    folder = tmp_path_factory.mktemp("fm_models")
    build_models_dir(folder, IDS)
    return folder


@pytest.mark.slow
def test_dive_through_grounded_sam_and_dinov2(dive, models, tmp_path):
    folders = {k: str(models / v) for k, v in IDS.items()}
    cmd, out = workflow_command(tmp_path, [dive], **settings(models, models))
    proc = snakemake(cmd, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    obj = out / "fm" / "barrel_01"

    masks = json.loads((obj / "masks.json").read_text())
    assert masks["status"] == "ok" and masks["backend"] == "grounded_sam"
    n = masks["n_frames"]
    assert n >= 2 and masks["n_masks"] >= 1
    sam_folders = {k: folders[k] for k in ("grounding_dino", "sam")}
    assert masks["info"] == {"device": "cpu", "models": sam_folders, "batches": math.ceil(n / 2)}
    assert f"grounded_sam: 2/{n} frames" in (obj / "logs" / "segment.log").read_text()
    for row in masks["frames"].values():
        assert row["backend"] == "grounded_sam"
        assert row["mask"] is None or (obj / "masks" / row["mask"]).is_file()

    [tset] = (out / "templates" / "barrel").glob("*/templates.json")
    meta = json.loads(tset.read_text())
    assert meta["backend"] == "dinov2" and meta["n_templates"] == 12
    assert meta["backend_conf"] == {"models": {"dinov2": IDS["dinov2"]}, "layer": 9}
    auto = resolve_device("auto")
    # 12 templates described 8 and 4 at a time, at most 3 crops per forward pass: 3 + 2.
    dinov2 = {"device": auto, "model": folders["dinov2"]}
    assert meta["backend_info"] == {**dinov2, "forward_passes": 5}
    index = np.load(tset.parent / "index.npz")
    assert meta["descriptor_dim"] == PCA and index["pca_components"].shape == (PCA, 32)

    hyps = json.loads((obj / "hypotheses.json").read_text())
    assert hyps["backend"] == "dinov2" and hyps["templates"] == meta["key"]
    assert len(hyps["frames"]) >= 1  # one forward pass per frame described
    # one forward pass per frame, in this process or the second one (8 frames and more split)
    info = hyps["backend_info"]
    assert info["forward_passes"] + info["helper_frames"] == len(hyps["frames"])
    assert {k: info[k] for k in dinov2} == dinov2

    burial = json.loads((obj / "burial.json").read_text())
    with open(out / "fm" / "burial.csv", newline="") as fh:
        [row] = list(csv.DictReader(fh))
    assert row["backends"] == "segment: grounded_sam; pose: dinov2; sfm: colmap"
    # Random weights may well end in a failure: then as a stage's reason, not a crash.
    assert row["status"] == burial["status"]
    assert burial["status"] == "ok" or re.match(r"^[a-z_]+: \S", burial["status"])


@pytest.mark.slow
def test_missing_weights_stop_the_run_with_the_fetch_command(dive, models, tmp_path):
    absent = tmp_path / "absent"
    for segment_dir, dinov2_dir, kind, stage in (
        (models, absent, "dinov2", "templates"),
        (absent, models, "grounding_dino", "segment, object fm/barrel_01"),
    ):
        work = tmp_path / kind
        cmd, out = workflow_command(work, [dive], **settings(segment_dir, dinov2_dir))
        proc = snakemake(cmd, tmp_path)
        assert proc.returncode != 0
        assert f"{stage}: {missing_message(kind, IDS[kind], absent)}" in proc.stderr
        assert not out.exists()  # before any job
    # What the message says to run still runs (nothing is fetched in a dry run).
    cmd, _ = workflow_command(tmp_path / "fetch", [dive], **settings(absent, absent))
    proc = snakemake(cmd, tmp_path, "fetch_models", "-n")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert re.search(r"^fetch_models\s+1$", proc.stdout, re.M)
