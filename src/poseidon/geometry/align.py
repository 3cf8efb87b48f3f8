"""Similarity alignment of corresponding point sets (Umeyama 1991).

Used to bring an unscaled reconstruction onto ground truth (evaluation) or onto a reference
frame: ``x_dst ~ s R x_src + t``.
"""

from __future__ import annotations

import numpy as np


def umeyama(
    src: np.ndarray, dst: np.ndarray, with_scale: bool = True
) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares ``(s, R, t)`` with ``dst ~ s R src + t`` for (N, 3) correspondences.

    S. Umeyama, "Least-squares estimation of transformation parameters between two point
    patterns", IEEE TPAMI 13(4), 1991. ``with_scale=False`` gives the rigid fit (s = 1).
    """
    src = np.asarray(src, dtype=float)
    dst = np.asarray(dst, dtype=float)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise ValueError(
            f"expected two (N, 3) arrays of the same shape, got {src.shape}, {dst.shape}"
        )
    if len(src) < 3:
        raise ValueError(f"need at least 3 correspondences, got {len(src)}")
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - mu_s, dst - mu_d
    var_s = float((xs**2).sum() / len(src))
    if var_s <= 0:
        raise ValueError("source points all coincide")
    U, D, Vt = np.linalg.svd(xd.T @ xs / len(src))
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    s = float(np.trace(np.diag(D) @ S) / var_s) if with_scale else 1.0
    t = mu_d - s * R @ mu_s
    return s, R, t


def sim3_matrix(s: float, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 matrix of the similarity ``x -> s R x + t``."""
    T = np.eye(4)
    T[:3, :3] = s * np.asarray(R, dtype=float)
    T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def apply_sim3(s: float, R: np.ndarray, t: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``s R x + t`` for (N, 3) points."""
    return s * np.asarray(pts, dtype=float) @ np.asarray(R).T + np.asarray(t).reshape(3)


def alignment_rms(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> float:
    """RMS distance between ``dst`` and ``src`` after the best similarity (or rigid) fit."""
    s, R, t = umeyama(src, dst, with_scale)
    return float(np.sqrt(np.mean(np.sum((apply_sim3(s, R, t, src) - dst) ** 2, axis=1))))


def align_cameras(
    T_cam2src: np.ndarray, T_cam2dst: np.ndarray
) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity from frame src to frame dst of the same cameras, (N, 4, 4) poses in each.

    Camera centres alone leave the rotation about a short arc of cameras poorly fixed, so each
    camera also contributes points one scene length along its optical and down axes (the
    length in src taken from the scale of a first, centres-only fit).
    """
    A, B = np.asarray(T_cam2src, float), np.asarray(T_cam2dst, float)
    c_a, c_b = A[:, :3, 3], B[:, :3, 3]
    s0, _, _ = umeyama(c_a, c_b)
    length = float(np.linalg.norm(c_b - c_b.mean(axis=0), axis=1).mean()) or 1.0
    src = [c_a] + [c_a + length / s0 * A[:, :3, k] for k in (1, 2)]
    dst = [c_b] + [c_b + length * B[:, :3, k] for k in (1, 2)]
    return umeyama(np.concatenate(src), np.concatenate(dst))
