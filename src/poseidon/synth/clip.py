"""One object's clip: render each frame, light it, put it through water and the camera, and
write frames/, gt_masks/, nav.csv and gt.json.

Per frame the renderer makes flat albedo, normals, depth and masks, plus a depth map from the
lamp for shadows; lighting, water and snow are applied in numpy on a pinhole canvas, which a
distorting lens then warps into the frame (``lens.py``) before the sensor and the HUD.
gt.json's ``K`` and ``camera`` are the frame's lens (``camera``: COLMAP's OPENCV model,
OpenCV pixels); its masks are those of the distorted frames.
"""

from __future__ import annotations

import csv
import json
import time
from collections import defaultdict
from contextlib import contextmanager
from datetime import datetime, timedelta
from pathlib import Path

import cv2
import numpy as np

from poseidon.geometry.render import Renderer
from poseidon.geometry.transforms import invert
from poseidon.synth.hud import Hud, hud_texts
from poseidon.synth.layout import enu_to_latlon
from poseidon.synth.lens import LensWarp
from poseidon.synth.lighting import lamp_intrinsics, lamp_pose, lit_fraction, shade
from poseidon.synth.scene import ObjectScene
from poseidon.synth.water import (
    beam_profile,
    encode_jpeg,
    marine_snow,
    pixel_rays,
    sensor,
    through_water,
)

DIVE_DATE = datetime(2023, 5, 1, 13, 0, 0)
FRAME_STEP_S = 1.5
EXPOSURE_TARGET = 0.7
"""Linear value the clip's brightest lit surfaces (98th percentile, first frame) map to."""
SPECULAR = 0.15
"""Weight of the faint highlight on the object's wet, encrusted metal."""


def _mat(T: np.ndarray) -> list[list[float]]:
    return [[round(float(x), 10) for x in row] for row in np.asarray(T)]


