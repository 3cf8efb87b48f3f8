"""Synthetic dives: the dive format, determinism by seed, and ground truth that agrees with the
geometry that was rendered (poses, K, burial depth, the quiet floor around the object, HUD)."""

from __future__ import annotations

import csv
import hashlib
import json
from datetime import timedelta
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh
import yaml
from scipy.spatial import cKDTree

from poseidon.geometry.render import Renderer
from poseidon.geometry.transforms import invert, make_T, rigid_error
from poseidon.inputs.cad import load_registry
from poseidon.inputs.dive import load_dive
from poseidon.synth import build_scene, generate_dive, plan_dive
from poseidon.synth.clip import DIVE_DATE
from poseidon.synth.hud import Hud, hud_texts
from poseidon.synth.scene import DIFFICULTIES
from poseidon.synth.seafloor import QUIET_FROM_M, QUIET_TO_M
from poseidon.synth.trajectory import flyby

ARGS = dict(
    seed=11,
    n_objects=2,
    difficulty="normal",
    n_frames=5,
    width=320,
    height=240,
    models=["barrel", "mousetrap"],
)


@pytest.fixture(scope="module")
def registry():
    return load_registry()


@pytest.fixture(scope="module")
def dive(tmp_path_factory) -> Path:
    return generate_dive(tmp_path_factory.mktemp("synth") / "dive", **ARGS)


@pytest.fixture(scope="module")
def scenes(registry):
    specs = plan_dive(**ARGS)
    return {s.object_id: build_scene(s, registry[s.model]) for s in specs}


def _objects(dive: Path) -> list[Path]:
    with open(dive / "objects.csv") as fh:
        return [dive / row["object_id"] for row in csv.DictReader(fh)]


def _digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_dive_format(dive):
    settings = yaml.safe_load((dive / "dive.yaml").read_text())
    assert settings["camera"] is None and settings["crop"] is None
    assert settings["overlay_mask"] == "overlay.png" and settings["frame_step_s"] == 1.5
    assert settings["dump_years"] == [1947, 1961]
    assert settings["synthetic"]["seed"] == ARGS["seed"]
    with open(dive / "objects.csv") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
    assert reader.fieldnames == ["object_id", "cad_model", "lat", "lon", "depth_m", "notes"]
    assert len(rows) == ARGS["n_objects"]
    for row in rows:
        assert 33.5 < float(row["lat"]) < 33.7 and -118.5 < float(row["lon"]) < -118.3
        assert 880 <= float(row["depth_m"]) <= 900
    loaded = load_dive(dive)
    assert loaded.skipped == {} and sorted(loaded.objects) == sorted(r["object_id"] for r in rows)

    for obj in _objects(dive):
        stems = [p.stem for p in sorted((obj / "frames").glob("*.jpg"))]
        assert stems == [f"{k:06d}" for k in range(1, ARGS["n_frames"] + 1)]
        assert [p.stem for p in sorted((obj / "gt_masks").glob("*.png"))] == stems
        assert not (obj / "masks").exists()
        with open(obj / "nav.csv") as fh:
            nav = csv.DictReader(fh)
            nav_rows = list(nav)
        assert nav.fieldnames == ["frame", "time", "lat", "lon", "depth_m", "heading_deg"]
        assert [r["frame"] for r in nav_rows] == stems
        times = [float(r["time"]) for r in nav_rows]
        assert np.allclose(np.diff(times), 1.5)
        gt = json.loads((obj / "gt.json").read_text())
        assert list(gt["frames"]) == stems
        for key in (
            "units",
            "cad_model",
            "burial_depth_m",
            "oriented_height_m",
            "burial_ratio",
            "K",
            "width",
            "height",
            "T_obj2floor",
            "encrustation_m",
            "orientation_class",
            "difficulty",
        ):
            assert key in gt
        assert gt["units"] == "m" and (gt["width"], gt["height"]) == (320, 240)
        img = cv2.imread(str(obj / "frames" / f"{stems[0]}.jpg"))
        assert img.shape == (240, 320, 3)


def test_same_seed_same_bytes_other_seed_differs(dive, tmp_path):
    again = generate_dive(tmp_path / "again", **ARGS)
    assert _digest(again) == _digest(dive)
    other = generate_dive(
        tmp_path / "other", **{**ARGS, "seed": ARGS["seed"] + 1, "n_objects": 1, "n_frames": 2}
    )
    first = _objects(other)[0]
    mine = _objects(dive)[0]
    assert (first / "gt.json").read_bytes() != (mine / "gt.json").read_bytes()
    assert (first / "frames/000001.jpg").read_bytes() != (mine / "frames/000001.jpg").read_bytes()


