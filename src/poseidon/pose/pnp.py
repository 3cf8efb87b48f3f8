"""2D-3D matching and pose from it (FoundPose): cyclic nearest-neighbour patch matches between
a query crop and a template, and EPnP in RANSAC with a Levenberg-Marquardt polish."""

from __future__ import annotations

from collections.abc import Mapping

import cv2
import numpy as np

from poseidon.pose.retrieval import nearest

MIN_MATCHES = 6
"""Fewer matches than this give no pose."""


def cyclic_matches(
    q_desc: np.ndarray, q_px: np.ndarray, t_desc: np.ndarray, top_k: int
) -> tuple[np.ndarray, np.ndarray]:
    """Indices (query, template) of the ``top_k`` best cyclic buddies.

    Query patch q goes to its nearest template patch t, and t back to its nearest query
    patch q'; pairs are ranked by the image distance between q and q' (0 for mutual nearest
    neighbours). Ornek et al. 2024, after Amir et al. 2022.
    """
    q2t = nearest(q_desc, t_desc)[0][:, 0]
    t2q = nearest(t_desc, q_desc)[0][:, 0]
    cycle = np.linalg.norm(q_px - q_px[t2q[q2t]], axis=1)
    order = np.argsort(cycle, kind="stable")[: min(top_k, len(q_desc))]
    return order, q2t[order]


def solve_pnp(
    pts_3d: np.ndarray, pts_2d: np.ndarray, K: np.ndarray, conf: Mapping
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(R, t, inlier indices) from EPnP in RANSAC, polished by LM on the inliers; or None."""
    if len(pts_3d) < MIN_MATCHES:
        return None
    obj = np.ascontiguousarray(pts_3d, np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(pts_2d, np.float64).reshape(-1, 1, 2)
    try:
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            obj,
            img,
            np.asarray(K, np.float64),
            None,
            iterationsCount=int(conf["ransac_iterations"]),
            reprojectionError=float(conf["ransac_threshold_px"]),
            confidence=0.99,
            flags=cv2.SOLVEPNP_EPNP,
        )
    except cv2.error:
        return None
    if not ok or inliers is None or len(inliers) < 4:
        return None
    inliers = inliers.ravel()
    if conf["refine_lm"]:
        rvec, tvec = cv2.solvePnPRefineLM(obj[inliers], img[inliers], K, None, rvec, tvec)
    R = cv2.Rodrigues(rvec)[0]
    t = tvec.ravel()
    if t[2] <= 0:
        return None
    return R, t, inliers


def cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a * b).sum(axis=1) / np.maximum(
        np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-12
    )
