"""ICP's other basins along the model's long axis and end for end, scored both ways.

ICP matches cloud points to the CAD surface, never the CAD to the cloud, so CAD surface that
stands in empty water costs it nothing: a rocket nose down slides up its own length until its
warhead covers the tail the cloud shows (normal synthetic seed 15, 37 cm shallower at the true
scale), or turns end for end and slides until its slim motor tube meets the cloud's (hard seed
11, 18 cm), and both fit the cloud better than the truth does. The cameras saw that water, so
the posed CAD's surface that faces a camera and stands above the floor must have scene points
(object or floor cloud) near it: :func:`two_sided_cost` adds that term to ICP's one.
:func:`search` restarts ICP from the pose shifted along the long axis and turned end for end
(where that is not a symmetry of the model) and keeps the start whose result costs least, if
it beats the current basin by a margin.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from poseidon.aggregate.icp import fit_cost, trimmed_icp
from poseidon.geometry.plane import Plane
from poseidon.geometry.transforms import apply


def long_axis(vertices: np.ndarray) -> tuple[int, float, np.ndarray]:
    """The object-frame axis (0, 1, 2) along which the model is longest, that length, and the
    centre of the model's bounding box (object frame)."""
    v = np.asarray(vertices, dtype=float)
    lo, hi = v.min(axis=0), v.max(axis=0)
    axis = int(np.argmax(hi - lo))
    return axis, float(hi[axis] - lo[axis]), (lo + hi) / 2.0


def end_for_end(axis: int, centre: np.ndarray | None = None) -> np.ndarray:
    """The half turn about the next object axis through ``centre`` (the origin where None),
    which turns ``axis`` end for end and leaves the model where it was: a mesh whose origin
    is at one end (a user's CAD) would otherwise land a whole length away, out of ICP's
    reach."""
    other = (axis + 1) % 3
    D = -np.eye(4)
    D[other, other], D[3, 3] = 1.0, 1.0
    if centre is not None:
        c = np.asarray(centre, dtype=float)
        D[:3, 3] = c - D[:3, :3] @ c
    return D


def is_symmetry(D: np.ndarray, symmetries: list[np.ndarray], tol: float = 1e-6) -> bool:
    """Whether the rotation of ``D`` is one of ``symmetries`` (4x4 transforms)."""
    return any(np.allclose(S[:3, :3], D[:3, :3], atol=tol) for S in symmetries)


def two_sided_cost(
    T_obj2world: np.ndarray,
    samples: np.ndarray,
    normals: np.ndarray,
    cloud: np.ndarray,
    scene: cKDTree,
    centres: np.ndarray,
    plane: Plane,
    tau: float,
) -> dict:
    """ICP's cost (:func:`poseidon.aggregate.icp.fit_cost`, the object cloud to the CAD)
    plus the mean squared distance, capped at ``tau``, from the posed CAD samples that stand
    above ``plane`` and face at least one camera centre (``centres``) to the nearest
    ``scene`` point (object and floor cloud): ``{cost, cloud_term, cad_term, cad_samples}``."""
    cloud_term = fit_cost(T_obj2world, samples, cloud, tau)
    posed = apply(T_obj2world, samples)
    facing_normals = np.asarray(normals, dtype=float) @ np.asarray(T_obj2world)[:3, :3].T
    faces = np.zeros(len(posed), bool)
    for centre in centres:
        faces |= np.einsum("ij,ij->i", facing_normals, centre - posed) > 0
    shown = faces & (plane.distance(posed) > 0)
    cad_term = 0.0
    if shown.any():
        d, _ = scene.query(posed[shown])
        cad_term = float(np.mean(np.minimum(d, tau) ** 2))
    return {
        "cost": cloud_term + cad_term,
        "cloud_term": cloud_term,
        "cad_term": cad_term,
        "cad_samples": int(shown.sum()),
    }


def search(
    T_obj2world: np.ndarray,
    samples: np.ndarray,
    normals: np.ndarray,
    vertices: np.ndarray,
    symmetries: list[np.ndarray],
    cloud: np.ndarray,
    floor_points: np.ndarray,
    centres: np.ndarray,
    plane: Plane,
    size: float,
    conf: dict,
) -> dict:
    """ICP of the CAD resized by ``size`` (the object's size in the cloud over its CAD
    size) from ``T_obj2world`` and from it shifted by ``basin_shifts`` of the length along
    the long axis (:func:`long_axis`) both ways, each also turned end for end about the
    model's centre where that is no symmetry; every result scored by
    :func:`two_sided_cost`. The starts run on ``icp_probe_points`` of the cloud; the first
    and the cheapest other one then finish on the whole cloud, and those two results are
    compared. Returns a report with
    ``switched`` (the best start beats the current one's result by ``basin_margin``),
    ``T_obj2world`` (the best result, where switched, else None), the costs, and the
    chosen ``end_for_end`` and ``shift_m``."""
    S = size * np.asarray(samples, dtype=float)
    tau = size * conf["icp_cost_tau_m"]
    scene = cKDTree(np.vstack([cloud, floor_points]))
    axis, length, centre = long_axis(vertices)
    turns = [np.eye(4)]
    if not is_symmetry(end_for_end(axis), symmetries):
        turns.append(end_for_end(axis, size * centre))
    fractions = [0.0] + [s * f for f in conf["basin_shifts"] for s in (-1.0, 1.0)]
    n_probe = conf.get("icp_probe_points", 0)
    probe = cloud
    if 0 < n_probe < len(cloud):
        probe = cloud[np.random.default_rng(conf.get("seed", 0)).choice(len(cloud), n_probe, False)]

    def fitted(start: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, dict]:
        T = trimmed_icp(start, S, points, conf["icp_t_std"], conf["icp_rounds"]).T_obj2world
        return T, two_sided_cost(T, S, normals, cloud, scene, centres, plane, tau)

    tried = []
    for t, turn in enumerate(turns):
        for fraction in fractions:
            D, shift = turn.copy(), fraction * size * length
            D[axis, 3] += shift
            T, cost = fitted(np.asarray(T_obj2world, dtype=float) @ D, probe)
            tried.append({"end_for_end": bool(t), "shift_m": shift, "T": T, **cost})
    best = min(tried[1:], key=lambda r: r["cost"])
    for r in (tried[0], best):  # both finish on the whole cloud before they are compared
        r["T"], cost = fitted(r["T"], cloud)
        r.update(cost)
    current = tried[0]
    switched = best["cost"] < (1.0 - conf["basin_margin"]) * current["cost"]
    return {
        "switched": bool(switched),
        "T_obj2world": best["T"] if switched else None,
        "size": size,
        "current_cost": current["cost"],
        "best_cost": best["cost"],
        "end_for_end": best["end_for_end"] if switched else False,
        "shift_m": best["shift_m"] if switched else 0.0,
        "tried": [{k: v for k, v in r.items() if k != "T"} for r in tried],
    }
