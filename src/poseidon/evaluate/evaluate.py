"""The evaluate stage: an object's poses and burial depth scored against its gt.json.

Every labelled frame is one instance (as in the paper's section 4); a frame with no
estimate counts as wrong. Per-frame errors are kept so dive tables can pool instances.
Projections use the labelled K, as BOP does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from poseidon.aggregate.measures import oriented_height
from poseidon.core.config import merge_conf
from poseidon.core.io import read_json, write_json
from poseidon.evaluate import bop as ev
from poseidon.geometry.render import Renderer
from poseidon.geometry.transforms import make_T
from poseidon.inputs.cad import CadModel, cad_for

NAN_VSD = [float("nan")] * len(ev.VSD_TAU_FRACTIONS)


class PoseScorer:
    """MSSD, MSPD and VSD of estimated ``T_obj2cam`` against labels for one object."""

    def __init__(self, cad: CadModel, K: np.ndarray, width: int, height: int, vsd: bool = True):
        self.mesh = cad.load_mesh()
        self.pts = np.asarray(self.mesh.vertices)
        self.syms = cad.symmetry_transforms(max_step_rad=2 * ev.BOP_MAX_SYM_DISC_STEP)
        self.diameter = cad.diameter_bop_m
        self.K = np.asarray(K, dtype=float)
        self.width, self.height = int(width), int(height)
        self.renderer = Renderer(self.width, self.height) if vsd else None
        self._reference = (None, None)

    def reference(self, T_gt: np.ndarray, T_floor2cam) -> tuple[np.ndarray, np.ndarray]:
        """VSD's labelled and test depths of one frame, rendered once for all its estimates."""
        key = (T_gt.tobytes(), None if T_floor2cam is None else T_floor2cam.tobytes())
        if self._reference[0] != key:
            ref = ev.vsd_reference(
                self.renderer, self.mesh, T_gt, self.K, self.width, self.height, T_floor2cam
            )
            self._reference = (key, ref)
        return self._reference[1]

    def vsd(self, T_est: np.ndarray, T_gt: np.ndarray, T_floor2cam=None) -> list[float]:
        """VSD of one estimate (one error per tau), against the frame's reference depths."""
        return ev.vsd_from_poses(
            self.renderer,
            self.mesh,
            T_est,
            T_gt,
            self.K,
            self.width,
            self.height,
            self.diameter,
            T_floor2cam,
            reference=self.reference(np.asarray(T_gt, float), T_floor2cam),
        )

    def errors(self, T_est: np.ndarray | None, T_gt: np.ndarray, T_floor2cam=None) -> dict:
        """MSSD, MSPD and (with a renderer) VSD of one estimate; ``T_est`` None: missing."""
        if T_est is None:
            return {"mssd_m": float("inf"), "mspd_px": float("inf"), "vsd": NAN_VSD}
        R_e, t_e, R_g, t_g = T_est[:3, :3], T_est[:3, 3], T_gt[:3, :3], T_gt[:3, 3]
        out = {
            "mssd_m": ev.mssd(R_e, t_e, R_g, t_g, self.pts, self.syms),
            "mspd_px": ev.mspd(R_e, t_e, R_g, t_g, self.K, self.pts, self.syms),
        }
        if self.renderer is not None:
            out["vsd"] = self.vsd(T_est, T_gt, T_floor2cam)
        return out

    def summary(self, per_frame: list[dict]) -> dict:
        """The three average recalls over the instances of ``per_frame``."""
        out = {
            "n_instances": len(per_frame),
            "ar_mssd": ev.ar_mssd([e["mssd_m"] for e in per_frame], self.diameter),
            "ar_mspd": ev.ar_mspd([e["mspd_px"] for e in per_frame], self.width),
        }
        if self.renderer is not None:
            out["ar_vsd"] = ev.ar_vsd(np.array([e["vsd"] for e in per_frame]))
        return out


def image_size(gt: dict, cams: dict) -> tuple[int, int]:
    """(width, height) the scores use: gt.json's, else the undistorted frames' (cameras.json),
    else twice the labelled principal point."""
    K = np.asarray(gt["K"], dtype=float)
    any_cam = next(iter(cams.get("frames", {}).values()), {})
    width = int(gt.get("width") or any_cam.get("width") or round(2 * K[0, 2]))
    height = int(gt.get("height") or any_cam.get("height") or round(2 * K[1, 2]))
    return width, height


