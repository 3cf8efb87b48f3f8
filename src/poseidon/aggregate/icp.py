"""Trimmed ICP of the object cloud onto the posed CAD surface (paper 3.9.2), with open3d.

The cloud sees only the unburied, visible part of the object, so cloud points are matched to
the CAD surface (not the other way round). Points whose distance to the surface exceeds the
mean by more than ``t`` standard deviations are dropped at every round: floor points left in
the object cloud and stray points would otherwise drag the pose.

ICP is local: from a wrong start it settles in a wrong minimum (a half-buried upright barrel
started at 45 degrees fits as a barrel lying down), so its results are compared by one fixed
cost (:func:`fit_cost`). Along a continuous symmetry axis the cloud pins the object only
through surfaces facing along the axis (a barrel's ends); :func:`axial_support` counts them
and :func:`lock_axial` undoes ICP's motion along the axis where they are missing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from poseidon.geometry.transforms import apply, invert


def _cloud(points: np.ndarray) -> o3d.geometry.PointCloud:
    pc = o3d.geometry.PointCloud()
    pc.points = o3d.utility.Vector3dVector(np.asarray(points, dtype=float))
    return pc


@dataclass
class IcpResult:
    T_obj2world: np.ndarray
    rmse: float
    fitness: float
    rounds: int


def trimmed_icp(
    T_obj2world: np.ndarray,
    cad_samples: np.ndarray,
    cloud_world: np.ndarray,
    t_std: float = 2.0,
    rounds: int = 10,
    iterations: int = 10,
) -> IcpResult:
    """Refine ``T_obj2world`` so that the CAD samples (object frame) fit ``cloud_world``.

    Each round sets the correspondence distance to ``mean + t_std * std`` of the current
    cloud-to-CAD distances, then runs point-to-point ICP for ``iterations`` steps. Returns
    the refined pose, the final inlier RMSE (m) and the fraction of cloud points kept.
    """
    target = _cloud(apply(T_obj2world, cad_samples))
    source = _cloud(cloud_world)
    T_acc = np.eye(4)
    est = o3d.pipelines.registration.TransformationEstimationPointToPoint()
    crit = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=iterations)
    rmse, fitness, done = float("nan"), 0.0, 0
    for _ in range(rounds):
        done += 1
        d = np.asarray(source.compute_point_cloud_distance(target))
        thr = float(d.mean() + t_std * d.std())
        if thr <= 0:
            break
        res = o3d.pipelines.registration.registration_icp(source, target, thr, np.eye(4), est, crit)
        source.transform(res.transformation)
        T_acc = res.transformation @ T_acc
        rmse, fitness = float(res.inlier_rmse), float(res.fitness)
        step = res.transformation
        if np.linalg.norm(step[:3, 3]) < 1e-5 and np.allclose(step[:3, :3], np.eye(3), atol=1e-6):
            break
    return IcpResult(invert(T_acc) @ T_obj2world, rmse, fitness, done)


def fit_cost(
    T_obj2world: np.ndarray, cad_samples: np.ndarray, cloud_world: np.ndarray, tau: float
) -> float:
    """Mean squared distance (m^2) of every cloud point to the posed CAD samples, each
    distance capped at ``tau`` meters: one cost for all candidate poses (ICP's own RMSE is
    over the points it kept, which differ from pose to pose)."""
    d, _ = cKDTree(apply(T_obj2world, cad_samples)).query(cloud_world)
    return float(np.mean(np.minimum(d, tau) ** 2))


def axial_support(
    T_obj2world: np.ndarray,
    cad_samples: np.ndarray,
    cad_normals: np.ndarray,
    cloud_world: np.ndarray,
    axis: np.ndarray,
    tol: float,
) -> int:
    """Cloud points within ``tol`` of a CAD sample whose normal is within 45 degrees of
    ``axis`` (object frame): the points that fix the object's position along the axis."""
    facing = np.abs(np.asarray(cad_normals) @ np.asarray(axis, dtype=float)) > np.sqrt(0.5)
    if not facing.any() or len(cloud_world) == 0:
        return 0
    d, _ = cKDTree(apply(T_obj2world, cad_samples[facing])).query(cloud_world)
    return int(np.sum(d < tol))


def lock_axial(
    T_new: np.ndarray, T_old: np.ndarray, axis: np.ndarray, offset: np.ndarray
) -> tuple[np.ndarray, float]:
    """``T_new`` moved back along the symmetry axis (object frame ``axis`` through
    ``offset``) so that the axis point ``offset`` sits where ``T_old`` had it, along the
    axis; returns the pose and the shift (m) undone. Rotation and the motion across the
    axis are kept."""
    p = np.asarray(offset, dtype=float)
    a_world = T_new[:3, :3] @ np.asarray(axis, dtype=float)
    shift = float((apply(T_new, p[None])[0] - apply(T_old, p[None])[0]) @ a_world)
    T = np.array(T_new, dtype=float)
    T[:3, 3] -= shift * a_world
    return T, shift


def group_starts(
    aligned: np.ndarray, tol_m: float, tol_rad: float
) -> tuple[np.ndarray, np.ndarray]:
    """Leader clustering of starting poses (N, 4, 4), already aligned to one symmetry
    representative: each pose joins the first leader within ``tol_m`` (translation) and
    ``tol_rad`` (rotation angle) of it, else leads a group. Returns the leaders' indices and
    each pose's group. ICP's basins are much wider than that (starts 2-8 cm apart converge
    within 1-3 mm), so a group's members would all settle where their leader does."""
    aligned = np.asarray(aligned, dtype=float)
    leaders: list[int] = []
    group = np.zeros(len(aligned), np.int64)
    cos_tol = np.cos(tol_rad)
    for i, T in enumerate(aligned):
        if leaders:
            L = aligned[leaders]
            near = np.linalg.norm(L[:, :3, 3] - T[:3, 3], axis=1) <= tol_m
            # cos of the angle between two rotations: (trace(R_a^T R_b) - 1) / 2
            cos = (np.einsum("nij,ij->n", L[:, :3, :3], T[:3, :3]) - 1.0) / 2.0
            hits = np.flatnonzero(near & (cos >= cos_tol))
            if len(hits):
                group[i] = hits[0]
                continue
        group[i] = len(leaders)
        leaders.append(i)
    return np.asarray(leaders, np.int64), group


