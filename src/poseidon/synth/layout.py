"""Where synthetic objects lie: clusters in the paper's San Pedro Basin survey area.

As in the paper's burial map, objects gather in a central cluster and an eastern one about
1.5 km away, tens of metres apart within a cluster, on a seafloor 880-900 m deep.
"""

from __future__ import annotations

import numpy as np

from poseidon.geometry.geo import EARTH_RADIUS_M

CLUSTERS = {
    "centre": (33.6150, -118.4250),
    "east": (33.6110, -118.4090),
}
SEAFLOOR_DEPTH_M = (880.0, 900.0)


def enu_to_latlon(lat0: float, lon0: float, east_m, north_m):
    """Latitude and longitude (degrees) of local east/north offsets (m) from (lat0, lon0)."""
    lat = lat0 + np.degrees(np.asarray(north_m) / EARTH_RADIUS_M)
    lon = lon0 + np.degrees(np.asarray(east_m) / (EARTH_RADIUS_M * np.cos(np.radians(lat0))))
    return lat, lon


def place_objects(rng: np.random.Generator, n: int) -> list[dict]:
    """Cluster name, lat, lon and seafloor depth of ``n`` objects (most in the centre)."""
    placed = []
    for _ in range(n):
        cluster = "centre" if rng.random() < 0.7 else "east"
        lat0, lon0 = CLUSTERS[cluster]
        for _attempt in range(100):
            r = 15.0 + 60.0 * np.sqrt(rng.random())
            a = rng.uniform(0, 2 * np.pi)
            lat, lon = enu_to_latlon(lat0, lon0, r * np.cos(a), r * np.sin(a))
            far = all(
                np.hypot(
                    (lat - p["lat"]) * np.pi / 180 * EARTH_RADIUS_M,
                    (lon - p["lon"]) * np.pi / 180 * EARTH_RADIUS_M * np.cos(np.radians(lat)),
                )
                > 12.0
                for p in placed
            )
            if far:
                break
        placed.append(
            {
                "cluster": cluster,
                "lat": float(lat),
                "lon": float(lon),
                "depth_m": float(rng.uniform(*SEAFLOOR_DEPTH_M)),
            }
        )
    return placed
