"""Rigid transforms as 4x4 numpy matrices (``T_a2b`` maps frame a to frame b)."""

from __future__ import annotations

import numpy as np


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 rigid transform from a 3x3 rotation and a 3-vector translation."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=float)
    T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform, without a general matrix inverse."""
    R, t = T[:3, :3], T[:3, 3]
    return make_T(R.T, -R.T @ t)


def apply(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply ``T`` (4x4) to points of shape (N, 3)."""
    pts = np.asarray(pts, dtype=float)
    return pts @ T[:3, :3].T + T[:3, 3]


def rigid_error(T: np.ndarray) -> str | None:
    """Why ``T`` is not a rigid transform (rotation + translation), or None if it is.

    Tolerances are loose enough for matrices written to JSON with 6 or more digits.
    """
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        return f"expected a 4x4 matrix, got shape {T.shape}"
    if not np.all(np.isfinite(T)):
        return "matrix has non-finite entries"
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6):
        return f"last row must be [0, 0, 0, 1], got {T[3].tolist()}"
    R = T[:3, :3]
    ortho = np.abs(R.T @ R - np.eye(3)).max()
    if ortho > 1e-4:
        return f"rotation part is not orthonormal (max |R^T R - I| = {ortho:.2g})"
    det = np.linalg.det(R)
    if det < 0:
        return "rotation part is a reflection (determinant -1)"
    return None


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle in radians of the relative rotation between ``R_a`` and ``R_b``."""
    c = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))
