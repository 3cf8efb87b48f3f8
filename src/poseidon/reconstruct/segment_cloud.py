"""Point clouds: PLY files, projection into the cameras, and the segment_cloud stage (paper 3.7).

segment_cloud keeps a dense point as object where it lands inside at least ``min_ratio`` of
the masks of the cameras that see it (the paper's rule, 1/2), drops statistical outliers of
the object points, and gives every other point to the floor. A camera sees a point when the
point projects into its image in front of it and, with ``occlusion_tol`` set, is not hidden
behind other points of the cloud in that view (a floor point behind the object lands inside
the object's mask without being part of it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import cKDTree

from poseidon.core.io import read_json, upstream_status, write_json

default_conf = {
    "min_ratio": 0.5,
    "min_views": 1,
    "occlusion_tol": 0.03,
    "zbuffer_scale": 0.25,
    "outlier_neighbors": 20,
    "outlier_std_ratio": 2.0,
    "num_threads": 1,
}

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip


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
    fields = [("x", "f4"), ("y", "f4"), ("z", "f4")]
    if cloud.normals is not None:
        fields += [("nx", "f4"), ("ny", "f4"), ("nz", "f4")]
    if cloud.colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    data = np.empty(len(cloud), dtype=[(n, "<" + t) for n, t in fields])
    for i, axis in enumerate("xyz"):
        data[axis] = cloud.points[:, i]
        if cloud.normals is not None:
            data["n" + axis] = cloud.normals[:, i]
    if cloud.colors is not None:
        for i, c in enumerate(("red", "green", "blue")):
            data[c] = cloud.colors[:, i]
    names = {"f4": "float", "u1": "uchar"}
    header = ["ply", "format binary_little_endian 1.0"]
    header += [f"comment {c}" for c in comments]
    header += [f"element vertex {len(cloud)}"]
    header += [f"property {names[t]} {n}" for n, t in fields]
    header += ["end_header"]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        fh.write(data.tobytes())
    tmp.replace(path)
    return path


def read_ply(path: str | Path) -> PointCloud:
    """Vertices of a PLY point cloud (ascii or binary little-endian; other elements ignored
    only after the vertices)."""
    path = Path(path)
    with open(path, "rb") as fh:
        if fh.readline().strip() != b"ply":
            raise ValueError(f"{path}: not a PLY file")
        fmt, n, props, element = None, 0, [], None
        while True:
            line = fh.readline()
            if not line:
                raise ValueError(f"{path}: PLY header has no end_header")
            words = line.decode("ascii", "replace").split()
            if not words or words[0] == "comment":
                continue
            if words[0] == "end_header":
                break
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                element = words[1]
                if element == "vertex":
                    n = int(words[2])
            elif words[0] == "property" and element == "vertex":
                if words[1] == "list":
                    raise ValueError(f"{path}: list properties on vertices are not supported")
                props.append((words[2], _PLY_TYPES[words[1]]))
        if fmt == "binary_little_endian":
            dtype = np.dtype([(name, "<" + t) for name, t in props])
            data = np.frombuffer(fh.read(n * dtype.itemsize), dtype=dtype, count=n)
        elif fmt == "ascii":
            rows = np.loadtxt(fh, max_rows=n, ndmin=2)
            data = {name: rows[:, i] for i, (name, _) in enumerate(props)}
        else:
            raise ValueError(f"{path}: PLY format {fmt!r} is not supported")
    names = [p[0] for p in props]

    def stack(keys, dtype):
        if not all(k in names for k in keys):
            return None
        return np.stack([np.asarray(data[k]) for k in keys], axis=1).astype(dtype)

    return PointCloud(
        stack(("x", "y", "z"), np.float64),
        stack(("red", "green", "blue"), np.uint8),
        stack(("nx", "ny", "nz"), np.float32),
    )


@dataclass
class View:
    """One registered camera of cameras.json: intrinsics, pose, image size."""

    K: np.ndarray
    T_cam2world: np.ndarray
    width: int
    height: int

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (N, 2) and depth z (N,) of world points (N, 3)."""
        R, c = self.T_cam2world[:3, :3], self.T_cam2world[:3, 3]
        # einsum, not @: BLAS threads on a 3-wide product crawl on a busy shared CPU.
        cam = np.einsum("nj,jk->nk", np.asarray(points, dtype=float) - c, R)
        z = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = cam[:, :2] / z[:, None] * np.diag(self.K)[:2] + self.K[:2, 2]
        return uv, z

    def pixels(self, points: np.ndarray):
        """Nearest pixel (column, row), depth, and whether the point is in front and inside."""
        uv, z = self.project(points)
        with np.errstate(invalid="ignore"):
            ij = np.floor(np.nan_to_num(uv, nan=-1.0, posinf=-1.0, neginf=-1.0) + 0.5)
        ij = ij.clip(-1, max(self.width, self.height)).astype(np.int64)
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
    view: View, points: np.ndarray, tol: float | None, scale: float
) -> tuple[np.ndarray, np.ndarray]:
    """Full-size pixel of each point, and whether ``view`` sees it: in front, inside the image
    and, with ``tol``, within ``tol`` (relative depth) of the nearest point of the cloud on its
    pixel of a z-buffer ``scale`` times the image size."""
    ij, z, inside = view.pixels(points)
    if not tol:
        return ij, inside
    w, h = int(np.ceil(view.width * scale)), int(np.ceil(view.height * scale))
    small = np.minimum((ij[inside] * scale).astype(np.int64), [w - 1, h - 1])
    flat = small[:, 1] * w + small[:, 0]
    zbuf = np.full(w * h, np.inf)
    # Nearest depth per cell: the first of each cell after sorting by depth (np.minimum.at is
    # an order of magnitude slower on millions of points).
    order = np.argsort(z[inside], kind="stable")
    cells, first = np.unique(flat[order], return_index=True)
    zbuf[cells] = z[inside][order[first]]
    seen = inside.copy()
    seen[inside] = z[inside] <= zbuf[flat] * (1.0 + tol)
    return ij, seen