def test_matrices_rigid_and_consistent(dive):
    for obj in _objects(dive):
        gt = json.loads((obj / "gt.json").read_text())
        T_obj2floor = np.array(gt["T_obj2floor"])
        assert rigid_error(T_obj2floor) is None
        K = np.array(gt["K"])
        assert 0.42 * 320 <= K[0, 0] <= 1.1 * 320 and K[0, 0] == K[1, 1]
        assert abs(K[0, 2] - 160) < 0.03 * 320 and abs(K[1, 2] - 120) < 0.03 * 240
        camera = gt["camera"]  # the same lens in COLMAP's terms, radial distortion only
        assert camera["model"] == "OPENCV"
        np.testing.assert_allclose(camera["params"][:4], [K[0, 0], K[1, 1], K[0, 2], K[1, 2]])
        k1, k2, p1, p2 = camera["params"][4:]
        assert -0.3 <= k1 <= 0.1 and p1 == p2 == 0.0 and (k2 >= 0.75 * k1**2 if k1 < 0 else k2 == 0)
        for entry in gt["frames"].values():
            T_o2c, T_f2c = np.array(entry["T_obj2cam"]), np.array(entry["T_floor2cam"])
            assert rigid_error(T_o2c) is None and rigid_error(T_f2c) is None
            assert np.allclose(T_o2c, T_f2c @ T_obj2floor, atol=1e-8)
            distance = np.linalg.norm(T_o2c[:3, 3])
            assert 1.0 < distance < 6.0 and T_o2c[2, 3] > 0
            # The camera is above the seafloor and looks down at it.
            cam_in_floor = invert(T_f2c)
            assert cam_in_floor[2, 3] > 0.3 and cam_in_floor[:3, 2] @ [0, 0, 1] < 0


def test_burial_depth_is_the_papers(dive, registry):
    for obj in _objects(dive):
        gt = json.loads((obj / "gt.json").read_text())
        mesh = registry[gt["cad_model"]].load_mesh()
        posed = mesh.copy().apply_transform(np.array(gt["T_obj2floor"]))
        # trimesh's bounds of the posed mesh, not the generator's own formula
        (_, _, z_low), (_, _, z_high) = posed.bounds
        assert z_low == pytest.approx(-gt["burial_depth_m"], abs=1e-7)
        assert gt["oriented_height_m"] == pytest.approx(z_high - z_low, abs=1e-7)
        assert gt["burial_ratio"] == pytest.approx(-z_low / (z_high - z_low), abs=1e-7)
        low, high = DIFFICULTIES[gt["difficulty"]].burial_m
        assert 0.0 < gt["burial_depth_m"] <= high
        assert 0.01 <= gt["encrustation_m"] <= 0.03


def test_floor_is_flat_in_the_annulus_around_the_object(scenes, dive):
    for scene in scenes.values():
        gt = json.loads((dive / scene.spec.object_id / "gt.json").read_text())
        T = np.array(gt["T_obj2floor"])
        assert np.allclose(T, scene.T_obj2floor, atol=1e-8)
        # Footprint: a dense sampling of the posed CAD surface, projected onto z = 0.
        samples, _ = trimesh.sample.sample_surface_even(scene.clean, 20000, seed=0)
        footprint = (samples @ T[:3, :3].T + T[:3, 3])[:, :2]
        floor = scene.floor
        gx, gy = np.meshgrid(floor.xs, floor.ys)
        grid = np.column_stack([gx.ravel(), gy.ravel()])
        dist, _ = cKDTree(footprint).query(grid)
        annulus = (dist >= QUIET_FROM_M) & (dist <= QUIET_TO_M)
        assert annulus.sum() > 1000
        assert np.abs(floor.heights.ravel()[annulus]).max() <= 0.01
        # ...while the floor does pile up or scour close to the object.
        close = dist < 0.15
        assert np.abs(floor.heights.ravel()[close]).max() > 0.01


def _grown(mesh: trimesh.Trimesh, offset: float) -> trimesh.Trimesh:
    """The CAD pushed out along its normals, as the generator's coat is on average."""
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=0.03)
    grown = trimesh.Trimesh(v, f, process=True)
    grown.vertices = grown.vertices + grown.vertex_normals * offset
    return grown


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def pinhole_mask(path: Path, gt: dict) -> np.ndarray:
    """A true mask of the (distorted) frame as the lens's pinhole K would see it, by OpenCV's
    forward model of gt.json's lens (the generator inverts that model; this does not)."""
    raw = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    K, dist = np.array(gt["K"]), np.array(gt["camera"]["params"][4:])
    size = (gt["width"], gt["height"])
    maps = cv2.initUndistortRectifyMap(K, dist, None, K, size, cv2.CV_32FC1)
    return cv2.remap(raw, *maps, cv2.INTER_LINEAR) >= 128


