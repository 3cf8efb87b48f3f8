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
    """Closed-form scale inside RANSAC, robust to most hypotheses being wrong.

    A minimal sample is two hypotheses from different cameras: it fixes ``s`` and the centre
    both put the object at. Every hypothesis whose centre lies within ``threshold`` meters
    of that sampled centre is an inlier; the sample with most inliers (then the smallest
    residual sum) wins. Scoring against the sample's own centre, not a median over all
    hypotheses, keeps the estimate right when more than half of them are wrong (H = 5
    templates per frame, of which often only one is right). The winner is refitted in
    closed form on its inliers, re-scored around their mean centre, until the set settles.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"a and b must be (K, 3) arrays of one shape, got {a.shape}, {b.shape}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("hypotheses or camera centres hold non-finite values")
    n = len(a)
    if n < 2:
        raise ValueError(f"need hypotheses from at least 2 cameras, got {n}")
    rng = np.random.default_rng(seed)

    def around(s: float, centre: np.ndarray):
        res = np.linalg.norm(a + s * b - centre, axis=1)
        return res < threshold, res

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
        centre = 0.5 * (a[i] + a[j] + s * (b[i] + b[j]))
        inl, res = around(s, centre)
        score = (int(inl.sum()), -float(res[inl].sum()))
        if best is None or score > best[0]:
            best = (score, s, inl)
    if best is None:
        raise ValueError("no camera pair gives a positive scale")
    s, inl = best[1], best[2]
    for _ in range(10):
        if inl.sum() < 2 or np.ptp(b[inl], axis=0).max() == 0:
            break
        s_new = closed_form_scale(a[inl], b[inl])
        if s_new <= 0:
            break
        new_inl, _ = around(s_new, (a[inl] + s_new * b[inl]).mean(axis=0))
        if new_inl.sum() < inl.sum():
            break
        converged = np.array_equal(new_inl, inl)
        s, inl = s_new, new_inl
        if converged:
            break
    centre = (a[inl] + s * b[inl]).mean(axis=0)
    final, res = around(s, centre)
    if final.sum() >= inl.sum():
        inl = final
    return ScaleFit(float(s), inl, centre, res)
