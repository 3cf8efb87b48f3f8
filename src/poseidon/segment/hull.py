"""Convex hulls of masks and of projected points (paper 3.6).

SAM leaves holes in its masks and misses parts of the object's edges; the objects are mostly
convex, and later stages need the whole object, so every mask is replaced by its convex hull.
A hull is rasterised exactly: a pixel is in when its centre is inside the polygon or on its
edge, so the hull of a hull is itself.
"""

from __future__ import annotations

import cv2
import numpy as np

_EPS = 1e-7


def fill_convex(polygon: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Bool (H, W) mask of the pixel centres inside or on a convex (M, 2) polygon (x, y).

    The polygon may reach outside the image; what is outside is left out. One vertex or two
    give the pixels on that point or segment.
    """
    h, w = shape
    out = np.zeros((h, w), bool)
    poly = np.asarray(polygon, dtype=float).reshape(-1, 2)
    if len(poly) == 0 or not np.all(np.isfinite(poly)):
        return out
    y0 = max(0, int(np.ceil(poly[:, 1].min() - _EPS)))
    y1 = min(h - 1, int(np.floor(poly[:, 1].max() + _EPS)))
    if y1 < y0:
        return out
    ys = np.arange(y0, y1 + 1, dtype=float)
    lo = np.full(len(ys), np.inf)
    hi = np.full(len(ys), -np.inf)
    for (ax, ay), (bx, by) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        rows = (ys >= min(ay, by) - _EPS) & (ys <= max(ay, by) + _EPS)
        if not rows.any():
            continue
        if abs(by - ay) < _EPS:
            x_lo, x_hi = min(ax, bx), max(ax, bx)
        else:
            x_lo = x_hi = ax + (ys[rows] - ay) / (by - ay) * (bx - ax)
        lo[rows] = np.minimum(lo[rows], x_lo)
        hi[rows] = np.maximum(hi[rows], x_hi)
    first = np.clip(np.ceil(lo - _EPS), 0, w)
    last = np.clip(np.floor(hi + _EPS), -1, w - 1)
    cols = np.arange(w)
    out[y0 : y1 + 1] = (cols >= first[:, None]) & (cols <= last[:, None])
    return out


def convex_hull(mask: np.ndarray) -> np.ndarray:
    """Bool (H, W) mask filled to the convex hull of its nonzero pixels (empty stays empty)."""
    mask = np.asarray(mask) != 0
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return mask.copy()
    hull = cv2.convexHull(np.column_stack([xs, ys]).astype(np.int32))
    return fill_convex(hull.reshape(-1, 2), mask.shape)


def points_hull_mask(points_xy: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Bool mask of ``shape`` (H, W) covering the convex hull of (N, 2) pixel coordinates.

    Points may lie outside the image: an object partly out of view gets the part in view.
    """
    pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) == 0:
        return np.zeros(shape, bool)
    hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2)
    return fill_convex(hull, shape)


def box_of(mask: np.ndarray) -> list[float] | None:
    """``[x0, y0, x1, y1]`` around the mask's pixels, None if empty.

    Pixel edges, as detectors give boxes: a mask of the single pixel (0, 0) has box [0, 0, 1, 1].
    """
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return None
    return [float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1)]
