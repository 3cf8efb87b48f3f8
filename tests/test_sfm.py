"""Structure-from-motion on a short synthetic clip (a distortion-free lens: see
test_undistort.py for wide-angle, distorted ones), scored against its true cameras."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pycolmap
import pytest

from poseidon.core.io import read_json
from poseidon.core.ply import read_ply
from poseidon.core.schemas import schema_errors
from poseidon.geometry.align import align_cameras, alignment_rms, sim3_matrix, umeyama
from poseidon.geometry.transforms import invert, make_T, rotation_angle
from poseidon.reconstruct import colmap_camera, dense, segment_cloud, sfm, undistort
from poseidon.reconstruct.preprocess import preprocess_images
from poseidon.segment import segment
from poseidon.synth import generate_dive

SEED, N_FRAMES, W, H = 5, 24, 480, 270
CLIP = slice(5, 19)
"""14 consecutive frames of the 24-frame fly-by: about 5 degrees apart."""


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """Preprocessed frames of the clip and its ground truth."""
    root = tmp_path_factory.mktemp("sfm")
    dive = generate_dive(
        root / "dive", SEED, n_objects=1, n_frames=N_FRAMES, width=W, height=H, lens="pinhole"
    )
    obj = next(p for p in dive.iterdir() if p.is_dir())
    frames = root / "frames"
    frames.mkdir()
    for path in sorted((obj / "frames").iterdir())[CLIP]:
        shutil.copy(path, frames / path.name)
    preprocess_images(frames, root / "images", dive / "overlay.png")
    return root / "images", read_json(obj / "gt.json")


def score(cameras: dict, gt: dict) -> dict:
    """Registered fraction, camera-centre RMS (similarity-aligned) over the mean distance to
    the object, focal error."""
    stems = sorted(cameras["frames"])
    est = np.array([cameras["frames"][s]["T_cam2world"] for s in stems])[:, :3, 3]
    T_cam2obj = [invert(np.array(gt["frames"][s]["T_obj2cam"])) for s in stems]
    true = np.array(T_cam2obj)[:, :3, 3]
    K = np.array(cameras["frames"][stems[0]]["K"])
    return {
        "registered": len(stems) / (len(stems) + len(cameras["failed"])),
        "rms": alignment_rms(est, true) / np.linalg.norm(true, axis=1).mean(),
        "focal": K[0, 0] / gt["K"][0][0] - 1.0,
        "K": K,
    }


@pytest.fixture(scope="module")
def estimated(clip, tmp_path_factory):
    """Unknown intrinsics (the default model, with radial distortion); the principal point
    stays at the centre (a short clip does not constrain it)."""
    images, _ = clip
    out = tmp_path_factory.mktemp("estimated")
    conf = {"refine_principal_point": False, "num_threads": 2}
    sfm.run(conf=conf, images=images, model=out / "sfm", report=out / "cameras.json")
    return out


def test_unknown_intrinsics_recover_cameras_and_focal(clip, estimated):
    _, gt = clip
    cameras = read_json(estimated / "cameras.json")
    s = score(cameras, gt)
    assert s["registered"] >= 0.9
    assert s["rms"] < 0.01, s
    assert abs(s["focal"]) < 0.05, s  # the initial guess, 1.2 x 480 px, is 54 % off
    assert cameras["reprojection_error_px"] < 1.0
    # A distortion-free lens: what radial distortion sfm finds moves no pixel by 2 px (1.43 px
    # measured once at the corners, when sfm still matched and mapped on several threads).
    camera = colmap_camera.colmap_camera(cameras["camera"])
    assert camera.model.name == "RADIAL"
    assert undistort.lens_shift_px(camera) < 2.0, camera
    assert cameras["units"] == "unscaled" and cameras["n_points3D"] > 200
    frame = next(iter(cameras["frames"].values()))
    assert (frame["width"], frame["height"]) == (W, H)
    T = np.array(frame["T_cam2world"])
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)


def test_a_clip_the_strict_thresholds_stop_is_mapped_again_under_the_relaxed_ones(clip, tmp_path):
    """Turbid water and marine snow leave neighbouring frames a few dozen matches, too few
    for COLMAP's registration thresholds (here raised past what the clip's frames have):
    the relaxed pass registers the clip, focal length within 5 %. A model with fewer of the
    frames than min_registered_fraction (a noise frame that no threshold registers, against
    a fraction of 1) fails the object with the count in its status."""
    images, gt = clip
    stop = {"abs_pose_min_num_inliers": 100000}
    conf = {"refine_principal_point": False, "num_threads": 2, "retry_focal_factors": []}
    sfm.run(conf={**conf, "mapper": stop}, images=images, model=tmp_path / "a",
            report=tmp_path / "a.json")  # fmt: skip
    cameras = read_json(tmp_path / "a.json")
    s = score(cameras, gt)
    assert cameras["status"] == "ok" and s["registered"] >= 0.9 and abs(s["focal"]) < 0.05, s
    local = tmp_path / "images"
    shutil.copytree(images, local)
    noise = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    cv2.imwrite(str(local / "000099.png"), noise)
    sfm.run(conf={**conf, "min_registered_fraction": 1.0}, images=local,
            model=tmp_path / "b", report=tmp_path / "b.json")  # fmt: skip
    failed = read_json(tmp_path / "b.json")
    assert failed["status"].startswith("sfm: only 14 of 15 frames registered"), failed["status"]
    assert failed["frames"] == {} and len(failed["failed"]) == 15


def test_model_files_and_time_order_in_database(estimated):
    for name in ("cameras.bin", "images.bin", "points3D.bin", "database.db"):
        assert (estimated / "sfm" / name).is_file()
    assert not [p for p in (estimated / "sfm").iterdir() if p.is_dir()]
    db = pycolmap.Database.open(estimated / "sfm" / "database.db")
    images = sorted(db.read_all_images(), key=lambda im: im.image_id)
    n_cameras = db.num_cameras()
    db.close()
    names = [im.name for im in images]
    assert names == sorted(names) and n_cameras == 1
    rec = pycolmap.Reconstruction(estimated / "sfm")
    assert rec.num_cameras() == 1 and rec.num_reg_images() >= 13


CROP = [10, 20, 10 + W, 20 + H]
"""The clip's frames as the crop of a larger frame: cameras are given for that frame."""


