"""The ``geometric`` backend (offline, no weights): the object as what stands proud of the floor.

In the dense cloud (COLMAP's frame: unknown scale and orientation), the floor is the dominant
plane near where the cameras look; the object is the connected part of the cloud standing
above it nearest the centre of the cameras' view. Its points, projected into each frame, give
the mask as their convex hull. Every length is a fraction of the camera-to-scene distance, so
the backend works at any scale and orientation; "up" is the side of the plane the cameras are on.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from poseidon.core.io import read_json
from poseidon.core.ply import read_ply
from poseidon.geometry import camera
from poseidon.geometry.plane import refit
from poseidon.geometry.transforms import invert
from poseidon.segment.base import FrameMask, Segmenter, SegmentInputs
from poseidon.segment.hull import box_of, points_hull_mask


def read_cloud(path: Path) -> np.ndarray:
    """(N, 3) points of the dense cloud; ValueError where it is empty (dense failed)."""
    points = read_ply(path).points.astype(float)
    if len(points) == 0:
        raise ValueError(f"{path}: the dense cloud has no points (see the dense stage's log)")
    return points


def read_cameras(path: Path) -> dict[str, dict]:
    """cameras.json's frames as {stem: {"K", "T_world2cam", "width", "height"}}."""
    frames = {}
    for stem, cam in read_json(path)["frames"].items():
        frames[stem] = {
            "K": np.asarray(cam["K"], dtype=float),
            "T_world2cam": invert(np.asarray(cam["T_cam2world"], dtype=float)),
            "width": int(cam["width"]),
            "height": int(cam["height"]),
        }
    return frames


