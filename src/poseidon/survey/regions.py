"""Regions of a survey and burial rates (paper section 5, "Mapping Burial Depths").

The paper compares a dense centre region of barrels with a cluster to the east (Figure 14).
Regions here are single-linkage groups: two objects closer than ``distance_m`` on the sphere
share a region, and so does anything chained to them. A burial depth over the years since
dumping gives a burial rate, to set beside the basin's sediment-core rates.
"""

from __future__ import annotations

from datetime import date

import numpy as np
import pandas as pd
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from poseidon.geometry.geo import EARTH_RADIUS_M, haversine_m, unit_vectors

REFERENCE_RATES_CM_YR = (0.07, 0.07, 0.10, 0.10, 0.14, 0.14, 0.59)
"""Sediment accumulation rates of seven San Pedro Basin cores (Alexander and Lee 2009), as
quoted in the paper's section 5.1."""
COMPASS = ("north", "north-east", "east", "south-east", "south", "south-west", "west", "north-west")


def group_by_proximity(lat, lon, distance_m: float) -> np.ndarray:
    """Single-linkage groups of points (degrees) at most ``distance_m`` apart.

    Returns one integer per point: groups numbered 0, 1, ... from the largest (ties: west
    first); -1 where a coordinate is missing. A k-d tree on the unit sphere finds the close
    pairs, so hundreds of thousands of objects are fine.
    """
    lat, lon = np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)
    labels = np.full(len(lat), -1)
    ok = np.flatnonzero(np.isfinite(lat) & np.isfinite(lon))
    if len(ok) == 0:
        return labels
    xyz = unit_vectors(lat[ok], lon[ok])
    chord = 2 * np.sin(min(distance_m / EARTH_RADIUS_M, np.pi) / 2)
    pairs = cKDTree(xyz).query_pairs(chord * (1 + 1e-9), output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), (len(ok), len(ok)))
    _, comp = connected_components(graph, directed=False)
    sizes = np.bincount(comp)
    west = np.array([lon[ok][comp == c].mean() for c in range(len(sizes))])
    order = sorted(range(len(sizes)), key=lambda c: (-sizes[c], west[c]))
    rank = np.empty(len(sizes), dtype=int)
    rank[order] = np.arange(len(sizes))
    labels[ok] = rank[comp]
    return labels


