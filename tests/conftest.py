"""Shared fixtures: tiny hand-made dives, built in a temporary folder per test."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

REPO = Path(__file__).resolve().parents[1]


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