def _gt_frames(gt: dict):
    for stem, entry in sorted(gt["frames"].items()):
        T_floor = entry.get("T_floor2cam")
        yield stem, np.asarray(entry["T_obj2cam"]), None if T_floor is None else np.asarray(T_floor)


def frame_hypotheses(scorer: PoseScorer, T_gt, T_floor, frame: list[dict]) -> tuple[dict, dict]:
    """Errors of a frame's top-1 and of its best (lowest MSSD) monocular hypothesis. MSPD and
    VSD, the costly two, are computed for those two only."""
    poses = [make_T(h["R"], h["t"]) for h in frame]
    if not poses:
        missing = scorer.errors(None, T_gt)
        return missing, missing
    R_g, t_g = T_gt[:3, :3], T_gt[:3, 3]
    mssd = [ev.mssd(T[:3, :3], T[:3, 3], R_g, t_g, scorer.pts, scorer.syms) for T in poses]
    k_best = int(np.argmin(mssd))
    top = scorer.errors(poses[0], T_gt, T_floor)
    return top, top if k_best == 0 else scorer.errors(poses[k_best], T_gt, T_floor)


def score_poses(scorer: PoseScorer, gt: dict, hyps: dict, pose: dict) -> tuple[dict, dict]:
    """The monocular hypotheses (top-1 and best-of-H recalls) and the final poses, frame by
    frame, so that each frame's reference depths are rendered once."""
    top1, best, final = [], [], []
    frames = pose.get("frames", {}) if pose.get("status") == "ok" else {}
    for stem, T_gt, T_floor in _gt_frames(gt):
        top, good = frame_hypotheses(scorer, T_gt, T_floor, hyps.get("frames", {}).get(stem) or [])
        top1.append(top)
        best.append(good)
        T = frames.get(stem, {}).get("T_obj2cam")
        T = None if T is None else np.asarray(T)
        final.append({"stem": stem, **scorer.errors(T, T_gt, T_floor)})
    monocular = {"top1": scorer.summary(top1), "best_of_h": scorer.summary(best), "per_frame": top1}
    return monocular, {**scorer.summary(final), "per_frame": final}


default_conf = {"vsd": True}


def run(
    *,
    gt: Path,
    pose: Path,
    burial: Path,
    hypotheses: Path,
    cameras: Path,
    metrics: Path,
    cad: dict | CadModel,
    conf: dict | None = None,
) -> dict:
    """The evaluate stage: the object's monocular ``hypotheses``, final ``pose`` and
    ``burial`` scored against its labels (``gt``: gt.json) into ``metrics`` (metrics.json);
    returns its content."""
    conf = merge_conf(default_conf, conf, "evaluate")
    cad = cad_for(cad)
    out_json = metrics
    gt, pose, burial = read_json(gt), read_json(pose), read_json(burial)
    hyps, cams = read_json(hypotheses), read_json(cameras)
    K = np.asarray(gt["K"], dtype=float)
    width, height = image_size(gt, cams)
    scorer = PoseScorer(cad, K, width, height, conf["vsd"])
    monocular, multiview = score_poses(scorer, gt, hyps, pose)
    result = {
        "units": "m",
        "stage": "evaluate",
        "cad_model": cad.name,
        "status": burial.get("status", "ok"),
        "monocular": monocular,
        "multiview": multiview,
    }
    gt_depth = gt.get("burial_depth_m")
    if gt_depth is not None and burial.get("status") == "ok":
        gt_height = gt.get("oriented_height_m")
        if gt_height is None and "T_obj2floor" in gt:
            gt_height = oriented_height(scorer.pts, np.asarray(gt["T_obj2floor"]))
        errs = ev.burial_errors(
            burial["burial_depth_m"], gt_depth, burial["oriented_height_m"], gt_height or np.nan
        )
        result["burial"] = {
            "depth_est_m": burial["burial_depth_m"],
            "depth_gt_m": gt_depth,
            "depth_error_m": float(errs.depth_error),
            "ratio_error": float(errs.ratio_error),
        }
    elif gt_depth is not None:
        result["burial"] = {"depth_gt_m": gt_depth, "depth_error_m": None, "ratio_error": None}
    if scorer.renderer is not None:
        scorer.renderer.close()
    write_json(out_json, result)
    return result
