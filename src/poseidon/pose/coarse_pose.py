"""Monocular coarse pose (FoundPose; paper section 3.8): H pose hypotheses per frame.

Per frame: crop the frame by its mask's box into the same kind of virtual camera the templates
were rendered in, describe the patches inside the mask, retrieve the H templates with the most
similar tf-idf bags of visual words, match patches to each template's by cyclic nearest
neighbours, lift the matches to 2D-3D correspondences through the template's depth, and solve
EPnP in RANSAC. A template whose matches give no pose still yields a hypothesis: its own pose,
moved into the query's crop camera (inliers 0), so that every frame has H of them.

Each pose is then fitted to the mask's outline (:class:`ContourRefiner`), which corrects what
the templates' 25-degree spacing leaves and is robust to the floor cutting the object, and the
hypotheses are ranked by that fit. Masks of real objects are fatter than the CAD
(encrustation, sediment, SAM's convex hull), so the mask is first eroded by ``mask_margin_m``
at the object's estimated range.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np
from threadpoolctl import threadpool_limits

from poseidon.core.config import merge_conf
from poseidon.core.io import read_image, read_json, upstream_status, write_json
from poseidon.pose.contour import ContourRefiner, query_outline
from poseidon.pose.crops import patch_centres_px, patch_valid, query_crop
from poseidon.pose.features import FeatureExtractor
from poseidon.pose.pnp import MIN_MATCHES, cosine, cyclic_matches, solve_pnp
from poseidon.pose.templates import TemplateSet, load_templates, make_extractor

default_conf = {
    # Pose hypotheses per frame = templates retrieved (paper: H = 5).
    "n_hypotheses": 5,
    # Best cyclic buddies kept per template (FoundPose: 300).
    "top_k_matches": 300,
    # EPnP-RANSAC iterations and inlier threshold in crop pixels (FoundPose: 400, 10 px).
    "ransac_iterations": 400,
    "ransac_threshold_px": 10.0,
    # Levenberg-Marquardt polish of each pose on its inliers (FoundPose does).
    "refine_lm": True,
    # Then fit each pose to the mask's outline (Gauss-Newton steps; 0: off), with this
    # scale of the robust weights in crop pixels; hypotheses are ranked by that fit.
    "contour_iterations": 8,
    "contour_sigma_px": 3.0,
    # Outline that faces down in the frame, within this angle (degrees; 0: none), is left
    # out of that fit: it is where the seafloor cuts a partly buried object.
    "floor_side_deg": 60.0,
    # The mask is eroded by this much (meters at the object) before cropping.
    "mask_margin_m": 0.02,
    # Frames whose mask has fewer pixels are listed as missing.
    "min_mask_px": 200,
}


def make_conf(conf: Mapping | None = None) -> dict:
    """``default_conf`` updated by ``conf``; unknown keys are refused."""
    return merge_conf(default_conf, conf, "coarse_pose")


def erode_margin(mask: np.ndarray, area_m2: float, margin_m: float) -> np.ndarray:
    """``mask`` eroded by ``margin_m`` at the range where an object of mean projected area
    ``area_m2`` covers as many pixels as the mask; never below a quarter of the mask."""
    area_px = float(mask.sum())
    if margin_m <= 0 or area_px == 0:
        return mask
    r = int(round(margin_m * np.sqrt(area_px / area_m2)))
    if r < 1:
        return mask
    eroded = cv2.erode(
        mask.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1,) * 2)
    )
    return eroded.astype(bool) if eroded.sum() >= area_px / 4 else mask


def template_pose_in_crop(tset: TemplateSet, template_id: int, K_crop: np.ndarray) -> np.ndarray:
    """The template's pose moved into another crop camera: same view, range scaled by the
    focal lengths, so the object fills the crop the same way (retrieval-only hypothesis)."""
    T = tset.T_obj2cam[template_id].copy()
    K_t = tset.K[template_id]
    z = T[2, 3] * K_crop[0, 0] / K_t[0, 0]
    # Keep the object centre on the same crop pixel.
    uv = K_t[:2, :2] @ (T[:2, 3] / T[2, 3]) + K_t[:2, 2]
    xy = (uv - K_crop[:2, 2]) / np.diag(K_crop)[:2]
    T[:3, 3] = [xy[0] * z, xy[1] * z, z]
    return T


def estimate_frame(
    image: np.ndarray,
    mask: np.ndarray,
    K: np.ndarray,
    tset: TemplateSet,
    extractor: FeatureExtractor,
    conf: Mapping | None = None,
    refiner: ContourRefiner | None = None,
) -> list[dict]:
    """H hypotheses for one frame, best first.

    ``image`` is RGB (H, W, 3) uint8, ``mask`` bool (H, W), ``K`` the frame's intrinsics.
    Each hypothesis: ``R`` (3x3), ``t`` (3,) meters (object to camera, the frame's camera),
    ``template_id``, ``score`` (tf-idf cosine), ``inliers``, ``inlier_ratio`` (of the
    matches), ``similarity`` (mean descriptor cosine of the inlier matches), and with a
    ``refiner`` ``fit`` (share of the mask's outline on the model's); ranked by fit, else
    by inliers (FoundPose), then score.
    """
    # Every product here is small: one BLAS thread is many times faster than several
    # fighting over two busy cores.
    with threadpool_limits(limits=1, user_api="blas"):
        return _estimate(image, mask, K, tset, extractor, make_conf(conf), refiner)


def _estimate(image, mask, K, tset, extractor, conf, refiner) -> list[dict]:
    tconf = tset.conf
    K = np.asarray(K, float)
    mask = erode_margin(mask, tset.meta["mean_area_m2"], conf["mask_margin_m"])
    crop = query_crop(image, mask, K, tconf["crop_size"], tconf["crop_rel_pad"])
    fmap = extractor.describe(crop.rgb[None], crop.mask[None])[0]
    valid = patch_valid(crop.mask)
    if valid.sum() < MIN_MATCHES:
        valid = patch_valid(cv2.dilate(crop.mask.astype(np.uint8), np.ones((7, 7))).astype(bool))
    q_desc = tset.pca.transform(fmap[valid])
    q_px = patch_centres_px(tconf["crop_size"])[valid]
    ids, scores = tset.tfidf.query(q_desc, conf["n_hypotheses"])
    targets = None if refiner is None else query_outline(crop, 3.0, conf["floor_side_deg"])
    R_back = crop.R_cam2crop.T
    hyps = []
    for tid, score in zip(ids, scores, strict=True):
        rows = tset.template_rows(int(tid))
        qi, ti = cyclic_matches(q_desc, q_px, tset.descriptors[rows], conf["top_k_matches"])
        sol = solve_pnp(tset.points_3d[rows][ti], q_px[qi], crop.K, conf)
        if sol is None:
            T = template_pose_in_crop(tset, int(tid), crop.K)
            n_in, sim = 0, 0.0
        else:
            R, t, inl = sol
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, t
            n_in = len(inl)
            sim = float(cosine(q_desc[qi[inl]], tset.descriptors[rows][ti[inl]]).mean())
        hyp = {
            "template_id": int(tid),
            "score": float(score),
            "inliers": int(n_in),
            "inlier_ratio": float(n_in / max(len(qi), 1)),
            "similarity": sim,
        }
        if refiner is not None and conf["contour_iterations"] > 0:
            T, hyp["fit"] = refiner.refine(
                T, crop.K, targets, conf["contour_iterations"], conf["contour_sigma_px"]
            )
        hyps.append({"R": R_back @ T[:3, :3], "t": R_back @ T[:3, 3], **hyp})
    hyps.sort(key=lambda h: (-h.get("fit", 0.0), -h["inliers"], -h["score"]))
    return hyps


def make_refiner(tset: TemplateSet, conf: Mapping | None = None) -> ContourRefiner | None:
    """The contour refiner of ``tset``'s CAD model, or None when ``conf`` turns it off."""
    if make_conf(conf)["contour_iterations"] <= 0:
        return None
    return ContourRefiner(tset.load_mesh(), tset.conf["crop_size"])


def _json_hyp(h: dict) -> dict:
    return {
        **h,
        "R": [[round(float(x), 8) for x in row] for row in h["R"]],
        "t": [round(float(x), 6) for x in h["t"]],
        "score": round(h["score"], 6),
        "inlier_ratio": round(h["inlier_ratio"], 6),
        "similarity": round(h["similarity"], 6),
        **({"fit": round(h["fit"], 6)} if "fit" in h else {}),
    }


def _mask_area(row: dict, path: Path) -> int:
    """Pixels of a frame's mask: masks.json's ``area`` (the segment stage counts the mask it
    writes), or the file's where the row has none."""
    if isinstance(row.get("area"), int):
        return row["area"]
    return int((read_image(path, "grey") > 0).sum())


def frame_list(conf: dict, images_dir, masks_json, cams: dict) -> tuple[list[Path], dict]:
    """Frames to estimate (paths, sorted) and those left out ({stem: why}): no mask, no
    camera, or a mask smaller than ``min_mask_px``."""
    masks_dir = Path(masks_json).parent / "masks"
    doc = read_json(masks_json)
    no_mask = set(doc.get("missing", []))
    rows = doc.get("frames", {})
    todo, why = [], {}
    for path in sorted(Path(images_dir).glob("*.png")):
        stem = path.stem
        if stem in no_mask or not (masks_dir / f"{stem}.png").is_file():
            why[stem] = "no mask"
        elif stem not in cams["frames"]:
            why[stem] = "no camera (not registered by SfM)"
        elif _mask_area(rows.get(stem, {}), masks_dir / f"{stem}.png") < conf["min_mask_px"]:
            why[stem] = f"mask smaller than {conf['min_mask_px']} px"
        else:
            todo.append(path)
    return todo, why


def estimate_frames(
    paths: list[Path],
    masks_json,
    cams: dict,
    tset: TemplateSet,
    extractor: FeatureExtractor,
    conf: dict,
) -> dict[str, list[dict]]:
    """{stem: its H hypotheses, JSON-ready} for the frames ``paths``."""
    if not paths:
        return {}
    masks_dir = Path(masks_json).parent / "masks"
    refiner = make_refiner(tset, conf)
    frames = {}
    for path in paths:
        mask_path = masks_dir / f"{path.stem}.png"
        mask = read_image(mask_path, "grey") > 0
        image = read_image(path)
        if image.shape[:2] != mask.shape:
            raise ValueError(
                f"{mask_path}: mask is {mask.shape[1]}x{mask.shape[0]}, "
                f"frame is {image.shape[1]}x{image.shape[0]}"
            )
        K = np.asarray(cams["frames"][path.stem]["K"], float)
        hyps = estimate_frame(image, mask, K, tset, extractor, conf, refiner)
        frames[path.stem] = [_json_hyp(h) for h in hyps]
    if refiner is not None:
        refiner.close()
    return frames


def estimate_object(
    conf: Mapping | None,
    images_dir: str | Path,
    masks_json: str | Path,
    cameras: str | Path,
    tset: TemplateSet,
    extractor: FeatureExtractor | None = None,
    helper: FrameHelper | None = None,
) -> dict:
    """hypotheses.json's content for one object: every frame with a mask and a camera.

    Masks are the ``masks/`` folder beside ``masks_json``. Frames the segmenter or SfM left
    out, or whose mask is too small, are listed under ``missing`` with the reason in ``why``;
    a failed upstream stage (a ``status`` other than ok) is passed on with no frames. A
    ``helper`` (a second process) takes every other frame; should it fail, its frames are
    done here.
    """
    conf = make_conf(conf)
    masks_doc, cams = read_json(masks_json), read_json(cameras)
    status = upstream_status(cams, masks_doc)
    extractor = extractor or make_extractor(tset.conf)
    todo, why = frame_list(conf, images_dir, masks_json, cams) if status == "ok" else ([], {})
    t0 = time.perf_counter()
    split = helper is not None and len(todo) >= MIN_SPLIT_FRAMES
    mine, theirs = (todo[0::2], todo[1::2]) if split else (todo, [])
    if helper is not None:
        helper.start([p.stem for p in theirs])
    try:
        frames = estimate_frames(mine, masks_json, cams, tset, extractor, conf)
    except BaseException:
        if helper is not None:
            helper.close()
        raise
    helped = helper.result() if helper is not None else None
    if theirs and helped is None:
        frames.update(estimate_frames(theirs, masks_json, cams, tset, extractor, conf))
    elif helped:
        frames.update(helped)
    frames = {p.stem: frames[p.stem] for p in todo}
    return {
        "units": "m",
        "stage": "coarse_pose",
        "status": status,
        "backend": tset.meta["backend"],
        "backend_info": {**extractor.info, "helper_frames": len(theirs) if helped else 0},
        "templates": tset.meta["key"],
        "n_hypotheses": conf["n_hypotheses"],
        "seconds_per_frame": round((time.perf_counter() - t0) / max(len(frames), 1), 4),
        "frames": frames,
        "missing": sorted(why),
        "why": why,
    }


MIN_SPLIT_FRAMES = 8
"""A second process pays for itself from about this many frames (its start-up is ~2 s)."""


class FrameHelper:
    """A second process estimating some of an object's frames (``python -m`` this module).

    A process of its own, not a fork (the parent holds EGL and OpenMP state) nor a
    multiprocessing spawn (that would import the rule's script, and run the rule, again). It
    starts at once, loading the templates while the parent does, and is told its frames by
    :meth:`start`; :meth:`result` is None where it failed (its log is in the parent's).
    """

    def __init__(self, images, masks, cameras, templates, conf):
        self.folder = Path(tempfile.mkdtemp(prefix="coarse_pose-"))
        job = {
            "images": str(images),
            "masks": str(masks),
            "cameras": str(cameras),
            "templates": str(templates),
            "conf": dict(conf or {}),
            "out": str(self.folder / "frames.json"),
        }
        (self.folder / "job.json").write_text(json.dumps(job))
        self.n = 0
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "poseidon.pose.coarse_pose", str(self.folder / "job.json")],
            stdin=subprocess.PIPE,
            text=True,
        )

    def start(self, stems: list[str]) -> None:
        """Hand over the frames (none: the helper quits)."""
        self.n = len(stems)
        try:
            self.proc.stdin.write(json.dumps(stems) + "\n")
            self.proc.stdin.close()
        except OSError:
            pass

    def result(self) -> dict | None:
        """{stem: hypotheses} of the helper's frames, None if it failed."""
        code = self.proc.wait()
        out = self.folder / "frames.json"
        frames = read_json(out) if code == 0 and out.is_file() else None
        shutil.rmtree(self.folder, ignore_errors=True)
        if frames is None and self.n:
            print(f"coarse_pose: the helper process failed (exit {code})", file=sys.stderr)
        return frames

    def close(self) -> None:
        """Stop the helper and remove its folder (where the parent gives up)."""
        self.proc.kill()
        self.proc.wait()
        shutil.rmtree(self.folder, ignore_errors=True)


