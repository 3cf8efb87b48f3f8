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

import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import cKDTree
from threadpoolctl import threadpool_limits

from poseidon.core.io import read_json, upstream_status
from poseidon.pose.features import FeatureExtractor
from poseidon.pose.retrieval import nearest
from poseidon.pose.templates import (
    TemplateSet,
    crop_camera,
    crop_homography,
    make_extractor,
    outline_pixels,
    patch_centres_px,
    patch_valid,
    pixel_rays,
    warp_to_crop,
)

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

_MIN_MATCHES = 6


def make_conf(conf: Mapping | None = None) -> dict:
    """``default_conf`` updated by ``conf``; unknown keys are refused."""
    conf = dict(conf or {})
    unknown = sorted(set(conf) - set(default_conf))
    if unknown:
        raise ValueError(
            f"coarse_pose: unknown option(s) {', '.join(unknown)} "
            f"(known: {', '.join(default_conf)})"
        )
    return {**default_conf, **conf}


@dataclass
class Crop:
    """A query crop: RGB (S, S, 3), mask (S, S), and its camera (K, rotation from the frame's);
    ``in_frame`` marks the crop pixels that the frame covers (not beyond its edges)."""

    rgb: np.ndarray
    mask: np.ndarray
    K: np.ndarray
    R_cam2crop: np.ndarray
    in_frame: np.ndarray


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


def query_crop(
    image: np.ndarray, mask: np.ndarray, K: np.ndarray, size: int, rel_pad: float
) -> Crop:
    """The frame seen by a crop camera framing the mask's box with ``rel_pad`` padding."""
    rays = pixel_rays(outline_pixels(mask), K)
    K_crop, R = crop_camera(rays, size, rel_pad)
    H = crop_homography(K, K_crop, R)
    rgb = warp_to_crop(image, H, size)
    crop_mask = warp_to_crop(mask.astype(np.uint8), H, size, nearest=True).astype(bool)
    frame = np.ones(mask.shape, np.uint8)
    in_frame = warp_to_crop(frame, H, size, nearest=True).astype(bool)
    return Crop(rgb, crop_mask, K_crop, R, in_frame)


def cyclic_matches(
    q_desc: np.ndarray, q_px: np.ndarray, t_desc: np.ndarray, top_k: int
) -> tuple[np.ndarray, np.ndarray]:
    """Indices (query, template) of the ``top_k`` best cyclic buddies.

    Query patch q goes to its nearest template patch t, and t back to its nearest query
    patch q'; pairs are ranked by the image distance between q and q' (0 for mutual nearest
    neighbours). Ornek et al. 2024, after Amir et al. 2022.
    """
    q2t = nearest(q_desc, t_desc)[0][:, 0]
    t2q = nearest(t_desc, q_desc)[0][:, 0]
    cycle = np.linalg.norm(q_px - q_px[t2q[q2t]], axis=1)
    order = np.argsort(cycle, kind="stable")[: min(top_k, len(q_desc))]
    return order, q2t[order]


