"""How an object looks after decades on the seafloor: encrusted, rusted, fouled and dusted.

The clean CAD is subdivided and pushed out along its normals by a lumpy coat whose mean
thickness is ``encrustation_m`` (the paper blames this extra volume for its underestimation
bias), then coloured per vertex: remaining paint, rust, pale biofouling, and sediment dust
settled on the faces that point up out of the floor.
"""

from __future__ import annotations

import numpy as np
import trimesh

from poseidon.synth.noise import smooth_noise

MAX_EDGE_M = 0.022
_PAINTS = {
    "barrel": [(0.21, 0.22, 0.20), (0.25, 0.24, 0.23), (0.29, 0.27, 0.23)],
    "smoke_float": [(0.28, 0.29, 0.25), (0.23, 0.23, 0.22)],
    "depth_charge": [(0.24, 0.25, 0.23), (0.19, 0.19, 0.19)],
    "mousetrap": [(0.26, 0.26, 0.23), (0.21, 0.21, 0.22)],
}
_RUST_DARK = np.array([0.24, 0.15, 0.10])
_RUST_ORANGE = np.array([0.50, 0.31, 0.18])
_FOULING = np.array([0.80, 0.78, 0.72])


def weather(
    mesh: trimesh.Trimesh,
    R_obj2floor: np.ndarray,
    rng: np.random.Generator,
    encrustation_m: float,
    sediment_rgb: np.ndarray,
    model: str,
    rust: float = 0.6,
    fouling: float = 0.5,
) -> trimesh.Trimesh:
    """An encrusted, coloured copy of ``mesh`` (object frame) with sRGB vertex colours.

    ``R_obj2floor`` says which faces point up (where dust settles); ``rust`` and ``fouling``
    (0..1) set how much of the surface each covers.
    """
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=MAX_EDGE_M)
    coat = trimesh.Trimesh(v, f, process=True)
    v = coat.vertices
    normals = coat.vertex_normals
    lumps = smooth_noise(rng, v, 0.08, octaves=2)
    grain = smooth_noise(rng, v, 0.012, octaves=1)
    offset = encrustation_m * (0.6 + 0.8 * lumps) + 0.003 * (grain - 0.5)
    coat.vertices = v + normals * offset[:, None]

    paints = _PAINTS.get(model, _PAINTS["barrel"])
    paint = np.asarray(paints[rng.integers(len(paints))])
    rust_field = smooth_noise(rng, v, 0.12, octaves=3)
    rust_mix = smooth_noise(rng, v, 0.05, octaves=2)
    rust_w = np.clip((rust_field - (1.0 - rust)) / 0.15, 0.0, 1.0)[:, None]
    rust_col = _RUST_DARK + rust_mix[:, None] * (_RUST_ORANGE - _RUST_DARK)
    colour = paint * (1.0 - rust_w) + rust_col * rust_w

    colonies = smooth_noise(rng, v, 0.15, octaves=1)
    spots = smooth_noise(rng, v, 0.02, octaves=2) * (0.6 + 0.4 * colonies)
    foul_w = np.clip((spots - (1.0 - 0.25 * fouling)) / 0.05, 0.0, 1.0)[:, None]
    colour = colour * (1.0 - foul_w) + _FOULING * foul_w

    up = normals @ np.asarray(R_obj2floor)[2]
    dust_amount = rng.uniform(0.5, 0.9)
    dust = smooth_noise(rng, v, 0.1, octaves=2)
    dust_w = (np.clip(up, 0.0, 1.0) ** 1.5 * dust_amount * (0.6 + 0.4 * dust))[:, None]
    colour = colour * (1.0 - dust_w) + np.asarray(sediment_rgb) * 0.9 * dust_w

    grime = 0.8 + 0.2 * grain
    colour = colour * grime[:, None]
    rgba = np.column_stack([np.clip(colour, 0.0, 1.0) * 255.0, np.full(len(v), 255.0)])
    coat.visual = trimesh.visual.ColorVisuals(coat, vertex_colors=rgba.astype(np.uint8))
    return coat