def test_gt_poses_and_K_reproduce_the_visible_masks(scenes, dive, registry):
    """Render at gt.json's poses and K and compare with gt_masks/ (taken out of the lens by
    OpenCV): the rebuilt coated object must match closely, the CAD grown by ``encrustation_m``
    too (the coat is lumpy; the bare CAD falls well short, which is the paper's encrustation
    bias), and a 2 degree, 5 cm or 5 % focal-length error must show."""
    perturbations = {
        "rotate 2 deg": lambda T, K: (make_T(_rot_y(np.deg2rad(2.0)), [0, 0, 0]) @ T, K),
        "shift 5 cm": lambda T, K: (make_T(np.eye(3), [0.05, 0, 0]) @ T, K),
        "focal +5 %": lambda T, K: (T, np.diag([1.05, 1.05, 1.0]) @ K),
    }
    with Renderer(320, 240) as renderer:
        for object_id, scene in scenes.items():
            gt = json.loads((dive / object_id / "gt.json").read_text())
            K = np.array(gt["K"])
            clean = registry[gt["cad_model"]].load_mesh()
            grown = _grown(clean, gt["encrustation_m"])
            scores = {name: [] for name in ("coat", "grown", "clean", *perturbations)}
            for stem, entry in gt["frames"].items():
                truth = pinhole_mask(dive / object_id / "gt_masks" / f"{stem}.png", gt)
                if truth.sum() < 200:
                    continue
                T_o2c, T_f2c = np.array(entry["T_obj2cam"]), np.array(entry["T_floor2cam"])
                cases = {
                    "coat": (scene.coat, T_o2c, K),
                    "grown": (grown, T_o2c, K),
                    "clean": (clean, T_o2c, K),
                    **{n: (scene.coat, *p(T_o2c, K)) for n, p in perturbations.items()},
                }
                for name, (mesh, T, K_case) in cases.items():
                    out = renderer.render(
                        [scene.floor.render_mesh, mesh], [T_f2c, T], K_case, color=False
                    )
                    scores[name].append(_iou(out.masks[1], truth))
            assert len(scores["coat"]) >= 3
            # A distorting lens resamples the masks twice (into the frame, back out of it):
            # their outlines move by up to a pixel, a few percent of a small object's area.
            distorts = any(gt["camera"]["params"][4:])
            assert min(scores["coat"]) > (0.9 if distorts else 0.99), (object_id, scores["coat"])
            assert np.mean(scores["grown"]) > 0.9, (object_id, scores["grown"])
            assert np.mean(scores["clean"]) < np.mean(scores["grown"])
            for name in perturbations:
                worse = np.mean(scores["coat"]) - 0.05
                assert np.mean(scores[name]) < min(worse, 0.95), (object_id, name, scores[name])


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def test_hud_pixels_lie_inside_overlay(dive):
    overlay = cv2.imread(str(dive / "overlay.png"), cv2.IMREAD_GRAYSCALE) > 0
    assert overlay.shape == (240, 320) and 0.01 < overlay.mean() < 0.2
    hud = Hud(320, 240)
    for obj in _objects(dive):
        gt = json.loads((obj / "gt.json").read_text())
        T_f2c = {k: np.array(v["T_floor2cam"]) for k, v in gt["frames"].items()}
        with open(obj / "nav.csv") as fh:
            for row in csv.DictReader(fh):
                altitude = invert(T_f2c[row["frame"]])[2, 3]
                clock = DIVE_DATE + timedelta(seconds=float(row["time"]))
                texts = hud_texts(
                    clock,
                    float(row["depth_m"]),
                    float(row["heading_deg"]),
                    altitude,
                    float(row["lat"]),
                    float(row["lon"]),
                )
                drawn = hud.draw(np.zeros((240, 320, 3), np.uint8), texts).any(axis=2)
                also = hud.draw(np.full((240, 320, 3), 255, np.uint8), texts).min(axis=2) < 255
                assert drawn.any() and not ((drawn | also) & ~overlay).any()


def test_flyby_arc_distance_and_elevation():
    rng = np.random.default_rng(0)
    for _ in range(20):
        poses, params = flyby(rng, np.zeros(3), 40, (2.0, 4.0))
        centres = np.array([invert(T)[:3, 3] for T in poses])
        azimuth = np.unwrap(np.arctan2(centres[:, 1], centres[:, 0]))
        span = np.degrees(abs(azimuth[-1] - azimuth[0]))
        assert 50.0 < span < 210.0
        r = np.linalg.norm(centres, axis=1)
        assert r.min() >= 1.4 and r.max() <= 5.1
        elevation = np.degrees(np.arcsin(centres[:, 2] / r))
        assert elevation.min() > 15.0 and elevation.max() < 65.0
        # The object stays in view: the target is in front, near the optical axis.
        for T in poses:
            p = T[:3, 3]
            assert p[2] > 0 and np.hypot(p[0], p[1]) / p[2] < 0.2
