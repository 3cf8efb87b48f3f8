"""Offscreen rendering of posed meshes through OpenCV pinhole cameras (pyrender over EGL).

One :class:`Renderer` serves templates, synthetic dives, the VSD metric and QA pictures: it keeps
its EGL context and the meshes already uploaded across calls, since creating either is the slow
part on a software OpenGL driver.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402
import pyrender  # noqa: E402
import trimesh  # noqa: E402

# OpenCV camera (x right, y down, z forward) -> OpenGL camera (y up, looking down -z).
_CV2GL = np.diag([1.0, -1.0, -1.0, 1.0])
_MESH_CACHE_SIZE = 16


@dataclass(frozen=True)
class Light:
    """A light placed in the OpenCV camera frame; it moves with the camera.

    ``kind`` is "point", "spot" (inverse-square falloff, cone angles in radians) or
    "directional" (``direction`` only). Intensity follows pyrender: radiance = intensity / d^2
    for point and spot lights.
    """

    kind: str = "spot"
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    intensity: float = 10.0
    inner_cone: float = 0.35
    outer_cone: float = 0.8


@dataclass
class RenderOutput:
    """Colour (H, W, 3) uint8, z-depth (H, W) float32 in meters (0 where empty), per-mesh
    visible masks (H, W) bool in the order of the meshes given, and (if asked for) unit surface
    normals (H, W, 3) float32 in the camera frame (0 where empty)."""

    color: np.ndarray | None
    depth: np.ndarray
    masks: list[np.ndarray]
    normals: np.ndarray | None = None


def to_pyrender(
    mesh: trimesh.Trimesh,
    smooth: bool = True,
    roughness: float = 0.9,
    base_color: Sequence[float] = (0.6, 0.6, 0.6),
) -> pyrender.Mesh:
    """Opaque pyrender mesh keeping a trimesh's vertex colours or texture.

    pyrender's own ``from_trimesh`` drops vertex colours whenever a material is given and makes
    every coloured mesh alpha-blended; this builds the primitive directly instead. Vertex
    colours multiply the shaded colour; a texture is the base colour (sRGB).
    """
    color_0 = texcoord_0 = texture = None
    factor = [*base_color, 1.0]
    visual = mesh.visual
    if visual.kind == "vertex":
        color_0 = np.asarray(visual.vertex_colors)[:, :3]
        factor = [1.0, 1.0, 1.0, 1.0]
    elif visual.kind == "face":
        smooth = False
        color_0 = np.repeat(np.asarray(visual.face_colors)[:, :3], 3, axis=0)
        factor = [1.0, 1.0, 1.0, 1.0]
    elif visual.kind == "texture" and visual.uv is not None:
        texcoord_0 = np.asarray(visual.uv, dtype=np.float32)
        image = getattr(visual.material, "image", None)
        if image is None:
            image = getattr(visual.material, "baseColorTexture", None)
        if image is not None:
            texture = pyrender.Texture(
                source=np.asarray(image.convert("RGB")), source_channels="RGB"
            )
            factor = [1.0, 1.0, 1.0, 1.0]
    if smooth:
        positions, normals, indices = mesh.vertices, mesh.vertex_normals, mesh.faces
    else:
        positions = mesh.vertices[mesh.faces].reshape(-1, 3)
        normals = np.repeat(mesh.face_normals, 3, axis=0)
        indices = None
        if texcoord_0 is not None:
            texcoord_0 = texcoord_0[mesh.faces].reshape(-1, 2)
        if color_0 is not None and visual.kind == "vertex":
            color_0 = color_0[mesh.faces].reshape(-1, 3)
    material = pyrender.MetallicRoughnessMaterial(
        alphaMode="OPAQUE",
        baseColorFactor=factor,
        baseColorTexture=texture,
        metallicFactor=0.0,
        roughnessFactor=roughness,
        doubleSided=False,
    )
    primitive = pyrender.Primitive(
        positions=np.asarray(positions, dtype=np.float32),
        normals=np.asarray(normals, dtype=np.float32),
        texcoord_0=texcoord_0,
        color_0=color_0,
        indices=indices,
        material=material,
    )
    return pyrender.Mesh(primitives=[primitive])


def _normal_twin(mesh: pyrender.Mesh) -> pyrender.Mesh:
    """A hidden copy of ``mesh`` whose flat colour is its object-frame normal, (n + 1) / 2."""
    primitives = []
    for p in mesh.primitives:
        colour = np.clip((np.asarray(p.normals, dtype=np.float32) + 1.0) / 2.0, 0.0, 1.0)
        primitives.append(
            pyrender.Primitive(
                positions=p.positions,
                normals=p.normals,
                color_0=colour,
                indices=p.indices,
                material=pyrender.MetallicRoughnessMaterial(alphaMode="OPAQUE"),
                mode=p.mode,
            )
        )
    twin = pyrender.Mesh(primitives=primitives, is_visible=False)
    return _with_bounds(twin)


def _light_node(light: Light) -> pyrender.Node:
    """A pyrender light node posed in the OpenCV camera frame (= the scene frame here)."""
    if light.kind == "point":
        pl = pyrender.PointLight(color=light.color, intensity=light.intensity)
    elif light.kind == "spot":
        pl = pyrender.SpotLight(
            color=light.color,
            intensity=light.intensity,
            innerConeAngle=light.inner_cone,
            outerConeAngle=light.outer_cone,
        )
    elif light.kind == "directional":
        pl = pyrender.DirectionalLight(color=light.color, intensity=light.intensity)
    else:
        raise ValueError(f"unknown light kind {light.kind!r}: expected point, spot or directional")
    # pyrender lights shine along their node's -z axis.
    d = np.asarray(light.direction, dtype=float)
    z = -d / np.linalg.norm(d)
    helper = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    pose[:3, 3] = light.position
    return pyrender.Node(light=pl, matrix=pose)


class Renderer:
    """Offscreen renderer of meshes posed by ``T_obj2cam`` (OpenCV) through intrinsics ``K``.

    The scene frame is the OpenCV camera frame. Meshes given as trimesh are converted once and
    kept (a small cache keyed by object identity), so rendering the same meshes over many frames
    only updates their poses; treat a mesh as read-only once rendered. Lit rendering uses
    pyrender's PBR shader, which is slow on a software driver: for many frames, render ``flat``
    with ``normals`` and light in numpy (as ``poseidon.synth`` does).
    """

    def __init__(self, width: int, height: int, znear: float = 0.05, zfar: float = 200.0):
        self.width, self.height = int(width), int(height)
        self.znear, self.zfar = float(znear), float(zfar)
        self._offscreen = pyrender.OffscreenRenderer(self.width, self.height)
        self._scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 1.0])
        self._camera_node = None
        self._camera_K: np.ndarray | None = None
        self._lights: list[Light] | None = None
        self._mesh_nodes: list[pyrender.Node] = []
        self._twin_nodes: dict[int, pyrender.Node] = {}
        self._light_nodes: list[pyrender.Node] = []
        self._converted: OrderedDict[int, tuple[trimesh.Trimesh, pyrender.Mesh]] = OrderedDict()
        self._twins: OrderedDict[int, tuple[pyrender.Mesh, pyrender.Mesh]] = OrderedDict()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def resize(self, width: int, height: int) -> None:
        """Render ``width`` x ``height`` images from now on (same context, same meshes)."""
        if self._offscreen is None:
            raise RuntimeError("renderer is closed")
        self.width, self.height = int(width), int(height)
        self._offscreen.viewport_width, self._offscreen.viewport_height = self.width, self.height

    def close(self) -> None:
        """Release the EGL context."""
        if self._offscreen is not None:
            self._offscreen.delete()
            self._offscreen = None

    def _pyrender_mesh(self, mesh) -> pyrender.Mesh:
        if isinstance(mesh, pyrender.Mesh):
            return _with_bounds(mesh)
        key = id(mesh)
        if key in self._converted and self._converted[key][0] is mesh:
            self._converted.move_to_end(key)
            return self._converted[key][1]
        converted = _with_bounds(to_pyrender(mesh))
        self._converted[key] = (mesh, converted)
        while len(self._converted) > _MESH_CACHE_SIZE:
            self._converted.popitem(last=False)
        return converted

    def _set_meshes(self, meshes, poses) -> None:
        """Reuse the scene's nodes where the same mesh comes back; add and remove the rest."""
        wanted = [self._pyrender_mesh(m) for m in meshes]
        free: dict[int, list[pyrender.Node]] = {}
        for node in self._mesh_nodes:
            free.setdefault(id(node.mesh), []).append(node)
        nodes = []
        for pm, pose in zip(wanted, poses, strict=True):
            pose = np.asarray(pose, dtype=float)
            if pose.shape != (4, 4):
                raise ValueError(f"pose must be a 4x4 T_obj2cam, got shape {pose.shape}")
            reuse = free.get(id(pm))
            if reuse:
                node = reuse.pop()
                self._scene.set_pose(node, pose)
            else:
                node = self._scene.add(pm, pose=pose)
            nodes.append(node)
        for leftover in free.values():
            for node in leftover:
                self._scene.remove_node(node)
                twin = self._twin_nodes.pop(id(node), None)
                if twin is not None:
                    self._scene.remove_node(twin)
        self._mesh_nodes = nodes
        for node in nodes:
            twin = self._twin_nodes.get(id(node))
            if twin is not None:
                self._scene.set_pose(twin, self._scene.get_pose(node))

    def _twin(self, mesh: pyrender.Mesh) -> pyrender.Mesh:
        key = id(mesh)
        if key in self._twins and self._twins[key][0] is mesh:
            self._twins.move_to_end(key)
            return self._twins[key][1]
        twin = _normal_twin(mesh)
        self._twins[key] = (mesh, twin)
        while len(self._twins) > _MESH_CACHE_SIZE:
            self._twins.popitem(last=False)
        return twin

    def _render_normals(self, ids: np.ndarray) -> np.ndarray:
        """Camera-frame normals from a flat pass of the meshes' normal-coloured twins."""
        for node in self._mesh_nodes:
            if id(node) not in self._twin_nodes:
                twin = self._scene.add(self._twin(node.mesh), pose=self._scene.get_pose(node))
                self._twin_nodes[id(node)] = twin
        shown = [node.mesh for node in self._mesh_nodes]
        twins = [self._twin_nodes[id(node)].mesh for node in self._mesh_nodes]
        for m in shown:
            m.is_visible = False
        for m in twins:
            m.is_visible = True
        try:
            coded, _ = self._offscreen.render(self._scene, flags=pyrender.RenderFlags.FLAT)
        finally:
            for m in twins:
                m.is_visible = False
            for m in shown:
                m.is_visible = True
        n_obj = coded.astype(np.float32) * np.float32(2.0 / 255.0) - np.float32(1.0)
        normals = np.zeros_like(n_obj)
        for i, node in enumerate(self._mesh_nodes):
            R = self._scene.get_pose(node)[:3, :3].astype(np.float32)
            np.copyto(normals, n_obj @ R.T, where=(ids == i + 1)[..., None])
        length = np.sqrt(np.einsum("ijk,ijk->ij", normals, normals))[..., None]
        return np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)

    def _set_camera(self, K: np.ndarray) -> None:
        """Point the scene's camera at ``K``; the same K again changes nothing (renders over
        many poses through one crop camera skip building a camera node each time)."""
        K = np.asarray(K, dtype=float)
        if self._camera_K is not None and np.array_equal(K, self._camera_K):
            return
        # pyrender maps x_cam/z_cam to the window coordinate fx*x/z + cx, whose pixel centres sit
        # at integer + 0.5; OpenCV puts pixel centres at integers, hence the half-pixel shift.
        camera = pyrender.IntrinsicsCamera(
            fx=K[0, 0],
            fy=K[1, 1],
            cx=K[0, 2] + 0.5,
            cy=K[1, 2] + 0.5,
            znear=self.znear,
            zfar=self.zfar,
        )
        if self._camera_node is not None:
            self._scene.remove_node(self._camera_node)
        self._camera_node = self._scene.add(camera, pose=_CV2GL)
        self._camera_K = K.copy()

    def _set_lights(self, lights: Sequence[Light]) -> None:
        lights = list(lights)
        if lights == self._lights:
            return
        for node in self._light_nodes:
            self._scene.remove_node(node)
        self._light_nodes = [_light_node(light) for light in lights]
        for node in self._light_nodes:
            self._scene.add_node(node)
        self._lights = lights

    def render(
        self,
        meshes: Sequence,
        poses: Sequence[np.ndarray],
        K: np.ndarray,
        lights: Sequence[Light] | None = None,
        flat: bool = False,
        ambient: float | Sequence[float] = 0.0,
        bg_color: Sequence[float] = (0.0, 0.0, 0.0),
        color: bool = True,
        masks: bool = True,
        shadows: bool = False,
        normals: bool = False,
    ) -> RenderOutput:
        """Render ``meshes`` (trimesh or pyrender) at ``poses`` (4x4 T_obj2cam, OpenCV).

        ``flat`` draws base colours unlit (templates, QA, or albedo to light in post with
        ``normals``); otherwise ``lights`` shade the scene (default: one directional light along
        the optical axis) on top of ``ambient``, with spot-light shadows if ``shadows``;
        ``color=False`` skips colour (depth and masks only, e.g. for VSD). Masks are each mesh's
        visible pixels, from a segmentation pass with all meshes occluding.
        """
        if self._offscreen is None:
            raise RuntimeError("renderer is closed")
        self._set_meshes(meshes, poses)
        self._set_camera(K)
        if lights is None:
            lights = [Light(kind="directional", intensity=3.0)]
        if color:  # lights shade the colour pass only
            self._set_lights([] if flat else lights)
        amb = np.broadcast_to(np.asarray(ambient, dtype=float), (3,))
        self._scene.ambient_light = amb
        self._scene.bg_color = [*bg_color, 1.0]

        rgb = None
        if color:
            flags = pyrender.RenderFlags.FLAT if flat else pyrender.RenderFlags.NONE
            if shadows and not flat:
                flags |= pyrender.RenderFlags.SHADOWS_SPOT
            rgb, _ = self._offscreen.render(self._scene, flags=flags)
            rgb = np.ascontiguousarray(rgb)
        mask_list: list[np.ndarray] = []
        normal_map = None
        # Depth, masks and normals come from the segmentation pass: it samples pixel centres
        # only (no multisampling), like the masks, and is the cheapest pass there is.
        seg_map = {node: _index_color(i) for i, node in enumerate(self._mesh_nodes)}
        if self._mesh_nodes and not (masks or normals):
            # The same segmentation pass, reading back its depth only.
            depth = self._offscreen.render(
                self._scene,
                flags=pyrender.RenderFlags.SEG | pyrender.RenderFlags.DEPTH_ONLY,
                seg_node_map=seg_map,
            )
        elif self._mesh_nodes:
            seg, seg_depth = self._offscreen.render(
                self._scene, flags=pyrender.RenderFlags.SEG, seg_node_map=seg_map
            )
            ids = (
                seg[..., 0].astype(np.int32)
                | (seg[..., 1].astype(np.int32) << 8)
                | (seg[..., 2].astype(np.int32) << 16)
            )
            if masks:
                mask_list = [ids == i + 1 for i in range(len(self._mesh_nodes))]
            if normals:
                normal_map = self._render_normals(ids)
            depth = seg_depth
        else:
            depth = np.zeros((self.height, self.width), np.float32)
        return RenderOutput(
            color=rgb,
            depth=np.ascontiguousarray(depth, dtype=np.float32),
            masks=mask_list,
            normals=normal_map,
        )


def _with_bounds(mesh: pyrender.Mesh) -> pyrender.Mesh:
    """Fill pyrender's cached mesh bounds, which shadow passes read: pyrender 0.1.45 computes
    them with ``np.infty``, gone in numpy 2."""
    if mesh._bounds is None:
        lo = np.min([p.bounds[0] for p in mesh.primitives], axis=0)
        hi = np.max([p.bounds[1] for p in mesh.primitives], axis=0)
        mesh._bounds = np.array([lo, hi])
    return mesh


def _index_color(i: int) -> tuple[int, int, int]:
    """Segmentation colour encoding mesh index ``i`` (1-based id in 24 bits; 0 = empty)."""
    k = i + 1
    return (k & 255, (k >> 8) & 255, (k >> 16) & 255)
