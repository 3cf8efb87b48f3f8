"""Template renders (FoundPose): the untextured CAD model from a viewsphere of directions and
in-plane rotations, each rendered straight into the crop camera a query would get."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from poseidon.geometry.render import Light, Renderer
from poseidon.inputs.cad import CadModel
from poseidon.pose.crops import crop_camera, outline_pixels, pixel_rays

# Directional lights in the camera frame (direction of travel): one along the optical axis
# and three oblique ones, so that no face of the untextured model is left flat.
LIGHTS = (
    Light(kind="directional", direction=(0.0, 0.0, 1.0), intensity=1.6),
    Light(kind="directional", direction=(0.6, 0.5, 1.0), intensity=0.8),
    Light(kind="directional", direction=(-0.6, 0.5, 1.0), intensity=0.8),
    Light(kind="directional", direction=(0.0, -0.7, 1.0), intensity=0.5),
)
AMBIENT = 0.68
DIFFUSE = 0.22
"""Ambient light and the diffuse gain of LIGHTS, in units of the unlit colour: the grey levels
that pyrender's lit shader gave the templates before (fitted on the barrel's, 2.3 levels RMS)."""


def shade(albedo: np.ndarray, normals: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Lambertian uint8 RGB of ``albedo`` (uint8, unlit) under LIGHTS and AMBIENT.

    Shaded here, not by the GL driver: Mesa's llvmpipe lit shader moves a few dozen pixels of a
    template set by one grey level from run to run (depth, masks, flat colours and normals
    stay bit-identical), which changed template retrieval and burial depths by mm between runs.
    """
    light = np.full(mask.shape, AMBIENT, np.float32)
    for lt in LIGHTS:
        d = np.asarray(lt.direction, np.float32)
        d /= np.linalg.norm(d)
        light += np.float32(DIFFUSE * lt.intensity) * np.clip(-(normals @ d), 0.0, None)
    rgb = albedo.astype(np.float32) * light[..., None]
    rgb[~mask] = albedo[~mask]
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8)


def viewsphere(n: int) -> np.ndarray:
    """(n, 3) unit vectors, evenly spread on the sphere (Fibonacci lattice, z from 1 to -1)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    r = np.sqrt(1.0 - z**2)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def look_at(direction: np.ndarray, distance: float) -> np.ndarray:
    """T_obj2cam of a camera at ``distance * direction`` looking at the object's origin.

    The image's up (-y) follows the object's +z where it can (+x when looking along z).
    """
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    z = -d
    up = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z])
    T[:3, 3] = [0.0, 0.0, distance]
    return T


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class Template:
    """One rendered template: crop RGB (S, S, 3) uint8, z-depth (S, S) m, mask, camera."""

    index: int
    viewpoint: int
    inplane: int
    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    K: np.ndarray
    T_obj2cam: np.ndarray


def render_templates(cad: CadModel, conf: Mapping, renderer: Renderer | None = None):
    """Yield the :class:`Template` s of ``conf`` (the templates stage's, merged) one at a time."""
    size = conf["crop_size"]
    mesh = cad.load_mesh()
    radius = 0.5 * cad.diameter_bop_m
    distance = conf["distance_diameters"] * cad.diameter_bop_m
    # A first, mask-only render frames the bounding sphere with 10% to spare; its outline
    # gives the box of every in-plane rotation of that viewpoint.
    f0 = 0.5 * size / (1.1 * np.tan(np.arcsin(min(radius / distance, 0.99))))
    K0 = np.array([[f0, 0, (size - 1) / 2], [0, f0, (size - 1) / 2], [0, 0, 1.0]])
    own = renderer is None
    r = Renderer(size, size) if own else renderer
    try:
        index = 0
        for v, direction in enumerate(viewsphere(conf["n_viewpoints"])):
            T_base = look_at(direction, distance)
            out = r.render([mesh], [T_base], K0, color=False)
            rays = pixel_rays(outline_pixels(out.masks[0]), K0)
            for k in range(conf["n_inplane"]):
                R_roll = rot_z(2.0 * np.pi * k / conf["n_inplane"])
                K, R_crop = crop_camera(rays @ R_roll.T, size, conf["crop_rel_pad"])
                T = np.eye(4)
                T[:3, :3] = R_crop @ R_roll
                T = T @ T_base
                o = r.render([mesh], [T], K, flat=True, normals=True)
                mask = o.masks[0] & (o.depth > 0)
                rgb = shade(o.color, o.normals, mask)
                yield Template(index, v, k, rgb, o.depth, mask, K, T)
                index += 1
    finally:
        if own:
            r.close()
