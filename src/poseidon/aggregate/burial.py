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

from poseidon.aggregate.confidence import CONFIDENCE_CONF, score
from poseidon.aggregate.evidence import burial_evidence
from poseidon.aggregate.refine_pose import read_points
from poseidon.core.io import read_json, upstream_status, write_json
from poseidon.evaluate.bop import burial_depth, oriented_height
from poseidon.geometry.transforms import apply, invert, make_T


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
        "burial_ratio": depth / height if height > 0 else None,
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


BURIAL_CONF = {
    "plane_threshold_m": 0.05,
    "plane_iterations": 2000,
    "floor_radius_m": 2.5,
    "min_floor_points": 50,
    "min_frames": 3,
    "support_tol_m": 0.02,
    "bootstrap": 200,
    "interval_z": 1.645,
    "confidence": CONFIDENCE_CONF,
    "seed": 0,
}


def depth_sigma(bootstrap_std: float, predicted_error: float) -> float:
    """Standard deviation of a burial depth (m): the frame-bootstrap spread of its inlier
    hypotheses and the calibrated predicted error, read as the mean |error| of a normal
    (sigma = mean |error| * sqrt(pi / 2)); the bootstrap alone misses the systematic errors
    (scale, plane, a wrong ICP basin) that every hypothesis shares."""
    return float(np.hypot(bootstrap_std, predicted_error * np.sqrt(np.pi / 2)))


def depth_interval(depth: float, sigma: float, z: float) -> list[float]:
    """``depth -+ z sigma``, the lower end no less than 0 (no object is buried less)."""
    return [max(0.0, depth - z * sigma), depth + z * sigma]


def run_burial(
    pose_json, scaled_dir, cameras_json, scale_json, cad, out_json, conf: dict | None = None
) -> dict:
    """The burial stage: plane of the floor around the object, burial measures, status."""
    conf = {**BURIAL_CONF, **(conf or {})}
    pose, sc, cams = read_json(pose_json), read_json(scale_json), read_json(cameras_json)
    scaled = read_json(f"{scaled_dir}/cameras.json")
    result = {"units": "m", "stage": "burial", "cad_model": cad.name}
    n_reg = len(cams.get("frames", {}))
    n_all = n_reg + len(cams.get("failed", []))
    result["frames_registered"] = n_reg
    status = upstream_status(cams, sc, pose)
    if status == "ok" and n_reg < conf["min_frames"]:
        status = f"burial: too few registered frames ({n_reg})"
    plane = None
    if status == "ok":
        T_obj2world = np.asarray(pose["T_obj2world"], dtype=float)
        centre = T_obj2world[:3, 3]
        floor = read_points(f"{scaled_dir}/cloud_floor.ply")
        near = floor[np.linalg.norm(floor - centre, axis=1) < conf["floor_radius_m"]]
        if len(near) < conf["min_floor_points"]:
            status = f"burial: no floor ({len(near)} floor points within "
            status += f"{conf['floor_radius_m']} m of the object)"
        else:
            plane = fit_plane(
                near, conf["plane_threshold_m"], conf["plane_iterations"], conf["seed"]
            )
            centres = np.array(
                [np.asarray(c["T_cam2world"])[:3, 3] for c in scaled["frames"].values()]
            )
            plane = orient_towards(plane, centres)
    if plane is not None:
        T_floor2world = floor_frame(plane, centre)
        T_obj2floor = object_in_floor(T_obj2world, T_floor2world)
        mesh = cad.load_mesh()
        measures = burial_measures(mesh, T_obj2floor)
        result.update(measures)
        plane_fraction = float(plane.inliers.mean())
        surface, _ = trimesh.sample.sample_surface(mesh, 3000, seed=conf["seed"])
        evidence = burial_evidence(
            np.asarray(mesh.vertices),
            surface,
            pose,
            sc,
            T_floor2world,
            near[plane.inliers],
            read_points(f"{scaled_dir}/cloud_object.ply"),
            centres,
            measures["burial_depth_m"],
            measures["oriented_height_m"],
            conf,
        )
        evidence.update(
            frames_registered_fraction=n_reg / max(n_all, 1),
            plane_rmse_m=plane.rmse,
            plane_inlier_fraction=plane_fraction,
        )
        trust = score(evidence, conf["confidence"])
        sigma = depth_sigma(evidence["depth_bootstrap_std_m"], trust["predicted_error_m"])
        result.update(
            {
                "T_floor2world": T_floor2world,
                "T_obj2floor": T_obj2floor,
                "plane": {
                    "normal": plane.normal,
                    "d": plane.d,
                    "rmse_m": plane.rmse,
                    "inlier_fraction": plane_fraction,
                    "n_points": int(len(plane.inliers)),
                },
                "frames": {
                    stem: {"T_floor2cam": invert(np.asarray(c["T_cam2world"])) @ T_floor2world}
                    for stem, c in scaled["frames"].items()
                },
                "burial_depth_sigma_m": sigma,
                "burial_depth_interval_m": depth_interval(
                    measures["burial_depth_m"], sigma, conf["interval_z"]
                ),
                "evidence": evidence,
                **trust,
            }
        )
    else:
        result.update(confidence=None, low_confidence=True)
    result["status"] = status
    write_json(out_json, result)
    return result
