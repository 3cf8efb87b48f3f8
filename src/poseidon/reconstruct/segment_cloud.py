"""The segment_cloud stage (paper 3.7): object and floor points of the dense cloud, by the masks.

segment_cloud keeps a dense point as object where it lands inside at least ``min_ratio`` of
the masks of the cameras that see it (the paper's rule, 1/2), drops statistical outliers of
the object points, and gives every other point to the floor. A camera sees a point when the
point projects into its image in front of it and, with ``occlusion_tol`` set, is not hidden
behind other points of the cloud in that view (a floor point behind the object lands inside
the object's mask without being part of it).
"""

from __future__ import annotations

import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from poseidon.core.config import merge_conf
from poseidon.core.io import read_image, read_json, upstream_status, write_json
from poseidon.core.ply import read_ply, write_ply
from poseidon.geometry.camera import project_rows
from poseidon.geometry.transforms import invert

default_conf = {
    "min_ratio": 0.5,
    "min_views": 1,
    "occlusion_tol": 0.03,
    "zbuffer_scale": 0.25,
    "outlier_neighbors": 20,
    "outlier_std_ratio": 2.0,
    "num_threads": 1,
}


@dataclass
class View:
    """One registered camera of cameras.json: intrinsics, pose, image size."""

    K: np.ndarray
    T_cam2world: np.ndarray
    width: int
    height: int

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (N, 2) and depth z (N,) of world points (N, 3)."""
        u, v, z = self._rows(np.ascontiguousarray(np.asarray(points, dtype=float).T))
        return np.column_stack([u, v]), z

    def _rows(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel columns u, rows v and depths z of world points given as rows (3, N)."""
        return project_rows(rows, invert(self.T_cam2world), self.K)

    def pixels(self, rows: np.ndarray):
        """Nearest pixel (column, row), depth, and whether the point is in front and inside,
        of world points given as rows (3, N), as :func:`mask_votes` keeps them."""
        u, v, z = self._rows(rows)
        top = max(self.width, self.height)
        ij = np.empty((len(z), 2), np.int64)
        for k, a in enumerate((u, v)):
            with np.errstate(invalid="ignore"):
                a = np.floor(np.nan_to_num(a, nan=-1.0, posinf=-1.0, neginf=-1.0) + 0.5)
            ij[:, k] = a.clip(-1, top)
        inside = (z > 0) & (ij[:, 0] >= 0) & (ij[:, 0] < self.width)
        inside &= (ij[:, 1] >= 0) & (ij[:, 1] < self.height)
        return ij, z, inside


def load_views(cameras_json: str | Path) -> dict[str, View]:
    """Registered cameras of a cameras.json, by frame stem."""
    frames = read_json(cameras_json)["frames"]
    return {
        stem: View(np.array(f["K"]), np.array(f["T_cam2world"]), int(f["width"]), int(f["height"]))
        for stem, f in frames.items()
    }


def visible(
    view: View, rows: np.ndarray, tol: float | None, scale: float
) -> tuple[np.ndarray, np.ndarray]:
    """Full-size pixel of each point (rows (3, N)), and whether ``view`` sees it: in front,
    inside the image and, with ``tol``, within ``tol`` (relative depth) of the nearest point
    of the cloud on its pixel of a z-buffer ``scale`` times the image size."""
    ij, z, inside = view.pixels(rows)
    if not tol:
        return ij, inside
    w, h = int(np.ceil(view.width * scale)), int(np.ceil(view.height * scale))
    small = np.minimum((ij[inside] * scale).astype(np.int64), [w - 1, h - 1])
    flat = small[:, 1] * w + small[:, 0]
    zbuf = np.full(w * h, np.inf)
    # Nearest depth per cell (unbuffered; numpy 2's ufunc.at is 100x faster than sorting the
    # depths on 2 million points).
    np.minimum.at(zbuf, flat, z[inside])
    seen = inside.copy()
    seen[inside] = z[inside] <= zbuf[flat] * (1.0 + tol)
    return ij, seen


