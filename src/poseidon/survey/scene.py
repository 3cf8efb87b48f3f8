"""The scene stage: one object's 3D result as ``scene.glb``, for MeshLab, Blender or a browser
glTF viewer.

Every node is in the floor frame of burial.json, in meters (+z up, out of the sediment, origin
on the plane below the object), under one root node ``floor_frame`` that turns +z into glTF's
+y up, so that viewers show the floor lying: the object and floor clouds (their colours), the
posed CAD model cut by the plane (``cad_above`` blue, ``cad_buried`` orange, as the QA picture),
a see-through square of the fitted plane and a small frustum per registered camera. The burial
numbers ride along in the scene's ``extras``. Where an upstream stage failed, what exists is
written in the frame of the reconstruction and ``extras`` says why and in which units.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import trimesh
from trimesh.visual.material import PBRMaterial

from poseidon.core.io import read_json
from poseidon.core.ply import read_ply
from poseidon.geometry.transforms import invert
from poseidon.inputs.cad import CadModel, cad_for
from poseidon.qa.drawing import split_at_floor

PLANE_COLOUR = (90, 160, 90, 110)
CAMERA_COLOUR = (230, 50, 50, 255)
ROOT = "floor_frame"
Z_UP_TO_Y_UP = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1.0]])
"""The root node's transform: floor (x, y, z) to glTF (x, z, -y), a quarter turn about x."""
MAX_POINTS = 300_000
"""Clouds larger than this are thinned evenly (a viewer stays responsive, the file small)."""
CLOUDS = {"object_cloud": (220, 120, 40), "floor_cloud": (120, 120, 120)}
"""Node name -> colour of points the PLY gives none (cloud_object.ply, cloud_floor.ply)."""
EXTRAS = ("status", "cad_model", "burial_depth_m", "burial_ratio", "tilt_deg", "confidence")


def cloud_node(path: Path, T: np.ndarray, default_colour) -> trimesh.PointCloud | None:
    """The PLY cloud at ``path`` moved by ``T``, thinned to MAX_POINTS; None if empty."""
    cloud = read_ply(path)
    if len(cloud) == 0:
        return None
    keep = np.arange(len(cloud))[:: max(1, -(-len(cloud) // MAX_POINTS))]
    points = trimesh.transform_points(cloud.points[keep].astype(float), T)
    colours = (
        cloud.colors[keep] if cloud.colors is not None else np.tile(default_colour, (len(keep), 1))
    )
    return trimesh.PointCloud(points, colors=np.column_stack([colours, np.full(len(keep), 255)]))


def plane_patch(half: float) -> trimesh.Trimesh:
    """The fitted plane as a see-through square of side ``2 half`` at z = 0, seen from both
    sides (the buried part shows through)."""
    v = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0.0]])
    patch = trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)
    material = PBRMaterial(baseColorFactor=PLANE_COLOUR, alphaMode="BLEND", doubleSided=True)
    patch.visual = trimesh.visual.TextureVisuals(material=material)
    return patch


def camera_frustum(T_cam2scene: np.ndarray, K, size, depth: float) -> trimesh.Trimesh:
    """A pyramid from a camera's centre to its image corners ``depth`` meters ahead."""
    w, h = size
    corners = np.array([[0, 0, 1], [w, 0, 1], [w, h, 1], [0, h, 1.0]]) @ np.linalg.inv(K).T
    v = np.vstack([[0, 0, 0], depth * corners / corners[:, 2:]])
    faces = [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1], [1, 3, 2], [1, 4, 3]]
    frustum = trimesh.Trimesh(trimesh.transform_points(v, T_cam2scene), faces, process=False)
    frustum.visual.face_colors = CAMERA_COLOUR
    return frustum


def _frame_and_units(burial: dict, scaled: Path) -> tuple[str, str]:
    """What the nodes' coordinates are: the floor frame in meters, or for a failed object the
    reconstruction, in meters only where scale succeeded."""
    if burial.get("status") == "ok":
        return "floor (burial.json T_floor2world), +z up", "m"
    cams = Path(scaled) / "cameras.json"
    scaled_ok = cams.is_file() and read_json(cams).get("status") == "ok"
    return "reconstruction", "m" if scaled_ok else "unscaled"


def build_scene(burial: dict, scaled: Path, cad: CadModel, half: float) -> trimesh.Scene:
    """The scene of one object from its burial.json content and scaled/ folder."""
    scene = trimesh.Scene()
    scene.graph.update(frame_from=scene.graph.base_frame, frame_to=ROOT, matrix=Z_UP_TO_Y_UP)
    ok = burial.get("status") == "ok"
    T_world2scene = invert(np.asarray(burial["T_floor2world"])) if ok else np.eye(4)
    frame, units = _frame_and_units(burial, scaled)

    def add(geometry, name: str) -> None:
        scene.add_geometry(geometry, node_name=name, geom_name=name, parent_node_name=ROOT)

    for name, colour in CLOUDS.items():
        path = Path(scaled) / f"cloud_{name.split('_')[0]}.ply"
        node = cloud_node(path, T_world2scene, colour) if path.is_file() else None
        if node is not None:
            add(node, name)
    if ok:
        above, buried = split_at_floor(cad.load_mesh(), burial["T_obj2floor"])
        for name, part in (("cad_above", above), ("cad_buried", buried)):
            if part is not None:
                add(part, name)
        add(plane_patch(half), "seafloor_plane")
        cams = read_json(Path(scaled) / "cameras.json")
        depth = 0.08 * half
        for stem, cam in sorted(cams.get("frames", {}).items()):
            T = T_world2scene @ np.asarray(cam["T_cam2world"])
            size = (cam["width"], cam["height"])
            frustum = camera_frustum(T, np.asarray(cam["K"]), size, depth)
            add(frustum, f"camera_{stem}")
    scene.metadata.update({k: burial.get(k) for k in EXTRAS}, units=units, frame=frame)
    return scene


def run(*, burial: Path, scaled: Path, scene: Path, cad: dict | CadModel, half_m: float = 2.5):
    """The scene stage: ``scene`` (scene.glb) of one object from its ``burial`` (burial.json)
    and ``scaled`` folder (cameras and clouds in meters); ``half_m``: half side of the plane
    patch (burial's floor_radius_m)."""
    content = build_scene(read_json(burial), Path(scaled), cad_for(cad), half_m)
    if not content.geometry:
        content.add_geometry(
            trimesh.PointCloud(np.zeros((1, 3))), node_name="no_estimate", parent_node_name=ROOT
        )
    Path(scene).parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(scene).with_suffix(".tmp.glb")
    content.export(tmp, file_type="glb")
    tmp.replace(scene)
    print(f"wrote {scene}: {', '.join(content.graph.nodes_geometry)}", file=sys.stderr)
    return Path(scene)
