"""Planes fitted to points: RANSAC (open3d) refined by least squares on the inliers, oriented
towards the cameras, and the frame they define (the floor frame of DESIGN.md)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from poseidon.geometry.transforms import make_T


@dataclass
class Plane:
    normal: np.ndarray
    d: float
    inliers: np.ndarray
    rmse: float

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of points (N, 3) to the plane, positive on the normal's side."""
        return np.asarray(points, dtype=float) @ self.normal + self.d


def fit_plane(
    points: np.ndarray, threshold: float = 0.05, iterations: int = 2000, seed: int = 0
) -> Plane:
    """RANSAC plane (``n . x + d = 0``, unit n) with ``threshold`` meters, then a least-squares
    refit on the inliers."""
    import open3d as o3d  # here: the segment stage needs only refit, without open3d's 1.5 s

    points = np.asarray(points, dtype=float)
    if len(points) < 3:
        raise ValueError(f"need at least 3 floor points, got {len(points)}")
    o3d.utility.random.seed(seed)
    pc = o3d.geometry.PointCloud()
    pc.points = o3d.utility.Vector3dVector(points)
    (a, b, c, d), idx = pc.segment_plane(threshold, 3, iterations)
    normal = np.array([a, b, c]) / np.linalg.norm([a, b, c])
    d = d / np.linalg.norm([a, b, c])
    inl = np.zeros(len(points), bool)
    inl[idx] = True
    normal, d, inl = refit(points, inl, threshold, rounds=3, hint=normal)
    res = points[inl] @ normal + d
    return Plane(normal, d, inl, float(np.sqrt(np.mean(res**2))))


def refit(
    points: np.ndarray,
    inliers: np.ndarray,
    threshold: float,
    rounds: int,
    hint: np.ndarray | None = None,
) -> tuple[np.ndarray, float, np.ndarray]:
    """Least-squares plane (unit n, d with ``n . x + d = 0``) of the ``inliers``, then of the
    points within ``threshold`` of it, ``rounds`` times; n on the side of ``hint`` if given."""
    for _ in range(rounds):
        centroid = points[inliers].mean(axis=0)
        n = np.linalg.svd(points[inliers] - centroid, full_matrices=False)[2][-1]
        if hint is not None and n @ hint < 0:
            n = -n
        d = -float(n @ centroid)
        inliers = np.abs(points @ n + d) < threshold
    return n, d, inliers


def orient_towards(plane: Plane, viewpoints: np.ndarray) -> Plane:
    """The same plane with its normal on the side of ``viewpoints`` (camera centres)."""
    if np.median(plane.distance(viewpoints)) >= 0:
        return plane
    return Plane(-plane.normal, -plane.d, plane.inliers, plane.rmse)


def floor_frame(plane: Plane, anchor: np.ndarray) -> np.ndarray:
    """``T_floor2world``: origin at ``anchor`` projected on the plane, z along the normal.

    x is the world x axis projected on the plane (y when x is near the normal), so the frame
    is deterministic.
    """
    z = plane.normal
    ref = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = ref - (ref @ z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    origin = np.asarray(anchor, dtype=float) - plane.distance(anchor[None])[0] * z
    return make_T(np.stack([x, y, z], axis=1), origin)
