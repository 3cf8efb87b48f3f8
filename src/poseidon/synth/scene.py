"""One object's synthetic scene: pose on a sloping seafloor, burial, coat, floor, camera, water.

Everything is drawn from ``ObjectSpec.seed``, so ``build_scene`` rebuilds the same scene that
``generate_dive`` rendered (tests use this to check the ground truth against the geometry).
Burial depth is the paper's: ``|z|`` of the lowest vertex of the posed clean CAD below z=0 of
the floor frame; the object is placed so that it is exactly the drawn depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from poseidon.aggregate.measures import burial_depth, burial_ratio, oriented_height
from poseidon.geometry.render import Light
from poseidon.geometry.transforms import make_T
from poseidon.inputs.cad import CadModel
from poseidon.synth.appearance import weather
from poseidon.synth.lens import Lens, draw_lens
from poseidon.synth.seafloor import Seafloor, make_seafloor
from poseidon.synth.trajectory import FlyBy, flyby
from poseidon.synth.water import Water, draw_water

MUNITIONS = frozenset({"depth_charge", "mousetrap"})
"""Models that fall nose first (CAD +z is the nose) and embed themselves in the sediment."""

# Angle (degrees) between the object's +z axis and the floor normal, per orientation class.
TILT_DEG = {
    "upright": (0.0, 6.0),
    "side": (84.0, 96.0),
    "tilted": (20.0, 70.0),
    "nose_tilted": (110.0, 160.0),
    "nose_down": (162.0, 180.0),
}


@dataclass(frozen=True)
class Difficulty:
    """What a difficulty level draws: models (weights), burial, coat, camera distance, slope,
    and the lens (focal length as a multiple of the frame width, radial distortion k1)."""

    models: dict[str, float]
    burial_m: tuple[float, float]
    max_burial_ratio: float
    encrustation_m: tuple[float, float]
    distance_m: tuple[float, float]
    slope_deg: tuple[float, float]
    containers: dict[str, float]
    munitions: dict[str, float]
    rust: float
    fouling: float
    focal_w: tuple[float, float]
    k1: tuple[float, float]


DIFFICULTIES = {
    "easy": Difficulty(
        models={"barrel": 1.0},
        burial_m=(0.05, 0.25),
        max_burial_ratio=0.45,
        encrustation_m=(0.01, 0.02),
        distance_m=(1.8, 3.2),
        slope_deg=(1.0, 5.0),
        containers={"upright": 0.5, "side": 0.5},
        munitions={"side": 0.7, "nose_tilted": 0.3},
        rust=0.45,
        fouling=0.3,
        focal_w=(0.6, 1.1),
        k1=(-0.1, 0.05),
    ),
    "normal": Difficulty(
        models={"barrel": 0.55, "depth_charge": 0.15, "mousetrap": 0.15, "smoke_float": 0.15},
        burial_m=(0.05, 0.5),
        max_burial_ratio=0.65,
        encrustation_m=(0.01, 0.03),
        distance_m=(2.0, 4.0),
        slope_deg=(2.0, 8.0),
        containers={"upright": 0.35, "side": 0.4, "tilted": 0.25},
        munitions={"side": 0.4, "nose_tilted": 0.3, "nose_down": 0.3},
        rust=0.6,
        fouling=0.5,
        focal_w=(0.42, 1.1),
        k1=(-0.3, 0.1),
    ),
    "hard": Difficulty(
        models={"depth_charge": 0.4, "mousetrap": 0.4, "barrel": 0.2},
        burial_m=(0.2, 0.7),
        max_burial_ratio=0.85,
        encrustation_m=(0.02, 0.03),
        distance_m=(2.5, 4.5),
        slope_deg=(3.0, 10.0),
        containers={"upright": 0.3, "side": 0.3, "tilted": 0.4},
        munitions={"side": 0.15, "nose_tilted": 0.3, "nose_down": 0.55},
        rust=0.8,
        fouling=0.8,
        focal_w=(0.42, 1.1),
        k1=(-0.3, 0.1),
    ),
}


@dataclass(frozen=True)
class ObjectSpec:
    """What the dive plan fixes for one object; the rest is drawn from ``seed``."""

    object_id: str
    model: str
    seed: int
    difficulty: str
    n_frames: int
    width: int
    height: int
    lat: float
    lon: float
    depth_m: float
    cluster: str
    start_s: float
    lens: str = "rov"


@dataclass
class ObjectScene:
    """A built scene: meshes, poses (floor frame and local ENU world), camera and water."""

    spec: ObjectSpec
    cad: CadModel
    clean: trimesh.Trimesh
    coat: trimesh.Trimesh
    floor: Seafloor
    orientation_class: str
    T_obj2floor: np.ndarray
    T_floor2world: np.ndarray
    burial_depth_m: float
    oriented_height_m: float
    burial_ratio: float
    encrustation_m: float
    K: np.ndarray
    lens: Lens
    T_world2cam: list[np.ndarray]
    trajectory: FlyBy
    water: Water
    lamp: Light
    ambient: float


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def pick(rng: np.random.Generator, weights: dict[str, float]) -> str:
    """A name drawn with the given relative weights."""
    names = list(weights)
    p = np.array([weights[n] for n in names], dtype=float)
    return names[rng.choice(len(names), p=p / p.sum())]


def orientation(rng: np.random.Generator, cls: str) -> np.ndarray:
    """R_obj2floor of an orientation class: tilt of the long axis, its azimuth, spin about it."""
    tilt = np.deg2rad(rng.uniform(*TILT_DEG[cls]))
    return _rot_z(rng.uniform(0, 2 * np.pi)) @ _rot_x(tilt) @ _rot_z(rng.uniform(0, 2 * np.pi))


def place(vertices: np.ndarray, R: np.ndarray, burial_m: float) -> np.ndarray:
    """T_obj2floor rotating by ``R`` with the lowest vertex ``burial_m`` below z=0, centred on
    the floor origin in x and y."""
    z = vertices @ R[2]
    return make_T(R, [0.0, 0.0, -burial_m - z.min()])


def draw_burial(rng: np.random.Generator, d: Difficulty, height: float) -> float:
    """Burial depth within the difficulty's range and below its fraction of the height."""
    hi = min(d.burial_m[1], d.max_burial_ratio * height)
    if hi <= d.burial_m[0]:
        return float(hi * rng.uniform(0.6, 1.0))
    return float(rng.uniform(d.burial_m[0], hi))


