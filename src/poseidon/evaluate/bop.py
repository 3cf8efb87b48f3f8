"""Pose and burial evaluation metrics (paper section 4).

Pose errors follow the BOP definitions of Hodan et al. 2020 ("BOP Challenge 2020 on 6D
Object Localization", section 2): VSD, MSSD and MSPD, each turned into an average recall
(AR) over the BOP challenge thresholds. Burial errors are the absolute difference of
burial depths and of burial ratios (depth / oriented height) against the manual labels.

Conventions: meters and radians, OpenCV camera (x right, y down, z forward), pixel
``(u, v)`` has its centre at integer coordinates (column ``u``, row ``v``), depth maps are
z-depth with 0 where there is no surface, and symmetries are 4x4 transforms in the object
frame that include the identity. Estimates use the ``_est`` suffix, labels ``_gt``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from poseidon.geometry.transforms import apply, invert, rotation_angle

# BOP 2019/2020 settings (Hodan et al. 2020, section 2.4). Thresholds are written as
# integer ratios so that e.g. 0.15 is the nearest double, not 3 * 0.05.
VSD_DELTA = 0.015
"""VSD visibility tolerance in meters (15 mm)."""
VSD_TAU_FRACTIONS = np.arange(1, 11) / 20.0
"""VSD misalignment tolerances tau, as fractions of the object diameter (0.05..0.5)."""
VSD_THETAS = np.arange(1, 11) / 20.0
"""VSD correctness thresholds theta on the error itself (0.05..0.5)."""
MSSD_THRESHOLD_FRACTIONS = np.arange(1, 11) / 20.0
"""MSSD correctness thresholds, as fractions of the object diameter (0.05..0.5)."""
MSPD_THRESHOLDS_PX_640 = np.arange(1, 11) * 5.0
"""MSPD correctness thresholds in pixels for a 640 px wide image (5..50)."""
BOP_MAX_SYM_DISC_STEP = 0.01
"""BOP's largest step, as a fraction of the diameter, between discretised symmetries."""


def vsd_taus(diameter: float) -> np.ndarray:
    """VSD misalignment tolerances tau in meters for an object of ``diameter`` meters."""
    return VSD_TAU_FRACTIONS * float(diameter)


def mssd_thresholds(diameter: float) -> np.ndarray:
    """MSSD correctness thresholds in meters for an object of ``diameter`` meters."""
    return MSSD_THRESHOLD_FRACTIONS * float(diameter)


def mspd_thresholds(image_width: int) -> np.ndarray:
    """MSPD correctness thresholds in pixels, scaled by ``image_width / 640`` as in BOP."""
    return MSPD_THRESHOLDS_PX_640 * (float(image_width) / 640.0)


def _as_sym_array(syms: Sequence[np.ndarray]) -> np.ndarray:
    S = np.asarray(syms, dtype=float).reshape(-1, 4, 4)
    if S.shape[0] == 0:
        raise ValueError("syms must contain at least the identity")
    return S


