"""The silhouette evidence: the posed CAD above the floor against masks rendered by OpenGL
with the floor occluding the buried part, as the segment stage's masks of a real frame are."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from poseidon.aggregate.silhouette import silhouette_fit
from poseidon.geometry.render import Renderer
from poseidon.geometry.transforms import invert, make_T
from poseidon.inputs.cad import load_registry
from survey_scene import pose_at_depth, views

W, H = 240, 180
K = np.array([[0.8 * W, 0, (W - 1) / 2], [0, 0.8 * W, (H - 1) / 2], [0, 0, 1]])


@pytest.fixture(scope="module")
def scene():
    """A barrel 0.3 m deep in a floor (the world frame), eight views of it, and its masks."""
    mesh = load_registry()["barrel"].load_mesh()
    T = pose_at_depth(mesh, Rotation.from_euler("xz", [85, 30], degrees=True).as_matrix(), 0.3)
    floor = trimesh.creation.box(extents=(8.0, 8.0, 0.02))
    floor.apply_translation([0, 0, -0.01])
    frames, masks = {}, {}
    with Renderer(W, H) as renderer:
        for i, T_floor2cam in enumerate(views(8)):
            out = renderer.render([mesh, floor], [T_floor2cam @ T, T_floor2cam], K, color=False)
            frames[f"{i:06d}"] = {"K": K, "T_cam2world": invert(T_floor2cam)}
            masks[f"{i:06d}"] = out.masks[0]
    samples, _ = trimesh.sample.sample_surface(mesh, 3000, seed=0)
    return samples, T, frames, masks


def test_the_true_pose_fits_the_masks_and_a_pose_10_cm_off_does_not(scene):
    samples, T, frames, masks = scene
    up, aside = make_T(np.eye(3), [0, 0, 0.1]) @ T, make_T(np.eye(3), [0.1, 0, 0]) @ T
    fit = silhouette_fit(samples, {"true": T, "up": up, "aside": aside}, np.eye(4), frames, masks)
    assert fit["silhouette_frames"] == 8
    # the hull of 3000 samples against the rasterised mesh: pixels at the rim only
    assert fit["true"] > 0.9
    # 10 cm shows a third more of the barrel above the floor, or moves it sideways
    assert fit["up"] < fit["true"] - 0.1
    assert fit["aside"] < fit["true"] - 0.1


def test_frames_without_a_mask_or_a_pose_below_the_floor_give_no_fit(scene):
    samples, T, frames, masks = scene
    sunk = make_T(np.eye(3), [0, 0, -2.0]) @ T
    some = {k: masks[k] for k in list(masks)[:3]}
    fit = silhouette_fit(samples, {"true": T, "sunk": sunk}, np.eye(4), frames, some)
    assert fit["silhouette_frames"] == 3 and fit["true"] > 0.9
    assert fit["sunk"] is None
    assert silhouette_fit(samples, {"true": T}, np.eye(4), frames, {})["true"] is None


def test_the_masks_veto_a_switch_of_rotation_mode_whose_outline_is_wrong(tmp_path):
    """refine_pose's check of a switch of rotation mode, from the files it reads: a depth
    charge standing nose down, 0.15 m deep, its masks rendered with the floor hiding the
    buried part, and the floor cloud around it. A switch from the wrong end up to the right
    one keeps the outline and stands; a switch to the charge lying on its side at the same
    place, which a one-sided cloud can fit, loses over a quarter of the IoU and is vetoed."""
    import cv2

    from poseidon.aggregate.refine_pose import mode_silhouettes, mode_vetoed
    from poseidon.core.ply import PointCloud, write_ply
    from poseidon.inputs.cad import cad_for

    cad = cad_for({"cad_model": "depth_charge"})
    mesh = cad.load_mesh()
    T = pose_at_depth(mesh, Rotation.from_euler("xy", [180, 8], degrees=True).as_matrix(), 0.15)
    floor = trimesh.creation.box(extents=(8.0, 8.0, 0.02))
    floor.apply_translation([0, 0, -0.01])
    (tmp_path / "masks").mkdir()
    frames = {}
    with Renderer(W, H) as renderer:
        for i, T_floor2cam in enumerate(views(8)):
            out = renderer.render([mesh, floor], [T_floor2cam @ T, T_floor2cam], K, color=False)
            frames[f"{i:06d}"] = {"K": K.tolist(), "T_cam2world": invert(T_floor2cam).tolist()}
            cv2.imwrite(
                str(tmp_path / "masks" / f"{i:06d}.png"), out.masks[0].astype(np.uint8) * 255
            )
    (tmp_path / "masks.json").write_text('{"missing": []}')
    rng = np.random.default_rng(0)
    ground = np.column_stack([rng.uniform(-2, 2, (3000, 2)), rng.normal(0, 0.005, 3000)])
    write_ply(
        tmp_path / "cloud_floor.ply",
        PointCloud(ground[np.linalg.norm(ground[:, :2], axis=1) > 0.4]),
    )
    flipped = T @ make_T(Rotation.from_euler("x", 180, degrees=True).as_matrix(), [0, 0, 0])
    lying = make_T(Rotation.from_euler("x", 90, degrees=True).as_matrix(), T[:3, 3])
    args = (cad, tmp_path, frames, tmp_path / "masks.json", tmp_path / "masks")
    conf = {"plane_threshold_m": 0.05, "plane_iterations": 500, "floor_radius_m": 2.5,
            "min_floor_points": 50, "seed": 0}  # fmt: skip

    right = mode_silhouettes(flipped, T, *args, conf)
    assert right["silhouette_frames"] == 8 and right["switched"] > 0.85
    assert not mode_vetoed(right, 0.8)
    wrong = mode_silhouettes(T, lying, *args, conf)
    assert wrong["voted"] > 0.85 and wrong["switched"] < 0.75 * wrong["voted"]
    assert mode_vetoed(wrong, 0.8) and not mode_vetoed(wrong, 0.0)
    # no floor to cut the CAD at: the cloud's switch stands
    none = mode_silhouettes(T, lying, *args, {**conf, "floor_radius_m": 0.3})
    assert none["switched"] is None and "no floor" in none["reason"]
    assert not mode_vetoed(none, 0.8)
