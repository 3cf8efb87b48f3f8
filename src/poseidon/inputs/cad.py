"""The CAD model registry (resources/cad/models.yaml) and mesh-file CAD models.

Each registry entry names a mesh in meters (origin at its bounding-box centre, z along the
long axis), the object's Table 1 dimensions and wet weight, the Grounding DINO prompt, the
BOP diameter used by the metrics, and its symmetries in bop_toolkit model_info form (see
``poseidon.geometry.symmetry``). An object may also name a mesh file directly instead of an entry.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml
from scipy.spatial.distance import cdist

from poseidon.geometry.symmetry import load_symmetries, symmetry_transforms

if TYPE_CHECKING:
    import trimesh

DEFAULT_REGISTRY = Path(__file__).resolve().parents[1] / "data" / "cad" / "models.yaml"
"""The repository's registry of the four Table 1 models."""
DEFAULT_PROMPT = "seabed underwater junk"
"""Grounding DINO text prompt of the paper (section 3.2)."""
MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off", ".glb", ".gltf")
"""Mesh file types accepted in place of a registry name."""
MAX_EXTENT_M = 50.0
"""A mesh larger than this is taken to be in the wrong unit (e.g. millimetres)."""

_REQUIRED = {
    "file": str,
    "title": str,
    "diameter_m": float,
    "height_m": float,
    "wet_weight_kg": float,
    "prompt": str,
    "diameter_bop_m": float,
}


@dataclass(frozen=True)
class CadModel:
    """One CAD model: its mesh file (meters) and metadata; ``symmetries`` in model_info form."""

    name: str
    mesh_path: Path
    title: str
    diameter_m: float
    height_m: float
    wet_weight_kg: float | None
    prompt: str
    diameter_bop_m: float
    symmetries: dict = field(default_factory=lambda: load_symmetries({}), compare=False)

    def load_mesh(self, coat_m: float = 0.0) -> trimesh.Trimesh:
        """The mesh in meters; parsed once per file version, returned as a fresh copy, grown
        by a crust ``coat_m`` thick where that is given (:func:`coated`)."""
        path = Path(self.mesh_path)
        stat = path.stat()
        mesh = _read_mesh(str(path.resolve()), stat.st_mtime_ns, stat.st_size).copy()
        return coated(mesh, coat_m) if coat_m else mesh

    def symmetry_transforms(
        self, max_step_rad: float | None = None, n_continuous: int = 36
    ) -> list[np.ndarray]:
        """4x4 symmetry transforms, identity first (see ``poseidon.geometry.symmetry``)."""
        return symmetry_transforms(self.symmetries, max_step_rad, n_continuous)


def coated(mesh: trimesh.Trimesh, thickness_m: float, max_edge_m: float = 0.05) -> trimesh.Trimesh:
    """A copy of ``mesh`` grown by ``thickness_m`` along its vertex normals (coincident vertices
    merged first, so edges round off instead of opening): the object as the camera sees it
    after years of sediment and marine growth. The paper puts its underestimated burial
    depths down to that extra volume, which the bare CAD lacks: ICP and the size correction
    (refine_pose) fit this grown copy to the cloud, so the crust is not taken for size."""
    import trimesh

    if thickness_m < 0:
        raise ValueError(f"coat thickness: expected >= 0 m, got {thickness_m}")
    # long faces split first: their corners' normals lean over the edges they share, and
    # would carry the whole face out by less than the thickness
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=max_edge_m)
    grown = trimesh.Trimesh(v, f, process=True)
    grown.vertices = grown.vertices + thickness_m * grown.vertex_normals
    return grown


@functools.lru_cache(maxsize=32)
def _read_mesh(path: str, mtime_ns: int, size: int) -> trimesh.Trimesh:
    """Parse a mesh file once per (path, mtime, size); raises ValueError if unusable."""
    import trimesh  # here: stages that only read the registry skip its 1-2 s import

    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:
        raise ValueError(f"{path}: cannot read mesh ({exc})") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"{path}: not a triangle mesh with faces")
    return mesh


def axial_dimensions(vertices: np.ndarray) -> tuple[float, float]:
    """(diameter, height) in meters of (N, 3) vertices about the z axis.

    Diameter is twice the largest distance from the z axis, height the z extent, as the
    paper's Table 1 measures objects.
    """
    v = np.asarray(vertices, dtype=float)
    radial = np.hypot(v[:, 0], v[:, 1])
    return 2.0 * float(radial.max()), float(np.ptp(v[:, 2]))


def bop_diameter(vertices: np.ndarray) -> float:
    """BOP object diameter: the largest distance (m) between any two of (N, 3) vertices."""
    import trimesh

    v = np.asarray(vertices, dtype=float)
    if len(v) >= 4:
        try:
            v = v[trimesh.convex.convex_hull(v).vertices]
        except Exception:  # degenerate (e.g. flat) point sets: use them all
            pass
    best = 0.0
    for i in range(0, len(v), 512):
        best = max(best, float(cdist(v[i : i + 512], v).max()))
    return best


