"""How well a posed CAD model explains the object masks of the frames (burial.json's
``evidence``): the silhouette the final pose casts against the one the monocular poses cast.

A depth that ICP moved away from the monocular consensus is either ICP repairing a monocular
range error or ICP sliding the model along the cloud; the cloud cannot tell which, the masks
can: the part of the CAD above the floor, projected into every registered frame, should cover
the frame's mask. A pose 10 cm off at 2 m shifts the silhouette by tens of pixels.
"""

from __future__ import annotations

import cv2
import numpy as np

from poseidon.geometry.camera import project
from poseidon.geometry.transforms import apply, invert


def silhouette(
    points_world: np.ndarray, K: np.ndarray, T_cam2world: np.ndarray, shape: tuple[int, int]
) -> np.ndarray | None:
    """Boolean image (``shape`` = height, width) of the convex hull of the points' pixels, as
    the segment stage's convex-hull masks are; None where a point is at or behind the camera."""
    uv, z = project(apply(invert(T_cam2world), points_world), K)
    if len(z) < 3 or not (z > 1e-6).all():
        return None
    image = np.zeros(shape, np.uint8)
    hull = cv2.convexHull(np.round(uv).clip(-1e5, 1e5).astype(np.int32))
    cv2.fillConvexPoly(image, hull, 1)
    return image.astype(bool)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean images (0 where both are empty)."""
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b) / union) if union else 0.0


def silhouette_fit(
    surface_obj: np.ndarray,
    poses: dict[str, np.ndarray],
    T_floor2world: np.ndarray,
    frames: dict,
    masks: dict[str, np.ndarray],
    max_frames: int = 40,
) -> dict:
    """Median over the frames with a mask of the IoU between the mask and the silhouette of
    the CAD surface samples above the floor, for each named pose ``T_obj2world`` (world =
    ``frames``' world, the scaled cameras.json frames), and ``silhouette_frames``, how many
    frames were compared; at most ``max_frames``, spread over the clip. A pose with nothing
    above the floor, or no frame to compare, gets None."""
    stems = [s for s in sorted(frames) if s in masks]
    if len(stems) > max_frames:
        stems = [stems[int(k)] for k in np.linspace(0, len(stems) - 1, max_frames)]
    W2F = invert(T_floor2world)
    out: dict = {"silhouette_frames": len(stems)}
    for name, T in poses.items():
        posed = apply(np.asarray(T, dtype=float), surface_obj)
        above = posed[apply(W2F, posed)[:, 2] > 0]
        scores = []
        for stem in stems if len(above) >= 3 else []:
            f = frames[stem]
            K, T_cam2world = np.asarray(f["K"]), np.asarray(f["T_cam2world"])
            drawn = silhouette(above, K, T_cam2world, masks[stem].shape)
            if drawn is not None:
                scores.append(iou(drawn, masks[stem]))
        out[name] = float(np.median(scores)) if scores else None
    return out