def _helper_main(job_path: str) -> None:
    """Entry point of :class:`FrameHelper`'s process."""
    job = json.loads(Path(job_path).read_text())
    conf = make_conf(job["conf"])
    tset = load_templates(job["templates"])
    extractor = make_extractor(tset.conf)
    stems = set(json.loads(sys.stdin.readline() or "[]"))
    if not stems:
        return
    cams = read_json(job["cameras"])
    paths = [p for p in sorted(Path(job["images"]).glob("*.png")) if p.stem in stems]
    frames = estimate_frames(paths, job["masks"], cams, tset, extractor, conf)
    write_json(job["out"], frames)


def run(
    *,
    images: Path,
    masks: Path,
    cameras: Path,
    templates: Path,
    hypotheses: Path,
    conf: Mapping | None = None,
    threads: int = 1,
) -> Path:
    """The coarse_pose stage: H hypotheses per frame of ``images`` (their masks.json ``masks``
    and ``cameras``) against the CAD model's ``templates``, to ``hypotheses`` (returned).
    With 2 ``threads`` a second process takes half of the frames (:class:`FrameHelper`)."""
    helper = FrameHelper(images, masks, cameras, templates, conf) if threads >= 2 else None
    try:
        tset = load_templates(templates)
    except BaseException:
        if helper is not None:
            helper.close()
        raise
    result = estimate_object(conf, images, masks, cameras, tset, helper=helper)
    print(
        f"{len(result['frames'])} frames, {len(result['missing'])} missing, "
        f"{result['seconds_per_frame']} s per frame ({result['backend']})",
        file=sys.stderr,
    )
    return write_json(hypotheses, result)


if __name__ == "__main__":
    _helper_main(sys.argv[1])
