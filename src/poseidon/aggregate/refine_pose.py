"""Multiview aggregation stages (paper 3.9): scale, refine_pose, and what they read and write.

Every stage writes its files even when the object cannot be processed, with a ``status``
that is ``"ok"`` or says why not; a later stage passes an upstream failure on. So one
object that fails never keeps the dive's table from being made.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from poseidon.aggregate.evidence import scale_spread
from poseidon.aggregate.icp import refine_poses
from poseidon.aggregate.rotation_avg import align_poses, average_poses
from poseidon.aggregate.scale import ransac_scale
from poseidon.core.io import read_json, upstream_status, write_json
from poseidon.geometry.transforms import invert, make_T
from poseidon.inputs.cad import CadModel, load_registry, model_from_mesh
from poseidon.reconstruct.segment_cloud import read_ply, write_ply

SCALE_CONF = {"threshold_m": 0.15, "iterations": 2000, "min_frames": 3, "seed": 0}
REFINE_CONF = {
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
    "rotation_threshold_rad": 0.2,
    "seed": 0,
}


def cad_for(ref: dict) -> CadModel:
    """The CAD model of ``ref`` (``cad_model``, ``cad_path``, optional ``registry``): its
    registry entry, or the bare mesh it names."""
    registry = load_registry(ref.get("registry"))
    if ref["cad_model"] in registry:
        return registry[ref["cad_model"]]
    return model_from_mesh(ref["cad_path"])


def read_points(path: str | Path) -> np.ndarray:
    """Points (N, 3) of a PLY point cloud, as floats; empty for an empty cloud."""
    return read_ply(path).points.astype(float)


def _scale_cloud(src: Path, dst: Path, s: float) -> None:
    pc = read_ply(src)
    pc.points = pc.points * np.float32(s)
    write_ply(dst, pc, [f"scaled by {s:.9g} to meters"])


def hypothesis_arrays(hyps: dict, cams: dict) -> tuple[list, np.ndarray, np.ndarray]:
    """(keys, a, b) for every hypothesis of a registered frame, in meters and unscaled units.

    ``a = R_cam2world t_obj2cam`` and ``b`` = the unscaled camera centre (see scale.py).
    """
    keys, a, b = [], [], []
    for stem, frame_hyps in hyps.get("frames", {}).items():
        cam = cams["frames"].get(stem)
        if cam is None:
            continue
        T = np.asarray(cam["T_cam2world"], dtype=float)
        for j, h in enumerate(frame_hyps):
            keys.append([stem, j])
            a.append(T[:3, :3] @ np.asarray(h["t"], dtype=float).reshape(3))
            b.append(T[:3, 3])
    return keys, np.asarray(a).reshape(-1, 3), np.asarray(b).reshape(-1, 3)


def scaled_cameras(cams: dict, s: float) -> dict:
    """cameras.json with camera translations multiplied by ``s`` (now in meters)."""
    out = {**cams, "units": "m", "scale": s, "frames": {}}
    for stem, cam in cams["frames"].items():
        T = np.asarray(cam["T_cam2world"], dtype=float).copy()
        T[:3, 3] *= s
        out["frames"][stem] = {**cam, "T_cam2world": T}
    return out


def run_scale(
    hypotheses: Path,
    cameras: Path,
    clouds: dict[str, Path],
    out_json: Path,
    out_dir: Path,
    conf: dict | None = None,
    segmentation: Path | None = None,
) -> dict:
    """The scale stage: write ``scale.json`` and ``scaled/`` (cameras.json and clouds).

    ``segmentation`` is the clouds' cloud_segmentation.json: a dense or segment_cloud failure
    recorded there reaches the object's row even where the masks (and so the hypotheses) were
    made without the cloud."""
    conf = {**SCALE_CONF, **(conf or {})}
    hyps, cams = read_json(hypotheses), read_json(cameras)
    result = {"units": "m", "stage": "scale", "threshold_m": conf["threshold_m"]}
    status = upstream_status(cams, *([read_json(segmentation)] if segmentation else []), hyps)
    keys, a, b = hypothesis_arrays(hyps, cams)
    n_frames = len({k[0] for k in keys})
    if status == "ok" and n_frames < conf["min_frames"]:
        status = f"scale: only {n_frames} registered frame(s) with hypotheses"
    s = float("nan")
    if status == "ok":
        try:
            fit = ransac_scale(a, b, conf["threshold_m"], conf["iterations"], conf["seed"])
        except ValueError as exc:
            status = f"scale: {exc}"
        else:
            s = fit.s
            inlier_frames = [k[0] for k, ok in zip(keys, fit.inliers, strict=True) if ok]
            result.update(
                {
                    "inliers": [k for k, ok in zip(keys, fit.inliers, strict=True) if ok],
                    "n_inlier_frames": len(set(inlier_frames)),
                    "n_frames": n_frames,
                    "s_rel_std": scale_spread(
                        a[fit.inliers], b[fit.inliers], inlier_frames, seed=conf["seed"]
                    ),
                    "n_hypotheses": len(keys),
                    "n_inliers": int(fit.inliers.sum()),
                    "inlier_fraction": float(fit.inliers.mean()),
                    "centre_world": fit.centre,
                    "residual_median_m": float(np.median(fit.residuals[fit.inliers])),
                }
            )
    result.update({"status": status, "s": s if np.isfinite(s) else None})
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    factor = s if np.isfinite(s) else 1.0
    scaled = scaled_cameras(cams, factor)
    scaled["status"] = status
    write_json(out_dir / "cameras.json", scaled)
    for name, src in clouds.items():
        _scale_cloud(Path(src), out_dir / f"{name}.ply", factor)
    write_json(out_json, result)
    return result


def _downsample(points: np.ndarray, n_max: int, seed: int) -> np.ndarray:
    if len(points) <= n_max:
        return points
    return points[np.random.default_rng(seed).choice(len(points), n_max, replace=False)]


def _finite_median(values: np.ndarray) -> float | None:
    """Median of the finite values (an ICP that stopped at once has no RMSE); None if none."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if len(v) else None


