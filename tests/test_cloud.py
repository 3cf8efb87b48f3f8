"""Point clouds: PLY round trips, projection, outliers, and segment_cloud on a true scene."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from poseidon.core.io import write_json
from poseidon.core.ply import PointCloud
from poseidon.geometry.render import Renderer
from poseidon.geometry.transforms import invert, make_T
from poseidon.inputs.cad import load_registry
from poseidon.reconstruct.segment_cloud import (
    View,
    depth_points,
    read_ply,
    run,
    segment_cloud,
    statistical_outliers,
    write_ply,
)
from poseidon.synth import build_scene, plan_dive

W, H = 320, 240


def test_ply_round_trip_keeps_points_colours_normals_and_comments(tmp_path):
    rng = np.random.default_rng(0)
    n = rng.normal(size=(50, 3))
    cloud = PointCloud(
        rng.normal(size=(50, 3)),
        rng.integers(0, 256, (50, 3)).astype(np.uint8),
        (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(np.float32),
    )
    path = write_ply(tmp_path / "c.ply", cloud, ["backend cpu"])
    assert b"comment backend cpu" in path.read_bytes()[:200]
    back = read_ply(path)
    np.testing.assert_allclose(back.points, cloud.points, atol=1e-6)
    np.testing.assert_array_equal(back.colors, cloud.colors)
    np.testing.assert_allclose(back.normals, cloud.normals, atol=1e-6)
    bare = read_ply(write_ply(tmp_path / "p.ply", PointCloud(cloud.points)))
    assert bare.colors is None and bare.normals is None and len(bare) == 50


def test_read_ascii_ply(tmp_path):
    text = (
        "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
        "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
        "end_header\n0 1 2 255 0 0\n3 4 5 0 255 0\n"
    )
    (tmp_path / "a.ply").write_text(text)
    cloud = read_ply(tmp_path / "a.ply")
    np.testing.assert_allclose(cloud.points, [[0, 1, 2], [3, 4, 5]])
    np.testing.assert_array_equal(cloud.colors, [[255, 0, 0], [0, 255, 0]])


def test_view_projects_like_opencv():
    K = np.array([[500.0, 0, 320], [0, 510.0, 240], [0, 0, 1]])
    rvec, tvec = np.array([0.1, -0.2, 0.05]), np.array([0.3, -0.1, 2.0])
    T_world2cam = make_T(cv2.Rodrigues(rvec)[0], tvec)
    pts = np.random.default_rng(1).uniform(-1, 1, (20, 3))
    uv, z = View(K, invert(T_world2cam), 640, 480).project(pts)
    ref, _ = cv2.projectPoints(pts, rvec, tvec, K, None)
    np.testing.assert_allclose(uv, ref.reshape(-1, 2), atol=1e-6)
    np.testing.assert_allclose(z, (pts @ T_world2cam[:3, :3].T + tvec)[:, 2])


def test_statistical_outliers_finds_isolated_points():
    rng = np.random.default_rng(2)
    pts = np.vstack([rng.normal(0, 0.01, (2000, 3)), [[1.0, 1.0, 1.0], [-0.5, 0.7, 0.2]]])
    out = statistical_outliers(pts, 20, 2.0)
    assert out[-2:].all()
    assert out[:-2].mean() < 0.05


@pytest.fixture(scope="module")
def true_scene():
    """Exact surface points of a synthetic clip (floor and object labelled), its cameras and
    its true object masks."""
    spec = plan_dive(5, 1, "normal", 24, W, H)[0]
    scene = build_scene(spec, load_registry()[spec.model])
    views, masks, pts, labels = {}, {}, [], []
    grid = np.zeros((H, W), bool)
    grid[::3, ::3] = True
    with Renderer(W, H) as renderer:
        for k in range(0, 24, 2):
            T_floor2cam = scene.T_world2cam[k] @ scene.T_floor2world
            out = renderer.render(
                [scene.floor.mesh, scene.coat],
                [T_floor2cam, T_floor2cam @ scene.T_obj2floor],
                scene.K,
                color=False,
            )
            stem = f"{k + 1:06d}"
            views[stem] = View(scene.K, invert(scene.T_world2cam[k]), W, H)
            masks[stem] = out.masks[1]
            for label, mask in enumerate(out.masks):
                p = depth_points(out.depth, scene.K, views[stem].T_cam2world, grid & mask)
                pts.append(p)
                labels.append(np.full(len(p), label, bool))
    rng = np.random.default_rng(3)
    points = np.concatenate(pts)
    points += rng.normal(0, 0.003, points.shape)
    return points, np.concatenate(labels), views, masks


def test_segment_cloud_precision_and_recall_with_true_masks(true_scene):
    points, is_object, views, masks = true_scene
    obj, counts = segment_cloud(points, views, masks, {})
    precision = is_object[obj].mean()
    recall = obj[is_object].mean()
    assert precision >= 0.95, precision
    assert recall >= 0.9, recall
    assert counts["n_object"] + counts["n_floor"] == len(points) == counts["n_points"]
    assert counts["n_masks"] == len(masks)


def test_occlusion_test_keeps_floor_behind_the_object_out(true_scene):
    """Without the visibility test (the paper's bare rule), floor points hidden behind the
    object land in its masks and pass as object."""
    points, is_object, views, masks = true_scene
    bare, _ = segment_cloud(points, views, masks, {"occlusion_tol": None})
    seen, _ = segment_cloud(points, views, masks, {})
    assert is_object[seen].mean() > is_object[bare].mean() + 0.05


def test_min_ratio_trades_recall_for_precision(true_scene):
    points, is_object, views, masks = true_scene
    loose, _ = segment_cloud(points, views, masks, {"min_ratio": 0.2})
    strict, _ = segment_cloud(points, views, masks, {"min_ratio": 0.9})
    assert loose.sum() > strict.sum()
    assert is_object[strict].mean() >= is_object[loose].mean()


def test_main_writes_both_clouds_and_counts(tmp_path, true_scene):
    points, is_object, views, masks = true_scene
    stems = sorted(views)
    rgb = np.full((len(points), 3), 128, np.uint8)
    write_ply(tmp_path / "dense.ply", PointCloud(points, rgb))
    frames = {
        s: {"K": v.K, "T_cam2world": v.T_cam2world, "width": W, "height": H}
        for s, v in views.items()
    }
    write_json(tmp_path / "cameras.json", {"units": "unscaled", "frames": frames, "failed": []})
    write_json(tmp_path / "dense.json", {"stage": "dense", "status": "ok"})
    (tmp_path / "masks").mkdir()
    for s in stems:
        cv2.imwrite(str(tmp_path / "masks" / f"{s}.png"), masks[s].astype(np.uint8) * 255)
    # A frame without detection is not evidence that the point is floor: it is skipped.
    cv2.imwrite(str(tmp_path / "masks" / f"{stems[0]}.png"), np.zeros((H, W), np.uint8))
    (tmp_path / "masks.json").write_text(json.dumps({"missing": [stems[0]]}))
    out = run(
        cloud=tmp_path / "dense.ply",
        dense=tmp_path / "dense.json",
        cameras=tmp_path / "cameras.json",
        masks=tmp_path / "masks.json",
        masks_dir=tmp_path / "masks",
        object=tmp_path / "cloud_object.ply",
        floor=tmp_path / "cloud_floor.ply",
        report=tmp_path / "cloud_segmentation.json",
    )
    report = json.loads(out.read_text())
    obj, floor = read_ply(tmp_path / "cloud_object.ply"), read_ply(tmp_path / "cloud_floor.ply")
    assert len(obj) == report["n_object"] and len(floor) == report["n_floor"]
    assert len(obj) + len(floor) == len(points)
    assert report["n_masks"] == len(stems) - 1
    assert report["params"]["min_ratio"] == 0.5
    assert obj.colors is not None and (obj.colors == 128).all()
