"""The refine_pose stage (paper 3.9.2): ICP of every scale inlier against the object cloud,
then symmetry-aware averaging of the poses.

Like every aggregation stage it writes its files even when the object cannot be processed,
with a ``status`` that is ``"ok"`` or says why not, and passes an upstream failure on: one
object that fails never keeps the dive's table from being made.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import trimesh

from poseidon.aggregate import basins
from poseidon.aggregate.evidence import cloud_similarity
from poseidon.aggregate.floor import FLOOR_CONF, fit_floor
from poseidon.aggregate.icp import refine_poses
from poseidon.aggregate.measures import sized_in
from poseidon.aggregate.rotation_avg import align_poses, align_to, angles_to, average_poses
from poseidon.aggregate.silhouette import silhouette_fit
from poseidon.core.config import merge_conf
from poseidon.core.io import read_json, upstream_status, write_json
from poseidon.core.ply import read_points
from poseidon.geometry.plane import floor_frame
from poseidon.geometry.transforms import invert, make_T
from poseidon.inputs.cad import CadModel, cad_for
from poseidon.reconstruct.segment_cloud import load_masks

default_conf = {
    "icp": True,
    "icp_t_std": 2.0,
    "icp_rounds": 10,
    "icp_samples": 4000,
    "icp_max_points": 5000,
    "min_cloud_points": 50,
    "icp_cost_tau_m": 0.05,
    "icp_cost_margin": 0.5,
    "icp_axial_min_points": 30,
    "icp_axial_tol_m": 0.02,
    "icp_group_m": 0.05,
    "icp_group_deg": 5.0,
    "icp_probe_points": 1000,
    "icp_probe_rounds": 5,
    "icp_mode_margin": 0.15,
    "icp_mode_min": 2,
    "icp_mode_iou_ratio": 0.8,
    "basin_search": True,
    "basin_shifts": [0.25, 0.5],
    "basin_margin": 0.2,
    "basin_floor_points": 20000,
    "rotation_threshold_rad": 0.2,
    "rank_votes": True,
    "coat_m": 0.015,
    "size_correction": True,
    "size_correction_max": 0.5,
    "size_samples": 20000,
    "size_inside_m": 0.02,
    "size_inside_tail_sigmas": 3.0,
    "size_inside_min_tail": 0.03,
    "size_inside_min_diameter_m": 0.3,
    "seed": 0,
}


def _downsample(points: np.ndarray, n_max: int, seed: int) -> np.ndarray:
    if len(points) <= n_max:
        return points
    return points[np.random.default_rng(seed).choice(len(points), n_max, replace=False)]


def _finite_median(values: np.ndarray) -> float | None:
    """Median of the finite values (an ICP that stopped at once has no RMSE); None if none."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if len(v) else None


def rank_votes(inliers: list) -> np.ndarray:
    """Each scale inlier's vote in the rotation average: ``1 / (1 + j)`` for the frame's
    hypothesis of rank ``j`` (0 the best, as coarse_pose ranks them). Where an object looks
    nearly the same end for end (a smoke float), the lower ranks of a frame hold the other
    end, and more of them than the frames' best ones can outvote those: on one synthetic
    dive 29 of 30 best hypotheses had the right end up and were outvoted 84 to 65."""
    return np.array([1.0 / (1.0 + j) for _, j in inliers])