def compass_name(lat: float, lon: float, lat0: float, lon0: float, centre_m: float) -> str:
    """Where (lat, lon) lies seen from (lat0, lon0): "centre" within ``centre_m``, else one
    of the eight compass directions."""
    if haversine_m(lat0, lon0, lat, lon) <= centre_m:
        return "centre"
    north = haversine_m(lat0, lon0, lat, lon0) * np.sign(lat - lat0)
    east = haversine_m(lat0, lon0, lat0, lon) * np.sign(lon - lon0)
    bearing = np.degrees(np.arctan2(east, north)) % 360
    return COMPASS[int(((bearing + 22.5) % 360) // 45)]


def assign_regions(table: pd.DataFrame, distance_m: float, min_objects: int = 2) -> pd.DataFrame:
    """``table`` (lat, lon) with columns ``region`` ("R1", ... by size; "" for objects in a
    group smaller than ``min_objects``) and ``region_name`` (compass position of the region's
    centroid relative to the centroid of all objects; "centre" within ``distance_m``)."""
    out = table.copy()
    groups = group_by_proximity(out["lat"], out["lon"], distance_m)
    sizes = pd.Series(groups[groups >= 0]).value_counts()
    keep = [g for g in sizes.index if sizes[g] >= min_objects]
    region = pd.Series("", index=out.index, dtype=object)
    name = region.copy()
    located = groups >= 0
    lat0, lon0 = out["lat"][located].mean(), out["lon"][located].mean()
    used: dict[str, int] = {}
    for g in sorted(keep):
        sel = groups == g
        label = compass_name(out["lat"][sel].mean(), out["lon"][sel].mean(), lat0, lon0, distance_m)
        used[label] = used.get(label, 0) + 1
        region[sel] = f"R{g + 1}"
        name[sel] = label if used[label] == 1 else f"{label} {used[label]}"
    out["region"], out["region_name"] = region, name
    return out


def decimal_year(day: str | date) -> float:
    """A date (``YYYY-MM-DD`` or ``datetime.date``) as a decimal year, at its midday."""
    d = date.fromisoformat(str(day)) if not isinstance(day, date) else day
    start, end = date(d.year, 1, 1), date(d.year + 1, 1, 1)
    return d.year + ((d - start).days + 0.5) / (end - start).days


def years_buried(survey_date: str, dump_years) -> tuple[float, float]:
    """(longest, shortest) time in years between dumping and the survey; a dump year counts
    from its middle. ValueError if a dump year is not before the survey."""
    survey = decimal_year(survey_date)
    first, last = min(dump_years), max(dump_years)
    if last + 0.5 >= survey:
        raise ValueError(
            f"dive.yaml: key 'dump_years' {list(dump_years)}: every year must be before the "
            f"survey date {survey_date}"
        )
    return survey - (first + 0.5), survey - (last + 0.5)


def burial_rates(depth_m, survey_date: str, dump_years) -> tuple[np.ndarray, np.ndarray]:
    """(minimum, maximum) burial rate in cm per year for burial depths in meters: dumped in
    the first year (the paper's assumption) or in the last."""
    longest, shortest = years_buried(survey_date, dump_years)
    depth_cm = 100.0 * np.asarray(depth_m, dtype=float)
    return depth_cm / longest, depth_cm / shortest


def _std(values: pd.Series) -> float:
    """Sample standard deviation; NaN for fewer than two values."""
    return float(values.std(ddof=1)) if values.count() >= 2 else float("nan")


def region_stats(
    table: pd.DataFrame,
    survey_date: str | None = None,
    dump_years=None,
    reference_cm_yr=REFERENCE_RATES_CM_YR,
) -> pd.DataFrame:
    """Per region of ``table`` (see :func:`assign_regions`): size, centroid, extent, and mean
    and sample standard deviation of the estimated (and, where present, labelled) burial depth;
    with dump years, the implied burial rate range beside the reference rates."""
    rows = []
    regions = sorted((r for r in table["region"].unique() if r), key=lambda r: int(r[1:]))
    for region in regions:
        sub = table[table["region"] == region]
        lat, lon = sub["lat"].mean(), sub["lon"].mean()
        depth = sub["burial_depth_m"].where(sub["status"] == "ok").dropna()
        row = {
            "region": region,
            "region_name": sub["region_name"].iloc[0],
            "n_objects": len(sub),
            "n_estimated": len(depth),
            "lat": lat,
            "lon": lon,
            "radius_m": float(haversine_m(lat, lon, sub["lat"], sub["lon"]).max()),
            "burial_depth_mean_m": float(depth.mean()) if len(depth) else float("nan"),
            "burial_depth_std_m": _std(depth),
            "burial_depth_min_m": float(depth.min()) if len(depth) else float("nan"),
            "burial_depth_max_m": float(depth.max()) if len(depth) else float("nan"),
        }
        if "labelled_burial_depth_m" in sub:
            labelled = sub["labelled_burial_depth_m"].dropna()
            row["n_labelled"] = len(labelled)
            row["labelled_burial_depth_mean_m"] = (
                float(labelled.mean()) if len(labelled) else float("nan")
            )
            row["labelled_burial_depth_std_m"] = _std(labelled)
        if dump_years:
            lo, hi = burial_rates(
                [row["burial_depth_mean_m"], row["burial_depth_std_m"]], survey_date, dump_years
            )
            row.update(
                {
                    "burial_rate_min_cm_yr": lo[0],
                    "burial_rate_max_cm_yr": hi[0],
                    "burial_rate_std_cm_yr": lo[1],
                    "reference_rate_min_cm_yr": min(reference_cm_yr),
                    "reference_rate_max_cm_yr": max(reference_cm_yr),
                    "within_reference": bool(
                        lo[0] <= max(reference_cm_yr) and hi[0] >= min(reference_cm_yr)
                    )
                    if np.isfinite(lo[0])
                    else None,
                }
            )
        rows.append(row)
    return pd.DataFrame(rows)