def solve_pnp(
    pts_3d: np.ndarray, pts_2d: np.ndarray, K: np.ndarray, conf: Mapping
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(R, t, inlier indices) from EPnP in RANSAC, polished by LM on the inliers; or None."""
    if len(pts_3d) < _MIN_MATCHES:
        return None
    obj = np.ascontiguousarray(pts_3d, np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(pts_2d, np.float64).reshape(-1, 1, 2)
    try:
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            obj,
            img,
            np.asarray(K, np.float64),
            None,
            iterationsCount=int(conf["ransac_iterations"]),
            reprojectionError=float(conf["ransac_threshold_px"]),
            confidence=0.99,
            flags=cv2.SOLVEPNP_EPNP,
        )
    except cv2.error:
        return None
    if not ok or inliers is None or len(inliers) < 4:
        return None
    inliers = inliers.ravel()
    if conf["refine_lm"]:
        rvec, tvec = cv2.solvePnPRefineLM(obj[inliers], img[inliers], K, None, rvec, tvec)
    R = cv2.Rodrigues(rvec)[0]
    t = tvec.ravel()
    if t[2] <= 0:
        return None
    return R, t, inliers


def _skew(v: np.ndarray) -> np.ndarray:
    """(N, 3, 3) cross-product matrices of (N, 3) vectors."""
    z = np.zeros(len(v))
    return np.stack(
        [
            np.stack([z, -v[:, 2], v[:, 1]], -1),
            np.stack([v[:, 2], z, -v[:, 0]], -1),
            np.stack([-v[:, 1], v[:, 0], z], -1),
        ],
        axis=1,
    )


def _exp_se3(xi: np.ndarray) -> np.ndarray:
    """4x4 transform of a twist (v, w): rotation by Rodrigues, translation v (first order)."""
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(xi[3:], np.float64))[0]
    T[:3, 3] = xi[:3]
    return T


def query_outline(crop: Crop, step_px: float = 3.0, floor_side_deg: float = 0.0) -> np.ndarray:
    """(N, 2) points along the crop mask's outline, about ``step_px`` apart.

    Left out: stretches where the mask meets the frame's edge (there the outline is the
    image's), and, with ``floor_side_deg`` > 0, where the outline faces down in the frame
    (outward normal within that angle of the frame's down direction): on a seafloor that is
    where the sediment cuts the object, so the model's outline need not pass there.
    """
    m = crop.mask.astype(np.uint8)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return np.zeros((0, 2))
    pts = np.concatenate([c.reshape(-1, 2) for c in contours])
    pts = pts[:: max(1, int(step_px))]
    inner = cv2.erode(crop.in_frame.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    keep = inner[pts[:, 1], pts[:, 0]]
    if floor_side_deg > 0:
        smooth = cv2.GaussianBlur(m.astype(np.float32), (0, 0), 3.0)
        out = -np.stack(
            [cv2.Sobel(smooth, cv2.CV_32F, 1, 0), cv2.Sobel(smooth, cv2.CV_32F, 0, 1)], -1
        )[pts[:, 1], pts[:, 0]]
        down = crop.R_cam2crop[:2, 1] / max(np.linalg.norm(crop.R_cam2crop[:2, 1]), 1e-9)
        cos = out @ down / np.maximum(np.linalg.norm(out, axis=1), 1e-9)
        keep &= cos < np.cos(np.radians(floor_side_deg))
    return pts[keep].astype(float)


class ContourRefiner:
    """Six-DoF refinement of a pose against the visible mask's outline (Gauss-Newton).

    Every outline point of the mask is pulled onto the rendered model's outline (distance
    along the model outline's normal, Tukey-weighted). Only mask-to-model distances count: the
    buried part of the model has no mask outline to answer to, and where the floor cuts the
    object the mask's outline lies inside the model, far from its outline, so the robust
    weights drop it. The floor is never needed; a visibility model would need it, and it is
    not known in the frame's camera until the burial stage.
    """

    def __init__(self, mesh, size: int, scale: float = 0.5):
        from poseidon.geometry.render import Renderer

        self.mesh = mesh
        self.scale = scale
        self.side = int(round(size * scale))
        self.renderer = Renderer(self.side, self.side)

    def close(self) -> None:
        """Release the renderer (pyrender's EGL teardown ends every live renderer: close last)."""
        self.renderer.close()

    def _outline(self, T: np.ndarray, K: np.ndarray):
        """Model outline at pose T: crop pixels (M, 2), unit normals (M, 2) and object-frame
        points (M, 3); None if the model is out of view."""
        s = self.scale
        Ks = K.copy()
        Ks[:2] *= s
        Ks[:2, 2] = (K[:2, 2] + 0.5) * s - 0.5
        depth = self.renderer.render([self.mesh], [T], Ks, color=False, masks=False).depth
        sil = (depth > 0).astype(np.uint8)
        contours, _ = cv2.findContours(sil, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not contours:
            return None
        px, normals = [], []
        for c in contours:
            c = c.reshape(-1, 2)
            if len(c) < 5:
                continue
            tangent = np.roll(c, -2, axis=0) - np.roll(c, 2, axis=0)
            n = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1).astype(float)
            px.append(c)
            normals.append(n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9))
        if not px:
            return None
        px, normals = np.concatenate(px), np.concatenate(normals)
        z = depth[px[:, 1], px[:, 0]]
        uv = (px + 0.5) / s - 0.5
        cam = pixel_rays(uv, K) * z[:, None]
        R, t = T[:3, :3], T[:3, 3]
        return uv, normals, (cam - t) @ R

    def refine(
        self,
        T0: np.ndarray,
        K: np.ndarray,
        targets: np.ndarray,
        n_iter: int = 8,
        sigma_px: float = 3.0,
    ) -> tuple[np.ndarray, float]:
        """(refined T_obj2crop, fit): fit is the mean robust weight of ``targets`` (mask outline
        points, crop pixels) at the refined pose, 1 when all lie on the model's outline."""
        T = np.asarray(T0, float).copy()
        if len(targets) < 10:
            return T, 0.0
        cutoff = 4.0 * sigma_px
        fit = 0.0
        for it in range(n_iter + 1):
            out = self._outline(T, K)
            if out is None:
                return np.asarray(T0, float), 0.0
            uv, normals, pts = out
            dist, idx = cKDTree(uv).query(targets)
            # Tukey weights: 1 on the model's outline, 0 from 4 sigma (the floor line).
            w = np.where(dist < cutoff, (1.0 - (dist / cutoff) ** 2) ** 2, 0.0)
            fit = float(w.mean())
            if it == n_iter:
                break
            n = normals[idx]
            # Signed distance along the model outline's normal.
            r = ((targets - uv[idx]) * n).sum(axis=1)
            if w.sum() < 10:
                break
            X = pts[idx] @ T[:3, :3].T + T[:3, 3]
            x, y, zc = X[:, 0], X[:, 1], X[:, 2]
            J_proj = np.zeros((len(X), 2, 3))
            J_proj[:, 0, 0] = K[0, 0] / zc
            J_proj[:, 0, 2] = -K[0, 0] * x / zc**2
            J_proj[:, 1, 1] = K[1, 1] / zc
            J_proj[:, 1, 2] = -K[1, 1] * y / zc**2
            J_pt = np.concatenate([np.repeat(np.eye(3)[None], len(X), 0), -_skew(X)], axis=2)
            J = np.einsum("ni,nij,njk->nk", n, J_proj, J_pt)
            A = (J * w[:, None]).T @ J
            b = (J * w[:, None]).T @ r
            A += 1e-3 * np.trace(A) / 6.0 * np.eye(6)
            step = np.linalg.solve(A, b)
            T = _exp_se3(step) @ T
            if np.linalg.norm(step[3:]) < 1e-3 and np.linalg.norm(step[:3]) < 1e-3 * T[2, 3]:
                n_iter = it + 1
        return T, fit


def _cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a * b).sum(axis=1) / np.maximum(
        np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-12
    )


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
    if valid.sum() < _MIN_MATCHES:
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
            sim = float(_cosine(q_desc[qi[inl]], tset.descriptors[rows][ti[inl]]).mean())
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


def _read_rgb(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError(f"{path}: cannot be decoded as an image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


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


def main(
    conf: Mapping | None,
    images_dir: str | Path,
    masks_json: str | Path,
    cameras: str | Path,
    tset: TemplateSet,
    extractor: FeatureExtractor | None = None,
) -> dict:
    """hypotheses.json's content for one object: every frame with a mask and a camera.

    Masks are the ``masks/`` folder beside ``masks_json``. Frames the segmenter or SfM left
    out, or whose mask is too small, are listed under ``missing`` with the reason in ``why``;
    a failed upstream stage (a ``status`` other than ok) is passed on with no frames.
    """
    conf = make_conf(conf)
    masks_doc, cams = read_json(masks_json), read_json(cameras)
    status = upstream_status(cams, masks_doc)
    extractor = extractor or make_extractor(tset.conf)
    refiner = make_refiner(tset, conf) if status == "ok" else None
    masks_dir = Path(masks_json).parent / "masks"
    no_mask = set(masks_doc.get("missing", []))
    frames, missing, why = {}, [], {}
    t0 = time.perf_counter()
    for path in sorted(Path(images_dir).glob("*.png")) if status == "ok" else []:
        stem = path.stem
        reason = None
        if stem in no_mask or not (masks_dir / f"{stem}.png").is_file():
            reason = "no mask"
        elif stem not in cams["frames"]:
            reason = "no camera (not registered by SfM)"
        else:
            mask = cv2.imread(str(masks_dir / f"{stem}.png"), cv2.IMREAD_GRAYSCALE) > 0
            if mask.sum() < conf["min_mask_px"]:
                reason = f"mask smaller than {conf['min_mask_px']} px"
        if reason:
            missing.append(stem)
            why[stem] = reason
            continue
        image = _read_rgb(path)
        if image.shape[:2] != mask.shape:
            raise ValueError(
                f"{masks_dir / (stem + '.png')}: mask is {mask.shape[1]}x{mask.shape[0]}, "
                f"frame is {image.shape[1]}x{image.shape[0]}"
            )
        K = np.asarray(cams["frames"][stem]["K"], float)
        hyps = estimate_frame(image, mask, K, tset, extractor, conf, refiner)
        frames[stem] = [_json_hyp(h) for h in hyps]
    if refiner is not None:
        refiner.close()
    return {
        "units": "m",
        "stage": "coarse_pose",
        "status": status,
        "backend": tset.meta["backend"],
        "templates": tset.meta["key"],
        "n_hypotheses": conf["n_hypotheses"],
        "seconds_per_frame": round((time.perf_counter() - t0) / max(len(frames), 1), 4),
        "frames": frames,
        "missing": missing,
        "why": why,
    }
