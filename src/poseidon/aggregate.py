"""Multiview aggregation stages (paper 3.9): scale, refine_pose, and what they read and write.

Every stage writes its files even when the object cannot be processed, with a ``status``
that is ``"ok"`` or says why not; a later stage passes an upstream failure on. So one
object that fails never keeps the dive's table from being made.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from poseidon.cad import CadModel, load_registry, model_from_mesh
from poseidon.cloud import read_ply, write_ply
from poseidon.icp import trimmed_icp
from poseidon.io import read_json, upstream_status, write_json
from poseidon.rotation_avg import average_poses
from poseidon.scale import ransac_scale
from poseidon.transforms import invert, make_T

SCALE_CONF = {"threshold_m": 0.15, "iterations": 2000, "min_frames": 3, "seed": 0}
REFINE_CONF = {
    "icp": True,
    "icp_t_std": 2.0,
    "icp_rounds": 10,
    "icp_samples": 4000,
    "icp_max_points": 5000,
    "min_cloud_points": 50,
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
) -> dict:
    """The scale stage: write ``scale.json`` and ``scaled/`` (cameras.json and clouds)."""
    conf = {**SCALE_CONF, **(conf or {})}
    hyps, cams = read_json(hypotheses), read_json(cameras)
    result = {"units": "m", "stage": "scale", "threshold_m": conf["threshold_m"]}
    status = upstream_status(cams, hyps)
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
            result.update(
                {
                    "inliers": [k for k, ok in zip(keys, fit.inliers, strict=True) if ok],
                    "n_hypotheses": len(keys),
                    "n_inliers": int(fit.inliers.sum()),
                    "inlier_fraction": float(fit.inliers.mean()),
                    "centre_world": fit.centre,
                    "residual_median_m": float(np.median(fit.residuals[fit.inliers])),
                }
            )
    result.update({"status": status, "s": s})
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


def run_refine(
    hypotheses: Path,
    scale_json: Path,
    scaled_dir: Path,
    cad: CadModel,
    out_json: Path,
    conf: dict | None = None,
) -> dict:
    """The refine_pose stage: ICP of every scale inlier, then symmetry-aware averaging."""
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
    icp_stats = []
    if status == "ok" and conf["icp"]:
        cloud = read_points(Path(scaled_dir) / "cloud_object.ply")
        if len(cloud) < conf["min_cloud_points"]:
            result["icp_skipped"] = f"object cloud has {len(cloud)} points"
        else:
            cloud = _downsample(cloud, conf["icp_max_points"], conf["seed"])
            samples, _ = trimesh.sample.sample_surface(
                cad.load_mesh(), conf["icp_samples"], seed=conf["seed"]
            )
            refined = []
            for T in poses:
                r = trimmed_icp(T, samples, cloud, conf["icp_t_std"], conf["icp_rounds"])
                refined.append(r.T_obj2world)
                icp_stats.append({"rmse_m": r.rmse, "fitness": r.fitness, "rounds": r.rounds})
            poses = refined
    if status == "ok":
        T_obj2world, fit, aligned = average_poses(
            np.asarray(poses), cad.symmetries, conf["rotation_threshold_rad"]
        )
        t_mean = T_obj2world[:3, 3]
        result.update(
            {
                "T_obj2world": T_obj2world,
                "n_hypotheses": len(aligned),
                "n_inliers": int(fit.inliers.sum()),
                "inlier_fraction": float(fit.inliers.mean()),
                "rotation_spread_rad": float(np.median(fit.errors[fit.inliers])),
                "translation_spread_m": float(
                    np.median(np.linalg.norm(aligned[fit.inliers, :3, 3] - t_mean, axis=1))
                ),
                "frames": {
                    stem: {"T_obj2cam": invert(np.asarray(c["T_cam2world"])) @ T_obj2world}
                    for stem, c in cams["frames"].items()
                },
            }
        )
        if icp_stats:
            result["icp_median_rmse_m"] = float(np.median([x["rmse_m"] for x in icp_stats]))
    result["status"] = status
    write_json(out_json, result)
    return result
