"""Drawing helpers of the QA pictures: wireframes, projected floor grids, tinted masks, crops
around the object, the side view of the cut model."""

from __future__ import annotations

import cv2
import numpy as np
import trimesh

from poseidon.geometry import camera
from poseidon.geometry.transforms import apply, invert, make_T

OBJECT, PLANE, LABEL = (255, 140, 0), (60, 140, 255), (255, 255, 255)
INLIER, OUTLIER, BURIED, ABOVE = (60, 220, 90), (235, 60, 60), (255, 130, 20), (70, 130, 255)
"""RGB colours: CAD model, seafloor, mask, scale inliers and outliers, mesh parts."""


def _rgb(c) -> tuple:
    return tuple(v / 255 for v in c)


class Wireframe:
    """The edges of a mesh worth drawing: its sharp edges and, per view, its silhouette."""

    def __init__(self, mesh: trimesh.Trimesh, sharp_deg: float = 35.0):
        self.vertices = np.asarray(mesh.vertices, dtype=float)
        self.edges = np.asarray(mesh.face_adjacency_edges)
        self.pairs = np.asarray(mesh.face_adjacency)
        self.sharp = np.asarray(mesh.face_adjacency_angles) > np.radians(sharp_deg)
        self.normals = np.asarray(mesh.face_normals, dtype=float)
        self.centres = np.asarray(mesh.triangles_center, dtype=float)

    def segments(self, T_obj2cam, K, depth=None, T_floor2cam=None) -> tuple[np.ndarray, ...]:
        """(E, 2, 2) pixel segments seen from ``T_obj2cam``, and whether each lies below the
        floor of ``T_floor2cam``; ``depth`` (rendered z, 0 where empty) hides the edges behind
        other surfaces."""
        T = np.asarray(T_obj2cam, dtype=float)
        facing = np.einsum("ij,ij->i", self.normals @ T[:3, :3].T, apply(T, self.centres)) < 0
        a, b = facing[self.pairs[:, 0]], facing[self.pairs[:, 1]]
        keep = (a | b) & (self.sharp | (a != b))
        ends = apply(T, self.vertices[self.edges[keep]].reshape(-1, 3)).reshape(-1, 2, 3)
        ends = ends[(ends[..., 2] > 0.05).all(axis=1)]
        px = project(ends.reshape(-1, 3), K).reshape(-1, 2, 2)
        if depth is not None and len(px):
            seen = visible(px.mean(axis=1), ends[..., 2].mean(axis=1), depth, tolerance=0.02)
            px, ends = px[seen], ends[seen]
        below = np.zeros(len(px), bool)
        if T_floor2cam is not None and len(px):
            below = apply(invert(np.asarray(T_floor2cam)), ends.mean(axis=1))[:, 2] < 0
        return px, below


def project(points_cam: np.ndarray, K) -> np.ndarray:
    """Pixels (N, 2) of camera-frame points (N, 3), OpenCV pinhole."""
    return camera.project(points_cam, K)[0]


def visible(px: np.ndarray, z: np.ndarray, depth: np.ndarray, tolerance: float) -> np.ndarray:
    """Points at pixels ``px`` and depths ``z`` not behind the rendered ``depth`` map."""
    h, w = depth.shape
    u = np.clip(np.round(px[:, 0]).astype(int), 0, w - 1)
    v = np.clip(np.round(px[:, 1]).astype(int), 0, h - 1)
    d = depth[v, u]
    return (d == 0) | (z <= d * (1 + tolerance) + 0.01)


def floor_grid(T_floor2cam, K, centre, half: float, step: float, depth=None) -> list[np.ndarray]:
    """Polylines (pixels) of a grid on the floor plane z = 0 around ``centre`` (floor frame),
    cut where the object (``depth``) hides them or they pass behind the camera."""
    T = np.asarray(T_floor2cam, dtype=float)
    ticks = np.arange(-half, half + 1e-9, step)
    t = np.linspace(-half, half, 60)
    lines = []
    for k in ticks:
        for pts in (
            np.column_stack([t, np.full_like(t, k)]),
            np.column_stack([np.full_like(t, k), t]),
        ):
            cam = apply(T, np.column_stack([pts + centre[:2], np.zeros(len(t))]))
            ok = cam[:, 2] > 0.1
            px = np.full((len(t), 2), np.nan)
            px[ok] = project(cam[ok], K)
            if depth is not None:
                ok[ok] &= visible(px[ok], cam[ok, 2], depth, tolerance=0.0)
            for run in np.split(np.arange(len(t)), np.flatnonzero(np.diff(ok.astype(int))) + 1):
                if ok[run[0]] and len(run) > 1:
                    lines.append(px[run])
    return lines


