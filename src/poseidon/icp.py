"""Trimmed ICP of the object cloud onto the posed CAD surface (paper 3.9.2), with open3d.

The cloud sees only the unburied, visible part of the object, so cloud points are matched to
the CAD surface (not the other way round). Points whose distance to the surface exceeds the
mean by more than ``t`` standard deviations are dropped at every round: floor points left in
the object cloud and stray points would otherwise drag the pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from poseidon.transforms import apply, invert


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
