"""Rectification of a stereo pair for the CPU backend (Fusiello's construction), cropped to what
both views see so that wide-angle views whose corner rays face away still rectify."""

from __future__ import annotations

import numpy as np

from poseidon.reconstruct.mvs.base import SparseView


class Rectified:
    """A rectified pair (Fusiello): shared rotation ``R`` (world to rectified), focal ``f``,
    per-view principal points; view b sits at +``baseline`` along the rectified x axis.

    Each rectified image holds its whole view, in the rows the other view also spans. Where
    that cannot be (a wide-angle view whose corner rays point away from the rectified image
    plane, or rectified images over ``max_growth`` times a frame) it holds what the view sees
    within ``MAX_RAY_DEG`` of the rectified axis, cropped to the span of the pair's shared
    sparse points ``xyz`` (with a margin of ``margin`` times that span): the part both views
    see. ``ok`` is False, with ``why``, where even that leaves nothing or too large an image.
    """

    MAX_RAY_DEG = 75.0

    def __init__(
        self,
        a: SparseView,
        b: SparseView,
        max_growth: float,
        xyz: np.ndarray | None = None,
        margin: float = 0.25,
    ):
        self.a, self.b = a, b
        x = b.center - a.center
        self.baseline = float(np.linalg.norm(x))
        x /= self.baseline
        y = np.cross(a.R[2] + b.R[2], x)
        self.f = float(np.mean([a.K[0, 0], a.K[1, 1], b.K[0, 0], b.K[1, 1]]))
        self.ok, self.why = True, ""
        if np.linalg.norm(y) < 1e-6:
            self.R = np.eye(3)
            self._fail("the views look along their baseline")
            return
        y /= np.linalg.norm(y)
        self.R = np.stack([x, y, np.cross(x, y)])
        whole = [self._bounds(v) for v in (a, b)]
        if all(bd is not None for bd in whole):
            self._frame(*whole)
            if self._growth() <= max_growth:
                return
        cropped = [self._bounds(v, xyz, margin) for v in (a, b)]
        if any(bd is None for bd in cropped):
            self._fail("no part of a view faces the rectified image plane")
            return
        self._frame(*cropped)
        if self._growth() > max_growth:
            self._fail(f"rectified images would be {self._growth():.1f} x a frame")

    def _frame(self, bounds_a, bounds_b) -> None:
        """Principal points and sizes of the rectified images of the two views' boxes, cut to
        the rows both boxes span: a row only one view sees has no match, and SGM's cost grows
        with the rows (a sixth of them on the bench clip's pairs)."""
        (lo_a, hi_a), (lo_b, hi_b) = bounds_a, bounds_b
        self.cy = -max(lo_a[1], lo_b[1])
        height = min(hi_a[1], hi_b[1]) + self.cy
        if height < 8:
            self._fail("the two views share no rectified rows")
            return
        self.cx = {"a": -lo_a[0], "b": -lo_b[0]}
        self.size = {
            "a": (int(np.ceil(hi_a[0] - lo_a[0])) + 1, int(np.ceil(height)) + 1),
            "b": (int(np.ceil(hi_b[0] - lo_b[0])) + 1, int(np.ceil(height)) + 1),
        }

    def _growth(self) -> float:
        return max(w * h for w, h in self.size.values()) / (self.a.width * self.a.height)

    def _fail(self, why: str) -> None:
        self.ok, self.why = False, why
        self.cx, self.cy, self.size = {"a": 0.0, "b": 0.0}, 0.0, {"a": (0, 0), "b": (0, 0)}

    def rotation(self, v: SparseView) -> np.ndarray:
        """Rotation from camera v to the rectified frame."""
        return self.R @ v.R.T

    def _bounds(self, v: SparseView, xyz: np.ndarray | None = None, margin: float = 0.0):
        """Rectified-plane box (lo, hi) of the view: of all its pixels (None if a ray points
        away), or, given the shared points ``xyz``, of its pixels within ``MAX_RAY_DEG`` of the
        rectified axis cropped to the points' span (None where nothing is left)."""
        n = 32
        border = np.concatenate(
            [
                np.column_stack([np.linspace(0, v.width - 1, n), np.full(n, edge)])
                for edge in (0.0, v.height - 1.0)
            ]
            + [
                np.column_stack([np.full(n, edge), np.linspace(0, v.height - 1, n)])
                for edge in (0.0, v.width - 1.0)
            ]
        )
        rays = np.column_stack([border, np.ones(len(border))]) @ np.linalg.inv(v.K).T
        rays = rays @ self.rotation(v).T
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        ahead = rays[:, 2] > np.cos(np.deg2rad(self.MAX_RAY_DEG))
        if (xyz is None and not ahead.all()) or ahead.sum() < 3:
            return None
        xy = self.f * rays[ahead, :2] / rays[ahead, 2:]
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        if xyz is not None and len(xyz):
            cam = (xyz - v.center) @ self.R.T
            cam = cam[cam[:, 2] > 0]
            if len(cam):
                pts = self.f * cam[:, :2] / cam[:, 2:]
                p_lo, p_hi = pts.min(axis=0), pts.max(axis=0)
                pad = margin * (p_hi - p_lo) + 16.0
                lo, hi = np.maximum(lo, p_lo - pad), np.minimum(hi, p_hi + pad)
        if np.any(hi - lo < 8):
            return None
        return lo, hi

    def homography(self, key: str) -> np.ndarray:
        """Pixel homography from view ``key`` ("a" or "b") to its rectified image."""
        v = self.a if key == "a" else self.b
        Kr = np.array([[self.f, 0, self.cx[key]], [0, self.f, self.cy], [0, 0, 1.0]])
        return Kr @ self.rotation(v) @ np.linalg.inv(v.K)

    def disparity(self, xyz: np.ndarray) -> np.ndarray:
        """Rectified disparity x_a - x_b of world points (principal point offsets included)."""
        za = (xyz - self.a.center) @ self.R.T
        zb = (xyz - self.b.center) @ self.R.T
        xa = self.f * za[:, 0] / za[:, 2] + self.cx["a"]
        xb = self.f * zb[:, 0] / zb[:, 2] + self.cx["b"]
        return xa - xb