def run_with_camera(images, tmp_path, camera: dict):
    """sfm of ``images`` with dive.yaml's ``camera`` of the uncropped frame, into tmp_path."""
    return sfm.run(
        conf={"num_threads": 2},
        images=images,
        model=tmp_path / "sfm",
        report=tmp_path / "cameras.json",
        camera=camera,
        crop=CROP,
    )


def test_known_camera_is_kept_and_a_bad_frame_is_listed_as_failed(clip, tmp_path):
    images, gt = clip
    local = tmp_path / "images"
    shutil.copytree(images, local)
    noise = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    cv2.imwrite(str(local / "000099.png"), noise)
    K = np.array(gt["K"])
    params = [K[0, 0], K[1, 1], K[0, 2] + 10, K[1, 2] + 20, 0.0, 0.0, 0.0, 0.0]
    camera = {"model": "OPENCV", "params": params}
    out = run_with_camera(local, tmp_path, camera)
    cameras = read_json(tmp_path / "cameras.json")
    assert cameras["calibration"] == "dive.yaml"
    assert "000099" in cameras["failed"]
    s = score({**cameras, "failed": []}, gt)
    np.testing.assert_allclose(s["K"], K, atol=1e-6)
    assert cameras["camera"]["model"] == "OPENCV"
    np.testing.assert_allclose(cameras["camera"]["params"][4:], 0.0)
    assert s["rms"] < 0.01, s
    assert out == tmp_path / "cameras.json"