class ClipWriter:
    """Renders and writes clips with one shared renderer; ``timings`` sums seconds per step."""

    def __init__(self, renderer: Renderer, hud: Hud):
        self.renderer = renderer
        self.hud = hud
        self.timings: dict[str, float] = defaultdict(float)

    @contextmanager
    def _timed(self, step: str):
        start = time.perf_counter()
        yield
        self.timings[step] += time.perf_counter() - start

    def frame(
        self,
        scene: ObjectScene,
        T_world2cam: np.ndarray,
        rng: np.random.Generator,
        warp: LensWarp | None = None,
    ):
        """Linear RGB of the scene and of marine snow (before exposure), the visible object
        mask and the z-depth of one frame; through the lens's ``warp`` where it distorts."""
        lamp, water = scene.lamp, scene.water
        K, (width, height) = scene.K, (scene.spec.width, scene.spec.height)
        if warp is not None:
            K, (width, height) = warp.K_canvas, warp.size
        self.renderer.resize(width, height)
        rays = pixel_rays(K, width, height)
        ray_norm = np.linalg.norm(rays, axis=2)
        beam = beam_profile(rays, np.asarray(lamp.direction), 0.45)
        T_floor2cam = T_world2cam @ scene.T_floor2world
        poses = [T_floor2cam, T_floor2cam @ scene.T_obj2floor]
        meshes = [scene.floor.render_mesh, scene.coat]
        T_cam2lamp = lamp_pose(lamp)
        K_lamp = lamp_intrinsics(lamp, width, height)
        with self._timed("render"):
            out = self.renderer.render(meshes, poses, K, flat=True, normals=True)
            from_lamp = self.renderer.render(
                meshes, [T_cam2lamp @ T for T in poses], K_lamp, color=False, masks=False
            )
        with self._timed("light"):
            points = out.depth[..., None] * rays
            lit = lit_fraction(points, T_cam2lamp, K_lamp, from_lamp.depth)
            lit = cv2.GaussianBlur(lit, (0, 0), 1.2)
            albedo = (out.color.astype(np.float32) / 255.0) ** 2.2
            specular = SPECULAR * out.masks[1].astype(np.float32)
            radiance, lamp_dist = shade(
                albedo, out.normals, points, lamp, lit, scene.ambient, specular
            )
        with self._timed("water"):
            cam_range = out.depth * ray_norm
            linear = through_water(radiance, lamp_dist, cam_range, beam, water)
        with self._timed("snow"):
            area = width * height / (scene.spec.width * scene.spec.height)
            count = int(rng.poisson(water.snow_per_frame * area))
            snow = marine_snow(rng, cam_range, beam, K[0, 0], water, count, lamp.intensity)
        mask, depth = out.masks[1], out.depth
        if warp is not None:
            with self._timed("lens"):
                linear, snow = warp.warp(linear), warp.warp(snow)
                mask, depth = warp.warp(mask, nearest=True), warp.warp(depth, nearest=True)
        return linear, snow, mask, depth

    def write(self, scene: ObjectScene, folder: Path) -> None:
        """Write frames/, gt_masks/, nav.csv and gt.json of ``scene`` into ``folder``."""
        spec, water = scene.spec, scene.water
        (folder / "frames").mkdir(parents=True)
        (folder / "gt_masks").mkdir()
        rng = np.random.default_rng([spec.seed, 1])
        gain = None
        nav, frames = [], {}
        warp = LensWarp(scene.lens) if scene.lens.distorts else None
        for k, T_world2cam in enumerate(scene.T_world2cam):
            stem = f"{k + 1:06d}"
            linear, snow, mask, depth = self.frame(scene, T_world2cam, rng, warp)
            with self._timed("sensor"):
                if gain is None:
                    lit = linear[depth > 0].max(axis=1)
                    gain = EXPOSURE_TARGET / max(float(np.percentile(lit, 98)), 1e-6)
                img = sensor(rng, (linear + snow) * gain, water)

            T_floor2cam = T_world2cam @ scene.T_floor2world
            T_cam2world = invert(T_world2cam)
            east, north, up = T_cam2world[:3, 3]
            forward = T_cam2world[:3, 2]
            heading = float(np.degrees(np.arctan2(forward[0], forward[1])) % 360.0)
            lat, lon = enu_to_latlon(spec.lat, spec.lon, east, north)
            depth_m = spec.depth_m - up
            time_s = spec.start_s + k * FRAME_STEP_S
            altitude = float(invert(T_floor2cam)[2, 3])
            clock = DIVE_DATE + timedelta(seconds=time_s)
            with self._timed("hud+write"):
                self.hud.draw(img, hud_texts(clock, depth_m, heading, altitude, lat, lon))
                jpeg = encode_jpeg(img, water.jpeg_quality)
                (folder / "frames" / f"{stem}.jpg").write_bytes(jpeg)
                mask_path = str(folder / "gt_masks" / f"{stem}.png")
                cv2.imwrite(mask_path, mask.astype(np.uint8) * 255)
            nav.append(
                [
                    stem,
                    f"{time_s:.1f}",
                    f"{lat:.8f}",
                    f"{lon:.8f}",
                    f"{depth_m:.2f}",
                    f"{heading:.1f}",
                ]
            )
            frames[stem] = {
                "T_obj2cam": _mat(T_floor2cam @ scene.T_obj2floor),
                "T_floor2cam": _mat(T_floor2cam),
            }

        with open(folder / "nav.csv", "w", newline="") as fh:
            writer = csv.writer(fh, lineterminator="\n")
            writer.writerow(["frame", "time", "lat", "lon", "depth_m", "heading_deg"])
            writer.writerows(nav)
        gt = {
            "units": "m",
            "cad_model": spec.model,
            "burial_depth_m": round(scene.burial_depth_m, 10),
            "oriented_height_m": round(scene.oriented_height_m, 10),
            "burial_ratio": round(scene.burial_ratio, 10),
            "K": _mat(scene.K),
            "camera": scene.lens.camera(),
            "width": spec.width,
            "height": spec.height,
            "T_obj2floor": _mat(scene.T_obj2floor),
            "encrustation_m": round(scene.encrustation_m, 10),
            "orientation_class": scene.orientation_class,
            "difficulty": spec.difficulty,
            "frames": frames,
        }
        (folder / "gt.json").write_text(json.dumps(gt, indent=1) + "\n")