def better_mode(
    poses: np.ndarray,
    costs: np.ndarray,
    kept: np.ndarray,
    R_mean: np.ndarray,
    symmetries: dict,
    threshold: float,
    margin: float,
    min_results: int = 2,
) -> np.ndarray | None:
    """The kept ICP results of another rotation mode, where that mode fits the cloud clearly
    better than the averaged one; None where the average stands.

    The average follows the votes, and the votes follow the monocular hypotheses, most of
    which can hold the wrong end up where the two ends look alike (a depth charge seen
    from above: 121 of 124 hypotheses of one synthetic one were flipped, and ICP, being
    local, kept them flipped; the three right ones fitted the cloud with a cost 19 % lower).
    The mode of the kept result with the lowest :func:`~poseidon.aggregate.icp.fit_cost`
    outside ``threshold`` (rad, after symmetry) of ``R_mean`` replaces the average's where
    that cost is below ``1 - margin`` times the best cost inside it, and at least
    ``min_results`` kept results share that mode (one ICP result alone is one start's
    accident). Returns the mask of the kept results within ``threshold`` of that result."""
    rotations = poses[:, :3, :3]
    inside = kept & (angles_to(R_mean, align_to(rotations, R_mean, symmetries)) < threshold)
    outside = kept & ~inside
    if not inside.any() or not outside.any():
        return None
    j = np.flatnonzero(outside)[np.argmin(costs[outside])]
    if costs[j] >= (1.0 - margin) * costs[inside].min():
        return None
    R_j = rotations[j]
    mode = kept & (angles_to(R_j, align_to(rotations, R_j, symmetries)) < threshold)
    return mode if mode.sum() >= min_results else None


def mode_silhouettes(
    T_voted: np.ndarray,
    T_switched: np.ndarray,
    cad: CadModel,
    scaled_dir: Path,
    frames: dict,
    masks: Path,
    masks_dir: Path,
    floor_conf: dict = FLOOR_CONF,
) -> dict:
    """The median silhouette IoU against the masks of the voted and the switched average
    (:func:`poseidon.aggregate.silhouette.silhouette_fit`, the CAD above the floor plane),
    ``{"voted", "switched", "silhouette_frames"}``; the IoUs are None, with a ``reason``,
    where there is no floor to cut the CAD at. ``frames``: the scaled cameras.

    The plane is fitted as burial fits it, with the default settings (``floor_conf``) rather
    than burial's: a check of two IoUs against one plane hardly moves with the plane's
    threshold, and burial's settings would otherwise rerun ICP whenever they change."""
    centre = np.asarray(T_voted, dtype=float)[:3, 3]
    floor = fit_floor(read_points(Path(scaled_dir) / "cloud_floor.ply"), centre, frames, floor_conf)
    if isinstance(floor, str):
        return {"voted": None, "switched": None, "silhouette_frames": 0, "reason": floor}
    bare, _ = trimesh.sample.sample_surface(cad.load_mesh(), 3000, seed=floor_conf["seed"])
    shown = load_masks(masks, masks_dir, frames)
    poses = {"voted": T_voted, "switched": T_switched}
    return silhouette_fit(bare, poses, floor_frame(floor.plane, centre), frames, shown)


def mode_vetoed(silhouettes: dict | None, ratio: float) -> bool:
    """Whether the masks reject a switch of rotation mode: the switched average's silhouette
    IoU below ``ratio`` times the voted one's. The switch is made on the cloud alone, and the
    cloud of a half-seen object can be fitted by a pose whose outline is wrong (a depth charge
    of a synthetic dive switched from 12.5 to 38.9 cm off, its IoU falling from 0.60 to 0.41,
    while the six other switches kept 0.92-1.12 of theirs). Without masks or a floor the
    cloud decides."""
    if not silhouettes or silhouettes.get("voted") is None or silhouettes.get("switched") is None:
        return False
    return silhouettes["switched"] < ratio * silhouettes["voted"]


def size_correction(similarity, refined: bool, conf: dict, fit: dict | None = None) -> dict:
    """Whether the final poses are those of the CAD resized to the cloud (:func:`sized_in`):
    only after ICP (a monocular pose is not on the cloud, so the similarity would have to
    find it first), with the correction switched on, and for a size ratio within
    ``size_correction_max`` of 1 (beyond it the similarity has left the object). ``fit``:
    which similarity it is and why (the ``report`` of :func:`cloud_similarity`), kept as
    such."""
    k = None if similarity is None else similarity[0]
    if not conf["size_correction"]:
        reason = "switched off (refine_pose.size_correction)"
    elif not refined:
        reason = "no ICP: the pose is not fitted to the cloud"
    elif k is None:
        reason = "too few object-cloud points"
    elif abs(k - 1.0) > conf["size_correction_max"]:
        reason = f"size ratio {k:.3f} beyond 1 -+ {conf['size_correction_max']}"
    else:
        reason = None
    out = {"applied": reason is None, "ratio": k, "reason": reason, "R": None, "t": None}
    out["fit"] = fit
    if similarity is not None:
        out.update(R=similarity[1], t=similarity[2])
    return out