def mask_votes(
    points: np.ndarray,
    views: dict[str, View],
    masks: dict[str, np.ndarray],
    occlusion_tol: float | None = None,
    zbuffer_scale: float = 0.25,
    workers: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Per point: how many masked cameras see it, and in how many masks it lands. The views
    are tested on ``workers`` threads (numpy releases the GIL on these arrays); the counts are
    sums, so the order the views finish in changes nothing."""
    n_seen = np.zeros(len(points), np.int32)
    n_in = np.zeros(len(points), np.int32)
    stems = [stem for stem in masks if stem in views]
    for stem in stems:
        mask, view = masks[stem], views[stem]
        if mask.shape != (view.height, view.width):
            raise ValueError(
                f"mask {stem} is {mask.shape[1]}x{mask.shape[0]}, its camera is "
                f"{view.width}x{view.height}"
            )

    rows = np.ascontiguousarray(np.asarray(points, dtype=float).T)

    def votes(stem: str) -> tuple[np.ndarray, np.ndarray]:
        ij, seen = visible(views[stem], rows, occlusion_tol, zbuffer_scale)
        return seen, masks[stem][ij[seen, 1], ij[seen, 0]]

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        for seen, hit in pool.map(votes, stems):
            n_seen[seen] += 1
            n_in[seen] += hit
    return n_seen, n_in


def depth_points(
    depth: np.ndarray, K: np.ndarray, T_cam2world: np.ndarray, keep: np.ndarray | None = None
) -> np.ndarray:
    """World points of the pixels of a z-depth map (0 = empty), optionally only where ``keep``."""
    sel = depth > 0 if keep is None else (depth > 0) & keep
    v, u = np.nonzero(sel)
    z = depth[v, u].astype(float)
    cam = np.column_stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z])
    return np.einsum("nj,kj->nk", cam, T_cam2world[:3, :3]) + T_cam2world[:3, 3]


def statistical_outliers(
    points: np.ndarray, neighbors: int = 20, std_ratio: float = 2.0, workers: int = 1
) -> np.ndarray:
    """Points whose mean distance to their ``neighbors`` nearest points is more than
    ``std_ratio`` standard deviations above the cloud's mean of that distance (as PCL/Open3D)."""
    if len(points) <= neighbors:
        return np.zeros(len(points), bool)
    dist, _ = cKDTree(points).query(points, k=neighbors + 1, workers=workers)
    mean = dist[:, 1:].mean(axis=1)
    return mean > mean.mean() + std_ratio * mean.std()


def segment_cloud(
    points: np.ndarray, views: dict[str, View], masks: dict[str, np.ndarray], conf: dict
) -> tuple[np.ndarray, dict]:
    """Boolean object membership of each point, and counts (see module docstring)."""
    conf = {**default_conf, **(conf or {})}
    n_seen, n_in = mask_votes(
        points, views, masks, conf["occlusion_tol"], conf["zbuffer_scale"], conf["num_threads"]
    )
    seen = n_seen >= conf["min_views"]
    obj = seen & (n_in >= conf["min_ratio"] * np.maximum(n_seen, 1))
    outliers = np.zeros(len(points), bool)
    if conf["outlier_std_ratio"] is not None and obj.any():
        outliers[obj] = statistical_outliers(
            points[obj], conf["outlier_neighbors"], conf["outlier_std_ratio"], conf["num_threads"]
        )
    obj &= ~outliers
    counts = {
        "n_points": int(len(points)),
        "n_object": int(obj.sum()),
        "n_floor": int((~obj).sum()),
        "n_unseen": int((~seen).sum()),
        "n_object_outliers": int(outliers.sum()),
        "n_masks": int(sum(stem in views for stem in masks)),
    }
    return obj, counts


def load_masks(
    masks_json: str | Path, masks_dir: str | Path, stems, workers: int = 1
) -> dict[str, np.ndarray]:
    """Boolean masks (nonzero = object) of the frames in ``stems`` that have a detection,
    decoded on ``workers`` threads."""
    missing = set(read_json(masks_json).get("missing", []))
    paths = {stem: Path(masks_dir) / f"{stem}.png" for stem in sorted(stems)}
    paths = {s: p for s, p in paths.items() if s not in missing and p.is_file()}
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        masks = pool.map(lambda p: read_image(p, "grey") > 0, paths.values())
        return dict(zip(paths, masks, strict=True))


def run(
    *,
    cloud: Path,
    dense: Path,
    cameras: Path,
    masks: Path,
    masks_dir: Path,
    object: Path,
    floor: Path,
    report: Path,
    conf: dict | None = None,
    threads: int | None = None,
) -> Path:
    """The segment_cloud stage: split the dense ``cloud`` (with its ``dense`` report) into the
    ``object`` and ``floor`` clouds by the masks (``masks``: masks.json, next to ``masks_dir``)
    of the ``cameras``; writes ``report`` (cloud_segmentation.json) and returns it.

    With no mask of a registered frame (or an upstream failure) the object cloud is empty,
    every point is floor, and the report's ``status`` says why.
    """
    conf = merge_conf(default_conf, conf, "segment_cloud")
    if threads:
        conf["num_threads"] = threads
    masks_json = masks
    cloud = read_ply(cloud)
    views = load_views(cameras)
    masks = load_masks(masks_json, masks_dir, views, conf["num_threads"])
    status = upstream_status(read_json(cameras), read_json(dense), read_json(masks_json))
    if status == "ok" and not masks:
        status = f"segment_cloud: {masks_json} has no mask of a registered frame"
    if status == "ok":
        obj, counts = segment_cloud(cloud.points, views, masks, conf)
    else:
        obj, counts = np.zeros(len(cloud), bool), {"n_points": len(cloud), "n_object": 0}
    write_ply(object, cloud.subset(obj), ["segment_cloud: object"])
    write_ply(floor, cloud.subset(~obj), ["segment_cloud: floor"])
    params = {k: conf[k] for k in default_conf if k != "num_threads"}
    result = {"stage": "segment_cloud", "status": status, **counts, "params": params}
    print(result, file=sys.stderr)
    return write_json(report, result)