@dataclass
class Refined:
    """ICP results of many starting poses: poses (N, 4, 4), each one's :func:`fit_cost`,
    the axial shift undone (m, 0 where the cloud supported it) and which are kept; ``runs``
    full-cloud ICPs were made, after ``probe_runs`` on a thinned cloud."""

    poses: np.ndarray
    costs: np.ndarray
    axial_undone: np.ndarray
    kept: np.ndarray
    rmse: np.ndarray
    runs: int = 0
    probe_runs: int = 0


def _probe(
    starts: np.ndarray,
    align: Callable[[np.ndarray], np.ndarray],
    cad_samples: np.ndarray,
    cloud_world: np.ndarray,
    conf: dict,
    tol_m: float,
    tol_rad: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The first ``icp_probe_rounds`` rounds of every start on ``icp_probe_points`` cloud
    points, the results regrouped at a tenth of the start tolerances: starts that fell into
    the same place go on as one (compared after ``align``: ICP spins a symmetric object freely
    about its axis). Returns the probed poses, the new leaders (indices into ``starts``) and
    each start's new group."""
    rng = np.random.default_rng(conf.get("seed", 0))
    sub = cloud_world[rng.choice(len(cloud_world), conf["icp_probe_points"], replace=False)]
    probed = np.array(
        [
            trimmed_icp(
                T, cad_samples, sub, conf["icp_t_std"], conf["icp_probe_rounds"]
            ).T_obj2world
            for T in starts
        ]
    )
    leaders, group = group_starts(align(probed), tol_m / 10.0, tol_rad / 10.0)
    return probed, leaders, group


def refine_poses(
    poses: np.ndarray,
    cad_samples: np.ndarray,
    cad_normals: np.ndarray,
    cloud_world: np.ndarray,
    axes: list[dict],
    conf: dict,
    align: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Refined:
    """:func:`trimmed_icp` from every pose, axial motion checked, results compared.

    ``axes``: the model's continuous symmetries (``{axis, offset}``, object frame). Where
    fewer than ``icp_axial_min_points`` cloud points lie on end faces of an axis, the
    result's motion along it is undone (:func:`lock_axial`). Results whose
    :func:`fit_cost` (cap ``icp_cost_tau_m``) is within ``1 + icp_cost_margin`` of the best
    are kept: those in the basin that explains the cloud, whichever basin most starts fell in.
    With ``align`` (turns poses by symmetry towards one rotation) and ``icp_group_m``,
    ``icp_group_deg`` in ``conf``, starts that close share the ICP of their group's leader
    (:func:`group_starts`) and take its result. With ``icp_probe_points`` and
    ``icp_probe_rounds`` too, the leaders first run that many rounds on that many cloud points
    and are regrouped (:func:`_probe`); the new leaders finish on the whole cloud.
    """
    poses = np.asarray(poses, dtype=float)
    leaders, group = np.arange(len(poses)), np.arange(len(poses))
    tol_m, tol_deg = conf.get("icp_group_m", 0.0), conf.get("icp_group_deg", 0.0)
    grouped = align is not None and tol_m > 0 and tol_deg > 0
    if grouped:
        leaders, group = group_starts(align(poses), tol_m, np.deg2rad(tol_deg))
    begin, rounds, probe_runs = poses[leaders], conf["icp_rounds"], 0
    n_probe, probe_rounds = conf.get("icp_probe_points", 0), conf.get("icp_probe_rounds", 0)
    if grouped and 0 < n_probe < len(cloud_world) and 0 < probe_rounds < rounds:
        probed, sub_leaders, sub_group = _probe(
            poses[leaders],
            align,
            cad_samples,
            cloud_world,
            conf,
            tol_m,
            np.deg2rad(tol_deg),
        )
        probe_runs = len(leaders)
        leaders, group = leaders[sub_leaders], sub_group[group]
        begin, rounds = probed[sub_leaders], rounds - probe_rounds
    out, costs, undone, rmse = [], [], [], []
    for T0, T in zip(begin, poses[leaders], strict=True):
        r = trimmed_icp(T0, cad_samples, cloud_world, conf["icp_t_std"], rounds)
        T_r, shift = r.T_obj2world, 0.0
        for sym in axes:
            support = axial_support(
                T_r, cad_samples, cad_normals, cloud_world, sym["axis"], conf["icp_axial_tol_m"]
            )
            if support < conf["icp_axial_min_points"]:
                T_r, moved = lock_axial(T_r, T, sym["axis"], sym["offset"])
                shift += abs(moved)
        out.append(T_r)
        undone.append(shift)
        rmse.append(r.rmse)
        costs.append(fit_cost(T_r, cad_samples, cloud_world, conf["icp_cost_tau_m"]))
    costs = np.asarray(costs)[group]
    kept = costs <= (1.0 + conf["icp_cost_margin"]) * costs.min()
    return Refined(
        np.asarray(out)[group],
        costs,
        np.asarray(undone)[group],
        kept,
        np.asarray(rmse)[group],
        len(leaders),
        probe_runs,
    )
