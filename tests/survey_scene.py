"""Hand-made stage files for the survey tests: ``object_results`` writes what the upstream
stages would (images, masks, hypotheses, cameras, clouds) for a known pose, then runs scale,
refine_pose and burial on them."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import open3d as o3d
import trimesh
from scipy.spatial.transform import Rotation

from poseidon.aggregate import burial, refine_pose, scale
from poseidon.core.io import write_json
from poseidon.geometry.render import Renderer
from poseidon.geometry.transforms import apply, invert, make_T
from poseidon.inputs.cad import load_registry

BY_OBJECT = ("burial", "masks", "hypotheses", "cameras")
"""The stage files dive_table reads of each object, as lists in the objects' order."""

REFINE = {"icp_samples": 500, "icp_rounds": 2, "coat_m": 0.0}  # the clouds are the bare CAD
LAT0, LON0 = 33.6140, -118.4250


def look_at(eye, target) -> np.ndarray:
    """``T_floor2cam`` of an OpenCV camera at ``eye`` looking at ``target`` (floor z up)."""
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    return invert(make_T(np.column_stack([x, np.cross(z, x), z]), eye))


def views(n: int, radius=3.0, height=1.8) -> list[np.ndarray]:
    angles = np.linspace(-0.9, 0.9, n)
    eyes = np.column_stack([radius * np.sin(angles), -radius * np.cos(angles), np.full(n, height)])
    return [look_at(e, [0, 0, 0.2]) for e in eyes]


def pose_at_depth(mesh: trimesh.Trimesh, R: np.ndarray, depth: float) -> np.ndarray:
    """``T_obj2floor`` with rotation ``R`` and the lowest vertex ``depth`` below the floor."""
    z = (np.asarray(mesh.vertices) @ R.T)[:, 2].min()
    return make_T(R, [0.0, 0.0, -depth - z])


def write_cloud(path: Path, points: np.ndarray) -> None:
    pc = o3d.geometry.PointCloud()
    pc.points = o3d.utility.Vector3dVector(points)
    o3d.io.write_point_cloud(str(path), pc)


def aggregate(p: dict, segmentation: Path | None = None) -> dict:
    """scale, refine_pose and burial of the stage files ``p`` (see :func:`object_results`);
    burial.json's content."""
    scale.run(
        hypotheses=p["hypotheses"],
        cameras=p["cameras"],
        cloud_object=p["clouds"]["cloud_object"],
        cloud_floor=p["clouds"]["cloud_floor"],
        scale=p["scale"],
        scaled=p["scaled"],
        segmentation=segmentation,
    )
    refine_pose.run(
        hypotheses=p["hypotheses"],
        scale=p["scale"],
        scaled=p["scaled"],
        pose=p["pose"],
        cad=p["cad"],
        masks=p["masks"],
        masks_dir=Path(p["masks"]).parent / "masks",
        conf=REFINE,
    )
    return burial.run(
        pose=p["pose"],
        scale=p["scale"],
        scaled=p["scaled"],
        cameras=p["cameras"],
        burial=p["burial"],
        cad=p["cad"],
        masks=p["masks"],
        masks_dir=Path(p["masks"]).parent / "masks",
    )


