"""Exact point-to-surface distances to triangle meshes, with open3d's raycasting scene."""

from __future__ import annotations

import numpy as np


def surface_distance(points: np.ndarray, meshes) -> np.ndarray:
    """Distance of each point to the nearest surface of the (trimesh) meshes, same frame.

    Exact, unlike the distance to surface samples, which adds about half the samples'
    spacing: 3000 samples of a drum's 2.3 m2 lie 2.7 cm apart."""
    import open3d as o3d  # here: stages that never measure a distance skip its import

    scene = o3d.t.geometry.RaycastingScene()
    for mesh in meshes:
        scene.add_triangles(
            o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
            o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)),
        )
    query = o3d.core.Tensor(np.asarray(points, np.float32).reshape(-1, 3))
    return scene.compute_distance(query).numpy().astype(float)