def sizing(T_obj2world: np.ndarray, cad: CadModel, cloud: np.ndarray, refined: bool, conf: dict):
    """The size correction of the final pose (:func:`size_correction`): the similarity of the
    CAD grown by ``coat_m`` onto the whole object cloud (``size_samples`` surface samples),
    found even where it is not applied (burial's evidence weighs its ratio). The crust is
    the object's, not the scale's: against the bare CAD, the encrusted objects of the
    synthetic dives showed 1-7 % larger than at their true scale. For models at least
    ``size_inside_min_diameter_m`` wide the fit then leaves out the cloud points more than
    ``size_inside_m`` inside the CAD, where at least ``size_inside_min_tail`` of them lie
    beyond ``size_inside_tail_sigmas`` of the cloud's noise (:func:`cloud_similarity`).
    ``cloud``: the scaled object cloud."""
    similarity = None
    one_sided = cad.diameter_m >= conf["size_inside_min_diameter_m"]
    fit = {"fit": None, "why": "no object-cloud points"}
    if len(cloud):
        mesh = cad.load_mesh(conf["coat_m"])
        surface, faces = trimesh.sample.sample_surface(
            mesh, conf["size_samples"], seed=conf["seed"]
        )
        similarity = cloud_similarity(
            surface,
            T_obj2world,
            cloud,
            seed=conf["seed"],
            normals_obj=mesh.face_normals[faces],
            inside_m=conf["size_inside_m"] if one_sided else None,
            tail_sigmas=conf["size_inside_tail_sigmas"],
            min_tail=conf["size_inside_min_tail"],
            report=fit,
        )
        if not one_sided and similarity is not None:
            fit["why"] = (
                f"CAD {cad.diameter_m:.2f} m wide, under size_inside_min_diameter_m "
                f"({conf['size_inside_min_diameter_m']} m): symmetric fit only"
            )
    return size_correction(similarity, refined, conf, fit)


def basin_search(
    T_obj2world: np.ndarray,
    cad: CadModel,
    cloud: np.ndarray,
    size: float,
    scaled_dir: Path,
    cams: dict,
    conf: dict,
    floor_conf: dict = FLOOR_CONF,
) -> dict:
    """:func:`poseidon.aggregate.basins.search` from the averaged pose, at the object's
    ``size`` in the cloud (the size correction's ratio: the search is not made where that is
    not applied, as the CAD at another size than the object's fits no basin; hard synthetic
    seed 19's rocket, its cloud 1.98 times the CAD, was slid under the floor, 5 -> 33 cm),
    against the floor plane fitted as for :func:`mode_silhouettes` to at most
    ``basin_floor_points`` floor points (``cams``: the scaled cameras.json);
    ``{"switched": False, "reason"}`` where there is no floor (nothing then says which CAD
    surface the cameras should have seen)."""
    floor_points = read_points(Path(scaled_dir) / "cloud_floor.ply")
    near = _downsample(floor_points, conf["basin_floor_points"], conf["seed"])
    floor = fit_floor(near, T_obj2world[:3, 3], cams["frames"], floor_conf)
    if isinstance(floor, str):
        return {"switched": False, "reason": floor}
    cloud = _downsample(cloud, conf["icp_max_points"], conf["seed"])
    mesh = cad.load_mesh(conf["coat_m"])
    samples, faces = trimesh.sample.sample_surface(mesh, conf["icp_samples"], seed=conf["seed"])
    return basins.search(
        T_obj2world, samples, mesh.face_normals[faces], cad.load_mesh().vertices,
        cad.symmetry_transforms(), cloud, floor.near, floor.centres, floor.plane, size, conf,
    )  # fmt: skip


