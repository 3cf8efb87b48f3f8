"""The burial stage (paper 3.10): seafloor plane, burial depth and how far to trust it.

The floor is a plane fitted to the floor cloud around the object
(:func:`poseidon.aggregate.floor.fit_floor`). The floor frame has its origin on the plane below
the object and +z along that normal; the burial depth is how far the lowest point of the posed
CAD model lies below z = 0.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import trimesh

from poseidon.aggregate.confidence import CONFIDENCE_CONF, score
from poseidon.aggregate.evidence import burial_evidence, upright_slenderness
from poseidon.aggregate.floor import FLOOR_CONF, fit_floor
from poseidon.aggregate.measures import (
    burial_depth,
    burial_measures,
    object_in_floor,
    oriented_height,
    sized_in,
)
from poseidon.aggregate.silhouette import silhouette_fit
from poseidon.core.config import merge_conf
from poseidon.core.io import read_json, upstream_status, write_json
from poseidon.core.ply import read_points
from poseidon.geometry.plane import floor_frame
from poseidon.geometry.transforms import invert
from poseidon.inputs.cad import CadModel, cad_for
from poseidon.reconstruct.segment_cloud import load_masks

default_conf = {
    **FLOOR_CONF,
    "min_frames": 3,
    "support_tol_m": 0.02,
    "bootstrap": 200,
    "interval_z": 1.645,
    "confidence": CONFIDENCE_CONF,
}


def depth_sigma(bootstrap_std: float, predicted_error: float) -> float:
    """Standard deviation of a burial depth (m): the frame-bootstrap spread of its inlier
    hypotheses and the calibrated predicted error, read as the mean |error| of a normal
    (sigma = mean |error| * sqrt(pi / 2)); the bootstrap alone misses the systematic errors
    (scale, plane, a wrong ICP basin) that every hypothesis shares."""
    return float(np.hypot(bootstrap_std, predicted_error * np.sqrt(np.pi / 2)))


def depth_interval(depth: float, sigma: float, z: float) -> list[float]:
    """``depth -+ z sigma``, the lower end no less than 0 (no object is buried less)."""
    return [max(0.0, depth - z * sigma), depth + z * sigma]


def run(
    *,
    pose: Path,
    scale: Path,
    scaled: Path,
    cameras: Path,
    burial: Path,
    cad: dict | CadModel,
    masks: Path,
    masks_dir: Path,
    conf: dict | None = None,
) -> dict:
    """The burial stage: the plane of the floor around the object (``scaled``: the scaled
    clouds and cameras), the burial measures of the posed CAD (``pose``), the evidence and
    confidence, to ``burial`` (burial.json); returns its content. ``cameras`` is the unscaled
    cameras.json (registered and failed frames), ``scale`` the scale.json, ``masks`` the
    masks.json next to ``masks_dir`` (the silhouette evidence)."""
    conf = merge_conf(default_conf, conf, "burial")
    cad = cad_for(cad)
    pose_json, scaled_dir, out_json = pose, scaled, burial
    pose, sc, cams = read_json(pose_json), read_json(scale), read_json(cameras)
    scaled = read_json(f"{scaled_dir}/cameras.json")
    result = {"units": "m", "stage": "burial", "cad_model": cad.name}
    n_reg = len(cams.get("frames", {}))
    n_all = n_reg + len(cams.get("failed", []))
    result["frames_registered"] = n_reg
    status = upstream_status(cams, sc, pose)
    if status == "ok" and n_reg < conf["min_frames"]:
        status = f"burial: too few registered frames ({n_reg})"
    plane = None
    if status == "ok":
        T_obj2world = np.asarray(pose["T_obj2world"], dtype=float)
        centre = T_obj2world[:3, 3]
        floor = fit_floor(
            read_points(f"{scaled_dir}/cloud_floor.ply"), centre, scaled["frames"], conf
        )
        if isinstance(floor, str):
            status = f"burial: {floor}"
        else:
            plane, near, centres = floor.plane, floor.near, floor.centres
    if plane is not None:
        T_floor2world = floor_frame(plane, centre)
        T_rigid = object_in_floor(T_obj2world, T_floor2world)
        mesh = cad.load_mesh()
        verts = np.asarray(mesh.vertices)
        rigid_depth = burial_depth(verts, T_rigid)
        plane_fraction = float(plane.inliers.mean())
        # the cloud is weighed against the CAD as ICP fitted it, grown by the crust; the
        # measures are the bare CAD's
        coat = cad.load_mesh(pose.get("coat_m", 0.0))
        surface, _ = trimesh.sample.sample_surface(coat, 3000, seed=conf["seed"])
        cloud_object = read_points(f"{scaled_dir}/cloud_object.ply")
        sized = pose.get("size_correction") or {"applied": False, "ratio": None}
        evidence = burial_evidence(
            verts,
            coat,
            surface,
            pose,
            sc,
            T_floor2world,
            near[plane.inliers],
            cloud_object,
            centres,
            rigid_depth,
            oriented_height(verts, T_rigid),
            sized["ratio"],
            conf,
        )
        T_obj2floor = T_rigid
        if sized["applied"]:
            T_obj2floor = sized_in(
                T_obj2world, T_floor2world, sized["ratio"], sized["R"], sized["t"]
            )
        measures = burial_measures(mesh, T_obj2floor)
        result.update(measures)
        sizing = {k: sized.get(k) for k in ("applied", "ratio")}
        sizing["reason"] = sized.get("reason", "pose.json has no size correction")
        sizing["fit"] = (sized.get("fit") or {}).get("fit")
        sizing["burial_depth_rigid_m"] = rigid_depth
        bare, _ = trimesh.sample.sample_surface(mesh, 3000, seed=conf["seed"])
        shown = load_masks(masks, masks_dir, scaled["frames"])
        fit = silhouette_fit(
            bare,
            {
                "silhouette_iou": T_obj2world,
                "silhouette_iou_monocular": pose.get("T_obj2world_monocular", T_obj2world),
            },
            T_floor2world,
            scaled["frames"],
            shown,
        )
        evidence.update(
            **fit,
            **upright_slenderness(verts, T_obj2floor),
            frames_registered_fraction=n_reg / max(n_all, 1),
            plane_rmse_m=plane.rmse,
            plane_inlier_fraction=plane_fraction,
        )
        trust = score(evidence, conf["confidence"])
        if not evidence["icp_refined"]:
            print(
                "warning: the pose is not refined by ICP (refine_pose.icp: false); the "
                "low_confidence flag is calibrated with ICP on and can miss failures "
                "without it (README: How far to trust a depth)",
                file=sys.stderr,
            )
        sigma = depth_sigma(evidence["depth_bootstrap_std_m"], trust["predicted_error_m"])
        result.update(
            {
                "T_floor2world": T_floor2world,
                "T_obj2floor": T_obj2floor,
                "size_correction": sizing,
                "plane": {
                    "normal": plane.normal,
                    "d": plane.d,
                    "rmse_m": plane.rmse,
                    "inlier_fraction": plane_fraction,
                    "n_points": int(len(plane.inliers)),
                },
                "frames": {
                    stem: {"T_floor2cam": invert(np.asarray(c["T_cam2world"])) @ T_floor2world}
                    for stem, c in scaled["frames"].items()
                },
                "burial_depth_sigma_m": sigma,
                "burial_depth_interval_m": depth_interval(
                    measures["burial_depth_m"], sigma, conf["interval_z"]
                ),
                "evidence": evidence,
                **trust,
            }
        )
    else:
        result.update(confidence=None, low_confidence=True)
    result["status"] = status
    write_json(out_json, result)
    print(f"status {result['status']}, depth {result.get('burial_depth_m')}", file=sys.stderr)
    return result
