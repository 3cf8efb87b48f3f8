"""The dense stage (paper 3.7): a dense point cloud with colours and normals from the sfm model.

One class per backend behind one interface (:class:`~poseidon.reconstruct.mvs.base.DenseBackend`,
in ``poseidon.reconstruct.mvs``); ``auto`` takes the first of ``BACKENDS`` that can run here,
so a GPU build of pycolmap gets PatchMatch and a CPU gets the SGM backend.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

from poseidon.core.config import merge_conf
from poseidon.core.io import read_json, upstream_status, write_json
from poseidon.core.ply import PointCloud, write_ply
from poseidon.core.registry import Backends
from poseidon.reconstruct.mvs.base import DenseBackend

BACKENDS = Backends(
    "dense",
    {
        "patchmatch": "poseidon.reconstruct.mvs.patchmatch:PatchMatch",
        "cpu": "poseidon.reconstruct.mvs.cpu:CpuMvs",
    },
)
"""In the order ``auto`` tries them."""

default_conf = {"backend": "auto", "num_threads": -1, "cpu": {}, "patchmatch": {}}


def pick_backend(name: str) -> type[DenseBackend]:
    """The backend class called ``name``; ``auto``: the first that can run on this machine."""
    if name == "auto":
        for candidate in BACKENDS.names():
            cls = BACKENDS.get(candidate)
            if cls.unavailable() is None:
                return cls
        raise RuntimeError("no dense backend can run here")
    cls = BACKENDS.get(name)
    why = cls.unavailable()
    if why:
        raise RuntimeError(f"dense backend {name!r} cannot run here: {why}")
    return cls


def stage_conf(conf: dict | None = None) -> dict:
    """``default_conf`` updated by ``conf``; each backend's block is checked by the backend."""
    conf = dict(conf or {})
    blocks = {name: conf.pop(name) for name in list(conf) if name in BACKENDS}
    return {**merge_conf(default_conf, conf, "dense"), **blocks}


def load_backend(conf: dict | None = None) -> DenseBackend:
    """The configured backend, with its own options and the stage's thread count."""
    conf = stage_conf(conf)
    cls = pick_backend(conf["backend"])
    return cls({**conf.get(cls.name, {}), "num_threads": conf["num_threads"]})


def run(
    *,
    model: Path,
    images: Path,
    cameras: Path,
    cloud: Path,
    report: Path,
    conf: dict | None = None,
    threads: int | None = None,
) -> Path:
    """The dense stage: the dense cloud of the (undistorted) sfm ``model`` and ``images``,
    COLMAP frame, to ``cloud`` (PLY) and what the backend did to ``report`` (dense.json),
    which it returns.

    Where the model cannot be densified (sfm failed, fewer than two views, no pair that
    rectifies) the cloud is empty and dense.json's ``status`` says why; the object's later
    stages pass that on instead of stopping the dive.
    """
    conf = stage_conf(conf)
    if threads:
        conf["num_threads"] = threads
    backend = load_backend(conf)
    output = Path(cloud)
    output.parent.mkdir(parents=True, exist_ok=True)
    status = upstream_status(read_json(cameras))
    points = PointCloud(np.zeros((0, 3), np.float32))
    if status == "ok":
        try:
            with tempfile.TemporaryDirectory(dir=output.parent, prefix=".dense-") as work:
                points = backend.reconstruct(Path(model), Path(images), Path(work))
        except (ValueError, RuntimeError) as exc:  # too few views, bad images
            status = f"dense: {exc}"
    if status == "ok" and len(points) == 0:
        status = "dense: no depth passed the consistency check across views"
    if status != "ok":
        print(f"dense failed: {status}", file=sys.stderr)
    write_ply(output, points, [f"backend {backend.name}", "frame colmap (unscaled)"])
    print(f"{output}: {len(points)} points", file=sys.stderr)
    result = {
        "stage": "dense",
        "status": status,
        "backend": backend.name,
        "n_points": len(points),
        **backend.info,
    }
    return write_json(report, result)
