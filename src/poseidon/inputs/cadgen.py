"""Procedural CAD models of the four objects of the paper's Table 1, and their registry.

Each model is built in meters with trimesh, watertight with outward normals, its origin at
the centre of its axis-aligned bounding box and its z axis along the long axis (the nose,
or the filled end, towards +z). "Diameter" is twice the largest distance of any vertex
from the z axis and "height" the z extent; both match Table 1 exactly by construction.
Surfaces of revolution use a number of sections divisible by 4, so that the declared
symmetries map vertices onto vertices.

Modelling decisions:

* ``barrel``: a 110 gal. steel drum with two rolling hoops and a rolled chime at each end.
  Hoops are the widest part (0.762 m), chimes slightly narrower. It has no bung fittings
  (small, off-axis and rarely visible on corroded drums, and the paper treats the drum as
  rotationally symmetric), so it is top/bottom symmetric: continuous symmetry about z plus
  the end-over-end flip (180 deg about x).
* ``depth_charge``: a Mark 9 teardrop: a domed nose with a flat nose plate and a central
  fitting, a cylindrical body with a raised central band (the widest part, 0.4481 m),
  a tapering tail cone and an annular tail shroud standing in for the tail fins. Kept
  axisymmetric so that it has continuous symmetry about z and no flip (nose != tail).
* ``mousetrap``: a 7.2 in. warhead (the full 0.183 m) with an ogive nose and nose fuze, on
  a slimmer rocket motor tube with four tail fins whose outer corners reach exactly the
  warhead radius, so the overall maximum diameter including the fins is 0.183 m. Its
  symmetries are the rotations by 90, 180 and 270 deg about z (no continuous symmetry).
* ``smoke_float``: a cylindrical can with two rolling beads (the widest part, 0.5715 m),
  rolled chimes, and on the top face a central igniter housing with cap plus a ring-shaped
  rim, all centred on the axis: continuous symmetry about z, no flip.

``write_registry`` writes ``<name>.ply`` for each model and ``models.yaml`` (Table 1 data,
detection prompt, BOP diameter and the symmetries in bop_toolkit model_info form, with
translations in meters), after checking that every declared symmetry maps the mesh onto
itself: both the vertices and area-uniform surface samples, moved by each (discretised)
symmetry, must lie within ``SYMMETRY_TOLERANCE_M`` of the surface on average. Output is
deterministic (vertices and faces are sorted).
"""

from __future__ import annotations

import argparse
import copy
from collections.abc import Callable
from pathlib import Path

import numpy as np
import trimesh
import yaml

from poseidon.geometry.symmetry import symmetry_transforms
from poseidon.inputs.cad import DEFAULT_PROMPT, axial_dimensions, bop_diameter

SYMMETRY_TOLERANCE_M = 0.002
"""Largest mean point-to-surface distance (m) at which a symmetry maps a mesh onto itself."""


def _arc(
    centre: tuple[float, float], radius: tuple[float, float], a0: float, a1: float, n: int
) -> list[tuple[float, float]]:
    """``n`` points (r, z) on an ellipse arc from angle ``a0`` to ``a1`` (radians)."""
    angles = np.linspace(a0, a1, n)
    pts = np.column_stack(
        [centre[0] + radius[0] * np.cos(angles), centre[1] + radius[1] * np.sin(angles)]
    )
    pts[np.abs(pts) < 1e-12] = 0.0  # land exactly on the axis where the arc meets it
    return [(float(r), float(z)) for r, z in pts]


def _bead(r_base: float, r_peak: float, z_mid: float, half_width: float, n: int = 7) -> list:
    """Profile points (r, z), upwards in z, of a raised rounded ring (hoop, band, bead).

    ``n`` is odd so that the peak radius ``r_peak`` is reached exactly.
    """
    a = np.linspace(np.pi, 0.0, n)
    return [(r_base + (r_peak - r_base) * np.sin(t), z_mid + half_width * np.cos(t)) for t in a]


def _revolve(profile: list[tuple[float, float]], sections: int) -> trimesh.Trimesh:
    """Solid of revolution about z of a closed (r, z) profile running from axis to axis.

    The profile starts and ends on the axis (r = 0) and runs counter-clockwise in the
    (r, z) half-plane, i.e. bottom to top along the outside, giving outward normals.
    """
    pts = np.asarray(profile, dtype=float)
    if pts[0, 0] != 0.0 or pts[-1, 0] != 0.0:
        raise ValueError("profile must start and end on the axis")
    mesh = trimesh.creation.revolve(pts, sections=sections)
    if not (mesh.is_watertight and mesh.volume > 0):
        raise RuntimeError("revolved profile is not a closed, outward-facing solid")
    return mesh


