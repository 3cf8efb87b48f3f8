"""Score sfm, dense and segment_cloud on synthetic dives against their exact ground truth.

Per seed: one object, the generator's default clip (30 to 60 frames, 1280x720), preprocessed,
reconstructed with the default configuration, the cloud split with the true masks. Printed per
seed and in aggregate, against the targets of issue 4:

- frames registered >= 90 % in 9 of 10 clips;
- camera centres after a similarity (Umeyama) fit: RMS < 1 % of the camera-to-object distance;
- focal length within 2 %; median reprojection error < 1 px;
- dense points >= 20 x sparse points; median distance of dense points to the true surface
  < 1 % of the camera distance; >= 70 % of the visible object surface within 2 cm of a point;
- object cloud precision >= 0.9 and recall >= 0.8 (points within 2 cm of the true object).

Lengths in the clouds are compared at true scale, with the protocol of Tanks and Temples: the
reconstruction is brought onto the truth by a similarity fitted to the camera poses (centres and
axes), then that similarity is refined by ICP of the whole dense cloud (floor and object) onto
the true scene surface. The refinement matters because the camera orientations absorb the error
of the self-calibrated principal point (a cy off by 10 px pitches every camera by about
10 / f rad), so a cameras-only fit tilts a scene that is itself right by up to a degree, which
moves an object 3 m away by 2-5 cm. The cloud figures of the cameras-only fit are reported too
(``*_cam``), as is the angle and shift of the refinement.

    .venv/bin/python benchmarks/eval_reconstruct.py --seeds 0-9 --json eval.json
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from poseidon.core.io import read_json, write_json
from poseidon.core.ply import read_ply
from poseidon.geometry.align import align_cameras, alignment_rms, sim3_matrix
from poseidon.geometry.distance import surface_distance
from poseidon.geometry.render import Renderer
from poseidon.geometry.transforms import apply, invert
from poseidon.inputs.cad import load_registry
from poseidon.reconstruct import dense, segment_cloud, sfm, undistort
from poseidon.reconstruct.colmap_camera import colmap_camera
from poseidon.reconstruct.preprocess import preprocess_images
from poseidon.synth import build_scene, generate_dive, plan_dive

TOL_M = 0.02


def seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def ray_errors_px(camera: dict, gt: dict, step: int = 8) -> np.ndarray:
    """Angle (as px at the true focal length) between the estimated and the true ray of every
    ``step``-th pixel of the frame, once rotated onto each other. The true rays come from
    OpenCV's model of gt.json's lens, the estimated ones from COLMAP's of the sfm camera; a
    pixel the estimated lens cannot map back to a ray (its model folds over) is infinitely off.
    """
    cam = colmap_camera(camera)
    w, h = camera["width"], camera["height"]
    u, v = np.meshgrid(np.arange(0, w, step, float), np.arange(0, h, step, float))
    uv = np.column_stack([u.ravel(), v.ravel()])
    est = cam.cam_from_img(uv + 0.5)
    K = np.asarray(gt["K"], float)
    dist = np.asarray(gt.get("camera", {}).get("params", [0] * 8)[4:], float)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    true = cv2.undistortPoints(uv.reshape(-1, 1, 2), K, dist, criteria=criteria).reshape(-1, 2)
    a = np.column_stack([est, np.ones(len(est))])
    b = np.column_stack([true, np.ones(len(true))])
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    ok = np.isfinite(a).all(axis=1)
    R = Rotation.align_vectors(b[ok], a[ok])[0]
    angle = np.full(len(a), np.inf)
    angle[ok] = np.arccos(np.clip(np.sum(R.apply(a[ok]) * b[ok], axis=1), -1.0, 1.0))
    return angle * K[0, 0]


def lens_figures(camera: dict, gt: dict) -> dict:
    """Focal, principal point and k1 errors of an estimated camera (sfm.json's ``camera``,
    cameras.json's ``camera.raw``) against gt.json's lens, and its ray errors."""
    cam = colmap_camera(camera)
    K = np.asarray(gt["K"], float)
    true_params = gt.get("camera", {}).get("params", [K[0, 0], K[1, 1], K[0, 2], K[1, 2], 0, 0])
    k1_true = float(true_params[4]) if len(true_params) > 4 else 0.0
    names = cam.params_info.split(", ")
    k1_name = "k1" if "k1" in names else "k" if "k" in names else None
    k1 = float(camera["params"][names.index(k1_name)]) if k1_name else 0.0
    pp = np.array([cam.principal_point_x, cam.principal_point_y]) - 0.5
    rays = ray_errors_px(camera, gt)
    return {
        "focal_err": float(cam.mean_focal_length() / K[0, 0] - 1.0),
        "pp_err_px": float(np.hypot(*(pp - K[:2, 2]))),
        "k1_true": k1_true,
        "k1": k1,
        "k1_err": k1 - k1_true,
        "ray_med_px": float(np.median(rays)),
        "ray_max_px": float(np.max(rays)),
    }


def visible_object(scene, gt: dict, stems: list[str], step: int = 4) -> np.ndarray:
    """Points of the object surface seen in the frames (floor frame), from rendered depth
    (through the lens's pinhole K: what a barrel lens adds at the frame's edges is left out)."""
    K, w, h = np.array(gt["K"]), gt["width"], gt["height"]
    pts = []
    with Renderer(w, h) as renderer:
        for stem in stems:
            f = gt["frames"][stem]
            out = renderer.render(
                [scene.floor.mesh, scene.coat],
                [np.array(f["T_floor2cam"]), np.array(f["T_obj2cam"])],
                K,
                color=False,
            )
            T_cam2floor = invert(np.array(f["T_floor2cam"]))
            pts.append(segment_cloud.depth_points(out.depth, K, T_cam2floor, out.masks[1])[::step])
    return np.concatenate(pts)


def refine_on_scene(points: np.ndarray, meshes, tols=(0.05, 0.03, 0.02)) -> np.ndarray:
    """4x4 similarity that moves ``points`` onto the true surfaces (ICP with scale, the
    correspondence distance shrinking over ``tols``, in metres), as Tanks and Temples refines
    its trajectory alignment. Surface samples far from every point are left out."""
    import open3d as o3d
    import trimesh

    lo, hi = points.min(axis=0) - tols[0], points.max(axis=0) + tols[0]
    parts = []
    for mesh in meshes:
        inside = np.all((mesh.triangles_center >= lo) & (mesh.triangles_center <= hi), axis=1)
        if inside.any():
            parts.append(mesh.submesh([np.flatnonzero(inside)], append=True))
    surface = trimesh.util.concatenate(parts).sample(400_000, seed=0)
    gap, _ = cKDTree(points).query(surface, workers=2)
    step = max(1, len(points) // 100_000)
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[::step]))
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(surface[gap < tols[0]]))
    est = o3d.pipelines.registration.TransformationEstimationPointToPoint(with_scaling=True)
    crit = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=50)
    T = np.eye(4)
    for tol in tols:
        T = o3d.pipelines.registration.registration_icp(
            source, target, tol, T, est, crit
        ).transformation
    return T


def cloud_figures(dense_pts, obj_pts, obj_mesh, floor_mesh, seen) -> dict:
    """Accuracy, coverage, precision and recall of the dense and object clouds (truth frame)."""
    d_dense_obj = surface_distance(dense_pts, [obj_mesh])
    d_dense_floor = surface_distance(dense_pts, [floor_mesh])
    near, _ = cKDTree(dense_pts).query(seen, workers=2)
    d_obj = surface_distance(obj_pts, [obj_mesh])
    on_object = (d_dense_obj < TOL_M) & (d_dense_obj < d_dense_floor)
    in_object_cloud = np.zeros(len(dense_pts), bool)
    if len(obj_pts):
        gap, _ = cKDTree(obj_pts).query(dense_pts[on_object], workers=2)
        in_object_cloud[np.flatnonzero(on_object)[gap < 1e-6]] = True
    return {
        "dense_med_m": float(np.median(np.minimum(d_dense_obj, d_dense_floor))),
        "coverage": float(np.mean(near < TOL_M)),
        "precision": float(np.mean(d_obj < TOL_M)) if len(d_obj) else 0.0,
        "precision_3cm": float(np.mean(d_obj < 1.5 * TOL_M)) if len(d_obj) else 0.0,
        "recall": float(in_object_cloud[on_object].mean()) if on_object.any() else 0.0,
    }


def score(work: Path, obj_dir: Path, scene, n_images: int) -> dict:
    gt = read_json(obj_dir / "gt.json")
    cams = read_json(work / "cameras.json")
    stems = sorted(cams["frames"])
    T_est = np.array([cams["frames"][s]["T_cam2world"] for s in stems])
    T_true = np.array([invert(np.array(gt["frames"][s]["T_floor2cam"])) for s in stems])
    obj_mesh = scene.coat.copy().apply_transform(scene.T_obj2floor)
    distance = float(np.linalg.norm(T_true[:, :3, 3] - obj_mesh.centroid, axis=1).mean())
    K = np.array(cams["frames"][stems[0]]["K"])
    T_cam = sim3_matrix(*align_cameras(T_est, T_true))
    dense_pts = apply(T_cam, read_ply(work / "dense.ply").points)
    obj_pts = apply(T_cam, read_ply(work / "cloud_object.ply").points)
    seen = visible_object(scene, gt, stems[::2])
    floor = scene.floor.mesh
    cam_fit = cloud_figures(dense_pts, obj_pts, obj_mesh, floor, seen)
    T_ref = refine_on_scene(dense_pts, [obj_mesh, floor])
    fit = cloud_figures(apply(T_ref, dense_pts), apply(T_ref, obj_pts), obj_mesh, floor, seen)
    R_ref = T_ref[:3, :3] / np.cbrt(np.linalg.det(T_ref[:3, :3]))
    lens = lens_figures(cams["camera"]["raw"], gt)
    return {
        "model": gt["cad_model"],
        "frames": n_images,
        "registered": len(stems) / n_images,
        "cam_rms": alignment_rms(T_est[:, :3, 3], T_true[:, :3, 3]) / distance,
        "focal_err": abs(K[0, 0] / gt["K"][0][0] - 1.0),
        "focal_err_signed": float(K[0, 0] / gt["K"][0][0] - 1.0),
        "pp_err_deg": float(np.degrees(np.arctan(lens["pp_err_px"] / K[0, 0]))),
        "k1_err": lens["k1_err"],
        "ray_med_px": lens["ray_med_px"],
        "ray_max_px": lens["ray_max_px"],
        "reproj_px": cams["reprojection_error_px"],
        "n_sparse": cams["n_points3D"],
        "n_dense": len(dense_pts),
        "dense_ratio": len(dense_pts) / max(cams["n_points3D"], 1),
        "dense_med": fit.pop("dense_med_m") / distance,
        **fit,
        "dense_med_cam": cam_fit.pop("dense_med_m") / distance,
        **{f"{k}_cam": v for k, v in cam_fit.items()},
        "refine_deg": float(np.degrees(np.arccos(np.clip((np.trace(R_ref) - 1) / 2, -1, 1)))),
        "refine_shift_m": float(
            np.linalg.norm(apply(T_ref, obj_mesh.centroid[None])[0] - obj_mesh.centroid)
        ),
        "distance_m": distance,
    }


def reconstruct(work: Path, threads: int) -> dict:
    """sfm, undistort and dense of ``work/images`` into ``work``, as the workflow runs them;
    the seconds each took."""
    times = {}
    und = work / "undistorted"
    t = time.perf_counter()
    sfm.run(
        conf={"num_threads": threads},
        images=work / "images",
        model=work / "sfm",
        report=work / "sfm.json",
    )
    times["sfm_s"] = time.perf_counter() - t
    t = time.perf_counter()
    undistort.run(
        model=work / "sfm",
        report=work / "sfm.json",
        images=work / "images",
        undistorted=und / "images",
        sparse=und / "sparse",
        cameras=work / "cameras.json",
        conf={"num_threads": threads},
    )
    times["undistort_s"] = time.perf_counter() - t
    t = time.perf_counter()
    dense.run(
        conf={"num_threads": threads},
        model=und / "sparse",
        images=und / "images",
        cameras=work / "cameras.json",
        cloud=work / "dense.ply",
        report=work / "dense.json",
    )
    times["dense_s"] = time.perf_counter() - t
    return times


def true_masks(obj_dir: Path, cameras_json: Path, out_dir: Path) -> Path:
    """The true visible masks, undistorted like the frames, as a segment stage's masks.json
    and masks/ in ``out_dir``."""
    camera = read_json(cameras_json).get("camera") or {}
    out_dir.mkdir(parents=True, exist_ok=True)
    frames = {}
    for path in sorted((obj_dir / "gt_masks").glob("*.png")):
        mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) > 0
        if camera:
            mask = undistort.undistort_mask(mask, camera)
        cv2.imwrite(str(out_dir / path.name), mask.astype(np.uint8) * 255)
        frames[path.stem] = {"mask": path.name}
    return write_json(
        out_dir.parent / "masks.json", {"status": "ok", "frames": frames, "missing": []}
    )


def run_seed(seed: int, root: Path, args, registry) -> dict:
    work = root / f"seed{seed}"
    if work.exists():
        shutil.rmtree(work)
    dive = generate_dive(
        work / "dive", seed, n_objects=1, difficulty=args.difficulty, n_frames=args.frames,
        width=args.width, height=args.height, lens=args.lens,
    )  # fmt: skip
    spec = plan_dive(
        seed, 1, args.difficulty, args.frames, args.width, args.height, lens=args.lens
    )[0]
    scene = build_scene(spec, registry[spec.model])
    obj_dir = dive / spec.object_id
    preprocess_images(obj_dir / "frames", work / "images", dive / "overlay.png")
    n_images = len(list((work / "images").iterdir()))
    times = reconstruct(work, args.threads)
    masks = true_masks(obj_dir, work / "cameras.json", work / "gt_masks")
    t = time.perf_counter()
    segment_cloud.run(
        conf={"num_threads": args.threads},
        cloud=work / "dense.ply",
        dense=work / "dense.json",
        cameras=work / "cameras.json",
        masks=masks,
        masks_dir=work / "gt_masks",
        object=work / "cloud_object.ply",
        floor=work / "cloud_floor.ply",
        report=work / "cloud_segmentation.json",
    )
    times["segment_s"] = time.perf_counter() - t
    row = {"seed": seed, **score(work, obj_dir, scene, n_images), **times}
    if not args.keep:
        shutil.rmtree(work)
    return row


COLUMNS = [
    ("seed", "{:d}"), ("model", "{}"), ("frames", "{:d}"), ("registered", "{:.0%}"),
    ("cam_rms", "{:.3%}"), ("focal_err", "{:.2%}"), ("reproj_px", "{:.2f}"),
    ("n_sparse", "{:d}"), ("n_dense", "{:d}"), ("dense_ratio", "{:.0f}"), ("dense_med", "{:.3%}"),
    ("coverage", "{:.1%}"), ("precision", "{:.3f}"), ("recall", "{:.3f}"),
    ("sfm_s", "{:.0f}"), ("dense_s", "{:.0f}"), ("segment_s", "{:.0f}"),
]  # fmt: skip


def table(rows: list[dict]) -> str:
    head = " | ".join(name for name, _ in COLUMNS)
    lines = [head, " | ".join("---" for _ in COLUMNS)]
    for r in rows:
        lines.append(" | ".join(fmt.format(r[name]) for name, fmt in COLUMNS))
    return "\n".join(lines)


def aggregate(rows: list[dict], failed: list[int]) -> dict:
    """Counts of clips meeting each target (a clip sfm failed on meets none) and medians."""

    def med(key):
        return float(np.median([r[key] for r in rows])) if rows else None

    n = len(rows) + len(failed)
    return {
        "sfm_failed_seeds": failed,
        "clips_registered_90": f"{sum(r['registered'] >= 0.9 for r in rows)}/{n}",
        "cam_rms_below_1pct": f"{sum(r['cam_rms'] < 0.01 for r in rows)}/{n}",
        "focal_within_2pct": f"{sum(r['focal_err'] < 0.02 for r in rows)}/{n}",
        "reproj_below_1px": f"{sum(r['reproj_px'] < 1.0 for r in rows)}/{n}",
        "dense_ratio_20": f"{sum(r['dense_ratio'] >= 20 for r in rows)}/{n}",
        "dense_med_below_1pct": f"{sum(r['dense_med'] < 0.01 for r in rows)}/{n}",
        "coverage_70": f"{sum(r['coverage'] >= 0.7 for r in rows)}/{n}",
        "precision_90": f"{sum(r['precision'] >= 0.9 for r in rows)}/{n}",
        "recall_80": f"{sum(r['recall'] >= 0.8 for r in rows)}/{n}",
        **{f"median_{k}": med(k) for k, _ in COLUMNS[3:]},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0-9")
    parser.add_argument("--difficulty", default="normal")
    parser.add_argument("--lens", default="rov", help="rov, wide or pinhole (poseidon synth)")
    parser.add_argument("--frames", type=int, default=None, help="default: 30 to 60 drawn")
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--work", type=Path, default=None, help="default: a temporary folder")
    parser.add_argument("--keep", action="store_true", help="keep each seed's files")
    parser.add_argument("--json", type=Path, default=None, help="write rows and aggregate here")
    args = parser.parse_args()
    registry = load_registry()
    root = args.work or Path(tempfile.mkdtemp(prefix="eval_reconstruct-"))
    rows, failed = [], []
    for seed in seeds(args.seeds):
        try:
            rows.append(run_seed(seed, root, args, registry))
            print(table(rows[-1:]).splitlines()[-1], flush=True)
        except sfm.SfmError as exc:
            failed.append(seed)
            print(f"seed {seed}: {exc}", file=sys.stderr)
        if args.json:
            write_json(args.json, {"rows": rows, "aggregate": aggregate(rows, failed)})
    print(table(rows))
    print(json.dumps(aggregate(rows, failed), indent=1))


if __name__ == "__main__":
    main()
