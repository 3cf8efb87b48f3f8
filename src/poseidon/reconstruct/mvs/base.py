"""What every dense backend shares: the sparse model it starts from and its interface."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pycolmap

from poseidon.core.ply import PointCloud
from poseidon.core.registry import Backend
from poseidon.reconstruct.colmap_camera import to_opencv


@dataclass
class SparseView:
    """A registered image: ``x_cam = R x_world + t``, OpenCV intrinsics K, the sparse points it
    sees (indices into ``SparseModel.xyz``)."""

    name: str
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int
    point_idx: np.ndarray

    @property
    def center(self) -> np.ndarray:
        return -self.R.T @ self.t


@dataclass
class SparseModel:
    """The registered images (name order) and sparse 3D points of a COLMAP model."""

    views: list[SparseView]
    xyz: np.ndarray


def load_sparse(sfm_dir: str | Path) -> SparseModel:
    """Read a COLMAP model written by the sfm stage (pinhole cameras)."""
    rec = pycolmap.Reconstruction(str(sfm_dir))
    ids = np.array(sorted(rec.points3D), dtype=np.int64)
    index = {int(pid): i for i, pid in enumerate(ids)}
    xyz = np.array([rec.points3D[int(p)].xyz for p in ids]).reshape(-1, 3)
    views = []
    for image in sorted(rec.images.values(), key=lambda im: im.name):
        if not image.has_pose:
            continue
        cam = image.camera
        if not cam.is_undistorted():
            raise ValueError(f"{sfm_dir}: camera {cam.model_name} has distortion; expected pinhole")
        M = image.cam_from_world().matrix()
        seen = [index[p.point3D_id] for p in image.points2D if p.has_point3D()]
        views.append(
            SparseView(
                name=image.name,
                K=to_opencv(cam.calibration_matrix()),
                R=M[:, :3].copy(),
                t=M[:, 3].copy(),
                width=int(cam.width),
                height=int(cam.height),
                point_idx=np.array(seen, dtype=np.int64),
            )
        )
    if len(views) < 2:
        raise ValueError(f"{sfm_dir}: {len(views)} registered image(s); dense needs two or more")
    return SparseModel(views, xyz)


class DenseBackend(Backend, ABC):
    """A multi-view stereo method: from the sfm model and images to a dense cloud with colours
    and normals, in the model's frame. Subclasses set ``name`` and ``default_conf``; ``info``
    is written to dense.json."""

    stage: ClassVar[str] = "dense"

    @classmethod
    def unavailable(cls) -> str | None:
        """Why this backend cannot run on this machine, or None when it can."""
        return None

    @abstractmethod
    def reconstruct(self, sfm_dir: Path, image_dir: Path, work_dir: Path) -> PointCloud:
        """The dense cloud; ``work_dir`` is scratch space, deleted afterwards."""