def _number(path: Path, name: str, key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{path}: model '{name}', key '{key}': expected a number, got {value!r}")
    if value <= 0:
        raise ValueError(f"{path}: model '{name}', key '{key}': must be positive, got {value}")
    return float(value)


def _model_from_entry(path: Path, name: str, entry) -> CadModel:
    """One registry entry as a CadModel; ValueError naming the file and key if malformed."""
    if not isinstance(entry, Mapping):
        raise ValueError(f"{path}: model '{name}': expected a mapping of keys, got {entry!r}")
    missing = [k for k in _REQUIRED if k not in entry]
    if missing:
        raise ValueError(f"{path}: model '{name}': missing key(s) {', '.join(missing)}")
    values = {}
    for key, kind in _REQUIRED.items():
        if kind is float:
            values[key] = _number(path, name, key, entry[key])
        elif not isinstance(entry[key], str) or not entry[key].strip():
            raise ValueError(f"{path}: model '{name}', key '{key}': expected a non-empty string")
        else:
            values[key] = entry[key]
    mesh_path = (path.parent / values["file"]).resolve()
    if not mesh_path.is_file():
        raise ValueError(f"{path}: model '{name}', key 'file': {mesh_path} not found")
    try:
        symmetries = load_symmetries(entry)
    except ValueError as exc:
        raise ValueError(f"{path}: model '{name}', key {exc}") from None
    return CadModel(
        name=name,
        mesh_path=mesh_path,
        title=values["title"],
        diameter_m=values["diameter_m"],
        height_m=values["height_m"],
        wet_weight_kg=values["wet_weight_kg"],
        prompt=values["prompt"],
        diameter_bop_m=values["diameter_bop_m"],
        symmetries=symmetries,
    )


def load_registry(path: Path | str | None = None) -> dict[str, CadModel]:
    """Read models.yaml (default: the repository's) into name -> CadModel.

    Raises FileNotFoundError if the file is missing and ValueError, naming the file and
    the offending model and key, if it is malformed or a mesh file is missing.
    """
    path = Path(path) if path is not None else DEFAULT_REGISTRY
    if not path.is_file():
        raise FileNotFoundError(f"CAD registry not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML ({exc})") from exc
    if not isinstance(data, Mapping) or not data:
        raise ValueError(f"{path}: expected a mapping of model names to entries")
    return {str(name): _model_from_entry(path, str(name), e) for name, e in data.items()}


def model_from_mesh(mesh_path: Path | str, name: str | None = None) -> CadModel:
    """A CadModel for a bare mesh file in meters: no symmetries, sizes measured from it."""
    mesh_path = Path(mesh_path).resolve()
    stat = mesh_path.stat()
    mesh = _read_mesh(str(mesh_path), stat.st_mtime_ns, stat.st_size)
    extent = float(np.max(mesh.extents))
    if not 0.0 < extent <= MAX_EXTENT_M:
        raise ValueError(
            f"{mesh_path}: mesh extent is {extent:g}; meshes must be in meters "
            f"(at most {MAX_EXTENT_M:g} m; millimetres?)"
        )
    diameter, height = axial_dimensions(mesh.vertices)
    return CadModel(
        name=name or mesh_path.stem,
        mesh_path=mesh_path,
        title=mesh_path.stem,
        diameter_m=diameter,
        height_m=height,
        wet_weight_kg=None,
        prompt=DEFAULT_PROMPT,
        diameter_bop_m=bop_diameter(mesh.vertices),
    )


def resolve_cad_model(
    value: str, registry: Mapping[str, CadModel], base_dir: Path | str
) -> CadModel:
    """The CadModel that ``value`` names: a registry name, or a mesh path (meters).

    A relative path is taken relative to ``base_dir``. Raises ValueError listing the known
    names when ``value`` is neither.
    """
    value = str(value).strip()
    if value in registry:
        return registry[value]
    candidate = Path(value).expanduser()
    if not candidate.is_absolute():
        candidate = Path(base_dir) / candidate
    known = ", ".join(sorted(registry)) or "(registry is empty)"
    if candidate.suffix.lower() in MESH_SUFFIXES:
        if not candidate.is_file():
            raise ValueError(
                f"CAD model '{value}': mesh file {candidate} not found "
                f"(nor is it a registry name; known: {known})"
            )
        return model_from_mesh(candidate)
    raise ValueError(
        f"unknown CAD model '{value}': not a registry name (known: {known}) "
        f"nor a mesh file ({', '.join(MESH_SUFFIXES)})"
    )


def cad_for(ref: dict | CadModel) -> CadModel:
    """The CAD model of ``ref`` (``cad_model``, ``cad_path``, optional ``registry``: what the
    rules pass): its registry entry, or the bare mesh it names; a CadModel as it is."""
    if isinstance(ref, CadModel):
        return ref
    registry = load_registry(ref.get("registry"))
    if ref["cad_model"] in registry:
        return registry[ref["cad_model"]]
    return model_from_mesh(ref["cad_path"])
