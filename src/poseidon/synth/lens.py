"""The camera of a synthetic clip: focal length, principal point and the lens's radial distortion.

ROV survey cameras are wide-angle (horizontal field of view 80-110 degrees) behind flat or dome
ports, which bend straight lines. A clip's lens follows OpenCV's (and COLMAP's ``OPENCV``)
model: normalised coordinates ``x`` are distorted to ``x (1 + k1 r^2 + k2 r^4)`` before ``K``.
Frames are rendered through a pinhole canvas wide enough to cover the distorted frame's field
of view, then warped into the distorted frame (:class:`LensWarp`).

``lens`` picks the camera: ``rov`` (the difficulty's focal range and distortion), ``wide`` (that
focal range, no distortion) or ``pinhole`` (the generator's first cameras, 0.6-1.1 x the width
and no distortion: the same scenes, byte for byte, as before lenses were drawn).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

LENSES = ("rov", "wide", "pinhole")

MIN_SLOPE = 0.4
"""Least d r_d / d r of a drawn barrel lens anywhere (a real lens maps radius monotonically)."""


@dataclass(frozen=True)
class Lens:
    """Pinhole intrinsics ``K`` (OpenCV pixels) and distortion ``(k1, k2, p1, p2)``."""

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int

    @property
    def distorts(self) -> bool:
        return bool(np.any(self.dist != 0))

    def camera(self) -> dict:
        """The lens in COLMAP's terms, OpenCV pixel convention (as dive.yaml's ``camera``)."""
        K = self.K
        params = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *self.dist]
        return {"model": "OPENCV", "params": [round(float(p), 10) for p in params]}


def draw_lens(
    rng: np.random.Generator,
    lens: str,
    K_pinhole: np.ndarray,
    width: int,
    height: int,
    focal_range: tuple[float, float],
    k1_range: tuple[float, float],
) -> Lens:
    """The clip's lens. ``K_pinhole`` is the generator's first camera (kept for ``pinhole``);
    ``rng`` is a stream of its own, so the scene's other draws do not depend on the lens."""
    if lens not in LENSES:
        raise ValueError(f"lens must be one of {', '.join(LENSES)}, got {lens!r}")
    if lens == "pinhole":
        return Lens(np.asarray(K_pinhole, float), np.zeros(4), width, height)
    f = rng.uniform(*focal_range) * width
    K = np.array(K_pinhole, float)
    K[0, 0] = K[1, 1] = f
    k1 = rng.uniform(*k1_range)
    extra = rng.uniform(0.0, 0.3 * abs(k1))
    dist = np.zeros(4)
    if lens == "rov":
        dist[:2] = k1, monotonic_k2(k1) + extra if k1 < 0 else 0.0
    return Lens(K, dist, width, height)


def monotonic_k2(k1: float) -> float:
    """The least ``k2`` for which a barrel lens (``k1 < 0``) keeps ``d r_d / d r >= MIN_SLOPE``
    at every radius: ``1 + 3 k1 r^2 + 5 k2 r^4`` is smallest at ``r^2 = -3 k1 / (10 k2)``."""
    return 9.0 * k1 * k1 / (20.0 * (1.0 - MIN_SLOPE))


class LensWarp:
    """Renders through a pinhole canvas, then warps into the distorted frame of ``lens``.

    ``K_canvas`` has the lens's focal length and a principal point that puts every ray the
    frame sees on the canvas (``size``: width, height); :meth:`warp` resamples a canvas image.
    """

    def __init__(self, lens: Lens, margin_px: int = 2):
        self.lens = lens
        w, h = lens.width, lens.height
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        xy = cv2.undistortPoints(pts, lens.K, lens.dist, criteria=criteria).reshape(-1, 2)
        f = np.array([lens.K[0, 0], lens.K[1, 1]])
        canvas = xy * f
        lo = np.floor(canvas.min(axis=0)) - margin_px
        hi = np.ceil(canvas.max(axis=0)) + margin_px
        self.size = (int(hi[0] - lo[0]) + 1, int(hi[1] - lo[1]) + 1)
        self.K_canvas = np.array([[f[0], 0.0, -lo[0]], [0.0, f[1], -lo[1]], [0.0, 0.0, 1.0]])
        maps = (canvas - lo).astype(np.float32).reshape(h, w, 2)
        self.map_x, self.map_y = maps[..., 0], maps[..., 1]

    def warp(self, image: np.ndarray, nearest: bool = False) -> np.ndarray:
        """A canvas image (H_c, W_c, ...) resampled into the distorted frame (H, W, ...)."""
        flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
        src = image.astype(np.uint8) if image.dtype == bool else image
        out = cv2.remap(src, self.map_x, self.map_y, flags, borderMode=cv2.BORDER_REPLICATE)
        return out.astype(bool) if image.dtype == bool else out
