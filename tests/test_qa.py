"""QA pictures: the drawing geometry on known cases, and both pictures of an object."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh

from poseidon.core.io import read_json, write_json
from poseidon.geometry.transforms import make_T
from poseidon.qa.drawing import (
    Wireframe,
    crop_around,
    floor_grid,
    project,
    split_at_floor,
    view_transform,
)
from poseidon.qa.qa import run as run_qa
from survey_scene import look_at, object_results

K = np.array([[200.0, 0, 159.5], [0, 200.0, 119.5], [0, 0, 1]])


def test_wireframe_of_a_cube_shows_its_visible_edges():
    cube = trimesh.creation.box(extents=(1, 1, 1))
    wire = Wireframe(cube)
    # seen face-on only the front square's four edges are drawn; obliquely from a corner,
    # the nine edges that meet the three faces in view
    face_on, _ = wire.segments(make_T(np.eye(3), [0, 0, 5.0]), K)
    corner, _ = wire.segments(look_at(np.array([4.0, -4.0, 4.0]), [0, 0, 0]), K)
    assert len(face_on) == 4 and len(corner) == 9
    # the front face is 4.5 m away: its edges at 159.5 +- 200 * 0.5 / 4.5 px
    u = np.sort(face_on.reshape(-1, 2)[:, 0])[[0, -1]]
    np.testing.assert_allclose(u, 159.5 + np.array([-1, 1]) * 100 / 4.5)


def test_wireframe_edges_below_the_floor_are_flagged():
    cube = trimesh.creation.box(extents=(1, 1, 1))
    T_floor2cam = look_at(np.array([0.0, -4.0, 3.0]), [0, 0, 0])
    segs, below = Wireframe(cube).segments(T_floor2cam, K, T_floor2cam=T_floor2cam)
    assert below.any() and (~below).any()


def test_view_transform_matches_a_resized_crop():
    box = [40, 30, 200, 150]
    A = view_transform(box, 320)
    points = np.array([[0.3, -0.2, 3.0], [-0.4, 0.1, 2.0]])
    # pixel centres: u_crop = (u - x0 + 0.5) * f - 0.5
    expected = (project(points, K) - [40, 30] + 0.5) * 2.0 - 0.5
    np.testing.assert_allclose(project(points, A @ K), expected)


def test_crop_keeps_the_frame_aspect_and_stays_inside():
    box = crop_around([300, 200, 340, 230], (640, 480), zoom=2.0, min_fraction=0.25)
    w, h = box[2] - box[0], box[3] - box[1]
    assert w / h == pytest.approx(640 / 480, rel=0.02) and w >= 160
    edge = crop_around([600, 440, 640, 480], (640, 480))
    assert edge[2] == 640 and edge[3] == 480 and edge[0] >= 0


def test_floor_grid_lies_on_the_plane():
    T_floor2cam = look_at(np.array([0.0, -3.0, 2.0]), [0, 0, 0])
    lines = floor_grid(T_floor2cam, K, np.zeros(3), half=1.0, step=0.5)
    assert len(lines) == 10
    # the centre line x = 0 projects onto the image's vertical centre line
    centre = [line for line in lines if np.allclose(line[:, 0], line[0, 0], atol=1e-6)]
    assert any(np.allclose(line[:, 0], K[0, 2], atol=1e-6) for line in centre)


def test_split_at_the_floor_keeps_the_volume():
    cyl = trimesh.creation.cylinder(radius=0.3, height=1.0, sections=64)
    above, buried = split_at_floor(cyl, make_T(np.eye(3), [0, 0, 0.2]))
    assert above.volume + buried.volume == pytest.approx(cyl.volume, rel=1e-6)
    assert buried.volume / cyl.volume == pytest.approx(0.3)
    assert split_at_floor(cyl, make_T(np.eye(3), [0, 0, 2.0]))[1] is None


@pytest.fixture(scope="module")
def pictures(tmp_path_factory):
    root = tmp_path_factory.mktemp("qa")
    paths = object_results(root / "barrel_01", depth=0.3, n_frames=5, size=(160, 120))
    keys = ("images", "masks", "hypotheses", "scale", "scaled", "pose", "burial")
    return root, paths, {**{k: paths[k] for k in keys}, "gt": [paths["gt"]]}


def test_qa_pictures_of_an_object(pictures):
    root, paths, files = pictures
    frames, burial = run_qa(
        **files,
        frames_picture=root / "qa/frames.png",
        burial_picture=root / "qa/burial.png",
        cad=paths["cad"],
        conf={"n_frames": 3, "tile_width": 240},
        name="d1/barrel_01",
    )
    sheet, side = cv2.imread(str(frames)), cv2.imread(str(burial))
    # three columns of 240 px tiles and four rows (mask, hypotheses, final, labelled)
    assert sheet.shape[1] >= 3 * 240 and sheet.shape[0] > 4 * 180
    assert side.shape[1] > 1000
    # the final pose row holds orange wireframe and blue grid pixels
    rgb = cv2.cvtColor(sheet, cv2.COLOR_BGR2RGB).reshape(-1, 3).astype(int)
    assert (np.abs(rgb - [255, 140, 0]).sum(axis=1) < 60).sum() > 200
    assert (np.abs(rgb - [60, 140, 255]).sum(axis=1) < 60).sum() > 200


def test_failed_object_still_gets_its_pictures(pictures, tmp_path):
    root, paths, files = pictures
    failed = {
        "units": "m",
        "status": "burial: no floor (3 floor points within 2.5 m)",
        "cad_model": "barrel",
    }
    write_json(tmp_path / "burial.json", failed)
    pose = {**read_json(paths["pose"]), "status": "refine_pose: no inlier hypotheses"}
    pose.pop("frames")
    write_json(tmp_path / "pose.json", pose)
    files = {
        **files,
        "burial": tmp_path / "burial.json",
        "pose": tmp_path / "pose.json",
        "gt": [],
    }
    frames, burial = run_qa(
        **files,
        frames_picture=tmp_path / "f.png",
        burial_picture=tmp_path / "b.png",
        cad=paths["cad"],
        conf={"n_frames": 2, "tile_width": 160},
    )
    assert cv2.imread(str(frames)) is not None and cv2.imread(str(burial)) is not None


def test_a_flagged_objects_title_says_why_on_a_second_line():
    from poseidon.qa.qa import describe

    burial = {
        "status": "ok", "cad_model": "mousetrap", "burial_depth_m": 0.383, "burial_ratio": 0.39,
        "buried_volume_fraction": 0.67, "tilt_deg": 17.2, "confidence": 0.16,
        "low_confidence": True, "predicted_error_m": 0.21,
        "confidence_reasons": [
            {"term": "icp_depth_change", "error_m": 0.14, "why": "ICP moved the depth 38 cm"},
            {"term": "scale_outliers", "error_m": 0.04, "why": "65 % disagree on the scale"},
        ],
    }  # fmt: skip
    first, second = describe(burial, "d1/mousetrap_01").split("\n")
    assert first.startswith("d1/mousetrap_01: mousetrap, burial depth 38.3 cm, ratio 0.39")
    assert second == ("LOW CONFIDENCE, predicted error 21 cm: ICP moved the depth 38 cm (+14 cm)")
    trusted = {**burial, "low_confidence": False, "confidence": 0.9}
    assert "\n" not in describe(trusted, "d1/mousetrap_01")
    assert describe({**burial, "confidence_reasons": []}, "x").endswith("predicted error 21 cm")
