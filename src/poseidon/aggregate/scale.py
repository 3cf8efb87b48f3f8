"""Metric scale of the reconstruction from monocular object poses (paper 3.9.1, Eq. 3).

Each hypothesis j of camera i puts the object centre at ``a_ij + s * b_i`` in the scaled
world, with ``a_ij = R_cam2world_i @ t_obj2cam_ij`` (meters, from the CAD's known size) and
``b_i`` the unscaled camera centre. The right ``s`` makes the centres agree; minimising their
variance has the closed form of the paper's Eq. 3, fitted inside RANSAC so that wrong
hypotheses do not pull it.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from poseidon.aggregate.evidence import frame_groups
from poseidon.core.config import merge_conf
from poseidon.core.io import read_json, upstream_status, write_json
from poseidon.core.ply import read_ply, write_ply

default_conf = {"threshold_m": 0.15, "iterations": 2000, "min_frames": 3, "seed": 0}


def closed_form_scale(a: np.ndarray, b: np.ndarray) -> float:
    """The ``s`` minimising ``tr Var(a_k + s b_k)`` over pairs k (a, b: (K, 3) arrays).

    Equal to the paper's Eq. 3 when every camera has the same number H of hypotheses:
    ``s = -sum (b_k - mean b)^T (a_k - mean a) / sum ||b_k - mean b||^2``.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    db = b - b.mean(axis=0)
    den = float(np.sum(db * db))
    if den <= 0:
        raise ValueError("the cameras do not move: the scale is not observable")
    return -float(np.sum(db * (a - a.mean(axis=0)))) / den


def scale_spread(
    a: np.ndarray, b: np.ndarray, frames: list, n: int = 200, seed: int = 0
) -> float | None:
    """Relative std of the closed-form scale over resamplings of the inliers' frames; None
    where fewer than 3 frames hold inliers or most resamplings leave s unobservable.

    ``a``, ``b``: the scale inliers' hypothesis vectors (see the module docstring). A depth
    read off a plane ``h`` meters below the cameras moves by about ``h`` times this.
    """
    index = frame_groups(frames)
    if len(index) < 3:
        return None
    rng = np.random.default_rng(seed)
    s = []
    for _ in range(n):
        pick = np.concatenate([index[p] for p in rng.integers(0, len(index), len(index))])
        try:
            s.append(closed_form_scale(a[pick], b[pick]))
        except ValueError:
            continue
    s = np.asarray(s)
    if len(s) < n // 2 or np.median(s) <= 0:
        return None
    return float(np.std(s) / np.median(s))


@dataclass
class ScaleFit:
    s: float
    inliers: np.ndarray
    centre: np.ndarray
    residuals: np.ndarray


def ransac_scale(
    a: np.ndarray,
    b: np.ndarray,
    threshold: float = 0.15,
    iterations: int = 2000,
    seed: int = 0,
) -> ScaleFit:
    """Closed-form scale inside RANSAC, robust to most hypotheses being wrong.

    A minimal sample is two hypotheses from different cameras: it fixes ``s`` and the centre
    both put the object at. Every hypothesis whose centre lies within ``threshold`` meters
    of that sampled centre is an inlier; the sample with most inliers (then the smallest
    residual sum) wins. Scoring against the sample's own centre, not a median over all
    hypotheses, keeps the estimate right when more than half of them are wrong (H = 5
    templates per frame, of which often only one is right). The winner is refitted in
    closed form on its inliers, re-scored around their mean centre, until the set settles.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"a and b must be (K, 3) arrays of one shape, got {a.shape}, {b.shape}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("hypotheses or camera centres hold non-finite values")
    n = len(a)
    if n < 2:
        raise ValueError(f"need hypotheses from at least 2 cameras, got {n}")
    rng = np.random.default_rng(seed)

    def around(s: float, centre: np.ndarray):
        res = np.linalg.norm(a + s * b - centre, axis=1)
        return res < threshold, res

    best = None
    for _ in range(iterations):
        i, j = rng.choice(n, size=2, replace=False)
        db = b[i] - b[j]
        den = float(db @ db)
        if den < 1e-12:
            continue
        s = -float(db @ (a[i] - a[j])) / den
        if s <= 0:
            continue
        centre = 0.5 * (a[i] + a[j] + s * (b[i] + b[j]))
        inl, res = around(s, centre)
        score = (int(inl.sum()), -float(res[inl].sum()))
        if best is None or score > best[0]:
            best = (score, s, inl)
    if best is None:
        raise ValueError("no camera pair gives a positive scale")
    s, inl = best[1], best[2]
    for _ in range(10):
        if inl.sum() < 2 or np.ptp(b[inl], axis=0).max() == 0:
            break
        s_new = closed_form_scale(a[inl], b[inl])
        if s_new <= 0:
            break
        new_inl, _ = around(s_new, (a[inl] + s_new * b[inl]).mean(axis=0))
        if new_inl.sum() < inl.sum():
            break
        converged = np.array_equal(new_inl, inl)
        s, inl = s_new, new_inl
        if converged:
            break
    centre = (a[inl] + s * b[inl]).mean(axis=0)
    final, res = around(s, centre)
    if final.sum() >= inl.sum():
        inl = final
    return ScaleFit(float(s), inl, centre, res)


def scale_cloud(src: Path, dst: Path, s: float) -> None:
    """The cloud ``src`` with its points multiplied by ``s`` (to meters), written to ``dst``."""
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


def run(
    *,
    hypotheses: Path,
    cameras: Path,
    cloud_object: Path,
    cloud_floor: Path,
    scale: Path,
    scaled: Path,
    segmentation: Path | None = None,
    conf: dict | None = None,
) -> dict:
    """The scale stage: the metric scale from the ``hypotheses`` and ``cameras`` to ``scale``
    (scale.json, whose content it returns), and the cameras and clouds multiplied by it into
    ``scaled/``. ``segmentation`` is the clouds' cloud_segmentation.json: a dense or
    segment_cloud failure recorded there reaches the object's row even where the masks (and
    so the hypotheses) were made without the cloud."""
    conf = merge_conf(default_conf, conf, "scale")
    clouds = {"cloud_object": cloud_object, "cloud_floor": cloud_floor}
    out_json, out_dir = scale, scaled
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
        scale_cloud(Path(src), out_dir / f"{name}.ply", factor)
    write_json(out_json, result)
    print(f"status {status}, s = {result['s']}", file=sys.stderr)
    return result
