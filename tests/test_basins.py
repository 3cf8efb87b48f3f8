"""The basin search of refine_pose on a rocket standing nose down in the floor, seen by a ring
of cameras: the cloud holds only the encrusted surface above the floor that faces a camera,
and stereo fills the gaps between the four thin tail fins, as on the synthetic dives, so that
the tail shows as a solid of the fins' span (which the CAD's warhead, turned end for end,
explains better than the fins do)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from poseidon.aggregate.basins import end_for_end, is_symmetry, long_axis, search, two_sided_cost
from poseidon.aggregate.icp import trimmed_icp
from poseidon.geometry.plane import Plane
from poseidon.geometry.transforms import apply, make_T
from poseidon.inputs.cad import load_registry

CONF = {
    "icp_t_std": 2.0,
    "icp_rounds": 10,
    "icp_cost_tau_m": 0.05,
    "basin_shifts": [0.25, 0.5],
    "basin_margin": 0.25,
}
FLOOR = Plane(np.array([0.0, 0.0, 1.0]), 0.0, np.zeros(0, np.int64), 0.0)
BURIED_M = 0.37
COAT_M = 0.015
FIN_TOP_Z, FIN_SPAN_M = -0.245, 0.09


@pytest.fixture(scope="module")
def scene():
    """The mousetrap nose down (its +z, the warhead, into the floor) 12 degrees off vertical,
    ``BURIED_M`` of its length below the floor; its cloud with 3 mm of noise; the floor
    points around it (none under it); twelve cameras 2.5 m out and 1.8 m up."""
    cad = load_registry()["mousetrap"]
    mesh, coated = cad.load_mesh(), cad.load_mesh(COAT_M)
    R = Rotation.from_euler("xz", [180.0 - 12.0, 30.0], degrees=True).as_matrix()
    T = make_T(R, np.zeros(3))
    T[2, 3] = -apply(T, mesh.vertices)[:, 2].min() - BURIED_M
    ang = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
    centres = np.stack([2.5 * np.cos(ang), 2.5 * np.sin(ang), np.full(12, 1.8)], axis=1)
    pts, faces = trimesh.sample.sample_surface(mesh, 30000, seed=1)
    normals = mesh.face_normals[faces]
    pts = pts + COAT_M * normals
    rng = np.random.default_rng(2)
    fins = pts[:, 2] < FIN_TOP_Z
    a = rng.uniform(0.0, 2 * np.pi, fins.sum())
    pts[fins] = np.column_stack([FIN_SPAN_M * np.cos(a), FIN_SPAN_M * np.sin(a), pts[fins, 2]])
    normals[fins] = np.column_stack([np.cos(a), np.sin(a), np.zeros_like(a)])
    posed, normals = apply(T, pts), normals @ R.T
    seen = (posed[:, 2] > 0) & np.any(
        np.einsum("ij,kij->ki", normals, centres[:, None, :] - posed[None]) > 0, axis=0
    )
    cloud = posed[seen] + rng.normal(0.0, 0.003, (seen.sum(), 3))
    cloud = cloud[rng.choice(len(cloud), 4000, replace=False)]
    g = np.linspace(-1.2, 1.2, 97)
    floor = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    foot = T[:2, 3] + T[:2, 2] * (-T[2, 3] / T[2, 2])  # where the axis meets the floor
    floor = floor[np.linalg.norm(floor - foot, axis=1) > 0.1]
    floor = np.column_stack([floor, rng.normal(0.0, 0.003, len(floor))])
    samples, sfaces = trimesh.sample.sample_surface(coated, 4000, seed=3)
    return {
        "cad": cad,
        "T": T,
        "cloud": cloud,
        "floor": floor,
        "centres": centres,
        "samples": samples,
        "normals": coated.face_normals[sfaces],
    }


def _axial_offset(T: np.ndarray, T_true: np.ndarray) -> float:
    """How far the model's centre lies from the truth's along the true axis (m)."""
    return float((T[:3, 3] - T_true[:3, 3]) @ T_true[:3, 2])


def _search(scene, start: np.ndarray) -> dict:
    return search(
        start, scene["samples"], scene["normals"],
        scene.get("vertices", scene["cad"].load_mesh().vertices),
        scene["cad"].symmetry_transforms(), scene["cloud"], scene["floor"], scene["centres"],
        FLOOR, 1.0, CONF,
    )  # fmt: skip


def _slid(T: np.ndarray, shift: float, turned: bool) -> np.ndarray:
    D = end_for_end(2) if turned else np.eye(4)
    out = T @ D
    out[:3, 3] -= shift * T[:3, 2]  # up the true axis, out of the floor
    return out


def test_long_axis_and_end_for_end_of_the_bundled_models():
    reg = load_registry()
    axis, length, centre = long_axis(reg["mousetrap"].load_mesh().vertices)
    assert axis == 2 and length == pytest.approx(0.9906, abs=1e-3)
    assert np.allclose(centre, 0.0, atol=1e-6)
    flip = end_for_end(2)
    assert np.allclose(flip[:3, :3] @ [0, 0, 1], [0, 0, -1])
    assert np.isclose(np.linalg.det(flip[:3, :3]), 1.0)
    # the drum's end-for-end flip is one of its symmetries, the rocket's and depth charge's not
    assert is_symmetry(flip, reg["barrel"].symmetry_transforms())
    assert not is_symmetry(flip, reg["mousetrap"].symmetry_transforms())
    assert not is_symmetry(flip, reg["depth_charge"].symmetry_transforms())


@pytest.mark.parametrize("shift, turned", [(0.45, False), (0.2, True)])
def test_icp_alone_keeps_a_rocket_slid_up_or_turned(scene, shift, turned):
    """The failure the search is for: from a start slid up the axis (normal seed 15) or
    turned end for end and slid (hard seed 11), ICP settles more than 10 cm from the truth;
    turned, it even fits the cloud better than the truth, and only the CAD standing in the
    water the cameras saw empty gives it away."""
    T_true, cloud = scene["T"], scene["cloud"]
    T = trimmed_icp(_slid(T_true, shift, turned), scene["samples"], cloud).T_obj2world
    assert abs(_axial_offset(T, T_true)) > 0.10
    tree = cKDTree(np.vstack([cloud, scene["floor"]]))
    args = (scene["samples"], scene["normals"], cloud, tree, scene["centres"], FLOOR, 0.05)
    T_right = trimmed_icp(T_true, scene["samples"], cloud).T_obj2world
    wrong, right = two_sided_cost(T, *args), two_sided_cost(T_right, *args)
    assert wrong["cad_term"] > 1.5 * right["cad_term"]
    assert wrong["cost"] > 1.3 * right["cost"]
    if turned:
        assert wrong["cloud_term"] < 0.9 * right["cloud_term"]


@pytest.mark.parametrize("shift, turned", [(0.45, False), (0.2, True), (0.3, True)])
def test_search_brings_a_slid_or_turned_rocket_back(scene, shift, turned):
    T_true = scene["T"]
    out = _search(scene, _slid(T_true, shift, turned))
    assert out["switched"]
    T = out["T_obj2world"]
    assert T[:3, 2] @ T_true[:3, 2] > np.cos(np.deg2rad(3.0))
    assert abs(_axial_offset(T, T_true)) < 0.02
    assert out["best_cost"] < 0.75 * out["current_cost"]


@pytest.mark.parametrize("end", [-1.0, 1.0])
def test_search_turns_a_mesh_with_its_origin_at_one_end_about_its_centre(scene, end):
    """A user's CAD may have its origin at one end: the search's end-for-end turn is about
    the model's centre, so the turned starts land on the object, not a length away, and the
    turned, slid rocket still comes back."""
    o = make_T(np.eye(3), np.array([0.0, 0.0, end * 0.4953]))  # origin at the tail or nose
    shifted = {
        **scene,
        "samples": apply(o, scene["samples"]),
        "vertices": apply(o, scene["cad"].load_mesh().vertices),
    }
    T_true = scene["T"] @ np.linalg.inv(o)
    assert long_axis(shifted["vertices"])[2] == pytest.approx(o[:3, 3], abs=1e-3)
    flip = end_for_end(2, long_axis(shifted["vertices"])[2])
    turned = apply(flip, shifted["vertices"])
    assert np.allclose(turned.min(axis=0), shifted["vertices"].min(axis=0), atol=1e-6)
    assert np.allclose(turned.max(axis=0), shifted["vertices"].max(axis=0), atol=1e-6)
    out = _search(shifted, _slid(scene["T"], 0.2, True) @ np.linalg.inv(o))
    assert out["switched"]
    T = out["T_obj2world"]
    assert T[:3, 2] @ T_true[:3, 2] > np.cos(np.deg2rad(3.0))
    assert np.linalg.norm(T[:3, 3] - T_true[:3, 3]) < 0.03


def test_search_leaves_the_right_pose_alone(scene):
    out = _search(scene, scene["T"])
    assert not out["switched"] and out["T_obj2world"] is None
    assert len(out["tried"]) == 10  # 5 shifts, each both ways up
    assert out["best_cost"] >= 0.9 * out["current_cost"]


@pytest.mark.parametrize("cad_name, starts", [("barrel", 5), ("mousetrap", 10)])
def test_refine_pose_searches_at_the_clouds_size_and_keeps_a_right_pose(tmp_path, cad_name, starts):
    """Through refine_pose: the hand-made object's right pose is searched around (the drum's
    end-for-end turn is a symmetry, so only its five shifts) and kept, its depth right; with
    the size correction off the object's size in the cloud is unknown and nothing is tried."""
    from poseidon.aggregate import refine_pose
    from poseidon.core.io import read_json
    from survey_scene import REFINE, object_results

    p = object_results(tmp_path / cad_name, cad_name=cad_name, depth=0.2)
    search = read_json(p["pose"])["basin_search"]
    assert not search["switched"] and len(search["tried"]) == starts
    assert abs(read_json(p["burial"])["burial_depth_m"] - 0.2) < 0.01
    refine_pose.run(
        hypotheses=p["hypotheses"], scale=p["scale"], scaled=p["scaled"],
        pose=tmp_path / "pose.json", cad=p["cad"], conf={**REFINE, "size_correction": False},
    )  # fmt: skip
    search = read_json(tmp_path / "pose.json")["basin_search"]
    assert not search["switched"] and "no size in the cloud" in search["reason"]
    assert "tried" not in search
