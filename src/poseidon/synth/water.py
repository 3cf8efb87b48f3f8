"""Image formation under water: attenuation, backscatter, marine snow and the camera sensor.

Each channel follows the standard model I = J exp(-beta_c d) + B_c (1 - exp(-beta_c d)) with d
the range, where J, the light leaving the surface, carries the lamp's inverse-square falloff
(``lighting.py``) and the attenuation along the lamp's own path. Red dies fastest, which gives
deep-sea footage its blue-green cast. The backscatter veil is brightest where the lamp's beam
crosses the line of sight.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Water:
    """Water and camera of one clip: per-channel attenuation (1/m) and backscatter colour
    (linear RGB), marine snow particles per frame, sensor noise and JPEG quality."""

    beta: tuple[float, float, float]
    backscatter: tuple[float, float, float]
    snow_per_frame: int
    read_noise: float
    shot_noise: float
    jpeg_quality: int


WATER_PRESETS = {
    "easy": Water((0.32, 0.09, 0.075), (0.003, 0.014, 0.022), 60, 0.003, 0.0015, 92),
    "normal": Water((0.42, 0.14, 0.12), (0.006, 0.028, 0.042), 200, 0.005, 0.0025, 86),
    "hard": Water((0.58, 0.28, 0.26), (0.007, 0.030, 0.042), 700, 0.008, 0.004, 76),
}


def draw_water(rng: np.random.Generator, difficulty: str) -> Water:
    """This clip's water: the difficulty's preset, each coefficient varied by +-20 %."""
    w = WATER_PRESETS[difficulty]

    def vary(values):
        k = rng.uniform(0.8, 1.2)
        return tuple(float(v * k * rng.uniform(0.95, 1.05)) for v in values)

    return Water(
        beta=vary(w.beta),
        backscatter=vary(w.backscatter),
        snow_per_frame=int(w.snow_per_frame * rng.uniform(0.7, 1.3)),
        read_noise=w.read_noise,
        shot_noise=w.shot_noise,
        jpeg_quality=w.jpeg_quality,
    )


def pixel_rays(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W, 3) unnormalised rays (x/z, y/z, 1) of every pixel centre (OpenCV)."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
    x = (u - K[0, 2]) / K[0, 0]
    y = (v - K[1, 2]) / K[1, 1]
    return np.dstack([x, y, np.ones_like(x)]).astype(np.float32)


def beam_profile(rays: np.ndarray, light_dir: np.ndarray, width_rad: float) -> np.ndarray:
    """How strongly each line of sight crosses the lamp's beam (1 on its axis)."""
    unit = rays / np.linalg.norm(rays, axis=2, keepdims=True)
    cos = np.clip(unit @ (light_dir / np.linalg.norm(light_dir)).astype(np.float32), -1, 1)
    angle = np.arccos(cos)
    return (0.15 + 0.85 * np.exp(-0.5 * (angle / width_rad) ** 2)).astype(np.float32)


def through_water(
    radiance: np.ndarray,
    lamp_dist: np.ndarray,
    cam_range: np.ndarray,
    beam: np.ndarray,
    water: Water,
) -> np.ndarray:
    """Linear RGB reaching the camera: surface radiance attenuated on the lamp's path and the
    camera's, plus the backscatter veil; where the range is 0 (open water) only the veil."""
    out = np.empty_like(radiance)
    empty = cam_range <= 0
    for c in range(3):
        trans = np.exp(-water.beta[c] * cam_range)
        trans[empty] = 0.0
        to_surface = np.exp(-water.beta[c] * lamp_dist)
        out[..., c] = radiance[..., c] * to_surface * trans + water.backscatter[c] * beam * (
            1.0 - trans
        )
    return out


def marine_snow(
    rng: np.random.Generator,
    cam_range: np.ndarray,
    beam: np.ndarray,
    focal: float,
    water: Water,
    count: int,
    lamp: float,
) -> np.ndarray:
    """(H, W, 3) linear radiance of drifting particles lit by the lamp (pyrender's intensity
    ``lamp``), hidden behind surfaces. Near particles are large and out of focus; far ones are
    specks dimmed by the water. A particle smaller than a pixel is drawn a pixel wide and
    correspondingly fainter.
    """
    h, w = cam_range.shape
    snow = np.zeros((3, h, w, 3), np.float32)
    if count <= 0:
        return snow.sum(axis=0)
    dist = 0.5 + 3.5 * rng.random(count) ** 0.7
    size = np.exp(rng.uniform(np.log(0.0002), np.log(0.0012), count))
    u = rng.uniform(0, w, count)
    v = rng.uniform(0, h, count)
    radius = size * focal / dist
    albedo = rng.uniform(0.03, 0.15, count)
    bright = albedo / np.pi * lamp / dist**2 * np.minimum(radius, 1.0) ** 2
    tint = np.exp(-2.0 * np.outer(dist, water.beta))
    shift = 3
    for k in range(count):
        iu, iv = min(int(u[k]), w - 1), min(int(v[k]), h - 1)
        if 0 < cam_range[iv, iu] < dist[k]:
            continue
        layer = 0 if dist[k] > 1.2 else (1 if dist[k] > 0.6 else 2)
        centre = (int(u[k] * (1 << shift)), int(v[k] * (1 << shift)))
        r = max(int(radius[k] * (1 << shift)), 1 << shift)
        value = tuple(float(c) for c in bright[k] * beam[iv, iu] * tint[k])
        cv2.circle(snow[layer], centre, r, value, -1, cv2.LINE_AA, shift)
    for layer, sigma in ((0, 0.7), (1, 1.8), (2, 4.0)):
        snow[layer] = cv2.GaussianBlur(snow[layer], (0, 0), sigma)
    return snow.sum(axis=0)


def sensor(rng: np.random.Generator, linear: np.ndarray, water: Water) -> np.ndarray:
    """uint8 sRGB frame: lens softness, signal-dependent noise, gamma encoding."""
    img = cv2.GaussianBlur(linear, (0, 0), 0.6)
    sigma = np.sqrt(water.shot_noise * np.clip(img, 0, None) + water.read_noise**2)
    img = img + sigma * rng.standard_normal(img.shape).astype(np.float32)
    img = np.clip(img, 0.0, 1.0) ** (1.0 / 2.2)
    return np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)


def encode_jpeg(rgb: np.ndarray, quality: int) -> bytes:
    """Baseline JPEG bytes of an RGB frame, as a camera or video grabber writes it."""
    ok, buf = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()