def _mirror_z(lower: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Close the lower half of a profile (ending below z = 0) by its mirror image in z."""
    return list(lower) + [(r, -z) for r, z in reversed(lower)]


def _rot_z_quarter(k: int) -> np.ndarray:
    """Exact 4x4 rotation by ``k`` * 90 deg about z (integer entries, no rounding error)."""
    c, s = [(1, 0), (0, 1), (-1, 0), (0, -1)][k % 4]
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def _canonical(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Recentre on the bounding-box centre and sort vertices and faces deterministically."""
    vertices = np.asarray(mesh.vertices, dtype=float) - mesh.bounds.mean(axis=0)
    vertices[np.abs(vertices) < 1e-12] = 0.0
    order = np.lexsort(vertices.T[::-1])
    remap = np.empty(len(order), dtype=np.int64)
    remap[order] = np.arange(len(order))
    faces = remap[np.asarray(mesh.faces)]
    # Rotate each face so its smallest index comes first (keeps the winding), then sort.
    shift = np.argmin(faces, axis=1)
    idx = (shift[:, None] + np.arange(3)[None, :]) % 3
    faces = np.take_along_axis(faces, idx, axis=1)
    faces = faces[np.lexsort(faces.T[::-1])]
    out = trimesh.Trimesh(vertices[order], faces, process=False)
    if not (out.is_watertight and out.is_winding_consistent and out.volume > 0):
        raise RuntimeError("generated mesh is not a watertight, outward-facing solid")
    return out


def barrel() -> trimesh.Trimesh:
    """110 gal. drum: diameter 0.762 m over the hoops, height 1.0668 m, flip-symmetric."""
    h = 1.0668 / 2
    r_hoop, r_body, r_chime = 0.381, 0.3725, 0.378
    rho = 0.012  # chime roll radius
    z_head = -h + 0.016  # heads are recessed inside the chimes
    lower = [(0.0, z_head), (0.350, z_head)]
    lower += _arc((r_chime - rho, -h + rho), (rho, rho), np.pi, 2 * np.pi, 9)
    lower += [(r_chime, -h + 0.028), (r_body, -h + 0.040)]
    lower += _bead(r_body, r_hoop, -0.178, 0.014)
    return _canonical(_revolve(_mirror_z(lower), sections=72))


def depth_charge() -> trimesh.Trimesh:
    """Mark 9 mod 1: diameter 0.4481 m over the central band, height 0.7017 m."""
    h = 0.7017 / 2
    r_band, r_body = 0.4481 / 2, 0.4481 / 2 - 0.004
    z_web, z_ring_top, z_body_lo, z_body_hi = -h + 0.075, -h + 0.10, -0.03, 0.12
    # Tail: pistol boss, a web out to an annular shroud (the fin ring) and back.
    prof = [(0.0, -h + 0.025), (0.045, -h + 0.025), (0.045, z_web - 0.015)]
    prof += [(0.160, z_web - 0.015), (0.160, -h), (0.176, -h), (0.180, -h + 0.006)]
    prof += [(0.180, z_ring_top - 0.006), (0.176, z_ring_top), (0.160, z_ring_top)]
    prof += [(0.160, z_web), (0.090, z_web)]
    # Convex tail cone: an ellipse arc from the web (angle -60 deg) to the body (0 deg),
    # meeting the body cylinder tangentially.
    a, b = 2 * (r_body - 0.090), (z_body_lo - z_web) / np.sin(np.pi / 3)
    prof += _arc((r_body - a, z_body_lo), (a, b), -np.pi / 3, 0.0, 9)[1:]
    prof += _bead(r_body, r_band, 0.045, 0.025)
    prof += [(r_body, z_body_hi)]
    # Domed nose (half ellipse) truncated by a flat nose plate with a central fitting.
    z_plate, r_plate = h - 0.015, 0.070
    b = (z_plate - z_body_hi) / np.sqrt(1.0 - (r_plate / r_body) ** 2)
    t_end = np.arccos(r_plate / r_body)
    prof += _arc((0.0, z_body_hi), (r_body, b), 0.0, t_end, 10)[1:]
    prof += [(0.040, z_plate), (0.040, h - 0.004), (0.036, h), (0.0, h)]
    return _canonical(_revolve(prof, sections=72))


def _fin(z0: float, z1: float, z2: float, r_in: float, r_out: float, t: float):
    """One tail fin in the xz half-plane x > 0: a trapezoid plate of thickness ``t``.

    Trailing edge at ``z0`` from ``r_in`` to ``r_out``, outer edge up to ``z1``, swept
    leading edge back to the root at ``z2``.
    """
    outline = [(r_in, z0), (r_out, z0), (r_out, z1), (r_in, z2)]
    pts = [(x, y, z) for x, z in outline for y in (-t / 2, t / 2)]
    return trimesh.convex.convex_hull(np.array(pts))


def mousetrap() -> trimesh.Trimesh:
    """Mousetrap rocket: 0.183 m warhead (and fin span), height 0.9906 m, 4 tail fins."""
    h = 0.9906 / 2
    r_head, r_tube, t_fin = 0.183 / 2, 0.040, 0.005
    z_shoulder, z_ogive = 0.02, 0.30
    prof = [(0.0, -h + 0.012), (0.022, -h + 0.012), (0.027, -h), (0.036, -h)]
    prof += [(r_tube, -h + 0.008), (r_tube, z_shoulder)]
    prof += [(r_head - 0.004, z_shoulder + 0.075), (r_head, z_shoulder + 0.085)]
    prof += [(r_head, z_ogive)]
    # Tangent ogive nose of length L, truncated at the fuze seat radius.
    r_fuze, z_tip = 0.016, h - 0.020
    L = z_tip - z_ogive
    rho = (r_head**2 + L**2) / (2 * r_head)
    for x in np.linspace(0.0, L, 12)[1:]:
        r = np.sqrt(rho**2 - (L - x) ** 2) + r_head - rho
        if r <= r_fuze:
            break
        prof.append((r, z_ogive + x))
    z_seat = prof[-1][1] + 0.004
    prof += [(r_fuze, z_seat), (0.012, z_seat)]
    prof += _arc((0.0, h - 0.012), (0.012, 0.012), 0.0, np.pi / 2, 5)
    body = _revolve(prof, sections=64)
    r_out = float(np.sqrt(r_head**2 - (t_fin / 2) ** 2))  # fin corners reach r_head exactly
    fin = _fin(-h + 0.004, -h + 0.170, -h + 0.250, r_tube - 0.010, r_out, t_fin)
    fins = [fin.copy().apply_transform(_rot_z_quarter(k)) for k in range(4)]
    mesh = trimesh.boolean.union([body, *fins], engine="manifold")
    return _canonical(mesh)


def smoke_float() -> trimesh.Trimesh:
    """HC smoke float mark 1: diameter 0.5715 m over the beads, height 0.7798 m."""
    h = 0.7798 / 2
    r_bead, r_body, r_chime = 0.5715 / 2, 0.281, 0.2845
    rho = 0.010
    z_top = h - 0.075  # top chime; the fittings stand above it
    prof = [(0.0, -h + 0.014), (0.262, -h + 0.014)]
    prof += _arc((r_chime - rho, -h + rho), (rho, rho), np.pi, 2 * np.pi, 9)
    prof += [(r_chime, -h + 0.024), (r_body, -h + 0.034)]
    prof += _bead(r_body, r_bead, -0.140, 0.012)
    prof += _bead(r_body, r_bead, 0.100, 0.012)
    prof += [(r_body, z_top - 0.034), (r_chime, z_top - 0.024)]
    prof += _arc((r_chime - rho, z_top - rho), (rho, rho), 0.0, np.pi, 9)
    z_head = z_top - 0.014
    prof += [(0.262, z_head)]
    # Ring-shaped rim on the top head, then the central igniter housing and its cap.
    prof += [(0.150, z_head), (0.150, z_head + 0.020), (0.135, z_head + 0.020)]
    prof += [(0.135, z_head), (0.080, z_head), (0.080, h - 0.022), (0.070, h - 0.022)]
    prof += [(0.070, h - 0.012), (0.060, h), (0.0, h)]
    return _canonical(_revolve(prof, sections=72))


def _flip_x() -> list[float]:
    """The end-over-end flip (180 deg about x) as a flattened row-major 4x4."""
    return [1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1]


_Z_AXIS = {"axis": [0, 0, 1], "offset": [0, 0, 0]}

MODELS: dict[str, dict] = {
    "barrel": {
        "build": barrel,
        "title": "110 gal. drum barrel",
        "diameter_m": 0.762,
        "height_m": 1.0668,
        "wet_weight_kg": 28.5,
        "symmetries_continuous": [_Z_AXIS],
        "symmetries_discrete": [_flip_x()],
    },
    "depth_charge": {
        "build": depth_charge,
        "title": "Mark 9 depth charge mod 1",
        "diameter_m": 0.4481,
        "height_m": 0.7017,
        "wet_weight_kg": 79.3,
        "symmetries_continuous": [_Z_AXIS],
        "symmetries_discrete": [],
    },
    "mousetrap": {
        "build": mousetrap,
        "title": "Mousetrap rocket",
        "diameter_m": 0.183,
        "height_m": 0.9906,
        "wet_weight_kg": 178.5,
        "symmetries_continuous": [],
        "symmetries_discrete": [[int(v) for v in _rot_z_quarter(k).ravel()] for k in (1, 2, 3)],
    },
    "smoke_float": {
        "build": smoke_float,
        "title": "HC smoke float mark 1",
        "diameter_m": 0.5715,
        "height_m": 0.7798,
        "wet_weight_kg": 15.7,
        "symmetries_continuous": [_Z_AXIS],
        "symmetries_discrete": [],
    },
}
"""Table 1 of the paper plus the symmetries each procedural mesh really has."""


def build(name: str) -> trimesh.Trimesh:
    """The mesh of model ``name`` (one of ``MODELS``), in meters."""
    try:
        builder: Callable[[], trimesh.Trimesh] = MODELS[name]["build"]
    except KeyError:
        raise ValueError(f"unknown CAD model {name!r}; known: {', '.join(MODELS)}") from None
    return builder()


def surface_points(mesh: trimesh.Trimesh, count: int = 4000, seed: int = 0) -> np.ndarray:
    """(count, 3) points spread uniformly by area over the surface (deterministic)."""
    pts, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(pts, dtype=float)


def symmetry_residual(
    mesh: trimesh.Trimesh, T: np.ndarray, points: np.ndarray | None = None
) -> float:
    """Mean distance (m) from ``points`` moved by ``T`` (4x4) to the surface of ``mesh``.

    Near 0 when ``T`` is a symmetry of the mesh. ``points`` defaults to area-uniform
    surface samples rather than the vertices, so that thin parts such as fins weigh by
    their area, not by their (few) vertices, and a wrong symmetry shows.
    """
    if points is None:
        points = surface_points(mesh)
    moved = trimesh.transform_points(np.asarray(points, dtype=float), T)
    _, dist, _ = trimesh.proximity.closest_point(mesh, moved)
    return float(np.mean(dist))


def build_all(out_dir: Path) -> dict[str, Path]:
    """Write ``<name>.ply`` (binary, meters) for every model; returns name -> path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name in MODELS:
        path = out_dir / f"{name}.ply"
        path.write_bytes(trimesh.exchange.ply.export_ply(build(name), vertex_normal=False))
        paths[name] = path
    return paths


def registry_entry(name: str, mesh: trimesh.Trimesh, file: str) -> dict:
    """The models.yaml entry of model ``name``; checks its declared symmetries hold."""
    spec = MODELS[name]
    entry = {
        "file": file,
        "title": spec["title"],
        "diameter_m": spec["diameter_m"],
        "height_m": spec["height_m"],
        "wet_weight_kg": spec["wet_weight_kg"],
        "prompt": DEFAULT_PROMPT,
        "diameter_bop_m": round(bop_diameter(mesh.vertices), 6),
        "symmetries_continuous": copy.deepcopy(spec["symmetries_continuous"]),
        "symmetries_discrete": copy.deepcopy(spec["symmetries_discrete"]),
    }
    diameter, height = axial_dimensions(mesh.vertices)
    for key, value in (("diameter_m", diameter), ("height_m", height)):
        if abs(value - entry[key]) > 0.01 * entry[key]:
            raise RuntimeError(f"{name}: {key} is {value:.4f} m, Table 1 says {entry[key]}")
    # An odd step count puts the tested rotations between the mesh's sections.
    samples = surface_points(mesh)
    for T in symmetry_transforms(entry, n_continuous=7)[1:]:
        for points in (mesh.vertices, samples):
            res = symmetry_residual(mesh, T, points)
            if res > SYMMETRY_TOLERANCE_M:
                raise RuntimeError(f"{name}: declared symmetry leaves {res * 1e3:.2f} mm")
    return entry


_HEADER = """\
# CAD models of the paper's Table 1 (generated by poseidon.inputs.cadgen; do not edit by hand).
# Meshes are in meters, origin at the bounding-box centre, z along the long axis.
# diameter_m / height_m / wet_weight_kg: Table 1; diameter_bop_m: largest vertex-to-vertex
# distance (BOP diameter); prompt: Grounding DINO text prompt; symmetries in bop_toolkit
# model_info form with offsets and translations in meters (discrete: row-major 4x4).
"""


def write_registry(out_dir: Path | str) -> Path:
    """Build every model into ``out_dir`` and write ``models.yaml``; returns its path."""
    out_dir = Path(out_dir)
    paths = build_all(out_dir)
    registry = {}
    for name, path in paths.items():
        mesh = trimesh.load(path, process=False, force="mesh")
        registry[name] = registry_entry(name, mesh, path.name)
    text = yaml.safe_dump(registry, sort_keys=False, default_flow_style=None, width=100)
    out = out_dir / "models.yaml"
    out.write_text(_HEADER + text)
    return out


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python -m poseidon.inputs.cadgen [OUT_DIR]`` (default resources/cad)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_dir", nargs="?", default="resources/cad")
    args = parser.parse_args(argv)
    print(write_registry(args.out_dir))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