def test_a_given_principal_point_is_held_and_the_rest_of_the_lens_estimated(clip, tmp_path):
    """The dive gives the principal point of the uncropped frame alone: sfm holds it (moved
    into the crop, COLMAP's half pixel on the way in and out) and estimates f and distortion."""
    images, gt = clip
    K = np.array(gt["K"])
    run_with_camera(images, tmp_path, {"principal_point": [K[0, 2] + 10, K[1, 2] + 20]})
    cameras = read_json(tmp_path / "cameras.json")
    assert cameras["calibration"] == "principal point from dive.yaml"
    assert cameras["camera"]["model"] == "RADIAL"
    np.testing.assert_allclose(cameras["camera"]["params"][1:3], K[:2, 2], atol=1e-9)
    pp = pycolmap.Reconstruction(tmp_path / "sfm").cameras[1].params[1:3]
    np.testing.assert_allclose(pp, K[:2, 2] + 0.5, atol=1e-9)
    s = score(cameras, gt)
    assert s["rms"] < 0.01 and abs(s["focal"]) < 0.05, s  # f starts at 0.7 x 480 px: 35 % off


def test_matching_mode_and_camera_checks():
    conf = dict(sfm.default_conf)
    assert sfm.matching_mode(conf) == "retrieval"
    assert sfm.matching_mode({**conf, "matching": "sequential"}) == "sequential"
    with pytest.raises(ValueError, match="matching: expected one of retrieval"):
        sfm.matching_mode({**conf, "matching": "auto"})
    assert colmap_camera.known_camera(None) is None
    pinhole = {"model": "SIMPLE_PINHOLE", "params": [500, 320, 240]}
    assert colmap_camera.known_camera(pinhole, [20, 10, 0, 0])[1] == [500.0, 300.5, 230.5]
    with pytest.raises(ValueError, match="takes 4 numbers"):
        colmap_camera.known_camera({"model": "PINHOLE", "params": [500, 320, 240]})
    with pytest.raises(ValueError, match="takes 8 numbers"):
        colmap_camera.known_camera({"model": "OPENCV", "params": [1, 2, 3, 4]})
    with pytest.raises(ValueError, match="camera.model"):
        colmap_camera.known_camera({"model": "KANNALA", "params": [1, 2, 3, 4]})
    given = {"principal_point": [320, 240]}
    assert colmap_camera.known_camera(given) is None
    assert colmap_camera.given_principal_point(given, [20, 10, 0, 0]) == [300.5, 230.5]
    assert colmap_camera.given_principal_point(None) is None
    with pytest.raises(ValueError, match="either 'params'"):
        colmap_camera.given_principal_point({**given, "params": [500, 320, 240]})
    with pytest.raises(ValueError, match="expected \\[cx, cy\\]"):
        colmap_camera.given_principal_point({"principal_point": [320, float("nan")]})
    with pytest.raises(ValueError, match="camera.model"):
        colmap_camera.given_principal_point({**given, "model": "KANNALA"})
    dive = {"name": "d", "date": "2023-05-01", "camera": {**given, "model": "RADIAL"}}
    assert schema_errors(dive, "dive", "dive.yaml") == []
    assert schema_errors({**dive, "camera": {"model": "RADIAL"}}, "dive", "dive.yaml")
    opencv = {"model": "OPENCV", "params": [500, 510, 320, 240, -0.2, 0.05, 0.001, 0.0]}
    assert colmap_camera.known_camera(opencv, [20, 10, 0, 0])[1] == [
        500.0, 510.0, 300.5, 230.5, -0.2, 0.05, 0.001, 0.0
    ]  # fmt: skip


