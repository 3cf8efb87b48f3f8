"""What the burial stage measures of a posed CAD model under the floor plane (paper 3.10):
burial depth (the lowest vertex below z = 0 of the floor frame), oriented height, burial ratio,
buried volume fraction and tilt. The evaluate stage scores these same measures."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from poseidon.geometry.transforms import apply, invert

if TYPE_CHECKING:
    import trimesh


def _posed_z(vertices_obj: np.ndarray, T_obj2floor: np.ndarray) -> np.ndarray:
    z = apply(np.asarray(T_obj2floor, dtype=float), vertices_obj)[:, 2]
    if z.size == 0:
        raise ValueError("no vertices")
    return z


def burial_depth(vertices_obj: np.ndarray, T_obj2floor: np.ndarray) -> float:
    """Burial depth in meters: ``|z|`` of the lowest posed vertex below the floor z=0.

    ``vertices_obj`` is (N, 3) in the object frame and ``T_obj2floor`` poses it in the
    floor frame (origin on the seafloor plane, +z into the water). The lowest point of a
    mesh is a vertex, so vertices suffice. An object above the floor has depth 0.
    """
    return max(0.0, -float(_posed_z(vertices_obj, T_obj2floor).min()))


def oriented_height(vertices_obj: np.ndarray, T_obj2floor: np.ndarray) -> float:
    """Height in meters of the posed object along the floor normal (max z - min z)."""
    z = _posed_z(vertices_obj, T_obj2floor)
    return float(z.max() - z.min())


def burial_ratio(vertices_obj: np.ndarray, T_obj2floor: np.ndarray) -> float:
    """Fraction of the oriented height that is buried: burial depth / oriented height."""
    return burial_depth(vertices_obj, T_obj2floor) / oriented_height(vertices_obj, T_obj2floor)


def buried_volume_fraction(mesh: trimesh.Trimesh, T_obj2floor: np.ndarray) -> float:
    """Fraction of the (watertight) mesh's volume below the floor plane z = 0."""
    posed = mesh.copy()
    posed.apply_transform(T_obj2floor)
    zmin, zmax = posed.bounds[:, 2]
    if zmax <= 0:
        return 1.0
    if zmin >= 0:
        return 0.0
    import trimesh  # here: the scale stage imports this module, and trimesh takes 0.5 s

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
        "burial_ratio": depth / height if height > 0 else None,
        "buried_volume_fraction": buried_volume_fraction(mesh, T_obj2floor),
        "tilt_rad": tilt,
        "tilt_deg": float(np.degrees(tilt)),
    }


def object_in_floor(T_obj2world: np.ndarray, T_floor2world: np.ndarray) -> np.ndarray:
    """``T_obj2floor`` from the object's and the floor's world poses."""
    return invert(T_floor2world) @ T_obj2world


def sized_in(
    T_obj2world: np.ndarray, T_frame2world: np.ndarray, k: float, R: np.ndarray, t: np.ndarray
) -> np.ndarray:
    """The pose in a frame (the floor's, a camera's) of the CAD moved by the similarity
    ``x -> k R x + t`` (world to world) onto the object cloud, with that frame's lengths
    divided by ``k``: a rigid pose in meters.

    Where the object's size in the scaled world is ``k`` times its CAD's, every length there
    is ``k`` times too long (the scale is off by ``k``): the CAD scaled by ``k`` fits the
    cloud, and its depth below the floor, or its distance to a camera, over ``k`` is the one
    in meters. The frame's origin and axes are unmoved by the division."""
    sim = np.eye(4)
    sim[:3, :3], sim[:3, 3] = k * np.asarray(R, dtype=float), t
    T = invert(T_frame2world) @ sim @ T_obj2world
    T[:3, :] /= k
    return T


def lowest_point(mesh: trimesh.Trimesh, T_obj2floor: np.ndarray) -> np.ndarray:
    """The posed vertex with the lowest z, in the floor frame (QA pictures mark it)."""
    pts = apply(T_obj2floor, np.asarray(mesh.vertices))
    return pts[np.argmin(pts[:, 2])]