def _icp(
    poses: np.ndarray, R_ref: np.ndarray, cad: CadModel, cloud: np.ndarray, conf: dict, result: dict
):
    """ICP of ``poses`` against the scaled object ``cloud``; None (the reason in ``result``)
    where the cloud is too small. With ``icp_group_m`` and ``icp_group_deg`` set, starts
    within those of each other (aligned by symmetry to ``R_ref``) share one ICP, whose result
    each of them takes (:func:`poseidon.aggregate.icp.group_starts`); with ``icp_probe_points``
    and ``icp_probe_rounds`` the leaders first probe a thinned cloud and are regrouped."""
    if len(cloud) < conf["min_cloud_points"]:
        result["icp_skipped"] = f"object cloud has {len(cloud)} points"
        return None
    cloud = _downsample(cloud, conf["icp_max_points"], conf["seed"])
    mesh = cad.load_mesh(conf["coat_m"])  # the cloud is of the encrusted object
    samples, faces = trimesh.sample.sample_surface(mesh, conf["icp_samples"], seed=conf["seed"])
    axes = cad.symmetries.get("symmetries_continuous", [])

    def align(P: np.ndarray) -> np.ndarray:
        return align_poses(P, R_ref, cad.symmetries)

    refined = refine_poses(poses, samples, mesh.face_normals[faces], cloud, axes, conf, align)
    result["icp_runs"] = refined.runs
    result["icp_probe_runs"] = refined.probe_runs
    return refined


