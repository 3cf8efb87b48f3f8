"""The seafloor plane around an object (paper 3.10), as burial measures against it and as
refine_pose checks a rotation mode's silhouette against it.

The plane is fitted by RANSAC to the floor cloud within ``floor_radius_m`` of the object,
refined by least squares on its inliers, with its normal turned towards the cameras (out of
the sediment).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from poseidon.geometry.plane import Plane, fit_plane, orient_towards

FLOOR_CONF = {
    "plane_threshold_m": 0.05,
    "plane_iterations": 2000,
    "floor_radius_m": 2.5,
    "min_floor_points": 50,
    "seed": 0,
}


@dataclass
class Floor:
    """The fitted plane, the floor points it was fitted to and the camera centres."""

    plane: Plane
    near: np.ndarray
    centres: np.ndarray


def fit_floor(
    floor_points: np.ndarray, centre: np.ndarray, frames: dict, conf: dict
) -> Floor | str:
    """The floor plane around ``centre`` (the object's, world frame) from the floor cloud,
    oriented towards the cameras of ``frames`` (scaled cameras.json frames); the reason as a
    string where fewer than ``min_floor_points`` floor points lie within ``floor_radius_m``.
    ``conf``: burial's settings (those of ``FLOOR_CONF`` at least)."""
    centre = np.asarray(centre, dtype=float)
    floor_points = np.asarray(floor_points, dtype=float).reshape(-1, 3)
    near = floor_points[np.linalg.norm(floor_points - centre, axis=1) < conf["floor_radius_m"]]
    if len(near) < conf["min_floor_points"]:
        return (
            f"no floor ({len(near)} floor points within {conf['floor_radius_m']} m of the object)"
        )
    plane = fit_plane(near, conf["plane_threshold_m"], conf["plane_iterations"], conf["seed"])
    centres = np.array([np.asarray(c["T_cam2world"])[:3, 3] for c in frames.values()])
    return Floor(orient_towards(plane, centres), near, centres)
