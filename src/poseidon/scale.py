"""Metric scale of the reconstruction from monocular object poses (paper 3.9.1, Eq. 3).

Each hypothesis j of camera i puts the object centre at ``a_ij + s * b_i`` in the scaled
world, with ``a_ij = R_cam2world_i @ t_obj2cam_ij`` (meters, from the CAD's known size) and
``b_i`` the unscaled camera centre. The right ``s`` makes the centres agree; minimising their
variance has the closed form of the paper's Eq. 3, fitted inside RANSAC so that wrong
hypotheses do not pull it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def closed_form_scale(a: np.ndarray, b: np.ndarray) -> float:
    """The ``s`` minimising ``tr Var(a_k + s b_k)`` over pairs k (a, b: (K, 3) arrays).

    Equal to the paper's Eq. 3 when every camera has the same number H of hypotheses:
    ``s = -sum (b_k - mean b)^T (a_k - mean a) / sum ||b_k - mean b||^2``.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    db = b - b.mean(axis=0)
    den = float(np.sum(db * db))
    if den <= 0:
        raise ValueError("the cameras do not move: the scale is not observable")
    return -float(np.sum(db * (a - a.mean(axis=0)))) / den


@dataclass
class ScaleFit:
    s: float
    inliers: np.ndarray
    centre: np.ndarray
    residuals: np.ndarray


def ransac_scale(
    a: np.ndarray,
    b: np.ndarray,
    threshold: float = 0.15,
    iterations: int = 2000,
    seed: int = 0,
) -> ScaleFit:
    """Closed-form scale inside RANSAC: inliers put the object centre within ``threshold``
    meters of the inliers' mean centre. Minimal samples are pairs from different cameras."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n = len(a)
    if n < 2:
        raise ValueError(f"need hypotheses from at least 2 cameras, got {n}")
    rng = np.random.default_rng(seed)

    def consensus(s: float):
        centres = a + s * b
        centre = np.median(centres, axis=0)
        res = np.linalg.norm(centres - centre, axis=1)
        inl = res < threshold
        if inl.any():
            centre = centres[inl].mean(axis=0)
            res = np.linalg.norm(centres - centre, axis=1)
            inl = res < threshold
        return inl, res

    best = None
    for _ in range(iterations):
        i, j = rng.choice(n, size=2, replace=False)
        db = b[i] - b[j]
        den = float(db @ db)
        if den < 1e-12:
            continue
        s = -float(db @ (a[i] - a[j])) / den
        if s <= 0:
            continue
        inl, res = consensus(s)
        score = (int(inl.sum()), -float(res[inl].sum()))
        if best is None or score > best[0]:
            best = (score, s, inl)
    if best is None:
        raise ValueError("no camera pair gives a positive scale")
    s, inl = best[1], best[2]
    for _ in range(5):
        if inl.sum() < 2 or np.ptp(b[inl], axis=0).max() == 0:
            break
        s_new = closed_form_scale(a[inl], b[inl])
        if s_new <= 0:
            break
        new_inl, _ = consensus(s_new)
        if new_inl.sum() < inl.sum():
            break
        converged = np.array_equal(new_inl, inl)
        s, inl = s_new, new_inl
        if converged:
            break
    inl, res = consensus(s)
    centre = (a + s * b)[inl].mean(axis=0)
    return ScaleFit(float(s), inl, centre, res)