def run(
    *,
    hypotheses: Path,
    scale: Path,
    scaled: Path,
    pose: Path,
    cad: dict | CadModel,
    masks: Path | None = None,
    masks_dir: Path | None = None,
    conf: dict | None = None,
) -> dict:
    """The refine_pose stage: ICP of every scale inlier (``hypotheses``, ``scale``: scale.json,
    ``scaled``: the scaled cameras and clouds), then symmetry-aware averaging, to ``pose``
    (pose.json); returns its content. ``cad`` is the object's CAD model or its reference
    (:func:`poseidon.inputs.cad.cad_for`); ``masks`` (masks.json next to ``masks_dir``) let
    the masks veto a switch of rotation mode (:func:`mode_vetoed`).

    The ICP results that explain the cloud best are averaged
    (:func:`poseidon.aggregate.icp.refine_poses`); the average of the monocular poses alone is
    kept as ``T_obj2world_monocular``, and every scale inlier's poses, aligned to the final
    rotation, under ``hypotheses`` (burial reads them for its evidence).
    """
    conf = merge_conf(default_conf, conf, "refine_pose")
    cad = cad_for(cad)
    scaled_dir = Path(scaled)
    hyps, sc = read_json(hypotheses), read_json(scale)
    cams = read_json(scaled_dir / "cameras.json")
    result = {
        "units": "m", "stage": "refine_pose", "icp": bool(conf["icp"]), "coat_m": conf["coat_m"]
    }  # fmt: skip
    status = upstream_status(sc)
    poses = []
    if status == "ok":
        for stem, j in sc["inliers"]:
            h = hyps["frames"][stem][j]
            T_c2w = np.asarray(cams["frames"][stem]["T_cam2world"], dtype=float)
            poses.append(T_c2w @ make_T(h["R"], h["t"]))
        if not poses:
            status = "refine_pose: no inlier hypotheses"
    if status == "ok":
        mono = np.asarray(poses)
        votes = rank_votes(sc["inliers"]) if conf["rank_votes"] else None
        thr = conf["rotation_threshold_rad"]
        T_mono, fit, _ = average_poses(mono, cad.symmetries, thr, votes)
        used, sized = np.ones(len(mono), bool), None
        cloud = read_points(scaled_dir / "cloud_object.ply")
        refined = _icp(mono, T_mono[:3, :3], cad, cloud, conf, result) if conf["icp"] else None
        T_obj2world, candidates = T_mono, mono
        if refined is not None:
            used = refined.kept

            def average(used):
                w = None if votes is None else votes[used]
                return average_poses(refined.poses[used], cad.symmetries, thr, w)

            T_obj2world, fit, _ = average(used)
            mode = better_mode(
                refined.poses, refined.costs, used, T_obj2world[:3, :3], cad.symmetries, thr,
                conf["icp_mode_margin"], conf["icp_mode_min"],
            )  # fmt: skip
            result["icp_mode_vetoed"] = False
            if mode is not None:
                T_switched, fit_switched, _ = average(mode)
                if masks is not None and masks_dir is not None and conf["icp_mode_iou_ratio"] > 0:
                    silhouettes = mode_silhouettes(
                        T_obj2world, T_switched, cad, scaled_dir, cams["frames"], masks,
                        masks_dir,
                    )  # fmt: skip
                    result["icp_mode_silhouette_iou"] = silhouettes
                    result["icp_mode_vetoed"] = mode_vetoed(silhouettes, conf["icp_mode_iou_ratio"])
                if not result["icp_mode_vetoed"]:
                    used, T_obj2world, fit = mode, T_switched, fit_switched
            result["icp_mode_switched"] = mode is not None and not result["icp_mode_vetoed"]
            candidates = refined.poses
            if conf["basin_search"]:
                sized = sizing(T_obj2world, cad, cloud, True, conf)
                search = {"switched": False, "reason": f"no size in the cloud: {sized['reason']}"}
                if sized["applied"]:
                    search = basin_search(
                        T_obj2world, cad, cloud, sized["ratio"], scaled_dir, cams, conf
                    )
                result["basin_search"] = search
                T_new = search.pop("T_obj2world", None)
                if T_new is not None:
                    candidates = (T_new @ invert(T_obj2world))[None] @ candidates
                    T_obj2world, sized = T_new, None
            result.update(
                {
                    "icp_kept": int(used.sum()),
                    "icp_cost_best_m2": float(refined.costs.min()),
                    "icp_median_rmse_m": _finite_median(refined.rmse),
                    "icp_axial_locked": int(np.sum(refined.axial_undone > 0)),
                    "icp_axial_undone_median_m": float(np.median(refined.axial_undone)),
                }
            )
        inliers = np.zeros(len(mono), bool)
        inliers[np.flatnonzero(used)[fit.inliers]] = True
        aligned = align_poses(candidates, T_obj2world[:3, :3], cad.symmetries)
        aligned_mono = align_poses(mono, T_obj2world[:3, :3], cad.symmetries)
        t_mean = T_obj2world[:3, 3]
        if sized is None:
            sized = sizing(T_obj2world, cad, cloud, refined is not None, conf)

        def in_camera(T_cam2world):
            T_cam2world = np.asarray(T_cam2world)
            if sized["applied"]:
                return sized_in(T_obj2world, T_cam2world, sized["ratio"], sized["R"], sized["t"])
            return invert(T_cam2world) @ T_obj2world

        result.update(
            {
                "T_obj2world": T_obj2world,
                "T_obj2world_monocular": T_mono,
                "n_hypotheses": len(mono),
                "n_inliers": int(inliers.sum()),
                "inlier_fraction": float(inliers.mean()),
                "rotation_spread_rad": float(np.median(fit.errors[fit.inliers])),
                "translation_spread_m": float(
                    np.median(np.linalg.norm(aligned[inliers, :3, 3] - t_mean, axis=1))
                ),
                "hypotheses": [
                    {
                        "key": key,
                        "inlier": bool(ok),
                        "fit": hyps["frames"][key[0]][key[1]].get("fit"),
                        "T_monocular": Tm,
                        "T_refined": None if refined is None else Tr,
                    }
                    for key, ok, Tm, Tr in zip(
                        sc["inliers"], inliers, aligned_mono, aligned, strict=True
                    )
                ],
                "size_correction": sized,
                "frames": {
                    stem: {"T_obj2cam": in_camera(c["T_cam2world"])}
                    for stem, c in cams["frames"].items()
                },
            }
        )
    result["status"] = status
    write_json(pose, result)
    print(f"status {status}", file=sys.stderr)
    return result
