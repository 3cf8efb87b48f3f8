"""Coarse pose: a rendered query of a known pose is retrieved and solved; the stage's files."""

from __future__ import annotations

import json
import os

import cv2
import numpy as np
import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from poseidon.evaluate.bop import mssd  # noqa: E402
from poseidon.geometry.render import Renderer  # noqa: E402
from poseidon.geometry.symmetry import closest_symmetric_rotation  # noqa: E402
from poseidon.geometry.transforms import rotation_angle  # noqa: E402
from poseidon.inputs.cad import load_registry  # noqa: E402
from poseidon.pose import coarse_pose as cp  # noqa: E402
from poseidon.pose import contour, crops, pnp  # noqa: E402
from poseidon.pose import templates as tp  # noqa: E402
from poseidon.pose.viewsphere import AMBIENT, LIGHTS, rot_z  # noqa: E402

CONF = {
    "backend": "silhouette",
    "n_viewpoints": 20,
    "n_inplane": 6,
    "crop_size": 224,
    "n_words": 256,
}
K = np.array([[700.0, 0, 330], [0, 700, 235], [0, 0, 1]])
W, H = 640, 480


@pytest.fixture(scope="module")
def barrel():
    return load_registry()["barrel"]


@pytest.fixture(scope="module")
def tset(barrel, tmp_path_factory):
    folder, _ = tp.ensure_templates(barrel, CONF, tmp_path_factory.mktemp("templates"))
    return tp.load_templates(folder)


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def query_pose(tset, template_id: int, roll: float, off: float) -> np.ndarray:
    """The pose of a template, rolled by ``roll``, at 3.2 m, off the optical axis by ``off``."""
    T = tset.T_obj2cam[template_id].copy()
    T[:3, :3] = rot_z(roll) @ T[:3, :3]
    T[:3, 3] = [0.0, 0.0, 3.2]
    R = _rot_x(off)
    out = np.eye(4)
    out[:3, :3] = R @ T[:3, :3]
    out[:3, 3] = R @ T[:3, 3]
    return out


def render_query(barrel, T):
    with Renderer(W, H) as r:
        o = r.render([barrel.load_mesh()], [T], K, lights=LIGHTS, ambient=AMBIENT)
    return o.color, o.masks[0]


@pytest.mark.parametrize("template_id,roll,refine", [(47, 0.0, False), (70, 0.2, True)])
def test_known_pose_is_retrieved_and_recovered(barrel, tset, template_id, roll, refine):
    """PnP alone on a template's view; the contour fit when the view is between templates."""
    T = query_pose(tset, template_id, roll, 0.12)
    image, mask = render_query(barrel, T)
    # 5 px in these 224 px crops is FoundPose's 10 px in 420 px ones.
    conf = {"mask_margin_m": 0.0, "ransac_threshold_px": 5.0}
    refiner = cp.make_refiner(tset) if refine else None
    hyps = cp.estimate_frame(image, mask, K, tset, cp.make_extractor(tset.conf), conf, refiner)
    if refiner is not None:
        refiner.close()
    assert len(hyps) == 5
    # Retrieval: a template showing the object as the query's crop camera sees it (up to the
    # barrel's symmetries) is among the hypotheses.
    crop = crops.query_crop(image, mask, K, CONF["crop_size"], 0.2)
    R_q = crop.R_cam2crop @ T[:3, :3]
    angles = [
        np.degrees(
            rotation_angle(
                closest_symmetric_rotation(
                    tset.T_obj2cam[h["template_id"]][:3, :3], R_q, barrel.symmetries
                ),
                R_q,
            )
        )
        for h in hyps
    ]
    assert min(angles) < 20
    best = hyps[0]
    assert best["inliers"] > 30 and 0 < best["inlier_ratio"] <= 1 and best["similarity"] > 0.8
    # PnP: the pose within a few centimetres (MSSD, symmetry-aware) for a 1.3 m object at 3.2 m.
    syms = barrel.symmetry_transforms(max_step_rad=0.02)
    pts = barrel.load_mesh().vertices
    errs = [mssd(h["R"], h["t"], T[:3, :3], T[:3, 3], pts, syms) for h in hyps]
    assert min(errs) < 0.04 and errs[0] < 0.1
    assert np.linalg.norm(hyps[int(np.argmin(errs))]["t"] - T[:3, 3]) < 0.05


def test_retrieval_only_pose_fills_the_crop_the_same_way(tset):
    T = cp.template_pose_in_crop(tset, 5, tset.K[5] * [[2, 1, 1], [1, 2, 1], [1, 1, 1]])
    np.testing.assert_allclose(T[:3, :3], tset.T_obj2cam[5][:3, :3])
    np.testing.assert_allclose(T[2, 3], 2 * tset.T_obj2cam[5][2, 3])


def test_cyclic_matches_of_identical_patches_are_the_identity():
    rng = np.random.default_rng(0)
    desc = rng.normal(size=(50, 8))
    px = rng.uniform(0, 200, (50, 2))
    qi, ti = pnp.cyclic_matches(desc, px, desc[::-1], 20)
    assert len(qi) == 20
    np.testing.assert_array_equal(ti, 49 - qi)


