"""ROV fly-by clips: a camera arcing part way around an object, pitched down at it.

The ROV flies level (world z up), so elevation and heading are world angles while the seafloor
below may slope. The arc never closes the circle, as in survey footage, and position, aim and
roll wander smoothly, as a pilot's corrections do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from poseidon.geometry.transforms import invert, make_T

DISTANCE_M = (1.5, 5.0)
ELEVATION_DEG = (20.0, 60.0)
AZIMUTH_SPAN_DEG = (60.0, 200.0)


@dataclass(frozen=True)
class FlyBy:
    """The drawn clip: distances in meters, angles in degrees (for the record)."""

    distance_m: float
    elevation_deg: float
    azimuth_start_deg: float
    azimuth_span_deg: float


def look_at(position: np.ndarray, target: np.ndarray, roll: float = 0.0) -> np.ndarray:
    """T_cam2world of an OpenCV camera at ``position`` looking at ``target``, world z up."""
    z = target - position
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(roll), np.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    return make_T(np.column_stack([x, y, z]), position)


def _wander(rng: np.random.Generator, t: np.ndarray, amplitude: float, dims: int) -> np.ndarray:
    """Smooth random motion over normalised time ``t`` (a few slow sinusoids per axis)."""
    out = np.zeros((len(t), dims))
    for _ in range(3):
        freq = rng.uniform(0.5, 2.5, dims)
        phase = rng.uniform(0, 2 * np.pi, dims)
        out += np.sin(2 * np.pi * freq * t[:, None] + phase) * rng.uniform(0.3, 1.0, dims)
    return amplitude * out / 3.0


def flyby(
    rng: np.random.Generator,
    target_world: np.ndarray,
    n_frames: int,
    distance_m: tuple[float, float] = (2.0, 4.0),
) -> tuple[list[np.ndarray], FlyBy]:
    """T_world2cam per frame of a clip aimed near ``target_world``, and its parameters."""
    r0 = rng.uniform(*distance_m)
    e0 = np.deg2rad(rng.uniform(ELEVATION_DEG[0] + 5, ELEVATION_DEG[1] - 5))
    a0 = rng.uniform(0, 2 * np.pi)
    span = np.deg2rad(rng.uniform(*AZIMUTH_SPAN_DEG)) * rng.choice([-1.0, 1.0])
    t = np.linspace(0.0, 1.0, n_frames)
    azimuth = a0 + span * t
    radius = np.clip(r0 * (1.0 + _wander(rng, t, 0.12, 1)[:, 0]), *DISTANCE_M)
    elevation = np.clip(e0 + _wander(rng, t, np.deg2rad(5.0), 1)[:, 0], *np.deg2rad(ELEVATION_DEG))
    aim = target_world + _wander(rng, t, 0.08, 3)
    roll = _wander(rng, t, np.deg2rad(2.0), 1)[:, 0]
    shake = _wander(rng, t * 4.0, 0.02, 3)
    poses = []
    for k in range(n_frames):
        ce = np.cos(elevation[k])
        offset = radius[k] * np.array(
            [ce * np.cos(azimuth[k]), ce * np.sin(azimuth[k]), np.sin(elevation[k])]
        )
        position = target_world + offset + shake[k]
        poses.append(invert(look_at(position, aim[k], roll[k])))
    params = FlyBy(
        distance_m=float(r0),
        elevation_deg=float(np.rad2deg(e0)),
        azimuth_start_deg=float(np.rad2deg(a0) % 360.0),
        azimuth_span_deg=float(np.rad2deg(span)),
    )
    return poses, params