def _sym_poses(R_gt: np.ndarray, t_gt: np.ndarray, syms) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (S, 3, 3) and translations (S, 3) of the labelled pose composed with every
    symmetry: ``x -> R_gt (S_R x + S_t) + t_gt``."""
    S = _as_sym_array(syms)
    R_gt = np.asarray(R_gt, dtype=float)
    t_gt = np.asarray(t_gt, dtype=float).reshape(3)
    return R_gt @ S[:, :3, :3], S[:, :3, 3] @ R_gt.T + t_gt


SYM_CHUNK_POINTS = 1_000_000
"""Vertex-symmetry pairs held at once when scoring a pose against all its symmetries."""


def _sym_chunks(n_syms: int, n_pts: int, most: int):
    step = max(1, min(most, SYM_CHUNK_POINTS // max(n_pts, 1)))
    for start in range(0, n_syms, step):
        yield slice(start, min(start + step, n_syms))


def mssd(
    R_est: np.ndarray,
    t_est: np.ndarray,
    R_gt: np.ndarray,
    t_gt: np.ndarray,
    pts: np.ndarray,
    syms: Sequence[np.ndarray],
) -> float:
    """Maximum Symmetry-Aware Surface Distance in meters (Hodan et al. 2020).

    ``min over S of max over x of ||R_est x + t_est - (R_gt (S_R x + S_t) + t_gt)||`` with
    ``pts`` the (N, 3) model vertices in meters and ``syms`` 4x4 object-frame symmetries.
    The offset of a vertex between the two poses is ``A_S x + d_S``, so its squared length is
    a quadratic form in ``x``: one matrix product scores every vertex under every symmetry
    (hundreds of symmetries for a barrel) instead of posing the model once per symmetry.
    """
    pts = np.asarray(pts, dtype=float)
    Rs, ts = _sym_poses(R_gt, t_gt, syms)
    A = np.asarray(R_est, dtype=float)[None] - Rs
    d = np.asarray(t_est, dtype=float).reshape(1, 3) - ts
    M = np.einsum("ski,skj->sij", A, A)
    c = np.einsum("ski,sk->si", A, d)
    x, y, z = pts.T
    features = np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, 2 * pts])
    upper = M[:, [0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
    coef = np.column_stack([upper, c])
    offset = (d * d).sum(axis=1)
    best = np.inf
    for part in _sym_chunks(len(Rs), len(pts), len(Rs)):
        d2 = features @ coef[part].T + offset[part]
        best = min(best, float(d2.max(axis=0).min()))
    return float(np.sqrt(max(best, 0.0)))


def mspd(
    R_est: np.ndarray,
    t_est: np.ndarray,
    R_gt: np.ndarray,
    t_gt: np.ndarray,
    K: np.ndarray,
    pts: np.ndarray,
    syms: Sequence[np.ndarray],
) -> float:
    """Maximum Symmetry-Aware Projection Distance in pixels (Hodan et al. 2020).

    As :func:`mssd` but the distance is between the projections with the 3x3 intrinsics
    ``K``; all posed vertices must lie in front of the camera. The symmetries are posed a few
    dozen at a time with one matrix product each (cache-sized blocks).
    """
    pts = np.asarray(pts, dtype=float)
    K = np.asarray(K, dtype=float)
    fx, fy = K[0, 0], K[1, 1]
    p_est = pts @ np.asarray(R_est, dtype=float).T + np.asarray(t_est, dtype=float).reshape(3)
    with np.errstate(divide="ignore", invalid="ignore"):
        u_est = (p_est[:, 0] / p_est[:, 2])[:, None]
        v_est = (p_est[:, 1] / p_est[:, 2])[:, None]
    Rs, ts = _sym_poses(R_gt, t_gt, syms)
    best = np.inf
    for part in _sym_chunks(len(Rs), len(pts), 32):
        R, t = Rs[part], ts[part]
        n = len(R)
        P = pts @ R.transpose(2, 1, 0).reshape(3, 3 * n)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = P[:, 2 * n :] + t[:, 2]
            du = ((P[:, :n] + t[:, 0]) / z - u_est) * fx
            dv = ((P[:, n : 2 * n] + t[:, 1]) / z - v_est) * fy
        d2 = du * du + dv * dv
        best = min(best, float(d2.max(axis=0).min()))
    return float(np.sqrt(best))


def re(R_est: np.ndarray, R_gt: np.ndarray) -> float:
    """Rotation error in radians: angle of ``R_est R_gt^T`` (BOP's ``re``, not degrees)."""
    return rotation_angle(np.asarray(R_gt, dtype=float), np.asarray(R_est, dtype=float))


def te(t_est: np.ndarray, t_gt: np.ndarray) -> float:
    """Translation error in meters: ``||t_est - t_gt||``."""
    diff = np.asarray(t_est, dtype=float).reshape(3) - np.asarray(t_gt, dtype=float).reshape(3)
    return float(np.linalg.norm(diff))


def depth_to_distance(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Convert an (H, W) z-depth map to the distance from the camera centre, as BOP does.

    Pixel (u, v) back-projects along ``((u - cx) / fx, (v - cy) / fy, 1)``; 0 stays 0.
    """
    depth = np.asarray(depth, dtype=float)
    K = np.asarray(K, dtype=float)
    h, w = depth.shape
    x = (np.arange(w) - K[0, 2]) / K[0, 0]
    y = (np.arange(h) - K[1, 2]) / K[1, 1]
    return depth * np.sqrt(x[None, :] ** 2 + y[:, None] ** 2 + 1.0)


def _visible(dist_test: np.ndarray, dist_model: np.ndarray, delta: float) -> np.ndarray:
    """BOP19 visibility: model present and not behind the test surface by more than delta.

    Pixels without a test measurement (0) count as visible wherever the model is present.
    """
    return (dist_model > 0) & ((dist_model - dist_test <= delta) | (dist_test == 0))


def vsd(
    depth_est: np.ndarray,
    depth_gt: np.ndarray,
    depth_test: np.ndarray,
    K: np.ndarray,
    delta: float,
    taus: Sequence[float],
    cost_type: str = "step",
) -> list[float]:
    """Visible Surface Discrepancy, one error in [0, 1] per tau (Hodan et al. 2020).

    ``depth_est`` / ``depth_gt`` are (H, W) z-depth renders (meters, 0 = no object) of the
    model in the estimated and labelled pose, ``depth_test`` the scene depth used to decide
    visibility, ``delta`` the visibility tolerance and ``taus`` misalignment tolerances, all
    in meters. Visibility follows BOP19: the gt mask is where the gt model is present and
    not more than ``delta`` behind the test surface (or the test depth is missing); the est
    mask is the same test on the est model, plus every pixel of the gt mask the est model
    covers. Pixels of the union not in the intersection cost 1; the intersection costs
    ``|D_est - D_gt| >= tau`` ("step") or ``min(1, |D_est - D_gt| / tau)`` ("tlinear") on
    distance maps. An empty union gives 1 for every tau.
    """
    if cost_type not in ("step", "tlinear"):
        raise ValueError(f"unknown VSD pixel cost {cost_type!r}; use 'step' or 'tlinear'")
    shapes = {np.shape(depth_est), np.shape(depth_gt), np.shape(depth_test)}
    if len(shapes) != 1:
        raise ValueError(f"depth maps differ in shape: {sorted(shapes)}")
    dist_est = depth_to_distance(depth_est, K)
    dist_gt = depth_to_distance(depth_gt, K)
    dist_test = depth_to_distance(depth_test, K)

    visib_gt = _visible(dist_test, dist_gt, delta)
    visib_est = _visible(dist_test, dist_est, delta) | (visib_gt & (dist_est > 0))
    inter = visib_gt & visib_est
    union_count = int((visib_gt | visib_est).sum())
    if union_count == 0:
        return [1.0] * len(taus)
    only_one_count = union_count - int(inter.sum())
    dists = np.abs(dist_gt[inter] - dist_est[inter])

    errors = []
    for tau in taus:
        if cost_type == "step":
            cost = float(np.count_nonzero(dists >= tau))
        else:
            cost = float(np.minimum(dists / tau, 1.0).sum())
        errors.append((cost + only_one_count) / union_count)
    return errors


def floor_mesh(T_floor2cam: np.ndarray, T_obj2cam: np.ndarray, half_extent: float):
    """Square in the floor plane z=0, centred below the object, normal +z (into water)."""
    import trimesh

    centre = apply(invert(T_floor2cam), np.asarray(T_obj2cam, dtype=float)[None, :3, 3])[0]
    s = float(half_extent)
    vertices = np.array([[-s, -s, 0.0], [s, -s, 0.0], [s, s, 0.0], [-s, s, 0.0]])
    vertices[:, :2] += centre[:2]
    return trimesh.Trimesh(vertices=vertices, faces=[[0, 1, 2], [0, 2, 3]], process=False)


def _depth(renderer, meshes, poses, K: np.ndarray, width: int, height: int) -> np.ndarray:
    """z-depth of ``meshes`` at ``poses``: the renderer's depth pass only (no colour, no masks)."""
    depth = renderer.render(meshes, poses, K, color=False, masks=False).depth
    depth = np.asarray(depth, dtype=float)
    if depth.shape != (height, width):
        raise ValueError(f"renderer gave depth of shape {depth.shape}, not {(height, width)}")
    return depth


def vsd_reference(
    renderer,
    mesh,
    T_gt: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    T_floor2cam: np.ndarray | None = None,
    floor_half_extent: float = 10.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The labelled object's depth and the test depth (the object plus, when ``T_floor2cam``
    is given, a square of the seafloor plane of half side ``floor_half_extent`` m centred below
    it, so the sediment hides the buried part of both poses): what every estimate of one frame
    is compared with, rendered once per frame."""
    K = np.asarray(K, dtype=float)
    depth_gt = _depth(renderer, [mesh], [T_gt], K, width, height)
    if T_floor2cam is None:
        return depth_gt, depth_gt
    floor = floor_mesh(T_floor2cam, T_gt, floor_half_extent)
    return depth_gt, _depth(renderer, [mesh, floor], [T_gt, T_floor2cam], K, width, height)


def vsd_from_poses(
    renderer,
    mesh,
    T_est: np.ndarray,
    T_gt: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    diameter: float,
    T_floor2cam: np.ndarray | None = None,
    *,
    delta: float = VSD_DELTA,
    tau_fractions: Sequence[float] = VSD_TAU_FRACTIONS,
    cost_type: str = "step",
    floor_half_extent: float = 10.0,
    reference: tuple[np.ndarray, np.ndarray] | None = None,
) -> list[float]:
    """VSD of a pose estimate, rendering the depth maps (one error per tau fraction).

    ``renderer`` follows ``poseidon.geometry.render.Renderer`` (``render(meshes, poses, K)`` with
    ``.depth`` z-depth in meters); None builds ``Renderer(width, height)``. ``mesh`` is a
    ``trimesh.Trimesh`` in meters, ``T_est`` / ``T_gt`` are 4x4 ``T_obj2cam`` (OpenCV).
    The test depth is :func:`vsd_reference`'s (``reference``: its result for this ``T_gt``,
    to score many estimates of one frame with one render each). Taus are
    ``tau_fractions * diameter``.
    """
    if renderer is None:
        from poseidon.geometry.render import Renderer

        renderer = Renderer(width, height)
    K = np.asarray(K, dtype=float)
    if reference is None:
        reference = vsd_reference(
            renderer, mesh, T_gt, K, width, height, T_floor2cam, floor_half_extent
        )
    depth_gt, depth_test = reference
    depth_est = _depth(renderer, [mesh], [T_est], K, width, height)
    taus = np.asarray(tau_fractions, dtype=float) * float(diameter)
    return vsd(depth_est, depth_gt, depth_test, K, delta, taus, cost_type)


def recall(errors: Sequence[float] | np.ndarray, thresholds: Sequence[float]) -> np.ndarray:
    """Fraction of instances with ``error < threshold``, one value per threshold.

    ``errors`` has one entry per labelled instance; a missing estimate is NaN or inf and is
    never correct. Raises ValueError when there are no instances.
    """
    e = np.asarray(errors, dtype=float).reshape(-1)
    if e.size == 0:
        raise ValueError("recall needs at least one instance")
    th = np.asarray(thresholds, dtype=float).reshape(-1)
    return (e[None, :] < th[:, None]).mean(axis=1)


def ar_mssd(errors_m: Sequence[float] | np.ndarray, diameter: float) -> float:
    """AR_MSSD: mean recall over the BOP MSSD thresholds (0.05..0.5 of the diameter)."""
    return float(recall(errors_m, mssd_thresholds(diameter)).mean())


def ar_mspd(errors_px: Sequence[float] | np.ndarray, image_width: int) -> float:
    """AR_MSPD: mean recall over the BOP MSPD thresholds (5..50 px times width / 640)."""
    return float(recall(errors_px, mspd_thresholds(image_width)).mean())


def ar_vsd(vsd_errors_per_instance: np.ndarray, thetas: Sequence[float] = VSD_THETAS) -> float:
    """AR_VSD: mean recall over every (tau, theta) pair, as in BOP.

    ``vsd_errors_per_instance`` has shape (n_instances, n_taus); a row of NaN marks a
    missing estimate.
    """
    e = np.asarray(vsd_errors_per_instance, dtype=float)
    if e.ndim != 2:
        raise ValueError(f"expected shape (n_instances, n_taus), got {e.shape}")
    return float(np.mean([recall(e[:, j], thetas) for j in range(e.shape[1])]))


class BurialErrors(NamedTuple):
    """Burial errors of the paper's section 4 (scalars or arrays)."""

    depth_error: float | np.ndarray
    """``|depth_est - depth_gt|`` in meters."""
    ratio_error: float | np.ndarray
    """``|depth_est / height_est - depth_gt / height_gt|`` (unitless)."""


def burial_errors(
    depth_est: float | np.ndarray,
    depth_gt: float | np.ndarray,
    height_est: float | np.ndarray,
    height_gt: float | np.ndarray,
) -> BurialErrors:
    """Absolute burial depth error and burial-ratio error (paper section 4).

    Depths are burial depths and heights oriented heights (meters) of the estimated and
    labelled poses; each ratio uses its own pose's height. Inputs broadcast like numpy.
    """
    d_est, d_gt = np.asarray(depth_est, dtype=float), np.asarray(depth_gt, dtype=float)
    h_est, h_gt = np.asarray(height_est, dtype=float), np.asarray(height_gt, dtype=float)
    depth_error = np.abs(d_est - d_gt)
    ratio_error = np.abs(d_est / h_est - d_gt / h_gt)
    if depth_error.ndim == 0:
        return BurialErrors(float(depth_error), float(ratio_error))
    return BurialErrors(depth_error, ratio_error)