def _icp(poses: np.ndarray, cad: CadModel, scaled_dir: Path, conf: dict, result: dict):
    """ICP of ``poses`` against the scaled object cloud; None (the reason in ``result``)
    where the cloud is too small."""
    cloud = read_points(Path(scaled_dir) / "cloud_object.ply")
    if len(cloud) < conf["min_cloud_points"]:
        result["icp_skipped"] = f"object cloud has {len(cloud)} points"
        return None
    cloud = _downsample(cloud, conf["icp_max_points"], conf["seed"])
    mesh = cad.load_mesh()
    samples, faces = trimesh.sample.sample_surface(mesh, conf["icp_samples"], seed=conf["seed"])
    axes = cad.symmetries.get("symmetries_continuous", [])
    return refine_poses(poses, samples, mesh.face_normals[faces], cloud, axes, conf)


def run_refine(
    hypotheses: Path,
    scale_json: Path,
    scaled_dir: Path,
    cad: CadModel,
    out_json: Path,
    conf: dict | None = None,
) -> dict:
    """The refine_pose stage: ICP of every scale inlier, then symmetry-aware averaging.

    The ICP results that explain the cloud best are averaged (see
    :func:`poseidon.icp.refine_poses`); the average of the monocular poses alone is kept as
    ``T_obj2world_monocular``, and every scale inlier's poses, aligned to the final
    rotation, under ``hypotheses`` (burial reads them for its evidence).
    """
    conf = {**REFINE_CONF, **(conf or {})}
    hyps, sc = read_json(hypotheses), read_json(scale_json)
    cams = read_json(Path(scaled_dir) / "cameras.json")
    result = {"units": "m", "stage": "refine_pose", "icp": bool(conf["icp"])}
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
        T_mono, fit, _ = average_poses(mono, cad.symmetries, conf["rotation_threshold_rad"])
        used = np.ones(len(mono), bool)
        refined = _icp(mono, cad, scaled_dir, conf, result) if conf["icp"] else None
        T_obj2world, candidates = T_mono, mono
        if refined is not None:
            used = refined.kept
            T_obj2world, fit, _ = average_poses(
                refined.poses[used], cad.symmetries, conf["rotation_threshold_rad"]
            )
            candidates = refined.poses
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
                "frames": {
                    stem: {"T_obj2cam": invert(np.asarray(c["T_cam2world"])) @ T_obj2world}
                    for stem, c in cams["frames"].items()
                },
            }
        )
    result["status"] = status
    write_json(out_json, result)
    return result
