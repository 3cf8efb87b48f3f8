"""The dense stage (paper 3.7): a dense point cloud with colours and normals from the sfm model.

One class per backend behind one interface (:class:`DenseBackend`); ``auto`` takes the first of
``BACKENDS`` that can run here, so a GPU build of pycolmap gets PatchMatch and a CPU gets the
SGM backend.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

from poseidon.core.io import read_json, upstream_status, write_json
from poseidon.reconstruct.mvs.base import DenseBackend
from poseidon.reconstruct.mvs.cpu import CpuMvs
from poseidon.reconstruct.mvs.patchmatch import PatchMatch
from poseidon.reconstruct.segment_cloud import PointCloud, write_ply

BACKENDS: dict[str, type[DenseBackend]] = {"patchmatch": PatchMatch, "cpu": CpuMvs}

default_conf = {"backend": "auto", "num_threads": -1, "cpu": {}, "patchmatch": {}}


def pick_backend(name: str) -> type[DenseBackend]:
    """The backend class called ``name``; ``auto``: the first that can run on this machine."""
    if name == "auto":
        for cls in BACKENDS.values():
            if cls.unavailable() is None:
                return cls
        raise RuntimeError("no dense backend can run here")
    if name not in BACKENDS:
        raise ValueError(
            f"dense.backend: expected auto or one of {', '.join(BACKENDS)}, got {name!r}"
        )
    why = BACKENDS[name].unavailable()
    if why:
        raise RuntimeError(f"dense backend {name!r} cannot run here: {why}")
    return BACKENDS[name]


def load_backend(conf: dict | None = None) -> DenseBackend:
    """The configured backend, with its own options and the stage's thread count."""
    conf = {**default_conf, **(conf or {})}
    cls = pick_backend(conf["backend"])
    return cls({**conf.get(cls.name, {}), "num_threads": conf["num_threads"]})


def main(
    conf: dict,
    sfm_dir: Path,
    image_dir: Path,
    cameras_json: Path,
    output: Path,
    report_json: Path,
) -> Path:
    """Write the dense cloud of the (undistorted) sfm model, COLMAP frame, to ``output`` (PLY)
    and what the backend did to ``report_json`` (dense.json). Returns ``report_json``.

    Where the model cannot be densified (sfm failed, fewer than two views, no pair that
    rectifies) the cloud is empty and dense.json's ``status`` says why; the object's later
    stages pass that on instead of stopping the dive.
    """
    backend = load_backend(conf)
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    status = upstream_status(read_json(cameras_json))
    cloud = PointCloud(np.zeros((0, 3), np.float32))
    if status == "ok":
        try:
            with tempfile.TemporaryDirectory(dir=output.parent, prefix=".dense-") as work:
                cloud = backend.reconstruct(Path(sfm_dir), Path(image_dir), Path(work))
        except (ValueError, RuntimeError) as exc:  # too few views, bad images
            status = f"dense: {exc}"
    if status == "ok" and len(cloud) == 0:
        status = "dense: no depth passed the consistency check across views"
    if status != "ok":
        print(f"dense failed: {status}", file=sys.stderr)
    write_ply(output, cloud, [f"backend {backend.name}", "frame colmap (unscaled)"])
    report = {
        "stage": "dense",
        "status": status,
        "backend": backend.name,
        "n_points": len(cloud),
        **backend.info,
    }
    return write_json(report_json, report)


__all__ = [
    "BACKENDS",
    "CpuMvs",
    "DenseBackend",
    "PatchMatch",
    "load_backend",
    "main",
    "pick_backend",
]
