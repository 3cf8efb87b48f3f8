"""Shared fixtures: tiny hand-made dives, built in a temporary folder per test."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = str(Path(sys.executable).with_name("snakemake"))
INTEGRATION_CLIP = {
    "seed": 3, "n_objects": 1, "difficulty": "easy", "n_frames": 14, "width": 480,
    "height": 270, "models": ["barrel"],
}  # fmt: skip
"""The small-object integration clip (generate_dive's arguments)."""
INTEGRATION_CONFIG = {
    "evaluate": {"vsd": False},
    "templates": {"n_viewpoints": 24, "n_inplane": 8, "n_words": 64},
    "refine_pose": {"icp_samples": 1500, "icp_max_points": 5000},
}
"""The config overrides its runs use (fewer templates, no VSD)."""


def _frame(path: Path, seed: int) -> None:
    rng = np.random.default_rng(seed)
    Image.fromarray(rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)).save(path)


def write_dive(root: Path, name: str = "d1", objects=("obj_a", "obj_b"), frames: int = 3) -> Path:
    """A minimal valid dive: dive.yaml, objects.csv, frames, masks, nav.csv and gt.json."""
    root.mkdir(parents=True, exist_ok=True)
    settings = {"name": name, "date": "2023-05-01", "frame_step_s": 1.5}
    (root / "dive.yaml").write_text(yaml.safe_dump(settings))
    lines = ["object_id,cad_model,lat,lon,depth_m,notes"]
    for i, oid in enumerate(objects):
        lines.append(f"{oid},barrel,33.6{i},-118.4{i},890,")
        folder = root / oid
        (folder / "frames").mkdir(parents=True)
        (folder / "masks").mkdir()
        nav = ["frame,time,lat,lon,depth_m,heading_deg"]
        gt = {"units": "m", "burial_depth_m": 0.3, "K": [[30, 0, 16], [0, 30, 12], [0, 0, 1]]}
        gt["frames"] = {}
        for k in range(frames):
            stem = f"{k + 1:06d}"
            _frame(folder / "frames" / f"{stem}.png", k)
            Image.fromarray(np.zeros((24, 32), np.uint8)).save(folder / "masks" / f"{stem}.png")
            nav.append(f"{stem},{1.5 * k},33.6{i},-118.4{i},890,10")
            T = np.eye(4)
            T[2, 3] = 3.0
            gt["frames"][stem] = {"T_obj2cam": T.tolist(), "T_floor2cam": T.tolist()}
        (folder / "nav.csv").write_text("\n".join(nav) + "\n")
        (folder / "gt.json").write_text(json.dumps(gt))
    (root / "objects.csv").write_text("\n".join(lines) + "\n")
    return root


@pytest.fixture
def dive_dir(tmp_path: Path) -> Path:
    return write_dive(tmp_path / "dive1")


def sfm_undistort(out: Path, images: Path, camera: dict | None = None, threads: int = 2) -> Path:
    """sfm and undistort of ``images`` into ``out`` as the workflow lays them out (sfm/,
    sfm.json, undistorted/images, undistorted/sparse, cameras.json); returns ``out``."""
    from poseidon.reconstruct import sfm, undistort

    sfm.run(
        conf={"num_threads": threads},
        images=images,
        model=out / "sfm",
        report=out / "sfm.json",
        camera=camera,
    )
    undistort.run(
        model=out / "sfm",
        report=out / "sfm.json",
        images=images,
        undistorted=out / "undistorted" / "images",
        sparse=out / "undistorted" / "sparse",
        cameras=out / "cameras.json",
    )
    return out


def workflow_command(workdir: Path, dives: list[Path], **overrides) -> tuple[list[str], Path]:
    """The ``snakemake --cores 2`` command over ``dives`` with config ``overrides``, its
    results going to ``workdir/out``; (command, results folder)."""
    out = workdir / "out"
    cfg = {"dives": [str(d) for d in dives], "results_dir": str(out), **overrides}
    path = workdir / "config.yaml"
    workdir.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(cfg))
    return [SNAKEMAKE, "--cores", "2", "--nolock", "--configfile", str(path)], out


def run_workflow(workdir: Path, dive: Path, **overrides) -> Path:
    """The whole workflow on ``dive``; the results folder."""
    cmd, out = workflow_command(workdir, [dive], **overrides)
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=1500)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out


@pytest.fixture(scope="session")
def integration(tmp_path_factory) -> tuple[Path, Path]:
    """The integration clip through the whole workflow once: (dive, results folder)."""
    from poseidon.synth import generate_dive

    root = tmp_path_factory.mktemp("integration")
    dive = generate_dive(root / "dive", name="itest", **INTEGRATION_CLIP)
    return dive, run_workflow(root, dive, **INTEGRATION_CONFIG)


def pytest_collection_modifyitems(items):
    """The cluster run (test_slurm.py) is submitted first and checked last: it mostly waits on
    the scheduler, so the other tests run meanwhile."""
    first = [i for i in items if i.name == "test_cluster_run_is_submitted"]
    last = [i for i in items if i.name == "test_integration_dive_on_slurm"]
    items[:] = first + [i for i in items if i not in first and i not in last] + last
