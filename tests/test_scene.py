"""scene.glb: clouds, posed CAD cut by the plane, plane patch and cameras, in the floor frame."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

import browser
from poseidon.core.io import write_json
from poseidon.core.ply import PointCloud, write_ply
from poseidon.inputs.cad import load_registry
from poseidon.survey.scene import run as run_scene

GLTF_TO_FLOOR = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]])
"""glTF's +y up world back to the floor frame (+z up): (x, y, z) -> (x, -z, y)."""


def floor_box(node: dict) -> tuple[np.ndarray, np.ndarray]:
    """A node's glTF world bounding box (what three.js reports) in the floor frame."""
    lo, hi = np.asarray(node["min"]), np.asarray(node["max"])
    return np.array([lo[0], -hi[2], lo[1]]), np.array([hi[0], -lo[2], hi[1]])


def make_T(R, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


@pytest.fixture
def posed_object(tmp_path):
    """A barrel lying 12 cm deep in a tilted floor, its clouds and two cameras, in a world
    frame that is neither the floor's nor the camera's."""
    cad = load_registry()["barrel"]
    mesh = cad.load_mesh()
    R_obj = Rotation.from_euler("xz", [90, 30], degrees=True).as_matrix()
    depth = 0.12
    T_obj2floor = make_T(R_obj, [0.1, -0.2, 0.0])
    z_min = trimesh.transform_points(mesh.vertices, T_obj2floor)[:, 2].min()
    T_obj2floor[2, 3] -= z_min + depth
    T_floor2world = make_T(
        Rotation.from_euler("xy", [25, -10], degrees=True).as_matrix(), [3, -1, 7]
    )
    rng = np.random.default_rng(0)
    surface = trimesh.sample.sample_surface(mesh, 4000, seed=1)[0]
    obj_floor = trimesh.transform_points(surface, T_obj2floor)
    obj_floor = obj_floor[obj_floor[:, 2] > 0]
    floor = np.column_stack([rng.uniform(-2, 2, (3000, 2)), rng.normal(0, 0.003, 3000)])
    scaled = tmp_path / "scaled"
    scaled.mkdir()
    for name, pts in (("cloud_object", obj_floor), ("cloud_floor", floor)):
        world = trimesh.transform_points(pts, T_floor2world)
        write_ply(scaled / f"{name}.ply", PointCloud(world, np.full((len(pts), 3), 200, np.uint8)))
    K = [[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]
    centres = {"000001": [0.0, -1.5, 2.0], "000002": [1.0, -1.2, 2.1]}
    frames = {}
    for stem, c in centres.items():
        R_cam2floor = Rotation.from_euler("x", 180 + 35, degrees=True).as_matrix()
        T_cam2world = T_floor2world @ make_T(R_cam2floor, c)
        frames[stem] = {"K": K, "T_cam2world": T_cam2world.tolist(), "width": 640, "height": 480}
    write_json(scaled / "cameras.json", {"status": "ok", "frames": frames, "failed": []})
    burial = {
        "status": "ok",
        "cad_model": "barrel",
        "burial_depth_m": depth,
        "burial_ratio": 0.2,
        "tilt_deg": 0.0,
        "confidence": 0.9,
        "T_floor2world": T_floor2world.tolist(),
        "T_obj2floor": T_obj2floor.tolist(),
    }
    write_json(tmp_path / "burial.json", burial)
    return tmp_path, cad, T_obj2floor, centres


def test_scene_holds_every_part_in_the_floor_frame(posed_object):
    folder, cad, T_obj2floor, centres = posed_object
    out = run_scene(burial=folder / "burial.json", scaled=folder / "scaled",
                    scene=folder / "scene.glb", cad=cad, half_m=2.5)  # fmt: skip
    scene = trimesh.load(out, force="scene")
    names = set(scene.graph.nodes_geometry)
    assert {"object_cloud", "floor_cloud", "cad_above", "cad_buried", "seafloor_plane"} <= names
    assert {"camera_000001", "camera_000002"} <= names
    dumped = {n: scene.geometry[scene.graph[n][1]] for n in names}
    world = {
        n: trimesh.transform_points(np.asarray(g.vertices), GLTF_TO_FLOOR @ scene.graph[n][0])
        for n, g in dumped.items()
    }
    posed = trimesh.transform_points(cad.load_mesh().vertices, T_obj2floor)
    cad_pts = np.vstack([world["cad_above"], world["cad_buried"]])
    np.testing.assert_allclose(cad_pts.min(0), posed.min(0), atol=1e-5)
    np.testing.assert_allclose(cad_pts.max(0), posed.max(0), atol=1e-5)
    assert world["cad_buried"][:, 2].min() == pytest.approx(-0.12, abs=1e-5)
    assert world["cad_buried"][:, 2].max() == pytest.approx(0.0, abs=1e-5)
    assert world["cad_above"][:, 2].min() == pytest.approx(0.0, abs=1e-5)
    assert np.abs(world["floor_cloud"][:, 2]).max() < 0.02
    assert np.abs(world["seafloor_plane"][:, 2]).max() < 1e-9
    np.testing.assert_allclose(np.abs(world["seafloor_plane"][:, :2]).max(0), [2.5, 2.5])
    assert world["object_cloud"][:, 2].min() > -1e-6
    for stem, c in centres.items():
        apex = world[f"camera_{stem}"][0]
        np.testing.assert_allclose(apex, c, atol=1e-6)
    assert scene.metadata.get("burial_depth_m") == pytest.approx(0.12)


def test_a_failed_object_still_gets_a_scene_saying_why(tmp_path):
    cad = load_registry()["barrel"]
    write_json(tmp_path / "burial.json", {"status": "scale: too few frames", "cad_model": "barrel"})
    out = run_scene(burial=tmp_path / "burial.json", scaled=tmp_path / "missing",
                    scene=tmp_path / "scene.glb", cad=cad)  # fmt: skip
    scene = trimesh.load(out, force="scene")
    assert scene.metadata.get("status") == "scale: too few frames"
    assert "cad_above" not in scene.graph.nodes_geometry


@pytest.mark.skipif(
    browser.chromium() is None or not browser.three_js(),
    reason="no headless Chromium or three.js (run.sh test installs both as root)",
)
def test_a_browser_gltf_viewer_reads_the_scene(posed_object):
    folder, cad, T_obj2floor, centres = posed_object
    out = run_scene(burial=folder / "burial.json", scaled=folder / "scaled",
                    scene=folder / "scene.glb", cad=cad, half_m=2.5)  # fmt: skip
    seen = browser.gltf_in_browser(out, folder)
    nodes = seen["nodes"]
    assert nodes["object_cloud"]["type"] == "Points" and nodes["cad_above"]["type"] == "Mesh"
    # the viewer sees the floor lying: the plane is flat along glTF's up axis (+y)
    assert abs(nodes["seafloor_plane"]["min"][1]) < 1e-9 > abs(nodes["seafloor_plane"]["max"][1])
    assert {"floor_cloud", "cad_buried", "seafloor_plane", "camera_000001"} <= set(nodes)
    posed = trimesh.transform_points(cad.load_mesh().vertices, T_obj2floor)
    (lo_a, hi_a), (lo_b, hi_b) = floor_box(nodes["cad_above"]), floor_box(nodes["cad_buried"])
    lo, hi = np.minimum(lo_a, lo_b), np.maximum(hi_a, hi_b)
    np.testing.assert_allclose(lo, posed.min(0), atol=1e-5)
    np.testing.assert_allclose(hi, posed.max(0), atol=1e-5)
    assert lo_b[2] == pytest.approx(-0.12, abs=1e-5)
    np.testing.assert_allclose(floor_box(nodes["seafloor_plane"])[1], [2.5, 2.5, 0], atol=1e-6)
    assert seen["extras"]["burial_depth_m"] == pytest.approx(0.12)


@pytest.mark.slow
def test_the_integration_objects_scene_matches_its_burial(integration, tmp_path):
    _, out = integration
    obj = next(p for p in (out / "itest").iterdir() if (p / "scene.glb").exists())
    burial = json.loads((obj / "burial.json").read_text())
    scene = trimesh.load(obj / "scene.glb", force="scene")
    dumped = {n: scene.graph[n] for n in scene.graph.nodes_geometry}
    assert {"object_cloud", "floor_cloud", "cad_above", "seafloor_plane"} <= set(dumped)
    assert sum(n.startswith("camera_") for n in dumped) == burial["frames_registered"]
    z = {
        n: trimesh.transform_points(np.asarray(scene.geometry[g].vertices), GLTF_TO_FLOOR @ T)[:, 2]
        for n, (T, g) in dumped.items()
    }
    lowest = z["cad_buried"].min() if "cad_buried" in z else z["cad_above"].min()
    assert lowest == pytest.approx(-burial["burial_depth_m"], abs=1e-4)
    assert np.median(np.abs(z["floor_cloud"])) < 2 * burial["plane"]["rmse_m"] + 1e-3
    if browser.chromium() is not None and browser.three_js():
        nodes = browser.gltf_in_browser(obj / "scene.glb", tmp_path)["nodes"]
        low = min(floor_box(nodes[n])[0][2] for n in ("cad_above", "cad_buried") if n in nodes)
        assert low == pytest.approx(-burial["burial_depth_m"], abs=1e-4)
        assert nodes["floor_cloud"]["count"] == len(
            scene.geometry[dumped["floor_cloud"][1]].vertices
        )
