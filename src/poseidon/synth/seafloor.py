"""The seafloor around one object: a heightfield in the floor frame and its sediment texture.

The floor frame's z=0 plane is the local seafloor plane that burial depth is measured from, so
the heightfield stays within a few millimetres of z=0 in an annulus around the object
(``QUIET_FROM_M`` to ``QUIET_TO_M`` from its footprint): sediment piled against the object or a
scour ring stays inside ``PILE_MAX_WIDTH_M`` of where it enters the sediment, and the
centimetre-scale undulation of the wider floor fades in only beyond the annulus. The slope of
the site lives in the floor frame's tilt (``scene.py``), not here.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pyrender
import trimesh
from scipy.ndimage import map_coordinates
from scipy.spatial import ConvexHull

from poseidon.synth.noise import fractal_tile, smooth_noise

QUIET_FROM_M = 0.3
QUIET_TO_M = 1.5
"""The annulus (meters from the object's footprint) where the floor is within 1 cm of z=0."""
PILE_MAX_WIDTH_M = QUIET_FROM_M - 0.12
"""Pile or scour reach from where the object enters the sediment; the margin covers the
difference between a footprint and its convex hull (fins, hoops)."""
NEAR_RELIEF_M = 0.004
FAR_RELIEF_FROM_M = QUIET_TO_M + 0.2
TILE_M = 2.56
"""Side of the periodic texture tile; its 2048 texels give 1.25 mm, about a pixel at 1.5 m."""
TILE_PX = 2048


@dataclass
class Seafloor:
    """Heightfield ``heights[i, j]`` at (``xs[j]``, ``ys[i]``) in the floor frame, its mesh
    (floor frame, geometry only) and the pyrender mesh with texture and shading variation."""

    xs: np.ndarray
    ys: np.ndarray
    heights: np.ndarray
    mesh: trimesh.Trimesh
    render_mesh: pyrender.Mesh
    sediment_rgb: np.ndarray


def grid_axis(half_fine: float = 2.0, step: float = 0.025, half_extent: float = 16.0) -> np.ndarray:
    """Grid coordinates: ``step`` spacing within ``half_fine`` of 0, growing outward to
    ``half_extent`` (the far floor is seen at grazing angles and fades into the water)."""
    n = int(round(half_fine / step))
    fine = np.arange(-n, n + 1) * step
    outer = [half_fine]
    d = step
    while outer[-1] < half_extent:
        d *= 1.15
        outer.append(outer[-1] + d)
    outer = np.array(outer[1:])
    return np.concatenate([-outer[::-1], fine, outer])


def polygon_distance(points_xy: np.ndarray, hull_xy: np.ndarray, reach: float = 3.0) -> np.ndarray:
    """Distance (m) of (N, 2) points to the convex hull of (M, 2) points; 0 inside.

    Exact to a few millimetres up to ``reach`` from the hull's bounding box (a distance
    transform on a 5 mm raster), and beyond it the distance to that box, a lower bound.
    """
    res = 0.005
    poly = hull_xy[ConvexHull(hull_xy).vertices]
    lo = poly.min(axis=0) - reach
    hi = poly.max(axis=0) + reach
    shape = tuple(int(np.ceil(n)) + 1 for n in ((hi - lo) / res)[::-1])
    free = np.full(shape, 255, np.uint8)
    cv2.fillConvexPoly(free, np.round((poly - lo) / res).astype(np.int32), 0)
    raster = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * res
    box_lo, box_hi = poly.min(axis=0), poly.max(axis=0)
    outside = np.maximum(np.maximum(box_lo - points_xy, points_xy - box_hi), 0.0)
    dist = np.hypot(outside[:, 0], outside[:, 1])
    ij = (points_xy - lo) / res
    near = np.all((ij >= 0) & (ij <= np.array(shape[::-1]) - 1), axis=1)
    dist[near] = map_coordinates(raster, ij[near][:, ::-1].T, order=1)
    return dist


def _section_xy(vertices_floor: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Points where the posed object's surface crosses z=0 (where it enters the sediment)."""
    mesh = trimesh.Trimesh(vertices_floor, faces, process=False)
    lines = trimesh.intersections.mesh_plane(mesh, plane_normal=[0, 0, 1], plane_origin=[0, 0, 0])
    pts = lines.reshape(-1, 3)[:, :2]
    if len(pts) < 3:
        pts = vertices_floor[np.argsort(vertices_floor[:, 2])[:8], :2]
    return pts


def heightfield(
    rng: np.random.Generator,
    xs: np.ndarray,
    ys: np.ndarray,
    vertices_floor: np.ndarray,
    faces: np.ndarray,
    style: str,
) -> tuple[np.ndarray, np.ndarray]:
    """Heights (len(ys), len(xs)) and footprint distances of the grid around a posed object.

    ``vertices_floor`` are the clean CAD vertices in the floor frame; ``style`` is "pile"
    (sediment banked against the object) or "scour" (a moat around it).
    """
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    d_foot = polygon_distance(pts, vertices_floor[:, :2])
    section = _section_xy(vertices_floor, faces)
    d_sec = polygon_distance(pts, section)
    centre = section.mean(axis=0)
    theta = np.arctan2(pts[:, 1] - centre[1], pts[:, 0] - centre[0])

    width = rng.uniform(0.08, PILE_MAX_WIDTH_M)
    amp = rng.uniform(0.02, 0.07) if style == "pile" else -rng.uniform(0.02, 0.05)
    # Currents bank sediment higher on one side of the object.
    sided = 1.0 + 0.5 * np.cos(theta - rng.uniform(0, 2 * np.pi))
    t = np.clip(1.0 - d_sec / width, 0.0, 1.0)
    ring = amp * sided * t**2 if style == "pile" else amp * sided * np.sin(np.pi * t) ** 2

    near = NEAR_RELIEF_M * (2.0 * smooth_noise(rng, pts, 0.25, octaves=3) - 1.0)
    far_amp = rng.uniform(0.02, 0.05)
    far = far_amp * (2.0 * smooth_noise(rng, pts, 1.2, octaves=4) - 1.0)
    ramp = np.clip((d_foot - FAR_RELIEF_FROM_M) / 1.0, 0.0, 1.0)
    ramp = ramp * ramp * (3 - 2 * ramp)
    h = ring + near + ramp * far
    return h.reshape(gx.shape), d_foot.reshape(gx.shape)


def _wrap_fold(canvas: np.ndarray, pad: int) -> np.ndarray:
    """Fold a padded canvas onto its periodic tile (what was drawn past an edge wraps)."""
    n = canvas.shape[0] - 2 * pad
    tile = canvas[pad : pad + n, pad : pad + n].copy()
    tile[:pad] += canvas[pad + n :, pad : pad + n]
    tile[-pad:] += canvas[:pad, pad : pad + n]
    tile[:, :pad] += canvas[pad : pad + n, pad + n :]
    tile[:, -pad:] += canvas[pad : pad + n, :pad]
    tile[:pad, :pad] += canvas[pad + n :, pad + n :]
    tile[-pad:, -pad:] += canvas[:pad, :pad]
    tile[:pad, -pad:] += canvas[pad + n :, :pad]
    tile[-pad:, :pad] += canvas[:pad, pad + n :]
    return tile


def _discs(
    rng: np.random.Generator,
    n: int,
    count: int,
    r_px: tuple[float, float],
    dark_fraction: float,
    rim: float = 0.0,
) -> np.ndarray:
    """Periodic field of small discs of signed weight: pebbles and shell bits (light), holes
    and faecal pellets (dark); ``rim`` > 0 rings dark discs with a raised light rim (burrows)."""
    pad = int(np.ceil(r_px[1] * (1.0 + rim))) + 2
    canvas = np.zeros((n + 2 * pad, n + 2 * pad), np.float32)
    xy = rng.uniform(0, n, (count, 2)) + pad
    radius = np.exp(rng.uniform(np.log(r_px[0]), np.log(r_px[1]), count))
    dark = rng.random(count) < dark_fraction
    weight = np.where(dark, -1.0, 1.0) * rng.uniform(0.5, 1.0, count)
    squash = rng.uniform(0.45, 1.0, count)
    angle = rng.uniform(0.0, 180.0, count)
    scale = 1 << 2
    for k in range(count):
        centre = (int(xy[k, 0] * scale), int(xy[k, 1] * scale))
        axes = (int(radius[k] * scale), int(radius[k] * squash[k] * scale))
        if dark[k] and rim > 0:
            outer = (int(axes[0] * (1 + rim)), int(axes[1] * (1 + rim)))
            cv2.ellipse(
                canvas, centre, outer, angle[k], 0, 360, 0.4 * abs(weight[k]), -1, cv2.LINE_AA, 2
            )
        cv2.ellipse(canvas, centre, axes, angle[k], 0, 360, float(weight[k]), -1, cv2.LINE_AA, 2)
    return _wrap_fold(canvas, pad)


def sediment_texture(rng: np.random.Generator, sediment_rgb: np.ndarray, size: int = TILE_PX):
    """Periodic RGB uint8 tile of sediment: multi-octave blotches, grain, pebbles, burrows and
    (sometimes) ripples. Its features span 3 to 50 texels (4 mm to 6 cm), the scales at which
    SIFT finds them in frames taken 1.5 to 5 m away."""
    base = fractal_tile(rng, size, min_cycles=2, octaves=[(0.10, 2.4), (0.08, 1.0), (0.04, 0.0)])
    if rng.random() < 0.25:
        k = rng.integers(10, 24, 2) * rng.choice([-1, 1], 2)
        k[rng.integers(2)] //= 3
        yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
        warp = 0.9 * fractal_tile(rng, size, beta=3.0)
        base += 0.03 * np.sin(2 * np.pi * (k[0] * xx + k[1] * yy) + warp)
    area = size * size
    base += 0.30 * _discs(rng, size, area // 150, (1.5, 5.0), dark_fraction=0.5)
    base += 0.35 * _discs(rng, size, area // 12000, (4.0, 20.0), dark_fraction=0.8, rim=0.5)
    tint = 0.5 + 0.5 * np.tanh(fractal_tile(rng, size, beta=2.5, min_cycles=2))
    olive = np.array([0.96, 1.0, 0.9], np.float32)
    grey = np.array([1.0, 0.98, 1.0], np.float32)
    colour = sediment_rgb[None, None, :] * (
        tint[..., None] * olive + (1.0 - tint[..., None]) * grey
    )
    img = colour * (1.0 + base[..., None])
    return np.clip(img * 255.0, 0, 255).astype(np.uint8)


def _grid_faces(ny: int, nx: int) -> np.ndarray:
    idx = np.arange(ny * nx).reshape(ny, nx)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    return np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])


def make_seafloor(
    rng: np.random.Generator,
    vertices_floor: np.ndarray,
    faces: np.ndarray,
    style: str,
    sediment_rgb: np.ndarray,
) -> Seafloor:
    """The floor around an object posed by ``vertices_floor`` (clean CAD in the floor frame)."""
    xs = ys = grid_axis()
    heights, d_foot = heightfield(rng, xs, ys, vertices_floor, faces, style)
    gx, gy = np.meshgrid(xs, ys)
    verts = np.column_stack([gx.ravel(), gy.ravel(), heights.ravel()])
    tri = _grid_faces(len(ys), len(xs))
    mesh = trimesh.Trimesh(verts, tri, process=False)

    texture = sediment_texture(rng, sediment_rgb)
    # Shading that varies over metres without repeating, so the tile's period never shows.
    patch = 0.88 + 0.12 * smooth_noise(rng, verts[:, :2], 0.6, octaves=3)
    stain = 0.35 * np.exp(-d_foot.ravel() / 0.35) * rng.uniform(0.3, 1.0)
    rgb = patch[:, None] * (1.0 - stain[:, None] * np.array([0.0, 0.3, 0.55]))
    uv = (verts[:, :2] / TILE_M).astype(np.float32)
    material = pyrender.MetallicRoughnessMaterial(
        alphaMode="OPAQUE",
        baseColorFactor=[1.0, 1.0, 1.0, 1.0],
        baseColorTexture=pyrender.Texture(source=texture, source_channels="RGB"),
        metallicFactor=0.0,
        roughnessFactor=1.0,
    )
    primitive = pyrender.Primitive(
        positions=verts.astype(np.float32),
        normals=mesh.vertex_normals.astype(np.float32),
        texcoord_0=uv,
        color_0=np.clip(rgb, 0.0, 1.0).astype(np.float32),
        indices=tri,
        material=material,
    )
    return Seafloor(xs, ys, heights, mesh, pyrender.Mesh([primitive]), sediment_rgb)