def build_scene(spec: ObjectSpec, cad: CadModel) -> ObjectScene:
    """Draw and build the scene of ``spec`` (deterministic in ``spec.seed``)."""
    rng = np.random.default_rng([spec.seed, 0])
    d = DIFFICULTIES[spec.difficulty]
    clean = cad.load_mesh()
    classes = d.munitions if spec.model in MUNITIONS else d.containers
    cls = pick(rng, classes)
    R = orientation(rng, cls)
    height = float(np.ptp(clean.vertices @ R[2]))
    T_obj2floor = place(clean.vertices, R, draw_burial(rng, d, height))
    slope = np.deg2rad(rng.uniform(*d.slope_deg))
    T_floor2world = make_T(_rot_z(rng.uniform(0, 2 * np.pi)) @ _rot_x(slope), np.zeros(3))

    sediment = np.array([0.56, 0.53, 0.47]) * rng.uniform(0.85, 1.1, 3) * rng.uniform(0.9, 1.1)
    posed = clean.vertices @ R.T + T_obj2floor[:3, 3]
    style = "pile" if rng.random() < 0.7 else "scour"
    floor = make_seafloor(rng, posed, clean.faces, style, sediment)
    encrustation = float(rng.uniform(*d.encrustation_m))
    coat = weather(clean, R, rng, encrustation, sediment, spec.model, d.rust, d.fouling)

    w, h = spec.width, spec.height
    # The generator's first camera; drawn always so that the scene's later draws stay the same
    # whatever the lens (which has a stream of its own, lens.py).
    f = rng.uniform(0.6, 1.1) * w
    K = np.array(
        [
            [f, 0.0, w / 2.0 + rng.uniform(-0.02, 0.02) * w],
            [0.0, f, h / 2.0 + rng.uniform(-0.02, 0.02) * h],
            [0.0, 0.0, 1.0],
        ]
    )
    lens = draw_lens(np.random.default_rng([spec.seed, 3]), spec.lens, K, w, h, d.focal_w, d.k1)
    top = max(float(posed[:, 2].max()), 0.1)
    target = T_floor2world[:3, :3] @ np.array([0.0, 0.0, 0.45 * top])
    cams, fly = flyby(rng, target, spec.n_frames, d.distance_m)
    water = draw_water(rng, spec.difficulty)
    # The clip's exposure (clip.py) normalises brightness; intensity only sets the scale.
    lamp = Light(
        kind="spot",
        position=(rng.uniform(-0.25, 0.25), -0.3, 0.05),
        direction=(0.0, 0.12, 1.0),
        intensity=float(0.9 * np.pi * fly.distance_m**2),
        inner_cone=0.2,
        outer_cone=0.65,
    )
    return ObjectScene(
        spec=spec,
        cad=cad,
        clean=clean,
        coat=coat,
        floor=floor,
        orientation_class=cls,
        T_obj2floor=T_obj2floor,
        T_floor2world=T_floor2world,
        burial_depth_m=burial_depth(clean.vertices, T_obj2floor),
        oriented_height_m=oriented_height(clean.vertices, T_obj2floor),
        burial_ratio=burial_ratio(clean.vertices, T_obj2floor),
        encrustation_m=encrustation,
        K=lens.K,
        lens=lens,
        T_world2cam=cams,
        trajectory=fly,
        water=water,
        lamp=lamp,
        ambient=0.001,
    )