def test_clip_without_overlap_fails_the_object_and_later_stages_pass_it_on(tmp_path):
    images = tmp_path / "images"
    images.mkdir()
    rng = np.random.default_rng(1)
    for k in range(3):
        cv2.imwrite(str(images / f"{k:06d}.png"), rng.integers(0, 256, (120, 160, 3), np.uint8))
    sfm.run(
        conf={"num_threads": 1}, images=images, model=tmp_path / "sfm", report=tmp_path / "sfm.json"
    )
    report = read_json(tmp_path / "sfm.json")
    assert report["status"].startswith("sfm: ") and "registered no image pair" in report["status"]
    assert report["frames"] == {} and report["failed"] == ["000000", "000001", "000002"]
    und = tmp_path / "undistorted"
    undistort.run(
        model=tmp_path / "sfm",
        report=tmp_path / "sfm.json",
        images=images,
        undistorted=und / "images",
        sparse=und / "sparse",
        cameras=tmp_path / "cameras.json",
    )
    cams = read_json(tmp_path / "cameras.json")
    assert cams["status"] == report["status"] and cams["frames"] == {}
    assert sorted(p.name for p in (und / "images").iterdir()) == sorted(
        p.name for p in images.iterdir()
    )  # kept as they are, for the QA pictures
    dense_json = dense.run(
        conf={"backend": "cpu"},
        model=und / "sparse",
        images=und / "images",
        cameras=tmp_path / "cameras.json",
        cloud=tmp_path / "dense.ply",
        report=tmp_path / "dense.json",
    )
    assert read_json(dense_json)["status"] == cams["status"]
    assert len(read_ply(tmp_path / "dense.ply")) == 0
    masks_json = segment.run(
        conf={"backend": "geometric"},
        images=images,
        cameras=tmp_path / "cameras.json",
        dense=tmp_path / "dense.ply",
        dense_report=dense_json,
        masks=tmp_path / "masks",
        report=tmp_path / "masks.json",
        qa=tmp_path / "masks.jpg",
    )
    masks = read_json(masks_json)
    assert masks["status"] == cams["status"] and masks["n_masks"] == 0
    split = segment_cloud.run(
        conf={},
        cloud=tmp_path / "dense.ply",
        dense=dense_json,
        cameras=tmp_path / "cameras.json",
        masks=masks_json,
        masks_dir=tmp_path / "masks",
        object=tmp_path / "obj.ply",
        floor=tmp_path / "floor.ply",
        report=tmp_path / "seg.json",
    )
    assert read_json(split)["status"] == cams["status"]


def test_umeyama_recovers_a_similarity_and_cameras_fix_its_rotation():
    rng = np.random.default_rng(4)
    R = cv2.Rodrigues(np.array([0.3, -0.5, 0.2]))[0]
    src = rng.normal(size=(30, 3))
    s, R_est, t = umeyama(src, 2.5 * src @ R.T + [1.0, -2.0, 0.5])
    assert s == pytest.approx(2.5)
    np.testing.assert_allclose(R_est, R, atol=1e-9)
    np.testing.assert_allclose(t, [1.0, -2.0, 0.5], atol=1e-9)
    # Cameras on a short arc: their centres fix the rotation about the arc's chord poorly,
    # their axes fix it well.
    angles = np.linspace(0.0, 0.4, 8)
    poses = []
    for a in angles:
        c = 3.0 * np.array([np.cos(a), np.sin(a), 0.6])
        z = -c / np.linalg.norm(c)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        poses.append(make_T(np.column_stack([x, np.cross(z, x), z]), c))
    true = np.array(poses)
    noisy = true.copy()
    noisy[:, :3, 3] += rng.normal(0, 0.003, (8, 3))
    est = np.array([sim3_matrix(0.5, R.T, [0.2, 0.1, 0.0]) @ T for T in noisy])
    est[:, :3, :3] /= 0.5
    _, R_fit, _ = align_cameras(est, true)
    assert np.degrees(rotation_angle(R_fit @ R.T, np.eye(3))) < 0.1