def object_results(
    folder: Path,
    cad_name: str = "barrel",
    depth: float = 0.3,
    n_frames: int = 6,
    size=(192, 144),
    seed: int = 0,
    s: float = 0.4,
    label: bool = True,
) -> dict:
    """Stage files of one object in ``folder`` (results/<dive>/<object>/) and, with ``label``,
    its ``gt.json`` there too; returns the paths by name and the true T_obj2floor."""
    rng = np.random.default_rng(seed)
    cad = load_registry()[cad_name]
    mesh = cad.load_mesh()
    T_obj2floor = pose_at_depth(
        mesh, Rotation.from_euler("x", 80 + 5 * seed, True).as_matrix(), depth
    )
    w, h = size
    K = np.array([[0.9 * w, 0, (w - 1) / 2], [0, 0.9 * w, (h - 1) / 2], [0, 0, 1]])
    folder = Path(folder)
    images = folder / "undistorted" / "images"  # a pinhole lens: the frames as they were
    for sub in (images, folder / "masks"):
        sub.mkdir(parents=True, exist_ok=True)
    hyps, cams, masks, gt_frames = {}, {}, {}, {}
    with Renderer(w, h) as renderer:
        for i, T_floor2cam in enumerate(views(n_frames)):
            stem = f"{i + 1:06d}"
            T = T_floor2cam @ T_obj2floor
            out = renderer.render([mesh], [T], K, ambient=0.3)
            background = cv2.GaussianBlur(
                rng.integers(40, 110, (h, w, 3)).astype(np.uint8), (0, 0), 3
            )
            img = np.where(out.masks[0][..., None], out.color, background * [0.6, 1.0, 0.9])
            cv2.imwrite(str(images / f"{stem}.png"), img.astype(np.uint8))
            cv2.imwrite(str(folder / "masks" / f"{stem}.png"), out.masks[0].astype(np.uint8) * 255)
            ys, xs = np.nonzero(out.masks[0])
            masks[stem] = {
                "backend": "provided",
                "mask": f"{stem}.png",
                "score": 1.0,
                "box": [int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1],
                "area": int(out.masks[0].sum()),
            }
            T_cam2world = invert(T_floor2cam)
            T_cam2world[:3, 3] /= s
            cams[stem] = {"K": K, "T_cam2world": T_cam2world, "width": w, "height": h}
            frame = []
            for j in range(5):
                noise = Rotation.from_rotvec(rng.normal(scale=0.02 if j == 0 else 0.4, size=3))
                t = T[:3, 3] + rng.normal(scale=0.02, size=3)
                if j == 3:
                    t = 1.6 * t  # a range error, as monocular failures mostly are
                frame.append(
                    {
                        "R": T[:3, :3] @ noise.as_matrix(),
                        "t": t,
                        "template_id": j,
                        "score": 1.0 - 0.1 * j,
                        "inliers": 40 - 5 * j,
                        "inlier_ratio": 0.8 - 0.1 * j,
                        "similarity": 0.7 - 0.05 * j,
                    }
                )
            hyps[stem] = frame
            gt_frames[stem] = {"T_obj2cam": T, "T_floor2cam": T_floor2cam}
    samples, _ = trimesh.sample.sample_surface(mesh, 3000, seed=seed)
    posed = apply(T_obj2floor, samples)
    floor = np.column_stack([rng.uniform(-2, 2, (3000, 2)), rng.normal(0, 0.005, 3000)])
    paths = {
        k: folder / f"{k}.json"
        for k in ("hypotheses", "cameras", "masks", "scale", "pose", "burial")
    }
    write_cloud(folder / "cloud_object.ply", posed[posed[:, 2] > 0.01] / s)
    write_cloud(folder / "cloud_floor.ply", floor / s)
    write_json(folder / "cloud_segmentation.json", {"stage": "segment_cloud", "status": "ok"})
    write_json(
        paths["hypotheses"], {"units": "m", "backend": "foundpose", "frames": hyps, "missing": []}
    )
    write_json(paths["cameras"], {"units": "unscaled", "frames": cams, "failed": []})
    write_json(
        paths["masks"], {"units": "px", "backend": "provided", "frames": masks, "missing": []}
    )
    clouds = {
        "cloud_object": folder / "cloud_object.ply",
        "cloud_floor": folder / "cloud_floor.ply",
    }
    paths.update(images=images, scaled=folder / "scaled", clouds=clouds, cad=cad)
    aggregate(paths)
    if label:
        gt = {
            "units": "m",
            "burial_depth_m": depth,
            "K": K,
            "width": w,
            "height": h,
            "T_obj2floor": T_obj2floor,
            "frames": gt_frames,
        }
        paths["gt"] = write_json(folder / "gt.json", gt)
    paths["T_obj2floor"] = T_obj2floor
    return paths


SETTINGS = {"name": "d1", "date": "2021-07-02", "dump_years": [1947, 1961]}
