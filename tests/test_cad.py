"""CAD models of Table 1, their registry, and symmetry handling (BOP model_info form)."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml
from scipy.spatial.transform import Rotation

from poseidon.geometry.symmetry import (
    axis_angle_matrix,
    closest_symmetric_rotation,
    load_symmetries,
    symmetry_transforms,
)
from poseidon.geometry.transforms import make_T, rigid_error, rotation_angle
from poseidon.inputs import cadgen
from poseidon.inputs.cad import (
    DEFAULT_PROMPT,
    DEFAULT_REGISTRY,
    CadModel,
    axial_dimensions,
    bop_diameter,
    load_registry,
    resolve_cad_model,
)

# Table 1 of the paper: diameter (m), height (m), wet weight (kg).
TABLE1 = {
    "barrel": (0.762, 1.0668, 28.5),
    "depth_charge": (0.4481, 0.7017, 79.3),
    "mousetrap": (0.183, 0.9906, 178.5),
    "smoke_float": (0.5715, 0.7798, 15.7),
}
NAMES = list(TABLE1)
TOL_M = cadgen.SYMMETRY_TOLERANCE_M
FLIP_X = make_T(axis_angle_matrix([1, 0, 0], math.pi), np.zeros(3))


def rot_z(angle: float) -> np.ndarray:
    return make_T(axis_angle_matrix([0, 0, 1], angle), np.zeros(3))


@pytest.fixture(scope="module")
def registry() -> dict[str, CadModel]:
    return load_registry()


@pytest.fixture(scope="module")
def meshes(registry) -> dict[str, trimesh.Trimesh]:
    return {name: registry[name].load_mesh() for name in NAMES}


@pytest.fixture(scope="module")
def samples(meshes) -> dict[str, np.ndarray]:
    return {name: cadgen.surface_points(mesh, 2000) for name, mesh in meshes.items()}


def test_registry_holds_the_four_models(registry):
    assert sorted(registry) == sorted(NAMES)
    for name, (diameter, height, weight) in TABLE1.items():
        model = registry[name]
        assert model.name == name
        assert model.mesh_path.is_file()
        assert (model.diameter_m, model.height_m, model.wet_weight_kg) == (diameter, height, weight)
        assert model.prompt == DEFAULT_PROMPT


@pytest.mark.parametrize("name", NAMES)
def test_mesh_is_closed_and_moderate(meshes, name):
    mesh = meshes[name]
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.is_volume
    assert mesh.volume > 0
    assert 1000 <= len(mesh.faces) <= 20000


@pytest.mark.parametrize("name", NAMES)
def test_dimensions_match_table1(meshes, name):
    diameter, height = axial_dimensions(meshes[name].vertices)
    assert diameter == pytest.approx(TABLE1[name][0], rel=0.01)
    assert height == pytest.approx(TABLE1[name][1], rel=0.01)


@pytest.mark.parametrize("name", NAMES)
def test_origin_at_bounding_box_centre(meshes, name):
    assert np.abs(meshes[name].bounds.mean(axis=0)).max() < 1e-3


@pytest.mark.parametrize("name", NAMES)
def test_bop_diameter_recorded(registry, meshes, name):
    v = np.asarray(meshes[name].vertices)
    measured = bop_diameter(v)
    assert registry[name].diameter_bop_m == pytest.approx(measured, abs=1e-6)
    brute = max(np.linalg.norm(v[i] - v, axis=1).max() for i in range(0, len(v), 7))
    assert measured >= brute - 1e-12
    d, h = axial_dimensions(v)
    assert max(d, h) <= measured <= math.hypot(d, h) + 1e-9


@pytest.mark.parametrize("name", NAMES)
def test_declared_symmetries_map_mesh_onto_itself(registry, meshes, samples, name):
    mesh = meshes[name]
    # 7 steps: rotations by multiples of 51.4 deg, between the meshes' sections.
    transforms = registry[name].symmetry_transforms(n_continuous=7)
    assert len(transforms) > 1
    for T in transforms[1:]:
        assert cadgen.symmetry_residual(mesh, T, mesh.vertices) < TOL_M
        assert cadgen.symmetry_residual(mesh, T, samples[name]) < TOL_M


@pytest.mark.parametrize(
    "name, T",
    [
        ("mousetrap", rot_z(math.pi / 4)),
        ("mousetrap", FLIP_X),
        ("smoke_float", FLIP_X),
        ("depth_charge", FLIP_X),
        ("barrel", make_T(np.eye(3), [0.0, 0.0, 0.05])),
    ],
)
def test_wrong_symmetry_is_detected(meshes, samples, name, T):
    assert cadgen.symmetry_residual(meshes[name], T, samples[name]) > TOL_M


def test_files_on_disk_match_generator(tmp_path, registry):
    paths = cadgen.build_all(tmp_path)
    assert sorted(paths) == sorted(NAMES)
    for name, path in paths.items():
        fresh = trimesh.load(path, process=False, force="mesh")
        disk = trimesh.load(registry[name].mesh_path, process=False, force="mesh")
        np.testing.assert_array_equal(fresh.vertices, disk.vertices)
        np.testing.assert_array_equal(fresh.faces, disk.faces)
        assert path.read_bytes() == registry[name].mesh_path.read_bytes()


def test_models_yaml_matches_generator(registry):
    data = yaml.safe_load(DEFAULT_REGISTRY.read_text())
    for name, spec in cadgen.MODELS.items():
        entry = data[name]
        assert entry["file"] == f"{name}.ply"
        for key in ("title", "diameter_m", "height_m", "wet_weight_kg"):
            assert entry[key] == spec[key]
        for key in ("symmetries_continuous", "symmetries_discrete"):
            assert entry[key] == spec[key]
        mesh = registry[name].load_mesh()
        assert entry["diameter_bop_m"] == round(bop_diameter(mesh.vertices), 6)


def test_load_mesh_is_cached_but_returns_copies(registry):
    model = registry["mousetrap"]
    a = model.load_mesh()
    a.apply_translation([1.0, 0.0, 0.0])
    b = model.load_mesh()
    assert np.abs(b.bounds.mean(axis=0)).max() < 1e-3


@pytest.mark.parametrize("name", NAMES)
def test_a_coat_lies_its_thickness_outside_the_whole_surface(registry, meshes, name):
    """The coated CAD, sampled evenly, lies 2 cm outside the bare one nearly everywhere
    (rounded over edges and rims, as a crust grows), and is still a closed mesh."""
    bare = meshes[name]
    grown = registry[name].load_mesh(0.02)
    assert grown.is_watertight
    points, _ = trimesh.sample.sample_surface(grown, 3000, seed=0)
    d = trimesh.proximity.signed_distance(bare, points)  # trimesh: negative outside
    assert np.all(d < 0)
    assert abs(np.median(-d) - 0.02) < 0.0005, np.median(-d)
    assert np.mean(-d > 0.015) > 0.85, np.mean(-d > 0.015)
    np.testing.assert_allclose(grown.extents, bare.extents + 0.04, atol=0.005)
    assert len(registry[name].load_mesh(0.0).faces) == len(bare.faces)
    with pytest.raises(ValueError, match="coat thickness"):
        registry[name].load_mesh(-0.01)


def _write_registry(tmp_path: Path, entries: dict) -> Path:
    shutil.copy(DEFAULT_REGISTRY.parent / "barrel.ply", tmp_path / "barrel.ply")
    path = tmp_path / "models.yaml"
    path.write_text(yaml.safe_dump(entries))
    return path


def _barrel_entry() -> dict:
    return yaml.safe_load(DEFAULT_REGISTRY.read_text())["barrel"]


def test_load_registry_from_other_path(tmp_path):
    path = _write_registry(tmp_path, {"drum": _barrel_entry()})
    reg = load_registry(path)
    assert list(reg) == ["drum"]
    assert reg["drum"].mesh_path == (tmp_path / "barrel.ply").resolve()


def test_load_registry_errors_name_file_and_key(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.yaml"):
        load_registry(tmp_path / "nope.yaml")
    entry = _barrel_entry()
    del entry["height_m"]
    path = _write_registry(tmp_path, {"drum": entry})
    with pytest.raises(ValueError, match=r"models\.yaml: model 'drum'.*height_m"):
        load_registry(path)
    entry = _barrel_entry() | {"wet_weight_kg": "heavy"}
    with pytest.raises(ValueError, match=r"models\.yaml: model 'drum', key 'wet_weight_kg'"):
        load_registry(_write_registry(tmp_path, {"drum": entry}))
    entry = _barrel_entry() | {"file": "missing.ply"}
    with pytest.raises(ValueError, match=r"model 'drum', key 'file'.*missing\.ply"):
        load_registry(_write_registry(tmp_path, {"drum": entry}))
    entry = _barrel_entry() | {"symmetries_discrete": [[2.0] * 16]}
    with pytest.raises(ValueError, match=r"model 'drum', key symmetries_discrete\[0\]"):
        load_registry(_write_registry(tmp_path, {"drum": entry}))
    (tmp_path / "models.yaml").write_text("drum: [unclosed")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_registry(tmp_path / "models.yaml")


def test_resolve_registry_name(registry, tmp_path):
    assert resolve_cad_model("smoke_float", registry, tmp_path) is registry["smoke_float"]


def test_resolve_unknown_name_lists_known_names(registry, tmp_path):
    with pytest.raises(ValueError) as info:
        resolve_cad_model("torpedo", registry, tmp_path)
    for name in NAMES:
        assert name in str(info.value)
    with pytest.raises(ValueError, match="not found.*barrel"):
        resolve_cad_model("missing/drum.ply", registry, tmp_path)


def test_resolve_mesh_path(registry, tmp_path):
    (tmp_path / "meshes").mkdir()
    shutil.copy(registry["barrel"].mesh_path, tmp_path / "meshes" / "my_drum.ply")
    model = resolve_cad_model("meshes/my_drum.ply", registry, tmp_path)
    assert model.name == "my_drum"
    assert model.mesh_path == (tmp_path / "meshes" / "my_drum.ply").resolve()
    assert model.diameter_m == pytest.approx(0.762, rel=1e-4)
    assert model.height_m == pytest.approx(1.0668, rel=1e-4)
    assert model.diameter_bop_m == pytest.approx(registry["barrel"].diameter_bop_m, abs=1e-6)
    assert model.prompt == DEFAULT_PROMPT
    assert model.wet_weight_kg is None
    assert len(model.symmetry_transforms()) == 1
    assert model.load_mesh().is_watertight


def test_resolve_rejects_millimetre_mesh(registry, tmp_path):
    mesh = registry["mousetrap"].load_mesh().apply_scale(1000.0)
    mesh.export(tmp_path / "mm.ply")
    with pytest.raises(ValueError, match="meters"):
        resolve_cad_model("mm.ply", registry, tmp_path)


# ---- poseidon.geometry.symmetry ---------------------------------------------------------------


def test_load_symmetries_validates_and_normalises():
    out = load_symmetries({"symmetries_continuous": [{"axis": [0, 0, 2]}]})
    assert out == {
        "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}],
        "symmetries_discrete": [],
    }
    assert load_symmetries({}) == {"symmetries_continuous": [], "symmetries_discrete": []}
    bad = [
        {"symmetries_continuous": [{"axis": [0, 0, 0]}]},
        {"symmetries_continuous": [{"axis": [0, 1]}]},
        {"symmetries_continuous": [{"axis": [0, 0, 1], "ofset": [0, 0, 0]}]},
        {"symmetries_discrete": [[1, 0, 0, 0] * 3]},
        {"symmetries_discrete": [[2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]},
        {"symmetries_discrete": [[-1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]},
        {"symmetries_discrete": "flip"},
    ]
    for entry in bad:
        with pytest.raises(ValueError):
            load_symmetries(entry)


def test_transform_counts_and_bop_combination(registry):
    barrel = registry["barrel"].symmetries
    ts = symmetry_transforms(barrel, n_continuous=36)
    assert len(ts) == 72  # (identity + flip) x 36 rotations
    assert len(symmetry_transforms(barrel, max_step_rad=2 * math.pi / 36)) == 72
    assert len(symmetry_transforms(barrel, max_step_rad=0.1)) == 2 * 63
    np.testing.assert_allclose(ts[0], np.eye(4), atol=1e-15)
    # Discrete outer loop, continuous inner: ts[36 + j] = C_j @ flip (BOP order).
    for j in (0, 5, 35):
        np.testing.assert_allclose(ts[36 + j], rot_z(2 * math.pi * j / 36) @ FLIP_X, atol=1e-12)
    assert all(rigid_error(T) is None for T in ts)
    assert len(symmetry_transforms(registry["mousetrap"].symmetries)) == 4
    assert len(symmetry_transforms(registry["smoke_float"].symmetries, n_continuous=10)) == 10
    assert len(symmetry_transforms({})) == 1


def test_continuous_offset_gives_rotation_about_that_line():
    entry = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0.5, 0, 0]}]}
    T = symmetry_transforms(entry, n_continuous=2)[1]
    np.testing.assert_allclose(T[:3, 3], [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3] @ [0.5, 0, 0] + T[:3, 3], [0.5, 0, 0], atol=1e-12)


@pytest.mark.parametrize(
    "name, S",
    [
        ("barrel", rot_z(0.7317)),
        ("barrel", rot_z(-2.9) @ FLIP_X),
        ("barrel", FLIP_X),
        ("smoke_float", rot_z(2.2)),
        ("depth_charge", rot_z(-1.234)),
        ("mousetrap", rot_z(math.pi / 2)),
        ("mousetrap", rot_z(math.pi)),
        ("mousetrap", rot_z(-math.pi / 2)),
    ],
)
def test_closest_symmetric_rotation_recovers_reference(registry, name, S):
    sym = registry[name].symmetries
    for seed in range(3):
        R_ref = Rotation.random(random_state=seed).as_matrix()
        R = R_ref @ S[:3, :3]
        out = closest_symmetric_rotation(R, R_ref, sym)
        np.testing.assert_allclose(out, R_ref, atol=1e-9)


def test_closest_symmetric_rotation_beats_sampling(registry):
    sym = registry["barrel"].symmetries
    R_ref = Rotation.random(random_state=7).as_matrix()
    R = Rotation.random(random_state=8).as_matrix()
    out = closest_symmetric_rotation(R, R_ref, sym)
    best = min(rotation_angle(R @ T[:3, :3], R_ref) for T in symmetry_transforms(sym, 3600))
    assert rotation_angle(out, R_ref) <= best + 1e-12
    # The result is still symmetry-equivalent to R: R.T @ out is a symmetry rotation.
    S = R.T @ out
    assert abs(S[2, 2]) == pytest.approx(1.0, abs=1e-9)


def test_closest_symmetric_rotation_without_symmetries_is_identity_map(registry):
    R_ref = Rotation.random(random_state=1).as_matrix()
    R = Rotation.random(random_state=2).as_matrix()
    np.testing.assert_array_equal(closest_symmetric_rotation(R, R_ref, {}), R)
    # Mousetrap: a 0.3 rad twist about z is not a symmetry, so nothing closer exists.
    R_near = R_ref @ rot_z(0.3)[:3, :3]
    out = closest_symmetric_rotation(R_near, R_ref, registry["mousetrap"].symmetries)
    np.testing.assert_allclose(out, R_near, atol=1e-12)
