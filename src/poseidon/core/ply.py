"""Point clouds as PLY files (plyfile): points, colours and normals, empty clouds included.

A stage that writes a cloud records how it went in its JSON sidecar (dense.json,
cloud_segmentation.json), never in the PLY. Files are written under a temporary name and
moved into place, so no half-written cloud is left under the final name.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from plyfile import PlyData, PlyElement


@dataclass
class PointCloud:
    """(N, 3) points, optional (N, 3) uint8 RGB colours and (N, 3) unit normals."""

    points: np.ndarray
    colors: np.ndarray | None = None
    normals: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, keep: np.ndarray) -> PointCloud:
        return PointCloud(
            self.points[keep],
            None if self.colors is None else self.colors[keep],
            None if self.normals is None else self.normals[keep],
        )


def write_ply(path: str | Path, cloud: PointCloud, comments: list[str] | tuple = ()) -> Path:
    """Binary little-endian PLY: x y z (float32), nx ny nz, red green blue where present."""
    fields = [(axis, "<f4", cloud.points[:, i]) for i, axis in enumerate("xyz")]
    if cloud.normals is not None:
        fields += [(f"n{axis}", "<f4", cloud.normals[:, i]) for i, axis in enumerate("xyz")]
    if cloud.colors is not None:
        fields += [(c, "u1", cloud.colors[:, i]) for i, c in enumerate(("red", "green", "blue"))]
    data = np.empty(len(cloud), dtype=[(name, t) for name, t, _ in fields])
    for name, _, values in fields:
        data[name] = values
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        PlyData([PlyElement.describe(data, "vertex")], comments=list(comments)).write(str(tmp))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def read_ply(path: str | Path) -> PointCloud:
    """The vertices of a PLY point cloud (any PLY format plyfile reads)."""
    try:
        vertex = PlyData.read(str(path))["vertex"].data
    except (KeyError, ValueError, OSError) as exc:
        raise ValueError(f"{path}: not a PLY point cloud ({exc})") from None
    names = vertex.dtype.names or ()

    def stack(keys, dtype):
        if not all(k in names for k in keys):
            return None
        return np.stack([np.asarray(vertex[k]) for k in keys], axis=1).astype(dtype)

    points = stack(("x", "y", "z"), np.float64)
    if points is None:
        raise ValueError(f"{path}: PLY vertices have no x, y, z")
    return PointCloud(
        points, stack(("red", "green", "blue"), np.uint8), stack(("nx", "ny", "nz"), np.float32)
    )


def read_points(path: str | Path) -> np.ndarray:
    """Points (N, 3) of a PLY point cloud, as floats; empty for an empty cloud."""
    return read_ply(path).points.astype(float)
