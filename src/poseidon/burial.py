"""Seafloor plane and burial depth (paper 3.10).

The floor is a plane fitted by RANSAC (open3d) to the floor cloud, refined by least squares on
its inliers, with the normal turned towards the cameras (out of the sediment). The floor
frame has its origin on the plane below the object and +z along that normal; the burial
depth is how far the lowest point of the posed CAD model lies below z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
import trimesh

from poseidon.evaluate import burial_depth, oriented_height
from poseidon.transforms import apply, invert, make_T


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
    for _ in range(3):
        sel = points[inl]
        centroid = sel.mean(axis=0)
        _, _, vt = np.linalg.svd(sel - centroid, full_matrices=False)
        n = vt[-1] if vt[-1] @ normal >= 0 else -vt[-1]
        normal, d = n, -float(n @ centroid)
        inl = np.abs(points @ normal + d) < threshold
    res = points[inl] @ normal + d
    return Plane(normal, d, inl, float(np.sqrt(np.mean(res**2))))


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


def buried_volume_fraction(mesh: trimesh.Trimesh, T_obj2floor: np.ndarray) -> float:
    """Fraction of the (watertight) mesh's volume below the floor plane z = 0."""
    posed = mesh.copy()
    posed.apply_transform(T_obj2floor)
    zmin, zmax = posed.bounds[:, 2]
    if zmax <= 0:
        return 1.0
    if zmin >= 0:
        return 0.0
    below = trimesh.intersections.slice_mesh_plane(posed, [0, 0, -1.0], [0, 0, 0], cap=True)
    return float(np.clip(below.volume / posed.volume, 0.0, 1.0))


def axis_tilt(T_obj2floor: np.ndarray) -> float:
    """Angle in radians between the object's long (z) axis and the floor normal, in
    [0, pi/2]: 0 for an upright object, pi/2 for one lying on its side."""
    c = abs(float(T_obj2floor[2, 2]))
    return float(np.arccos(np.clip(c, 0.0, 1.0)))


def burial_measures(mesh: trimesh.Trimesh, T_obj2floor: np.ndarray) -> dict:
    """Burial depth, oriented height, burial ratio, buried volume fraction and tilt."""
    verts = np.asarray(mesh.vertices)
    depth = burial_depth(verts, T_obj2floor)
    height = oriented_height(verts, T_obj2floor)
    tilt = axis_tilt(T_obj2floor)
    return {
        "burial_depth_m": depth,
        "oriented_height_m": height,
        "burial_ratio": depth / height if height > 0 else float("nan"),
        "buried_volume_fraction": buried_volume_fraction(mesh, T_obj2floor),
        "tilt_rad": tilt,
        "tilt_deg": float(np.degrees(tilt)),
    }


def object_in_floor(T_obj2world: np.ndarray, T_floor2world: np.ndarray) -> np.ndarray:
    """``T_obj2floor`` from the object's and the floor's world poses."""
    return invert(T_floor2world) @ T_obj2world


def lowest_point(mesh: trimesh.Trimesh, T_obj2floor: np.ndarray) -> np.ndarray:
    """The posed vertex with the lowest z, in the floor frame (QA pictures mark it)."""
    pts = apply(T_obj2floor, np.asarray(mesh.vertices))
    return pts[np.argmin(pts[:, 2])]
