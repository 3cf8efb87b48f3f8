"""Dice of the geometric segment backend on synthetic dives, against the true visible masks.

For each seed, a one-object synthetic dive is rendered; the dense cloud and cameras come either
from the workflow's own sfm and dense stages (``--cloud workflow``, the real thing) or from the
dive's ground truth (``--cloud gt``): depth maps of the true scene back-projected from every
few frames, with depth noise and outliers, then moved by a random similarity transform so the
backend has to find scale and orientation itself (``--cloud both``: each on the same dive).
Prints per seed and mean the Dice over the frames whose true mask is not empty (a frame without
a mask, e.g. one structure from motion lost, scores 0), and over the frames with a mask, the
paper's figure for SAM ("of the images where the object was detected": 0.84).

    .venv/bin/python benchmarks/eval_segment.py --difficulty normal --seeds 0-9 2>/dev/null
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from poseidon.core.io import read_json, write_json
from poseidon.geometry.render import Renderer
from poseidon.geometry.transforms import invert, make_T
from poseidon.inputs.cad import load_registry
from poseidon.segment.dice import dice
from poseidon.segment.segment import SegmentInputs, segment_frames
from poseidon.synth import build_scene, generate_dive, plan_dive


def random_similarity(rng: np.random.Generator) -> np.ndarray:
    """4x4 s*R|t with s in [0.2, 5] (log-uniform), R uniform, t up to 10 units."""
    s = float(np.exp(rng.uniform(np.log(0.2), np.log(5.0))))
    S = make_T(Rotation.random(random_state=rng.integers(2**31)).as_matrix(), rng.normal(0, 5, 3))
    S[:3, :3] *= s
    return S


def gt_cloud(
    gt: dict, scene, every: int, noise: float, outliers: float, rng: np.random.Generator
) -> np.ndarray:
    """(N, 3) floor-frame points of the true surfaces seen from every ``every``-th frame.

    Depth gets Gaussian noise of ``noise`` times the depth; ``outliers`` is the fraction of
    points added uniformly in the cloud's bounding box, as MVS leaves floaters.
    """
    K = np.asarray(gt["K"])
    w, h = gt["width"], gt["height"]
    ys, xs = np.mgrid[0:h:2, 0:w:2]
    rays = np.stack([xs, ys, np.ones_like(xs)], -1).reshape(-1, 3) @ np.linalg.inv(K).T
    parts = []
    with Renderer(w, h) as renderer:
        for stem in sorted(gt["frames"])[::every]:
            T_floor2cam = np.asarray(gt["frames"][stem]["T_floor2cam"])
            T_obj2cam = T_floor2cam @ scene.T_obj2floor
            out = renderer.render(
                [scene.floor.mesh, scene.coat], [T_floor2cam, T_obj2cam], K, color=False
            )
            z = out.depth[0:h:2, 0:w:2].reshape(-1).astype(float)
            keep = (z > 0) & (z < 8.0)
            z = z[keep] * (1.0 + noise * rng.standard_normal(keep.sum()))
            pc = rays[keep] * z[:, None]
            parts.append(pc @ invert(T_floor2cam)[:3, :3].T + invert(T_floor2cam)[:3, 3])
    pts = np.concatenate(parts)
    pts = pts[rng.choice(len(pts), min(len(pts), 250000), replace=False)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    floaters = rng.uniform(lo, hi, (int(outliers * len(pts)), 3))
    return np.concatenate([pts, floaters])


def gt_reconstruction(obj_dir: Path, spec, out_dir: Path, rng: np.random.Generator):
    """cameras.json and dense.ply from the ground truth of one synthetic object."""
    import open3d as o3d

    gt = read_json(obj_dir / "gt.json")
    scene = build_scene(spec, load_registry()[spec.model])
    S = random_similarity(rng)
    pts = gt_cloud(gt, scene, every=3, noise=0.003, outliers=0.002, rng=rng)
    pts = pts @ S[:3, :3].T + S[:3, 3]
    s = np.cbrt(np.linalg.det(S[:3, :3]))
    R = S[:3, :3] / s
    cams = {}
    for stem, frame in gt["frames"].items():
        T_cam2floor = invert(np.asarray(frame["T_floor2cam"]))
        T = make_T(R @ T_cam2floor[:3, :3], S[:3, :3] @ T_cam2floor[:3, 3] + S[:3, 3])
        cams[stem] = {"K": gt["K"], "T_cam2world": T, "width": gt["width"], "height": gt["height"]}
    cameras = write_json(out_dir / "cameras.json", {"units": "unscaled", "frames": cams})
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    dense = out_dir / "dense.ply"
    o3d.io.write_point_cloud(str(dense), cloud)
    return cameras, dense


def workflow_reconstruction(obj_dir: Path, out_dir: Path):
    """cameras.json and dense.ply from the workflow's preprocess, sfm, undistort and dense
    stages."""
    from eval_reconstruct import reconstruct

    from poseidon.reconstruct.preprocess import preprocess_images

    preprocess_images(obj_dir / "frames", out_dir / "images", obj_dir.parent / "overlay.png")
    reconstruct(out_dir, threads=-1)
    return out_dir / "cameras.json", out_dir / "dense.ply"


def score_object(obj_dir: Path, masks_dir: Path, report: Path, cameras: Path | None = None) -> dict:
    """Dice over frames with a non-empty true mask: ``dice`` counting a frame without a mask
    as 0, ``dice_masked`` over the frames with one (the paper's figure, "of the images where
    the object was detected"), and how many frames were masked. The true masks are undistorted
    like the frames were (``cameras``: the cameras.json the masks were made against)."""
    from poseidon.reconstruct.undistort import undistort_mask

    rows = read_json(report)["frames"]
    camera = (read_json(cameras).get("camera") or {}) if cameras else {}
    scores, masked = [], []
    for gt_path in sorted((obj_dir / "gt_masks").iterdir()):
        truth = cv2.imread(str(gt_path), cv2.IMREAD_GRAYSCALE) > 0
        if camera:
            truth = undistort_mask(truth, camera)
        if not truth.any():
            continue
        row = rows.get(gt_path.stem, {})
        pred = np.zeros_like(truth)
        if row.get("mask"):
            pred = cv2.imread(str(masks_dir / row["mask"]), cv2.IMREAD_GRAYSCALE) > 0
            masked.append(dice(pred, truth))
        scores.append(dice(pred, truth))
    return {
        "dice": float(np.mean(scores)),
        "dice_masked": float(np.mean(masked)) if masked else None,
        "frames": len(scores),
        "masked": len(masked),
    }


def evaluate_seed(seed: int, args, work: Path) -> list[dict]:
    """One row per cloud (gt, workflow) of one synthetic dive."""
    dive = work / f"{args.difficulty}-{seed}"
    size = (args.frames, args.width, args.height)
    generate_dive(dive, seed, 1, args.difficulty, *size, lens=args.lens)
    spec = plan_dive(seed, 1, args.difficulty, *size, lens=args.lens)[0]
    obj_dir = dive / spec.object_id
    rows = []
    for cloud in ("gt", "workflow") if args.cloud == "both" else (args.cloud,):
        row = {"seed": seed, "model": spec.model, "cloud": cloud}
        rec = dive / cloud
        rec.mkdir()
        try:
            if cloud == "gt":
                rng = np.random.default_rng(seed)
                cameras, dense = gt_reconstruction(obj_dir, spec, rec, rng)
                frames = obj_dir / "frames"
            else:
                cameras, dense = workflow_reconstruction(obj_dir, rec)
                frames = rec / "undistorted" / "images"
            images = {p.stem: p for p in sorted(frames.iterdir())}
            inputs = SegmentInputs(images=images, cameras=cameras, dense=dense)
            report = segment_frames(
                {"backend": "geometric"}, inputs, rec / "masks", rec / "masks.json"
            )
            row.update(score_object(obj_dir, rec / "masks", report, cameras))
        except (RuntimeError, ValueError) as exc:  # no reconstruction, or nothing found in it
            images = list((obj_dir / "frames").iterdir())
            row.update(dice=0.0, dice_masked=None, frames=len(images), masked=0, error=str(exc))
        rows.append(row)
    shutil.rmtree(dive)
    return rows


def summary(rows: list[dict]) -> str:
    masked = [r["dice_masked"] for r in rows if r["dice_masked"] is not None]
    failed = sum(1 for r in rows if "error" in r)
    text = f"mean Dice {np.mean([r['dice'] for r in rows]):.3f} over {len(rows)} seeds"
    if masked:
        text += f"; over masked frames {np.mean(masked):.3f} ({len(masked)} seeds)"
    return text + (f"; {failed} without a mask" if failed else "")


def _seeds(text: str) -> list[int]:
    if "-" in text:
        lo, hi = text.split("-")
        return list(range(int(lo), int(hi) + 1))
    return [int(s) for s in text.split(",")]


def run(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--difficulty", choices=["easy", "normal", "hard"], default="normal")
    parser.add_argument("--seeds", default="0-9", help="e.g. 0-9 or 1,4,7")
    parser.add_argument("--cloud", choices=["gt", "workflow", "both"], default="both")
    parser.add_argument(
        "--lens", default="pinhole", help="rov, wide or pinhole; the gt cloud needs pinhole"
    )
    parser.add_argument("--frames", type=int, default=24)
    parser.add_argument("--width", type=int, default=480)
    parser.add_argument("--height", type=int, default=270)
    parser.add_argument("--json", default=None, help="also write the figures here")
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in _seeds(args.seeds):
            for row in evaluate_seed(seed, args, Path(tmp)):
                rows.append(row)
                masked = row["dice_masked"]
                print(
                    f"{args.difficulty} seed {seed} {row['cloud']:8s} {row['model']:12s} "
                    f"Dice {row['dice']:.3f} masked-frames Dice "
                    f"{'-' if masked is None else f'{masked:.3f}'} "
                    f"({row['masked']} of {row['frames']} frames masked) {row.get('error', '')}",
                    flush=True,
                )
    for cloud in sorted({r["cloud"] for r in rows}):
        picked = [r for r in rows if r["cloud"] == cloud]
        print(f"{args.difficulty}, {cloud} cloud: {summary(picked)}")
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(run())