def draw_lines(img: np.ndarray, segments, colour, thickness: int = 1) -> None:
    """Draw pixel polylines or (E, 2, 2) segments on ``img`` in place."""
    pts = [np.round(s).astype(np.int32).reshape(-1, 1, 2) for s in segments]
    cv2.polylines(img, pts, False, colour, thickness, cv2.LINE_AA)


def tint(img: np.ndarray, mask: np.ndarray, colour, alpha: float = 0.45) -> None:
    """Blend ``colour`` over ``img`` where ``mask``, and outline the mask, in place."""
    m = mask.astype(bool)
    img[m] = ((1 - alpha) * img[m] + alpha * np.asarray(colour)).astype(np.uint8)
    contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(img, contours, -1, colour, 1, cv2.LINE_AA)


def pick_frames(stems, n: int) -> list[str]:
    """``n`` stems spread evenly over the clip."""
    stems = sorted(stems)
    if len(stems) <= n:
        return stems
    return [stems[i] for i in np.linspace(0, len(stems) - 1, n).round().astype(int)]


def view_transform(box, width: int) -> np.ndarray:
    """3x3 map from frame pixels to those of the crop ``box`` [x0, y0, x1, y1] resized to
    ``width`` (pixel centres at integers); intrinsics of the tile are ``A @ K``."""
    f = width / (box[2] - box[0])
    return np.array([[f, 0, f * (0.5 - box[0]) - 0.5], [0, f, f * (0.5 - box[1]) - 0.5], [0, 0, 1]])


def crop_around(box, image_size, zoom: float = 2.2, min_fraction: float = 0.35) -> list[int]:
    """A crop of the frame's aspect around ``box`` (the object), ``zoom`` times its size and
    at least ``min_fraction`` of the frame, kept inside the frame."""
    w, h = image_size
    x0, y0, x1, y1 = box
    cw = max(zoom * (x1 - x0), zoom * (y1 - y0) * w / h, min_fraction * w)
    cw = min(cw, w)
    ch = cw * h / w
    cx = np.clip((x0 + x1) / 2, cw / 2, w - cw / 2)
    cy = np.clip((y0 + y1) / 2, ch / 2, h - ch / 2)
    return [round(cx - cw / 2), round(cy - ch / 2), round(cx + cw / 2), round(cy + ch / 2)]


def split_at_floor(mesh: trimesh.Trimesh, T_obj2floor) -> tuple[trimesh.Trimesh | None, ...]:
    """The posed mesh (floor frame) cut by z = 0: (above, buried), caps closed, coloured."""
    posed = mesh.copy()
    posed.apply_transform(np.asarray(T_obj2floor, dtype=float))
    parts = []
    for normal, colour in (([0, 0, 1.0], ABOVE), ([0, 0, -1.0], BURIED)):
        try:
            part = trimesh.intersections.slice_mesh_plane(posed, normal, [0, 0, 0], cap=True)
        except ValueError:
            part = None
        if part is not None and len(part.faces):
            part.visual.face_colors = [*colour, 255]
            parts.append(part)
        else:
            parts.append(None)
    return tuple(parts)


def side_view(T_obj2floor, size: float, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(K, T_floor2cam) of a level camera looking across the object's long axis."""
    axis = np.asarray(T_obj2floor)[:2, 2]
    d = np.array([-axis[1], axis[0], 0.0]) if np.linalg.norm(axis) > 0.2 else np.array([0, 1.0, 0])
    d /= np.linalg.norm(d)
    centre = np.asarray(T_obj2floor, dtype=float)[:3, 3]
    distance = 6.0
    f = 0.75 * min(width, height) * distance / size
    eye = centre - distance * d
    y = np.array([0, 0, -1.0])
    R = np.column_stack([np.cross(y, d), y, d])
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]])
    return K, invert(make_T(R, eye))


def tile(image: np.ndarray, box, width: int) -> tuple[np.ndarray, np.ndarray]:
    """The crop ``box`` of ``image`` resized to ``width``, and its :func:`view_transform`."""
    x0, y0, x1, y1 = box
    height = round(width * (y1 - y0) / (x1 - x0))
    out = cv2.resize(image[y0:y1, x0:x1], (width, height), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(out), view_transform(box, width)