def test_margin_erodes_by_meters_at_the_objects_range():
    mask = np.zeros((400, 400), np.uint8)
    cv2.circle(mask, (200, 200), 100, 1, -1)
    area_m2 = np.pi * 0.5**2  # a 1 m disc: 100 px radius is 200 px per meter
    out = cp.erode_margin(mask.astype(bool), area_m2, 0.05)
    radius = np.sqrt(out.sum() / np.pi)
    assert radius == pytest.approx(90, abs=1.5)


def _object_folder(barrel, tset, root, template_ids, no_camera=None):
    """images/, masks/, masks.json and cameras.json of renders of ``template_ids``' views;
    frame ``no_camera`` failed in sfm."""
    (root / "images").mkdir(parents=True)
    (root / "masks").mkdir()
    cams = {"units": "unscaled", "frames": {}, "failed": [no_camera] if no_camera else []}
    for k, tid in enumerate(template_ids):
        stem = f"{k + 1:06d}"
        image, mask = render_query(barrel, query_pose(tset, tid, 0.1, 0.05))
        cv2.imwrite(str(root / "images" / f"{stem}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(root / "masks" / f"{stem}.png"), mask.astype(np.uint8) * 255)
        if stem != no_camera:
            cams["frames"][stem] = {
                "K": K.tolist(),
                "T_cam2world": np.eye(4).tolist(),
                "width": W,
                "height": H,
            }
    (root / "cameras.json").write_text(json.dumps(cams))
    (root / "masks.json").write_text(json.dumps({"frames": {}, "missing": []}))
    return root


def test_main_writes_hypotheses_and_lists_what_is_missing(barrel, tset, tmp_path):
    obj = _object_folder(barrel, tset, tmp_path / "obj", (10, 47, 80), no_camera="000003")
    cams = json.loads((obj / "cameras.json").read_text())
    out = cp.estimate_object({}, obj / "images", obj / "masks.json", obj / "cameras.json", tset)
    assert out["status"] == "ok" and out["backend"] == "silhouette" and out["units"] == "m"
    assert sorted(out["frames"]) == ["000001", "000002"] and out["missing"] == ["000003"]
    for hyps in out["frames"].values():
        assert len(hyps) == 5
        for h in hyps:
            assert set(h) == {
                "R",
                "t",
                "template_id",
                "score",
                "inliers",
                "inlier_ratio",
                "similarity",
                "fit",
            }
            R = np.asarray(h["R"])
            np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-6)
            assert np.asarray(h["t"])[2] > 0
    # A failed upstream stage is passed on, not run.
    (obj / "cameras.json").write_text(json.dumps({**cams, "status": "sfm: no model"}))
    out = cp.estimate_object({}, obj / "images", obj / "masks.json", obj / "cameras.json", tset)
    assert out["status"] == "sfm: no model" and out["frames"] == {}


def test_a_helper_process_gives_the_same_hypotheses_and_a_failed_one_loses_none(
    barrel, tset, tmp_path, monkeypatch
):
    monkeypatch.setattr(cp, "MIN_SPLIT_FRAMES", 2)
    obj = _object_folder(barrel, tset, tmp_path / "obj", (10, 47, 80, 33))
    files = {"images": obj / "images", "masks": obj / "masks.json", "cameras": obj / "cameras.json"}
    one = cp.estimate_object({}, files["images"], files["masks"], files["cameras"], tset)
    cp.run(**files, templates=tset.root, hypotheses=tmp_path / "two.json", threads=2)
    two = json.loads((tmp_path / "two.json").read_text())
    assert list(two["frames"]) == ["000001", "000002", "000003", "000004"]
    assert two["frames"] == json.loads(json.dumps(one["frames"]))
    # A helper that cannot start (no templates there): its frames are done by the parent.
    broken = cp.FrameHelper(**files, templates=tmp_path / "nowhere", conf={})
    out = cp.estimate_object(
        {}, files["images"], files["masks"], files["cameras"], tset, helper=broken
    )
    assert out["frames"] == one["frames"]


def test_outline_facing_the_floor_is_left_out():
    mask = np.zeros((120, 120), bool)
    mask[30:90, 20:100] = True
    crop = crops.Crop(
        np.zeros((120, 120, 3), np.uint8), mask, np.eye(3), np.eye(3), np.ones((120, 120), bool)
    )
    every = contour.query_outline(crop, 1.0)
    kept = contour.query_outline(crop, 1.0, floor_side_deg=60.0)
    assert (every[:, 1] == 89).sum() > 70  # the bottom edge is there...
    bottom = (kept[:, 1] == 89) & (kept[:, 0] > 25) & (kept[:, 0] < 95)
    assert bottom.sum() == 0  # ...and faces down: left out
    assert (kept[:, 1] == 30).sum() > 70 and len(kept) > 0.6 * len(every)