def mask_votes(
    points: np.ndarray,
    views: dict[str, View],
    masks: dict[str, np.ndarray],
    occlusion_tol: float | None = None,
    zbuffer_scale: float = 0.25,
) -> tuple[np.ndarray, np.ndarray]:
    """Per point: how many masked cameras see it, and in how many masks it lands."""
    n_seen = np.zeros(len(points), np.int32)
    n_in = np.zeros(len(points), np.int32)
    for stem, mask in masks.items():
        view = views.get(stem)
        if view is None:
            continue
        if mask.shape != (view.height, view.width):
            raise ValueError(
                f"mask {stem} is {mask.shape[1]}x{mask.shape[0]}, its camera is "
                f"{view.width}x{view.height}"
            )
        ij, seen = visible(view, points, occlusion_tol, zbuffer_scale)
        n_seen[seen] += 1
        n_in[seen] += mask[ij[seen, 1], ij[seen, 0]]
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


def surface_distance(points: np.ndarray, meshes) -> np.ndarray:
    """Distance of each point to the nearest surface of the (trimesh) meshes, same frame."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    for mesh in meshes:
        scene.add_triangles(
            o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
            o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)),
        )
    query = o3d.core.Tensor(np.asarray(points, np.float32).reshape(-1, 3))
    return scene.compute_distance(query).numpy().astype(float)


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
    n_seen, n_in = mask_votes(points, views, masks, conf["occlusion_tol"], conf["zbuffer_scale"])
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


def load_masks(masks_json: str | Path, masks_dir: str | Path, stems) -> dict[str, np.ndarray]:
    """Boolean masks (nonzero = object) of the frames in ``stems`` that have a detection."""
    missing = set(read_json(masks_json).get("missing", []))
    masks = {}
    for stem in sorted(stems):
        path = Path(masks_dir) / f"{stem}.png"
        if stem in missing or not path.is_file():
            continue
        mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            raise ValueError(f"{path}: cannot be decoded as an image")
        masks[stem] = mask > 0
    return masks


def main(
    conf: dict,
    dense_ply: Path,
    dense_json: Path,
    cameras_json: Path,
    masks_json: Path,
    masks_dir: Path,
    object_ply: Path,
    floor_ply: Path,
    report_json: Path,
) -> Path:
    """Split ``dense_ply`` into object and floor clouds by the masks; returns ``report_json``.

    With no mask of a registered frame (or an upstream failure) the object cloud is empty,
    every point is floor, and the report's ``status`` says why.
    """
    conf = {**default_conf, **(conf or {})}
    cloud = read_ply(dense_ply)
    views = load_views(cameras_json)
    masks = load_masks(masks_json, masks_dir, views)
    status = upstream_status(read_json(cameras_json), read_json(dense_json), read_json(masks_json))
    if status == "ok" and not masks:
        status = f"segment_cloud: {masks_json} has no mask of a registered frame"
    if status == "ok":
        obj, counts = segment_cloud(cloud.points, views, masks, conf)
    else:
        obj, counts = np.zeros(len(cloud), bool), {"n_points": len(cloud), "n_object": 0}
    write_ply(object_ply, cloud.subset(obj), ["segment_cloud: object"])
    write_ply(floor_ply, cloud.subset(~obj), ["segment_cloud: floor"])
    params = {k: conf[k] for k in default_conf if k != "num_threads"}
    report = {"stage": "segment_cloud", "status": status, **counts, "params": params}
    return write_json(report_json, report)
