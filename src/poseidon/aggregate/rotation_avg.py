"""Symmetry-aware rotation averaging (paper 3.9.2): Markley et al. 2007 inside RANSAC.

Rotations are first moved to their symmetry-equivalent closest to a reference, so that a
barrel seen as rotated 90 degrees about its axis counts as the same pose; the average is
the eigenvector of the largest eigenvalue of ``sum q q^T`` (Markley, Cheng, Crassidis and
Oshman 2007, "Averaging quaternions").
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from poseidon.geometry.symmetry import closest_symmetries


def markley_mean(rotations: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Average of 3x3 rotations (N, 3, 3): the rotation whose quaternion is the principal
    eigenvector of ``sum w q q^T``, independent of each quaternion's sign (Markley et al.,
    "Averaging Quaternions", J. Guidance, Control, and Dynamics 30(4), 2007), which is what
    scipy's ``Rotation.mean`` computes."""
    return Rotation.from_matrix(np.asarray(rotations, dtype=float)).mean(weights).as_matrix()


def angles_to(R_ref: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Angle (rad) between ``R_ref`` and each rotation (N, 3, 3), as
    :func:`~poseidon.geometry.transforms.rotation_angle`."""
    c = (np.einsum("ij,nij->n", np.asarray(R_ref, dtype=float), rotations) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


def symmetries_to(rotations: np.ndarray, R_ref: np.ndarray, symmetries: Mapping) -> np.ndarray:
    """For each rotation, the symmetry (4x4, object frame) that brings it closest to ``R_ref``."""
    return closest_symmetries(rotations, R_ref, symmetries)


def align_poses(poses: np.ndarray, R_ref: np.ndarray, symmetries: Mapping) -> np.ndarray:
    """Each pose (N, 4, 4) replaced by its equivalent ``T @ S`` whose rotation is closest to
    ``R_ref``; the translation moves with it (see :func:`average_poses`)."""
    poses = np.asarray(poses, dtype=float)
    return poses @ symmetries_to(poses[:, :3, :3], R_ref, symmetries)


def align_to(rotations: np.ndarray, R_ref: np.ndarray, symmetries: Mapping) -> np.ndarray:
    """Each rotation replaced by its symmetry-equivalent closest to ``R_ref``."""
    S = symmetries_to(rotations, R_ref, symmetries)
    return np.asarray(rotations, dtype=float) @ S[:, :3, :3]


@dataclass
class RotationFit:
    R: np.ndarray
    inliers: np.ndarray
    aligned: np.ndarray
    errors: np.ndarray
    symmetries: np.ndarray
    """(N, 4, 4): ``aligned[k] = rotations[k] @ symmetries[k][:3, :3]``; a pose ``T_k`` aligned
    with its rotation is ``T_k @ symmetries[k]`` (its translation moves where S has an offset)."""


def ransac_rotation(
    rotations: np.ndarray,
    symmetries: Mapping,
    threshold: float = 0.2,
    weights: np.ndarray | None = None,
) -> RotationFit:
    """Average of the set of rotations within ``threshold`` radians of each other with the
    largest total weight (``weights``, one per rotation; 1 each by default: the largest set).

    Every rotation is tried as the hypothesis (the minimal sample is one rotation, so the
    search is exhaustive); the others are aligned to it through the symmetries and counted
    as inliers within ``threshold``. The inliers are averaged, re-aligned to that average
    and averaged again.
    """
    rotations = np.asarray(rotations, dtype=float)
    if len(rotations) == 0:
        raise ValueError("no rotations to average")
    w = np.ones(len(rotations)) if weights is None else np.asarray(weights, dtype=float)
    best = None
    for R_ref in rotations:
        aligned = align_to(rotations, R_ref, symmetries)
        err = angles_to(R_ref, aligned)
        inl = err < threshold
        # rounded: sets of equal weight tie whatever the summation order, and the closer wins
        score = (round(float(w[inl].sum()), 9), -float(err[inl].sum()))
        if best is None or score > best[0]:
            best = (score, R_ref, inl)
    R_mean = markley_mean(align_to(rotations[best[2]], best[1], symmetries))
    for _ in range(3):
        aligned = align_to(rotations, R_mean, symmetries)
        err = angles_to(R_mean, aligned)
        inl = err < threshold
        if not inl.any():
            break
        R_mean = markley_mean(aligned[inl])
    S = symmetries_to(rotations, R_mean, symmetries)
    aligned = rotations @ S[:, :3, :3]
    err = angles_to(R_mean, aligned)
    return RotationFit(R_mean, err < threshold, aligned, err, S)


def average_poses(
    poses: np.ndarray,
    symmetries: Mapping,
    threshold: float = 0.2,
    weights: np.ndarray | None = None,
):
    """Symmetry-aware average of poses (N, 4, 4): ``(T_mean, fit, aligned)``.

    Rotations are averaged by :func:`ransac_rotation` (``weights``: each pose's vote); each
    pose is then replaced by its equivalent ``T_k @ S_k`` under the symmetry ``S_k`` that
    aligned its rotation, so that its translation moves with it (a rotation about an axis
    that does not pass through the origin also shifts the origin), and the inliers'
    translations are averaged.
    """
    poses = np.asarray(poses, dtype=float)
    fit = ransac_rotation(poses[:, :3, :3], symmetries, threshold, weights)
    aligned = poses @ fit.symmetries
    T_mean = np.eye(4)
    T_mean[:3, :3] = fit.R
    T_mean[:3, 3] = aligned[fit.inliers, :3, 3].mean(axis=0)
    return T_mean, fit, aligned