def highlight_orbit(drift_m: float, seed: int) -> tuple[pycolmap.Reconstruction, list]:
    """A model as the mapper leaves it: 24 views on an arc round a 0.3 m cylinder on a floor,
    true poses and points, 0.3 px of noise, and the lens started 2 % long and 5 px off.

    The cylinder's features are highlights: each slides ``drift_m`` round the surface towards
    the camera's side, so its track fits no single 3D point (as a lamp-lit object's do)."""
    rng = np.random.default_rng(seed)
    true = [600.0, 490.5, 275.5, -0.05, 0.0]
    cam = pycolmap.Camera(model="RADIAL", width=960, height=540, params=true, camera_id=1)
    floor = np.column_stack([rng.uniform(-2.5, 2.5, (900, 2)), rng.normal(0, 0.02, 900)])
    ang = rng.uniform(0, 2 * np.pi, 300)
    ring = np.column_stack([0.3 * np.cos(ang), 0.3 * np.sin(ang), rng.uniform(0, 0.6, 300)])
    tangent = np.column_stack([-np.sin(ang), np.cos(ang), np.zeros(300)])
    points = np.vstack([floor, ring])
    tracks = [pycolmap.Track() for _ in points]
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(cam)
    for i, a in enumerate(np.linspace(-0.6 * np.pi, 0.6 * np.pi, 24)):
        C = np.array([3.0 * np.cos(a), 3.0 * np.sin(a), 2.2 + 0.2 * np.sin(3 * a)])
        z = np.array([0.0, 0.0, 0.2]) - C
        z /= np.linalg.norm(z)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z])
        seen = points.copy()
        seen[len(floor) :] += drift_m * np.sin(np.arctan2(C[1], C[0]) - ang)[:, None] * tangent
        uv = cam.img_from_cam(seen @ R.T - R @ C) + rng.normal(0, 0.3, (len(points), 2))
        keep = (uv[:, 0] > 0) & (uv[:, 0] < 960) & (uv[:, 1] > 0) & (uv[:, 1] < 540)
        keep[len(floor) :] &= (ring[:, :2] * (C[:2] - ring[:, :2])).sum(axis=1) > 0
        idx = np.flatnonzero(keep)
        image = pycolmap.Image(name=f"{i:06d}.png", keypoints=uv[idx], camera_id=1, image_id=i + 1)
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(R), -R @ C)
        rec.add_image_with_trivial_frame(image, pose)
        for k, j in enumerate(idx):
            tracks[j].add_element(i + 1, k)
    for xyz, track in zip(points, tracks, strict=True):
        if track.length() >= 2:
            rec.add_point3D(xyz, track)
    start = np.array(true)
    start[0] *= 1.02
    start[2] += 5.0
    rec.cameras[1].params = start
    return rec, true


@pytest.mark.parametrize("seed", [1, 3])
def test_final_adjustment_keeps_the_focal_length_where_highlights_slide_over_the_object(seed):
    conf = {**sfm.default_conf, "num_threads": 1}
    errors = {}
    for loss in ("cauchy", "trivial"):
        rec, true = highlight_orbit(0.06, seed)
        sfm.final_adjustment(rec, {**conf, "final_loss": loss})
        f, cx, cy = rec.cameras[1].params[:3]
        errors[loss] = (f / true[0] - 1.0, cy - true[2])
    # The shipped robust loss holds f within 0.3 % and cy within 2.5 px; squared residuals
    # let the sliding highlights pull f 0.6-0.9 % short and cy 7-10 px down.
    assert abs(errors["cauchy"][0]) < 0.003 and abs(errors["cauchy"][1]) < 2.5
    assert abs(errors["trivial"][0]) > 0.006 and abs(errors["trivial"][1]) > 6.0


@pytest.mark.parametrize("seed", [1, 3])
def test_final_adjustment_holds_a_given_principal_point_and_still_finds_f(seed):
    """Where the dive gives the principal point, the last adjustment keeps it to the last
    digit and still recovers the focal length the mapper left 2 % long."""
    conf = {**sfm.default_conf, "num_threads": 1}
    rec, true = highlight_orbit(0.06, seed)
    rec.cameras[1].params = [1.02 * true[0], true[1], true[2], *true[3:]]
    sfm.final_adjustment(rec, conf, refine_principal_point=False)
    f, cx, cy = rec.cameras[1].params[:3]
    assert (cx, cy) == (true[1], true[2])
    assert abs(f / true[0] - 1.0) < 0.003, f