def project(points: np.ndarray, cam: dict) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (N, 2) and depths (N,) of world points in camera ``cam``."""
    T = cam["T_world2cam"]
    return camera.project(points @ T[:3, :3].T + T[:3, 3], cam["K"])


def view_centre(points: np.ndarray, cams: list[dict], window: float) -> tuple[np.ndarray, float]:
    """Where the cameras look, and their median distance to it (the scene's length unit).

    Per camera, the median of the points seen within ``window`` (fraction of the image
    diagonal) of the image centre; then the median over cameras. Unlike intersecting the
    optical axes, this needs no convergent views.
    """
    rows = np.ascontiguousarray(np.asarray(points, dtype=float).T)
    targets, dists = [], []
    for cam in cams:
        du, dv, z = camera.project_rows(rows, cam["T_world2cam"], cam["K"])
        du -= cam["width"] / 2.0
        dv -= cam["height"] / 2.0
        radius = window * np.hypot(cam["width"], cam["height"])
        near = (z > 0) & (du * du + dv * dv < radius * radius)
        if near.sum() < 3:
            continue
        target = np.median(points[near], axis=0)
        targets.append(target)
        dists.append(np.linalg.norm(target - invert(cam["T_world2cam"])[:3, 3]))
    if not targets:
        raise ValueError("no camera sees any point of the dense cloud near its image centre")
    return np.median(np.asarray(targets), axis=0), float(np.median(dists))


def fit_plane(
    points: np.ndarray,
    threshold: float,
    iterations: int,
    rng: np.random.Generator,
    viewpoints: np.ndarray | None = None,
) -> tuple[np.ndarray, float, np.ndarray]:
    """RANSAC floor plane (unit normal n, offset d with n.p + d = 0) and its inliers, refined
    by SVD.

    With ``viewpoints`` (camera centres) a plane scores its inliers less the points more than
    three thresholds beyond it, on the side away from the cameras: nothing lies below the
    floor, while a plane through an object that fills much of the view and the floor past it
    can gather as many inliers as the floor itself (a barrel 2 m away did).
    """
    best_n, best_d, best_score = None, 0.0, -np.inf
    for _ in range(iterations):
        a, b, c = points[rng.choice(len(points), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-12:
            continue
        n /= norm
        height = points @ n
        height -= n @ a
        score = float(np.count_nonzero(np.abs(height) < threshold))
        if viewpoints is not None:
            side = np.sign(np.median(viewpoints @ n - n @ a)) or 1.0
            score -= float(np.count_nonzero(side * height < -3.0 * threshold))
        if score > best_score:
            best_n, best_d, best_score = n, n @ a, score
    best = np.zeros(len(points), bool)
    if best_n is not None:
        height = points @ best_n
        height -= best_d
        best = np.abs(height) < threshold
    if best.sum() < 3:
        raise ValueError("no floor plane found in the dense cloud")
    return refit(points, best, threshold, rounds=2)


def components(points: np.ndarray, link: float) -> np.ndarray:
    """Connected-component label of each point, linking points closer than ``link``."""
    pairs = cKDTree(points).query_pairs(link, output_type="ndarray")
    n = len(points)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def robust_std(values: np.ndarray) -> float:
    """Standard deviation from the median absolute deviation (0 for no values)."""
    if len(values) == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(values - np.median(values))))


def extend_to_floor(
    obj: np.ndarray, n: np.ndarray, d: float, fraction: float, min_gap: float
) -> tuple[np.ndarray, bool]:
    """``obj`` with every point's foot on the floor ``n.p + d = 0`` added where the part
    floats (its 1st-percentile height above the floor exceeds ``fraction`` of its
    99th-percentile height and ``min_gap``), and whether it did; ``obj`` unchanged
    otherwise (``fraction`` <= 0 never extends)."""
    height = obj @ n + d
    low, top = np.percentile(height, [1, 99])
    if fraction <= 0 or low <= fraction * top or low <= min_gap:
        return obj, False
    return np.vstack([obj, obj - np.outer(height, n)]), True


class Geometric(Segmenter):
    """Masks from the dense cloud: the part standing above the fitted floor, projected.

    Settings are fractions of the camera-to-scene distance. ``min_height`` is how far above
    the floor a point stands proud, raised to ``noise_factor`` times the floor's own scatter
    where the cloud is noisy (murky water); proud points closer than ``link`` are one part,
    and the object is the part with most points within ``search_radius`` of the view's
    centre. Its points with fewer than ``min_density`` times the median number of
    neighbours (within ``density_radius``) are dropped: MVS sprays sparse points off the
    object's edges, and a hull would keep every one.

    A part whose lowest points (1st percentile) stand higher than ``float_fraction`` of its
    height, and more than three proud heights up, floats: no seafloor object does, so
    stereo found only its top (an upright drum's lit lid above dark, textureless sides).
    Each of its points is then joined by its foot on the floor, and the hull covers the
    column down to the floor that the object fills (:func:`extend_to_floor`).
    """

    name = "geometric"
    default_conf = {
        "plane_threshold": 0.01,
        "floor_radius": 0.6,
        "min_height": 0.015,
        "noise_factor": 3.0,
        "link": 0.02,
        "search_radius": 0.3,
        "density_radius": 0.01,
        "min_density": 0.25,
        "min_points": 30,
        "float_fraction": 0.5,
        "view_window": 0.1,
        "ransac_iterations": 300,
        "max_points": 300000,
        "seed": 0,
    }
    requires = ("cameras", "dense")

    def object_points(self, points: np.ndarray, cams: list[dict]) -> np.ndarray:
        """The points of the object (see the class docstring); ValueError if none stands out."""
        c = self.conf
        rng = np.random.default_rng(c["seed"])
        if len(points) > c["max_points"]:
            points = points[rng.choice(len(points), c["max_points"], replace=False)]
        centre, scale = view_centre(points, cams, c["view_window"])
        near = np.linalg.norm(points - centre, axis=1) < c["floor_radius"] * scale
        if near.sum() < 3:
            raise ValueError("too few dense points near the centre of the cameras' view")
        cam_centres = np.array([invert(cam["T_world2cam"])[:3, 3] for cam in cams])
        n, d, _ = fit_plane(
            points[near], c["plane_threshold"] * scale, c["ransac_iterations"], rng, cam_centres
        )
        if np.median(cam_centres @ n + d) < 0:
            n, d = -n, -d
        height = points @ n + d
        offset = points - centre
        radial = np.linalg.norm(offset - np.outer(offset @ n, n), axis=1) / scale
        ring = (radial > c["search_radius"]) & (radial < c["floor_radius"])
        noise = robust_std(height[ring])
        proud_height = max(c["min_height"] * scale, c["noise_factor"] * noise)
        proud = height > proud_height
        if proud.sum() < c["min_points"]:
            raise ValueError("nothing in the dense cloud stands above the fitted floor")
        labels = components(points[proud], c["link"] * scale)
        counts = np.bincount(labels[radial[proud] < c["search_radius"]], minlength=labels.max() + 1)
        best = int(np.argmax(counts))
        if counts[best] < c["min_points"]:
            raise ValueError("nothing standing above the floor near the centre of the view")
        obj = self.dense_part(points[proud][labels == best], scale)
        n_part = len(obj)
        obj, extended = extend_to_floor(obj, n, d, c["float_fraction"], 3.0 * proud_height)
        self.info = {
            "scene_distance": scale,
            "view_centre": centre,
            "floor_normal": n,
            "floor_offset": d,
            "floor_noise": noise / scale,
            "object_points": n_part,
            "object_height": float((obj @ n + d).max() / scale),
            "extended_to_floor": extended,
        }
        return obj

    def dense_part(self, obj: np.ndarray, scale: float) -> np.ndarray:
        """``obj`` without its sparse points (see the class docstring)."""
        c = self.conf
        if c["min_density"] <= 0:
            return obj
        tree = cKDTree(obj)
        counts = tree.query_ball_point(obj, c["density_radius"] * scale, return_length=True)
        return obj[counts >= c["min_density"] * np.median(counts)]

    def segment(self, inputs: SegmentInputs) -> dict[str, FrameMask]:
        cameras = read_cameras(inputs.cameras)
        obj = self.object_points(read_cloud(inputs.dense), list(cameras.values()))
        out = {}
        for stem in inputs.images:
            cam = cameras.get(stem)
            if cam is None:
                out[stem] = FrameMask(None, reason="no camera: structure from motion lost it")
                continue
            h, w = cam["height"], cam["width"]
            with Image.open(inputs.images[stem]) as image:
                if image.size != (w, h):
                    raise ValueError(
                        f"{inputs.images[stem]}: frame is {image.size[0]}x{image.size[1]}, "
                        f"its camera in {inputs.cameras} is {w}x{h}"
                    )
            uv, z = project(obj, cam)
            front = z > 0
            inside = front & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
            mask = points_hull_mask(uv[front], (h, w)) if inside.any() else None
            if mask is None or not mask.any():
                out[stem] = FrameMask(None, reason="the object is not in view")
                continue
            out[stem] = FrameMask(mask, box=box_of(mask), score=float(inside.mean()))
        return out
